//! The values: [`Vocab`], [`Value`] and [`Bottle`], their constructors and accessors (the
//! codecs, `binary` and `text`, build on these).

use std::fmt;

/// Binary type tags of YARP's Bottle encoding (`yarp/os/Bottle.h`).
pub mod tag {
    /// 8-bit signed integer.
    pub const INT8: i32 = 32;
    /// 16-bit signed integer.
    pub const INT16: i32 = 64;
    /// 32-bit signed integer.
    pub const INT32: i32 = 1;
    /// 64-bit signed integer.
    pub const INT64: i32 = 1 + 16;
    /// Four-character code packed in 32 bits.
    pub const VOCAB32: i32 = 1 + 8;
    /// IEEE-754 single precision.
    pub const FLOAT32: i32 = 128;
    /// IEEE-754 double precision.
    pub const FLOAT64: i32 = 2 + 8;
    /// Length-prefixed string, no terminator.
    pub const STRING: i32 = 4;
    /// Length-prefixed byte blob.
    pub const BLOB: i32 = 4 + 8;
    /// List; `LIST + t` is a list whose items all have primitive tag `t`.
    pub const LIST: i32 = 256;
    /// Dictionary bit; a dict is tagged `LIST | DICT`.
    pub const DICT: i32 = 512;
    /// Bits that name a primitive type.
    pub const UNIT_MASK: i32 = INT8 | INT16 | INT32 | INT64 | FLOAT32 | FLOAT64 | VOCAB32 | STRING | BLOB;
    /// Bits that name a group (list or dict).
    pub const GROUP_MASK: i32 = LIST | DICT;
}

/// A vocabulary word: up to four ASCII characters packed first-character-lowest into 32 bits,
/// as YARP's `createVocab32`. Text form `[abcd]`; `0` prints `false` and `'1'` prints `true`.
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub struct Vocab(pub u32);

impl Vocab {
    /// Packs the first four bytes of `s` (longer words are truncated, as YARP does).
    pub const fn new(s: &str) -> Vocab {
        Vocab::from_bytes(s.as_bytes())
    }

    /// Packs the first four bytes of `b` (what YARP does with any bytes, text or not).
    pub const fn from_bytes(b: &[u8]) -> Vocab {
        let mut v = 0u32;
        let mut i = 0;
        while i < b.len() && i < 4 {
            v |= (b[i] as u32) << (8 * i);
            i += 1;
        }
        Vocab(v)
    }

    /// The vocab `'1'`, how YARP Bottles carry `true`.
    pub const TRUE: Vocab = Vocab(b'1' as u32);
    /// The vocab `0`, how YARP Bottles carry `false`.
    pub const FALSE: Vocab = Vocab(0);

    /// The characters of the word, stopping at the first NUL.
    pub fn as_string(&self) -> String {
        let mut s = String::with_capacity(4);
        for i in 0..4 {
            let c = ((self.0 >> (8 * i)) & 0xff) as u8;
            if c == 0 {
                break;
            }
            s.push(c as char);
        }
        s
    }
}

impl fmt::Debug for Vocab {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "[{}]", self.as_string())
    }
}

impl fmt::Display for Vocab {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.as_string())
    }
}

/// Shorthand for [`Vocab::new`].
pub const fn vocab(s: &str) -> Vocab {
    Vocab::new(s)
}

/// One item of a Bottle.
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    /// `int8` (tag 32).
    Int8(i8),
    /// `int16` (tag 64).
    Int16(i16),
    /// `int32` (tag 1): what text integers that fit 32 bits become.
    Int32(i32),
    /// `int64` (tag 17).
    Int64(i64),
    /// `float32` (tag 128).
    Float32(f32),
    /// `float64` (tag 10): what text numbers with `.` or `e` become.
    Float64(f64),
    /// `vocab32` (tag 9).
    Vocab(Vocab),
    /// `string` (tag 4).
    String(String),
    /// `blob` (tag 12).
    Blob(Vec<u8>),
    /// Nested list (tag 256, or 256 + item tag when specialised).
    List(Bottle),
    /// Dictionary (YARP `Property`, tag 768): ordered `(key value)` pairs.
    Dict(Vec<(String, Value)>),
}

impl Value {
    /// The binary tag this value is written with (lists include their specialisation).
    pub fn tag(&self) -> i32 {
        match self {
            Value::Int8(_) => tag::INT8,
            Value::Int16(_) => tag::INT16,
            Value::Int32(_) => tag::INT32,
            Value::Int64(_) => tag::INT64,
            Value::Float32(_) => tag::FLOAT32,
            Value::Float64(_) => tag::FLOAT64,
            Value::Vocab(_) => tag::VOCAB32,
            Value::String(_) => tag::STRING,
            Value::Blob(_) => tag::BLOB,
            Value::List(b) => tag::LIST + b.specialization(),
            Value::Dict(_) => tag::LIST | tag::DICT,
        }
    }

