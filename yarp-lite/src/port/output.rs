//! The sending side of a connection: one task per output, a bounded per-connection queue,
//! pipelined acks (the sender keeps up to `WINDOW` messages in flight instead of YARP's
//! stop-and-wait, which is what lets acked `tcp` stream at several times YARP's rate).

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, Weak};
use std::time::{Duration, Instant};

use std::io::Write;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::sync::Notify;

use super::shm::{NewRing, Put, RingWriter, MAX_RING};
use super::udp::UdpLink;
use super::{Core, OutputPolicy, PortError};
use crate::name::Contact;
use crate::sync::{Relock, Rewait};
use crate::wire::{self, Carrier, Command};

/// Messages in flight (written, not yet acked) per connection.
const WINDOW: usize = 1024;

/// Frames at least this large are written on their own instead of copied into a batch.
const BATCH_LIMIT: usize = 64 * 1024;

/// Small messages closer together than this are queued for a coalesced write instead of
/// written directly by the caller.
const BURST_GAP: Duration = Duration::from_micros(50);

/// An encoded message, shared by all outputs of a port.
pub(crate) struct Frame {
    /// Binary framing: index + command + payload.
    pub(crate) binary: Vec<u8>,
    /// Offset of the Bottle payload inside `binary`.
    pub(crate) payload_at: usize,
    /// The command, for text carriers.
    pub(crate) reply: bool,
}

/// Recycles frames so that steady-state writes do not allocate.
#[derive(Default)]
pub(crate) struct FramePool {
    frames: VecDeque<Arc<Frame>>,
}

impl FramePool {
    /// Encodes a message whose payload `payload` writes, into a recycled frame.
    pub(crate) fn encode_with<E>(
        &mut self,
        reply: bool,
        envelope: Option<&str>,
        payload: impl FnOnce(&mut Vec<u8>) -> Result<(), E>,
    ) -> Result<Arc<Frame>, E> {
        // Reuse a frame that no connection holds any more (the oldest are the likeliest).
        let free = self.frames.iter_mut().position(|f| Arc::get_mut(f).is_some());
        let mut f = match free {
            Some(i) => self.frames.remove(i).unwrap(),
            None => Arc::new(Frame { binary: Vec::new(), payload_at: 0, reply: false }),
        };
        // Unique: either new, or chosen above because no connection held it.
        let fm = Arc::get_mut(&mut f).expect("unique frame");
        fm.binary.clear();
        let encoded =
            wire::encode_message_with(&mut fm.binary, |o| wire::encode_data_command(reply, envelope, o), payload);
        fm.payload_at = match encoded {
            Ok(at) => at,
            Err(e) => {
                self.frames.push_front(f);
                return Err(e);
            }
        };
        fm.reply = reply;
        // Keep at most 64 frames and 32 MiB: enough for the messages a port has in flight,
        // without pinning memory after a burst of large ones.
        let kept: usize = self.frames.iter().map(|f| f.binary.capacity()).sum();
        if self.frames.len() < 64 && kept + fm.binary.capacity() <= 32 << 20 {
            self.frames.push_back(f.clone());
        }
        Ok(f)
    }
}

/// What waits to go out on one connection, and who is writing to its socket.
struct OutQueue {
    frames: VecDeque<Arc<Frame>>,
    /// The unsent tail of a frame that a caller's thread began writing directly, from byte
    /// `.1`, on connection number `.2`: it goes out before `frames`, and only on that connection.
    rest: Option<(Arc<Frame>, usize, u64)>,
    /// The pump or a direct writer is writing to the socket: nobody else may.
    busy: bool,
    /// The current connection's socket, for direct writes (tcp and fast_tcp), and its number.
    direct: Option<Arc<std::net::TcpStream>>,
    conn: u64,
    /// When the last direct write began.
    last_direct: Option<Instant>,
}

impl OutQueue {
    /// Nothing to write.
    fn is_idle(&self) -> bool {
        self.frames.is_empty() && self.rest.is_none()
    }
}

/// What a direct write did.
enum Direct {
    /// The message is on the wire (or the connection failed under it, as a queued frame would).
    Done,
    /// The socket was not free for a direct write: queue the whole message.
    NotTried,
}

/// The ring of an `shm` connection, and the doorbell that wakes its reader.
struct ShmOut {
    ring: RingWriter,
    /// The connection's socket (non-blocking), for the one-byte wake-ups.
    bell: std::net::TcpStream,
}

impl ShmOut {
    fn ring_bell(&self) {
        // One pending byte is enough: if the socket cannot take it, the reader has unread
        // bytes and wakes anyway.
        let _ = (&self.bell).write(&[1]);
    }
}

