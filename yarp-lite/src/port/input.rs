//! The receiving side of a connection: carrier detection, handshake reply, message loop,
//! replies and acks. Shared by ports and by the name server.

use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::sync::oneshot;

use crate::wire::{self, Carrier, Command, WireError};
use crate::Bottle;

/// A boxed future (used only off the hot path: admin and name-server commands).
pub(crate) type BoxFuture<T> = Pin<Box<dyn Future<Output = T> + Send + 'static>>;

/// What a reply is made of.
#[derive(Debug)]
pub enum Reply {
    /// A Bottle: binary on binary carriers, a text line on text carriers.
    Bottle(Bottle),
    /// Encoded Bottle bytes (binary carriers), converted to text on text carriers.
    Encoded(Vec<u8>),
    /// Raw bytes written as they are (the name server's old-style text answers).
    Raw(Vec<u8>),
    /// No reply at all (a plain reader that got a `d` message: YARP sends only the ack).
    Nothing,
}

/// What the receiving side did with a data message.
pub(crate) enum Delivery {
    /// Taken; nothing to answer.
    Done,
    /// Taken; answer this now.
    Reply(Reply),
    /// Taken; the answer will come from the application.
    Later(oneshot::Receiver<Reply>),
    /// The input queue is full and the policy says wait: retry after `space` is notified.
    Full(Arc<tokio::sync::Notify>),
}

/// Information about one input connection.
#[derive(Clone, Debug)]
pub struct InputInfo {
    /// The sender's port name (or `admin`, `anon_rpc`, ...).
    pub from: String,
    /// The carrier.
    pub carrier: Carrier,
    /// Peer address.
    #[allow(dead_code)]
    pub peer: std::net::SocketAddr,
}

/// The receiving end of a port (or name server).
pub(crate) trait Handler: Send + Sync + 'static {
    fn local_port(&self) -> u16;
    fn limits(&self) -> usize;
    fn on_open(&self, info: &InputInfo) -> u64;
    fn on_close(&self, id: u64);
    /// A data message: `data` is Bottle bytes (text carriers are converted first).
    fn on_data(&self, id: u64, reply: bool, envelope: Option<&str>, data: &[u8]) -> Delivery;
    fn on_admin(self: Arc<Self>, id: u64, cmd: Bottle) -> BoxFuture<Bottle>;
    /// A `NAME_SERVER ...` line; `None` when this endpoint is not a name server.
    fn on_name_ser(
        self: Arc<Self>,
        _line: String,
        _peer: std::net::SocketAddr,
    ) -> Option<BoxFuture<String>> {
        None
    }
    /// Whether the connection should end (the port is closing or dropped this input).
    fn input_alive(&self, id: u64) -> bool;
}

const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(10);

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
        Carrier::Tcp | Carrier::FastTcp => binary(&mut s, &mut buf, carrier, peer, &h).await,
        Carrier::Text | Carrier::TextAck => text(&mut s, &mut buf, carrier, peer, &h).await,
        Carrier::NameSer => name_ser(&mut s, &mut buf, &h, peer).await,
        Carrier::Http => {
            let _ = s
                .write_all(b"HTTP/1.0 501 Not Implemented\r\nContent-Type: text/plain\r\n\r\nyarp-lite ports do not serve http\r\n")
                .await;
            Ok(())
        }
        Carrier::Udp | Carrier::Mcast => {
            tracing::warn!(
                ?peer,
                "refused a {} connection: not supported yet, connect with carrier tcp",
                carrier.name()
            );
            Ok(())
        }
    };
    if let Err(e) = r {
        tracing::debug!(?peer, "input connection ended: {e}");
    }
}

/// A growable read buffer with a consumed-prefix offset (compacted lazily).
pub(crate) struct Buf {
    pub(crate) data: Vec<u8>,
    pub(crate) start: usize,
}

