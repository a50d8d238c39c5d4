//! The deserializer: a value read straight from a Bottle's binary form.

use super::types::{type_tag_mismatch, Result, SerdeError, VOCAB_TOKEN};
use crate::bottle::binary::{min_item_size, Cursor};
use crate::bottle::{tag, DecodeError, Limits, Vocab};
use serde::de::{self, DeserializeSeed, IntoDeserializer, Visitor};

/// Decodes a `T` from one Bottle filling `bytes` exactly.
pub fn from_bytes<'de, T: de::Deserialize<'de>>(bytes: &'de [u8]) -> Result<T> {
    from_bytes_with_limits(bytes, &Limits::default())
}

/// [`from_bytes`] with explicit decoding limits.
pub fn from_bytes_with_limits<'de, T: de::Deserialize<'de>>(bytes: &'de [u8], limits: &Limits) -> Result<T> {
    let mut r = Reader { c: Cursor::new(bytes), depth: 0, limits: *limits };
    let v = T::deserialize(TopDe { r: &mut r })?;
    r.finish()?;
    Ok(v)
}

/// Decodes into an existing value, reusing its allocations where the type supports it
/// (`Vec`s keep their capacity): the zero-allocation read path for fixed-size messages.
pub fn from_bytes_in_place<'de, T: de::Deserialize<'de>>(bytes: &'de [u8], place: &mut T) -> Result<()> {
    let mut r = Reader { c: Cursor::new(bytes), depth: 0, limits: Limits::default() };
    T::deserialize_in_place(TopDe { r: &mut r }, place)?;
    r.finish()
}

/// Decodes a `T` from the text form of a Bottle (what `yarp write` users type).
pub fn from_text<T: de::DeserializeOwned>(text: &str) -> Result<T> {
    let b = crate::Bottle::from_text(text).map_err(|e| SerdeError::Custom(e.to_string()))?;
    from_bytes(&b.encode())
}

struct Reader<'de> {
    c: Cursor<'de>,
    depth: usize,
    limits: Limits,
}

impl<'de> Reader<'de> {
    fn finish(&self) -> Result<()> {
        if self.c.pos != self.c.buf.len() {
            return Err(DecodeError::TrailingBytes { at: self.c.pos, len: self.c.buf.len() }.into());
        }
        Ok(())
    }

    fn bytes(&mut self) -> Result<&'de [u8]> {
        let n = self.c.len()?;
        if n > self.limits.max_bytes {
            return Err(DecodeError::TooLarge { limit: self.limits.max_bytes }.into());
        }
        Ok(self.c.take(n)?)
    }

    /// Reads an integer payload of primitive tag `t`.
    fn int(&mut self, t: i32) -> Result<i64> {
        Ok(match t {
            tag::INT8 => self.c.take(1)?[0] as i8 as i64,
            tag::INT16 => i16::from_le_bytes(self.c.take(2)?.try_into().unwrap()) as i64,
            tag::INT32 => self.c.i32()? as i64,
            tag::INT64 => i64::from_le_bytes(self.c.take(8)?.try_into().unwrap()),
            t => return Err(SerdeError::TypeMismatch { expected: "an integer", found: type_tag_mismatch(t) }),
        })
    }

    fn float(&mut self, t: i32) -> Result<f64> {
        Ok(match t {
            tag::FLOAT32 => f32::from_le_bytes(self.c.take(4)?.try_into().unwrap()) as f64,
            tag::FLOAT64 => f64::from_le_bytes(self.c.take(8)?.try_into().unwrap()),
            tag::INT8 | tag::INT16 | tag::INT32 | tag::INT64 => self.int(t)? as f64,
            t => return Err(SerdeError::TypeMismatch { expected: "a number", found: type_tag_mismatch(t) }),
        })
    }

    /// Opens the list whose tag `t` was just read, runs `f` over (specialisation, count), and
    /// checks the nesting bound on the way in.
    fn list<R>(&mut self, t: i32, f: impl FnOnce(&mut Self, i32, usize) -> Result<R>) -> Result<R> {
        if t & tag::LIST == 0 {
            return Err(SerdeError::TypeMismatch { expected: "a list", found: type_tag_mismatch(t) });
        }
        let t = if t & tag::DICT != 0 {
            // A dict is followed by a complete Bottle of (key value) lists.
            let inner = self.c.i32()?;
            if inner & tag::LIST == 0 {
                return Err(DecodeError::NotAList { code: inner }.into());
            }
            inner & !tag::DICT
        } else {
            t
        };
        self.depth += 1;
        if self.depth > self.limits.max_depth {
            return Err(DecodeError::TooDeep { limit: self.limits.max_depth }.into());
        }
        let spec = t & tag::UNIT_MASK;
        let n = self.c.len()?;
        // A count larger than the remaining bytes could hold cannot be satisfied.
        let per = if spec == 0 { 4 } else { min_item_size(spec) };
        if n > self.c.remaining() / per {
            return Err(DecodeError::Incomplete.into());
        }
        let out = f(self, spec, n);
        self.depth -= 1;
        out
    }
}

