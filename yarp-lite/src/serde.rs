//! Typed messages: any `Serialize`/`Deserialize` type travels as a YARP Bottle.
//!
//! The serializer writes YARP's binary Bottle bytes directly and the deserializer reads them
//! directly: no intermediate [`Bottle`](crate::Bottle) tree is built, so a fixed-size message
//! costs no heap allocation once its buffer exists ([`from_bytes_in_place`] reuses a `Vec`'s
//! capacity).
//!
//! # Mapping
//!
//! | Rust | Bottle |
//! |---|---|
//! | `i8`, `i16`, `i32`, `i64` | int8, int16, int32, int64 |
//! | `u8`, `u16` | int32; `u32`, `u64` → int64 (a `u64` above `i64::MAX` is an error) |
//! | `f32`, `f64` | float32, float64 (readers also accept any integer) |
//! | `bool` | vocab `[ok]` / `[fail]`, as YARP's thrift types (readers also accept `true`/`false` vocabs and 0/1); a field marked `#[serde(with = "yarp_lite::serde::bool_int32")]` is int32 0/1 (device RPC), `bool_vocab` the `'1'`/0 vocab (see [`BoolEncoding`](crate::BoolEncoding)) |
//! | `char`, `&str`, `String` | string |
//! | [`Blob`] (or any `serialize_bytes`) | blob |
//! | [`Vocab`] | vocab32 |
//! | `Vec<T>`, slices, arrays, tuples, tuple structs | list; specialised (`256 + tag`) when every item has the same primitive type, so `Vec<f64>` is a `yarp::sig::Vector` |
//! | struct | list of the field values in declaration order (positional, as YARP thrift structs: names are not on the wire) |
//! | `Option<T>` | `()` for `None`, `(x)` for `Some(x)` |
//! | `()`, unit struct | `()` |
//! | newtype struct | its content |
//! | map | list of `(key value)` lists (what YARP's `Bottle::find` and `Property` read) |
//! | enum | unit variant: the variant name as a string; other variants: `(Name fields...)` |
//!
//! A message is always a list on the wire. A type that maps to a list (struct, sequence, tuple,
//! map, non-unit enum variant) **is** the message's top-level list; any other value is sent as a
//! one-item Bottle, e.g. `1.5_f64` as `(1.5)`. Enums at the top level are the list
//! `(Name fields...)`, which makes commands such as `set pos 3 10.0` natural to model.

use crate::bottle::binary::{min_item_size, put_i32, Cursor};
use crate::bottle::{tag, DecodeError, Limits, Vocab};
use serde::de::{self, DeserializeSeed, IntoDeserializer, Visitor};
use serde::ser::{self, Serialize};
use std::fmt::Display;

/// Errors from typed (serde) encoding and decoding.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SerdeError {
    /// A message from the type's own `Serialize`/`Deserialize` implementation.
    #[error("{0}")]
    Custom(String),
    /// The bytes are not a valid Bottle.
    #[error(transparent)]
    Decode(#[from] DecodeError),
    /// The Bottle is valid but has the wrong type at some place.
    #[error("expected {expected}, found {found}")]
    TypeMismatch {
        /// What the Rust type wanted.
        expected: &'static str,
        /// What the Bottle held.
        found: String,
    },
    /// A number does not fit the Rust type.
    #[error("value {value} out of range for {ty}")]
    OutOfRange {
        /// The value.
        value: String,
        /// The Rust type.
        ty: &'static str,
    },
    /// A list had more items than the type reads.
    #[error("{0} unread items left in a list")]
    TrailingItems(usize),
    /// Too many items for one Bottle count (i32).
    #[error("sequence too long for a Bottle")]
    TooLong,
}

impl ser::Error for SerdeError {
    fn custom<T: Display>(msg: T) -> Self {
        SerdeError::Custom(msg.to_string())
    }
}

impl de::Error for SerdeError {
    fn custom<T: Display>(msg: T) -> Self {
        SerdeError::Custom(msg.to_string())
    }
}

type Result<T> = std::result::Result<T, SerdeError>;

pub(crate) const VOCAB_TOKEN: &str = "$yarp_lite::Vocab";

