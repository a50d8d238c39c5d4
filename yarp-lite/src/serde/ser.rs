//! The serializer: a value written straight as a Bottle's binary form.

use super::types::{Result, SerdeError, VOCAB_TOKEN};
use crate::bottle::binary::{min_item_size, put_i32};
use crate::bottle::{tag, Vocab};
use serde::ser::{self, Serialize};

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
