//! The sending side of a connection, whatever its carrier: a bounded per-connection queue,
//! direct writes from the caller's thread when the socket is free, and one task per output
//! that pumps the queue over its carrier's link and reconnects. The carriers' pumps live
//! in their modules; `tcp`'s keeps up to [`WINDOW`] messages in flight instead of YARP's
//! stop-and-wait, which is what lets acked `tcp` stream at several times YARP's rate.

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use std::io::Write;

use tokio::sync::Notify;

use super::delivery::BoxFuture;
use super::link::Link;
use super::ring::ShmOut;
use crate::sync::{Relock, Rewait};
use crate::wire::{self, Carrier};

/// Messages in flight (written, not yet acked) per connection.
pub(crate) const WINDOW: usize = 1024;

/// Frames at least this large are written on their own instead of copied into a batch.
pub(crate) const BATCH_LIMIT: usize = 64 * 1024;

/// Small messages closer together than this are queued for a coalesced write instead of
/// written directly by the caller.
const BURST_GAP: Duration = Duration::from_micros(50);

/// What a writing port does when a connection cannot keep up.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OutputPolicy {
    /// Messages queued per connection before the policy applies.
    pub capacity: usize,
    /// How long one `write` may wait in all, over all its connections, for room in their
    /// sockets or queues; after that (or at once when zero) each connection still without
    /// room drops its oldest queued message, counted. The wait holds no lock that another
    /// writer, a connect or a disconnect needs.
    pub max_wait: Duration,
}

impl OutputPolicy {
    /// Never wait: a full queue drops its oldest message (the default; a control loop's
    /// write costs a non-blocking socket write or a queue push, whatever the readers do).
    pub const fn non_blocking(capacity: usize) -> Self {
        OutputPolicy { capacity, max_wait: Duration::ZERO }
    }
}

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
pub(super) struct OutQueue {
    pub(super) frames: VecDeque<Arc<Frame>>,
    /// The unsent tail of a frame that a caller's thread began writing directly, from byte
    /// `.1`, on connection number `.2`: it goes out before `frames`, and only on that connection.
    pub(super) rest: Option<(Arc<Frame>, usize, u64)>,
    /// The pump or a direct writer is writing to the socket: nobody else may.
    pub(super) busy: bool,
    /// The current connection's socket, for direct writes (tcp and fast_tcp), and its number.
    pub(super) direct: Option<Arc<std::net::TcpStream>>,
    pub(super) conn: u64,
    /// When the last direct write began.
    pub(super) last_direct: Option<Instant>,
}

impl OutQueue {
    /// Nothing to write.
    pub(super) fn is_idle(&self) -> bool {
        self.frames.is_empty() && self.rest.is_none()
    }
}

/// What a direct write did.
pub(super) enum Direct {
    /// The message is on the wire (or the connection failed under it, as a queued frame would).
    Done,
    /// The socket was not free for a direct write: queue the whole message.
    NotTried,
}

pub(crate) struct Output {
    /// This port's name (udp disconnects name the sender).
    pub(super) sender: String,
    pub(crate) target: String,
    pub(crate) carrier: Carrier,
    pub(super) queue: Mutex<OutQueue>,
    pub(super) ready: Notify,
    /// Signalled when the connection task takes frames from `queue` (or closes).
    pub(super) room: Condvar,
    pub(super) closed: AtomicBool,
    pub(super) dropped: Arc<AtomicU64>,
    pub(super) in_flight: AtomicUsize,
    /// `shm` only: the current connection's ring (`None` between connections), the writers
    /// waiting for room in it, the ring size to ask for, whether a message needs a bigger ring
    /// than this one, and whether a message too large for any ring has been reported.
    pub(super) shm: Mutex<Option<ShmOut>>,
    pub(super) space: Condvar,
    pub(super) shm_ring: AtomicUsize,
    pub(super) renew: AtomicBool,
    pub(super) warned_large: AtomicBool,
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

    /// Waits until every message pushed so far has left this connection and, on carriers
    /// with acks, has been acknowledged by the reader (so it is in the reader's queue), or
    /// until `deadline`; true if so. A closed output, or one between connections, counts as
    /// delivered: there is nothing left to wait for.
    pub(crate) fn wait_delivered(&self, deadline: Instant) -> bool {
        let acks = self.carrier.acks();
        let settled = |q: &OutQueue| !q.busy && q.is_idle() && (!acks || self.in_flight.load(Ordering::SeqCst) == 0);
        // Stream carriers keep their socket in `direct`; none there means no connection now.
        let stream = matches!(self.carrier, Carrier::Tcp | Carrier::FastTcp);
        let done = |q: &OutQueue| self.is_closed() || (stream && q.direct.is_none()) || settled(q);
        // Look, yielding, before sleeping: an ack on loopback comes back in microseconds, and
        // a condvar wake-up costs more than that on a VM (see `PortOptions::read_poll`).
        let spin_until = Instant::now() + Duration::from_micros(200);
        loop {
            {
                if done(&self.queue.locked()) {
                    return true;
                }
            }
            let now = Instant::now();
            if now >= deadline {
                return false;
            }
            if now < spin_until {
                std::thread::yield_now();
                continue;
            }
            let q = self.queue.locked();
            if done(&q) {
                return true;
            }
            // Acks do not signal `room`; the timeout bounds the wait for one.
            let _ = self.room.wait_timeout_relock(q, (deadline - now).min(Duration::from_micros(500)));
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
    pub(super) fn write_direct(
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
    pub(super) fn enqueue(&self, f: Arc<Frame>, policy: &OutputPolicy) {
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
    pub(super) fn attach(&self, link: &mut Link) {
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
}

/// What an output needs from the port that owns it: who it sends as, whether the port is
/// still open, where its target is now, and how to leave the port's list. It keeps the
/// transport free of the port's own types.
pub(crate) trait OutputOwner: Send + Sync + 'static {
    /// The sending port's name.
    fn sender(&self) -> &str;
    /// The port is closing: stop reconnecting.
    fn is_closed(&self) -> bool;
    /// Where `target` is registered now: `Ok(None)` when it no longer is, `Err` when the name
    /// server cannot tell.
    fn locate(&self, target: &str) -> BoxFuture<Result<Option<SocketAddr>, ()>>;
    /// The output is finished (its target unregistered): take it off the port's list.
    fn remove(&self, out: &Arc<Output>);
}

/// How an output is set up.
pub(crate) struct OutputOptions {
    /// The port's count of dropped messages, shared by its outputs.
    pub(crate) dropped: Arc<AtomicU64>,
    /// Bytes of the first `shm` ring.
    pub(crate) shm_ring: usize,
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
pub(super) fn until(policy: &OutputPolicy, deadline: Option<Instant>) -> OutputPolicy {
    let max_wait = match deadline {
        None => Duration::ZERO,
        Some(d) => d.saturating_duration_since(Instant::now()),
    };
    OutputPolicy { capacity: policy.capacity, max_wait }
}