pub(crate) struct Output {
    /// This port's name (udp disconnects name the sender).
    sender: String,
    pub(crate) target: String,
    pub(crate) carrier: Carrier,
    queue: Mutex<OutQueue>,
    ready: Notify,
    /// Signalled when the connection task takes frames from `queue` (or closes).
    room: Condvar,
    closed: AtomicBool,
    dropped: Arc<AtomicU64>,
    in_flight: AtomicUsize,
    /// `shm` only: the current connection's ring (`None` between connections), the writers
    /// waiting for room in it, the ring size to ask for, whether a message needs a bigger ring
    /// than this one, and whether a message too large for any ring has been reported.
    shm: Mutex<Option<ShmOut>>,
    space: Condvar,
    shm_ring: AtomicUsize,
    renew: AtomicBool,
    warned_large: AtomicBool,
}

impl Output {
    pub(crate) fn is_closed(&self) -> bool {
        self.closed.load(Ordering::Relaxed)
    }

    pub(crate) fn close(&self) {
        self.closed.store(true, Ordering::SeqCst);
        self.ready.notify_one();
        self.room.notify_all();
        self.space.notify_all();
    }

    /// Sends an encoded frame: straight to the socket from the caller's thread when nothing is
    /// queued before it, else through the queue under the policy. Never waits past
    /// `deadline`, the end of the whole write over all connections (`None`: no waiting).
    pub(crate) fn push(&self, f: Arc<Frame>, policy: &OutputPolicy, deadline: Option<Instant>) {
        if self.is_closed() {
            return;
        }
        if self.carrier == Carrier::Shm {
            return self.shm_write([&f.binary, &[]], &until(policy, deadline), || f.clone());
        }
        let parts = [&f.binary[..], &[][..]];
        if let Direct::Done = self.write_direct(parts, &until(policy, deadline), |sent| (f.clone(), sent)) {
            return;
        }
        self.enqueue(f, &until(policy, deadline));
    }

    /// Sends `header` + `payload` (one message), writing from the caller's buffers when the
    /// socket is free; `frame` builds the queued copy only if it is needed.
    pub(crate) fn push_parts(
        &self,
        header: &[u8],
        payload: &[u8],
        policy: &OutputPolicy,
        deadline: Option<Instant>,
        frame: impl FnOnce() -> Arc<Frame>,
    ) {
        if self.is_closed() {
            return;
        }
        if self.carrier == Carrier::Shm {
            return self.shm_write([header, payload], &until(policy, deadline), frame);
        }
        // Only the unsent tail is copied.
        let tail = |sent: usize| {
            let mut tail = Vec::with_capacity(header.len() + payload.len() - sent);
            if sent < header.len() {
                tail.extend_from_slice(&header[sent..]);
                tail.extend_from_slice(payload);
            } else {
                tail.extend_from_slice(&payload[sent - header.len()..]);
            }
            (Arc::new(Frame { binary: tail, payload_at: 0, reply: false }), 0)
        };
        let direct = self.write_direct([header, payload], &until(policy, deadline), tail);
        if let Direct::NotTried = direct {
            // A large message is better written late than copied: a writer allowed to wait
            // waits for the connection to go idle, then writes it directly.
            if payload.len() >= BATCH_LIMIT && deadline.is_some() && self.wait_idle(until(policy, deadline).max_wait) {
                if let Direct::Done = self.write_direct([header, payload], &until(policy, deadline), tail) {
                    return;
                }
            }
            self.enqueue(frame(), &until(policy, deadline));
        }
    }

    /// Copies one message into the `shm` ring from the caller's buffers. When the ring is
    /// full the writer waits for room up to `policy.max_wait`; after that, between
    /// connections, or behind messages already queued, the message is queued (built by
    /// `frame`) and the connection's task moves it to the ring when there is room.
    fn shm_write(&self, parts: [&[u8]; 2], policy: &OutputPolicy, frame: impl FnOnce() -> Arc<Frame>) {
        let len = parts[0].len() + parts[1].len();
        let deadline = Instant::now() + policy.max_wait;
        let mut st = self.shm.locked();
        loop {
            if !self.queue.locked().frames.is_empty() {
                break;
            }
            let Some(o) = st.as_mut() else { break };
            let (put, bell) = o.ring.put(&parts);
            if bell {
                o.ring_bell();
            }
            match put {
                Put::Done => return,
                // Queued for the bigger ring that the connection's task now opens.
                Put::TooLarge if self.grow_ring(len) => break,
                Put::TooLarge => {
                    drop(st);
                    self.too_large(len);
                    return;
                }
                // The connection's task drops the connection and reconnects; queue meanwhile.
                Put::Broken => break,
                Put::Full => {
                    let now = Instant::now();
                    if now >= deadline || self.is_closed() {
                        break;
                    }
                    if !o.ring.wait_for_room(len) {
                        // The reader rings when it frees room; the cap re-checks in case a
                        // wake-up went to another writer.
                        let wait = (deadline - now).min(Duration::from_millis(5));
                        st = self.space.wait_timeout_relock(st, wait).0;
                    }
                }
            }
        }
        drop(st);
        // Queued under what is left of the policy's wait; `enqueue` wakes the connection's
        // task, which moves it on (or finds the ring broken).
        let left = deadline.saturating_duration_since(Instant::now());
        self.enqueue(frame(), &OutputPolicy { capacity: policy.capacity, max_wait: left });
    }