/// A byte blob that serializes as a YARP blob (not as a list of ints).
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct Blob(pub Vec<u8>);

impl Serialize for Blob {
    fn serialize<S: ser::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_bytes(&self.0)
    }
}

impl<'de> de::Deserialize<'de> for Blob {
    fn deserialize<D: de::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Blob;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a blob")
            }
            fn visit_bytes<E: de::Error>(self, v: &[u8]) -> std::result::Result<Blob, E> {
                Ok(Blob(v.to_vec()))
            }
            fn visit_byte_buf<E: de::Error>(self, v: Vec<u8>) -> std::result::Result<Blob, E> {
                Ok(Blob(v))
            }
        }
        d.deserialize_byte_buf(V)
    }
}

impl Serialize for Vocab {
    fn serialize<S: ser::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_newtype_struct(VOCAB_TOKEN, &self.0)
    }
}

impl<'de> de::Deserialize<'de> for Vocab {
    fn deserialize<D: de::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Vocab;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a vocab")
            }
            fn visit_newtype_struct<D: de::Deserializer<'de>>(self, d: D) -> std::result::Result<Vocab, D::Error> {
                u32::deserialize(d).map(Vocab)
            }
            fn visit_u32<E: de::Error>(self, v: u32) -> std::result::Result<Vocab, E> {
                Ok(Vocab(v))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> std::result::Result<Vocab, E> {
                Ok(Vocab::new(v))
            }
        }
        use de::Deserialize;
        d.deserialize_newtype_struct(VOCAB_TOKEN, V)
    }
}

/// A `bool` field as int32 1/0, how device RPC carries flags (see
/// [`BoolEncoding::Int32`](crate::BoolEncoding::Int32)): `#[serde(with =
/// "yarp_lite::serde::bool_int32")]`. Reading accepts every encoding of a bool.
pub mod bool_int32 {
    /// Writes `b` as int32 1 or 0.
    pub fn serialize<S: serde::Serializer>(b: &bool, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_i32(*b as i32)
    }
    /// Reads a bool in any of YARP's encodings.
    pub fn deserialize<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<bool, D::Error> {
        <bool as serde::Deserialize>::deserialize(d)
    }
}

/// A `bool` field as the vocab `'1'`/0 (printed `true`/`false`), how YARP's `Value(bool)`
/// writes it (see [`BoolEncoding::Vocab`](crate::BoolEncoding::Vocab)): `#[serde(with =
/// "yarp_lite::serde::bool_vocab")]`. Reading accepts every encoding of a bool.
pub mod bool_vocab {
    use crate::Vocab;
    /// Writes `b` as the vocab `'1'` or 0.
    pub fn serialize<S: serde::Serializer>(b: &bool, s: S) -> std::result::Result<S::Ok, S::Error> {
        serde::Serialize::serialize(&if *b { Vocab::TRUE } else { Vocab::FALSE }, s)
    }
    /// Reads a bool in any of YARP's encodings.
    pub fn deserialize<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<bool, D::Error> {
        <bool as serde::Deserialize>::deserialize(d)
    }
}

// ---------------------------------------------------------------------------------------------
// Serialization

/// Encodes `value` as a Bottle, appending to `out` (which keeps its capacity across calls).
pub fn to_bytes_into<T: Serialize + ?Sized>(value: &T, out: &mut Vec<u8>) -> Result<()> {
    value.serialize(TopSer { out })
}

/// Encodes `value` as a Bottle.
pub fn to_bytes<T: Serialize + ?Sized>(value: &T) -> Result<Vec<u8>> {
    let mut out = Vec::with_capacity(64);
    to_bytes_into(value, &mut out)?;
    Ok(out)
}

/// Encodes `value` and returns the Bottle text form (what `yarp read` would print).
pub fn to_text<T: Serialize + ?Sized>(value: &T) -> Result<String> {
    let b = to_bytes(value)?;
    Ok(crate::Bottle::decode(&b)?.to_text())
}

/// Writes one item: its tag, then its payload.
struct ItemSer<'a> {
    out: &'a mut Vec<u8>,
}

