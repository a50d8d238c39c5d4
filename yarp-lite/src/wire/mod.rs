//! The YARP connection protocol, sans I/O: carrier magic, handshake, message framing
//! ("index"), port commands, envelopes, acks.
//!
//! Everything here works on byte buffers. Decoders take what has arrived so far and answer
//! `Ok(None)` when they need more; they never allocate more than the configured message
//! limit, and reject malformed input with a typed [`WireError`]. The async and blocking
//! connection code both drive these functions.
//!
//! These codecs are public on purpose, with [`crate::bottle`] and [`crate::serde`]: device
//! servers and clients (`devices`) speak YARP's own protocols over them, and fuzzers and
//! capture tests drive them directly. The connection tasks that use them are private.

use crate::bottle::binary::put_i32;

/// YARP's 8-byte "YA-number" frame: `'Y' 'A' i32 'R' 'P'`.
pub fn ya_number(n: i32) -> [u8; 8] {
    let b = n.to_le_bytes();
    [b'Y', b'A', b[0], b[1], b[2], b[3], b'R', b'P']
}

/// Reads a YA-number, if the 8 bytes are one.
pub fn parse_ya_number(b: &[u8]) -> Option<i32> {
    if b.len() >= 8 && b[0] == b'Y' && b[1] == b'A' && b[6] == b'R' && b[7] == b'P' {
        Some(i32::from_le_bytes([b[2], b[3], b[4], b[5]]))
    } else {
        None
    }
}

/// The per-message ack of the `tcp` carrier (YA-number 0).
pub const ACK: [u8; 8] = [b'Y', b'A', 0, 0, 0, 0, b'R', b'P'];

/// A connection's carrier, selected by the first 8 bytes the sender writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Carrier {
    /// Binary, every message acked (YARP's default).
    Tcp,
    /// Binary, no acks.
    FastTcp,
    /// Line-based text, no acks.
    Text,
    /// Line-based text with an `<ACK>` line after each message.
    TextAck,
    /// Datagrams after a TCP handshake (no acks, no replies).
    Udp,
    /// Multicast datagrams (recognised, not implemented).
    Mcast,
    /// The name server's one-line text protocol (`NAME_SERVER ...`).
    NameSer,
    /// A browser (`GET /...`), recognised to refuse politely.
    Http,
    /// yarp-lite's own same-host carrier: messages go through a shared-memory ring and the
    /// TCP connection only wakes the other side (see [`ShmDescriptor`]). Real YARP ports do not
    /// speak it (they answer "Protocol not found"); YARP's `shmem` plugin is another protocol.
    Shm,
}

impl Carrier {
    /// The 8 bytes a sender opens the connection with.
    pub fn magic(self) -> [u8; 8] {
        match self {
            Carrier::Tcp => ya_number(7777 + 3 + 128),
            Carrier::FastTcp => ya_number(7777 + 3),
            Carrier::Udp => ya_number(7777),
            Carrier::Mcast => ya_number(7777 + 1),
            Carrier::Text => *b"CONNECT ",
            Carrier::TextAck => *b"CONNACK ",
            Carrier::NameSer => *b"NAME_SER",
            Carrier::Http => *b"GET /   ",
            Carrier::Shm => SHM_MAGIC,
        }
    }

    /// Identifies the carrier from the first 8 bytes of a connection.
    pub fn from_magic(b: &[u8; 8]) -> Option<Carrier> {
        if let Some(n) = parse_ya_number(b) {
            let code = n - 7777;
            if code < 0 {
                return None;
            }
            return match (code % 16, code & 128 != 0) {
                (3, true) => Some(Carrier::Tcp),
                (3, false) => Some(Carrier::FastTcp),
                (0, _) => Some(Carrier::Udp),
                (1, _) => Some(Carrier::Mcast),
                _ => None,
            };
        }
        match b {
            b"CONNECT " => Some(Carrier::Text),
            b"CONNACK " => Some(Carrier::TextAck),
            b"NAME_SER" => Some(Carrier::NameSer),
            &SHM_MAGIC => Some(Carrier::Shm),
            _ if b.starts_with(b"GET /") || b.starts_with(b"POST /") => Some(Carrier::Http),
            _ => None,
        }
    }

