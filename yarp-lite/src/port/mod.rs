//! Ports: named endpoints that stream Bottles to each other over TCP, YARP style.
//!
//! A [`Port`] listens for input connections (from any number of writers) and owns output
//! connections (to any number of readers). Writes never block the caller beyond the bound set
//! by its [`OutputPolicy`]; reads take from a queue with an explicit [`InputPolicy`]; every drop
//! is counted in [`PortStats`]. Dropping the port unregisters its name and closes its
//! connections.

mod admin;
pub(crate) use admin::help as admin_help;
pub mod rpc;
pub mod typed;

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, Weak};
use std::time::{Duration, Instant};

use tokio::sync::{oneshot, Notify};

use crate::name::{Contact, NameClient, NameError};
use crate::sync::{Relock, Rewait};
use crate::transport::delivery::{self as input, ConnState, Delivery, Handler, Payload};
pub use crate::transport::output::OutputPolicy;
use crate::transport::output::{self, Output, OutputOwner};
use crate::transport::{shm, DialError};
use crate::wire::Carrier;
use crate::{Bottle, Stamp};

/// Errors of port operations.
#[derive(Debug, thiserror::Error)]
pub enum PortError {
    /// Name server trouble.
    #[error(transparent)]
    Name(#[from] NameError),
    /// Socket trouble.
    #[error("{context}: {source}")]
    Io {
        /// What was being done.
        context: String,
        /// The socket error.
        source: std::io::Error,
    },
    /// The target of a connection is not registered.
    #[error("no port named {0} is registered")]
    NoSuchPort(String),
    /// The carrier cannot be used for this.
    #[error("carrier {0} is not supported for this connection (use tcp, fast_tcp, udp, text, text_ack or shm)")]
    UnsupportedCarrier(String),
    /// Timed out.
    #[error("{0} timed out after {1:?}")]
    Timeout(&'static str, Duration),
    /// The port has been closed.
    #[error("the port is closed")]
    Closed,
    /// The `shm` carrier could not be set up (another host, no room for the ring, or a
    /// reader that refused it).
    #[error("shm carrier: {0}")]
    Shm(String),
    /// A blocking call from async code.
    #[error(transparent)]
    BlockingInAsync(#[from] crate::runtime::BlockingInAsync),
    /// A message could not be encoded or decoded.
    #[error(transparent)]
    Serde(#[from] crate::serde::SerdeError),
    /// A received message is not a valid Bottle.
    #[error(transparent)]
    Decode(#[from] crate::DecodeError),
    /// The receiver refused the connection and said why (e.g. it has too many).
    #[error("{port} refused the connection: {reason}")]
    Refused {
        /// The port that refused.
        port: String,
        /// Its reason.
        reason: String,
    },
    /// The peer answered something unexpected.
    #[error("protocol error: {0}")]
    Protocol(String),
    /// The request got no reply (the target is a plain reader, or closed the connection).
    #[error("no reply from {0}")]
    NoReply(String),
}

/// What a reading port keeps when messages arrive faster than they are read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InputPolicy {
    /// Keep only the newest message (what a controller wants from a state stream).
    Latest,
    /// Keep up to this many, dropping the oldest when full (drops are counted).
    Fifo(usize),
    /// Keep up to this many and stop reading the sockets when full, so that writers feel
    /// back-pressure: nothing is dropped here.
    Lossless(usize),
}

/// Options of a port.
#[derive(Clone, Debug)]
pub struct PortOptions {
    /// Input queue policy.
    pub input: InputPolicy,
    /// Output queue policy.
    pub output: OutputPolicy,
    /// Largest message accepted from the network, in bytes.
    pub max_message: usize,
    /// Longest text line accepted from the network, in bytes (default 1 MiB): a text-carrier
    /// Bottle with all its continuation lines, the text handshake, admin commands. Enforced as
    /// the bytes arrive, so a peer that never ends its line costs at most this much memory.
    pub max_text: usize,
    /// Connections accepted at once (default 1024), handshakes in progress included; past
    /// it a connection is refused with a text line saying why, which a yarp-lite sender
    /// reports as [`PortError::Refused`].
    pub max_connections: usize,
    /// udp inputs kept at once (default 64). A udp input is never ended for being idle (a
    /// real `remote_controlboard` sends its `[add]` once; a paused simulation sends nothing
    /// for a while); past this bound the longest-idle one is evicted for the new one.
    pub max_udp_inputs: usize,
    /// Local address to listen on (default all interfaces, any free TCP port).
    pub listen: SocketAddr,
    /// How long [`Port::read_blocking`] keeps looking at an empty queue, yielding the CPU
    /// between looks, before it sleeps (default 100 µs; zero sleeps at once). The library's
    /// I/O thread that receives the message is usually woken on the reader's CPU; a
    /// yielding reader lets it run there and finds the message without being woken from
    /// another CPU, which costs tens of microseconds on a VM whose idle CPUs halt (ping-pong
    /// here: 23-31 µs instead of 80-110 µs). The price is at most this much CPU per read
    /// that has to wait. Threads under a real-time policy (`SCHED_FIFO`, `SCHED_RR`) never
    /// poll: their yield would keep the I/O thread off their CPU.
    pub read_poll: Duration,
    /// Bytes of the shared-memory ring of each `shm` output connection at first (default
    /// 1 MiB, reserved in memory when the connection opens; kept within 64 KiB..=1 GiB). A
    /// message larger than the ring waits while the connection is renewed with a ring that
    /// holds four of it; one larger than 1 GiB is dropped and counted. Set it to a few times
    /// the largest message to skip the renewal.
    pub shm_ring: usize,
}

impl Default for PortOptions {
    fn default() -> Self {
        PortOptions {
            input: InputPolicy::Fifo(100),
            output: OutputPolicy::non_blocking(64),
            max_message: 64 << 20,
            max_text: 1 << 20,
            max_connections: 1024,
            max_udp_inputs: 64,
            listen: "0.0.0.0:0".parse().unwrap(),
            read_poll: Duration::from_micros(100),
            shm_ring: shm::DEFAULT_RING,
        }
    }
}

/// How a port is opened: its name, its network and its options, then one of the `open`
/// methods for the kind of port wanted. Each kind opens async or blocking, the blocking
/// twin running the async one on the library's runtime.
///
/// ```no_run
/// use yarp_lite::{InputPolicy, Network, Port};
/// let net = Network::from_config()?;
/// let state = Port::builder("/ctrl/state:i").network(&net).input(InputPolicy::Latest).open_blocking()?;
/// let typed = Port::builder("/ctrl/ref:o").network(&net).buffered_blocking::<Vec<f64>>()?;
/// let rpc = Port::builder("/ctrl/rpc:i").network(&net).rpc_server_blocking()?;
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Debug)]
#[must_use = "a builder opens nothing until one of its `open` methods is called"]
pub struct PortBuilder {
    name: String,
    net: Option<Network>,
    opts: PortOptions,
    input_set: bool,
}

impl PortBuilder {
    /// The network (name server) to register on; without it, the process-wide network of
    /// `yarp.conf` ([`Network::default_network`]).
    pub fn network(mut self, net: &Network) -> Self {
        self.net = Some(net.clone());
        self
    }

    /// All options at once (replaces any set before). Their input policy counts as chosen
    /// (see [`PortBuilder::rpc_server`]) only when it is not the default one.
    pub fn options(mut self, opts: PortOptions) -> Self {
        self.input_set = opts.input != PortOptions::default().input;
        self.opts = opts;
        self
    }

    /// The input queue's policy ([`PortOptions::input`]).
    pub fn input(mut self, policy: InputPolicy) -> Self {
        self.opts.input = policy;
        self.input_set = true;
        self
    }

    /// The output queues' policy ([`PortOptions::output`]).
    pub fn output(mut self, policy: OutputPolicy) -> Self {
        self.opts.output = policy;
        self
    }

    /// The local address to listen on ([`PortOptions::listen`]).
    pub fn listen(mut self, addr: SocketAddr) -> Self {
        self.opts.listen = addr;
        self
    }

    /// The largest message accepted ([`PortOptions::max_message`]).
    pub fn max_message(mut self, bytes: usize) -> Self {
        self.opts.max_message = bytes;
        self
    }

    /// The most connections accepted at once ([`PortOptions::max_connections`]).
    pub fn max_connections(mut self, n: usize) -> Self {
        self.opts.max_connections = n;
        self
    }

    /// The longest text line accepted ([`PortOptions::max_text`]).
    pub fn max_text(mut self, bytes: usize) -> Self {
        self.opts.max_text = bytes;
        self
    }

    fn parts(self) -> Result<(Network, String, PortOptions), PortError> {
        let net = match self.net {
            Some(n) => n,
            None => Network::default_network()?,
        };
        Ok((net, self.name, self.opts))
    }

    /// Opens a plain [`Port`]: reads queue by the input policy, requests that want a reply
    /// are taken as plain data.
    pub async fn open(self) -> Result<Port, PortError> {
        let (net, name, opts) = self.parts()?;
        Port::open_inner(net, name, opts, false).await
    }

    /// Blocking [`PortBuilder::open`].
    pub fn open_blocking(self) -> Result<Port, PortError> {
        crate::runtime::block_on(self.open())?
    }

    /// Opens a [`BufferedPort<T>`](crate::BufferedPort), carrying one serde type.
    pub async fn buffered<T: serde::Serialize + serde::de::DeserializeOwned>(
        self,
    ) -> Result<crate::BufferedPort<T>, PortError> {
        Ok(crate::BufferedPort::from_port(self.open().await?))
    }

    /// Blocking [`PortBuilder::buffered`].
    pub fn buffered_blocking<T: serde::Serialize + serde::de::DeserializeOwned>(
        self,
    ) -> Result<crate::BufferedPort<T>, PortError> {
        crate::runtime::block_on(self.buffered())?
    }

    /// Opens an [`RpcServer`](crate::RpcServer): requests are answered through
    /// [`Message::reply`] or a handler. Unless an input policy was chosen, requests queue
    /// losslessly up to 1000 (a client past that waits: nothing is dropped), never by the
    /// plain ports' default `Fifo(100)`, which would drop requests.
    pub async fn rpc_server(mut self) -> Result<crate::RpcServer, PortError> {
        if !self.input_set {
            self.opts.input = InputPolicy::Lossless(1000);
        }
        let (net, name, opts) = self.parts()?;
        Ok(crate::RpcServer::from_port(Port::open_inner(net, name, opts, true).await?))
    }

    /// Blocking [`PortBuilder::rpc_server`].
    pub fn rpc_server_blocking(self) -> Result<crate::RpcServer, PortError> {
        crate::runtime::block_on(self.rpc_server())?
    }
}

/// Counters of a port; every dropped message is counted here.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PortStats {
    /// Messages written (once per `write`, whatever the number of connections).
    pub written: u64,
    /// Messages dropped from output queues (slow or dead readers).
    pub output_dropped: u64,
    /// Messages received.
    pub received: u64,
    /// Messages dropped from the input queue (policy `Latest` or `Fifo` overflow).
    pub input_dropped: u64,
    /// Open input connections.
    pub inputs: usize,
    /// Output connections.
    pub outputs: usize,
}

/// A received message: Bottle bytes, with its envelope and sender read atomically with it.
#[derive(Debug)]
pub struct Message {
    /// Holds the encoded Bottle from `start` on (large messages keep the bytes where the
    /// socket put them, framing included, rather than being copied).
    buf: Vec<u8>,
    start: usize,
    /// End of the Bottle in `buf`; the envelope text, if any, follows it (no allocation of
    /// its own).
    end: usize,
    has_envelope: bool,
    /// Sender port name.
    pub from: Arc<str>,
    reply: Option<oneshot::Sender<Vec<u8>>>,
    /// Where `data`'s buffer goes back when the message is dropped.
    pool: Option<Arc<BufPool>>,
}

/// Receive buffers recycled between messages, so that a steady stream costs no allocation.
struct BufPool(Mutex<PoolInner>);

struct PoolInner {
    free: Vec<Vec<u8>>,
    bytes: usize,
}

impl Default for BufPool {
    fn default() -> Self {
        // Room for every kept buffer up front: giving one back never grows the list (that
        // would allocate on the reader's thread).
        BufPool(Mutex::new(PoolInner { free: Vec::with_capacity(BufPool::KEEP), bytes: 0 }))
    }
}

impl BufPool {
    const KEEP: usize = 64;
    /// Bytes the pool may hold in all: big messages are recycled too (fresh large buffers
    /// cost page faults), but an idle port never pins more than this.
    const MAX_BYTES: usize = 64 << 20;