    /// Asks for a ring that holds four messages of `len` bytes (one being read, others being
    /// written): the connection's task renews the connection with it. False if no ring can
    /// hold even one.
    fn grow_ring(&self, len: usize) -> bool {
        let need = wire::RING_RECORD_HEADER + len.div_ceil(8) * 8;
        if need > MAX_RING {
            return false;
        }
        let was = self.shm_ring.fetch_max(need.saturating_mul(4).min(MAX_RING), Ordering::SeqCst);
        if !self.renew.swap(true, Ordering::SeqCst) {
            tracing::debug!(to = %self.target, "a message of {len} bytes needs a ring larger than {was}: renewing it");
        }
        self.ready.notify_one();
        true
    }

    /// A message larger than any ring: dropped and counted, reported once.
    fn too_large(&self, len: usize) {
        self.dropped.fetch_add(1, Ordering::Relaxed);
        if !self.warned_large.swap(true, Ordering::Relaxed) {
            tracing::warn!(
                to = %self.target,
                "dropped a message of {len} bytes: larger than the largest shm ring ({MAX_RING} bytes); connect with tcp"
            );
        }
    }

    /// Moves queued messages into the `shm` ring while they fit: `Ok(true)` if some are left,
    /// `Err` if the ring's counters make no sense (the reader is broken or hostile).
    fn drain_to_ring(&self) -> Result<bool, std::io::Error> {
        let mut st = self.shm.locked();
        let Some(o) = st.as_mut() else { return Ok(false) };
        loop {
            // The queue stays locked from look to pop, so that a writer dropping the oldest
            // message cannot make us pop one that is not in the ring.
            let mut q = self.queue.locked();
            let Some(f) = q.frames.front() else { return Ok(false) };
            let (put, bell) = o.ring.put(&[&f.binary]);
            if bell {
                o.ring_bell();
            }
            match put {
                Put::Done => {}
                // It stays first in the queue, for the bigger ring.
                Put::TooLarge if self.grow_ring(f.binary.len()) => return Ok(true),
                Put::TooLarge => {
                    let len = f.binary.len();
                    drop(q);
                    self.too_large(len);
                    self.queue.locked().frames.pop_front();
                    continue;
                }
                Put::Full => {
                    let len = f.binary.len();
                    drop(q);
                    if o.ring.wait_for_room(len) {
                        continue;
                    }
                    return Ok(true);
                }
                Put::Broken => {
                    return Err(std::io::Error::new(std::io::ErrorKind::InvalidData, "the reader corrupted the ring"))
                }
            }
            q.frames.pop_front();
        }
    }

    /// Waits up to `timeout` for nothing to be queued or being written; true if so.
    fn wait_idle(&self, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        let mut q = self.queue.locked();
        loop {
            if self.is_closed() || q.direct.is_none() {
                return false;
            }
            if !q.busy && q.is_idle() {
                return true;
            }
            let now = Instant::now();
            if now >= deadline {
                return false;
            }
            q = self.room.wait_timeout_relock(q, deadline - now).0;
        }
    }

