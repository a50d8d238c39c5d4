//! What every carrier shares: the [`Transport`] trait, a sender's handshake in progress
//! ([`Dial`]) and the link it gives ([`Link`]), its errors, and the reading of a receiver's
//! answer.

use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use tokio::io::AsyncReadExt;
use tokio::net::{TcpStream, UdpSocket};

use super::buf::Buf;
use super::delivery::{ConnError, Handler};
use super::ring;
use crate::wire::{self, Carrier};

/// How long a peer may take over its part of a handshake.
pub(crate) const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(10);

/// How long a sender waits for the receiver's answer to its hello.
pub(crate) const ANSWER_TIMEOUT: Duration = Duration::from_secs(3);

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
    pub(crate) ring: Option<ring::NewRing>,
}

/// An established connection, as the connection task pumps it.
pub(crate) enum Link {
    /// A stream carrier: `tcp`, `fast_tcp`, `text`, `text_ack`.
    Tcp(TcpStream),
    /// Datagrams.
    Udp(UdpLink),
    /// The doorbell socket, and the ring until [`output::Output`] takes it.
    Shm(TcpStream, Option<ring::RingWriter>),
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

/// Reads the 8-byte answer most carriers give a hello (a YA number: the receiver's port), or
/// the refusal line a receiver sends instead.
pub(crate) async fn ya_answer(s: &mut TcpStream, dial: &Dial, what: &'static str) -> Result<i32, DialError> {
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
pub(crate) async fn refused_or_bad(s: &mut TcpStream, first: &[u8; 8], port: &str) -> DialError {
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

/// The sending end of a udp connection.
pub(crate) struct UdpLink {
    pub(super) sock: UdpSocket,
    /// Where each datagram of the message being sent starts in the scratch buffer, and its
    /// length (kept between messages: no allocation per message).
    pub(super) offsets: Vec<(usize, usize)>,
}
