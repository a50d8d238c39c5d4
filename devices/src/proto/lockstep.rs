//! The one-round-trip lockstep exchange: our extension of the `ClockServer` interface on
//! `/clock/rpc`, for clients that want a remote lockstep loop as fast as an in-process one.
//!
//! The standard barrier (see `crate::nws::host`) costs a lockstep tick four hand-offs: the
//! streamed commands, their flush, `stepSimulationAndWait`, and the state messages that follow
//! its reply on other connections. `stepWithCommands` folds them into one RPC: the request
//! carries the streamed commands (each exactly as it would travel on a part's `command:i`)
//! and the state ports the client wants; the server applies the commands at the first of the
//! `n` ticks (after anything already queued on `command:i`), steps, and replies with the
//! stamp of the last tick and, for each state port asked for, the very bytes that port
//! published for that tick. The ports are still written as usual, so other readers
//! (yarpscope, loggers) see the same stream. A server that does not know the method
//! (gazebo-yarp-plugins' clock) answers anything but [`Reply::Done`]; clients then fall back
//! to the standard barrier.
//!
//! On the wire, both are plain (unspecialised) Bottles:
//!
//! ```text
//! request: "stepWithCommands" n k  (command_port sender basis blob) × k  m  state_port × m
//! reply:   [ok] count time m  blob × m          or   [fail] "why"
//! ```
//!
//! `command_port` is a part's `command:i` (e.g. `/icubSim/all_joints/command:i`), `sender`
//! the name the command would have come from (the client's `command:o`: the watchdog and
//! the lease key on it), `basis` the stamp count of the state the command was computed from
//! (-1 for none), and `blob` the streamed command's encoded Bottle. `n = 0` applies the
//! commands without stepping and returns the current state. Decoders borrow from the
//! message (no copy, no allocation beyond the caller's reusable span lists) and bound every
//! length by the bytes present.

use std::ops::Range;

use yarp_lite::bottle::tag;
use yarp_lite::Vocab;

use super::vocab as v;
use super::ProtoError;

/// The method name.
pub const METHOD: &str = "stepWithCommands";

/// Most commands or state ports in one exchange (a robot has tens of ports, not thousands).
pub const MAX_ENTRIES: usize = 256;

/// One command of a request, as byte ranges into the request.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CommandSpan {
    /// The part's `command:i` port name.
    pub port: Range<usize>,
    /// The sender's name.
    pub sender: Range<usize>,
    /// The stamp count the command was computed from (-1: none).
    pub basis: i32,
    /// The streamed command's encoded Bottle.
    pub data: Range<usize>,
}

/// A decoded request: ranges into the bytes it was decoded from.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Request {
    /// Ticks to step.
    pub ticks: u32,
    /// The commands.
    pub commands: Vec<CommandSpan>,
    /// The state ports wanted, in reply order.
    pub states: Vec<Range<usize>>,
}

/// A decoded reply: the stamp of the last tick and the state messages, as ranges.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ReplySpans {
    /// Stamp count of the last tick.
    pub count: i32,
    /// Its time (s).
    pub time: f64,
    /// One encoded state message per port asked for.
    pub states: Vec<Range<usize>>,
}

/// What a server answered.
#[derive(Clone, Debug, PartialEq)]
pub enum Reply {
    /// The step was done; the spans are in the caller's [`ReplySpans`].
    Done,
    /// The server refused, and why (or it does not know the method).
    Refused(String),
}

/// True when `bytes` is a `stepWithCommands` request (a cheap look at its first item).
pub fn is_request(bytes: &[u8]) -> bool {
    let mut r = Cursor { b: bytes, at: 0 };
    (|| -> Result<bool, ProtoError> {
        r.list_header()?;
        Ok(r.tag()? == tag::STRING && r.string()? == METHOD.as_bytes())
    })()
    .unwrap_or(false)
}