/// The top-level Bottle: a list; scalars travel as one-item Bottles.
struct TopDe<'a, 'de> {
    r: &'a mut Reader<'de>,
}

impl<'a, 'de> TopDe<'a, 'de> {
    fn list_item(self) -> Result<ItemDe<'a, 'de>> {
        let t = self.r.c.i32()?;
        if t & tag::LIST == 0 {
            return Err(DecodeError::NotAList { code: t }.into());
        }
        Ok(ItemDe { r: self.r, t })
    }

    /// Unwraps the one item of a scalar message and hands it to `f`.
    fn single<R>(self, f: impl FnOnce(ItemDe<'_, 'de>) -> Result<R>) -> Result<R> {
        let item = self.list_item()?;
        let t = item.t;
        item.r.list(t, |r, spec, n| {
            if n != 1 {
                return Err(SerdeError::TypeMismatch { expected: "a Bottle of one item", found: format!("{n} items") });
            }
            let t = if spec == 0 { r.c.i32()? } else { spec };
            f(ItemDe { r, t })
        })
    }
}

macro_rules! top_single {
    ($($m:ident),*) => {$(
        fn $m<V: Visitor<'de>>(self, v: V) -> Result<V::Value> { self.single(|i| i.$m(v)) }
    )*};
}

macro_rules! top_list {
    ($($m:ident),*) => {$(
        fn $m<V: Visitor<'de>>(self, v: V) -> Result<V::Value> { self.list_item()?.$m(v) }
    )*};
}

impl<'de> de::Deserializer<'de> for TopDe<'_, 'de> {
    type Error = SerdeError;

    top_single!(
        deserialize_bool,
        deserialize_i8,
        deserialize_i16,
        deserialize_i32,
        deserialize_i64,
        deserialize_u8,
        deserialize_u16,
        deserialize_u32,
        deserialize_u64,
        deserialize_f32,
        deserialize_f64,
        deserialize_char,
        deserialize_str,
        deserialize_string,
        deserialize_bytes,
        deserialize_byte_buf,
        deserialize_identifier
    );
    top_list!(
        deserialize_any,
        deserialize_option,
        deserialize_unit,
        deserialize_seq,
        deserialize_map,
        deserialize_ignored_any
    );

    fn deserialize_unit_struct<V: Visitor<'de>>(self, _: &'static str, v: V) -> Result<V::Value> {
        self.deserialize_unit(v)
    }
    fn deserialize_newtype_struct<V: Visitor<'de>>(self, name: &'static str, v: V) -> Result<V::Value> {
        if name == VOCAB_TOKEN {
            return self.single(|i| i.deserialize_newtype_struct(name, v));
        }
        v.visit_newtype_struct(self)
    }
    fn deserialize_tuple<V: Visitor<'de>>(self, _: usize, v: V) -> Result<V::Value> {
        self.deserialize_seq(v)
    }
    fn deserialize_tuple_struct<V: Visitor<'de>>(self, _: &'static str, _: usize, v: V) -> Result<V::Value> {
        self.deserialize_seq(v)
    }
    fn deserialize_struct<V: Visitor<'de>>(
        self,
        _: &'static str,
        _: &'static [&'static str],
        v: V,
    ) -> Result<V::Value> {
        self.deserialize_seq(v)
    }
    fn deserialize_enum<V: Visitor<'de>>(
        self,
        name: &'static str,
        variants: &'static [&'static str],
        v: V,
    ) -> Result<V::Value> {
        // At the top an enum is always the list `(Name fields...)`.
        self.list_item()?.deserialize_enum(name, variants, v)
    }
}

