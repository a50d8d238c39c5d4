//! Opening a connection: connect, send the hello, and let the carrier read the answer.

use std::net::SocketAddr;

use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;

use super::link::{Dial, DialError, Link, Transport, ANSWER_TIMEOUT};
use super::{shm, tcp, text, udp};
use crate::wire::{self, Carrier};

/// Opens a connection from `sender` to `target` at `addr` with `carrier`: connects, sends the
/// hello, and lets the carrier's [`Transport::answer`] read the receiver's answer. `shm_ring`
/// is the size of the ring an `shm` connection makes (set up on the blocking pool: reserving
/// its memory may block).
pub(crate) async fn dial(
    sender: &str,
    target: &str,
    addr: SocketAddr,
    carrier: Carrier,
    shm_ring: usize,
) -> Result<Link, DialError> {
    if !carrier.can_send() {
        return Err(DialError::CannotSend(carrier.name()));
    }
    let ring = if carrier == Carrier::Shm { Some(shm::prepare(target, addr, shm_ring).await?) } else { None };
    let connect = TcpStream::connect(addr);
    let mut s = tokio::time::timeout(ANSWER_TIMEOUT, connect)
        .await
        .map_err(|_| DialError::Timeout("connect", ANSWER_TIMEOUT))?
        .map_err(|e| DialError::Io { context: format!("connect to {target} at {addr}"), source: e })?;
    let _ = s.set_nodelay(true);
    let mut hello = Vec::new();
    wire::encode_header(carrier, sender, &mut hello);
    if let Some(r) = &ring {
        wire::encode_shm_descriptor(r.descriptor(), &mut hello);
    }
    s.write_all(&hello).await.map_err(|e| DialError::Io { context: "handshake".into(), source: e })?;
    let dial = Dial { target: target.to_string(), carrier, ring };
    match carrier {
        Carrier::Tcp | Carrier::FastTcp => tcp::Tcp::answer(s, dial).await,
        Carrier::Text | Carrier::TextAck => text::Text::answer(s, dial).await,
        Carrier::Udp => udp::Udp::answer(s, dial).await,
        Carrier::Shm => shm::Shm::answer(s, dial).await,
        c => Err(DialError::CannotSend(c.name())),
    }
}
