//! Strict checks against what real YARP 3.5 sent and printed (`tests/captures/`):
//! - the text we print for each captured Bottle is the text real YARP printed for it
//!   (`yarp read`, `yarp rpc`, their `.console.txt` and `.read.out` records);
//! - `stateExt:o` messages decode, field by field, into the `jointData` layout, and encode
//!   back to the captured bytes;
//! - our name server, replayed every recorded request, answers with the recorded bytes.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::Duration;

use serde::{Deserialize, Serialize};
use test_support::captures::{load, Dir, Stream};
use yarp_lite::bottle::Limits;
use yarp_lite::wire::{self, Command};
use yarp_lite::{Bottle, Vocab};

fn capture_text(name: &str) -> String {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/captures").join(name);
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Lines a YARP tool printed, without its log lines.
fn printed(name: &str) -> Vec<String> {
    capture_text(name)
        .lines()
        .filter(|l| !l.starts_with('[') || l.starts_with("[is]") || l.starts_with("[ok]"))
        .filter(|l| !l.starts_with("Interrupting"))
        .map(str::to_owned)
        .collect()
}

fn messages(s: &Stream) -> Vec<(Option<String>, Vec<u8>)> {
    let c2s = s.bytes(Dir::ToServer);
    yarp_lite::wire::recorded_client_messages(&c2s).into_iter().map(|(e, b)| (e, b.to_vec())).collect()
}

/// The Bottles a server sent back on a binary stream, acks skipped.
fn replies(s: &Stream) -> Vec<Bottle> {
    let s2c = s.bytes(Dir::ToClient);
    yarp_lite::wire::recorded_server_replies(&s2c).iter().map(|b| Bottle::decode(b).expect("a Bottle")).collect()
}

#[test]
fn what_we_print_for_a_read_message_is_what_yarp_read_printed() {
    // rw_tcp: `yarp write /w /r` typed two lines; `yarp read /r` printed them.
    let want: Vec<String> = printed("rw_tcp.read.out");
    let got: Vec<String> =
        load("rw_tcp").iter().flat_map(messages).map(|(_, d)| Bottle::decode(&d).unwrap().to_text()).collect();
    assert_eq!(got, want);
    // rw_text: the same lines over the text carrier, as the writer sent them and the reader
    // printed them; parsing and printing gives each back unchanged.
    let want: Vec<String> = printed("rw_text.read.out");
    let mut sent = Vec::new();
    for s in load("rw_text") {
        let c2s = s.bytes(Dir::ToServer);
        if !c2s.starts_with(b"CONNECT ") {
            continue;
        }
        let (_, mut pos) = wire::decode_line(&c2s[8..], 4096).unwrap().unwrap();
        pos += 8;
        while let Ok(Some((line, n))) = wire::decode_line(&c2s[pos..], 4096) {
            pos += n;
            if let Command::Data { .. } = wire::command_from_str(&line) {
                let (t, n) = wire::decode_text_bottle(&c2s[pos..], 4096).unwrap().unwrap();
                pos += n;
                assert_eq!(Bottle::from_text(&t).unwrap().to_text(), t, "sent text through our parser and printer");
                sent.push(t);
            }
        }
    }
    assert_eq!(sent, want);
}

/// `yarp read --envelope`-style records: a line `"<envelope> "`, then the message's text.
fn check_stamped_console(capture: &str, console: &str, server_port: u16) -> usize {
    let lines = printed(console);
    let mut checked = 0;
    let mut want = lines.chunks(2).filter(|c| c.len() == 2);
    let first = want.clone().next().expect("records").to_owned();
    let mut started = false;
    for s in load(capture).iter().filter(|s| s.server_port == server_port) {
        for (env, data) in messages(s) {
            // `yarp read --envelope` prints the envelope as the Bottle it parses to.
            let env = Bottle::from_text(&env.expect("an envelope")).unwrap().to_text();
            if !started {
                // The console starts some messages into the stream.
                if format!("{env} ") != first[0] {
                    continue;
                }
                started = true;
            }
            let Some(rec) = want.next() else { break };
            assert_eq!(format!("{env} "), rec[0], "{console}: envelope");
            assert_eq!(Bottle::decode(&data).unwrap().to_text(), rec[1], "{console}: text of message {env}");
            checked += 1;
        }
    }
    checked
}

#[test]
fn streamed_state_prints_as_yarp_read_printed_it() {
    // The ports the recorded readers listened on (`Port /sr active at tcp://127.0.0.1:10009/`).
    assert!(check_stamped_console("cb_stream", "cb_stateExt.console.txt", 10009) >= 5);
    assert!(check_stamped_console("cb_stream", "cb_state.console.txt", 10010) >= 5);
    assert!(check_stamped_console("imu", "imu_measures.console.txt", 10019) >= 5);
}

#[test]
fn rpc_replies_print_as_yarp_rpc_printed_them() {
    // `yarp rpc /robot/part/rpc:i`: one "Response: <text>" line per reply, in order.
    let want: Vec<String> = printed("cb_rpc.console.txt")
        .into_iter()
        .filter_map(|l| l.strip_prefix("Response: ").map(str::to_owned))
        .collect();
    let got: Vec<String> = load("cb_rpc").iter().flat_map(replies).map(|b| b.to_text()).collect();
    assert_eq!(got, want);
    // The F/T-and-IMU server's metadata reply, from a thrift server.
    let want = printed("imu_rpc.console.txt")
        .into_iter()
        .find_map(|l| l.strip_prefix("Response: ").map(str::to_owned))
        .unwrap();
    let got: Vec<String> = load("imu").iter().flat_map(replies).map(|b| b.to_text()).collect();
    assert!(got.contains(&want), "{want:?} not among {got:?}");
}

/// YARP's `jointData` (what `controlBoard_nws_yarp` streams on `stateExt:o`): eleven
/// vectors, each followed by its validity, flat and in this order.
#[derive(Serialize, Deserialize, Debug, PartialEq)]
#[allow(non_snake_case)]
struct JointData {
    jointPosition: Vec<f64>,
    jointPosition_isValid: bool,
    jointVelocity: Vec<f64>,
    jointVelocity_isValid: bool,
    jointAcceleration: Vec<f64>,
    jointAcceleration_isValid: bool,
    motorPosition: Vec<f64>,
    motorPosition_isValid: bool,
    motorVelocity: Vec<f64>,
    motorVelocity_isValid: bool,
    motorAcceleration: Vec<f64>,
    motorAcceleration_isValid: bool,
    torque: Vec<f64>,
    torque_isValid: bool,
    pwmDutycycle: Vec<f64>,
    pwmDutycycle_isValid: bool,
    current: Vec<f64>,
    current_isValid: bool,
    controlMode: Vec<i32>,
    controlMode_isValid: bool,
    interactionMode: Vec<i32>,
    interactionMode_isValid: bool,
}

#[test]
fn state_ext_messages_decode_into_joint_data_and_encode_back_to_the_same_bytes() {
    let mut n = 0;
    for s in load("cb_stream").iter().filter(|s| s.server_port == 10009) {
        for (env, data) in messages(s) {
            let stamp = yarp_lite::Stamp::from_envelope(env.as_deref().unwrap()).expect("a stamp");
            assert!(stamp.is_valid());
            let jd: JointData = yarp_lite::serde::from_bytes(&data).unwrap();
            // Every vector has exactly one entry per axis (remote_controlboard asserts it).
            let axes = jd.jointPosition.len();
            assert_eq!(axes, 4);
            for v in [&jd.jointVelocity, &jd.torque, &jd.pwmDutycycle, &jd.current, &jd.motorPosition] {
                assert_eq!(v.len(), axes);
            }
            assert_eq!((jd.controlMode.len(), jd.interactionMode.len()), (axes, axes));
            assert!(jd.jointPosition_isValid && jd.controlMode_isValid);
            // Control modes travel as int32 vocabs.
            let modes: Vec<String> = jd.controlMode.iter().map(|&m| Vocab(m as u32).as_string()).collect();
            assert_eq!(modes, ["pos", "pos", "vel", "torq"]);
            assert_eq!(jd.pwmDutycycle, [33.0, 34.0, 35.0, 36.0]);
            // And back: the very bytes the real server sent.
            assert_eq!(yarp_lite::serde::to_bytes(&jd).unwrap(), data, "message {stamp:?}");
            n += 1;
        }
    }
    assert!(n >= 5, "only {n} stateExt messages");
}

/// Recorded streams with an ack missing at their end, and why. In each, `yarp rpc` failed to
/// parse the raw-text answer to a binary `query` ("unrecognized object code 114", the
/// console says), dropped the connection at once and reconnected: the acks yarpserver still
/// had to write never reached the wire. Stream 14, the same client's `bot list` that it did
/// parse, shows every ack (the request's and the close's), as our server sends them.
const LOST_ACKS: &[&str] = &["tcp stream 11:", "tcp stream 12:", "tcp stream 13:"];

/// Streams whose `[help]` reply differs on purpose: real YARP 3.5 lists eight commands
/// (port monitors, QoS, process properties) that we do not implement, and we list only what
/// we answer.
const HELP_REPLIES: &[&str] = &["tcp stream 15:"];

/// Listens where the recorded name server did (port 10000, so that every reply carries the
/// same numbers), on a loopback address of its own: 127.0.0.1:10000 may be taken.
fn name_server_at_10000() -> (yarp_lite::name::NameServer, SocketAddr) {
    let rt = yarp_lite::runtime::handle();
    for last in 2..=40u8 {
        let addr: SocketAddr = format!("127.0.0.{last}:10000").parse().unwrap();
        if let Ok(ns) = rt.block_on(yarp_lite::name::NameServer::start(addr, Some("127.0.0.1".into()))) {
            return (ns, addr);
        }
    }
    panic!("no loopback address with port 10000 free");
}

#[test]
fn our_name_server_answers_every_recorded_request_with_the_recorded_bytes() {
    let (_ns, addr) = name_server_at_10000();
    let mut streams = 0;
    for s in load("ns_rpc") {
        if s.chunks.is_empty() {
            continue;
        }
        let mut c = TcpStream::connect(addr).unwrap();
        c.set_read_timeout(Some(Duration::from_secs(3))).unwrap();
        for (dir, bytes) in &s.chunks {
            match dir {
                Dir::ToServer => c.write_all(bytes).unwrap(),
                Dir::ToClient if HELP_REPLIES.iter().any(|t| s.title.starts_with(t)) && bytes.len() > 1000 => {
                    // Our `[help]` lists only what we implement: compare its head and its ack.
                    let mut ours = Vec::new();
                    let mut chunk = [0u8; 4096];
                    let (b, n) = loop {
                        if let Ok(x) = Bottle::decode_prefix(&ours, &Limits::default()) {
                            break x;
                        }
                        let k = c.read(&mut chunk).unwrap();
                        assert!(k > 0, "{}: closed in the help reply", s.title);
                        ours.extend_from_slice(&chunk[..k]);
                    };
                    let theirs = Bottle::decode_prefix(bytes, &Limits::default()).unwrap().0;
                    assert_eq!(b.get(0), theirs.get(0), "{}: help reply head", s.title);
                    while ours.len() < n + 8 {
                        let k = c.read(&mut chunk).unwrap();
                        ours.extend_from_slice(&chunk[..k]);
                    }
                    assert_eq!(&ours[n..], &wire::ACK, "{}: the help reply's ack", s.title);
                }
                Dir::ToClient => {
                    let mut ours = vec![0u8; bytes.len()];
                    if let Err(e) = c.read_exact(&mut ours) {
                        panic!(
                            "{}: {e}; theirs {:?}, ours began {:?}",
                            s.title,
                            String::from_utf8_lossy(bytes),
                            String::from_utf8_lossy(&ours)
                        );
                    }
                    assert_eq!(
                        String::from_utf8_lossy(&ours),
                        String::from_utf8_lossy(bytes),
                        "{}: reply differs",
                        s.title
                    );
                    assert_eq!(&ours, bytes, "{}", s.title);
                }
            }
        }
        // Nothing more than what real YARP sent.
        c.set_read_timeout(Some(Duration::from_millis(200))).unwrap();
        let mut extra = Vec::new();
        let mut chunk = [0u8; 64];
        while let Ok(n @ 1..) = c.read(&mut chunk) {
            extra.extend_from_slice(&chunk[..n]);
        }
        let only_lost_acks = LOST_ACKS.iter().any(|t| s.title.starts_with(t))
            && extra.len() <= 16
            && extra.chunks(8).all(|a| a == wire::ACK);
        assert!(
            extra.is_empty() || only_lost_acks,
            "{}: {} bytes more than real YARP sent: {extra:?}",
            s.title,
            extra.len()
        );
        streams += 1;
    }
    assert!(streams >= 14, "replayed {streams} streams");
}