/// One item whose tag `t` has been read; its payload comes next.
struct ItemDe<'a, 'de> {
    r: &'a mut Reader<'de>,
    t: i32,
}

impl<'de> ItemDe<'_, 'de> {
    fn mismatch(&self, expected: &'static str) -> SerdeError {
        SerdeError::TypeMismatch { expected, found: type_tag_mismatch(self.t) }
    }

    fn int_in<T: TryFrom<i64>>(self, ty: &'static str) -> Result<T> {
        let x = self.r.int(self.t)?;
        T::try_from(x).map_err(|_| SerdeError::OutOfRange { value: x.to_string(), ty })
    }

    fn string(self) -> Result<&'de str> {
        match self.t {
            tag::STRING => {
                let at = self.r.c.pos;
                let b = self.r.bytes()?;
                std::str::from_utf8(b).map_err(|_| DecodeError::InvalidUtf8 { at }.into())
            }
            _ => Err(self.mismatch("a string")),
        }
    }

    fn seq<V: Visitor<'de>>(self, v: V) -> Result<V::Value> {
        let t = self.t;
        self.r.list(t, |r, spec, left| {
            let mut acc = SeqAccess { r, spec, left };
            let out = v.visit_seq(&mut acc)?;
            acc.done()?;
            Ok(out)
        })
    }
}

impl<'de> de::Deserializer<'de> for ItemDe<'_, 'de> {
    type Error = SerdeError;

