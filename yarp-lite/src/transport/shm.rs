//! The `shm` carrier: yarp-lite's own transport between ports on one host.
//!
//! The writer creates a ring in a file of `/dev/shm`, sends its description over the TCP
//! connection after the usual magic and name ([`crate::wire::ShmDescriptor`]), and unlinks the
//! file once the reader has mapped it (so nothing is left behind when either side dies).
//! Messages are then copied once into the ring by the writer and once out of it by the reader:
//! no kernel copies, which is what makes large messages about twice as fast as loopback TCP.
//! The TCP connection stays open as a doorbell: a byte from the writer wakes a reader that
//! found the ring empty, a byte from the reader wakes a writer that found it full; neither is
//! sent while the other side is awake. Its end is how each side learns that the other is gone.
//!
//! Layout of the file: one page of header (magic, version, capacity, token, then the four
//! shared counters, each on a cache line of its own), then `capacity` bytes of records
//! ([`crate::wire::RingRecord`]). `head` and `tail` count bytes written and consumed since the
//! start; positions are taken modulo the capacity.
//!
//! Trust: the reader validates every counter and record it reads (a corrupt ring ends the
//! connection, never the process), and only maps regular files of the expected size that its
//! own user owns, so remote peers cannot make it map anything. Processes of the same user are
//! trusted not to shrink the file under it (they could as well attach a debugger).

use std::net::SocketAddr;
use std::sync::atomic::Ordering;
use std::sync::Arc;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

use std::time::{Duration, Instant};

use super::buf::Buf;
use super::delivery::{deliver, Answer, ConnError, ConnState, Handler, InputInfo, OpenInput, Payload};
use super::link::{Dial, DialError, Link, Transport, HANDSHAKE_TIMEOUT};
use super::output::{Frame, Output, OutputPolicy};
use super::ring::{is_local, open_ring, NewRing, OpenError, Put, RingReader, MAX_RING};
use crate::sync::{Relock, Rewait};
use crate::wire::{self, Carrier, Command, WireError};

/// The `shm` carrier.
pub(crate) struct Shm;

impl Transport for Shm {
    /// Maps the writer's ring, answers like a `tcp` receiver, then delivers the ring's
    /// messages until the writer goes or the port closes.
    async fn serve<H: Handler>(
        mut s: TcpStream,
        buf: &mut Buf,
        _carrier: Carrier,
        peer: SocketAddr,
        h: &Arc<H>,
    ) -> Result<(), ConnError> {
        let from = super::tcp::read_binary_name(&mut s, buf).await?;
        let desc = loop {
            if let Some((d, n)) = wire::decode_shm_descriptor(buf.filled())? {
                buf.consume(n);
                break d;
            }
            let more = tokio::time::timeout(HANDSHAKE_TIMEOUT, buf.fill(&mut s, 512))
                .await
                .map_err(|_| ConnError::Truncated)??;
            if !more {
                return Err(ConnError::Truncated);
            }
        };
        let opened = if is_local(peer.ip()) {
            // Mapping the file is a system call that may block: off the async workers.
            crate::runtime::handle()
                .spawn_blocking(move || open_ring(&desc))
                .await
                .unwrap_or_else(|e| Err(OpenError::Refused(format!("mapping failed: {e}"))))
        } else {
            Err(OpenError::Refused(format!("the writer ({}) is on another host", peer.ip())))
        };
        let mut ring = match opened {
            Ok(r) => r,
            Err(e) => {
                let _ = s.write_all(format!("{}shm: {e}\r\n", wire::REFUSAL).as_bytes()).await;
                return Err(ConnError::Wire(WireError::Shm(e.to_string())));
            }
        };
        s.write_all(&wire::header_reply(h.local_port())).await?;
        let conn = OpenInput::open(h, &InputInfo { from, carrier: Carrier::Shm, peer });
        ring_loop(&mut s, &mut ring, h, &conn).await
    }

