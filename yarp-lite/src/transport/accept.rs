//! Accepting: each accepted socket gets a slot under its endpoint's cap and a task, whose
//! first 8 bytes choose the carrier that serves it.

use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

use super::buf::Buf;
use super::delivery::Handler;
use super::link::{Transport, HANDSHAKE_TIMEOUT};
use super::{name_ser, shm, tcp, text, udp};
use crate::wire::{self, Carrier};

/// The accepted connections of an endpoint (a port or the name server), counted against its
/// cap: handshakes in progress count too, so a flood of idle sockets cannot exhaust it.
pub(crate) struct Slots {
    live: std::sync::atomic::AtomicUsize,
    max: usize,
}

/// One taken slot, given back when the connection's task ends however it ends.
pub(crate) struct Slot(Arc<Slots>);

impl Drop for Slot {
    fn drop(&mut self) {
        self.0.live.fetch_sub(1, Ordering::SeqCst);
    }
}

impl Slots {
    pub(crate) fn new(max: usize) -> Arc<Slots> {
        Arc::new(Slots { live: Default::default(), max: max.max(1) })
    }

    fn take(self: &Arc<Self>) -> Option<Slot> {
        self.live.fetch_update(Ordering::SeqCst, Ordering::SeqCst, |n| (n < self.max).then_some(n + 1)).ok()?;
        Some(Slot(self.clone()))
    }
}

/// Serves an accepted connection on its own task if `slots` has room for it. Past the cap
/// the peer is told why in one text line (yarp-lite senders report it as
/// [`PortError::Refused`](crate::PortError::Refused)) and the socket closed.
pub(crate) fn dispatch<H: Handler>(s: TcpStream, h: Arc<H>, slots: &Arc<Slots>, endpoint: &str) {
    match slots.take() {
        Some(slot) => {
            tokio::spawn(async move {
                let _slot = slot;
                serve(s, h).await;
            });
        }
        None => {
            let line =
                format!("{}too many connections: {endpoint} accepts at most {} at once\r\n", wire::REFUSAL, slots.max);
            tracing::warn!(%endpoint, max = slots.max, "connection refused: too many connections");
            tokio::spawn(async move {
                let mut s = s;
                let _ = tokio::time::timeout(Duration::from_secs(1), s.write_all(line.as_bytes())).await;
            });
        }
    }
}

/// Serves one accepted connection until it closes. Errors end only this connection.
pub(crate) async fn serve<H: Handler>(mut s: TcpStream, h: Arc<H>) {
    let _ = s.set_nodelay(true);
    let peer = match s.peer_addr() {
        Ok(p) => p,
        Err(_) => return,
    };
    let mut magic = [0u8; 8];
    match tokio::time::timeout(HANDSHAKE_TIMEOUT, s.read_exact(&mut magic)).await {
        Ok(Ok(_)) => {}
        _ => return, // a liveness probe or an idle peer: nothing to do
    }
    let Some(carrier) = Carrier::from_magic(&magic) else {
        let _ = s.write_all(wire::PROTOCOL_NOT_FOUND.as_bytes()).await;
        tracing::debug!(?peer, "unknown carrier magic {:02x?}", magic);
        return;
    };
    let mut buf = Buf::new();
    let r = match carrier {
        Carrier::Tcp | Carrier::FastTcp => tcp::Tcp::serve(s, &mut buf, carrier, peer, &h).await,
        Carrier::Udp => udp::Udp::serve(s, &mut buf, carrier, peer, &h).await,
        Carrier::Text | Carrier::TextAck => text::Text::serve(s, &mut buf, carrier, peer, &h).await,
        Carrier::Shm => shm::Shm::serve(s, &mut buf, carrier, peer, &h).await,
        Carrier::NameSer => name_ser::NameSer::serve(s, &mut buf, carrier, peer, &h).await,
        Carrier::Http => {
            let _ = s
                .write_all(b"HTTP/1.0 501 Not Implemented\r\nContent-Type: text/plain\r\n\r\nyarp-lite ports do not serve http\r\n")
                .await;
            Ok(())
        }
        Carrier::Mcast => {
            tracing::warn!(?peer, "refused an mcast connection: not supported, connect with tcp or udp");
            Ok(())
        }
    };
    if let Err(e) = r {
        tracing::debug!(?peer, "input connection ended: {e}");
    }
}