    /// The carrier's YARP name (`tcp`, `fast_tcp`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Carrier::Tcp => "tcp",
            Carrier::FastTcp => "fast_tcp",
            Carrier::Text => "text",
            Carrier::TextAck => "text_ack",
            Carrier::Udp => "udp",
            Carrier::Mcast => "mcast",
            Carrier::NameSer => "name_ser",
            Carrier::Http => "http",
            Carrier::Shm => "shm",
        }
    }

    /// Parses a carrier name as YARP tools spell it (modifiers after `+` are ignored).
    pub fn from_name(s: &str) -> Option<Carrier> {
        let base = s.split('+').next().unwrap_or("");
        Some(match base {
            "tcp" => Carrier::Tcp,
            "fast_tcp" => Carrier::FastTcp,
            "text" => Carrier::Text,
            "text_ack" => Carrier::TextAck,
            "udp" => Carrier::Udp,
            "mcast" => Carrier::Mcast,
            "name_ser" => Carrier::NameSer,
            "http" => Carrier::Http,
            "shm" => Carrier::Shm,
            _ => return None,
        })
    }

    /// Binary framing (index + payload) rather than lines.
    pub fn is_binary(self) -> bool {
        matches!(self, Carrier::Tcp | Carrier::FastTcp | Carrier::Udp | Carrier::Mcast | Carrier::Shm)
    }

    /// The receiver acknowledges each message.
    pub fn acks(self) -> bool {
        matches!(self, Carrier::Tcp | Carrier::TextAck)
    }

    /// Carriers this implementation can open as a sender (output).
    pub fn can_send(self) -> bool {
        matches!(self, Carrier::Tcp | Carrier::FastTcp | Carrier::Text | Carrier::TextAck | Carrier::Udp | Carrier::Shm)
    }

    /// The carrier list a YARP port advertises in its `offers`/`accepts` properties.
    pub const OFFERS: &'static str = "http name_ser local tcp fast_tcp mcast udp text text_ack shm";
}

/// Errors in the connection protocol.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    /// The first 8 bytes name no known carrier.
    #[error("unknown carrier magic {0:02x?}")]
    UnknownCarrier([u8; 8]),
    /// An index did not start with YA-number 10.
    #[error("bad message index header {0:02x?}")]
    BadIndex([u8; 8]),
    /// A message larger than the configured limit.
    #[error("message of {size} bytes exceeds the limit of {limit}")]
    TooLarge {
        /// Declared size.
        size: u64,
        /// Configured limit.
        limit: usize,
    },
    /// A negative block length.
    #[error("negative block length {0}")]
    NegativeLength(i32),
    /// A port command header that is not `.. ~ x 0 1`.
    #[error("bad port command header {0:02x?}")]
    BadCommand([u8; 8]),
    /// A sender name longer than YARP allows or not UTF-8.
    #[error("bad sender name: {0}")]
    BadName(String),
    /// The peer sent something else than an ack.
    #[error("expected an ack, got {0:02x?}")]
    BadAck([u8; 8]),
    /// A text line longer than the limit.
    #[error("text line longer than {0} bytes")]
    LineTooLong(usize),
    /// A bad `shm` ring description or ring record.
    #[error("shm: {0}")]
    Shm(String),
}

/// Maximum sender-name length YARP accepts in a handshake.
pub const MAX_NAME: usize = 1000;

/// Appends the sender's connection header: magic + name (binary: `i32(len+1)`, name, NUL;
/// text: name and CRLF).
pub fn encode_header(carrier: Carrier, sender: &str, out: &mut Vec<u8>) {
    out.extend_from_slice(&carrier.magic());
    if carrier.is_binary() {
        put_i32(out, sender.len() as i32 + 1);
        out.extend_from_slice(sender.as_bytes());
        out.push(0);
    } else {
        out.extend_from_slice(sender.as_bytes());
        out.extend_from_slice(b"\r\n");
    }
}

/// Decodes the sender name of a binary handshake from `buf` (after the magic):
/// `Ok(Some((name, consumed)))`, or `Ok(None)` if more bytes are needed.
pub fn decode_binary_name(buf: &[u8]) -> Result<Option<(String, usize)>, WireError> {
    if buf.len() < 4 {
        return Ok(None);
    }
    let n = i32::from_le_bytes([buf[0], buf[1], buf[2], buf[3]]);
    if n < 1 || n as usize > MAX_NAME {
        return Err(WireError::BadName(format!("length {n}")));
    }
    let n = n as usize;
    if buf.len() < 4 + n {
        return Ok(None);
    }
    let raw = &buf[4..4 + n];
    let raw = raw.split(|&c| c == 0).next().unwrap_or(&[]);
    let s = std::str::from_utf8(raw).map_err(|_| WireError::BadName("not UTF-8".into()))?;
    Ok(Some((s.to_owned(), 4 + n)))
}