    /// Writes one message to the socket from the caller's thread if nothing else is queued
    /// or being written. A socket that will not take it all within `policy.max_wait` hands
    /// the unsent tail to the connection's task (`rest` gives the frame and the offset).
    fn write_direct(
        &self,
        parts: [&[u8]; 2],
        policy: &OutputPolicy,
        rest: impl FnOnce(usize) -> (Arc<Frame>, usize),
    ) -> Direct {
        let acks = self.carrier.acks();
        let total = parts[0].len() + parts[1].len();
        let (sock, conn) = {
            let mut q = self.queue.locked();
            let window_full = acks && self.in_flight.load(Ordering::SeqCst) >= WINDOW;
            // Small messages in quick succession go through the queue, where the connection's
            // task coalesces them into one socket write: a syscall each would halve the rate.
            let now = Instant::now();
            let burst = total < BATCH_LIMIT && q.last_direct.is_some_and(|t| now - t < BURST_GAP);
            match &q.direct {
                Some(s) if !q.busy && q.is_idle() && !window_full && !burst => {
                    let s = s.clone();
                    q.busy = true;
                    q.last_direct = Some(now);
                    (s, q.conn)
                }
                _ => return Direct::NotTried,
            }
        };
        if acks {
            // Counted before writing, so that an ack can never arrive before its message counts.
            self.in_flight.fetch_add(1, Ordering::SeqCst);
        }
        let deadline = Instant::now() + policy.max_wait;
        let mut sent = 0usize;
        let mut failed = false;
        while sent < total {
            let (a, b) = if sent < parts[0].len() {
                (&parts[0][sent..], parts[1])
            } else {
                (&parts[1][sent - parts[0].len()..], &[][..])
            };
            let iov = [std::io::IoSlice::new(a), std::io::IoSlice::new(b)];
            match (&*sock).write_vectored(&iov) {
                Ok(0) => {
                    failed = true;
                    break;
                }
                Ok(n) => sent += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    let now = Instant::now();
                    if now >= deadline || self.is_closed() || !wait_writable(&sock, deadline - now) {
                        break;
                    }
                }
                Err(_) => {
                    // The connection's task sees the failure too and reconnects; the message
                    // is lost with the connection, as a queued one would be.
                    failed = true;
                    break;
                }
            }
        }
        let tail = (sent < total && !failed).then(|| rest(sent));
        let mut q = self.queue.locked();
        q.busy = false;
        if let Some((f, at)) = tail {
            q.rest = Some((f, at, conn));
        }
        drop(q);
        self.ready.notify_one();
        Direct::Done
    }

    /// Queues a frame under the policy; never waits longer than `policy.max_wait`.
    fn enqueue(&self, f: Arc<Frame>, policy: &OutputPolicy) {
        let cap = policy.capacity.max(1);
        let mut q = self.queue.locked();
        if q.frames.len() >= cap && !policy.max_wait.is_zero() {
            // Wait for room, bounded by the policy.
            let deadline = Instant::now() + policy.max_wait;
            while q.frames.len() >= cap && !self.is_closed() {
                let now = Instant::now();
                if now >= deadline {
                    break;
                }
                q = self.room.wait_timeout_relock(q, deadline - now).0;
            }
        }
        if q.frames.len() >= cap {
            q.frames.pop_front();
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
        q.frames.push_back(f);
        drop(q);
        self.ready.notify_one();
    }

    /// Makes `link` the connection that direct writes go to (binary carriers only: their
    /// frames go out as they are), numbered after the previous one. Called before the
    /// connection's task starts on it, so that no write can race the numbering.
    fn attach(&self, link: &mut Link) {
        if let Link::Shm(s, ring) = link {
            use std::os::fd::AsFd;
            let bell = s.as_fd().try_clone_to_owned().ok().map(std::net::TcpStream::from);
            if let (Some(ring), Some(bell)) = (ring.take(), bell) {
                *self.shm.locked() = Some(ShmOut { ring, bell });
            }
            self.space.notify_all();
        }
        let direct = match (&*link, self.carrier) {
            (Link::Tcp(s), Carrier::Tcp | Carrier::FastTcp) => {
                use std::os::fd::AsFd;
                s.as_fd().try_clone_to_owned().ok().map(|fd| Arc::new(std::net::TcpStream::from(fd)))
            }
            _ => None,
        };
        let mut q = self.queue.locked();
        q.conn += 1;
        q.direct = direct;
    }

    /// Connects to `contact` and starts the connection's task.
    pub(crate) async fn connect(
        core: &Arc<Core>,
        contact: Contact,
        carrier: Carrier,
    ) -> Result<Arc<Output>, PortError> {
        let mut stream = handshake(&core.name, &contact, carrier, core.opts.shm_ring).await?;
        let out = Arc::new(Output {
            sender: core.name.clone(),
            target: contact.name.clone(),
            carrier,
            queue: Mutex::new(OutQueue {
                frames: VecDeque::new(),
                rest: None,
                busy: false,
                direct: None,
                conn: 0,
                last_direct: None,
            }),
            ready: Notify::new(),
            room: Condvar::new(),
            closed: AtomicBool::new(false),
            dropped: core.output_dropped.clone(),
            in_flight: AtomicUsize::new(0),
            shm: Mutex::new(None),
            space: Condvar::new(),
            shm_ring: AtomicUsize::new(core.opts.shm_ring),
            renew: AtomicBool::new(false),
            warned_large: AtomicBool::new(false),
        });
        out.attach(&mut stream);
        let weak_core = Arc::downgrade(core);
        let o = out.clone();
        crate::runtime::handle().spawn(async move {
            run(o, stream, contact, weak_core).await;
        });
        Ok(out)
    }
}

