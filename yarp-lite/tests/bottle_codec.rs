//! Bottle binary and text codecs against bytes recorded from real YARP 3.5 (`shared/yarp-captures`).

use yarp_lite::{bottle::Limits, vocab, Bottle, DecodeError, Value};

fn hex(s: &str) -> Vec<u8> {
    s.split_whitespace().map(|b| u8::from_str_radix(b, 16).unwrap()).collect()
}

/// `1 2.5 "hello" (3 4) [vocab]` as `yarp write` sent it (rw_tcp, message 1, after `~D`).
const MIXED: &str = "00 01 00 00 05 00 00 00 01 00 00 00 01 00 00 00 0a 00 00 00 00 00 00 00 00 00 04 40 \
    04 00 00 00 05 00 00 00 68 65 6c 6c 6f 01 01 00 00 02 00 00 00 03 00 00 00 04 00 00 00 09 00 00 00 76 6f 63 61";

#[test]
fn text_line_typed_by_a_user_encodes_like_yarp_write() {
    let b = Bottle::from_text("1 2.5 hello (3 4) [vocab]").unwrap();
    assert_eq!(b.encode(), hex(MIXED));
    assert_eq!(b.to_text(), "1 2.5 hello (3 4) [voca]");
}

#[test]
fn homogeneous_top_level_bottle_is_specialised() {
    // "hello world" became tag 260 = list of strings (rw_tcp, message 2).
    let b = Bottle::from_text("hello world").unwrap();
    assert_eq!(b.encode(), hex("04 01 00 00 02 00 00 00 05 00 00 00 68 65 6c 6c 6f 05 00 00 00 77 6f 72 6c 64"));
}

#[test]
fn admin_ver_reply_matches_capture() {
    let b = Bottle::new().with(vocab("ver")).with(1).with(2).with(3);
    assert_eq!(
        b.encode(),
        hex("00 01 00 00 04 00 00 00 09 00 00 00 76 65 72 00 01 00 00 00 01 00 00 00 01 00 00 00 02 00 00 00 01 00 00 00 03 00 00 00")
    );
}

#[test]
fn text_quoting_follows_yarp() {
    let b = Bottle::new().with("/r").with("hello").with("").with("true").with("a b").with("x\"y\n").with("_ok-1.2");
    assert_eq!(b.to_text(), r#""/r" hello "" "true" "a b" "x\"y\n" _ok-1.2"#);
    let back = Bottle::from_text(&b.to_text()).unwrap();
    assert_eq!(back, b);
}

#[test]
fn text_classifies_tokens_like_yarp() {
    let b = Bottle::from_text("1 -2 3000000000 0x10 1.5 1e3 .5 inf true false null [ok] {1 2 255} abc").unwrap();
    let expect = vec![
        Value::Int32(1),
        Value::Int32(-2),
        Value::Int64(3_000_000_000),
        Value::Int32(16),
        Value::Float64(1.5),
        Value::Float64(1000.0),
        Value::Float64(0.5),
        Value::Float64(f64::INFINITY),
        Value::Vocab(yarp_lite::Vocab::TRUE),
        Value::Vocab(yarp_lite::Vocab::FALSE),
        Value::Vocab(vocab("null")),
        Value::Vocab(vocab("ok")),
        Value::Blob(vec![1, 2, 255]),
        Value::String("abc".into()),
    ];
    assert_eq!(b.items(), &expect[..]);
    assert_eq!(b.to_text(), "1 -2 3000000000 16 1.5 1000.0 0.5 inf true false [null] [ok] {1 2 255} abc");
}

#[test]
fn dict_round_trips_in_yarp_property_layout() {
    let b = Bottle::new().with(Value::Dict(vec![("a".into(), Value::Int32(1)), ("b".into(), Value::Float64(2.0))]));
    let bytes = b.encode();
    // item tag 768, then a complete Bottle of (key value) lists.
    assert_eq!(&bytes[8..12], &768i32.to_le_bytes());
    assert_eq!(&bytes[12..16], &256i32.to_le_bytes());
    assert_eq!(Bottle::decode(&bytes).unwrap(), b);
    assert_eq!(b.to_text(), "((a 1) (b 2.0))");
}

#[test]
fn every_truncation_of_a_valid_bottle_is_incomplete() {
    let bytes = hex(MIXED);
    for n in 0..bytes.len() {
        assert_eq!(Bottle::decode_prefix(&bytes[..n], &Limits::default()), Err(DecodeError::Incomplete), "at {n}");
    }
}

#[test]
fn huge_counts_and_lengths_are_refused_without_allocating() {
    // A list claiming 2^31-1 items in 8 bytes, and a string claiming 2 GB.
    let l = hex("00 01 00 00 ff ff ff 7f");
    assert_eq!(Bottle::decode(&l), Err(DecodeError::Incomplete));
    let s = hex("00 01 00 00 01 00 00 00 04 00 00 00 ff ff ff 7f");
    let lim = Limits { max_bytes: 1024, max_depth: 8 };
    assert_eq!(Bottle::decode_prefix(&s, &lim), Err(DecodeError::TooLarge { limit: 1024 }));
    let neg = hex("00 01 00 00 01 00 00 00 04 00 00 00 ff ff ff ff");
    assert!(matches!(Bottle::decode(&neg), Err(DecodeError::NegativeLength { .. })));
}

#[test]
fn deep_nesting_is_bounded() {
    let mut b = hex("00 01 00 00 01 00 00 00");
    for _ in 0..100 {
        b.extend_from_slice(&hex("00 01 00 00 01 00 00 00"));
    }
    assert!(matches!(Bottle::decode_prefix(&b, &Limits::default()), Err(DecodeError::TooDeep { .. })));
    assert!(Bottle::from_text(&format!("{}{}", "(".repeat(200), ")".repeat(200))).is_err());
}

#[test]
fn unknown_tags_are_typed_errors() {
    let b = hex("00 01 00 00 01 00 00 00 63 00 00 00");
    assert!(matches!(Bottle::decode(&b), Err(DecodeError::UnknownTag { code: 99, .. })));
}
