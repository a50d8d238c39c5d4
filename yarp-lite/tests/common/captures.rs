//! Reader for the hex dumps of real YARP 3.5 traffic (`tests/captures/*.hex.txt`, copied from
//! `shared/yarp-captures/`): one section per TCP stream, one chunk per direction change.

use std::path::PathBuf;

/// Who sent a chunk.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dir {
    /// Client (the side that connected) to server.
    ToServer,
    /// Server to client.
    ToClient,
}

/// One recorded TCP stream.
#[derive(Debug, Default)]
pub struct Stream {
    /// Header line of the stream.
    pub title: String,
    /// Server port.
    pub server_port: u16,
    /// Chunks in order.
    pub chunks: Vec<(Dir, Vec<u8>)>,
}

impl Stream {
    /// All bytes sent in one direction, concatenated.
    pub fn bytes(&self, d: Dir) -> Vec<u8> {
        self.chunks.iter().filter(|(x, _)| *x == d).flat_map(|(_, b)| b.clone()).collect()
    }
}

/// Parses `tests/captures/<name>.hex.txt`.
pub fn load(name: &str) -> Vec<Stream> {
    // From yarp-lite or from another crate of the workspace (devices reads them too).
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../yarp-lite/tests/captures").join(format!("{name}.hex.txt"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut out: Vec<Stream> = Vec::new();
    for line in text.lines() {
        let t = line.trim_start();
        if t.starts_with("tcp stream") || t.starts_with("udp") {
            let server_port = t
                .split("server port ")
                .nth(1)
                .and_then(|s| s.split_whitespace().next())
                .and_then(|s| s.parse().ok())
                .unwrap_or(0);
            out.push(Stream { title: t.to_string(), server_port, chunks: Vec::new() });
        } else if t.starts_with('[') && (t.contains("C->S") || t.contains("S->C")) {
            let d = if t.contains("C->S") { Dir::ToServer } else { Dir::ToClient };
            if let Some(s) = out.last_mut() {
                s.chunks.push((d, Vec::new()));
            }
        } else if t.len() > 6 && t.as_bytes()[..4].iter().all(|c| c.is_ascii_hexdigit()) && t.as_bytes()[4] == b' ' {
            let hexpart = t[4..].split('|').next().unwrap_or("");
            if let Some((_, chunk)) = out.last_mut().and_then(|s| s.chunks.last_mut()) {
                for b in hexpart.split_whitespace() {
                    chunk.push(u8::from_str_radix(b, 16).expect("hex byte"));
                }
            }
        }
    }
    out
}

impl Stream {
    /// The data messages the client sent on a binary stream: (envelope, Bottle bytes).
    pub fn messages(&self) -> Vec<(Option<String>, Vec<u8>)> {
        use yarp_lite::wire::{self, Command};
        let c2s = self.bytes(Dir::ToServer);
        let mut out = Vec::new();
        if c2s.len() < 8 || wire::parse_ya_number(&c2s).is_none() {
            return out;
        }
        let Ok(Some((_, n))) = wire::decode_binary_name(&c2s[8..]) else { return out };
        let mut pos = 8 + n;
        while let Ok(Some(f)) = wire::decode_frame(&c2s[pos..], 1 << 24) {
            if let Command::Data { envelope, .. } = &f.command {
                out.push((envelope.clone(), c2s[pos + f.data_start..pos + f.consumed].to_vec()));
            }
            pos += f.consumed;
        }
        out
    }

    /// The encoded Bottles the server sent back on a binary stream, acks skipped.
    pub fn reply_bytes(&self) -> Vec<Vec<u8>> {
        use yarp_lite::wire;
        let s2c = self.bytes(Dir::ToClient);
        let mut out = Vec::new();
        let mut pos = 8; // the header reply
        while pos < s2c.len() {
            if s2c[pos..].starts_with(&wire::ACK) {
                pos += 8;
                continue;
            }
            match yarp_lite::Bottle::measure_prefix(&s2c[pos..], &yarp_lite::bottle::Limits::default()) {
                Ok(n) => {
                    out.push(s2c[pos..pos + n].to_vec());
                    pos += n;
                }
                Err(_) => break,
            }
        }
        out
    }
}