    fn take(&self) -> Vec<u8> {
        let mut p = self.0.locked();
        match p.free.pop() {
            Some(b) => {
                p.bytes -= b.capacity();
                b
            }
            None => Vec::new(),
        }
    }

    fn give(&self, mut b: Vec<u8>) {
        let mut p = self.0.locked();
        if p.free.len() < Self::KEEP && p.bytes + b.capacity() <= Self::MAX_BYTES {
            b.clear();
            p.bytes += b.capacity();
            p.free.push(b);
        }
    }
}

impl std::fmt::Debug for BufPool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("BufPool")
    }
}

impl Drop for Message {
    fn drop(&mut self) {
        if let Some(p) = self.pool.take() {
            p.give(std::mem::take(&mut self.buf));
        }
    }
}

impl Message {
    /// The encoded Bottle.
    pub fn data(&self) -> &[u8] {
        &self.buf[self.start..self.end]
    }

    /// The envelope text (YARP `Stamp`: `"count time"`), if the sender attached one.
    pub fn envelope(&self) -> Option<&str> {
        if self.has_envelope {
            std::str::from_utf8(&self.buf[self.end..]).ok()
        } else {
            None
        }
    }

    /// Takes the encoded Bottle out of the message.
    pub fn into_data(mut self) -> Vec<u8> {
        self.pool = None;
        let mut b = std::mem::take(&mut self.buf);
        b.truncate(self.end);
        b.drain(..self.start);
        b
    }