/// Collects the items of one list; specialises it at the end when they share a primitive tag.
pub struct ListSer<'a> {
    out: &'a mut Vec<u8>,
    tag_pos: usize,
    count: usize,
    common: Option<i32>,
    mixed: bool,
}

impl<'a> ListSer<'a> {
    fn begin(out: &'a mut Vec<u8>) -> Self {
        let tag_pos = out.len();
        put_i32(out, tag::LIST);
        put_i32(out, 0);
        ListSer { out, tag_pos, count: 0, common: None, mixed: false }
    }

    fn item<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<()> {
        let at = self.out.len();
        v.serialize(ItemSer { out: self.out })?;
        let t = i32::from_le_bytes(self.out[at..at + 4].try_into().unwrap());
        match self.common {
            None => self.common = Some(t),
            Some(c) if c != t => self.mixed = true,
            _ => {}
        }
        self.count += 1;
        Ok(())
    }

    fn finish(self) -> Result<()> {
        let count = i32::try_from(self.count).map_err(|_| SerdeError::TooLong)?;
        let p = self.tag_pos;
        self.out[p + 4..p + 8].copy_from_slice(&count.to_le_bytes());
        let Some(t) = self.common else { return Ok(()) };
        if self.mixed || t & tag::GROUP_MASK != 0 {
            return Ok(());
        }
        // Every item is `tag + payload` with the same primitive tag: drop the per-item tags.
        self.out[p..p + 4].copy_from_slice(&(tag::LIST + t).to_le_bytes());
        let mut read = p + 8;
        let mut write = p + 8;
        let end = self.out.len();
        while read < end {
            read += 4;
            let n = match t {
                tag::STRING | tag::BLOB => {
                    4 + i32::from_le_bytes(self.out[read..read + 4].try_into().unwrap()) as usize
                }
                t => min_item_size(t),
            };
            self.out.copy_within(read..read + n, write);
            read += n;
            write += n;
        }
        self.out.truncate(write);
        Ok(())
    }
}

macro_rules! list_impls {
    ($($tr:ident :: $m:ident),*) => {$(
        impl ser::$tr for ListSer<'_> {
            type Ok = ();
            type Error = SerdeError;
            fn $m<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<()> { self.item(v) }
            fn end(self) -> Result<()> { self.finish() }
        }
    )*};
}
list_impls!(
    SerializeSeq::serialize_element,
    SerializeTuple::serialize_element,
    SerializeTupleStruct::serialize_field,
    SerializeTupleVariant::serialize_field
);

impl ser::SerializeStruct for ListSer<'_> {
    type Ok = ();
    type Error = SerdeError;
    fn serialize_field<T: Serialize + ?Sized>(&mut self, _k: &'static str, v: &T) -> Result<()> {
        self.item(v)
    }
    fn end(self) -> Result<()> {
        self.finish()
    }
}

impl ser::SerializeStructVariant for ListSer<'_> {
    type Ok = ();
    type Error = SerdeError;
    fn serialize_field<T: Serialize + ?Sized>(&mut self, _k: &'static str, v: &T) -> Result<()> {
        self.item(v)
    }
    fn end(self) -> Result<()> {
        self.finish()
    }
}

/// A map: a list of `(key value)` lists.
pub struct MapSer<'a> {
    list: ListSer<'a>,
    /// Where the open pair starts, and its key's tag.
    pair: Option<(usize, i32)>,
}

impl ser::SerializeMap for MapSer<'_> {
    type Ok = ();
    type Error = SerdeError;
    fn serialize_key<T: Serialize + ?Sized>(&mut self, k: &T) -> Result<()> {
        let out = &mut *self.list.out;
        let pair_pos = out.len();
        put_i32(out, tag::LIST);
        put_i32(out, 0);
        let at = out.len();
        k.serialize(ItemSer { out: &mut *out })?;
        let kt = i32::from_le_bytes(out[at..at + 4].try_into().unwrap());
        self.pair = Some((pair_pos, kt));
        Ok(())
    }
    fn serialize_value<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<()> {
        let (pair_pos, kt) = self.pair.take().ok_or_else(|| SerdeError::Custom("map value without key".into()))?;
        let out = &mut *self.list.out;
        let at = out.len();
        v.serialize(ItemSer { out: &mut *out })?;
        let vt = i32::from_le_bytes(out[at..at + 4].try_into().unwrap());
        ListSer { out, tag_pos: pair_pos, count: 2, common: Some(kt), mixed: kt != vt }.finish()?;
        self.list.count += 1;
        self.list.common = Some(tag::LIST);
        Ok(())
    }
    fn end(self) -> Result<()> {
        self.list.finish()
    }
}

