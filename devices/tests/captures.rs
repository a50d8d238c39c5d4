//! Our device protocol codecs against the bytes real YARP 3.5 sent (`cb_rpc`, `cb_stream`,
//! `imu` in yarp-lite's `tests/captures/`): decoding what real servers sent and encoding it
//! again gives the same bytes, and our server's replies to the captured requests are the
//! captured replies byte for byte once the stamp (a counter and wall time) is substituted.

use test_support::captures::{load, Dir, Stream};

use devices::fake::{FakeMotionControl, FakeParams};
use devices::nws::rpc::{respond, RpcStamps};
use devices::nws::{Part, PartSpec};
use devices::proto::controlboard::{JointData, StreamCommand};
use devices::proto::sensors::{metadata_reply, parse_metadata, Category, SensorData};
use yarp_lite::{Bottle, Value, Vocab};

fn messages(s: &Stream) -> Vec<(Option<String>, Vec<u8>)> {
    let c2s = s.bytes(Dir::ToServer);
    yarp_lite::wire::recorded_client_messages(&c2s).into_iter().map(|(e, b)| (e, b.to_vec())).collect()
}

fn replies(s: &Stream) -> Vec<Vec<u8>> {
    yarp_lite::wire::recorded_server_replies(&s.bytes(Dir::ToClient)).into_iter().map(<[u8]>::to_vec).collect()
}

#[test]
fn state_ext_decodes_with_our_codec_and_encodes_to_the_same_bytes() {
    let mut jd = JointData::default();
    let mut out = Vec::new();
    let mut n = 0;
    for s in load("cb_stream") {
        for (_, data) in messages(&s) {
            if jd.decode_from(&data).is_err() {
                continue;
            }
            assert_eq!(jd.axes(), 4);
            assert_eq!(jd.floats[7].0, [33.0, 34.0, 35.0, 36.0], "PWM as fakeMotionControl sends it");
            let modes: Vec<String> = jd.control_modes.0.iter().map(|&m| Vocab(m as u32).as_string()).collect();
            assert_eq!(modes, ["pos", "pos", "vel", "torq"]);
            jd.encode(&mut out);
            assert_eq!(out, data);
            n += 1;
        }
    }
    assert!(n >= 5, "only {n} stateExt messages");
    // Every truncation of a real message is refused, never a panic.
    let data = messages(&load("cb_stream").into_iter().find(|s| s.server_port == 10009).unwrap())[0].1.clone();
    for cut in 0..data.len() {
        assert!(jd.decode_from(&data[..cut]).is_err(), "accepted {cut} of {} bytes", data.len());
    }
}

#[test]
fn the_state_vector_is_the_captured_bytes() {
    let mut v = Vec::new();
    let mut out = Vec::new();
    let mut n = 0;
    for s in load("cb_stream").iter().filter(|s| s.server_port == 10010) {
        for (env, data) in messages(s) {
            assert!(env.is_some(), "state:o is stamped");
            devices::proto::controlboard::decode_state_vector(&data, &mut v).unwrap();
            devices::proto::controlboard::encode_state_vector(&v, &mut out);
            assert_eq!(out, data);
            n += 1;
        }
    }
    assert!(n >= 3, "{n}");
}

fn fake_part() -> (Box<FakeMotionControl>, Part) {
    let axes: Vec<String> = ["j0", "j1", "j2", "j3"].iter().map(|s| s.to_string()).collect();
    let dev = FakeMotionControl::new(FakeParams { axes: axes.clone(), ..Default::default() }).unwrap();
    let part = Part::resolve(&PartSpec { name: "part".into(), axes }, &dev).unwrap();
    (Box::new(dev), part)
}

/// Puts `ours`' stamp into `theirs` (items `[tsta] count time`), so that only the stamp differs.
fn with_stamp_of(theirs: &Bottle, ours: &Bottle) -> Bottle {
    let items: Vec<Value> = theirs.items().to_vec();
    let t = items.iter().position(|x| x.as_vocab() == Some(Vocab::new("tsta")));
    let o = ours.items().iter().position(|x| x.as_vocab() == Some(Vocab::new("tsta")));
    match (t, o) {
        (Some(t), Some(o)) => {
            let mut items = items;
            items[t + 1] = ours.items()[o + 1].clone();
            items[t + 2] = ours.items()[o + 2].clone();
            Bottle::from_values(items)
        }
        _ => theirs.clone(),
    }
}