    /// Decodes the Bottle.
    pub fn bottle(&self) -> Result<Bottle, crate::DecodeError> {
        Bottle::decode(self.data())
    }

    /// Decodes a typed message.
    pub fn decode<'a, T: serde::Deserialize<'a>>(&'a self) -> Result<T, crate::serde::SerdeError> {
        crate::serde::from_bytes(self.data())
    }

    /// The envelope as a YARP [`Stamp`]; [`Stamp::NONE`] (count -1) when the sender attached
    /// none, or an envelope that is not a stamp.
    pub fn stamp(&self) -> Stamp {
        self.envelope().and_then(Stamp::from_envelope).unwrap_or(Stamp::NONE)
    }

    /// True when the sender waits for a reply.
    pub fn wants_reply(&self) -> bool {
        self.reply.is_some()
    }

    /// Sends the reply (RPC servers). Without a call, dropping the message replies with an
    /// empty Bottle so that the client never hangs.
    pub fn reply(mut self, b: &Bottle) {
        if let Some(tx) = self.reply.take() {
            let _ = tx.send(b.encode());
        }
    }

    /// Sends an already-encoded reply.
    pub fn reply_encoded(mut self, bytes: Vec<u8>) {
        if let Some(tx) = self.reply.take() {
            let _ = tx.send(bytes);
        }
    }
}

/// A callback that answers requests inline on the connection task (fastest RPC path).
pub type RequestHandler = dyn Fn(&[u8], &mut Vec<u8>) + Send + Sync;

struct Queue {
    q: Mutex<VecDeque<Message>>,
    cond: Condvar,
    data: Notify,
    space: Arc<Notify>,
    free: Arc<BufPool>,
}

pub(crate) struct Core {
    name: String,
    contact: Mutex<Contact>,
    opts: PortOptions,
    /// Answers `d` (reply-wanted) messages through [`Message::reply`] (an RPC server)
    /// instead of ignoring the reply request (a plain reader).
    rpc_server: bool,
    net: Network,
    closed: AtomicBool,
    inputs: input::Inputs,
    /// The output connections, copy-on-write: a writer takes a snapshot (an `Arc` clone, no
    /// allocation) and writes without holding the lock, so a writer that waits for a slow
    /// reader never holds up another writer, a connect or a disconnect.
    outputs: Mutex<Arc<Vec<Arc<Output>>>>,
    queue: Queue,
    handler: Mutex<Option<Arc<RequestHandler>>>,
    written: AtomicU64,
    output_dropped: Arc<AtomicU64>,
    received: AtomicU64,
    input_dropped: AtomicU64,
    frames: Mutex<output::FramePool>,
    /// Scratch for the index and command of directly written messages.
    header: Mutex<Vec<u8>>,
    local_port: u16,
    shutdown: Notify,
}