fn type_tag_mismatch(found: i32) -> String {
    match found {
        tag::INT8 => "int8".into(),
        tag::INT16 => "int16".into(),
        tag::INT32 => "int32".into(),
        tag::INT64 => "int64".into(),
        tag::FLOAT32 => "float32".into(),
        tag::FLOAT64 => "float64".into(),
        tag::VOCAB32 => "vocab".into(),
        tag::STRING => "string".into(),
        tag::BLOB => "blob".into(),
        t if t & tag::DICT != 0 => "dict".into(),
        t if t & tag::LIST != 0 => "list".into(),
        t => format!("tag {t}"),
    }
}

impl<'a> ser::Serializer for ItemSer<'a> {
    type Ok = ();
    type Error = SerdeError;
    type SerializeSeq = ListSer<'a>;
    type SerializeTuple = ListSer<'a>;
    type SerializeTupleStruct = ListSer<'a>;
    type SerializeTupleVariant = ListSer<'a>;
    type SerializeMap = MapSer<'a>;
    type SerializeStruct = ListSer<'a>;
    type SerializeStructVariant = ListSer<'a>;

    fn serialize_bool(self, v: bool) -> Result<()> {
        put_i32(self.out, tag::VOCAB32);
        self.out.extend_from_slice(&Vocab::new(if v { "ok" } else { "fail" }).0.to_le_bytes());
        Ok(())
    }
    fn serialize_i8(self, v: i8) -> Result<()> {
        put_i32(self.out, tag::INT8);
        self.out.push(v as u8);
        Ok(())
    }
    fn serialize_i16(self, v: i16) -> Result<()> {
        put_i32(self.out, tag::INT16);
        self.out.extend_from_slice(&v.to_le_bytes());
        Ok(())
    }
    fn serialize_i32(self, v: i32) -> Result<()> {
        put_i32(self.out, tag::INT32);
        put_i32(self.out, v);
        Ok(())
    }
    fn serialize_i64(self, v: i64) -> Result<()> {
        put_i32(self.out, tag::INT64);
        self.out.extend_from_slice(&v.to_le_bytes());
        Ok(())
    }
    fn serialize_u8(self, v: u8) -> Result<()> {
        self.serialize_i32(v as i32)
    }
    fn serialize_u16(self, v: u16) -> Result<()> {
        self.serialize_i32(v as i32)
    }
    fn serialize_u32(self, v: u32) -> Result<()> {
        self.serialize_i64(v as i64)
    }
    fn serialize_u64(self, v: u64) -> Result<()> {
        let x = i64::try_from(v).map_err(|_| SerdeError::OutOfRange { value: v.to_string(), ty: "int64" })?;
        self.serialize_i64(x)
    }
    fn serialize_f32(self, v: f32) -> Result<()> {
        put_i32(self.out, tag::FLOAT32);
        self.out.extend_from_slice(&v.to_le_bytes());
        Ok(())
    }
    fn serialize_f64(self, v: f64) -> Result<()> {
        put_i32(self.out, tag::FLOAT64);
        self.out.extend_from_slice(&v.to_le_bytes());
        Ok(())
    }
    fn serialize_char(self, v: char) -> Result<()> {
        let mut b = [0u8; 4];
        self.serialize_str(v.encode_utf8(&mut b))
    }
    fn serialize_str(self, v: &str) -> Result<()> {
        put_i32(self.out, tag::STRING);
        put_i32(self.out, i32::try_from(v.len()).map_err(|_| SerdeError::TooLong)?);
        self.out.extend_from_slice(v.as_bytes());
        Ok(())
    }
    fn serialize_bytes(self, v: &[u8]) -> Result<()> {
        put_i32(self.out, tag::BLOB);
        put_i32(self.out, i32::try_from(v.len()).map_err(|_| SerdeError::TooLong)?);
        self.out.extend_from_slice(v);
        Ok(())
    }
    fn serialize_none(self) -> Result<()> {
        ListSer::begin(self.out).finish()
    }
    fn serialize_some<T: Serialize + ?Sized>(self, v: &T) -> Result<()> {
        let mut l = ListSer::begin(self.out);
        l.item(v)?;
        l.finish()
    }
    fn serialize_unit(self) -> Result<()> {
        self.serialize_none()
    }
    fn serialize_unit_struct(self, _: &'static str) -> Result<()> {
        self.serialize_none()
    }
    fn serialize_unit_variant(self, _: &'static str, _: u32, variant: &'static str) -> Result<()> {
        self.serialize_str(variant)
    }
    fn serialize_newtype_struct<T: Serialize + ?Sized>(self, name: &'static str, v: &T) -> Result<()> {
        if name == VOCAB_TOKEN {
            put_i32(self.out, tag::VOCAB32);
            let at = self.out.len();
            v.serialize(ItemSer { out: self.out })?;
            // The inner u32 was written as int64 (tag + 8 bytes); keep its low 4 bytes only.
            let x = i64::from_le_bytes(self.out[at + 4..at + 12].try_into().unwrap());
            self.out.truncate(at);
            self.out.extend_from_slice(&(x as u32).to_le_bytes());
            return Ok(());
        }
        v.serialize(self)
    }
    fn serialize_newtype_variant<T: Serialize + ?Sized>(
        self,
        _: &'static str,
        _: u32,
        variant: &'static str,
        v: &T,
    ) -> Result<()> {
        let mut l = ListSer::begin(self.out);
        l.item(variant)?;
        l.item(v)?;
        l.finish()
    }
    fn serialize_seq(self, _: Option<usize>) -> Result<ListSer<'a>> {
        // A nested list's item tag and a top-level list's tag sit in the same slot.
        Ok(ListSer::begin(self.out))
    }
    fn serialize_tuple(self, n: usize) -> Result<ListSer<'a>> {
        self.serialize_seq(Some(n))
    }
    fn serialize_tuple_struct(self, _: &'static str, n: usize) -> Result<ListSer<'a>> {
        self.serialize_seq(Some(n))
    }
    fn serialize_tuple_variant(self, _: &'static str, _: u32, variant: &'static str, n: usize) -> Result<ListSer<'a>> {
        let mut l = self.serialize_seq(Some(n + 1))?;
        l.item(variant)?;
        Ok(l)
    }
    fn serialize_map(self, n: Option<usize>) -> Result<MapSer<'a>> {
        Ok(MapSer { list: self.serialize_seq(n)?, pair: None })
    }
    fn serialize_struct(self, _: &'static str, n: usize) -> Result<ListSer<'a>> {
        self.serialize_seq(Some(n))
    }
    fn serialize_struct_variant(self, _: &'static str, _: u32, variant: &'static str, n: usize) -> Result<ListSer<'a>> {
        self.serialize_tuple_variant("", 0, variant, n)
    }
}

