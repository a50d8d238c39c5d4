//! Binary Bottle codec, bounded: no allocation is sized by a length read from the input.

use super::{tag, Bottle, Value, Vocab};

/// Bounds applied while decoding untrusted bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limits {
    /// Largest encoded size accepted, in bytes.
    pub max_bytes: usize,
    /// Deepest nesting of lists accepted (protects the stack).
    pub max_depth: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Limits { max_bytes: 64 << 20, max_depth: 64 }
    }
}

/// Why bytes are not a valid Bottle.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The bytes end inside a value: a prefix of something valid. Read more and retry.
    #[error("incomplete Bottle: more bytes needed")]
    Incomplete,
    /// A type tag that YARP does not define.
    #[error("unrecognized object code {code} at byte {at}")]
    UnknownTag {
        /// The tag read.
        code: i32,
        /// Its offset.
        at: usize,
    },
    /// A negative length or count.
    #[error("negative length {len} at byte {at}")]
    NegativeLength {
        /// The value read.
        len: i32,
        /// Its offset.
        at: usize,
    },
    /// The encoded Bottle is larger than [`Limits::max_bytes`].
    #[error("Bottle larger than the limit of {limit} bytes")]
    TooLarge {
        /// The configured limit.
        limit: usize,
    },
    /// Lists nested deeper than [`Limits::max_depth`].
    #[error("lists nested deeper than {limit}")]
    TooDeep {
        /// The configured limit.
        limit: usize,
    },
    /// A string that is not UTF-8.
    #[error("string at byte {at} is not valid UTF-8")]
    InvalidUtf8 {
        /// Its offset.
        at: usize,
    },
    /// The outer value is not a list.
    #[error("a Bottle must start with a list tag, found {code}")]
    NotAList {
        /// The tag found.
        code: i32,
    },
    /// Bytes left over after a complete Bottle.
    #[error("{} trailing bytes after the Bottle (ends at {at} of {len})", len - at)]
    TrailingBytes {
        /// Where the Bottle ended.
        at: usize,
        /// Length of the input.
        len: usize,
    },
    /// A dict item that is not a `(key value...)` list.
    #[error("malformed dict entry at byte {at}")]
    BadDict {
        /// Its offset.
        at: usize,
    },
}

pub(crate) fn put_i32(out: &mut Vec<u8>, x: i32) {
    out.extend_from_slice(&x.to_le_bytes());
}

fn write_raw(v: &Value, out: &mut Vec<u8>) {
    match v {
        Value::Int8(x) => out.push(*x as u8),
        Value::Int16(x) => out.extend_from_slice(&x.to_le_bytes()),
        Value::Int32(x) => put_i32(out, *x),
        Value::Int64(x) => out.extend_from_slice(&x.to_le_bytes()),
        Value::Float32(x) => out.extend_from_slice(&x.to_le_bytes()),
        Value::Float64(x) => out.extend_from_slice(&x.to_le_bytes()),
        Value::Vocab(x) => out.extend_from_slice(&x.0.to_le_bytes()),
        Value::String(s) => {
            put_i32(out, s.len() as i32);
            out.extend_from_slice(s.as_bytes());
        }
        Value::Blob(b) => {
            put_i32(out, b.len() as i32);
            out.extend_from_slice(b);
        }
        // Nested lists carry their tag in the parent; here only count and items.
        Value::List(b) => encode_bottle(b, out, false),
        Value::Dict(d) => {
            // YARP writes a Property as a complete top-level Bottle of (key value) lists.
            let b: Bottle = d
                .iter()
                .map(|(k, v)| Value::List(Bottle::from_values(vec![Value::String(k.clone()), v.clone()])))
                .collect();
            encode_bottle(&b, out, true);
        }
    }
}

pub(crate) fn encode_bottle(b: &Bottle, out: &mut Vec<u8>, with_tag: bool) {
    let spec = b.specialization();
    if with_tag {
        put_i32(out, tag::LIST + spec);
    }
    put_i32(out, b.len() as i32);
    for v in b.iter() {
        if spec == 0 {
            put_i32(out, v.tag());
        }
        write_raw(v, out);
    }
}

/// A bounded cursor over input bytes.
pub(crate) struct Cursor<'a> {
    pub(crate) buf: &'a [u8],
    pub(crate) pos: usize,
}

impl<'a> Cursor<'a> {
    pub(crate) fn new(buf: &'a [u8]) -> Self {
        Cursor { buf, pos: 0 }
    }