impl Handler for Core {
    fn local_port(&self) -> u16 {
        self.local_port
    }
    fn limits(&self) -> usize {
        self.opts.max_message
    }
    fn text_limit(&self) -> usize {
        self.opts.max_text.min(self.opts.max_message)
    }
    fn max_udp_inputs(&self) -> usize {
        self.opts.max_udp_inputs
    }
    fn inputs(&self) -> &input::Inputs {
        &self.inputs
    }
    fn is_closed(&self) -> bool {
        self.closed.load(Ordering::SeqCst)
    }
    fn on_data(
        &self,
        conn: &ConnState,
        reply: bool,
        envelope: Option<&str>,
        data: &mut Payload<'_>,
        answer: &mut Vec<u8>,
    ) -> Delivery {
        // Cloned out first: an `if let` on the lock itself would hold it while the handler
        // runs, and a handler that panics would poison it for every later connection.
        let handler = self.handler.locked().clone();
        if let Some(h) = handler {
            self.received.fetch_add(1, Ordering::Relaxed);
            h(data.bytes(), answer);
            return if reply { Delivery::Replied } else { Delivery::Done };
        }
        let mut q = self.queue.q.locked();
        if self.closed.load(Ordering::SeqCst) {
            // Closing: nothing more is queued (a request gets no reply, which its client
            // sees at once as the ack without one).
            return Delivery::Done;
        }
        let cap = match self.opts.input {
            InputPolicy::Latest => 1,
            InputPolicy::Fifo(n) | InputPolicy::Lossless(n) => n.max(1),
        };
        if q.len() >= cap {
            if let InputPolicy::Lossless(_) = self.opts.input {
                return Delivery::Full(self.queue.space.clone());
            }
            q.pop_front();
            self.input_dropped.fetch_add(1, Ordering::Relaxed);
        }
        let (tx, rx) = if reply && self.rpc_server {
            let (tx, rx) = oneshot::channel();
            (Some(tx), Some(rx))
        } else {
            (None, None)
        };
        let (mut buf, start) = match std::mem::replace(data, Payload::Slice(&[])) {
            Payload::Owned(b, start) => (b, start),
            Payload::Slice(d) => {
                let mut b = self.queue.free.take();
                b.extend_from_slice(d);
                (b, 0)
            }
        };
        let end = buf.len();
        if let Some(e) = envelope {
            buf.extend_from_slice(e.as_bytes());
        }
        q.push_back(Message {
            buf,
            start,
            end,
            has_envelope: envelope.is_some(),
            from: conn.from.clone(),
            reply: tx,
            pool: Some(self.queue.free.clone()),
        });
        self.received.fetch_add(1, Ordering::Relaxed);
        drop(q);
        self.queue.cond.notify_one();
        self.queue.data.notify_one();
        match rx {
            Some(rx) => Delivery::Later(rx),
            None => Delivery::Done,
        }
    }
    fn remove_input(&self, from: &str) {
        Core::remove_input(self, from);
    }
    fn take_buffer(&self) -> Vec<u8> {
        self.queue.free.take()
    }
    fn on_admin(self: Arc<Self>, cmd: Bottle) -> input::BoxFuture<Bottle> {
        Box::pin(async move { admin::handle(&self, cmd).await })
    }
}

impl OutputOwner for Core {
    fn sender(&self) -> &str {
        &self.name
    }
    fn is_closed(&self) -> bool {
        self.closed.load(Ordering::Relaxed)
    }
    fn locate(&self, target: &str) -> input::BoxFuture<Result<Option<SocketAddr>, ()>> {
        let net = self.net.clone();
        let target = target.to_string();
        Box::pin(async move {
            match net.lookup(&target).await {
                Ok(Some(c)) => c.resolve().await.map(Some).map_err(|_| ()),
                Ok(None) => Ok(None),
                Err(_) => Err(()),
            }
        })
    }
    fn remove(&self, out: &Arc<Output>) {
        Arc::make_mut(&mut *self.outputs.locked()).retain(|o| !Arc::ptr_eq(o, out));
    }
}

impl From<DialError> for PortError {
    fn from(e: DialError) -> PortError {
        match e {
            DialError::Io { context, source } => PortError::Io { context, source },
            DialError::Timeout(what, after) => PortError::Timeout(what, after),
            DialError::Protocol(m) => PortError::Protocol(m),
            DialError::Refused { port, reason } => PortError::Refused { port, reason },
            DialError::Shm(m) => PortError::Shm(m),
            DialError::CannotSend(c) => PortError::UnsupportedCarrier(c.into()),
        }
    }
}

impl Core {
    fn check_open(&self) -> Result<(), PortError> {
        if self.closed.load(Ordering::Relaxed) {
            Err(PortError::Closed)
        } else {
            Ok(())
        }
    }

    fn stats(&self) -> PortStats {
        PortStats {
            written: self.written.load(Ordering::Relaxed),
            output_dropped: self.output_dropped.load(Ordering::Relaxed),
            received: self.received.load(Ordering::Relaxed),
            input_dropped: self.input_dropped.load(Ordering::Relaxed),
            inputs: self.inputs.locked().len(),
            outputs: self.outputs.locked().len(),
        }
    }

    /// Opens an output connection to `target` (a registered port name) with `carrier`.
    pub(crate) async fn add_output(self: &Arc<Self>, target: &str, carrier: Carrier) -> Result<(), PortError> {
        if !carrier.can_send() {
            return Err(PortError::UnsupportedCarrier(carrier.name().into()));
        }
        if self.outputs.locked().iter().any(|o| o.target == target && !o.is_closed()) {
            return Ok(());
        }
        let contact = self.net.lookup(target).await?.ok_or_else(|| PortError::NoSuchPort(target.to_string()))?;
        let addr = contact.resolve().await?;
        let opts = output::OutputOptions { dropped: self.output_dropped.clone(), shm_ring: self.opts.shm_ring };
        let out = Output::connect(self.clone(), &contact.name, addr, carrier, opts).await?;
        Arc::make_mut(&mut *self.outputs.locked()).push(out);
        Ok(())
    }

    pub(crate) fn remove_output(&self, target: &str) -> bool {
        let mut guard = self.outputs.locked();
        let outs = Arc::make_mut(&mut *guard);
        let before = outs.len();
        outs.retain(|o| {
            if o.target == target {
                o.close();
                false
            } else {
                true
            }
        });
        before != outs.len()
    }

    pub(crate) fn remove_input(&self, from: &str) -> bool {
        let inputs = self.inputs.locked();
        let mut found = false;
        for c in inputs.iter().filter(|c| c.info.from == from) {
            c.kill();
            found = true;
        }
        found
    }

