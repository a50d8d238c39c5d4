//! Byte-level checks against every recorded real-YARP 3.5 capture (`tests/captures/`):
//! each binary-carrier stream is decoded with our wire codecs, every message's Bottle is
//! decoded and re-encoded to the identical bytes, replies and acks are recognised; text
//! streams are parsed line by line.

use test_support::captures::{load, Dir, Stream};
use yarp_lite::bottle::Limits;
use yarp_lite::wire::{self, Carrier, Command};
use yarp_lite::Bottle;

const ALL: &[&str] =
    &["rw_tcp", "rw_text", "rw_mcast", "ns_rpc", "cb_rpc", "cb_stream", "cb_client_udp", "imu", "rpc_noreply"];

/// Captured Bottles that our encoder may re-encode to other bytes, each with why. None is
/// needed today: a Bottle decoded from an unspecialised list (what thrift writers send)
/// encodes unspecialised again. An entry is (capture, stream title prefix, the reason).
const REENCODE_EXCEPTIONS: &[(&str, &str, &str)] = &[];

fn excepted(capture: &str, title: &str) -> bool {
    REENCODE_EXCEPTIONS.iter().any(|(c, t, _)| *c == capture && title.starts_with(t))
}

struct Seen {
    messages: usize,
    bottles: usize,
    replies: usize,
}

/// Walks a binary (tcp/fast_tcp) stream: handshake, then messages; checks replies and acks
/// in the other direction.
fn check_binary(capture: &str, s: &Stream, seen: &mut Seen) {
    let c2s = s.bytes(Dir::ToServer);
    let s2c = s.bytes(Dir::ToClient);
    let magic: [u8; 8] = c2s[..8].try_into().unwrap();
    let carrier = Carrier::from_magic(&magic).unwrap_or_else(|| panic!("{}: unknown magic", s.title));
    let (name, n) = wire::decode_binary_name(&c2s[8..]).unwrap().expect("complete name");
    assert!(!name.is_empty());
    let mut pos = 8 + n;
    if carrier == Carrier::Mcast {
        // 6 extra bytes: IPv4 group and big-endian port; no header reply.
        assert_eq!(c2s.len() - pos, 6, "{}: mcast extra header", s.title);
        assert!((224..240).contains(&c2s[pos]), "{}: multicast group", s.title);
        return;
    }
    // The receiver's header reply is a YA-number (for udp: its UDP port).
    assert!(wire::parse_ya_number(&s2c).is_some(), "{}: header reply", s.title);
    let mut rpos = 8;
    if carrier == Carrier::Udp {
        return; // datagrams follow out of band
    }
    while pos < c2s.len() {
        let f = wire::decode_frame(&c2s[pos..], 1 << 24)
            .unwrap()
            .unwrap_or_else(|| panic!("{}: truncated frame at {pos}", s.title));
        seen.messages += 1;
        let data = &c2s[pos + f.data_start..pos + f.consumed];
        let wants_reply = matches!(f.command, Command::Data { reply: true, .. } | Command::Admin);
        if !data.is_empty() {
            let b = Bottle::decode(data).unwrap_or_else(|e| panic!("{}: {e}", s.title));
            // Our encoder reproduces YARP's bytes for every Bottle, unless allowed above.
            let again = b.encode();
            if again != data {
                assert!(
                    excepted(capture, &s.title),
                    "{capture} {}: {} re-encodes to other bytes\n theirs {data:02x?}\n ours   {again:02x?}",
                    s.title,
                    b.to_text()
                );
                assert_eq!(Bottle::decode(&again).unwrap(), b, "{}: unstable re-encoding", s.title);
            } else {
                seen.bottles += 1;
            }
        }
        if wants_reply && rpos < s2c.len() {
            // Reply: a Bottle (or raw name-server text) before the ack.
            if s2c[rpos..].starts_with(&wire::ACK) {
                // no reply (a plain reader), only the ack
            } else if let Ok((_, n)) = Bottle::decode_prefix(&s2c[rpos..], &Limits::default()) {
                let raw = &s2c[rpos..rpos + n];
                let b = Bottle::decode(raw).unwrap();
                if b.encode() == raw {
                    seen.bottles += 1;
                } else {
                    assert!(
                        excepted(capture, &s.title),
                        "{capture} {}: reply {} re-encodes to other bytes",
                        s.title,
                        b.to_text()
                    );
                    assert_eq!(Bottle::decode(&b.encode()).unwrap(), b, "{}: reply round trip", s.title);
                }
                rpos += n;
                seen.replies += 1;
            } else if let Some(i) = s2c[rpos..].windows(8).position(|w| w == wire::ACK) {
                rpos += i; // raw text reply (old-style name server answer)
                seen.replies += 1;
            }
        }
        if carrier.acks() && rpos + 8 <= s2c.len() && s2c[rpos..].starts_with(&wire::ACK) {
            rpos += 8;
        }
        pos += f.consumed;
        if f.command == Command::Close {
            break;
        }
    }
}