    fn deserialize_any<V: Visitor<'de>>(self, v: V) -> Result<V::Value> {
        match self.t {
            tag::INT8 => v.visit_i8(self.r.int(tag::INT8)? as i8),
            tag::INT16 => v.visit_i16(self.r.int(tag::INT16)? as i16),
            tag::INT32 => v.visit_i32(self.r.int(tag::INT32)? as i32),
            tag::INT64 => v.visit_i64(self.r.int(tag::INT64)?),
            tag::FLOAT32 => v.visit_f32(self.r.float(tag::FLOAT32)? as f32),
            tag::FLOAT64 => v.visit_f64(self.r.float(tag::FLOAT64)?),
            tag::VOCAB32 => {
                let x = self.r.c.i32()? as u32;
                v.visit_newtype_struct(x.into_deserializer())
            }
            tag::STRING => v.visit_borrowed_str(self.string()?),
            tag::BLOB => v.visit_borrowed_bytes(self.r.bytes()?),
            t if t & tag::DICT != 0 => self.deserialize_map(v),
            t if t & tag::LIST != 0 => self.seq(v),
            t => Err(DecodeError::UnknownTag { code: t, at: self.r.c.pos }.into()),
        }
    }

    fn deserialize_bool<V: Visitor<'de>>(self, v: V) -> Result<V::Value> {
        match self.t {
            tag::VOCAB32 => {
                let x = Vocab(self.r.c.i32()? as u32);
                if x == Vocab::new("ok") || x == Vocab::TRUE {
                    v.visit_bool(true)
                } else if x == Vocab::new("fail") || x == Vocab::FALSE {
                    v.visit_bool(false)
                } else {
                    Err(SerdeError::TypeMismatch { expected: "a bool ([ok] or [fail])", found: format!("{x:?}") })
                }
            }
            tag::INT8 | tag::INT16 | tag::INT32 | tag::INT64 => match self.r.int(self.t)? {
                0 => v.visit_bool(false),
                1 => v.visit_bool(true),
                x => Err(SerdeError::OutOfRange { value: x.to_string(), ty: "bool" }),
            },
            _ => Err(self.mismatch("a bool")),
        }
    }
    fn deserialize_i8<V: Visitor<'de>>(self, v: V) -> Result<V::Value> {
        v.visit_i8(self.int_in("i8")?)
    }
    fn deserialize_i16<V: Visitor<'de>>(self, v: V) -> Result<V::Value> {
        v.visit_i16(self.int_in("i16")?)
    }
    fn deserialize_i32<V: Visitor<'de>>(self, v: V) -> Result<V::Value> {
        v.visit_i32(self.int_in("i32")?)
    }
    fn deserialize_i64<V: Visitor<'de>>(self, v: V) -> Result<V::Value> {
        v.visit_i64(self.int_in("i64")?)
    }
    fn deserialize_u8<V: Visitor<'de>>(self, v: V) -> Result<V::Value> {
        v.visit_u8(self.int_in("u8")?)
    }
    fn deserialize_u16<V: Visitor<'de>>(self, v: V) -> Result<V::Value> {
        v.visit_u16(self.int_in("u16")?)
    }
    fn deserialize_u32<V: Visitor<'de>>(self, v: V) -> Result<V::Value> {
        if self.t == tag::VOCAB32 {
            return v.visit_u32(self.r.c.i32()? as u32);
        }
        v.visit_u32(self.int_in("u32")?)
    }
    fn deserialize_u64<V: Visitor<'de>>(self, v: V) -> Result<V::Value> {
        v.visit_u64(self.int_in("u64")?)
    }
    fn deserialize_f32<V: Visitor<'de>>(self, v: V) -> Result<V::Value> {
        let t = self.t;
        v.visit_f32(self.r.float(t)? as f32)
    }
    fn deserialize_f64<V: Visitor<'de>>(self, v: V) -> Result<V::Value> {
        let t = self.t;
        v.visit_f64(self.r.float(t)?)
    }
    fn deserialize_char<V: Visitor<'de>>(self, v: V) -> Result<V::Value> {
        let s = self.string()?;
        let mut it = s.chars();
        match (it.next(), it.next()) {
            (Some(c), None) => v.visit_char(c),
            _ => Err(SerdeError::TypeMismatch { expected: "a one-character string", found: format!("{s:?}") }),
        }
    }
    fn deserialize_str<V: Visitor<'de>>(self, v: V) -> Result<V::Value> {
        if self.t == tag::VOCAB32 {
            // Words in commands are often vocabs: read them as their text.
            let x = Vocab(self.r.c.i32()? as u32);
            return v.visit_string(x.as_string());
        }
        v.visit_borrowed_str(self.string()?)
    }
    fn deserialize_string<V: Visitor<'de>>(self, v: V) -> Result<V::Value> {
        self.deserialize_str(v)
    }
    fn deserialize_bytes<V: Visitor<'de>>(self, v: V) -> Result<V::Value> {
        match self.t {
            tag::BLOB | tag::STRING => v.visit_borrowed_bytes(self.r.bytes()?),
            _ => Err(self.mismatch("a blob")),
        }
    }
    fn deserialize_byte_buf<V: Visitor<'de>>(self, v: V) -> Result<V::Value> {
        self.deserialize_bytes(v)
    }
    fn deserialize_option<V: Visitor<'de>>(self, v: V) -> Result<V::Value> {
        let t = self.t;
        self.r.list(t, |r, spec, n| match n {
            0 => v.visit_none(),
            1 => {
                let t = if spec == 0 { r.c.i32()? } else { spec };
                v.visit_some(ItemDe { r, t })
            }
            n => Err(SerdeError::TypeMismatch { expected: "an option: () or (x)", found: format!("{n} items") }),
        })
    }
    fn deserialize_unit<V: Visitor<'de>>(self, v: V) -> Result<V::Value> {
        let t = self.t;
        self.r.list(t, |_, _, n| if n != 0 { Err(SerdeError::TrailingItems(n)) } else { v.visit_unit() })
    }
    fn deserialize_unit_struct<V: Visitor<'de>>(self, _: &'static str, v: V) -> Result<V::Value> {
        self.deserialize_unit(v)
    }
    fn deserialize_newtype_struct<V: Visitor<'de>>(self, name: &'static str, v: V) -> Result<V::Value> {
        if name == VOCAB_TOKEN {
            return match self.t {
                tag::VOCAB32 => v.visit_u32(self.r.c.i32()? as u32),
                tag::STRING => v.visit_str(self.string()?),
                _ => Err(self.mismatch("a vocab")),
            };
        }
        v.visit_newtype_struct(self)
    }
    fn deserialize_seq<V: Visitor<'de>>(self, v: V) -> Result<V::Value> {
        self.seq(v)
    }
    fn deserialize_tuple<V: Visitor<'de>>(self, _: usize, v: V) -> Result<V::Value> {
        self.seq(v)
    }
    fn deserialize_tuple_struct<V: Visitor<'de>>(self, _: &'static str, _: usize, v: V) -> Result<V::Value> {
        self.seq(v)
    }
    fn deserialize_map<V: Visitor<'de>>(self, v: V) -> Result<V::Value> {
        let t = self.t;
        self.r.list(t, |r, spec, left| {
            let mut acc = MapAccess { r, spec, left, value_tag: 0 };
            let out = v.visit_map(&mut acc)?;
            if acc.left != 0 {
                return Err(SerdeError::TrailingItems(acc.left));
            }
            Ok(out)
        })
    }
    fn deserialize_struct<V: Visitor<'de>>(
        self,
        _: &'static str,
        _: &'static [&'static str],
        v: V,
    ) -> Result<V::Value> {
        self.seq(v)
    }
    fn deserialize_enum<V: Visitor<'de>>(self, _: &'static str, _: &'static [&'static str], v: V) -> Result<V::Value> {
        match self.t {
            tag::STRING | tag::VOCAB32 => v.visit_enum(UnitEnum { de: self }),
            t if t & tag::LIST != 0 => self.r.list(t, |r, spec, left| {
                if left == 0 {
                    return Err(SerdeError::TypeMismatch { expected: "an enum variant", found: "()".into() });
                }
                v.visit_enum(SeqAccess { r, spec, left })
            }),
            _ => Err(self.mismatch("an enum variant")),
        }
    }
    fn deserialize_identifier<V: Visitor<'de>>(self, v: V) -> Result<V::Value> {
        self.deserialize_str(v)
    }
    fn deserialize_ignored_any<V: Visitor<'de>>(self, v: V) -> Result<V::Value> {
        self.deserialize_any(v)
    }
}