    /// The output connections now, and the instant by which this write must be done with
    /// all of them (`None` when it may not wait at all): `max_wait` bounds the whole write,
    /// not each connection.
    fn write_targets(&self) -> (Arc<Vec<Arc<Output>>>, Option<Instant>) {
        let outputs = self.outputs.locked().clone();
        let wait = self.opts.output.max_wait;
        let deadline = if wait.is_zero() || outputs.is_empty() { None } else { Some(Instant::now() + wait) };
        (outputs, deadline)
    }

    /// Sends already-encoded payload bytes. Connections whose socket is free get them straight
    /// from `payload` (scatter write, no copy); the others share one queued frame.
    fn write_parts(&self, envelope: Option<&str>, payload: &[u8]) {
        self.written.fetch_add(1, Ordering::Relaxed);
        let (outputs, deadline) = self.write_targets();
        if outputs.is_empty() {
            return;
        }
        // Taken out of its lock for the whole write, so no other writer waits on it; a writer
        // that finds it taken starts a buffer of its own.
        let mut header = std::mem::take(&mut *self.header.locked());
        header.clear();
        crate::wire::encode_message_header(
            &mut header,
            |o| crate::wire::encode_data_command(false, envelope, o),
            payload.len(),
        );
        let mut frame: Option<Arc<output::Frame>> = None;
        for o in outputs.iter() {
            o.push_parts(&header, payload, &self.opts.output, deadline, || {
                frame
                    .get_or_insert_with(|| {
                        let r: Result<_, std::convert::Infallible> =
                            self.frames.locked().encode_with(false, envelope, |out| {
                                out.extend_from_slice(payload);
                                Ok(())
                            });
                        match r {
                            Ok(f) => f,
                            Err(e) => match e {},
                        }
                    })
                    .clone()
            });
        }
        *self.header.locked() = header;
    }

    fn write_with<E>(
        &self,
        envelope: Option<&str>,
        payload: impl FnOnce(&mut Vec<u8>) -> Result<(), E>,
    ) -> Result<(), E> {
        let frame = self.frames.locked().encode_with(false, envelope, payload)?;
        self.written.fetch_add(1, Ordering::Relaxed);
        let (outputs, deadline) = self.write_targets();
        for o in outputs.iter() {
            o.push(frame.clone(), &self.opts.output, deadline);
        }
        Ok(())
    }

    /// Closes the port's own side at once, without a network round trip: refuses new data,
    /// ends every connection, drops what the queue holds. Returns false if it was closed
    /// already.
    fn close_local(&self) -> bool {
        if self.closed.swap(true, Ordering::SeqCst) {
            return false;
        }
        let closing = std::mem::take(&mut *self.outputs.locked());
        for o in closing.iter() {
            o.close();
        }
        for c in self.inputs.locked().iter() {
            c.kill();
        }
        // Drop what the queue holds: unanswered requests release their connections (which
        // end, telling their clients), and nothing keeps buffers of a closed port.
        let held: Vec<Message> = self.queue.q.locked().drain(..).collect();
        drop(held);
        self.queue.space.notify_waiters();
        self.shutdown.notify_one();
        self.queue.cond.notify_all();
        self.queue.data.notify_waiters();
        self.net.forget(&self.name);
        true
    }

    /// Removes the name from the name server if it still points at this port (a restarted
    /// peer may own it now). Blocking: a name-server round trip, bounded by its timeout.
    fn unregister_blocking(name: &str, me: &Contact, net: &Network) -> Result<(), NameError> {
        let Some(nc) = net.client() else { return Ok(()) };
        match nc.query(name)? {
            Some(c) if c.port == me.port => nc.unregister(name),
            _ => Ok(()),
        }
    }

    /// The last handle went without [`Port::close`]: close now, and unregister in the
    /// background when this thread belongs to an async runtime (a runtime worker must not
    /// wait for the name server), inline otherwise.
    fn close_on_drop(&self) {
        if !self.close_local() {
            return;
        }
        let (name, me, net) = (self.name.clone(), self.contact.locked().clone(), self.net.clone());
        let unregister = move || {
            if let Err(e) = Core::unregister_blocking(&name, &me, &net) {
                tracing::debug!(port = %name, "unregister on drop: {e}");
            }
        };
        if tokio::runtime::Handle::try_current().is_ok() {
            drop(crate::runtime::handle().spawn_blocking(unregister));
        } else {
            unregister();
        }
    }
}

/// The network a port lives on: which name server, with which timeouts.
#[derive(Clone)]
pub struct Network {
    inner: Arc<NetInner>,
}

struct NetInner {
    client: Option<NameClient>,
    ports: Mutex<Vec<Weak<Core>>>,
    watchdog: AtomicBool,
    reregister_period: Duration,
}

impl std::fmt::Debug for Network {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Network").field("name_server", &self.inner.client.as_ref().map(|c| c.addr())).finish()
    }
}

static DEFAULT_NET: std::sync::OnceLock<Mutex<Option<Network>>> = std::sync::OnceLock::new();

impl Network {
    /// A network whose name server is at `addr`.
    pub fn with_name_server(addr: SocketAddr) -> Network {
        Network::from_client(Some(NameClient::new(addr, Duration::from_secs(2))))
    }

    /// A network with the name server of `yarp.conf` (see [`crate::name::NameServerConfig`]).
    pub fn from_config() -> Result<Network, NameError> {
        Ok(Network::from_client(Some(NameClient::from_config()?)))
    }

    /// The process-wide network from `yarp.conf`, created on first use.
    pub fn default_network() -> Result<Network, NameError> {
        let cell = DEFAULT_NET.get_or_init(|| Mutex::new(None));
        let mut g = cell.locked();
        if let Some(n) = g.as_ref() {
            return Ok(n.clone());
        }
        let n = Network::from_config()?;
        *g = Some(n.clone());
        Ok(n)
    }

    fn from_client(client: Option<NameClient>) -> Network {
        Network {
            inner: Arc::new(NetInner {
                client,
                ports: Mutex::new(Vec::new()),
                watchdog: AtomicBool::new(false),
                reregister_period: Duration::from_millis(1000),
            }),
        }
    }