/// Serializer methods of [`TopSer`] that wrap a scalar into a one-item Bottle.
macro_rules! wrap_scalars {
    ($($m:ident: $t:ty),*) => {$(
        fn $m(self, v: $t) -> Result<()> {
            self.wrap(|s| ser::Serializer::$m(s, v))
        }
    )*};
}

/// The top of a message: lists are the message itself; other values become a one-item Bottle.
struct TopSer<'a> {
    out: &'a mut Vec<u8>,
}

impl TopSer<'_> {
    fn wrap<F: FnOnce(ItemSer<'_>) -> Result<()>>(self, f: F) -> Result<()> {
        let mut l = ListSer::begin(self.out);
        let at = l.out.len();
        f(ItemSer { out: l.out })?;
        let t = i32::from_le_bytes(l.out[at..at + 4].try_into().unwrap());
        l.common = Some(t);
        l.count = 1;
        l.finish()
    }
}

impl<'a> ser::Serializer for TopSer<'a> {
    type Ok = ();
    type Error = SerdeError;
    type SerializeSeq = ListSer<'a>;
    type SerializeTuple = ListSer<'a>;
    type SerializeTupleStruct = ListSer<'a>;
    type SerializeTupleVariant = ListSer<'a>;
    type SerializeMap = MapSer<'a>;
    type SerializeStruct = ListSer<'a>;
    type SerializeStructVariant = ListSer<'a>;