/// The port command at the start of each message payload.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Command {
    /// User data follows; `reply`: the sender waits for a reply (`~d`) or not (`~D`).
    Data {
        /// Sender waits for a reply.
        reply: bool,
        /// Envelope text (e.g. a Stamp `"count time"`), if any.
        envelope: Option<String>,
    },
    /// An administrative Bottle follows (`~a`); a reply is always produced.
    Admin,
    /// Close this connection (`q`).
    Close,
    /// Remove the input from this sender (`~/sender`), used by udp disconnects.
    RemoveInput(String),
    /// Another legacy text command (`*`, `/port`, `!/port`, `r`).
    Other(String),
}

/// The 8-byte port-command header for a one-letter command.
fn letter_header(c: u8) -> [u8; 8] {
    [0, 0, 0, 0, b'~', c, 0, 1]
}

/// Appends the port-command header (and string, if any) to `out`.
pub fn encode_command(cmd: &Command, out: &mut Vec<u8>) {
    let string = |s: &str, out: &mut Vec<u8>| {
        put_i32(out, s.len() as i32 + 1);
        out.extend_from_slice(&[b'~', 0, 0, 1]);
        out.extend_from_slice(s.as_bytes());
        out.push(0);
    };
    match cmd {
        Command::Data { reply, envelope } => encode_data_command(*reply, envelope.as_deref(), out),
        Command::Admin => out.extend_from_slice(&letter_header(b'a')),
        Command::Close => string("q", out),
        Command::RemoveInput(s) => string(&format!("~{s}"), out),
        Command::Other(s) => string(s, out),
    }
}

/// Appends the command of a data message (`~d`/`~D`, or `"d <envelope>"` / `"D <envelope>"`)
/// without allocating.
pub fn encode_data_command(reply: bool, envelope: Option<&str>, out: &mut Vec<u8>) {
    let letter = if reply { b'd' } else { b'D' };
    match envelope {
        None => out.extend_from_slice(&letter_header(letter)),
        Some(e) => {
            put_i32(out, e.len() as i32 + 3);
            out.extend_from_slice(&[b'~', 0, 0, 1, letter, b' ']);
            out.extend_from_slice(e.as_bytes());
            out.push(0);
        }
    }
}

/// Interprets a command string (binary string form or a text carrier's command line).
pub fn command_from_str(s: &str) -> Command {
    let s = s.trim_end_matches(['\0', '\r', '\n']);
    let (head, rest) = match s.split_once(' ') {
        Some((h, r)) => (h, Some(r)),
        None => (s, None),
    };
    // Envelope text is cut at the first control byte, as YARP does.
    let envelope = rest.map(|r| r.split(|c: char| (c as u32) < 0x20).next().unwrap_or("").to_string());
    match head {
        "d" => Command::Data { reply: true, envelope },
        "D" => Command::Data { reply: false, envelope },
        "a" => Command::Admin,
        "q" => Command::Close,
        h if h.starts_with('~') && h.len() > 1 => Command::RemoveInput(h[1..].to_string()),
        _ => Command::Other(s.to_string()),
    }
}

/// Decodes the port command at the start of a binary payload; returns it and its length.
pub fn decode_command(p: &[u8]) -> Result<(Command, usize), WireError> {
    if p.len() < 8 {
        let mut h = [0u8; 8];
        h[..p.len()].copy_from_slice(p);
        return Err(WireError::BadCommand(h));
    }
    let h: [u8; 8] = p[..8].try_into().unwrap();
    if h[4] != b'~' {
        return Err(WireError::BadCommand(h));
    }
    let n = i32::from_le_bytes([h[0], h[1], h[2], h[3]]);
    if h[5] != 0 {
        let cmd = match h[5] {
            b'd' => Command::Data { reply: true, envelope: None },
            b'D' => Command::Data { reply: false, envelope: None },
            b'a' => Command::Admin,
            b'q' => Command::Close,
            c => Command::Other((c as char).to_string()),
        };
        return Ok((cmd, 8));
    }
    if n < 0 || 8 + n as usize > p.len() {
        return Err(WireError::BadCommand(h));
    }
    let raw = &p[8..8 + n as usize];
    let s = String::from_utf8_lossy(raw.split(|&c| c == 0).next().unwrap_or(&[]));
    Ok((command_from_str(&s), 8 + n as usize))
}

/// Appends one complete binary message (index, port command, payload) and returns the offset
/// of the payload within `out`. `payload` is the user data (e.g. Bottle bytes) and may be
/// empty. Everything goes in one block: YARP's receivers sum the block lengths, and block
/// boundaries carry no meaning. Nothing is allocated beyond `out`'s growth.
pub fn encode_message(cmd: &Command, payload: &[u8], out: &mut Vec<u8>) -> usize {
    let r: Result<usize, std::convert::Infallible> = encode_message_with(
        out,
        |o| encode_command(cmd, o),
        |o| {
            o.extend_from_slice(payload);
            Ok(())
        },
    );
    match r {
        Ok(at) => at,
        Err(e) => match e {},
    }
}