async fn handshake(sender: &str, contact: &Contact, carrier: Carrier, shm_ring: usize) -> Result<Link, PortError> {
    let addr = contact.resolve().await?;
    let ring = if carrier == Carrier::Shm {
        if !super::shm::is_local(addr.ip()) {
            return Err(PortError::Shm(format!("{} is on another host ({})", contact.name, addr.ip())));
        }
        Some(NewRing::create(shm_ring).map_err(|e| PortError::Shm(format!("cannot create a ring: {e}")))?)
    } else {
        None
    };
    let connect = TcpStream::connect(addr);
    let mut s = tokio::time::timeout(Duration::from_secs(3), connect)
        .await
        .map_err(|_| PortError::Timeout("connect", Duration::from_secs(3)))?
        .map_err(|e| PortError::Io { context: format!("connect to {} at {addr}", contact.name), source: e })?;
    let _ = s.set_nodelay(true);
    let mut hdr = Vec::new();
    wire::encode_header(carrier, sender, &mut hdr);
    if let Some(r) = &ring {
        wire::encode_shm_descriptor(r.descriptor(), &mut hdr);
    }
    s.write_all(&hdr).await.map_err(|e| PortError::Io { context: "handshake".into(), source: e })?;
    let io = |e| PortError::Io { context: "handshake reply".into(), source: e };
    match carrier {
        Carrier::Tcp | Carrier::FastTcp => {
            let mut r = [0u8; 8];
            tokio::time::timeout(Duration::from_secs(3), s.read_exact(&mut r))
                .await
                .map_err(|_| PortError::Timeout("handshake", Duration::from_secs(3)))?
                .map_err(io)?;
            if wire::parse_ya_number(&r).is_none() {
                return Err(refused_or_bad(&mut s, &r, &contact.name).await);
            }
        }
        Carrier::Shm => {
            let mut r = [0u8; 8];
            let got = tokio::time::timeout(Duration::from_secs(3), s.read_exact(&mut r))
                .await
                .map_err(|_| PortError::Timeout("shm handshake", Duration::from_secs(3)))?;
            if got.is_err() || wire::parse_ya_number(&r).is_none() {
                // The reader explains in a text line (ours), or does not know the carrier (YARP).
                let mut text = r.to_vec();
                let mut more = [0u8; 512];
                if got.is_ok() {
                    if let Ok(Ok(n)) = tokio::time::timeout(Duration::from_millis(500), s.read(&mut more)).await {
                        text.extend_from_slice(&more[..n]);
                    }
                }
                let text = String::from_utf8_lossy(&text);
                let why = if text.starts_with("* Error. Protocol not found") {
                    "it does not speak shm, yarp-lite's own carrier (a real YARP port?); use tcp".to_string()
                } else {
                    text.lines().next().unwrap_or("").trim_start_matches("* Error. ").to_string()
                };
                return Err(PortError::Shm(format!("{} refused the ring: {why}", contact.name)));
            }
            let ring = ring.expect("created above for shm").into_writer();
            return Ok(Link::Shm(s, Some(ring)));
        }
        Carrier::TextAck => {
            // "Welcome <name>\r\n"
            read_line(&mut s).await.map_err(io)?;
        }
        Carrier::Udp => {
            let link = tokio::time::timeout(Duration::from_secs(3), UdpLink::open(s))
                .await
                .map_err(|_| PortError::Timeout("udp handshake", Duration::from_secs(3)))?
                .map_err(io)?;
            return Ok(Link::Udp(link));
        }
        _ => {}
    }
    Ok(Link::Tcp(s))
}

/// An established connection.
enum Link {
    Tcp(TcpStream),
    Udp(UdpLink),
    /// The doorbell socket, and the ring until [`Output::attach`] takes it.
    Shm(TcpStream, Option<RingWriter>),
}

async fn read_line(s: &mut TcpStream) -> std::io::Result<String> {
    let mut line = Vec::new();
    let mut b = [0u8; 1];
    loop {
        let n = s.read(&mut b).await?;
        if n == 0 || b[0] == b'\n' {
            break;
        }
        if line.len() < 4096 {
            line.push(b[0]);
        }
    }
    Ok(String::from_utf8_lossy(&line).trim().to_string())
}