fn check_text(s: &Stream, seen: &mut Seen) {
    let c2s = s.bytes(Dir::ToServer);
    if c2s.starts_with(b"NAME_SER") {
        let (line, _) = wire::decode_line(&c2s, 4096).unwrap().unwrap();
        assert!(line.starts_with("NAME_SERVER "));
        seen.messages += 1;
        return;
    }
    let magic: [u8; 8] = c2s[..8].try_into().unwrap();
    match Carrier::from_magic(&magic) {
        Some(Carrier::Text | Carrier::TextAck) => {}
        _ => return,
    }
    let mut pos = 8;
    let (_, n) = wire::decode_line(&c2s[pos..], 4096).unwrap().unwrap();
    pos += n;
    while pos < c2s.len() {
        let Some((line, n)) = wire::decode_line(&c2s[pos..], 1 << 20).unwrap() else {
            break;
        };
        pos += n;
        match wire::command_from_str(&line) {
            Command::Data { .. } | Command::Admin => {
                let (t, n) = wire::decode_text_bottle(&c2s[pos..], 1 << 20).unwrap().unwrap();
                pos += n;
                let b = Bottle::from_text(&t).unwrap();
                // Text form is stable through our printer and parser.
                assert_eq!(Bottle::from_text(&b.to_text()).unwrap(), b, "{}: {t}", s.title);
                seen.messages += 1;
            }
            _ => {}
        }
    }
}

#[test]
fn every_capture_decodes_and_reencodes_byte_for_byte() {
    let mut seen = Seen { messages: 0, bottles: 0, replies: 0 };
    for name in ALL {
        for s in load(name) {
            if !s.title.starts_with("tcp") || s.chunks.is_empty() {
                continue;
            }
            let c2s = s.bytes(Dir::ToServer);
            if c2s.len() < 8 {
                continue;
            }
            if wire::parse_ya_number(&c2s).is_some() {
                check_binary(name, &s, &mut seen);
            } else {
                check_text(&s, &mut seen);
            }
        }
    }
    assert!(seen.messages > 200, "only {} messages checked", seen.messages);
    assert!(seen.bottles > 100, "only {} Bottles byte-identical", seen.bottles);
    eprintln!("{} messages, {} Bottles byte-identical, {} replies", seen.messages, seen.bottles, seen.replies);
    assert!(seen.replies > 20, "only {} replies", seen.replies);
}

#[test]
fn stream_state_vector_and_stateext_decode() {
    // cb_stream: state:o carries a Vector (float64 list) with a Stamp envelope.
    let mut vectors = 0;
    for s in load("cb_stream") {
        let c2s = s.bytes(Dir::ToServer);
        if wire::parse_ya_number(&c2s).is_none() {
            continue;
        }
        let (_, n) = match wire::decode_binary_name(&c2s[8..]) {
            Ok(Some(x)) => x,
            _ => continue,
        };
        let mut pos = 8 + n;
        while let Ok(Some(f)) = wire::decode_frame(&c2s[pos..], 1 << 24) {
            if let Command::Data { envelope: Some(e), .. } = &f.command {
                let mut it = e.split_whitespace();
                assert!(it.next().unwrap().parse::<i32>().is_ok(), "stamp count in {e:?}");
                assert!(it.next().unwrap().parse::<f64>().is_ok(), "stamp time in {e:?}");
                let data = &c2s[pos + f.data_start..pos + f.consumed];
                if data.len() >= 4 && data[..4] == [0x0a, 0x01, 0, 0] {
                    let v: Vec<f64> = yarp_lite::serde::from_bytes(data).unwrap();
                    assert!(!v.is_empty());
                    vectors += 1;
                }
            }
            pos += f.consumed;
        }
    }
    assert!(vectors > 0, "no state:o Vector found");
}

// The name server's replies are checked byte for byte, by replaying every recorded request,
// in `interop_strict.rs`.

#[test]
fn udp_datagrams_from_real_yarp_pass_crc_and_decode() {
    // The hex dump joins a udp stream's datagrams; each message here fits one datagram, so
    // walking header + frame recovers the boundaries.
    let mut messages = 0;
    for s in load("cb_client_udp").into_iter().filter(|s| s.title.starts_with("udp")) {
        let bytes = s.bytes(Dir::ToServer);
        let mut pos = 0;
        while pos + 8 <= bytes.len() {
            let num = i32::from_le_bytes(bytes[pos + 4..pos + 8].try_into().unwrap());
            if num == -1 {
                pos += 8 + 10; // interrupt datagram: 10 zero bytes
                continue;
            }
            assert_eq!(num, 0, "{}: single-datagram messages start at packet 0", s.title);
            let f = wire::decode_frame(&bytes[pos + 8..], 1 << 20).unwrap().expect("whole frame");
            let d = &bytes[pos..pos + 8 + f.consumed];
            let (n, data) = wire::dgram::parse(d).unwrap_or_else(|| panic!("{}: CRC mismatch at {pos}", s.title));
            assert_eq!(n, 0);
            let payload = &data[f.data_start..f.consumed];
            let b = Bottle::decode(payload).unwrap();
            assert_eq!(Bottle::decode(&b.encode()).unwrap(), b);
            // our datagram encoder reproduces YARP's header (crc, packet number) for the same bytes
            let mut ours = Vec::new();
            wire::dgram::split(data, wire::dgram::MAX, |x| {
                ours.extend_from_slice(x);
                Ok(())
            })
            .unwrap();
            assert_eq!(ours, d);
            messages += 1;
            pos += 8 + f.consumed;
        }
    }
    assert!(messages > 50, "only {messages} udp messages");
}