    async fn answer(mut s: TcpStream, dial: Dial) -> Result<Link, DialError> {
        let mut r = [0u8; 8];
        let got = tokio::time::timeout(Duration::from_secs(3), s.read_exact(&mut r))
            .await
            .map_err(|_| DialError::Timeout("shm handshake", Duration::from_secs(3)))?;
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
                text.lines().next().unwrap_or("").trim_start_matches(wire::REFUSAL).to_string()
            };
            return Err(DialError::Shm(format!("{} refused the ring: {why}", dial.target)));
        }
        let Some(ring) = dial.ring else {
            return Err(DialError::Shm("no ring was made for this connection".into()));
        };
        Ok(Link::Shm(s, Some(ring.into_writer())))
    }
}

/// Makes the ring of a new `shm` connection to `target` at `addr`, which must be on this
/// host. Reserving its memory (`posix_fallocate`, `MAP_POPULATE`) can take a while for a
/// large ring: it runs on the blocking pool.
pub(crate) async fn prepare(target: &str, addr: SocketAddr, size: usize) -> Result<NewRing, DialError> {
    if !is_local(addr.ip()) {
        return Err(DialError::Shm(format!("{target} is on another host ({})", addr.ip())));
    }
    crate::runtime::handle()
        .spawn_blocking(move || NewRing::create(size))
        .await
        .map_err(|e| DialError::Shm(format!("cannot create a ring: {e}")))?
        .map_err(|e| DialError::Shm(format!("cannot create a ring: {e}")))
}

/// Delivers the ring's messages; sleeps on the doorbell when the ring is empty.
async fn ring_loop<H: Handler>(
    s: &mut TcpStream,
    ring: &mut RingReader,
    h: &Arc<H>,
    conn: &ConnState,
) -> Result<(), ConnError> {
    // A record is a whole frame: the payload limit plus room for the index and command.
    let limit = h.limits().saturating_add(wire::INDEX_LEN + 4096);
    let mut scratch: Vec<u8> = Vec::with_capacity(64 * 1024);
    let mut out = Vec::new();
    let mut answer = Vec::new();
    let mut bells = [0u8; 64];
    let mut writer_gone = false;
    loop {
        if !conn.is_alive() {
            return Ok(());
        }
        let (got, bell) = ring.next(&mut scratch, limit)?;
        if bell {
            s.write_all(&[1]).await?;
        }
        if !got {
            if writer_gone {
                return Ok(());
            }
            if ring.wait_for_data() {
                continue;
            }
            tokio::select! {
                r = s.read(&mut bells) => {
                    // End of stream: the writer is gone; what it put in the ring still arrives.
                    writer_gone = r? == 0;
                }
                _ = conn.wait_closed() => return Ok(()),
            }
            continue;
        }
        let frame = match wire::decode_frame(&scratch, limit)? {
            Some(f) if f.consumed == scratch.len() => f,
            _ => return Err(ConnError::Wire(WireError::Shm("a ring record that is not one whole message".into()))),
        };
        match frame.command {
            Command::Data { reply, envelope } => {
                // A large message is handed over in its buffer; the ring's next one goes into a
                // recycled one.
                let payload = if scratch.len() >= super::buf::LARGE_MESSAGE {
                    let fresh = h.take_buffer();
                    Payload::Owned(std::mem::replace(&mut scratch, fresh), frame.data_start)
                } else {
                    Payload::Slice(&scratch[frame.data_start..])
                };
                // No reply channel: the writer never asks for one on this carrier.
                let a = deliver(h, conn, None, &mut out, reply, envelope.as_deref(), payload, &mut answer).await?;
                if let Answer::Closed = a {
                    return Ok(());
                }
            }
            Command::Close => return Ok(()),
            Command::RemoveInput(from) => h.remove_input(&from),
            Command::Admin | Command::Other(_) => {}
        }
    }
}

/// The `shm` half of an output's writes.
impl Output {
    /// Copies one message into the `shm` ring from the caller's buffers. When the ring is
    /// full the writer waits for room up to `policy.max_wait`; after that, between
    /// connections, or behind messages already queued, the message is queued (built by
    /// `frame`) and the connection's task moves it to the ring when there is room.
    pub(super) fn shm_write(&self, parts: [&[u8]; 2], policy: &OutputPolicy, frame: impl FnOnce() -> Arc<Frame>) {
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
}

/// Moves queued messages into the `shm` ring as room frees, and passes the reader's wake-ups
/// to waiting writers, until the connection fails or the output closes.
pub(crate) async fn pump(out: &Arc<Output>, mut s: TcpStream) -> Result<(), std::io::Error> {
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
