//! The receiving side of a connection: carrier detection, handshake reply, message loop,
//! replies and acks. Shared by ports and by the name server.

use std::future::Future;
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::sync::{oneshot, Notify};

use crate::sync::Relock;
use crate::wire::{self, Carrier, Command, WireError};
use crate::Bottle;

/// A boxed future (used only off the hot path: admin and name-server commands).
pub(crate) type BoxFuture<T> = Pin<Box<dyn Future<Output = T> + Send + 'static>>;

/// The bytes of a data message: borrowed from the connection's read buffer, or (large
/// messages) the buffer itself, which a handler that keeps the message may take as it is.
pub(crate) enum Payload<'a> {
    /// Borrowed bytes: copy them to keep them.
    Slice(&'a [u8]),
    /// An owned buffer whose bytes from the offset on are the message.
    Owned(Vec<u8>, usize),
}

impl Payload<'_> {
    /// The message bytes.
    pub(crate) fn bytes(&self) -> &[u8] {
        match self {
            Payload::Slice(s) => s,
            Payload::Owned(b, start) => &b[*start..],
        }
    }
}

/// Messages at least this large are read into a buffer of their own and handed over without
/// a copy.
pub(crate) const LARGE_MESSAGE: usize = 256 * 1024;

/// How much more room a large message's buffer is given at a time, beyond what has arrived.
const LARGE_STEP: usize = 1 << 20;

/// What the receiving side did with a data message.
pub(crate) enum Delivery {
    /// Taken; nothing to answer.
    Done,
    /// Taken; the answer (encoded Bottle bytes) has been appended to the reply buffer.
    Replied,
    /// Taken; the answer (encoded Bottle bytes) will come from the application.
    Later(oneshot::Receiver<Vec<u8>>),
    /// Taken; the answer will come from a blocking task: its bytes, and whether they go on
    /// the wire raw (true) or are an encoded Bottle (false).
    LaterAny(oneshot::Receiver<(Vec<u8>, bool)>),
    /// The input queue is full and the policy says wait: retry after `space` is notified.
    Full(Arc<Notify>),
}

/// Information about one input connection.
#[derive(Clone, Debug)]
pub struct InputInfo {
    /// The sender's port name (or `admin`, `anon_rpc`, ...).
    pub from: String,
    /// The carrier.
    pub carrier: Carrier,
    /// Peer address.
    pub peer: std::net::SocketAddr,
}

/// The live state of one input connection, shared between its task and its port.
pub(crate) struct ConnState {
    /// The sender's name, shared by every message from this connection.
    pub(crate) from: Arc<str>,
    pub(crate) info: InputInfo,
    alive: AtomicBool,
    closed: Notify,
    /// When data last arrived, in milliseconds since the process's first connection: which
    /// udp input is the longest idle when one must go.
    last_active_ms: std::sync::atomic::AtomicU64,
}

/// Milliseconds since the first call: a clock for comparing connections' last activity.
fn now_ms() -> u64 {
    static EPOCH: std::sync::OnceLock<std::time::Instant> = std::sync::OnceLock::new();
    EPOCH.get_or_init(std::time::Instant::now).elapsed().as_millis() as u64
}

impl ConnState {
    pub(crate) fn new(info: &InputInfo) -> Arc<ConnState> {
        Arc::new(ConnState {
            from: Arc::from(info.from.as_str()),
            info: info.clone(),
            alive: AtomicBool::new(true),
            closed: Notify::new(),
            last_active_ms: now_ms().into(),
        })
    }

    /// Notes that data arrived now.
    pub(crate) fn touch(&self) {
        self.last_active_ms.store(now_ms(), Ordering::Relaxed);
    }

    fn last_active_ms(&self) -> u64 {
        self.last_active_ms.load(Ordering::Relaxed)
    }

    pub(crate) fn is_alive(&self) -> bool {
        self.alive.load(Ordering::Relaxed)
    }

