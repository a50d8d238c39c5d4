//! Delivery: what every receiving carrier hands its messages to. A [`Handler`] (a port, or
//! the name server) takes each data message, answers it now or later, or asks the
//! connection to wait for room; [`deliver`] runs that exchange for every carrier alike.

use std::future::Future;
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;
use tokio::sync::{oneshot, Notify};

use crate::sync::Relock;
use crate::wire::{Carrier, WireError};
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

/// An answer that comes after its request was taken.
#[derive(Debug)]
pub(crate) struct Later {
    /// Encoded Bottle bytes, or raw bytes that go on the wire as they are.
    pub(crate) bytes: Vec<u8>,
    /// `bytes` are raw (the name server's old-style text answers).
    pub(crate) raw: bool,
}

/// What the receiving side did with a data message.
pub(crate) enum Delivery {
    /// Taken; nothing to answer.
    Done,
    /// Taken; the answer (encoded Bottle bytes) has been appended to the reply buffer.
    Replied,
    /// Taken; the answer will come later, from the application or a blocking task.
    Later(oneshot::Receiver<Later>),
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
    /// Serve `tcp` / `fast_tcp` inputs on threads of their own, polling this long before a
    /// blocking read ([`super::threaded`]); `None`: on the I/O runtime.
    fn input_thread(&self) -> Option<Duration> {
        None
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
pub(crate) async fn flush(s: &mut TcpStream, out: &mut Vec<u8>) -> Result<(), ConnError> {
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

/// What a request answered later (`None`: its sender was dropped) leaves in `answer`.
pub(crate) fn later_answer<H: Handler>(got: Option<Later>, h: &H, conn: &ConnState, answer: &mut Vec<u8>) -> Answer {
    match got {
        Some(Later { bytes, raw }) => {
            answer.extend_from_slice(&bytes);
            if raw {
                Answer::Raw
            } else {
                Answer::Bottle
            }
        }
        // The port is closing and dropped what it held: no reply.
        None if !conn.is_alive() || h.is_closed() => Answer::Closed,
        // The application dropped the request: an empty Bottle, so clients never hang.
        None => {
            Bottle::new().encode_into(answer);
            Answer::Bottle
        }
    }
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
                // The answer comes from the application (or a blocking task), unless the
                // connection or its port closes first: then the connection ends, and the
                // client learns at once that no reply is coming (its read sees the close).
                let got = tokio::select! {
                    r = rx => r,
                    _ = conn.wait_closed() => return Ok(Answer::Closed),
                };
                return Ok(later_answer(got.ok(), h.as_ref(), conn, answer));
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
