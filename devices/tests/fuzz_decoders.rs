//! Property tests of every decoder of bytes from the network in `devices::proto`: arbitrary
//! bytes, and valid messages cut or with one byte changed, give an error or a value, never a
//! panic or an allocation sized by an unchecked length; valid messages round-trip.

use devices::proto::clock::ClockRequest;
use devices::proto::controlboard::{decode_state_vector, CommandKind, JointData, StreamCommand};
use devices::proto::lockstep::{self, Reply, ReplySpans, Request};
use devices::proto::safety::SafetyEvent;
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
        let _ = lockstep::is_request(&bytes);
        let _ = lockstep::decode_request(&bytes, &mut Request::default());
        let _ = lockstep::decode_reply(&bytes, &mut ReplySpans::default());
        if let Ok(b) = Bottle::decode(&bytes) {
            let _ = ClockRequest::parse(&b);
            let _ = parse_metadata(&b);
            let _ = SafetyEvent::parse(&b);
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
    fn safety_events_round_trip_and_damage_is_refused_or_harmless(
        part in "[a-z_]{1,12}", client in "/[a-z/]{0,20}", reason in ".{0,40}",
        axes in proptest::collection::vec(0usize..64, 0..30), time in 0f64..1e6, watchdog in any::<bool>(),
        cut in any::<prop::sample::Index>(), flip in any::<prop::sample::Index>(), byte in any::<u8>(),
    ) {
        let e = if watchdog {
            SafetyEvent::Watchdog { part, client, time, axes, last: time / 2.0 }
        } else {
            SafetyEvent::Refused { part, client, reason }
        };
        let bytes = e.to_bottle().encode();
        prop_assert_eq!(SafetyEvent::parse(&Bottle::decode(&bytes).unwrap()).unwrap(), e);
        let c = cut.index(bytes.len());
        prop_assert!(Bottle::decode(&bytes[..c]).map_or(true, |b| SafetyEvent::parse(&b).is_err()));
        let mut damaged = bytes.clone();
        let i = flip.index(damaged.len());
        damaged[i] = byte;
        if let Ok(b) = Bottle::decode(&damaged) {
            let _ = SafetyEvent::parse(&b);
        }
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

proptest! {
    #![proptest_config(ProptestConfig { cases: 500, ..ProptestConfig::default() })]

    #[test]
    fn step_exchanges_round_trip_and_damage_is_refused_or_harmless(
        ticks in 0u32..1000,
        cmds in proptest::collection::vec(("/[a-z/:]{1,30}", "/[a-z/:]{1,30}", -1i32..100, proptest::collection::vec(any::<u8>(), 0..64)), 0..4),
        states in proptest::collection::vec("/[a-z/:]{1,30}", 0..4),
        at in any::<prop::sample::Index>(),
        byte in any::<u8>(),
    ) {
        let mut bytes = Vec::new();
        lockstep::encode_request(
            &mut bytes,
            ticks,
            cmds.iter().map(|(p, s, b, d)| (p.as_str(), s.as_str(), *b, d.as_slice())),
            states.iter().map(String::as_str),
        );
        prop_assert!(lockstep::is_request(&bytes));
        let mut req = Request::default();
        lockstep::decode_request(&bytes, &mut req).unwrap();
        prop_assert_eq!(req.ticks, ticks);
        prop_assert_eq!(req.commands.len(), cmds.len());
        for (c, (p, s, b, d)) in req.commands.iter().zip(&cmds) {
            prop_assert_eq!(lockstep::text(&bytes, &c.port), p.as_str());
            prop_assert_eq!(lockstep::text(&bytes, &c.sender), s.as_str());
            prop_assert_eq!(c.basis, *b);
            prop_assert_eq!(&bytes[c.data.clone()], d.as_slice());
        }
        let got: Vec<&str> = req.states.iter().map(|r| lockstep::text(&bytes, r)).collect();
        prop_assert_eq!(got, states.iter().map(String::as_str).collect::<Vec<_>>());
        // Every cut is refused; one changed byte is refused or decodes within the bytes.
        for cut in [0, bytes.len() / 2, bytes.len() - 1] {
            prop_assert!(lockstep::decode_request(&bytes[..cut], &mut req).is_err());
        }
        let mut bad = bytes.clone();
        let i = at.index(bad.len());
        bad[i] ^= byte | 1;
        if lockstep::decode_request(&bad, &mut req).is_ok() {
            for c in &req.commands {
                prop_assert!(c.data.end <= bad.len() && c.port.end <= bad.len());
            }
        }
        // The reply.
        let mut reply = Vec::new();
        lockstep::begin_reply(&mut reply, ticks as i32, ticks as f64 * 1e-3, cmds.len());
        for (_, _, _, d) in &cmds {
            lockstep::push_state(&mut reply, d);
        }
        let mut spans = ReplySpans::default();
        prop_assert_eq!(lockstep::decode_reply(&reply, &mut spans).unwrap(), Reply::Done);
        prop_assert_eq!(spans.count, ticks as i32);
        for (r, (_, _, _, d)) in spans.states.iter().zip(&cmds) {
            prop_assert_eq!(&reply[r.clone()], d.as_slice());
        }
        for cut in [reply.len() / 2, reply.len() - 1] {
            prop_assert!(!matches!(lockstep::decode_reply(&reply[..cut], &mut spans), Ok(Reply::Done)));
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
    // A stepWithCommands whose state count claims 2^31-1.
    let mut r = Vec::new();
    lockstep::encode_request(&mut r, 1, std::iter::empty(), std::iter::empty());
    let m_at = r.len() - 8; // the tagged int32 of the state count, the last item
    let mut huge = r[..m_at + 4].to_vec();
    huge.extend_from_slice(&i32::MAX.to_le_bytes());
    assert!(lockstep::decode_request(&huge, &mut Request::default()).is_err());
}