    /// The name server client.
    pub fn client(&self) -> Option<&NameClient> {
        self.inner.client.as_ref()
    }

    fn client_or_err(&self) -> Result<NameClient, PortError> {
        self.inner
            .client
            .clone()
            .ok_or_else(|| PortError::Name(NameError::BadReply("no name server configured".into())))
    }

    /// Looks up a port (off the async threads: the name client is blocking and bounded).
    pub async fn lookup(&self, name: &str) -> Result<Option<Contact>, PortError> {
        let nc = self.client_or_err()?;
        let name = name.to_string();
        let r = crate::runtime::handle().spawn_blocking(move || nc.query(&name)).await;
        Ok(r.map_err(|e| PortError::Protocol(e.to_string()))??)
    }

    fn forget(&self, name: &str) {
        self.inner.ports.locked().retain(|w| w.upgrade().map(|c| c.name != name).unwrap_or(false));
    }

    fn track(&self, core: &Arc<Core>) {
        self.inner.ports.locked().push(Arc::downgrade(core));
        if !self.inner.watchdog.swap(true, Ordering::SeqCst) {
            let inner = Arc::downgrade(&self.inner);
            let spawned =
                std::thread::Builder::new().name("yarp-lite-names".into()).spawn(move || reregister_loop(inner));
            if let Err(e) = spawned {
                // The ports work without it; only a name server restart goes unrepaired.
                tracing::error!("cannot start the name watchdog thread: {e}");
                self.inner.watchdog.store(false, Ordering::SeqCst);
            }
        }
    }
}

/// Re-registers live ports whose registration vanished (e.g. the name server restarted).
fn reregister_loop(inner: Weak<NetInner>) {
    loop {
        let Some(net) = inner.upgrade() else { return };
        let period = net.reregister_period;
        let ports: Vec<Arc<Core>> = net.ports.locked().iter().filter_map(Weak::upgrade).collect();
        net.ports.locked().retain(|w| w.strong_count() > 0);
        if let Some(nc) = net.client.clone() {
            drop(net);
            for p in ports {
                if p.closed.load(Ordering::Relaxed) {
                    continue;
                }
                let me = p.contact.locked().clone();
                match nc.query(&p.name) {
                    Ok(Some(c)) if c.port == me.port => {}
                    Ok(_) => {
                        tracing::info!(port = %p.name, "registration missing: registering again");
                        if let Ok(c) = register(&nc, &p.name, me.port) {
                            *p.contact.locked() = c;
                        }
                        // The port may have closed since the look above, and the name been
                        // missing because it unregistered itself: undo, or it stays stale.
                        if p.closed.load(Ordering::SeqCst) {
                            if let Ok(Some(c)) = nc.query(&p.name) {
                                if c.port == me.port {
                                    let _ = nc.unregister(&p.name);
                                }
                            }
                        }
                    }
                    Err(_) => {} // name server down: try again next period
                }
            }
        } else {
            drop(net);
        }
        std::thread::sleep(period);
    }
}

fn register(nc: &NameClient, name: &str, port: u16) -> Result<Contact, NameError> {
    let c = nc.register_exclusive(name, Some("tcp"), None, Some(port))?;
    let _ = nc.set(name, "offers", &[Carrier::OFFERS]);
    let _ = nc.set(name, "accepts", &[Carrier::OFFERS]);
    let _ = nc.set(name, "process", &[&std::process::id().to_string()]);
    Ok(c)
}

/// A YARP port. Cloning gives another handle to the same port; the port closes when the last
/// handle is dropped (or at [`Port::close`]).
#[derive(Clone)]
pub struct Port {
    core: Arc<PortHandle>,
}

struct PortHandle(Arc<Core>);

impl Drop for PortHandle {
    fn drop(&mut self) {
        self.0.close_on_drop();
    }
}

impl std::fmt::Debug for Port {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Port").field("name", &self.core.0.name).finish()
    }
}

impl Port {
    /// Starts opening a port named `name` (see [`PortBuilder`]): the one way to open any
    /// kind of port, async ([`PortBuilder::open`]) or blocking ([`PortBuilder::open_blocking`]).
    pub fn builder(name: &str) -> PortBuilder {
        PortBuilder { name: name.to_string(), net: None, opts: PortOptions::default(), input_set: false }
    }

    /// Listens, registers the name (refused if a live port owns it), starts accepting.
    async fn open_inner(net: Network, name: String, opts: PortOptions, rpc_server: bool) -> Result<Port, PortError> {
        let name = name.as_str();
        let net = &net;
        crate::name::check_port_name(name)?;
        let listener = std::net::TcpListener::bind(opts.listen)
            .map_err(|e| PortError::Io { context: format!("listen on {}", opts.listen), source: e })?;
        listener.set_nonblocking(true).map_err(|e| PortError::Io { context: "listener".into(), source: e })?;
        let local_port =
            listener.local_addr().map_err(|e| PortError::Io { context: "listener".into(), source: e })?.port();
        let nc = net.client_or_err()?;
        let n = name.to_string();
        let contact = crate::runtime::handle()
            .spawn_blocking(move || register(&nc, &n, local_port))
            .await
            .map_err(|e| PortError::Protocol(e.to_string()))??;
        let core = Arc::new(Core {
            name: name.to_string(),
            contact: Mutex::new(contact),
            opts,
            rpc_server,
            net: net.clone(),
            closed: AtomicBool::new(false),
            inputs: Mutex::new(Vec::new()),
            outputs: Mutex::new(Arc::new(Vec::new())),
            queue: Queue {
                q: Mutex::new(VecDeque::new()),
                cond: Condvar::new(),
                data: Notify::new(),
                space: Arc::new(Notify::new()),
                free: Arc::new(BufPool::default()),
            },
            handler: Mutex::new(None),
            written: AtomicU64::new(0),
            output_dropped: Arc::new(AtomicU64::new(0)),
            received: AtomicU64::new(0),
            input_dropped: AtomicU64::new(0),
            frames: Mutex::new(output::FramePool::default()),
            header: Mutex::new(Vec::with_capacity(256)),
            local_port,
            shutdown: Notify::new(),
        });
        let weak = Arc::downgrade(&core);
        let slots = crate::transport::Slots::new(core.opts.max_connections);
        let rt = crate::runtime::handle();
        let listener = {
            let _guard = rt.enter();
            tokio::net::TcpListener::from_std(listener)
                .map_err(|e| PortError::Io { context: "listener".into(), source: e })?
        };
        rt.spawn(async move {
            loop {
                let Some(c) = weak.upgrade() else { return };
                let accepted = tokio::select! {
                    a = listener.accept() => a,
                    _ = c.shutdown.notified() => return,
                };
                if c.closed.load(Ordering::Relaxed) {
                    return;
                }
                drop(c);
                match accepted {
                    Ok((s, _)) => {
                        if let Some(c) = weak.upgrade() {
                            let name = c.name.clone();
                            crate::transport::dispatch(s, c, &slots, &name);
                        }
                    }
                    Err(e) => {
                        tracing::warn!("accept: {e}");
                        tokio::time::sleep(Duration::from_millis(10)).await;
                    }
                }
            }
        });
        net.track(&core);
        Ok(Port { core: Arc::new(PortHandle(core)) })
    }