/// Writes a request, reusing `out`. `commands` are (port, sender, basis, encoded command).
pub fn encode_request<'a>(
    out: &mut Vec<u8>,
    ticks: u32,
    commands: impl ExactSizeIterator<Item = (&'a str, &'a str, i32, &'a [u8])>,
    states: impl ExactSizeIterator<Item = &'a str>,
) {
    out.clear();
    let (k, m) = (commands.len(), states.len());
    put(out, tag::LIST);
    put(out, (4 + 4 * k + m) as i32);
    string(out, METHOD.as_bytes());
    int(out, ticks.min(i32::MAX as u32) as i32);
    int(out, k as i32);
    for (port, sender, basis, data) in commands {
        string(out, port.as_bytes());
        string(out, sender.as_bytes());
        int(out, basis);
        put(out, tag::BLOB);
        put(out, data.len() as i32);
        out.extend_from_slice(data);
    }
    int(out, m as i32);
    for s in states {
        string(out, s.as_bytes());
    }
}

/// Decodes a request into `req` (its lists reused).
pub fn decode_request(bytes: &[u8], req: &mut Request) -> Result<(), ProtoError> {
    req.commands.clear();
    req.states.clear();
    let mut r = Cursor { b: bytes, at: 0 };
    let items = r.list_header()?;
    if r.tag()? != tag::STRING || r.string()? != METHOD.as_bytes() {
        return Err(layout("stepWithCommands", "the method name", r.at));
    }
    let ticks = r.tagged_int("ticks")?;
    req.ticks = u32::try_from(ticks).map_err(|_| layout("ticks", "a count >= 0", r.at))?;
    let k = r.count("commands")?;
    for _ in 0..k {
        let port = r.tagged_string("command port")?;
        let sender = r.tagged_string("sender")?;
        let basis = r.tagged_int("basis")?;
        if r.tag()? != tag::BLOB {
            return Err(layout("command", "a blob", r.at));
        }
        let data = r.blob()?;
        req.commands.push(CommandSpan { port, sender, basis, data });
    }
    let m = r.count("state ports")?;
    for _ in 0..m {
        let s = r.tagged_string("state port")?;
        req.states.push(s);
    }
    if items != 4 + 4 * k + m {
        return Err(layout("stepWithCommands", "as many items as its counts say", r.at));
    }
    r.end()
}

/// Writes the `[ok]` reply header; then call [`push_state`] once per port asked for, `m` in all.
pub fn begin_reply(out: &mut Vec<u8>, count: i32, time: f64, m: usize) {
    out.clear();
    put(out, tag::LIST);
    put(out, (4 + m) as i32);
    put(out, tag::VOCAB32);
    put(out, v::OK.0 as i32);
    int(out, count);
    put(out, tag::FLOAT64);
    out.extend_from_slice(&time.to_le_bytes());
    int(out, m as i32);
}

/// Appends one state message to a reply begun by [`begin_reply`].
pub fn push_state(out: &mut Vec<u8>, state: &[u8]) {
    put(out, tag::BLOB);
    put(out, state.len() as i32);
    out.extend_from_slice(state);
}

/// Writes a `[fail] "why"` reply.
pub fn encode_refusal(out: &mut Vec<u8>, why: &str) {
    out.clear();
    put(out, tag::LIST);
    put(out, 2);
    put(out, tag::VOCAB32);
    put(out, v::FAIL.0 as i32);
    string(out, why.as_bytes());
}