    /// Ends the connection: its task stops at the next message or wake-up.
    pub(crate) fn kill(&self) {
        self.alive.store(false, Ordering::SeqCst);
        // notify_one keeps a permit, so a task not waiting right now still sees it.
        self.closed.notify_one();
    }

    pub(crate) async fn wait_closed(&self) {
        while self.is_alive() {
            self.closed.notified().await;
        }
    }
}

/// An open input connection of `H`: [`Handler::on_close`] runs when it goes, however the
/// connection's task ends (returned, dropped, or unwound by a panic), so no input is left
/// in the port's list as a ghost.
pub(crate) struct OpenInput<H: Handler> {
    h: Arc<H>,
    conn: Arc<ConnState>,
}

impl<H: Handler> OpenInput<H> {
    /// Registers the input with the handler ([`Handler::on_open`]).
    pub(crate) fn open(h: &Arc<H>, info: &InputInfo) -> OpenInput<H> {
        OpenInput { h: h.clone(), conn: h.on_open(info) }
    }
}

impl<H: Handler> std::ops::Deref for OpenInput<H> {
    type Target = ConnState;
    fn deref(&self) -> &ConnState {
        &self.conn
    }
}

impl<H: Handler> Drop for OpenInput<H> {
    fn drop(&mut self) {
        self.h.on_close(&self.conn);
    }
}

/// The input connections of an endpoint.
pub(crate) type Inputs = std::sync::Mutex<Vec<Arc<ConnState>>>;

/// The receiving end of a port (or name server).
pub(crate) trait Handler: Send + Sync + 'static {
    fn local_port(&self) -> u16;
    fn limits(&self) -> usize;
    /// Longest text line (or multi-line text Bottle) accepted: text carriers, the text
    /// handshake and name-server commands.
    fn text_limit(&self) -> usize;
    /// The live input connections.
    fn inputs(&self) -> &Inputs;
    /// Whether the endpoint is closing (new inputs are then refused).
    fn is_closed(&self) -> bool;
    /// Most udp inputs kept at once. A udp sender never says it has gone (a real
    /// `remote_controlboard` sends its `[add]` once, and a paused simulation sends nothing
    /// for a while), so idleness alone never ends one; past this bound the longest-idle one
    /// is evicted for the new one.
    fn max_udp_inputs(&self) -> usize {
        64
    }
    /// A new input connection: tracked until [`Handler::on_close`].
    fn on_open(&self, info: &InputInfo) -> Arc<ConnState> {
        tracing::debug!(from = %info.from, carrier = info.carrier.name(), "input connected");
        let c = ConnState::new(info);
        if self.is_closed() {
            c.kill();
        }
        let mut inputs = self.inputs().locked();
        if info.carrier == Carrier::Udp {
            let udp = || inputs.iter().filter(|c| c.info.carrier == Carrier::Udp && c.is_alive());
            if udp().count() >= self.max_udp_inputs() {
                if let Some(idle) = udp().min_by_key(|c| c.last_active_ms()) {
                    tracing::info!(from = %idle.info.from, "too many udp inputs: evicting the longest idle");
                    idle.kill();
                }
            }
        }
        inputs.push(c.clone());
        c
    }
    /// An input connection ended.
    fn on_close(&self, conn: &Arc<ConnState>) {
        self.inputs().locked().retain(|c| !Arc::ptr_eq(c, conn));
    }
    /// A data message: `data` is Bottle bytes (text carriers are converted first). An
    /// immediate answer is appended to `answer`.
    fn on_data(
        &self,
        conn: &ConnState,
        reply: bool,
        envelope: Option<&str>,
        data: &mut Payload<'_>,
        answer: &mut Vec<u8>,
    ) -> Delivery;
    /// A buffer for the connection to read a large message into (recycled by ports).
    fn take_buffer(&self) -> Vec<u8> {
        Vec::new()
    }
    fn on_admin(self: Arc<Self>, cmd: Bottle) -> BoxFuture<Bottle>;
    /// Ends the inputs from `from` (the `~/sender` command, how udp senders disconnect).
    fn remove_input(&self, _from: &str) {}
    /// A `NAME_SERVER ...` line; `None` when this endpoint is not a name server.
    fn on_name_ser(self: Arc<Self>, _line: String, _peer: std::net::SocketAddr) -> Option<BoxFuture<String>> {
        None
    }
}