/// Like [`encode_message`], with the command and the payload written by callbacks straight
/// into `out` (e.g. [`encode_data_command`] and a Bottle or serde encoder), so that nothing is
/// copied or allocated. On error `out` is left truncated to its original length.
pub fn encode_message_with<E>(
    out: &mut Vec<u8>,
    command: impl FnOnce(&mut Vec<u8>),
    payload: impl FnOnce(&mut Vec<u8>) -> Result<(), E>,
) -> Result<usize, E> {
    let start = out.len();
    out.extend_from_slice(&ya_number(10));
    out.extend_from_slice(&[1, 1, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff]);
    put_i32(out, 0); // block length, patched below
    put_i32(out, 0); // the one reply-length slot
    let body = out.len();
    command(out);
    let payload_at = out.len();
    if let Err(e) = payload(out) {
        out.truncate(start);
        return Err(e);
    }
    let len = (out.len() - body) as i32;
    out[start + 18..start + 22].copy_from_slice(&len.to_le_bytes());
    Ok(payload_at)
}

/// Appends the index and the port command of a message whose payload of `payload_len` bytes
/// the caller sends right after (a scatter write from its own buffer, with no copy).
pub fn encode_message_header(out: &mut Vec<u8>, command: impl FnOnce(&mut Vec<u8>), payload_len: usize) {
    let start = out.len();
    let r: Result<usize, std::convert::Infallible> = encode_message_with(out, command, |_| Ok(()));
    let _ = r;
    let len = (out.len() - start - INDEX_LEN + payload_len) as i32;
    out[start + 18..start + 22].copy_from_slice(&len.to_le_bytes());
}

/// Length of the index that [`encode_message`] writes before the port command.
pub const INDEX_LEN: usize = 8 + 10 + 4 + 4;

/// Parses a message index at the start of `buf`: returns `(header_len, payload_len)` or
/// `None` when more bytes are needed. `payload_len` is the sum of all block and reply lengths.
pub fn decode_index(buf: &[u8], limit: usize) -> Result<Option<(usize, usize)>, WireError> {
    if buf.len() < 18 {
        if buf.len() >= 8 && parse_ya_number(buf) != Some(10) {
            return Err(WireError::BadIndex(buf[..8].try_into().unwrap()));
        }
        return Ok(None);
    }
    if parse_ya_number(buf) != Some(10) {
        return Err(WireError::BadIndex(buf[..8].try_into().unwrap()));
    }
    let nblocks = buf[8] as usize;
    let nreply = buf[9] as usize;
    let hdr = 18 + 4 * (nblocks + nreply);
    if buf.len() < hdr {
        return Ok(None);
    }
    let mut total: u64 = 0;
    for i in 0..nblocks + nreply {
        let o = 18 + 4 * i;
        let l = i32::from_le_bytes([buf[o], buf[o + 1], buf[o + 2], buf[o + 3]]);
        if l < 0 {
            return Err(WireError::NegativeLength(l));
        }
        total += l as u64;
    }
    if total > limit as u64 {
        return Err(WireError::TooLarge { size: total, limit });
    }
    Ok(Some((hdr, total as usize)))
}

/// A decoded binary message: its command and the range of user data within the input.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Frame {
    /// The port command.
    pub command: Command,
    /// Bytes consumed from the input for this whole message.
    pub consumed: usize,
    /// Start of user data (after the command) within the input.
    pub data_start: usize,
}

/// Decodes one whole binary message from the start of `buf`, or `Ok(None)` if incomplete.
pub fn decode_frame(buf: &[u8], limit: usize) -> Result<Option<Frame>, WireError> {
    let Some((hdr, len)) = decode_index(buf, limit)? else {
        return Ok(None);
    };
    if buf.len() < hdr + len {
        return Ok(None);
    }
    let (command, clen) = decode_command(&buf[hdr..hdr + len])?;
    Ok(Some(Frame { command, consumed: hdr + len, data_start: hdr + clen }))
}

/// Reads one text line from `buf` (dropping `\r` and `\0`, as YARP does): returns the line and
/// bytes consumed, or `None` if no complete line is there yet. Stateless: a reader of a
/// growing buffer should keep a [`LineReader`], which never rescans what it has seen.
pub fn decode_line(buf: &[u8], limit: usize) -> Result<Option<(String, usize)>, WireError> {
    LineReader::new(limit).next_line(buf)
}