/// Decodes a reply into `spans`. A well-formed Bottle that is not our `[ok]` reply (a
/// refusal, or a server that does not know the method) is [`Reply::Refused`]; bytes that
/// start as our reply and then break are an error.
pub fn decode_reply(bytes: &[u8], spans: &mut ReplySpans) -> Result<Reply, ProtoError> {
    spans.states.clear();
    let mut r = Cursor { b: bytes, at: 0 };
    let items = match r.list_header() {
        Ok(n) => n,
        Err(_) => return Ok(Reply::Refused(describe(bytes))),
    };
    let head = match (items, r.tag()) {
        (1.., Ok(tag::VOCAB32)) => Vocab(r.i32()? as u32),
        _ => return Ok(Reply::Refused(describe(bytes))),
    };
    if head != v::OK {
        return Ok(Reply::Refused(describe(bytes)));
    }
    spans.count = r.tagged_int("count")?;
    if r.tag()? != tag::FLOAT64 {
        return Err(layout("time", "a float64", r.at));
    }
    spans.time = f64::from_le_bytes(r.take(8)?.try_into().expect("8 bytes"));
    let m = r.count("states")?;
    if items != 4 + m {
        return Err(layout("reply", "as many items as its count says", r.at));
    }
    for _ in 0..m {
        if r.tag()? != tag::BLOB {
            return Err(layout("state", "a blob", r.at));
        }
        let s = r.blob()?;
        spans.states.push(s);
    }
    r.end()?;
    Ok(Reply::Done)
}

/// A refusal's text: the reason of `[fail] "why"`, else the whole Bottle as text.
fn describe(bytes: &[u8]) -> String {
    match yarp_lite::Bottle::decode(bytes) {
        Ok(b) => match (b.get(0).and_then(yarp_lite::Value::as_vocab), b.get(1).and_then(yarp_lite::Value::as_str)) {
            (Some(x), Some(why)) if x == v::FAIL => why.to_string(),
            _ => format!("the server answered {}", b.to_text()),
        },
        Err(e) => format!("the server answered bytes that are not a Bottle ({e})"),
    }
}

fn put(out: &mut Vec<u8>, x: i32) {
    out.extend_from_slice(&x.to_le_bytes());
}

fn int(out: &mut Vec<u8>, x: i32) {
    put(out, tag::INT32);
    put(out, x);
}

fn string(out: &mut Vec<u8>, s: &[u8]) {
    put(out, tag::STRING);
    put(out, s.len() as i32);
    out.extend_from_slice(s);
}

fn layout(what: &'static str, expected: &'static str, at: usize) -> ProtoError {
    ProtoError::Layout { what, expected, found: format!("something else at byte {at}") }
}

/// A bounded reader: every length is checked against the bytes left before it is used.
struct Cursor<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> Cursor<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], ProtoError> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.b.len()).ok_or(ProtoError::Truncated(self.at))?;
        let s = &self.b[self.at..end];
        self.at = end;
        Ok(s)
    }
    fn i32(&mut self) -> Result<i32, ProtoError> {
        Ok(i32::from_le_bytes(self.take(4)?.try_into().expect("4 bytes")))
    }
    fn tag(&mut self) -> Result<i32, ProtoError> {
        self.i32()
    }
    fn list_header(&mut self) -> Result<usize, ProtoError> {
        if self.tag()? != tag::LIST {
            return Err(layout("message", "a plain list", self.at));
        }
        let n = self.i32()?;
        usize::try_from(n).map_err(|_| layout("message", "a count >= 0", self.at))
    }
    fn len(&mut self) -> Result<usize, ProtoError> {
        let n = self.i32()?;
        let n = usize::try_from(n).map_err(|_| layout("length", "a length >= 0", self.at))?;
        if n > self.b.len() - self.at {
            return Err(ProtoError::Truncated(self.at));
        }
        Ok(n)
    }
    fn string(&mut self) -> Result<&'a [u8], ProtoError> {
        let n = self.len()?;
        self.take(n)
    }
    fn blob(&mut self) -> Result<Range<usize>, ProtoError> {
        let n = self.len()?;
        let start = self.at;
        self.take(n)?;
        Ok(start..start + n)
    }
    fn tagged_string(&mut self, what: &'static str) -> Result<Range<usize>, ProtoError> {
        if self.tag()? != tag::STRING {
            return Err(layout(what, "a string", self.at));
        }
        let n = self.len()?;
        let start = self.at;
        let s = self.take(n)?;
        std::str::from_utf8(s).map_err(|_| layout(what, "UTF-8", start))?;
        Ok(start..start + n)
    }
    fn tagged_int(&mut self, what: &'static str) -> Result<i32, ProtoError> {
        if self.tag()? != tag::INT32 {
            return Err(layout(what, "an int32", self.at));
        }
        self.i32()
    }
    fn count(&mut self, what: &'static str) -> Result<usize, ProtoError> {
        let n = self.tagged_int(what)?;
        match usize::try_from(n) {
            Ok(n) if n <= MAX_ENTRIES => Ok(n),
            _ => Err(ProtoError::TooLong { what, got: n.max(0) as usize, limit: MAX_ENTRIES }),
        }
    }
    fn end(&self) -> Result<(), ProtoError> {
        if self.at != self.b.len() {
            return Err(layout("message", "nothing after its last item", self.at));
        }
        Ok(())
    }
}

