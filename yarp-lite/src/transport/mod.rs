//! The transport layer, under both ports and the name server: how bytes become messages and
//! back, for every carrier.
//!
//! - [`delivery`]: what receiving carriers hand their messages to (the [`Handler`] a port
//!   or the name server implements, [`deliver`], payloads, the state of an input).
//! - [`accept`]: a slot under the endpoint's cap for each accepted socket, then the carrier
//!   its first 8 bytes name.
//! - One module per carrier, each holding its receiving and its sending half behind
//!   [`Transport`]: [`tcp`] (`tcp`, `fast_tcp`), [`text`] (`text`, `text_ack`), [`udp`],
//!   [`shm`], and [`name_ser`] (receive only). A new carrier is one new module and one line
//!   in [`accept::serve`] and [`dial`].
//! - [`output`]: the sending side common to every carrier (queues, direct writes, the
//!   connection task that reconnects).
//!
//! Nothing here knows ports or the name server: they reach it through [`Handler`] and
//! [`output::OutputOwner`].

pub(crate) mod accept;
pub(crate) mod buf;
pub(crate) mod delivery;
pub(crate) mod name_ser;
pub(crate) mod output;
pub(crate) mod shm;
pub(crate) mod tcp;
pub(crate) mod text;
pub(crate) mod threaded;
pub(crate) mod udp;

use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

use crate::wire::{self, Carrier};
pub(crate) use accept::{dispatch, Slots};
use buf::Buf;
pub(crate) use delivery::{ConnError, Handler};

/// How long a peer may take over its part of a handshake.
pub(crate) const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(10);

/// How long a sender waits for the receiver's answer to its hello.
const ANSWER_TIMEOUT: Duration = Duration::from_secs(3);

/// One carrier (or a family of carriers that share their framing): its receiving half and
/// the sending half of its handshake. Sending then goes through the carrier's pump, which
/// the connection task picks by the [`Link`] the handshake gave.
pub(crate) trait Transport {
    /// Serves an accepted connection whose first 8 bytes named `carrier` (one of this
    /// transport's), until it closes.
    fn serve<H: Handler>(
        s: TcpStream,
        buf: &mut Buf,
        carrier: Carrier,
        peer: SocketAddr,
        h: &Arc<H>,
    ) -> impl Future<Output = Result<(), ConnError>> + Send;

    /// Finishes a sender's handshake: the hello (magic, sender name, and the ring's
    /// description for `shm`) is on the wire; reads the receiver's answer and gives the link.
    fn answer(s: TcpStream, dial: Dial) -> impl Future<Output = Result<Link, DialError>> + Send;
}

/// A sender's handshake in progress.
pub(crate) struct Dial {
    /// The receiving port's name (for messages).
    pub(crate) target: String,
    /// The carrier the hello named.
    pub(crate) carrier: Carrier,
    /// `shm` only: the ring the hello described.
    pub(crate) ring: Option<shm::NewRing>,
}

/// An established connection, as the connection task pumps it.
pub(crate) enum Link {
    /// A stream carrier: `tcp`, `fast_tcp`, `text`, `text_ack`.
    Tcp(TcpStream),
    /// Datagrams.
    Udp(udp::UdpLink),
    /// The doorbell socket, and the ring until [`output::Output`] takes it.
    Shm(TcpStream, Option<shm::RingWriter>),
}

/// Why a connection could not be opened.
#[derive(Debug, thiserror::Error)]
pub(crate) enum DialError {
    /// Socket trouble.
    #[error("{context}: {source}")]
    Io {
        /// What was being done.
        context: String,
        /// The socket error.
        source: std::io::Error,
    },
    /// The receiver took too long.
    #[error("{0} timed out after {1:?}")]
    Timeout(&'static str, Duration),
    /// The receiver answered something else than a handshake.
    #[error("protocol error: {0}")]
    Protocol(String),
    /// The receiver refused and said why.
    #[error("{port} refused the connection: {reason}")]
    Refused {
        /// The receiving port.
        port: String,
        /// Its reason.
        reason: String,
    },
    /// The `shm` carrier could not be set up.
    #[error("shm carrier: {0}")]
    Shm(String),
    /// This carrier cannot send.
    #[error("carrier {0} cannot send")]
    CannotSend(&'static str),
}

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

/// Reads the 8-byte answer most carriers give a hello (a YA number: the receiver's port), or
/// the refusal line a receiver sends instead.
async fn ya_answer(s: &mut TcpStream, dial: &Dial, what: &'static str) -> Result<i32, DialError> {
    let mut r = [0u8; 8];
    tokio::time::timeout(ANSWER_TIMEOUT, s.read_exact(&mut r))
        .await
        .map_err(|_| DialError::Timeout(what, ANSWER_TIMEOUT))?
        .map_err(|e| DialError::Io { context: "handshake reply".into(), source: e })?;
    match wire::parse_ya_number(&r) {
        Some(n) => Ok(n),
        None => Err(refused_or_bad(s, &r, &dial.target).await),
    }
}

/// What a handshake answer that is no YA number means: the receiver's refusal (its text
/// line, read to its end), or a protocol error.
async fn refused_or_bad(s: &mut TcpStream, first: &[u8; 8], port: &str) -> DialError {
    if !wire::is_refusal(first) {
        return DialError::Protocol(format!("bad handshake reply {first:02x?}"));
    }
    let mut text = first.to_vec();
    let mut more = [0u8; 512];
    while !text.contains(&b'\n') && text.len() < 4096 {
        match tokio::time::timeout(Duration::from_millis(500), s.read(&mut more)).await {
            Ok(Ok(n)) if n > 0 => text.extend_from_slice(&more[..n]),
            _ => break,
        }
    }
    DialError::Refused { port: port.to_string(), reason: wire::refusal_reason(&text).unwrap_or_default() }
}