pub(crate) const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(10);

/// The accepted connections of an endpoint (a port or the name server), counted against its
/// cap: handshakes in progress count too, so a flood of idle sockets cannot exhaust it.
pub(crate) struct Slots {
    live: std::sync::atomic::AtomicUsize,
    max: usize,
}

/// One taken slot, given back when the connection's task ends however it ends.
pub(crate) struct Slot(Arc<Slots>);

impl Drop for Slot {
    fn drop(&mut self) {
        self.0.live.fetch_sub(1, Ordering::SeqCst);
    }
}

impl Slots {
    pub(crate) fn new(max: usize) -> Arc<Slots> {
        Arc::new(Slots { live: Default::default(), max: max.max(1) })
    }

    fn take(self: &Arc<Self>) -> Option<Slot> {
        self.live.fetch_update(Ordering::SeqCst, Ordering::SeqCst, |n| (n < self.max).then_some(n + 1)).ok()?;
        Some(Slot(self.clone()))
    }
}

/// Serves an accepted connection on its own task if `slots` has room for it. Past the cap
/// the peer is told why in one text line (yarp-lite senders report it as
/// [`PortError::Refused`](crate::PortError::Refused)) and the socket closed.
pub(crate) fn dispatch<H: Handler>(s: TcpStream, h: Arc<H>, slots: &Arc<Slots>, endpoint: &str) {
    match slots.take() {
        Some(slot) => {
            tokio::spawn(async move {
                let _slot = slot;
                serve(s, h).await;
            });
        }
        None => {
            let line =
                format!("{}too many connections: {endpoint} accepts at most {} at once\r\n", wire::REFUSAL, slots.max);
            tracing::warn!(%endpoint, max = slots.max, "connection refused: too many connections");
            tokio::spawn(async move {
                let mut s = s;
                let _ = tokio::time::timeout(Duration::from_secs(1), s.write_all(line.as_bytes())).await;
            });
        }
    }
}

/// Serves one accepted connection until it closes. Errors end only this connection.
pub(crate) async fn serve<H: Handler>(mut s: TcpStream, h: Arc<H>) {
    let _ = s.set_nodelay(true);
    let peer = match s.peer_addr() {
        Ok(p) => p,
        Err(_) => return,
    };
    let mut magic = [0u8; 8];
    match tokio::time::timeout(HANDSHAKE_TIMEOUT, s.read_exact(&mut magic)).await {
        Ok(Ok(_)) => {}
        _ => return, // a liveness probe or an idle peer: nothing to do
    }
    let Some(carrier) = Carrier::from_magic(&magic) else {
        let _ = s.write_all(wire::PROTOCOL_NOT_FOUND.as_bytes()).await;
        tracing::debug!(?peer, "unknown carrier magic {:02x?}", magic);
        return;
    };
    let mut buf = Buf::new();
    let r = match carrier {
        Carrier::Tcp | Carrier::FastTcp | Carrier::Udp => binary(s, &mut buf, carrier, peer, &h).await,
        Carrier::Text | Carrier::TextAck => text(&mut s, &mut buf, carrier, peer, &h).await,
        Carrier::NameSer => name_ser(&mut s, &mut buf, &h, peer).await,
        Carrier::Http => {
            let _ = s
                .write_all(b"HTTP/1.0 501 Not Implemented\r\nContent-Type: text/plain\r\n\r\nyarp-lite ports do not serve http\r\n")
                .await;
            Ok(())
        }
        Carrier::Shm => super::shm::serve_input(s, &mut buf, peer, &h).await,
        Carrier::Mcast => {
            tracing::warn!(?peer, "refused an mcast connection: not supported, connect with tcp or udp");
            Ok(())
        }
    };
    if let Err(e) = r {
        tracing::debug!(?peer, "input connection ended: {e}");
    }
}