    /// The port's name.
    pub fn name(&self) -> &str {
        &self.core.0.name
    }

    /// Where the port is registered.
    pub fn contact(&self) -> Contact {
        self.core.0.contact.locked().clone()
    }

    /// Counters (writes, reads, drops, connections).
    pub fn stats(&self) -> PortStats {
        self.core.0.stats()
    }

    /// Names of the ports connected to this one (inputs).
    pub fn inputs(&self) -> Vec<String> {
        self.core.0.inputs.locked().iter().map(|c| c.info.from.clone()).collect()
    }

    /// Names of the ports this one sends to (outputs).
    pub fn outputs(&self) -> Vec<String> {
        self.core.0.outputs.locked().iter().map(|o| o.target.clone()).collect()
    }

    /// Sends a Bottle to every output connection. Never blocks beyond the output policy.
    /// Fails only on a closed port; what a slow reader's queue drops is counted in
    /// [`PortStats::output_dropped`].
    pub fn write(&self, b: &Bottle) -> Result<(), PortError> {
        self.core.0.check_open()?;
        self.core.0.write_with(None, |out| {
            b.encode_into(out);
            Ok::<(), PortError>(())
        })
    }

    /// Sends a typed message (see [`crate::serde`]), serialized straight into the frame that
    /// goes on the wire, with an optional envelope.
    pub fn write_typed<T: serde::Serialize + ?Sized>(&self, v: &T, envelope: Option<&str>) -> Result<(), PortError> {
        self.core.0.check_open()?;
        self.core.0.write_with(envelope, |out| crate::serde::to_bytes_into(v, out).map_err(PortError::from))
    }

    /// Sends already-encoded Bottle bytes, with an optional envelope (e.g. a Stamp
    /// `"count time"`, which readers get atomically with the data). Connections with nothing
    /// queued get the bytes straight from `bytes` (a scatter write, no copy); only what a
    /// socket does not take is copied for the connection's task. The cheapest way to send
    /// large messages (images, blobs).
    pub fn write_encoded(&self, bytes: &[u8], envelope: Option<&str>) -> Result<(), PortError> {
        self.core.0.check_open()?;
        self.core.0.write_parts(envelope, bytes);
        Ok(())
    }

    /// Sends already-encoded Bottle bytes with a YARP [`Stamp`] envelope.
    pub fn write_stamped(&self, bytes: &[u8], stamp: Stamp) -> Result<(), PortError> {
        self.write_encoded(bytes, Some(stamp.to_envelope().as_str()))
    }

    /// Waits for the next message.
    pub async fn read(&self) -> Result<Message, PortError> {
        let c = &self.core.0;
        loop {
            let notified = c.queue.data.notified();
            if let Some(m) = c.queue.q.locked().pop_front() {
                c.queue.space.notify_one();
                return Ok(m);
            }
            if c.closed.load(Ordering::Relaxed) {
                return Err(PortError::Closed);
            }
            notified.await;
        }
    }

    /// Blocking read: waits up to `timeout` (forever if `None`); `Ok(None)` on timeout.
    pub fn read_blocking(&self, timeout: Option<Duration>) -> Result<Option<Message>, PortError> {
        let c = &self.core.0;
        let start = Instant::now();
        let deadline = timeout.map(|t| start + t);
        let mut poll = c.opts.read_poll.min(timeout.unwrap_or(Duration::MAX));
        if !poll.is_zero() && real_time_thread() {
            // A real-time thread's yield lets nothing else run on its CPU: it would only
            // delay the I/O thread it waits for.
            poll = Duration::ZERO;
        }
        let mut q = c.queue.q.locked();
        loop {
            if let Some(m) = q.pop_front() {
                drop(q);
                c.queue.space.notify_one();
                return Ok(Some(m));
            }
            if c.closed.load(Ordering::Relaxed) {
                return Err(PortError::Closed);
            }
            if !poll.is_zero() {
                // Look again, yielding the CPU between looks, before sleeping (see
                // `PortOptions::read_poll`).
                drop(q);
                while start.elapsed() < poll {
                    if c.closed.load(Ordering::Relaxed) || c.queue.q.try_lock().is_ok_and(|q| !q.is_empty()) {
                        break;
                    }
                    std::thread::yield_now();
                }
                poll = Duration::ZERO;
                q = c.queue.q.locked();
                continue;
            }
            q = match deadline {
                None => c.queue.cond.wait_relock(q),
                Some(d) => {
                    let now = Instant::now();
                    if now >= d {
                        return Ok(None);
                    }
                    c.queue.cond.wait_timeout_relock(q, d - now).0
                }
            };
        }
    }