async fn run(out: Arc<Output>, mut stream: Link, mut contact: Contact, core: Weak<Core>) {
    let mut backoff = Duration::from_millis(50);
    loop {
        let r = match stream {
            Link::Tcp(s) => pump(&out, s).await,
            Link::Udp(u) => pump_udp(&out, u, &contact).await,
            Link::Shm(s, _) => pump_shm(&out, s).await,
        };
        if out.is_closed() {
            return;
        }
        // An `shm` connection ended on purpose, to go on with a bigger ring: no pause.
        let mut at_once = matches!(&r, Err(e) if e.kind() == std::io::ErrorKind::Interrupted);
        if !at_once {
            tracing::info!(to = %out.target, "output connection lost ({r:?}); reconnecting while {} stays registered", out.target);
        }
        // Reconnect while the target stays registered (a restarting peer comes back).
        loop {
            if !at_once {
                tokio::time::sleep(backoff).await;
                backoff = (backoff * 2).min(Duration::from_secs(1));
            }
            at_once = false;
            let Some(c) = core.upgrade() else { return };
            if out.is_closed() || c.closed.load(Ordering::Relaxed) {
                return;
            }
            let name = c.name.clone();
            let target = match c.net.lookup(&out.target).await {
                Ok(Some(t)) => t,
                Ok(None) => {
                    tracing::info!(to = %out.target, "target unregistered: dropping the output");
                    out.close();
                    Arc::make_mut(&mut *c.outputs.locked()).retain(|o| !Arc::ptr_eq(o, &out));
                    return;
                }
                Err(_) => contact.clone(),
            };
            contact = target.clone();
            drop(c);
            let ring = out.shm_ring.load(Ordering::SeqCst);
            if let Ok(mut s) = handshake(&name, &target, out.carrier, ring).await {
                out.attach(&mut s);
                stream = s;
                backoff = Duration::from_millis(50);
                out.in_flight.store(0, Ordering::SeqCst);
                break;
            }
        }
    }
}

/// Moves queued frames to datagrams until sending fails or the output closes; then tells
/// the receiver, out of band, to drop this input.
async fn pump_udp(out: &Arc<Output>, link: UdpLink, contact: &Contact) -> Result<(), std::io::Error> {
    let mut scratch = Vec::with_capacity(64 * 1024);
    let mut taken: Vec<Arc<Frame>> = Vec::with_capacity(256);
    loop {
        if out.is_closed() {
            super::udp::disconnect(contact, &out.sender).await;
            return Ok(());
        }
        {
            let mut q = out.queue.locked();
            taken.extend(q.frames.drain(..));
        }
        if taken.is_empty() {
            let ready = out.ready.notified();
            if out.queue.locked().is_idle() && !out.is_closed() {
                tokio::select! {
                    _ = ready => {}
                    _ = tokio::time::sleep(Duration::from_millis(200)) => {}
                }
            }
            continue;
        }
        out.room.notify_all();
        for f in taken.drain(..) {
            link.send(&f.binary, &mut scratch).await?;
        }
    }
}

/// Moves queued messages into the `shm` ring as room frees, and passes the reader's wake-ups
/// to waiting writers, until the connection fails or the output closes.
async fn pump_shm(out: &Arc<Output>, mut s: TcpStream) -> Result<(), std::io::Error> {
    let mut bells = [0u8; 64];
    let result = loop {
        if out.is_closed() {
            // The reader delivers what is in the ring, then sees the end of the socket.
            let _ = s.shutdown().await;
            break Ok(());
        }
        if out.renew.swap(false, Ordering::SeqCst) {
            // A message waits for a bigger ring. The reader delivers what this one holds, then
            // closes; only then does the next connection start, so that order holds (unless the
            // reader takes over 2 s to take them: it may be stuck, and the output must go on).
            // Nothing may go into this ring once the reader may have seen its end.
            *out.shm.locked() = None;
            let _ = s.shutdown().await;
            let drained = async {
                while let Ok(n) = s.read(&mut bells).await {
                    if n == 0 {
                        break;
                    }
                }
            };
            let _ = tokio::time::timeout(Duration::from_secs(2), drained).await;
            break Err(std::io::Error::new(std::io::ErrorKind::Interrupted, "renewing the ring"));
        }
        let stalled = match out.drain_to_ring() {
            Ok(s) => s,
            Err(e) => break Err(e),
        };
        out.room.notify_all();
        let ready = out.ready.notified();
        let recheck = if stalled { Duration::from_millis(5) } else { Duration::from_millis(200) };
        tokio::select! {
            r = s.read(&mut bells) => match r {
                Ok(0) => break Err(std::io::Error::new(std::io::ErrorKind::ConnectionReset, "reader closed")),
                Ok(_) => {
                    let _g = out.shm.locked();
                    out.space.notify_all();
                }
                Err(e) => break Err(e),
            },
            _ = ready => {}
            _ = tokio::time::sleep(recheck) => {}
        }
    };
    *out.shm.locked() = None;
    out.space.notify_all();
    result
}