impl Buf {
    pub(crate) fn new() -> Self {
        Buf {
            data: Vec::with_capacity(64 * 1024),
            start: 0,
        }
    }
    pub(crate) fn filled(&self) -> &[u8] {
        &self.data[self.start..]
    }
    pub(crate) fn consume(&mut self, n: usize) {
        self.start += n;
        if self.start == self.data.len() {
            self.data.clear();
            self.start = 0;
        }
    }
    /// Reads more bytes; `Ok(false)` at end of stream.
    pub(crate) async fn fill<R: tokio::io::AsyncRead + Unpin>(
        &mut self,
        r: &mut R,
        want: usize,
    ) -> std::io::Result<bool> {
        if self.start > 0
            && (self.start > self.data.len() / 2 || self.data.capacity() - self.data.len() < 4096)
        {
            self.data.drain(..self.start);
            self.start = 0;
        }
        let need = want.max(64 * 1024).min(want.max(4096));
        self.data.reserve(need);
        let n = r.read_buf(&mut self.data).await?;
        Ok(n > 0)
    }
}

#[derive(Debug, thiserror::Error)]
pub(crate) enum ConnError {
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    Wire(#[from] WireError),
    #[error("bad text Bottle: {0}")]
    Text(String),
    #[error("peer closed in the middle of a message")]
    Truncated,
}

async fn binary<H: Handler>(
    s: &mut TcpStream,
    buf: &mut Buf,
    carrier: Carrier,
    peer: std::net::SocketAddr,
    h: &Arc<H>,
) -> Result<(), ConnError> {
    let limit = h.limits();
    let from = loop {
        if let Some((name, n)) = wire::decode_binary_name(buf.filled())? {
            buf.consume(n);
            break name;
        }
        if !tokio::time::timeout(HANDSHAKE_TIMEOUT, buf.fill(s, 1004))
            .await
            .map_err(|_| ConnError::Truncated)??
        {
            return Err(ConnError::Truncated);
        }
    };
    s.write_all(&wire::header_reply(h.local_port())).await?;
    let info = InputInfo {
        from,
        carrier,
        peer,
    };
    let id = h.on_open(&info);
    let r = binary_loop(s, buf, carrier, h, id, limit).await;
    h.on_close(id);
    r
}

async fn binary_loop<H: Handler>(
    s: &mut TcpStream,
    buf: &mut Buf,
    carrier: Carrier,
    h: &Arc<H>,
    id: u64,
    limit: usize,
) -> Result<(), ConnError> {
    let mut out: Vec<u8> = Vec::with_capacity(4096);
    let acks = carrier.acks();
    loop {
        // Handle every complete message already buffered, then flush replies and acks at once.
        loop {
            if !h.input_alive(id) {
                return Ok(());
            }
            let Some(frame) = wire::decode_frame(buf.filled(), limit)? else {
                break;
            };
            let base = buf.start;
            let data_range = base + frame.data_start..base + frame.consumed;
            match frame.command {
                Command::Data { reply, envelope } => {
                    let delivery = loop {
                        let d = h.on_data(
                            id,
                            reply,
                            envelope.as_deref(),
                            &buf.data[data_range.clone()],
                        );
                        match d {
                            Delivery::Full(space) => {
                                if !out.is_empty() {
                                    s.write_all(&out).await?;
                                    out.clear();
                                }
                                let notified = space.notified();
                                tokio::select! {
                                    _ = notified => {}
                                    _ = tokio::time::sleep(Duration::from_millis(50)) => {}
                                }
                                if !h.input_alive(id) {
                                    return Ok(());
                                }
                            }
                            d => break d,
                        }
                    };
                    let rep = match delivery {
                        Delivery::Done | Delivery::Full(_) => None,
                        Delivery::Reply(r) => Some(r),
                        Delivery::Later(rx) => {
                            if !out.is_empty() {
                                s.write_all(&out).await?;
                                out.clear();
                            }
                            Some(rx.await.unwrap_or(Reply::Bottle(Bottle::new())))
                        }
                    };
                    if let Some(r) = rep {
                        write_binary_reply(r, &mut out);
                    }
                }
                Command::Admin => {
                    let b = Bottle::decode(&buf.data[data_range.clone()]).unwrap_or_default();
                    if !out.is_empty() {
                        s.write_all(&out).await?;
                        out.clear();
                    }
                    let reply = h.clone().on_admin(id, b).await;
                    reply.encode_into(&mut out);
                }
                Command::Close => {
                    if acks {
                        out.extend_from_slice(&wire::ACK);
                    }
                    s.write_all(&out).await?;
                    let _ = s.shutdown().await;
                    return Ok(());
                }
                Command::RemoveInput(_) | Command::Other(_) => {}
            }
            if acks {
                out.extend_from_slice(&wire::ACK);
            }
            buf.consume(frame.consumed);
        }
        if !out.is_empty() {
            s.write_all(&out).await?;
            out.clear();
        }
        let want = match wire::decode_index(buf.filled(), limit)? {
            Some((hdr, len)) => hdr + len,
            None => 4096,
        };
        let more = tokio::select! {
            r = buf.fill(s, want) => r?,
            _ = wait_closed(h, id) => return Ok(()),
        };
        if !more {
            return if buf.filled().is_empty() {
                Ok(())
            } else {
                Err(ConnError::Truncated)
            };
        }
    }
}

/// Resolves when the handler drops this input (polled; connections are few).
async fn wait_closed<H: Handler>(h: &Arc<H>, id: u64) {
    loop {
        tokio::time::sleep(Duration::from_millis(200)).await;
        if !h.input_alive(id) {
            return;
        }
    }
}

fn write_binary_reply(r: Reply, out: &mut Vec<u8>) {
    match r {
        Reply::Bottle(b) => b.encode_into(out),
        Reply::Encoded(b) | Reply::Raw(b) => out.extend_from_slice(&b),
        Reply::Nothing => {}
    }
}

fn write_text_reply(r: Reply, out: &mut Vec<u8>) {
    match r {
        Reply::Bottle(b) => {
            out.extend_from_slice(b.to_text().as_bytes());
            out.extend_from_slice(b"\r\n");
        }
        Reply::Encoded(b) => {
            let t = Bottle::decode(&b).map(|b| b.to_text()).unwrap_or_default();
            out.extend_from_slice(t.as_bytes());
            out.extend_from_slice(b"\r\n");
        }
        Reply::Raw(b) => out.extend_from_slice(&b),
        Reply::Nothing => out.extend_from_slice(b"\r\n"),
    }
}

async fn read_line<H: Handler>(
    s: &mut TcpStream,
    buf: &mut Buf,
    h: &Arc<H>,
    id: Option<u64>,
) -> Result<Option<String>, ConnError> {
    let limit = h.limits();
    loop {
        if let Some((line, n)) = wire::decode_line(buf.filled(), limit)? {
            buf.consume(n);
            return Ok(Some(line));
        }
        let more = match id {
            Some(id) => tokio::select! {
                r = buf.fill(s, 4096) => r?,
                _ = wait_closed(h, id) => return Ok(None),
            },
            None => tokio::time::timeout(HANDSHAKE_TIMEOUT, buf.fill(s, 4096))
                .await
                .map_err(|_| ConnError::Truncated)??,
        };
        if !more {
            return Ok(None);
        }
    }
}

async fn text<H: Handler>(
    s: &mut TcpStream,
    buf: &mut Buf,
    carrier: Carrier,
    peer: std::net::SocketAddr,
    h: &Arc<H>,
) -> Result<(), ConnError> {
    let Some(from) = read_line(s, buf, h, None).await? else {
        return Ok(());
    };
    let from = from.trim().to_string();
    s.write_all(format!("Welcome {from}\r\n").as_bytes())
        .await?;
    let id = h.on_open(&InputInfo {
        from,
        carrier,
        peer,
    });
    let r = text_loop(s, buf, carrier, h, id).await;
    h.on_close(id);
    r
}

async fn text_loop<H: Handler>(
    s: &mut TcpStream,
    buf: &mut Buf,
    carrier: Carrier,
    h: &Arc<H>,
    id: u64,
) -> Result<(), ConnError> {
    let limit = h.limits();
    let acks = carrier.acks();
    let mut out = Vec::with_capacity(1024);
    loop {
        let Some(line) = read_line(s, buf, h, Some(id)).await? else {
            return Ok(());
        };
        let cmd = wire::command_from_str(&line);
        match cmd {
            Command::Data { reply, envelope } => {
                let text = loop {
                    if let Some((t, n)) = wire::decode_text_bottle(buf.filled(), limit)? {
                        buf.consume(n);
                        break t;
                    }
                    if !buf.fill(s, 4096).await? {
                        return Err(ConnError::Truncated);
                    }
                };
                let b = Bottle::from_text(&text).map_err(|e| ConnError::Text(e.to_string()))?;
                let bytes = b.encode();
                let delivery = loop {
                    match h.on_data(id, reply, envelope.as_deref(), &bytes) {
                        Delivery::Full(space) => {
                            tokio::select! {
                                _ = space.notified() => {}
                                _ = tokio::time::sleep(Duration::from_millis(50)) => {}
                            }
                            if !h.input_alive(id) {
                                return Ok(());
                            }
                        }
                        d => break d,
                    }
                };
                match delivery {
                    Delivery::Reply(r) => write_text_reply(r, &mut out),
                    Delivery::Later(rx) => {
                        write_text_reply(rx.await.unwrap_or(Reply::Nothing), &mut out)
                    }
                    Delivery::Done | Delivery::Full(_) => {
                        if reply {
                            write_text_reply(Reply::Nothing, &mut out)
                        }
                    }
                }
            }
            Command::Admin => {
                let text = loop {
                    if let Some((t, n)) = wire::decode_text_bottle(buf.filled(), limit)? {
                        buf.consume(n);
                        break t;
                    }
                    if !buf.fill(s, 4096).await? {
                        return Err(ConnError::Truncated);
                    }
                };
                let b = Bottle::from_text(&text).unwrap_or_default();
                let r = h.clone().on_admin(id, b).await;
                write_text_reply(Reply::Bottle(r), &mut out);
            }
            Command::Close => {
                if acks {
                    out.extend_from_slice(b"<ACK>\r\n");
                }
                s.write_all(&out).await?;
                return Ok(());
            }
            Command::Other(ref c) if c == "*" => {
                let r = h
                    .clone()
                    .on_admin(id, Bottle::new().with(crate::vocab("desc")))
                    .await;
                for v in r.iter() {
                    if let Some(t) = v.as_str() {
                        out.extend_from_slice(t.as_bytes());
                        out.extend_from_slice(b"\r\n");
                    }
                }
                out.extend_from_slice(b"*** end of message\r\n");
            }
            Command::RemoveInput(_) | Command::Other(_) => {
                if line.trim().is_empty() {
                    continue;
                }
            }
        }
        if acks {
            out.extend_from_slice(b"<ACK>\r\n");
        }
        s.write_all(&out).await?;
        out.clear();
    }
}

async fn name_ser<H: Handler>(
    s: &mut TcpStream,
    buf: &mut Buf,
    h: &Arc<H>,
    peer: std::net::SocketAddr,
) -> Result<(), ConnError> {
    // "NAME_SER" was the magic; the rest of the line is "VER <command>".
    let Some(line) = read_line(s, buf, h, None).await? else {
        return Ok(());
    };
    let line = line.strip_prefix("VER").unwrap_or(&line).trim().to_string();
    match h.clone().on_name_ser(line, peer) {
        Some(f) => {
            let reply = f.await;
            s.write_all(reply.as_bytes()).await?;
        }
        None => {
            s.write_all(b"*** error: this port is not a name server\r\n*** end of message\r\n")
                .await?;
        }
    }
    let _ = s.shutdown().await;
    Ok(())
}