#[test]
fn our_replies_to_the_captured_requests_are_the_captured_bytes() {
    let (mut dev, part) = fake_part();
    let mut stamps = RpcStamps::default();
    let s = load("cb_rpc").into_iter().find(|s| s.server_port == 10004).unwrap();
    let reqs = messages(&s);
    let reps = replies(&s);
    assert_eq!(reqs.len(), reps.len());
    let mut compared = 0;
    for ((_, req), rep) in reqs.iter().zip(&reps) {
        let b = Bottle::decode(req).unwrap();
        let theirs = Bottle::decode(rep).unwrap();
        // fakeMotionControl refuses `[set] [torq] [ref]` (the devices differ: ours takes it in
        // torque mode): not sent to ours, so that both devices stay in the same state.
        if theirs.get(0).and_then(Value::as_vocab) == Some(Vocab::new("fail")) {
            continue;
        }
        let ours = respond(&part, &mut *dev, &b, &mut stamps);
        let want = with_stamp_of(&theirs, &ours).encode();
        assert_eq!(ours.encode(), want, "request {b}: ours {ours}, theirs {theirs}");
        // The specialised `[ok]` of a set, exactly as YARP sends it.
        if theirs.len() == 1 {
            assert_eq!(rep, &[0x09, 0x01, 0, 0, 1, 0, 0, 0, b'o', b'k', 0, 0]);
        }
        compared += 1;
    }
    assert!(compared >= 6, "{compared}");
}

#[test]
fn sensor_streams_and_metadata_are_the_captured_bytes() {
    let mut d = SensorData::default();
    let mut out = Vec::new();
    let mut n = 0;
    let mut meta = 0;
    for s in load("imu") {
        for (_, data) in messages(&s) {
            if d.decode_from(&data).is_ok() {
                assert_eq!(d.categories[Category::Gyroscopes as usize].len(), 1);
                assert_eq!(d.categories[Category::ForceTorque as usize].len(), 0);
                d.encode(&mut out);
                assert_eq!(out, data);
                n += 1;
            }
        }
        for rep in replies(&s) {
            let b = Bottle::decode(&rep).unwrap();
            if let Ok(m) = parse_metadata(&b) {
                assert_eq!(m[Category::Gyroscopes as usize][0].name, "sensorName");
                assert_eq!(metadata_reply(&m).encode(), rep, "getMetadata reply bytes");
                meta += 1;
            }
        }
    }
    assert!(n >= 5 && meta >= 1, "{n} streams, {meta} metadata replies");
}

#[test]
fn commands_round_trip_and_hostile_ones_are_refused() {
    let mut c = StreamCommand::default();
    let mut out = Vec::new();
    for text in [
        "([dtqs]) (1.0 2.0 3.0)",
        "([dtq] 2) (1.5)",
        "([vmog] 2 (0 3)) (1.0 -1.0)",
        "([dpo] 0) (10.0)",
        "([poss]) (1.0 2.0)",
    ] {
        let b = Bottle::from_text(text).unwrap();
        c.decode_from(&b.encode()).unwrap_or_else(|e| panic!("{text}: {e}"));
        c.encode(&mut out).unwrap();
        let back = Bottle::decode(&out).unwrap();
        assert_eq!(back.to_text(), b.to_text());
    }
    for text in [
        "([dtq] 2) (1.0 2.0)",
        "([dtqg] 3 (0 1)) (1.0 2.0)",
        "([dtq] -1) (1.0)",
        "([pwm] 0) (1.0)",
        "([dtqs]) (1 2)",
        "([dtqs])",
        "()",
        "hello",
    ] {
        let b = Bottle::from_text(text).unwrap();
        assert!(c.decode_from(&b.encode()).is_err(), "accepted {text}");
    }
}