    /// `b` in the given encoding (see [`BoolEncoding`] for which context wants which).
    pub fn from_bool(b: bool, encoding: BoolEncoding) -> Value {
        match encoding {
            BoolEncoding::Int32 => Value::Int32(b as i32),
            BoolEncoding::OkFail => Value::Vocab(if b { Vocab::new("ok") } else { Vocab::new("fail") }),
            BoolEncoding::Vocab => Value::Vocab(if b { Vocab::TRUE } else { Vocab::FALSE }),
        }
    }

    /// The value as a `bool` in any of YARP's three encodings: an integer 0 or 1 (any width),
    /// `[ok]`/`[fail]`, or the vocab `'1'`/0. Anything else is `None`.
    pub fn as_bool(&self) -> Option<bool> {
        match self {
            Value::Vocab(v) if *v == Vocab::TRUE || *v == Vocab::new("ok") => Some(true),
            Value::Vocab(v) if *v == Vocab::FALSE || *v == Vocab::new("fail") => Some(false),
            _ => match self.as_i64() {
                Some(0) => Some(false),
                Some(1) => Some(true),
                _ => None,
            },
        }
    }

    /// The value as an `i64` if it is any integer type.
    pub fn as_i64(&self) -> Option<i64> {
        match *self {
            Value::Int8(x) => Some(x as i64),
            Value::Int16(x) => Some(x as i64),
            Value::Int32(x) => Some(x as i64),
            Value::Int64(x) => Some(x),
            _ => None,
        }
    }

    /// The value as an `i32` if it is an integer that fits.
    pub fn as_i32(&self) -> Option<i32> {
        self.as_i64().and_then(|x| i32::try_from(x).ok())
    }

    /// The value as an `f64` if it is numeric (integers convert).
    pub fn as_f64(&self) -> Option<f64> {
        match *self {
            Value::Float32(x) => Some(x as f64),
            Value::Float64(x) => Some(x),
            _ => self.as_i64().map(|x| x as f64),
        }
    }

    /// The string, if this is a string.
    pub fn as_str(&self) -> Option<&str> {
        match self {
            Value::String(s) => Some(s),
            _ => None,
        }
    }

    /// The vocab, if this is a vocab.
    pub fn as_vocab(&self) -> Option<Vocab> {
        match self {
            Value::Vocab(v) => Some(*v),
            _ => None,
        }
    }

    /// The nested list, if this is a list.
    pub fn as_list(&self) -> Option<&Bottle> {
        match self {
            Value::List(b) => Some(b),
            _ => None,
        }
    }

    /// The text of a string or of a vocab (how YARP's `asString` treats words in commands).
    pub fn as_word(&self) -> Option<String> {
        match self {
            Value::String(s) => Some(s.clone()),
            Value::Vocab(v) => Some(v.as_string()),
            _ => None,
        }
    }
}

macro_rules! value_from {
    ($($t:ty => $v:ident),*) => {$(
        impl From<$t> for Value { fn from(x: $t) -> Value { Value::$v(x) } }
    )*};
}
value_from!(i8 => Int8, i16 => Int16, i32 => Int32, i64 => Int64, f32 => Float32, f64 => Float64,
    Vocab => Vocab, String => String, Vec<u8> => Blob, Bottle => List);

impl From<&str> for Value {
    fn from(x: &str) -> Value {
        Value::String(x.to_owned())
    }
}

/// How a `bool` goes on the wire. YARP uses three conventions, each in its own context, and
/// a peer of one context does not read the others: a Rust `bool` therefore never becomes a
/// [`Value`] implicitly (there is no `From<bool>`); say which one with
/// [`Value::from_bool`] or [`Bottle::with_bool`]. Readers take all three
/// ([`Value::as_bool`]).
///
/// | context | encoding |
/// |---|---|
/// | device RPC (`controlBoard_nws_yarp` and friends: `[is]`/`[get]` replies, flags in commands) | [`BoolEncoding::Int32`] |
/// | thrift-style services (YARP's IDL, e.g. `multipleanalogsensorsserver`'s RPC) and `serde`'s `bool` | [`BoolEncoding::OkFail`] |
/// | hand-built Bottles and `Property` values (`Value(bool)` in YARP's C++) | [`BoolEncoding::Vocab`] |
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BoolEncoding {
    /// int32 1 or 0.
    Int32,
    /// The vocabs `[ok]` and `[fail]`.
    OkFail,
    /// The vocab `'1'` or 0, printed `true` / `false` ([`Vocab::TRUE`], [`Vocab::FALSE`]).
    Vocab,
}