    /// Takes a message if one is queued, without waiting.
    pub fn try_read(&self) -> Option<Message> {
        let c = &self.core.0;
        let m = c.queue.q.locked().pop_front();
        if m.is_some() {
            c.queue.space.notify_one();
        }
        m
    }

    /// Answers reply-wanted messages inline with `f(request_bytes, reply_bytes)` instead of
    /// queueing them (the lowest-latency RPC server).
    pub fn set_request_handler(&self, f: impl Fn(&[u8], &mut Vec<u8>) + Send + Sync + 'static) {
        *self.core.0.handler.locked() = Some(Arc::new(f));
    }

    /// Connects this port's output to `target` (like `yarp connect <this> <target> <carrier>`).
    pub async fn connect_to(&self, target: &str, carrier: Carrier) -> Result<(), PortError> {
        self.core.0.add_output(target, carrier).await
    }

    /// Blocking [`Port::connect_to`].
    pub fn connect_to_blocking(&self, target: &str, carrier: Carrier) -> Result<(), PortError> {
        crate::runtime::block_on(self.connect_to(target, carrier))?
    }

    /// Removes the output to `target`; true if there was one.
    pub fn disconnect_from(&self, target: &str) -> bool {
        self.core.0.remove_output(target)
    }

    /// Closes the port: ends its connections at once, drops what its queue holds (requests
    /// waiting for a reply end their connections, so their clients learn at once), then
    /// unregisters its name. The port is closed even when this returns an error, which says
    /// only that the name server could not be told (the name then goes at the name
    /// server's next liveness check). Closing a closed port does nothing.
    pub async fn close(&self) -> Result<(), PortError> {
        let c = &self.core.0;
        if !c.close_local() {
            return Ok(());
        }
        let (name, me, net) = (c.name.clone(), c.contact.locked().clone(), c.net.clone());
        crate::runtime::handle()
            .spawn_blocking(move || Core::unregister_blocking(&name, &me, &net))
            .await
            .map_err(|e| PortError::Protocol(e.to_string()))??;
        Ok(())
    }

    /// Blocking [`Port::close`].
    pub fn close_blocking(&self) -> Result<(), PortError> {
        crate::runtime::block_on(self.close())?
    }

    /// True once the port is closed.
    pub fn is_closed(&self) -> bool {
        self.core.0.closed.load(Ordering::SeqCst)
    }
}

/// Connects `from` to `to` through `from`'s admin protocol, as `yarp connect` does: works for
/// any YARP port (ours or real YARP's).
pub async fn connect(net: &Network, from: &str, to: &str, carrier: Option<Carrier>) -> Result<String, PortError> {
    let target = match carrier {
        Some(c) => format!("{}:/{}", c.name(), to),
        None => to.to_string(),
    };
    let reply = admin_request(net, from, &Bottle::new().with(crate::vocab("add")).with(target.as_str())).await?;
    admin_result(reply)
}

/// Disconnects `from` from `to` through `from`'s admin protocol (`yarp disconnect`).
pub async fn disconnect(net: &Network, from: &str, to: &str) -> Result<String, PortError> {
    let reply = admin_request(net, from, &Bottle::new().with(crate::vocab("del")).with(to)).await?;
    admin_result(reply)
}

fn admin_result(reply: Bottle) -> Result<String, PortError> {
    let msg = reply.get(1).and_then(|v| v.as_str()).unwrap_or("").trim_end().to_string();
    match reply.get(0).and_then(|v| v.as_i32()) {
        Some(0) => Ok(msg),
        _ => Err(PortError::Protocol(if msg.is_empty() { reply.to_text() } else { msg })),
    }
}

/// Sends one admin Bottle to a port (text_ack carrier, sender `admin`, as YARP's tools do)
/// and returns its answer.
pub async fn admin_request(net: &Network, port: &str, cmd: &Bottle) -> Result<Bottle, PortError> {
    let contact = net.lookup(port).await?.ok_or_else(|| PortError::NoSuchPort(port.to_string()))?;
    let addr = contact.resolve().await?;
    let text = cmd.to_text();
    let fut = async move {
        use tokio::io::{AsyncReadExt, AsyncWriteExt};
        let mut s = tokio::net::TcpStream::connect(addr)
            .await
            .map_err(|e| PortError::Io { context: format!("connect to {port}"), source: e })?;
        s.write_all(format!("CONNACK admin\r\na\r\n{text}\r\n").as_bytes())
            .await
            .map_err(|e| PortError::Io { context: "admin write".into(), source: e })?;
        let mut buf = Vec::new();
        let mut chunk = [0u8; 4096];
        loop {
            let text = String::from_utf8_lossy(&buf);
            if let Some(i) = text.find("<ACK>") {
                let body = &text[..i];
                let mut lines = body.lines();
                lines.next(); // Welcome admin
                let reply: String = lines.collect::<Vec<_>>().join("\n");
                let _ = s.write_all(b"q\r\n").await;
                return Bottle::from_text(reply.trim()).map_err(|e| PortError::Protocol(e.to_string()));
            }
            if buf.len() > 1 << 20 {
                return Err(PortError::Protocol("admin reply too long".into()));
            }
            let n = s.read(&mut chunk).await.map_err(|e| PortError::Io { context: "admin read".into(), source: e })?;
            if n == 0 {
                return Err(PortError::NoReply(port.to_string()));
            }
            buf.extend_from_slice(&chunk[..n]);
        }
    };
    tokio::time::timeout(Duration::from_secs(5), fut)
        .await
        .map_err(|_| PortError::Timeout("admin request", Duration::from_secs(5)))?
}

/// Whether the calling thread runs under a real-time scheduling policy.
pub(crate) fn real_time_thread() -> bool {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: a query about the calling thread.
        let policy = unsafe { libc::sched_getscheduler(0) };
        policy == libc::SCHED_FIFO || policy == libc::SCHED_RR
    }
    #[cfg(not(target_os = "linux"))]
    {
        false
    }
}
