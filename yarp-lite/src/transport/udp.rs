//! The `udp` carrier: a TCP handshake, then datagrams (see [`crate::wire::dgram`]). No acks
//! and no replies; a sender disconnects out of band, through a `text` connection to the
//! receiving port that says `~<sender>` then `q` (as YARP does).

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpStream, UdpSocket};

use super::buf::Buf;
use super::delivery::{deliver, Answer, ConnError, Handler, InputInfo};
use super::link::{ya_answer, Dial, DialError, Link, Transport, UdpLink};
use super::output::{Frame, Output};
use crate::sync::Relock;
use crate::wire::{self, dgram, Carrier};

/// The `udp` carrier.
pub(crate) struct Udp;

impl Transport for Udp {
    async fn serve<H: Handler>(
        mut s: TcpStream,
        buf: &mut Buf,
        carrier: Carrier,
        peer: SocketAddr,
        h: &Arc<H>,
    ) -> Result<(), ConnError> {
        let from = super::tcp::read_binary_name(&mut s, buf).await?;
        serve_input(s, InputInfo { from, carrier, peer }, h).await
    }

    async fn answer(mut s: TcpStream, dial: Dial) -> Result<Link, DialError> {
        // The receiver answers with the UDP port to send to, on the host the handshake reached.
        let port = ya_answer(&mut s, &dial, "udp handshake").await?;
        let io = |e| DialError::Io { context: "udp socket".into(), source: e };
        let port = u16::try_from(port)
            .ok()
            .filter(|p| *p > 0)
            .ok_or_else(|| DialError::Protocol(format!("bad udp port {port} from {}", dial.target)))?;
        let addr = s.peer_addr().map_err(io)?;
        let sock = UdpSocket::bind(if addr.is_ipv4() { "0.0.0.0:0" } else { "[::]:0" }).await.map_err(io)?;
        sock.connect((addr.ip(), port)).await.map_err(io)?;
        Ok(Link::Udp(UdpLink { sock, offsets: Vec::with_capacity(64) }))
    }
}

/// Receives one udp input until its sender disconnects or the port closes.
async fn serve_input<H: Handler>(mut tcp: TcpStream, info: InputInfo, h: &Arc<H>) -> Result<(), ConnError> {
    let sock = UdpSocket::bind(("0.0.0.0", 0)).await?;
    let port = sock.local_addr()?.port();
    tcp.write_all(&wire::ya_number(port as i32)).await?;
    drop(tcp);
    let conn = super::delivery::OpenInput::open(h, &info);
    let limit = h.limits();
    let mut d = vec![0u8; 65536];
    let mut msg: Vec<u8> = Vec::with_capacity(64 * 1024);
    let mut answer = Vec::new();
    let mut out = Vec::new();
    // Packet number expected next; None while skipping the rest of a damaged message.
    let mut expect: Option<i32> = None;
    let r = loop {
        let (n, from) = tokio::select! {
            r = sock.recv_from(&mut d) => match r {
                Ok(x) => x,
                Err(e) => break Err(e.into()),
            },
            _ = conn.wait_closed() => break Ok(()),
        };
        if from.ip() != info.peer.ip() {
            continue; // only the host that made the handshake may feed this input
        }
        conn.touch();
        let Some((num, data)) = dgram::parse(&d[..n]) else {
            expect = None; // bad CRC: the whole message is lost
            msg.clear();
            continue;
        };
        match num {
            -1 => continue,
            0 => msg.clear(),
            k if Some(k) == expect => {}
            _ => {
                expect = None;
                msg.clear();
                continue;
            }
        }
        if msg.len() + data.len() > limit + wire::INDEX_LEN + 4096 {
            expect = None;
            msg.clear();
            continue;
        }
        msg.extend_from_slice(data);
        // A packet number at i32::MAX ends the sequence instead of overflowing.
        expect = num.checked_add(1);
        match wire::decode_frame(&msg, limit) {
            Ok(None) => continue,
            Ok(Some(f)) => {
                if let wire::Command::Data { envelope, .. } = &f.command {
                    // udp cannot carry replies: deliver as a plain message.
                    let data = &msg[f.data_start..f.consumed];
                    let a = deliver(
                        h,
                        &conn,
                        None,
                        &mut out,
                        false,
                        envelope.as_deref(),
                        super::delivery::Payload::Slice(data),
                        &mut answer,
                    )
                    .await?;
                    if matches!(a, Answer::Closed) {
                        break Ok(());
                    }
                }
                msg.clear();
                expect = None;
            }
            Err(e) => {
                tracing::debug!(from = %info.from, "bad udp message: {e}");
                msg.clear();
                expect = None;
            }
        }
    };
    drop(conn);
    r
}

impl UdpLink {
    /// Sends one message (index + command + payload) as datagrams.
    pub(crate) async fn send(&mut self, message: &[u8], scratch: &mut Vec<u8>) -> std::io::Result<()> {
        scratch.clear();
        self.offsets.clear();
        // Split first (sync), then send each datagram.
        let offsets = &mut self.offsets;
        dgram::split(message, dgram::MAX, |d| {
            offsets.push((scratch.len(), d.len()));
            scratch.extend_from_slice(d);
            Ok(())
        })?;
        for &(o, n) in &self.offsets {
            self.sock.send(&scratch[o..o + n]).await?;
        }
        Ok(())
    }
}

/// Tells the receiving port at `addr` to drop the input from `sender` (`~sender` + `q` over
/// `text`).
pub(crate) async fn disconnect(addr: SocketAddr, sender: &str) {
    let fut = async {
        let mut s = TcpStream::connect(addr).await?;
        s.write_all(format!("CONNECT admin\r\n~{sender}\r\nq\r\n").as_bytes()).await?;
        let mut b = [0u8; 256];
        let _ = s.read(&mut b).await; // "Welcome admin"
        Ok::<(), std::io::Error>(())
    };
    let _ = tokio::time::timeout(Duration::from_secs(2), fut).await;
}

/// Moves queued frames to datagrams until sending fails or the output closes; then tells
/// the receiver, out of band, to drop this input.
pub(crate) async fn pump(out: &Arc<Output>, mut link: UdpLink, addr: SocketAddr) -> Result<(), std::io::Error> {
    let mut scratch = Vec::with_capacity(64 * 1024);
    let mut taken: Vec<Arc<Frame>> = Vec::with_capacity(256);
    loop {
        if out.is_closed() {
            disconnect(addr, &out.sender).await;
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
