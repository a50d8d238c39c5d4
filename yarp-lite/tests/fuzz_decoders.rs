//! Random and truncated bytes into every decoder: typed errors, never a panic, never an
//! allocation beyond the configured limit (counts and lengths are checked against the bytes
//! present before anything is reserved).

use proptest::prelude::*;
use yarp_lite::bottle::Limits;
use yarp_lite::wire;
use yarp_lite::{Bottle, Value};

fn arb_value() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        any::<i8>().prop_map(Value::Int8),
        any::<i16>().prop_map(Value::Int16),
        any::<i32>().prop_map(Value::Int32),
        any::<i64>().prop_map(Value::Int64),
        any::<f64>().prop_filter("nan", |x| !x.is_nan()).prop_map(Value::Float64),
        any::<f32>().prop_filter("nan", |x| !x.is_nan()).prop_map(Value::Float32),
        "[a-z]{1,4}".prop_map(|s| Value::Vocab(yarp_lite::vocab(&s))),
        ".{0,12}".prop_map(Value::String),
        proptest::collection::vec(any::<u8>(), 0..16).prop_map(Value::Blob),
    ];
    leaf.prop_recursive(4, 64, 8, |inner| {
        proptest::collection::vec(inner, 0..8).prop_map(|v| Value::List(Bottle::from_values(v)))
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, .. ProptestConfig::default() })]

    /// The walker finds the length the decoder finds, Property lists included, and every
    /// strict prefix is incomplete.
    #[test]
    fn measuring_agrees_with_decoding(
        items in proptest::collection::vec(arb_value(), 0..8),
        dict in proptest::collection::vec(("[a-z]{1,4}", arb_value()), 0..3),
        junk in any::<u8>(),
    ) {
        let mut items = items;
        items.push(Value::Dict(dict));
        let mut bytes = Bottle::from_values(items).encode();
        let len = bytes.len();
        bytes.push(junk);
        let lim = Limits::default();
        prop_assert_eq!(Bottle::measure_prefix(&bytes, &lim).unwrap(), len);
        prop_assert_eq!(Bottle::decode_prefix(&bytes, &lim).unwrap().1, len);
        for n in [0, len / 3, len / 2, len - 1] {
            prop_assert_eq!(Bottle::measure_prefix(&bytes[..n], &lim).err(), Some(yarp_lite::DecodeError::Incomplete));
        }
    }

    /// On any bytes the walker never panics, and where the decoder succeeds it agrees.
    #[test]
    fn measuring_takes_any_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..256)) {
        let lim = Limits { max_bytes: 1 << 12, max_depth: 8 };
        let m = Bottle::measure_prefix(&bytes, &lim);
        if let Ok((_, n)) = Bottle::decode_prefix(&bytes, &lim) {
            prop_assert_eq!(m.ok(), Some(n));
        }
    }

    #[test]
    fn binary_round_trips(items in proptest::collection::vec(arb_value(), 0..10)) {
        let b = Bottle::from_values(items);
        let bytes = b.encode();
        prop_assert_eq!(Bottle::decode(&bytes).unwrap(), b.clone());
        // every strict prefix is Incomplete, never a wrong Bottle
        for n in [0, bytes.len() / 3, bytes.len() / 2, bytes.len().saturating_sub(1)] {
            if n < bytes.len() {
                prop_assert!(Bottle::decode_prefix(&bytes[..n], &Limits::default()).is_err());
            }
        }
    }

    #[test]
    fn text_round_trips_without_floats_drifting(items in proptest::collection::vec(arb_value(), 0..10)) {
        let b = Bottle::from_values(items);
        let t = b.to_text();
        let back = Bottle::from_text(&t).unwrap();
        // text is type-faithful for what text can express: print again gives the same line
        prop_assert_eq!(back.to_text(), t);
    }

    #[test]
    fn random_bytes_never_panic_any_decoder(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        let lim = Limits { max_bytes: 4096, max_depth: 16 };
        let _ = Bottle::decode_prefix(&bytes, &lim);
        let _ = yarp_lite::serde::from_bytes::<Vec<f64>>(&bytes);
        let _ = yarp_lite::serde::from_bytes::<(i32, String, Vec<Vec<u8>>)>(&bytes);
        let _ = yarp_lite::serde::from_bytes::<Value>(&bytes);
        let _ = wire::decode_frame(&bytes, 4096);
        let _ = wire::decode_binary_name(&bytes);
        let _ = wire::decode_command(&bytes);
        let _ = wire::decode_text_bottle(&bytes, 4096);
        // The recorded-traffic readers, on bytes after a valid header and on bytes alone.
        let mut stream = wire::ya_number(7).to_vec();
        stream.extend_from_slice(&bytes);
        for b in [&bytes[..], &stream[..]] {
            let total: usize = wire::recorded_client_messages(b).iter().map(|(_, p)| p.len()).sum();
            prop_assert!(total <= b.len());
            let total: usize = wire::recorded_server_replies(b).iter().map(|p| p.len()).sum();
            prop_assert!(total <= b.len());
        }
        if let Ok(Some((d, n))) = wire::decode_shm_descriptor(&bytes) {
            prop_assert!(n <= bytes.len() && d.path.len() <= wire::MAX_SHM_PATH);
        }
        if bytes.len() >= 16 {
            let word = u64::from_le_bytes(bytes[..8].try_into().unwrap());
            let pos = u64::from_le_bytes(bytes[8..16].try_into().unwrap()) as usize;
            if let Ok(wire::RingRecord::Frame(len)) = wire::decode_ring_record(word, pos, 1 << 20, 4096) {
                prop_assert!(len <= 4096 && pos + wire::RING_RECORD_HEADER + len <= 1 << 20);
            }
        }
        if let Ok(s) = std::str::from_utf8(&bytes) {
            let _ = Bottle::from_text(s);
        }
    }

    #[test]
    fn mutated_valid_bottles_never_panic(items in proptest::collection::vec(arb_value(), 1..6), flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..6)) {
        let mut bytes = Bottle::from_values(items).encode();
        for (i, x) in flips {
            let n = bytes.len();
            bytes[i % n] = x;
        }
        let _ = Bottle::decode(&bytes);
        let _ = yarp_lite::serde::from_bytes::<Value>(&bytes);
    }

    #[test]
    fn shm_descriptors_round_trip_and_truncations_ask_for_more(
        capacity in any::<u64>(),
        token in any::<[u8; 16]>(),
        path in "[a-z/_-]{1,256}",
    ) {
        let d = wire::ShmDescriptor { capacity, token, path };
        let mut b = Vec::new();
        wire::encode_shm_descriptor(&d, &mut b);
        prop_assert_eq!(wire::decode_shm_descriptor(&b).unwrap(), Some((d, b.len())));
        for cut in 0..b.len() {
            prop_assert_eq!(wire::decode_shm_descriptor(&b[..cut]).unwrap(), None);
        }
    }
}