/// Moves queued frames to the socket until the connection fails or the output closes.
async fn pump(out: &Arc<Output>, stream: TcpStream) -> Result<(), std::io::Error> {
    let result = pump_tcp(out, stream).await;
    // No direct write may start on this socket any more (one in progress fails or finishes).
    out.queue.locked().direct = None;
    result
}

/// Claims the socket for the connection's task, waiting for a direct writer to finish.
async fn claim(out: &Output) {
    loop {
        {
            let mut q = out.queue.locked();
            if !q.busy {
                q.busy = true;
                return;
            }
        }
        tokio::time::sleep(Duration::from_micros(100)).await;
    }
}

async fn pump_tcp(out: &Arc<Output>, stream: TcpStream) -> Result<(), std::io::Error> {
    let (mut rd, mut wr) = stream.into_split();
    let acks = out.carrier.acks();
    let acked = Arc::new(Notify::new());
    let failed = Arc::new(AtomicBool::new(false));
    // Ack reader: counts acks (tcp: YA-number n + n bytes; text_ack: `<ACK>` lines).
    let reader = {
        let out = out.clone();
        let acked = acked.clone();
        let failed = failed.clone();
        let carrier = out.carrier;
        tokio::spawn(async move {
            let mut buf = vec![0u8; 64 * 1024];
            let mut have = 0usize;
            'read: loop {
                let n = match rd.read(&mut buf[have..]).await {
                    Ok(0) | Err(_) => break,
                    Ok(n) => n,
                };
                have += n;
                let mut used = 0;
                let mut count = 0;
                match carrier {
                    Carrier::Tcp => {
                        // Each ack is a YA-number n followed by n bytes (YARP sends n = 0).
                        while have - used >= 8 {
                            let extra = match wire::parse_ya_number(&buf[used..]) {
                                Some(n) if n >= 0 && (n as usize) <= buf.len() - 8 => n as usize,
                                _ => {
                                    tracing::warn!(to = %out.target, "peer sent something other than an ack: closing");
                                    break 'read;
                                }
                            };
                            if have - used < 8 + extra {
                                break;
                            }
                            used += 8 + extra;
                            count += 1;
                        }
                    }
                    _ => {
                        while let Some(i) = buf[used..have].iter().position(|&c| c == b'\n') {
                            if buf[used..used + i].starts_with(b"<ACK>") {
                                count += 1;
                            }
                            used += i + 1;
                        }
                    }
                }
                buf.copy_within(used..have, 0);
                have -= used;
                if count > 0 {
                    // One atomic update: the writer adds to the same counter concurrently.
                    let _ = out
                        .in_flight
                        .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |v| Some(v.saturating_sub(count)));
                    acked.notify_one();
                }
                if have == buf.len() {
                    // Text lines longer than the buffer: not acks; drop them.
                    have = 0;
                }
            }
            failed.store(true, Ordering::SeqCst);
            acked.notify_one();
            out.ready.notify_one();
        })
    };
    let mut batch: Vec<u8> = Vec::with_capacity(64 * 1024);
    let mut taken: Vec<Arc<Frame>> = Vec::with_capacity(256);
    let result = loop {
        if out.is_closed() {
            // Polite close: `q`, then shut the socket.
            let mut msg = Vec::new();
            match out.carrier {
                Carrier::Text | Carrier::TextAck => msg.extend_from_slice(b"q\r\n"),
                _ => {
                    wire::encode_message(&Command::Close, &[], &mut msg);
                }
            }
            claim(out).await;
            let _ = wr.write_all(&msg).await;
            let _ = wr.shutdown().await;
            break Ok(());
        }
        if failed.load(Ordering::SeqCst) {
            break Err(std::io::Error::new(std::io::ErrorKind::ConnectionReset, "peer closed"));
        }
        let window = if acks { WINDOW.saturating_sub(out.in_flight.load(Ordering::SeqCst)) } else { usize::MAX };
        let mut rest_at = 0;
        let mut rest_counted = false;
        {
            let mut q = out.queue.locked();
            if !q.busy {
                if let Some((f, at, conn)) = q.rest.take() {
                    // A tail from an earlier connection would corrupt this one's framing.
                    if conn == q.conn {
                        taken.push(f);
                        rest_at = at;
                        // Its message was counted in flight when the direct write began.
                        rest_counted = true;
                    }
                }
                while taken.len() < window.min(256) {
                    match q.frames.pop_front() {
                        Some(f) => taken.push(f),
                        None => break,
                    }
                }
                q.busy = !taken.is_empty();
            }
        }
        if taken.is_empty() {
            let ready = out.ready.notified();
            let ack = acked.notified();
            let idle = {
                let q = out.queue.locked();
                q.busy || q.is_idle()
            };
            if idle || window == 0 {
                tokio::select! {
                    _ = ready => {}
                    _ = ack => {}
                    _ = tokio::time::sleep(Duration::from_millis(200)) => {}
                }
            }
            continue;
        }
        if acks {
            // Counted before writing, so that an ack can never arrive before its message counts.
            out.in_flight.fetch_add(taken.len() - rest_counted as usize, Ordering::SeqCst);
        }
        out.room.notify_all();
        let written: std::io::Result<()> = async {
            for (i, f) in taken.iter().enumerate() {
                if i == 0 && rest_counted {
                    wr.write_all(&f.binary[rest_at..]).await?;
                    continue;
                }
                match out.carrier {
                    Carrier::Text | Carrier::TextAck => {
                        batch.extend_from_slice(if f.reply { b"d\r\n" } else { b"D\r\n" });
                        let text =
                            crate::Bottle::decode(&f.binary[f.payload_at..]).map(|b| b.to_text()).unwrap_or_default();
                        batch.extend_from_slice(text.as_bytes());
                        batch.extend_from_slice(b"\r\n");
                    }
                    // Large frames go to the socket straight from the shared frame.
                    _ if f.binary.len() >= BATCH_LIMIT => {
                        if !batch.is_empty() {
                            wr.write_all(&batch).await?;
                            batch.clear();
                        }
                        wr.write_all(&f.binary).await?;
                    }
                    _ => batch.extend_from_slice(&f.binary),
                }
            }
            if !batch.is_empty() {
                wr.write_all(&batch).await?;
                batch.clear();
            }
            Ok(())
        }
        .await;
        taken.clear();
        out.queue.locked().busy = false;
        // Writers waiting for the connection to go idle (large direct writes) look again.
        out.room.notify_all();
        if let Err(e) = written {
            break Err(e);
        }
    };
    reader.abort();
    result
}

