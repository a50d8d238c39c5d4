//! A `tcp` / `fast_tcp` input connection served by a thread of its own, with blocking reads
//! (looking for the next message, yielding, for the port's `read_poll` first), instead of by
//! the I/O runtime. For RPC servers whose requests are latency-critical (a lockstep step
//! every few hundred microseconds): a request then needs no wake-up of a runtime worker, and
//! a handler that computes for a while (a physics step) holds no runtime thread. The framing,
//! acks, replies and admin commands are those of [`super::tcp`].

use std::io::{Read, Write};
use std::net::{Shutdown, TcpStream};
use std::sync::Arc;
use std::time::{Duration, Instant};

use super::buf::Buf;
use super::delivery::{later_answer, Answer, ConnError, ConnState, Delivery, Handler, OpenInput, Payload};
use crate::wire::{self, Carrier, Command};
use crate::Bottle;

/// Moves the connection (handshake done, `buf` holding what was read past it) to a thread
/// of its own and waits, without holding a runtime thread, until that thread ends it.
pub(crate) async fn serve<H: Handler>(
    s: tokio::net::TcpStream,
    buf: Buf,
    carrier: Carrier,
    h: Arc<H>,
    conn: OpenInput<H>,
    poll: Duration,
) -> Result<(), ConnError> {
    let s = s.into_std()?;
    s.set_nonblocking(false)?;
    let (tx, rx) = tokio::sync::oneshot::channel();
    std::thread::Builder::new().name("yarp-lite input".into()).spawn(move || {
        let r = run(s, buf, carrier, &h, &conn, poll);
        let _ = tx.send(r);
    })?;
    rx.await.unwrap_or(Ok(()))
}

/// What a read for more bytes found.
enum More {
    Bytes,
    End,
    Closed,
}

fn run<H: Handler>(
    mut s: TcpStream,
    mut buf: Buf,
    carrier: Carrier,
    h: &Arc<H>,
    conn: &ConnState,
    poll: Duration,
) -> Result<(), ConnError> {
    // Woken this often to notice a closed port or a killed connection.
    s.set_read_timeout(Some(Duration::from_millis(100)))?;
    let limit = h.limits();
    let acks = carrier.acks();
    let mut out: Vec<u8> = Vec::with_capacity(4096);
    let mut answer: Vec<u8> = Vec::with_capacity(4096);
    let mut chunk = vec![0u8; 64 * 1024];
    loop {
        while let Some(frame) = wire::decode_frame(buf.filled(), limit)? {
            if !conn.is_alive() {
                return Ok(());
            }
            let data = buf.start + frame.data_start..buf.start + frame.consumed;
            match frame.command {
                Command::Data { reply, envelope } => {
                    let bytes = &buf.data[data];
                    match deliver(h, conn, &mut s, &mut out, reply, envelope.as_deref(), bytes, &mut answer)? {
                        Answer::Closed => return Ok(()),
                        Answer::Nothing => {}
                        Answer::Bottle | Answer::Raw => out.extend_from_slice(&answer),
                    }
                }
                Command::Admin => {
                    let b = Bottle::decode(&buf.data[data]).unwrap_or_default();
                    flush(&mut s, &mut out)?;
                    // A plain thread: the runtime runs the (rare, async) admin command.
                    match crate::runtime::block_on(h.clone().on_admin(b)) {
                        Ok(r) => r.encode_into(&mut out),
                        Err(_) => return Ok(()),
                    }
                }
                Command::Close => {
                    // Ended before the ack goes out (see the tcp carrier's loop).
                    conn.kill();
                    if acks {
                        out.extend_from_slice(&wire::ACK);
                    }
                    flush(&mut s, &mut out)?;
                    let _ = s.shutdown(Shutdown::Both);
                    return Ok(());
                }
                Command::RemoveInput(from) => h.remove_input(&from),
                Command::Other(_) => {}
            }
            if acks {
                out.extend_from_slice(&wire::ACK);
            }
            buf.consume(frame.consumed);
        }
        flush(&mut s, &mut out)?;
        if buf.start > 0 {
            buf.data.drain(..buf.start);
            buf.start = 0;
        }
        match read_more(&s, &mut buf, &mut chunk, h, conn, poll)? {
            More::Bytes => {}
            More::Closed => return Ok(()),
            More::End if buf.filled().is_empty() => return Ok(()),
            More::End => return Err(ConnError::Truncated),
        }
    }
}

/// Reads what arrives next: first looking for it (yielding) for `poll`, then blocking.
/// Memory follows the bytes that arrive, whatever length a header declares.
fn read_more<H: Handler>(
    s: &TcpStream,
    buf: &mut Buf,
    chunk: &mut [u8],
    h: &Arc<H>,
    conn: &ConnState,
    poll: Duration,
) -> Result<More, ConnError> {
    if !poll.is_zero() && !crate::os::real_time_thread() {
        let until = Instant::now() + poll;
        loop {
            match crate::os::try_read(s, chunk) {
                Some(Ok(0)) => return Ok(More::End),
                Some(Ok(n)) => {
                    buf.data.extend_from_slice(&chunk[..n]);
                    return Ok(More::Bytes);
                }
                Some(Err(e)) => return Err(e.into()),
                None if Instant::now() < until && conn.is_alive() => std::thread::yield_now(),
                None => break,
            }
        }
    }
    let mut r = s;
    loop {
        if !conn.is_alive() || h.is_closed() {
            return Ok(More::Closed);
        }
        match r.read(chunk) {
            Ok(0) => return Ok(More::End),
            Ok(n) => {
                buf.data.extend_from_slice(&chunk[..n]);
                return Ok(More::Bytes);
            }
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {}
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e.into()),
        }
    }
}

fn flush(s: &mut TcpStream, out: &mut Vec<u8>) -> Result<(), ConnError> {
    if !out.is_empty() {
        s.write_all(out)?;
        out.clear();
    }
    Ok(())
}

/// [`super::delivery::deliver`] on a plain thread: a queued request's reply is waited for
/// blocking (it comes, or the port drops the request when it closes).
#[allow(clippy::too_many_arguments)]
fn deliver<H: Handler>(
    h: &Arc<H>,
    conn: &ConnState,
    s: &mut TcpStream,
    out: &mut Vec<u8>,
    reply: bool,
    envelope: Option<&str>,
    data: &[u8],
    answer: &mut Vec<u8>,
) -> Result<Answer, ConnError> {
    let mut payload = Payload::Slice(data);
    loop {
        answer.clear();
        match h.on_data(conn, reply, envelope, &mut payload, answer) {
            Delivery::Done => return Ok(Answer::Nothing),
            Delivery::Replied => return Ok(Answer::Bottle),
            Delivery::Later(rx) => {
                flush(s, out)?;
                return Ok(later_answer(rx.blocking_recv().ok(), h.as_ref(), conn, answer));
            }
            Delivery::Full(_) => {
                flush(s, out)?;
                // A lossless queue that is full: look again shortly.
                std::thread::sleep(Duration::from_millis(1));
                if !conn.is_alive() {
                    return Ok(Answer::Closed);
                }
            }
        }
    }
}