/// Parses a text carrier's Bottle, which may continue over lines (trailing `\`, or unbalanced
/// brackets): returns the joined text and bytes consumed, or `None` if incomplete. Stateless;
/// see [`TextBottleReader`] for a growing buffer.
pub fn decode_text_bottle(buf: &[u8], limit: usize) -> Result<Option<(String, usize)>, WireError> {
    TextBottleReader::new(limit).next_bottle(buf)
}

/// Finds text lines in a buffer that grows as bytes arrive, scanning each byte once: the
/// reader remembers how far it looked for the newline. The line limit is enforced as bytes
/// arrive, so a peer that never sends a newline is cut off at `limit` bytes, not at the
/// port's `max_message`.
///
/// Between calls the caller may append to the buffer, and must not consume from it except
/// the bytes a returned line reports.
#[derive(Clone, Debug)]
pub struct LineReader {
    scanned: usize,
    limit: usize,
}

impl LineReader {
    /// A reader of lines of at most `limit` bytes (terminator excluded).
    pub fn new(limit: usize) -> LineReader {
        LineReader { scanned: 0, limit }
    }

    /// The next complete line at the start of `buf` and the bytes it took, newline included.
    pub fn next_line(&mut self, buf: &[u8]) -> Result<Option<(String, usize)>, WireError> {
        let from = self.scanned.min(buf.len());
        match buf[from..].iter().position(|&c| c == b'\n') {
            Some(off) => {
                let i = from + off;
                self.scanned = 0;
                if i > self.limit {
                    return Err(WireError::LineTooLong(self.limit));
                }
                let line = &buf[..i];
                let text = if line.iter().any(|&c| c == b'\r' || c == 0) {
                    let raw: Vec<u8> = line.iter().copied().filter(|&c| c != b'\r' && c != 0).collect();
                    String::from_utf8_lossy(&raw).into_owned()
                } else {
                    String::from_utf8_lossy(line).into_owned()
                };
                Ok(Some((text, i + 1)))
            }
            None => {
                self.scanned = buf.len();
                if buf.len() > self.limit {
                    return Err(WireError::LineTooLong(self.limit));
                }
                Ok(None)
            }
        }
    }
}

/// Assembles a text Bottle that may continue over several lines (a trailing `\`, or brackets
/// and quotes still open), keeping what it has joined and the bracket state between calls:
/// each byte is scanned once however the Bottle arrives. The whole Bottle, all its lines,
/// is bounded by `limit`.
///
/// The same contract as [`LineReader`]: between calls the buffer may grow but keeps its
/// start until a Bottle is returned.
#[derive(Clone, Debug)]
pub struct TextBottleReader {
    lines: LineReader,
    text: String,
    used: usize,
    state: crate::bottle::TextBalance,
    limit: usize,
}

impl TextBottleReader {
    /// A reader of text Bottles of at most `limit` bytes.
    pub fn new(limit: usize) -> TextBottleReader {
        TextBottleReader {
            lines: LineReader::new(limit),
            text: String::new(),
            used: 0,
            state: Default::default(),
            limit,
        }
    }

    /// The next complete text Bottle at the start of `buf` and the bytes it took.
    pub fn next_bottle(&mut self, buf: &[u8]) -> Result<Option<(String, usize)>, WireError> {
        loop {
            let rest = buf.get(self.used..).unwrap_or(&[]);
            // What is left of the limit for this line, so that the Bottle as a whole is bounded.
            self.lines.limit = self.limit.saturating_sub(self.used);
            let Some((line, n)) = self.lines.next_line(rest).map_err(|_| WireError::LineTooLong(self.limit))? else {
                return Ok(None);
            };
            self.used += n;
            if let Some(stripped) = line.strip_suffix('\\') {
                self.state.feed(stripped);
                self.text.push_str(stripped);
                continue;
            }
            self.state.feed(&line);
            self.text.push_str(&line);
            if self.state.is_complete() {
                let used = std::mem::take(&mut self.used);
                self.state = Default::default();
                return Ok(Some((std::mem::take(&mut self.text), used)));
            }
            self.state.feed("\n");
            self.text.push('\n');
        }
    }
}

/// The 8 bytes an `shm` sender opens its connection with (no YARP carrier starts so).
pub const SHM_MAGIC: [u8; 8] = *b"SHMRING1";

/// Version of the `shm` ring layout and descriptor.
pub const SHM_VERSION: u32 = 1;

/// Longest ring path an `shm` descriptor may carry.
pub const MAX_SHM_PATH: usize = 256;