    wrap_scalars!(serialize_bool: bool, serialize_i8: i8, serialize_i16: i16, serialize_i32: i32,
        serialize_i64: i64, serialize_u8: u8, serialize_u16: u16, serialize_u32: u32, serialize_u64: u64,
        serialize_f32: f32, serialize_f64: f64, serialize_char: char, serialize_str: &str,
        serialize_bytes: &[u8]);
    fn serialize_none(self) -> Result<()> {
        ListSer::begin(self.out).finish()
    }
    fn serialize_some<T: Serialize + ?Sized>(self, v: &T) -> Result<()> {
        let mut l = ListSer::begin(self.out);
        l.item(v)?;
        l.finish()
    }
    fn serialize_unit(self) -> Result<()> {
        self.serialize_none()
    }
    fn serialize_unit_struct(self, _: &'static str) -> Result<()> {
        self.serialize_none()
    }
    fn serialize_unit_variant(self, _: &'static str, _: u32, variant: &'static str) -> Result<()> {
        self.serialize_str(variant)
    }
    fn serialize_newtype_struct<T: Serialize + ?Sized>(self, name: &'static str, v: &T) -> Result<()> {
        if name == VOCAB_TOKEN {
            return self.wrap(|s| ser::Serializer::serialize_newtype_struct(s, name, v));
        }
        v.serialize(self)
    }
    fn serialize_newtype_variant<T: Serialize + ?Sized>(
        self,
        _: &'static str,
        _: u32,
        variant: &'static str,
        v: &T,
    ) -> Result<()> {
        let mut l = ListSer::begin(self.out);
        l.item(variant)?;
        l.item(v)?;
        l.finish()
    }
    fn serialize_seq(self, _: Option<usize>) -> Result<ListSer<'a>> {
        Ok(ListSer::begin(self.out))
    }
    fn serialize_tuple(self, n: usize) -> Result<ListSer<'a>> {
        self.serialize_seq(Some(n))
    }
    fn serialize_tuple_struct(self, _: &'static str, n: usize) -> Result<ListSer<'a>> {
        self.serialize_seq(Some(n))
    }
    fn serialize_tuple_variant(self, _: &'static str, _: u32, variant: &'static str, n: usize) -> Result<ListSer<'a>> {
        let mut l = self.serialize_seq(Some(n + 1))?;
        l.item(variant)?;
        Ok(l)
    }
    fn serialize_map(self, n: Option<usize>) -> Result<MapSer<'a>> {
        Ok(MapSer { list: self.serialize_seq(n)?, pair: None })
    }
    fn serialize_struct(self, _: &'static str, n: usize) -> Result<ListSer<'a>> {
        self.serialize_seq(Some(n))
    }
    fn serialize_struct_variant(self, _: &'static str, _: u32, variant: &'static str, n: usize) -> Result<ListSer<'a>> {
        self.serialize_tuple_variant("", 0, variant, n)
    }
}

// ---------------------------------------------------------------------------------------------
// Deserialization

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

// ---------------------------------------------------------------------------------------------
// Serde for the dynamic types, so a Bottle or Value can sit inside a typed message.

impl Serialize for crate::Value {
    fn serialize<S: ser::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        use crate::Value::*;
        use ser::SerializeMap;
        match self {
            Int8(x) => s.serialize_i8(*x),
            Int16(x) => s.serialize_i16(*x),
            Int32(x) => s.serialize_i32(*x),
            Int64(x) => s.serialize_i64(*x),
            Float32(x) => s.serialize_f32(*x),
            Float64(x) => s.serialize_f64(*x),
            Vocab(v) => v.serialize(s),
            String(x) => s.serialize_str(x),
            Blob(b) => s.serialize_bytes(b),
            List(b) => b.serialize(s),
            Dict(d) => {
                let mut m = s.serialize_map(Some(d.len()))?;
                for (k, v) in d {
                    m.serialize_entry(k, v)?;
                }
                m.end()
            }
        }
    }
}