/// A list of values: YARP's `yarp::os::Bottle`.
///
/// Equality compares the items only. A Bottle decoded from an unspecialised list (thrift
/// writers send lists of same-typed items so) remembers it and encodes unspecialised again,
/// byte for byte what it read, as YARP re-sends a Bottle it has read; changing its items
/// makes it choose afresh, as YARP's does.
#[derive(Clone, Debug, Default)]
pub struct Bottle {
    pub(super) items: Vec<Value>,
    /// Decoded from an unspecialised list and not changed since.
    pub(super) plain: bool,
}

/// The primitive tag every item shares, or 0 (the encoder's inner loop: kept apart so that
/// it stays small enough to inline).
#[inline]
fn common_tag(items: &[Value]) -> i32 {
    let Some((first, rest)) = items.split_first() else { return 0 };
    let t = first.tag();
    if t & tag::GROUP_MASK != 0 || !rest.iter().all(|v| v.tag() == t) {
        0
    } else {
        t
    }
}

impl PartialEq for Bottle {
    fn eq(&self, other: &Bottle) -> bool {
        self.items == other.items
    }
}

impl Bottle {
    /// An empty Bottle.
    pub fn new() -> Bottle {
        Bottle { items: Vec::new(), plain: false }
    }

    /// A Bottle holding `items`.
    pub fn from_values(items: Vec<Value>) -> Bottle {
        Bottle { items, plain: false }
    }

    /// A Bottle holding `items` that encodes as a plain list, each item with its own tag,
    /// even when they all share one type: what YARP's thrift-generated code writes
    /// (`writeListHeader`), e.g. `multipleanalogsensorsserver`'s metadata strings. Changing
    /// its items makes it choose again, as any Bottle does.
    pub fn plain_from_values(items: Vec<Value>) -> Bottle {
        Bottle { items, plain: true }
    }

    /// Appends a value.
    pub fn push(&mut self, v: impl Into<Value>) -> &mut Self {
        self.plain = false;
        self.items.push(v.into());
        self
    }

    /// Appends a `bool` in the given encoding (builder style; see [`BoolEncoding`]).
    pub fn with_bool(self, b: bool, encoding: BoolEncoding) -> Self {
        self.with(Value::from_bool(b, encoding))
    }

    /// Builder form of [`Bottle::push`].
    pub fn with(mut self, v: impl Into<Value>) -> Self {
        self.items.push(v.into());
        self
    }

    /// Number of items.
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// True when the Bottle has no items.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// The item at `i`.
    pub fn get(&self, i: usize) -> Option<&Value> {
        self.items.get(i)
    }

    /// All items.
    pub fn items(&self) -> &[Value] {
        &self.items
    }

    /// All items, mutably.
    pub fn items_mut(&mut self) -> &mut Vec<Value> {
        self.plain = false;
        &mut self.items
    }

    /// Iterates over the items.
    pub fn iter(&self) -> std::slice::Iter<'_, Value> {
        self.items.iter()
    }

    /// Removes all items, keeping the allocation.
    pub fn clear(&mut self) {
        self.plain = false;
        self.items.clear();
    }

    /// YARP's `find`: the value after the first item equal to `key` (as string or vocab), or in
    /// a nested `(key value)` list.
    pub fn find(&self, key: &str) -> Option<&Value> {
        for (i, v) in self.items.iter().enumerate() {
            if v.as_word().as_deref() == Some(key) {
                return self.items.get(i + 1);
            }
            if let Value::List(l) = v {
                if l.get(0).and_then(Value::as_word).as_deref() == Some(key) {
                    return l.get(1);
                }
            }
        }
        None
    }

    /// YARP's `findGroup`: the first nested list whose head is `key`.
    pub fn find_group(&self, key: &str) -> Option<&Bottle> {
        self.items.iter().find_map(|v| match v {
            Value::List(l) if l.get(0).and_then(Value::as_word).as_deref() == Some(key) => Some(l),
            _ => None,
        })
    }

    /// The common primitive tag of all items (YARP's `subCoder`), or 0 when mixed, empty,
    /// made of lists, or decoded from an unspecialised list and not changed since.
    #[inline]
    pub fn specialization(&self) -> i32 {
        if self.plain {
            0
        } else {
            common_tag(&self.items)
        }
    }
}

impl FromIterator<Value> for Bottle {
    fn from_iter<I: IntoIterator<Item = Value>>(iter: I) -> Self {
        Bottle { items: iter.into_iter().collect(), plain: false }
    }
}

impl<'a> IntoIterator for &'a Bottle {
    type Item = &'a Value;
    type IntoIter = std::slice::Iter<'a, Value>;
    fn into_iter(self) -> Self::IntoIter {
        self.items.iter()
    }
}