struct SeqAccess<'a, 'de> {
    r: &'a mut Reader<'de>,
    spec: i32,
    left: usize,
}

impl<'de> SeqAccess<'_, 'de> {
    fn next_item(&mut self) -> Result<Option<ItemDe<'_, 'de>>> {
        if self.left == 0 {
            return Ok(None);
        }
        self.left -= 1;
        let t = if self.spec == 0 { self.r.c.i32()? } else { self.spec };
        Ok(Some(ItemDe { r: self.r, t }))
    }

    fn done(&self) -> Result<()> {
        if self.left != 0 {
            return Err(SerdeError::TrailingItems(self.left));
        }
        Ok(())
    }
}

impl<'de> de::SeqAccess<'de> for SeqAccess<'_, 'de> {
    type Error = SerdeError;
    fn next_element_seed<T: DeserializeSeed<'de>>(&mut self, seed: T) -> Result<Option<T::Value>> {
        match self.next_item()? {
            None => Ok(None),
            Some(item) => seed.deserialize(item).map(Some),
        }
    }
    fn size_hint(&self) -> Option<usize> {
        Some(self.left)
    }
}

struct MapAccess<'a, 'de> {
    r: &'a mut Reader<'de>,
    spec: i32,
    left: usize,
    /// Tag of the pending value: the pair's specialisation, or 0 when each item is tagged.
    value_tag: i32,
}