impl Serialize for crate::Bottle {
    fn serialize<S: ser::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        use ser::SerializeSeq;
        let mut seq = s.serialize_seq(Some(self.len()))?;
        for v in self.iter() {
            seq.serialize_element(v)?;
        }
        seq.end()
    }
}

struct ValueVisitor;

impl<'de> Visitor<'de> for ValueVisitor {
    type Value = crate::Value;
    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a Bottle value")
    }
    fn visit_bool<E: de::Error>(self, v: bool) -> std::result::Result<crate::Value, E> {
        // A bool from another format (JSON, say) becomes what YARP's `Value(bool)` is.
        Ok(crate::Value::from_bool(v, crate::BoolEncoding::Vocab))
    }
    fn visit_i8<E: de::Error>(self, v: i8) -> std::result::Result<crate::Value, E> {
        Ok(crate::Value::Int8(v))
    }
    fn visit_i16<E: de::Error>(self, v: i16) -> std::result::Result<crate::Value, E> {
        Ok(crate::Value::Int16(v))
    }
    fn visit_i32<E: de::Error>(self, v: i32) -> std::result::Result<crate::Value, E> {
        Ok(crate::Value::Int32(v))
    }
    fn visit_i64<E: de::Error>(self, v: i64) -> std::result::Result<crate::Value, E> {
        Ok(crate::Value::Int64(v))
    }
    fn visit_u64<E: de::Error>(self, v: u64) -> std::result::Result<crate::Value, E> {
        i64::try_from(v).map(crate::Value::Int64).map_err(|_| E::custom("u64 out of int64 range"))
    }
    fn visit_f32<E: de::Error>(self, v: f32) -> std::result::Result<crate::Value, E> {
        Ok(crate::Value::Float32(v))
    }
    fn visit_f64<E: de::Error>(self, v: f64) -> std::result::Result<crate::Value, E> {
        Ok(crate::Value::Float64(v))
    }
    fn visit_str<E: de::Error>(self, v: &str) -> std::result::Result<crate::Value, E> {
        Ok(crate::Value::String(v.to_owned()))
    }
    fn visit_bytes<E: de::Error>(self, v: &[u8]) -> std::result::Result<crate::Value, E> {
        Ok(crate::Value::Blob(v.to_vec()))
    }
    fn visit_unit<E: de::Error>(self) -> std::result::Result<crate::Value, E> {
        Ok(crate::Value::List(crate::Bottle::new()))
    }
    fn visit_newtype_struct<D: de::Deserializer<'de>>(self, d: D) -> std::result::Result<crate::Value, D::Error> {
        // Only vocabs reach here from this crate's deserializer.
        use de::Deserialize;
        u32::deserialize(d).map(|x| crate::Value::Vocab(Vocab(x)))
    }
    fn visit_seq<A: de::SeqAccess<'de>>(self, mut a: A) -> std::result::Result<crate::Value, A::Error> {
        let mut items = Vec::with_capacity(a.size_hint().unwrap_or(0).min(1024));
        while let Some(v) = a.next_element()? {
            items.push(v);
        }
        Ok(crate::Value::List(crate::Bottle::from_values(items)))
    }
    fn visit_map<A: de::MapAccess<'de>>(self, mut a: A) -> std::result::Result<crate::Value, A::Error> {
        let mut d = Vec::new();
        while let Some((k, v)) = a.next_entry::<String, crate::Value>()? {
            d.push((k, v));
        }
        Ok(crate::Value::Dict(d))
    }
}

impl<'de> de::Deserialize<'de> for crate::Value {
    fn deserialize<D: de::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        d.deserialize_any(ValueVisitor)
    }
}

impl<'de> de::Deserialize<'de> for crate::Bottle {
    fn deserialize<D: de::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        match d.deserialize_seq(ValueVisitor)? {
            crate::Value::List(b) => Ok(b),
            _ => Err(de::Error::custom("expected a list")),
        }
    }
}
