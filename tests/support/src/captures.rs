//! Reader for the hex dumps of real YARP 3.5 traffic (`yarp-lite/tests/captures/*.hex.txt`,
//! copied from `shared/yarp-captures/`): one section per TCP stream, one chunk per direction
//! change. yarp-lite's and devices' tests decode them.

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

/// Parses `yarp-lite/tests/captures/<name>.hex.txt`.
pub fn load(name: &str) -> Vec<Stream> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../yarp-lite/tests/captures")
        .join(format!("{name}.hex.txt"));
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
