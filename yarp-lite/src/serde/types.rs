//! The errors of typed encoding and decoding, and the types with a special encoding.

use crate::bottle::{tag, DecodeError, Vocab};
use serde::de::{self, Visitor};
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

pub(super) type Result<T> = std::result::Result<T, SerdeError>;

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

pub(super) fn type_tag_mismatch(found: i32) -> String {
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