/// The text of a range of `bytes` that a decoder checked to be UTF-8.
pub fn text<'a>(bytes: &'a [u8], r: &Range<usize>) -> &'a str {
    std::str::from_utf8(&bytes[r.clone()]).unwrap_or("")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_request_round_trips_and_is_a_plain_bottle() {
        let mut out = Vec::new();
        let cmd = [1u8, 2, 3];
        encode_request(
            &mut out,
            3,
            [("/r/all/command:i", "/c/all/command:o", 41, &cmd[..])].into_iter(),
            ["/r/all/stateExt:o", "/r/lf/measures:o"].into_iter(),
        );
        assert!(is_request(&out));
        let b = yarp_lite::Bottle::decode(&out).expect("a Bottle");
        assert_eq!(b.len(), 4 + 4 + 2);
        let mut req = Request::default();
        decode_request(&out, &mut req).unwrap();
        assert_eq!(req.ticks, 3);
        assert_eq!(req.commands.len(), 1);
        let c = &req.commands[0];
        assert_eq!((text(&out, &c.port), text(&out, &c.sender), c.basis), ("/r/all/command:i", "/c/all/command:o", 41));
        assert_eq!(&out[c.data.clone()], &cmd);
        let states: Vec<&str> = req.states.iter().map(|r| text(&out, r)).collect();
        assert_eq!(states, ["/r/all/stateExt:o", "/r/lf/measures:o"]);
    }

    #[test]
    fn a_reply_round_trips_and_refusals_are_told_apart() {
        let mut out = Vec::new();
        begin_reply(&mut out, 7, 0.007, 2);
        push_state(&mut out, b"abc");
        push_state(&mut out, b"");
        assert!(yarp_lite::Bottle::decode(&out).is_ok());
        let mut spans = ReplySpans::default();
        assert_eq!(decode_reply(&out, &mut spans).unwrap(), Reply::Done);
        assert_eq!((spans.count, spans.time), (7, 0.007));
        assert_eq!(&out[spans.states[0].clone()], b"abc");
        assert!(spans.states[1].is_empty());
        encode_refusal(&mut out, "the simulation is running");
        assert_eq!(decode_reply(&out, &mut spans).unwrap(), Reply::Refused("the simulation is running".into()));
        // What a server that does not know the method might say.
        let other = yarp_lite::Bottle::new().with("unknown command").encode();
        assert!(matches!(decode_reply(&other, &mut spans).unwrap(), Reply::Refused(_)));
    }

    #[test]
    fn every_cut_of_a_request_and_a_reply_is_refused() {
        let mut out = Vec::new();
        encode_request(&mut out, 1, [("/p", "/s", -1, &b"xyz"[..])].into_iter(), ["/q"].into_iter());
        let mut req = Request::default();
        for cut in 0..out.len() {
            assert!(decode_request(&out[..cut], &mut req).is_err(), "cut at {cut}");
        }
        begin_reply(&mut out, 1, 0.5, 1);
        push_state(&mut out, b"state");
        let mut spans = ReplySpans::default();
        for cut in 0..out.len() {
            assert!(!matches!(decode_reply(&out[..cut], &mut spans), Ok(Reply::Done)), "cut at {cut}");
        }
    }
}