/// A growable read buffer with a consumed-prefix offset (compacted lazily).
pub(crate) struct Buf {
    pub(crate) data: Vec<u8>,
    pub(crate) start: usize,
}

impl Buf {
    pub(crate) fn new() -> Self {
        Buf { data: Vec::with_capacity(64 * 1024), start: 0 }
    }
    pub(crate) fn filled(&self) -> &[u8] {
        &self.data[self.start..]
    }
    pub(crate) fn consume(&mut self, n: usize) {
        self.start += n;
        if self.start == self.data.len() {
            self.data.clear();
            self.start = 0;
        }
    }
    /// Reads more bytes (room for at least `want` of them); `Ok(false)` at end of stream.
    pub(crate) async fn fill<R: tokio::io::AsyncRead + Unpin>(
        &mut self,
        r: &mut R,
        want: usize,
    ) -> std::io::Result<bool> {
        if self.start > 0 && (self.start > self.data.len() / 2 || self.data.capacity() - self.data.len() < 4096) {
            self.data.drain(..self.start);
            self.start = 0;
        }
        self.data.reserve(want.max(4096));
        let n = r.read_buf(&mut self.data).await?;
        Ok(n > 0)
    }
}

#[derive(Debug, thiserror::Error)]
pub(crate) enum ConnError {
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    Wire(#[from] WireError),
    #[error("bad text Bottle: {0}")]
    Text(String),
    #[error("peer closed in the middle of a message")]
    Truncated,
}

/// Flushes pending replies and acks.
async fn flush(s: &mut TcpStream, out: &mut Vec<u8>) -> Result<(), ConnError> {
    if !out.is_empty() {
        s.write_all(out).await?;
        out.clear();
    }
    Ok(())
}

/// Flushes pending output if the connection has a stream to answer on (udp has none).
async fn flush_opt(s: &mut Option<&mut TcpStream>, out: &mut Vec<u8>) -> Result<(), ConnError> {
    match s {
        Some(s) => flush(s, out).await,
        None => Ok(()),
    }
}

/// What [`deliver`] left in the answer buffer.
pub(crate) enum Answer {
    /// Nothing to send back.
    Nothing,
    /// Encoded Bottle bytes.
    Bottle,
    /// Raw bytes.
    Raw,
    /// The connection was closed while waiting.
    Closed,
}

/// Hands a data message to the handler, waiting (after flushing `out`) while its queue is
/// full or its reply is pending. The answer is left in `answer`.
#[allow(clippy::too_many_arguments)]
pub(crate) async fn deliver<H: Handler>(
    h: &Arc<H>,
    conn: &ConnState,
    mut s: Option<&mut TcpStream>,
    out: &mut Vec<u8>,
    reply: bool,
    envelope: Option<&str>,
    mut data: Payload<'_>,
    answer: &mut Vec<u8>,
) -> Result<Answer, ConnError> {
    loop {
        answer.clear();
        match h.on_data(conn, reply, envelope, &mut data, answer) {
            Delivery::Done => return Ok(Answer::Nothing),
            Delivery::Replied => return Ok(Answer::Bottle),
            Delivery::Later(rx) => {
                flush_opt(&mut s, out).await?;
                // The reply comes from the application, unless the connection or its port
                // closes first: then the connection ends, and the client learns at once that
                // no reply is coming (its read sees the socket close).
                let got = tokio::select! {
                    r = rx => r,
                    _ = conn.wait_closed() => return Ok(Answer::Closed),
                };
                match got {
                    Ok(b) => answer.extend_from_slice(&b),
                    // The port is closing and dropped what it held: no reply.
                    Err(_) if !conn.is_alive() || h.is_closed() => return Ok(Answer::Closed),
                    // The application dropped the request: an empty Bottle, so clients never hang.
                    Err(_) => Bottle::new().encode_into(answer),
                }
                return Ok(Answer::Bottle);
            }
            Delivery::LaterAny(rx) => {
                flush_opt(&mut s, out).await?;
                let got = tokio::select! {
                    r = rx => r,
                    _ = conn.wait_closed() => return Ok(Answer::Closed),
                };
                return Ok(match got {
                    Ok((b, raw)) => {
                        answer.extend_from_slice(&b);
                        if raw {
                            Answer::Raw
                        } else {
                            Answer::Bottle
                        }
                    }
                    Err(_) => Answer::Closed,
                });
            }
            Delivery::Full(space) => {
                flush_opt(&mut s, out).await?;
                let notified = space.notified();
                tokio::select! {
                    _ = notified => {}
                    _ = conn.wait_closed() => {}
                    // The queue may also empty without a notification reaching us first.
                    _ = tokio::time::sleep(Duration::from_millis(50)) => {}
                }
                if !conn.is_alive() {
                    return Ok(Answer::Closed);
                }
            }
        }
    }
}

/// Reads the sender name of a binary handshake (after the magic), within the handshake timeout.
pub(crate) async fn read_binary_name(s: &mut TcpStream, buf: &mut Buf) -> Result<String, ConnError> {
    loop {
        if let Some((name, n)) = wire::decode_binary_name(buf.filled())? {
            buf.consume(n);
            return Ok(name);
        }
        if !tokio::time::timeout(HANDSHAKE_TIMEOUT, buf.fill(s, 1004)).await.map_err(|_| ConnError::Truncated)?? {
            return Err(ConnError::Truncated);
        }
    }
}

async fn binary<H: Handler>(
    mut s: TcpStream,
    buf: &mut Buf,
    carrier: Carrier,
    peer: std::net::SocketAddr,
    h: &Arc<H>,
) -> Result<(), ConnError> {
    let from = read_binary_name(&mut s, buf).await?;
    let info = InputInfo { from, carrier, peer };
    if carrier == Carrier::Udp {
        return super::udp::serve_input(s, info, h).await;
    }
    s.write_all(&wire::header_reply(h.local_port())).await?;
    let conn = OpenInput::open(h, &info);
    binary_loop(&mut s, buf, carrier, h, &conn).await
}

async fn binary_loop<H: Handler>(
    s: &mut TcpStream,
    buf: &mut Buf,
    carrier: Carrier,
    h: &Arc<H>,
    conn: &ConnState,
) -> Result<(), ConnError> {
    let limit = h.limits();
    let mut out: Vec<u8> = Vec::with_capacity(4096);
    let mut answer: Vec<u8> = Vec::with_capacity(4096);
    let acks = carrier.acks();
    loop {
        // Handle every complete message already buffered, then flush replies and acks at once.
        while let Some(frame) = wire::decode_frame(buf.filled(), limit)? {
            if !conn.is_alive() {
                return Ok(());
            }
            let data = buf.start + frame.data_start..buf.start + frame.consumed;
            // A large message that fills the read buffer exactly is handed over as it is, and
            // the connection continues with a fresh (recycled) buffer.
            let whole = frame.consumed >= LARGE_MESSAGE
                && buf.start == 0
                && buf.data.len() == frame.consumed
                && matches!(frame.command, Command::Data { .. });
            match frame.command {
                Command::Data { reply, envelope } => {
                    let payload = if whole {
                        let fresh = h.take_buffer();
                        Payload::Owned(std::mem::replace(&mut buf.data, fresh), frame.data_start)
                    } else {
                        Payload::Slice(&buf.data[data])
                    };
                    let a = deliver(h, conn, Some(&mut *s), &mut out, reply, envelope.as_deref(), payload, &mut answer)
                        .await?;
                    match a {
                        Answer::Closed => return Ok(()),
                        Answer::Nothing => {}
                        Answer::Bottle | Answer::Raw => out.extend_from_slice(&answer),
                    }
                }
                Command::Admin => {
                    let b = Bottle::decode(&buf.data[data]).unwrap_or_default();
                    flush(s, &mut out).await?;
                    h.clone().on_admin(b).await.encode_into(&mut out);
                }
                Command::Close => {
                    if acks {
                        out.extend_from_slice(&wire::ACK);
                    }
                    flush(s, &mut out).await?;
                    let _ = s.shutdown().await;
                    return Ok(());
                }
                Command::RemoveInput(from) => h.remove_input(&from),
                Command::Other(_) => {}
            }
            if acks {
                out.extend_from_slice(&wire::ACK);
            }
            if whole {
                buf.data.clear();
                buf.start = 0;
            } else {
                buf.consume(frame.consumed);
            }
        }
        flush(s, &mut out).await?;
        let more = match wire::decode_index(buf.filled(), limit)? {
            Some((hdr, len)) if hdr + len >= LARGE_MESSAGE => {
                // Read exactly to the end of this message, into a buffer that then holds it
                // alone (see `whole` above).
                if buf.start > 0 {
                    buf.data.drain(..buf.start);
                    buf.start = 0;
                }
                let total = hdr + len;
                // Memory follows the bytes that arrive, not the size a peer declares: at most
                // one more step of LARGE_STEP than what is already here (a header announcing
                // 64 MiB and sending nothing costs 1 MiB, not 64). Vec's doubling keeps the
                // copies linear.
                let rest_len = total.saturating_sub(buf.data.len());
                buf.data.reserve(rest_len.min(LARGE_STEP.max(buf.data.len())));
                let rest = rest_len as u64;
                let mut limited = (&mut *s).take(rest);
                tokio::select! {
                    r = limited.read_buf(&mut buf.data) => r? > 0,
                    _ = conn.wait_closed() => return Ok(()),
                }
            }
            Some((hdr, len)) => tokio::select! {
                r = buf.fill(s, hdr + len) => r?,
                _ = conn.wait_closed() => return Ok(()),
            },
            None => tokio::select! {
                r = buf.fill(s, 4096) => r?,
                _ = conn.wait_closed() => return Ok(()),
            },
        };
        if !more {
            return if buf.filled().is_empty() { Ok(()) } else { Err(ConnError::Truncated) };
        }
    }
}

/// Appends an answer as a text line.
fn text_answer(kind: Answer, answer: &[u8], out: &mut Vec<u8>) {
    match kind {
        Answer::Bottle => {
            let t = Bottle::decode(answer).map(|b| b.to_text()).unwrap_or_default();
            out.extend_from_slice(t.as_bytes());
            out.extend_from_slice(b"\r\n");
        }
        Answer::Raw => out.extend_from_slice(answer),
        Answer::Nothing | Answer::Closed => out.extend_from_slice(b"\r\n"),
    }
}

/// Reads one line; `None` at end of stream or when `conn` closes.
async fn read_line(
    s: &mut TcpStream,
    buf: &mut Buf,
    limit: usize,
    conn: Option<&ConnState>,
) -> Result<Option<String>, ConnError> {
    let mut lines = wire::LineReader::new(limit);
    loop {
        if let Some((line, n)) = lines.next_line(buf.filled())? {
            buf.consume(n);
            return Ok(Some(line));
        }
        let more = match conn {
            Some(c) => tokio::select! {
                r = buf.fill(s, 4096) => r?,
                _ = c.wait_closed() => return Ok(None),
            },
            None => {
                tokio::time::timeout(HANDSHAKE_TIMEOUT, buf.fill(s, 4096)).await.map_err(|_| ConnError::Truncated)??
            }
        };
        if !more {
            return Ok(None);
        }
    }
}

/// Reads a text Bottle, which may continue over several lines.
async fn read_text_bottle(s: &mut TcpStream, buf: &mut Buf, limit: usize) -> Result<Bottle, ConnError> {
    let mut reader = wire::TextBottleReader::new(limit);
    loop {
        if let Some((t, n)) = reader.next_bottle(buf.filled())? {
            buf.consume(n);
            return Bottle::from_text(&t).map_err(|e| ConnError::Text(e.to_string()));
        }
        if !buf.fill(s, 4096).await? {
            return Err(ConnError::Truncated);
        }
    }
}

async fn text<H: Handler>(
    s: &mut TcpStream,
    buf: &mut Buf,
    carrier: Carrier,
    peer: std::net::SocketAddr,
    h: &Arc<H>,
) -> Result<(), ConnError> {
    let Some(from) = read_line(s, buf, h.text_limit(), None).await? else {
        return Ok(());
    };
    let from = from.trim().to_string();
    s.write_all(format!("Welcome {from}\r\n").as_bytes()).await?;
    let conn = OpenInput::open(h, &InputInfo { from, carrier, peer });
    text_loop(s, buf, carrier, h, &conn).await
}

async fn text_loop<H: Handler>(
    s: &mut TcpStream,
    buf: &mut Buf,
    carrier: Carrier,
    h: &Arc<H>,
    conn: &ConnState,
) -> Result<(), ConnError> {
    let limit = h.text_limit();
    let acks = carrier.acks();
    let mut out = Vec::with_capacity(1024);
    let mut answer = Vec::with_capacity(1024);
    loop {
        let Some(line) = read_line(s, buf, limit, Some(conn)).await? else {
            return Ok(());
        };
        match wire::command_from_str(&line) {
            Command::Data { reply, envelope } => {
                let bytes = read_text_bottle(s, buf, limit).await?.encode();
                let a = deliver(
                    h,
                    conn,
                    Some(&mut *s),
                    &mut out,
                    reply,
                    envelope.as_deref(),
                    Payload::Slice(&bytes),
                    &mut answer,
                )
                .await?;
                match a {
                    Answer::Closed => return Ok(()),
                    Answer::Nothing if !reply => {}
                    a => text_answer(a, &answer, &mut out),
                }
            }
            Command::Admin => {
                let b = read_text_bottle(s, buf, limit).await.unwrap_or_default();
                let r = h.clone().on_admin(b).await;
                text_answer(Answer::Bottle, &r.encode(), &mut out);
            }
            Command::Close => {
                if acks {
                    out.extend_from_slice(b"<ACK>\r\n");
                }
                flush(s, &mut out).await?;
                return Ok(());
            }
            Command::Other(ref c) if c == "*" => {
                let r = h.clone().on_admin(Bottle::new().with(crate::vocab("desc"))).await;
                for t in r.iter().filter_map(|v| v.as_str()) {
                    out.extend_from_slice(t.as_bytes());
                    out.extend_from_slice(b"\r\n");
                }
                out.extend_from_slice(b"*** end of message\r\n");
            }
            Command::RemoveInput(from) => h.remove_input(&from),
            Command::Other(_) => {
                if line.trim().is_empty() {
                    continue;
                }
            }
        }
        if acks {
            out.extend_from_slice(b"<ACK>\r\n");
        }
        flush(s, &mut out).await?;
    }
}

async fn name_ser<H: Handler>(
    s: &mut TcpStream,
    buf: &mut Buf,
    h: &Arc<H>,
    peer: std::net::SocketAddr,
) -> Result<(), ConnError> {
    // "NAME_SER" was the magic; the rest of the line is "VER <command>".
    let Some(line) = read_line(s, buf, h.text_limit(), None).await? else {
        return Ok(());
    };
    let line = line.strip_prefix("VER").unwrap_or(&line).trim().to_string();
    match h.clone().on_name_ser(line, peer) {
        Some(f) => {
            let reply = f.await;
            s.write_all(reply.as_bytes()).await?;
        }
        None => {
            s.write_all(b"*** error: this port is not a name server\r\n*** end of message\r\n").await?;
        }
    }
    let _ = s.shutdown().await;
    Ok(())
}
