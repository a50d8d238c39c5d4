//! The errors of port operations.

use std::time::Duration;

use crate::name::NameError;
use crate::transport::DialError;

/// Errors of port operations.
#[derive(Debug, thiserror::Error)]
pub enum PortError {
    /// Name server trouble.
    #[error(transparent)]
    Name(#[from] NameError),
    /// Socket trouble.
    #[error("{context}: {source}")]
    Io {
        /// What was being done.
        context: String,
        /// The socket error.
        source: std::io::Error,
    },
    /// The target of a connection is not registered.
    #[error("no port named {0} is registered")]
    NoSuchPort(String),
    /// The carrier cannot be used for this.
    #[error("carrier {0} is not supported for this connection (use tcp, fast_tcp, udp, text, text_ack or shm)")]
    UnsupportedCarrier(String),
    /// Timed out.
    #[error("{0} timed out after {1:?}")]
    Timeout(&'static str, Duration),
    /// The port has been closed.
    #[error("the port is closed")]
    Closed,
    /// The `shm` carrier could not be set up (another host, no room for the ring, or a
    /// reader that refused it).
    #[error("shm carrier: {0}")]
    Shm(String),
    /// A blocking call from async code.
    #[error(transparent)]
    BlockingInAsync(#[from] crate::runtime::BlockingInAsync),
    /// A message could not be encoded or decoded.
    #[error(transparent)]
    Serde(#[from] crate::serde::SerdeError),
    /// A received message is not a valid Bottle.
    #[error(transparent)]
    Decode(#[from] crate::DecodeError),
    /// The receiver refused the connection and said why (e.g. it has too many).
    #[error("{port} refused the connection: {reason}")]
    Refused {
        /// The port that refused.
        port: String,
        /// Its reason.
        reason: String,
    },
    /// The peer answered something unexpected.
    #[error("protocol error: {0}")]
    Protocol(String),
    /// The request got no reply (the target is a plain reader, or closed the connection).
    #[error("no reply from {0}")]
    NoReply(String),
}

impl From<DialError> for PortError {
    fn from(e: DialError) -> PortError {
        match e {
            DialError::Io { context, source } => PortError::Io { context, source },
            DialError::Timeout(what, after) => PortError::Timeout(what, after),
            DialError::Protocol(m) => PortError::Protocol(m),
            DialError::Refused { port, reason } => PortError::Refused { port, reason },
            DialError::Shm(m) => PortError::Shm(m),
            DialError::CannotSend(c) => PortError::UnsupportedCarrier(c.into()),
        }
    }
}
