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
//!
//! Where things are: the errors and the special types ([`Blob`], [`Vocab`], the bool
//! encodings) in `types`, the serializer in `ser`, the deserializer in `de`, and serde for
//! [`Bottle`](crate::Bottle) and [`Value`](crate::Value) themselves in `dynamic`.

mod de;
mod dynamic;
mod ser;
mod types;

pub use de::{from_bytes, from_bytes_in_place, from_bytes_with_limits, from_text};
pub use ser::{to_bytes, to_bytes_into, to_text, ListSer, MapSer};
pub use types::{bool_int32, bool_vocab, Blob, SerdeError};