impl<'de> de::MapAccess<'de> for MapAccess<'_, 'de> {
    type Error = SerdeError;
    fn next_key_seed<K: DeserializeSeed<'de>>(&mut self, seed: K) -> Result<Option<K::Value>> {
        if self.left == 0 {
            return Ok(None);
        }
        self.left -= 1;
        let t = if self.spec == 0 { self.r.c.i32()? } else { self.spec };
        if t & tag::LIST == 0 {
            return Err(SerdeError::TypeMismatch { expected: "a (key value) pair", found: type_tag_mismatch(t) });
        }
        let spec = t & tag::UNIT_MASK;
        let n = self.r.c.len()?;
        if n != 2 {
            return Err(SerdeError::TypeMismatch { expected: "a (key value) pair", found: format!("{n} items") });
        }
        let kt = if spec == 0 { self.r.c.i32()? } else { spec };
        self.value_tag = spec;
        seed.deserialize(ItemDe { r: self.r, t: kt }).map(Some)
    }
    fn next_value_seed<V: DeserializeSeed<'de>>(&mut self, seed: V) -> Result<V::Value> {
        let t = if self.value_tag == 0 { self.r.c.i32()? } else { self.value_tag };
        seed.deserialize(ItemDe { r: self.r, t })
    }
}

struct UnitEnum<'a, 'de> {
    de: ItemDe<'a, 'de>,
}

impl<'de> de::EnumAccess<'de> for UnitEnum<'_, 'de> {
    type Error = SerdeError;
    type Variant = UnitOnly;
    fn variant_seed<V: DeserializeSeed<'de>>(self, seed: V) -> Result<(V::Value, UnitOnly)> {
        Ok((seed.deserialize(self.de)?, UnitOnly))
    }
}

struct UnitOnly;

impl<'de> de::VariantAccess<'de> for UnitOnly {
    type Error = SerdeError;
    fn unit_variant(self) -> Result<()> {
        Ok(())
    }
    fn newtype_variant_seed<T: DeserializeSeed<'de>>(self, _: T) -> Result<T::Value> {
        Err(SerdeError::TypeMismatch { expected: "(Variant value)", found: "a bare variant name".into() })
    }
    fn tuple_variant<V: Visitor<'de>>(self, _: usize, _: V) -> Result<V::Value> {
        Err(SerdeError::TypeMismatch { expected: "(Variant fields...)", found: "a bare variant name".into() })
    }
    fn struct_variant<V: Visitor<'de>>(self, _: &'static [&'static str], _: V) -> Result<V::Value> {
        Err(SerdeError::TypeMismatch { expected: "(Variant fields...)", found: "a bare variant name".into() })
    }
}

/// An enum as a list `(Name fields...)`: the list's items, the name first.
impl<'a, 'de> de::EnumAccess<'de> for SeqAccess<'a, 'de> {
    type Error = SerdeError;
    type Variant = SeqAccess<'a, 'de>;
    fn variant_seed<V: DeserializeSeed<'de>>(mut self, seed: V) -> Result<(V::Value, Self::Variant)> {
        let item =
            self.next_item()?.ok_or(SerdeError::TypeMismatch { expected: "a variant name", found: "()".into() })?;
        let name = seed.deserialize(item)?;
        Ok((name, self))
    }
}

impl<'de> de::VariantAccess<'de> for SeqAccess<'_, 'de> {
    type Error = SerdeError;
    fn unit_variant(self) -> Result<()> {
        self.done()
    }
    fn newtype_variant_seed<T: DeserializeSeed<'de>>(mut self, seed: T) -> Result<T::Value> {
        let item = self
            .next_item()?
            .ok_or(SerdeError::TypeMismatch { expected: "(Variant value)", found: "(Variant)".into() })?;
        let v = seed.deserialize(item)?;
        self.done()?;
        Ok(v)
    }
    fn tuple_variant<V: Visitor<'de>>(mut self, _: usize, v: V) -> Result<V::Value> {
        let out = v.visit_seq(&mut self)?;
        self.done()?;
        Ok(out)
    }
    fn struct_variant<V: Visitor<'de>>(self, _: &'static [&'static str], v: V) -> Result<V::Value> {
        self.tuple_variant(0, v)
    }
}