/// What an `shm` sender says after its name: where its ring is. The receiver maps that file
/// (after checking that it is a ring of this size, owned by its own user, with this token),
/// answers like a `tcp` receiver, and from then on reads messages from the ring.
///
/// Wire form: `u32 version`, `u64 capacity`, 16 token bytes, `u32 path length`, path bytes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ShmDescriptor {
    /// Bytes of the ring's data area (a multiple of 8).
    pub capacity: u64,
    /// Random bytes that the file's header must repeat, so that a stale or foreign file with
    /// the same name is never taken for this connection's ring.
    pub token: [u8; 16],
    /// The file that holds the ring (in `/dev/shm`).
    pub path: String,
}

/// Appends the wire form of an `shm` descriptor.
pub fn encode_shm_descriptor(d: &ShmDescriptor, out: &mut Vec<u8>) {
    out.extend_from_slice(&SHM_VERSION.to_le_bytes());
    out.extend_from_slice(&d.capacity.to_le_bytes());
    out.extend_from_slice(&d.token);
    out.extend_from_slice(&(d.path.len() as u32).to_le_bytes());
    out.extend_from_slice(d.path.as_bytes());
}

/// Decodes an `shm` descriptor from the start of `buf`: `Ok(Some((descriptor, consumed)))`,
/// or `Ok(None)` if more bytes are needed. Never reads or allocates beyond
/// [`MAX_SHM_PATH`] path bytes.
pub fn decode_shm_descriptor(buf: &[u8]) -> Result<Option<(ShmDescriptor, usize)>, WireError> {
    const FIXED: usize = 4 + 8 + 16 + 4;
    if buf.len() < FIXED {
        return Ok(None);
    }
    let version = u32::from_le_bytes(buf[0..4].try_into().unwrap());
    if version != SHM_VERSION {
        return Err(WireError::Shm(format!("ring version {version}, this side speaks {SHM_VERSION}")));
    }
    let capacity = u64::from_le_bytes(buf[4..12].try_into().unwrap());
    let token: [u8; 16] = buf[12..28].try_into().unwrap();
    let n = u32::from_le_bytes(buf[28..32].try_into().unwrap()) as usize;
    if n == 0 || n > MAX_SHM_PATH {
        return Err(WireError::Shm(format!("ring path of {n} bytes")));
    }
    if buf.len() < FIXED + n {
        return Ok(None);
    }
    let path = std::str::from_utf8(&buf[FIXED..FIXED + n])
        .map_err(|_| WireError::Shm("ring path is not UTF-8".into()))?
        .to_string();
    Ok(Some((ShmDescriptor { capacity, token, path }, FIXED + n)))
}

/// Bytes of an `shm` ring record's header: `u32 length`, `u32 kind`, little-endian.
pub const RING_RECORD_HEADER: usize = 8;

/// One record of an `shm` ring, as its header says. Records start at multiples of 8 and never
/// wrap: a record that would cross the end of the ring is preceded by a pad to the end.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RingRecord {
    /// A whole binary frame (index, command, payload) of this many bytes follows the header.
    Frame(usize),
    /// Skip to the start of the ring.
    Pad,
}

/// Checks the header of the record at `pos` of a ring of `capacity` bytes: a frame must fit
/// before the ring's end and within `limit` (the largest frame accepted).
pub fn decode_ring_record(header: u64, pos: usize, capacity: usize, limit: usize) -> Result<RingRecord, WireError> {
    let len = (header & 0xffff_ffff) as usize;
    match header >> 32 {
        1 => {
            if len == 0 || len > limit {
                return Err(WireError::Shm(format!("ring record of {len} bytes (limit {limit})")));
            }
            match pos.checked_add(RING_RECORD_HEADER + len) {
                Some(end) if end <= capacity => Ok(RingRecord::Frame(len)),
                _ => Err(WireError::Shm(format!("ring record of {len} bytes at {pos} crosses the end of {capacity}"))),
            }
        }
        2 => Ok(RingRecord::Pad),
        k => Err(WireError::Shm(format!("unknown ring record kind {k}"))),
    }
}

/// The header word of a ring record (see [`decode_ring_record`]).
pub fn encode_ring_record(record: RingRecord) -> u64 {
    match record {
        RingRecord::Frame(len) => (1u64 << 32) | len as u64,
        RingRecord::Pad => 2u64 << 32,
    }
}

