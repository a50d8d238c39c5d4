//! Typed messages through serde: the documented mapping, YARP-compatible layouts.

use serde::{Deserialize, Serialize};
use yarp_lite::serde::{from_bytes, from_bytes_in_place, to_bytes, to_text, Blob, SerdeError};
use yarp_lite::{vocab, Bottle, Vocab};

#[derive(Serialize, Deserialize, Debug, PartialEq, Clone)]
struct JointData {
    position: Vec<f64>,
    position_valid: bool,
    modes: Vec<Vocab>,
    name: String,
    count: i32,
    maybe: Option<f64>,
}

#[derive(Serialize, Deserialize, Debug, PartialEq)]
enum Cmd {
    Stop,
    Pos(i32, f64),
    Gains { kp: f64, kd: f64 },
}

#[test]
fn vec_f64_is_a_yarp_sig_vector() {
    let v = vec![1.5f64, 2.0];
    let b = to_bytes(&v).unwrap();
    let mut expect = vec![0x0a, 0x01, 0, 0, 2, 0, 0, 0];
    expect.extend_from_slice(&1.5f64.to_le_bytes());
    expect.extend_from_slice(&2.0f64.to_le_bytes());
    assert_eq!(b, expect);
    assert_eq!(from_bytes::<Vec<f64>>(&b).unwrap(), v);
}

#[test]
fn structs_are_positional_lists_with_thrift_bools() {
    let j = JointData {
        position: vec![0.1, 0.2],
        position_valid: true,
        modes: vec![vocab("pos"), vocab("torq")],
        name: "l_leg".into(),
        count: 7,
        maybe: None,
    };
    let bytes = to_bytes(&j).unwrap();
    assert_eq!(
        Bottle::decode(&bytes).unwrap().to_text(),
        "(0.100000000000000005551 0.200000000000000011102) [ok] ([pos] [torq]) l_leg 7 ()"
    );
    assert_eq!(from_bytes::<JointData>(&bytes).unwrap(), j);
    // and it reads from what a user types
    let t: JointData = yarp_lite::serde::from_text("(1 2) [fail] ([vel]) x 3 (2.5)").unwrap();
    assert_eq!(t.position, vec![1.0, 2.0]);
    assert!(!t.position_valid);
    assert_eq!(t.maybe, Some(2.5));
}

#[test]
fn enums_scalars_maps_and_blobs() {
    assert_eq!(to_text(&Cmd::Stop).unwrap(), "Stop");
    assert_eq!(to_text(&Cmd::Pos(3, 10.0)).unwrap(), "Pos 3 10.0");
    for c in [Cmd::Stop, Cmd::Pos(3, 10.0), Cmd::Gains { kp: 1.0, kd: 0.1 }] {
        assert_eq!(from_bytes::<Cmd>(&to_bytes(&c).unwrap()).unwrap(), c);
    }
    assert_eq!(to_text(&1.5f64).unwrap(), "1.5");
    assert_eq!(from_bytes::<f64>(&to_bytes(&1.5f64).unwrap()).unwrap(), 1.5);
    let m: std::collections::BTreeMap<String, i32> = [("a".to_string(), 1), ("b".to_string(), 2)].into();
    assert_eq!(to_text(&m).unwrap(), "(a 1) (b 2)");
    assert_eq!(from_bytes::<std::collections::BTreeMap<String, i32>>(&to_bytes(&m).unwrap()).unwrap(), m);
    let blob = Blob(vec![1, 2, 255]);
    assert_eq!(to_text(&blob).unwrap(), "{1 2 255}");
    assert_eq!(from_bytes::<Blob>(&to_bytes(&blob).unwrap()).unwrap(), blob);
}

#[test]
fn type_errors_are_typed_and_name_what_was_wrong() {
    let b = to_bytes(&("x", 1)).unwrap();
    let e = from_bytes::<(f64, f64)>(&b).unwrap_err();
    assert!(matches!(e, SerdeError::TypeMismatch { expected: "a number", .. }), "{e}");
    let e = from_bytes::<(i8,)>(&to_bytes(&(1000,)).unwrap()).unwrap_err();
    assert!(matches!(e, SerdeError::OutOfRange { .. }), "{e}");
    let e = from_bytes::<(i32,)>(&to_bytes(&(1, 2)).unwrap()).unwrap_err();
    assert!(e.to_string().contains("unread"), "{e}");
}

#[test]
fn in_place_decoding_reuses_capacity() {
    let src = vec![0.5f64; 23];
    let bytes = to_bytes(&src).unwrap();
    let mut dst: Vec<f64> = Vec::with_capacity(23);
    let p = dst.as_ptr();
    for _ in 0..10 {
        from_bytes_in_place(&bytes, &mut dst).unwrap();
    }
    assert_eq!(dst, src);
    assert_eq!(dst.as_ptr(), p, "no reallocation");
}

#[test]
fn bools_go_on_the_wire_in_the_encoding_their_context_wants() {
    use yarp_lite::{BoolEncoding, Value};
    #[derive(serde::Serialize, serde::Deserialize, Debug, PartialEq)]
    struct Flags {
        thrift: bool,
        #[serde(with = "yarp_lite::serde::bool_int32")]
        device: bool,
        #[serde(with = "yarp_lite::serde::bool_vocab")]
        property: bool,
    }
    let f = Flags { thrift: true, device: true, property: false };
    let bytes = to_bytes(&f).unwrap();
    let b = Bottle::decode(&bytes).unwrap();
    assert_eq!(b.get(0), Some(&Value::Vocab(vocab("ok"))));
    assert_eq!(b.get(1), Some(&Value::Int32(1)));
    assert_eq!(b.get(2), Some(&Value::Vocab(Vocab::FALSE)));
    assert_eq!(b.to_text(), "[ok] 1 false");
    assert_eq!(from_bytes::<Flags>(&bytes).unwrap(), f);
    // Each encoding by hand, and every one reads back as a bool.
    for enc in [BoolEncoding::Int32, BoolEncoding::OkFail, BoolEncoding::Vocab] {
        for x in [true, false] {
            assert_eq!(Value::from_bool(x, enc).as_bool(), Some(x), "{enc:?} {x}");
        }
    }
    assert_eq!(Bottle::new().with_bool(true, BoolEncoding::Vocab).to_text(), "true");
    assert_eq!(Bottle::new().with_bool(false, BoolEncoding::OkFail).to_text(), "[fail]");
    assert_eq!(Bottle::new().with_bool(true, BoolEncoding::Int32).to_text(), "1");
    assert_eq!(Value::Int32(2).as_bool(), None);
    assert_eq!(Value::Vocab(vocab("torq")).as_bool(), None);
}
