//! Bottles: YARP's self-describing data container, with its binary and text codecs.
//!
//! A [`Bottle`] is a list of [`Value`]s. It travels on the wire in YARP's binary form
//! ([`Bottle::encode`] / [`Bottle::decode`]) or, on text carriers, in its text form
//! ([`Bottle::to_text`] / [`Bottle::from_text`]). Both are byte-identical with YARP 3.5: lists whose
//! items share one primitive type are written specialised (`256 + tag`, no per-item tags), floats
//! print with `%.21g` and always keep a `.` or an `e`, strings are quoted only when needed.
//!
//! Typed messages do not need a `Bottle` at all: [`crate::serde`] writes and reads any
//! `Serialize`/`Deserialize` type in the same wire format, without building a value tree.

pub(crate) mod binary;
mod text;
mod value;

pub use binary::{DecodeError, Limits};
pub use text::{TextBalance, TextError};
pub use value::{tag, vocab, BoolEncoding, Bottle, Value, Vocab};

use std::fmt;

impl Value {
    /// YARP's nested text form of this value (`[voc]`, `"quoted"`, `(list)`, `{1 2}`).
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        text::write_value(self, &mut s);
        s
    }
}

/// The codecs on a Bottle.
impl Bottle {
    /// Appends the binary encoding to `out` (no allocation beyond `out`'s growth).
    pub fn encode_into(&self, out: &mut Vec<u8>) {
        binary::encode_bottle(self, out, true);
    }
    /// The binary encoding.
    pub fn encode(&self) -> Vec<u8> {
        let mut v = Vec::with_capacity(64);
        self.encode_into(&mut v);
        v
    }
    /// Decodes one Bottle from the start of `bytes`; returns it and the bytes consumed.
    /// [`DecodeError::Incomplete`] means a prefix of a valid Bottle (read more and retry).
    pub fn decode_prefix(bytes: &[u8], limits: &Limits) -> Result<(Bottle, usize), DecodeError> {
        binary::decode_bottle(bytes, limits)
    }
    /// The length of the Bottle at the start of `bytes`, found by walking it without building
    /// it (no allocation): how a reader finds where a Bottle ends before it decodes it.
    /// [`DecodeError::Incomplete`] means a prefix of a valid Bottle. Strings' UTF-8 is left to
    /// the decoder.
    pub fn measure_prefix(bytes: &[u8], limits: &Limits) -> Result<usize, DecodeError> {
        binary::measure_bottle(bytes, limits)
    }
    /// Decodes a Bottle that must fill `bytes` exactly.
    pub fn decode(bytes: &[u8]) -> Result<Bottle, DecodeError> {
        let (b, n) = binary::decode_bottle(bytes, &Limits::default())?;
        if n != bytes.len() {
            return Err(DecodeError::TrailingBytes { at: n, len: bytes.len() });
        }
        Ok(b)
    }
    /// YARP's text form (`Bottle::toString`): items separated by one space.
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        text::write_items(self, &mut s);
        s
    }
    /// Parses YARP's text form (`Bottle::fromString`).
    pub fn from_text(s: &str) -> Result<Bottle, TextError> {
        text::parse(s)
    }
    /// True when `s` is a complete text Bottle (balanced brackets and quotes), YARP's
    /// `isComplete`: a line reader keeps reading lines until this holds.
    pub fn text_is_complete(s: &str) -> bool {
        text::is_complete(s)
    }
}

impl fmt::Display for Bottle {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.to_text())
    }
}

/// Formats a float as YARP does (`%.21g`, then `.0` if the result has neither `.` nor `e`).
pub fn format_float(x: f64) -> String {
    text::format_float(x)
}
