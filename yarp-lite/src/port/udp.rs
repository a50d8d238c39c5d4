//! The `udp` carrier: a TCP handshake, then datagrams (see [`crate::wire::dgram`]). No acks
//! and no replies; a sender disconnects out of band, through a `text` connection to the
//! receiving port that says `~<sender>` then `q` (as YARP does).

use std::sync::Arc;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpStream, UdpSocket};

use super::input::{deliver, Answer, ConnError, Handler, InputInfo};
use crate::name::Contact;
use crate::wire::{self, dgram};

/// Receives one udp input until its sender disconnects or the port closes.
pub(crate) async fn serve_input<H: Handler>(mut tcp: TcpStream, info: InputInfo, h: &Arc<H>) -> Result<(), ConnError> {
    let sock = UdpSocket::bind(("0.0.0.0", 0)).await?;
    let port = sock.local_addr()?.port();
    tcp.write_all(&wire::ya_number(port as i32)).await?;
    drop(tcp);
    let conn = super::input::OpenInput::open(h, &info);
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
                        super::input::Payload::Slice(data),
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

/// The sending end of a udp connection.
pub(crate) struct UdpLink {
    sock: UdpSocket,
}

impl UdpLink {
    /// Finishes the handshake on `tcp` (its answer is the receiver's UDP port) and opens the
    /// datagram socket.
    pub(crate) async fn open(mut tcp: TcpStream) -> std::io::Result<UdpLink> {
        let mut r = [0u8; 8];
        tcp.read_exact(&mut r).await?;
        let port = wire::parse_ya_number(&r).filter(|p| (1..=65535).contains(p)).ok_or_else(|| {
            std::io::Error::new(std::io::ErrorKind::InvalidData, format!("bad udp handshake reply {r:02x?}"))
        })?;
        // The host the handshake reached: no second name lookup.
        let addr = tcp.peer_addr()?;
        let sock = UdpSocket::bind(if addr.is_ipv4() { "0.0.0.0:0" } else { "[::]:0" }).await?;
        sock.connect((addr.ip(), port as u16)).await?;
        Ok(UdpLink { sock })
    }

    /// Sends one message (index + command + payload) as datagrams.
    pub(crate) async fn send(&self, message: &[u8], scratch: &mut Vec<u8>) -> std::io::Result<()> {
        scratch.clear();
        // Split first (sync), then send each datagram.
        let mut offsets = Vec::new();
        dgram::split(message, dgram::MAX, |d| {
            offsets.push((scratch.len(), d.len()));
            scratch.extend_from_slice(d);
            Ok(())
        })?;
        for (o, n) in offsets {
            self.sock.send(&scratch[o..o + n]).await?;
        }
        Ok(())
    }
}

/// Tells the receiving port to drop the input from `sender` (`~sender` + `q` over `text`).
pub(crate) async fn disconnect(contact: &Contact, sender: &str) {
    let Ok(addr) = contact.resolve().await else { return };
    let fut = async {
        let mut s = TcpStream::connect(addr).await?;
        s.write_all(format!("CONNECT admin\r\n~{sender}\r\nq\r\n").as_bytes()).await?;
        let mut b = [0u8; 256];
        let _ = s.read(&mut b).await; // "Welcome admin"
        Ok::<(), std::io::Error>(())
    };
    let _ = tokio::time::timeout(std::time::Duration::from_secs(2), fut).await;
}
