//! The `tcp` and `fast_tcp` carriers: YARP's binary framing over one TCP connection, acked
//! per message (`tcp`) or not (`fast_tcp`). The receiving half reads frames and answers
//! replies and acks; the sending half pumps an [`Output`]'s queue, keeping up to
//! [`WINDOW`](super::output::WINDOW) messages in flight. The text carriers send through the
//! same pump (their framing differs only per message).

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::sync::Notify;

use super::buf::{Buf, LARGE_MESSAGE, LARGE_STEP};
use super::delivery::{deliver, flush, Answer, ConnError, ConnState, Handler, InputInfo, OpenInput, Payload};
use super::link::{ya_answer, Dial, DialError, Link, Transport, HANDSHAKE_TIMEOUT};
use super::output::{Frame, Output, BATCH_LIMIT, WINDOW};
use crate::sync::Relock;
use crate::wire::{self, Carrier, Command};
use crate::Bottle;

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

/// The `tcp` and `fast_tcp` carriers.
pub(crate) struct Tcp;

impl Transport for Tcp {
    async fn serve<H: Handler>(
        mut s: TcpStream,
        buf: &mut Buf,
        carrier: Carrier,
        peer: SocketAddr,
        h: &Arc<H>,
    ) -> Result<(), ConnError> {
        let from = read_binary_name(&mut s, buf).await?;
        let info = InputInfo { from, carrier, peer };
        s.write_all(&wire::header_reply(h.local_port())).await?;
        let conn = OpenInput::open(h, &info);
        if let Some(poll) = h.input_thread() {
            let rest = std::mem::replace(buf, Buf::new());
            return super::threaded::serve(s, rest, carrier, h.clone(), conn, poll).await;
        }
        binary_loop(&mut s, buf, carrier, h, &conn).await
    }

    async fn answer(mut s: TcpStream, dial: Dial) -> Result<Link, DialError> {
        ya_answer(&mut s, &dial, "handshake").await?;
        Ok(Link::Tcp(s))
    }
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
                    // Ended before the ack goes out: a sender that has read it finds the
                    // connection off the port's input list ([list] [in]).
                    conn.kill();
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

/// Moves queued frames to the socket until the connection fails or the output closes.
pub(crate) async fn pump(out: &Arc<Output>, stream: TcpStream) -> Result<(), std::io::Error> {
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
