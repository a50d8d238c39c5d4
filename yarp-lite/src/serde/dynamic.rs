//! Serde for the dynamic types, so that a Bottle or a Value can sit inside a typed message.

use crate::bottle::Vocab;
use serde::de::{self, Visitor};
use serde::ser::{self, Serialize};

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
