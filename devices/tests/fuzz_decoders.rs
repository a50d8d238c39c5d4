//! Property tests of every decoder of bytes from the network in `devices::proto`: arbitrary
//! bytes, and valid messages cut or with one byte changed, give an error or a value, never a
//! panic or an allocation sized by an unchecked length; valid messages round-trip.

use devices::proto::clock::ClockRequest;
use devices::proto::controlboard::{decode_state_vector, CommandKind, JointData, StreamCommand};
use devices::proto::sensors::{parse_metadata, Measurement, SensorData};
use proptest::prelude::*;
use yarp_lite::Bottle;

fn joint_data(n: usize, seed: f64) -> JointData {
    let mut d = JointData::with_axes(n);
    for (k, (v, ok)) in d.floats.iter_mut().enumerate() {
        for (j, x) in v.iter_mut().enumerate() {
            *x = seed * (k as f64 + 1.0) - j as f64;
        }
        *ok = k % 2 == 0;
    }
    d.control_modes.0.iter_mut().for_each(|m| *m = 7565168);
    d.control_modes.1 = true;
    d
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..2048)) {
        let _ = JointData::default().decode_from(&bytes);
        let _ = StreamCommand::default().decode_from(&bytes);
        let _ = SensorData::default().decode_from(&bytes);
        let _ = decode_state_vector(&bytes, &mut Vec::new());
        if let Ok(b) = Bottle::decode(&bytes) {
            let _ = ClockRequest::parse(&b);
            let _ = parse_metadata(&b);
        }
    }

    #[test]
    fn joint_data_round_trips_and_damage_is_refused_or_harmless(
        n in 1usize..40, seed in -1e3f64..1e3, cut in any::<prop::sample::Index>(),
        flip in any::<prop::sample::Index>(), byte in any::<u8>(),
    ) {
        let d = joint_data(n, seed);
        let mut bytes = Vec::new();
        d.encode(&mut bytes);
        let mut back = JointData::default();
        back.decode_from(&bytes).unwrap();
        prop_assert_eq!(&back, &d);
        let c = cut.index(bytes.len());
        prop_assert!(back.decode_from(&bytes[..c]).is_err());
        let mut damaged = bytes.clone();
        let i = flip.index(damaged.len());
        damaged[i] = byte;
        let _ = back.decode_from(&damaged);
    }

    #[test]
    fn commands_round_trip(
        values in proptest::collection::vec(-1e6f64..1e6, 1..30), kind in 0usize..3, form in 0usize..3,
    ) {
        let kind = [CommandKind::Torque, CommandKind::Velocity, CommandKind::PositionDirect][kind];
        let n = values.len();
        let c = match form {
            0 => StreamCommand { kind: Some(kind), all: true, joints: vec![], values },
            1 => StreamCommand { kind: Some(kind), all: false, joints: vec![n - 1], values: values[..1].to_vec() },
            _ => StreamCommand { kind: Some(kind), all: false, joints: (0..n).rev().collect(), values },
        };
        let mut bytes = Vec::new();
        c.encode(&mut bytes).unwrap();
        let mut back = StreamCommand::default();
        back.decode_from(&bytes).unwrap();
        prop_assert_eq!(back, c);
    }

    #[test]
    fn sensor_data_round_trips(counts in proptest::collection::vec(0usize..4, 10), t in 0f64..1e6) {
        let mut d = SensorData::default();
        for (c, &k) in d.categories.iter_mut().zip(&counts) {
            *c = (0..k).map(|i| Measurement { values: vec![i as f64, t, -t], time: t }).collect();
        }
        let mut bytes = Vec::new();
        d.encode(&mut bytes);
        let mut back = SensorData::default();
        back.decode_from(&bytes).unwrap();
        prop_assert_eq!(back, d);
        for cut in [bytes.len() / 2, bytes.len() - 1] {
            prop_assert!(SensorData::default().decode_from(&bytes[..cut]).is_err());
        }
    }
}

#[test]
fn a_huge_declared_length_is_refused_without_allocating_it() {
    // A list of 22 whose first vector claims 2^31-1 float64s.
    let mut b = vec![0x00, 0x01, 0, 0, 22, 0, 0, 0, 0x0a, 0x01, 0, 0];
    b.extend_from_slice(&i32::MAX.to_le_bytes());
    assert!(JointData::default().decode_from(&b).is_err());
    let mut b = vec![0x00, 0x01, 0, 0, 10, 0, 0, 0, 0x00, 0x01, 0, 0];
    b.extend_from_slice(&i32::MAX.to_le_bytes());
    assert!(SensorData::default().decode_from(&b).is_err());
}