/// The data messages a client sent on a binary (`tcp`, `fast_tcp`) connection, read from
/// the connection's first byte (its header): `(envelope, payload)` per data frame, admin
/// frames skipped. For reading recorded traffic: it stops at the first incomplete or
/// malformed frame (frames over 16 MiB count as malformed).
pub fn recorded_client_messages(c2s: &[u8]) -> Vec<(Option<String>, &[u8])> {
    let mut out = Vec::new();
    if c2s.len() < 8 || parse_ya_number(c2s).is_none() {
        return out;
    }
    let Ok(Some((_, n))) = decode_binary_name(&c2s[8..]) else { return out };
    let mut pos = 8 + n;
    while let Ok(Some(f)) = decode_frame(&c2s[pos..], 1 << 24) {
        if let Command::Data { envelope, .. } = &f.command {
            out.push((envelope.clone(), &c2s[pos + f.data_start..pos + f.consumed]));
        }
        pos += f.consumed;
    }
    out
}

/// The encoded Bottles a server sent back on a binary connection (the header reply and the
/// acks skipped), read from the connection's first byte; stops at the first bytes that are
/// not a Bottle within the default limits.
pub fn recorded_server_replies(s2c: &[u8]) -> Vec<&[u8]> {
    let mut out = Vec::new();
    let mut pos = 8;
    while pos < s2c.len() {
        if s2c[pos..].starts_with(&ACK) {
            pos += 8;
            continue;
        }
        match crate::bottle::Bottle::measure_prefix(&s2c[pos..], &crate::bottle::Limits::default()) {
            Ok(n) => {
                out.push(&s2c[pos..pos + n]);
                pos += n;
            }
            Err(_) => break,
        }
    }
    out
}

/// What `tcp`/`fast_tcp` receivers answer to the handshake: their own port number.
pub fn header_reply(port: u16) -> [u8; 8] {
    ya_number(port as i32)
}

/// How a receiver starts the one text line that refuses a connection instead of the
/// handshake reply (YARP's own receivers answer an unknown carrier the same way): the reason
/// follows, then CRLF.
pub const REFUSAL: &str = "* Error. ";

/// True when `reply` (the first bytes that came back instead of a handshake reply, 8 or
/// more) starts a refusal line.
pub fn is_refusal(reply: &[u8]) -> bool {
    let n = reply.len().min(REFUSAL.len());
    n >= 8 && reply[..n] == REFUSAL.as_bytes()[..n]
}

/// The reason of a refusal line, if `reply` (what came back instead of a handshake reply)
/// starts with one.
pub fn refusal_reason(reply: &[u8]) -> Option<String> {
    let rest = reply.strip_prefix(REFUSAL.as_bytes())?;
    let end = rest.iter().position(|&c| c == b'\r' || c == b'\n').unwrap_or(rest.len());
    Some(String::from_utf8_lossy(&rest[..end]).into_owned())
}

/// The error text a YARP port writes to a connection whose carrier it does not know.
pub const PROTOCOL_NOT_FOUND: &str = "* Error. Protocol not found.\r\n* Hello. You appear to be trying to communicate with a YARP Port.\r\n* The first 8 bytes sent to a YARP Port are critical for identifying the\r\n* protocol you wish to speak.\r\n* The first 8 bytes you sent were not associated with any particular protocol.\r\n* If you are a human, try typing \"CONNECT foo\" followed by a <RETURN>.\r\n* The 8 bytes \"CONNECT \" (not including the quotes) indicate that\r\n* you wish to talk the \"text\" protocol.\r\n* This message brought to you by the port you are now connected to.\r\n*** end of message\r\n";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn magic_table_matches_yarp() {
        assert_eq!(Carrier::Tcp.magic(), [0x59, 0x41, 0xe4, 0x1e, 0, 0, 0x52, 0x50]);
        assert_eq!(Carrier::FastTcp.magic(), [0x59, 0x41, 0x64, 0x1e, 0, 0, 0x52, 0x50]);
        assert_eq!(Carrier::Udp.magic(), [0x59, 0x41, 0x61, 0x1e, 0, 0, 0x52, 0x50]);
        assert_eq!(Carrier::from_magic(&[0x59, 0x41, 0xe1, 0x1e, 0, 0, 0x52, 0x50]), Some(Carrier::Udp));
        assert_eq!(Carrier::from_magic(&[0x59, 0x41, 0xe2, 0x1e, 0, 0, 0x52, 0x50]), Some(Carrier::Mcast));
        for c in [Carrier::Tcp, Carrier::FastTcp, Carrier::Text, Carrier::TextAck, Carrier::NameSer] {
            assert_eq!(Carrier::from_magic(&c.magic()), Some(c));
        }
    }

    #[test]
    fn close_message_matches_capture() {
        let mut out = Vec::new();
        encode_message(&Command::Close, &[], &mut out);
        let expect = [
            0x59, 0x41, 0x0a, 0, 0, 0, 0x52, 0x50, 1, 1, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x0a, 0, 0, 0,
            0, 0, 0, 0, 2, 0, 0, 0, 0x7e, 0, 0, 1, 0x71, 0,
        ];
        assert_eq!(out, expect);
        let f = decode_frame(&out, 1 << 20).unwrap().unwrap();
        assert_eq!(f.command, Command::Close);
    }

    #[test]
    fn envelope_command_parses() {
        let (c, n) = decode_command(b"\x09\x00\x00\x00~\x00\x00\x01D 4597 0\x00").unwrap();
        assert_eq!(c, Command::Data { reply: false, envelope: Some("4597 0".into()) });
        assert_eq!(n, 17);
    }
}