/// Waits until `sock` can take more bytes, at most `timeout`; false on timeout or error.
fn wait_writable(sock: &std::net::TcpStream, timeout: Duration) -> bool {
    use std::os::fd::AsRawFd;
    let mut pfd = libc::pollfd { fd: sock.as_raw_fd(), events: libc::POLLOUT, revents: 0 };
    let ms = timeout.as_millis().clamp(1, i32::MAX as u128) as i32;
    // SAFETY: one pollfd we own, for a descriptor that `sock` keeps open.
    let r = unsafe { libc::poll(&mut pfd, 1, ms) };
    r > 0 && pfd.revents & (libc::POLLERR | libc::POLLHUP | libc::POLLNVAL) == 0
}

/// `policy` with what is left of a write's time: the whole write, over all its connections,
/// waits at most the policy's `max_wait` (`deadline` `None`: it may not wait at all).
fn until(policy: &OutputPolicy, deadline: Option<Instant>) -> OutputPolicy {
    let max_wait = match deadline {
        None => Duration::ZERO,
        Some(d) => d.saturating_duration_since(Instant::now()),
    };
    OutputPolicy { capacity: policy.capacity, max_wait }
}

/// What a handshake reply that is no YA number means: the receiver's refusal (its text line,
/// read to its end), or a protocol error.
async fn refused_or_bad(s: &mut TcpStream, first: &[u8; 8], port: &str) -> PortError {
    if !wire::is_refusal(first) {
        return PortError::Protocol(format!("bad handshake reply {first:02x?}"));
    }
    let mut text = first.to_vec();
    let mut more = [0u8; 512];
    while !text.contains(&b'\n') && text.len() < 4096 {
        match tokio::time::timeout(Duration::from_millis(500), s.read(&mut more)).await {
            Ok(Ok(n)) if n > 0 => text.extend_from_slice(&more[..n]),
            _ => break,
        }
    }
    PortError::Refused { port: port.to_string(), reason: wire::refusal_reason(&text).unwrap_or_default() }
}