    #[inline]
    pub(crate) fn take(&mut self, n: usize) -> Result<&'a [u8], DecodeError> {
        if self.buf.len() - self.pos < n {
            return Err(DecodeError::Incomplete);
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    #[inline]
    pub(crate) fn i32(&mut self) -> Result<i32, DecodeError> {
        let b = self.take(4)?;
        Ok(i32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    #[inline]
    pub(crate) fn len(&mut self) -> Result<usize, DecodeError> {
        let at = self.pos;
        let n = self.i32()?;
        if n < 0 {
            return Err(DecodeError::NegativeLength { len: n, at });
        }
        Ok(n as usize)
    }

    pub(crate) fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }
}

/// Smallest encoded size of one item with this tag, used to bound counts by the bytes present.
pub(crate) fn min_item_size(t: i32) -> usize {
    match t {
        tag::INT8 => 1,
        tag::INT16 => 2,
        tag::INT64 | tag::FLOAT64 => 8,
        _ => 4,
    }
}

fn is_known_primitive(t: i32) -> bool {
    matches!(
        t,
        tag::INT8
            | tag::INT16
            | tag::INT32
            | tag::INT64
            | tag::VOCAB32
            | tag::FLOAT32
            | tag::FLOAT64
            | tag::STRING
            | tag::BLOB
    )
}

struct Decoder<'a, 'l> {
    c: Cursor<'a>,
    limits: &'l Limits,
}

impl Decoder<'_, '_> {
    fn check_size(&self) -> Result<(), DecodeError> {
        if self.c.pos > self.limits.max_bytes {
            return Err(DecodeError::TooLarge { limit: self.limits.max_bytes });
        }
        Ok(())
    }

    fn bytes(&mut self) -> Result<&[u8], DecodeError> {
        let at = self.c.pos;
        let n = self.c.len()?;
        if n > self.limits.max_bytes {
            return Err(DecodeError::TooLarge { limit: self.limits.max_bytes });
        }
        let _ = at;
        self.c.take(n)
    }

    fn value(&mut self, t: i32, depth: usize) -> Result<Value, DecodeError> {
        let at = self.c.pos;
        Ok(match t {
            tag::INT8 => Value::Int8(self.c.take(1)?[0] as i8),
            tag::INT16 => {
                let b = self.c.take(2)?;
                Value::Int16(i16::from_le_bytes([b[0], b[1]]))
            }
            tag::INT32 => Value::Int32(self.c.i32()?),
            tag::INT64 => Value::Int64(i64::from_le_bytes(self.c.take(8)?.try_into().unwrap())),
            tag::VOCAB32 => Value::Vocab(Vocab(self.c.i32()? as u32)),
            tag::FLOAT32 => Value::Float32(f32::from_le_bytes(self.c.take(4)?.try_into().unwrap())),
            tag::FLOAT64 => Value::Float64(f64::from_le_bytes(self.c.take(8)?.try_into().unwrap())),
            tag::STRING => {
                let b = self.bytes()?;
                match std::str::from_utf8(b) {
                    Ok(s) => Value::String(s.to_owned()),
                    Err(_) => return Err(DecodeError::InvalidUtf8 { at }),
                }
            }
            tag::BLOB => Value::Blob(self.bytes()?.to_vec()),
            t if t & tag::GROUP_MASK != 0 => {
                if t & tag::DICT != 0 {
                    let inner_tag = self.c.i32()?;
                    if inner_tag & tag::LIST == 0 {
                        return Err(DecodeError::NotAList { code: inner_tag });
                    }
                    let b = self.list(inner_tag & tag::UNIT_MASK, depth + 1, at)?;
                    let mut d = Vec::with_capacity(b.len());
                    for item in b.items {
                        let Value::List(mut kv) = item else {
                            return Err(DecodeError::BadDict { at });
                        };
                        if kv.is_empty() {
                            return Err(DecodeError::BadDict { at });
                        }
                        let key = match kv.items.remove(0) {
                            Value::String(s) => s,
                            Value::Vocab(v) => v.as_string(),
                            _ => return Err(DecodeError::BadDict { at }),
                        };
                        let val = if kv.len() == 1 { kv.items.pop().unwrap() } else { Value::List(kv) };
                        d.push((key, val));
                    }
                    Value::Dict(d)
                } else {
                    Value::List(self.list(t & tag::UNIT_MASK, depth + 1, at)?)
                }
            }
            code => return Err(DecodeError::UnknownTag { code, at }),
        })
    }

    fn list(&mut self, spec: i32, depth: usize, at: usize) -> Result<Bottle, DecodeError> {
        if depth > self.limits.max_depth {
            return Err(DecodeError::TooDeep { limit: self.limits.max_depth });
        }
        if spec != 0 && !is_known_primitive(spec) {
            return Err(DecodeError::UnknownTag { code: tag::LIST + spec, at });
        }
        let n = self.c.len()?;
        // Capacity bounded by what the remaining bytes could hold, never by `n` alone.
        let per = if spec == 0 { 4 } else { min_item_size(spec) };
        let mut items = Vec::with_capacity(n.min(self.c.remaining() / per));
        for _ in 0..n {
            let t = if spec == 0 { self.c.i32()? } else { spec };
            items.push(self.value(t, depth)?);
            self.check_size()?;
        }
        // An unspecialised list of items that would specialise is kept so (thrift writers).
        Ok(Bottle { items, plain: spec == 0 })
    }
}

/// The length of the top-level Bottle at the start of `bytes`, walked without building it:
/// no allocation, linear in the bytes. Mirrors [`decode_bottle`]'s grammar and bounds
/// (strings' UTF-8 is left to the decoder). What a reader uses to find where a reply ends.
pub(crate) fn measure_bottle(bytes: &[u8], limits: &Limits) -> Result<usize, DecodeError> {
    let mut c = Cursor::new(bytes);
    let t = c.i32()?;
    if t & tag::LIST == 0 {
        return Err(DecodeError::NotAList { code: t });
    }
    skip_list(&mut c, t & tag::UNIT_MASK, 1, limits)?;
    Ok(c.pos)
}

fn skip_list(c: &mut Cursor<'_>, spec: i32, depth: usize, limits: &Limits) -> Result<(), DecodeError> {
    if depth > limits.max_depth {
        return Err(DecodeError::TooDeep { limit: limits.max_depth });
    }
    if spec != 0 && !is_known_primitive(spec) {
        return Err(DecodeError::UnknownTag { code: tag::LIST + spec, at: c.pos });
    }
    let n = c.len()?;
    for _ in 0..n {
        let t = if spec == 0 { c.i32()? } else { spec };
        skip_value(c, t, depth, limits)?;
        if c.pos > limits.max_bytes {
            return Err(DecodeError::TooLarge { limit: limits.max_bytes });
        }
    }
    Ok(())
}

fn skip_value(c: &mut Cursor<'_>, t: i32, depth: usize, limits: &Limits) -> Result<(), DecodeError> {
    let at = c.pos;
    match t {
        tag::INT8 => c.take(1).map(drop),
        tag::INT16 => c.take(2).map(drop),
        tag::INT32 | tag::VOCAB32 | tag::FLOAT32 => c.take(4).map(drop),
        tag::INT64 | tag::FLOAT64 => c.take(8).map(drop),
        tag::STRING | tag::BLOB => {
            let n = c.len()?;
            if n > limits.max_bytes {
                return Err(DecodeError::TooLarge { limit: limits.max_bytes });
            }
            c.take(n).map(drop)
        }
        t if t & tag::GROUP_MASK != 0 => {
            if t & tag::DICT != 0 {
                let inner = c.i32()?;
                if inner & tag::LIST == 0 {
                    return Err(DecodeError::NotAList { code: inner });
                }
                skip_list(c, inner & tag::UNIT_MASK, depth + 1, limits)
            } else {
                skip_list(c, t & tag::UNIT_MASK, depth + 1, limits)
            }
        }
        code => Err(DecodeError::UnknownTag { code, at }),
    }
}

/// Decodes a top-level Bottle (tag, count, items) from the start of `bytes`.
pub(crate) fn decode_bottle(bytes: &[u8], limits: &Limits) -> Result<(Bottle, usize), DecodeError> {
    let mut d = Decoder { c: Cursor::new(bytes), limits };
    let t = d.c.i32()?;
    if t & tag::LIST == 0 {
        return Err(DecodeError::NotAList { code: t });
    }
    // YARP masks the top-level tag to its unit bits.
    let b = d.list(t & tag::UNIT_MASK, 1, 0)?;
    d.check_size()?;
    Ok((b, d.c.pos))
}