/// Datagram framing of the `udp` (and `mcast`) carrier: `u32 crc32(data)`, `i32 packet#`,
/// then `data`, a slice of the same index + payload bytes as on tcp. The packet number
/// restarts at 0 with each message; `-1` marks an interrupt datagram, to be ignored.
pub mod dgram {
    /// Header bytes before the data of each datagram.
    pub const HEADER: usize = 8;
    /// Largest datagram YARP sends (header included).
    pub const MAX: usize = 65499;

    const fn table() -> [u32; 256] {
        let mut t = [0u32; 256];
        let mut i = 0;
        while i < 256 {
            let mut c = i as u32;
            let mut k = 0;
            while k < 8 {
                c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
                k += 1;
            }
            t[i] = c;
            i += 1;
        }
        t
    }
    static TABLE: [u32; 256] = table();

    /// CRC-32 (poly 0xEDB88320, init and final xor 0xFFFFFFFF: zlib's crc32).
    pub fn crc32(data: &[u8]) -> u32 {
        let mut c = 0xFFFF_FFFFu32;
        for &b in data {
            c = TABLE[((c ^ b as u32) & 0xff) as usize] ^ (c >> 8);
        }
        c ^ 0xFFFF_FFFF
    }

    /// Appends the datagrams of one message to `out`, calling `emit(range)` for each.
    pub fn split(
        message: &[u8],
        max: usize,
        mut emit: impl FnMut(&[u8]) -> std::io::Result<()>,
    ) -> std::io::Result<()> {
        let chunk = max.saturating_sub(HEADER).max(1);
        let mut d = Vec::with_capacity(max.min(message.len() + HEADER));
        for (n, part) in message.chunks(chunk).enumerate() {
            d.clear();
            d.extend_from_slice(&crc32(part).to_le_bytes());
            d.extend_from_slice(&(n as i32).to_le_bytes());
            d.extend_from_slice(part);
            emit(&d)?;
        }
        Ok(())
    }

    /// Checks one datagram: returns its packet number and data, or `None` when the CRC is
    /// wrong or the datagram is too short.
    pub fn parse(d: &[u8]) -> Option<(i32, &[u8])> {
        if d.len() < HEADER {
            return None;
        }
        let crc = u32::from_le_bytes([d[0], d[1], d[2], d[3]]);
        let n = i32::from_le_bytes([d[4], d[5], d[6], d[7]]);
        let data = &d[HEADER..];
        if n == -1 {
            return Some((-1, data)); // interrupt datagram: its CRC is not checked
        }
        (crc32(data) == crc).then_some((n, data))
    }

    #[cfg(test)]
    mod tests {
        #[test]
        fn crc_matches_zlib() {
            assert_eq!(super::crc32(b"123456789"), 0xCBF4_3926);
            assert_eq!(super::crc32(b""), 0);
        }
    }
}

const ADMIN_HELP: &[&str] = &[
    "[help]                  # give this help",
    "[ver]                   # report protocol version information",
    "[add] $portname         # add an output connection",
    "[add] $portname $car    # add an output with a given protocol",
    "[del] $portname         # remove an input or output connection",
    "[list] [in]             # list input connections",
    "[list] [out]            # list output connections",
    "[list] [in]  $portname  # give details for input",
    "[list] [out] $portname  # give details for output",
    "[prop] [get]            # get all user-defined port properties",
    "[prop] [get] $prop      # get a user-defined port property (prop, val)",
    "[prop] [set] $prop $val # set a user-defined port property (prop, val)",
];

/// The answer of a port (and of a name server) to the admin command `[help]`: `[many]` and one line per admin command we implement (real YARP
/// 3.5 also lists port monitors and QoS commands, which we do not implement).
pub fn admin_help() -> crate::Bottle {
    let mut b = crate::Bottle::new().with(crate::vocab("many"));
    for h in ADMIN_HELP {
        b.push(*h);
    }
    b
}
