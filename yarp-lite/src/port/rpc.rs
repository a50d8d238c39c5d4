//! Request/reply: [`RpcClient`] (YARP `RpcClient`, `yarp rpc`) and [`RpcServer`].
//!
//! The client keeps one `tcp` connection to the server port and sends `~d` messages; the
//! reply arrives raw (unframed) before the ack, so the client decodes it to find its end.
//! Every call has a timeout. A server that answers nothing (a plain reader) is detected by
//! the ack arriving first, and reported as [`PortError::NoReply`] instead of hanging.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::{Message, Network, Port, PortError};
use crate::bottle::Limits;
use crate::name::Contact;
use crate::sync::Relock;
use crate::wire::{self, Carrier, Command};
use crate::{Bottle, DecodeError};

/// What came back for one request.
#[derive(Debug, PartialEq, Eq)]
enum Parsed {
    /// A Bottle reply of `n` bytes followed by the ack: `total` bytes in all.
    Reply { reply_len: usize, total: usize },
    /// Raw text (old-style name server answers) up to the ack.
    Text { text_len: usize, total: usize },
    /// Only the ack: the target does not reply.
    NoReply,
}

/// Parses what the server sent after a request: `Ok(None)` if more bytes are needed.
fn parse_reply(buf: &[u8], limit: usize) -> Result<Option<Parsed>, PortError> {
    if buf.len() >= 8 && buf[..8] == wire::ACK {
        return Ok(Some(Parsed::NoReply));
    }
    if buf.len() < 4 {
        return Ok(None);
    }
    let tag = i32::from_le_bytes([buf[0], buf[1], buf[2], buf[3]]);
    if tag & crate::bottle::tag::LIST != 0 && tag & !0x3ff == 0 {
        // Only its length is needed here: walked, not built (no allocation per call).
        match Bottle::measure_prefix(buf, &Limits { max_bytes: limit, max_depth: 64 }) {
            Ok(n) => {
                if buf.len() < n + 8 {
                    return Ok(None);
                }
                if buf[n..n + 8] != wire::ACK {
                    return Err(PortError::Protocol(format!(
                        "expected an ack after the reply, got {:02x?}",
                        &buf[n..n + 8]
                    )));
                }
                Ok(Some(Parsed::Reply { reply_len: n, total: n + 8 }))
            }
            Err(DecodeError::Incomplete) => Ok(None),
            Err(e) => Err(e.into()),
        }
    } else {
        // Raw text: everything up to the ack.
        match buf.windows(8).position(|w| w == wire::ACK) {
            Some(i) => Ok(Some(Parsed::Text { text_len: i, total: i + 8 })),
            None if buf.len() > limit => Err(PortError::Protocol("unterminated text reply".into())),
            None => Ok(None),
        }
    }
}

/// A blocking RPC client: safe to call from a control thread, no runtime needed.
pub struct RpcClient {
    target: String,
    name: String,
    contact: Contact,
    stream: Option<TcpStream>,
    timeout: Duration,
    /// How long a call looks for its reply, yielding, before it sleeps.
    poll: Duration,
    req: Vec<u8>,
    buf: Vec<u8>,
    limit: usize,
}

impl std::fmt::Debug for RpcClient {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RpcClient").field("target", &self.target).finish()
    }
}

impl RpcClient {
    /// Looks `target` up and connects to it, calling itself `anon_rpc` as `yarp rpc` does.
    pub fn connect(net: &Network, target: &str) -> Result<RpcClient, PortError> {
        RpcClient::connect_as(net, target, "anon_rpc")
    }

    /// Like [`RpcClient::connect`], with the sender name `name`.
    pub fn connect_as(net: &Network, target: &str, name: &str) -> Result<RpcClient, PortError> {
        let nc = net.client_or_err()?;
        let contact = nc.query(target)?.ok_or_else(|| PortError::NoSuchPort(target.to_string()))?;
        RpcClient::connect_contact(contact, name)
    }

    /// Connects to a known contact, without a name server.
    pub fn connect_contact(contact: Contact, name: &str) -> Result<RpcClient, PortError> {
        let mut c = RpcClient {
            target: contact.name.clone(),
            name: name.to_string(),
            contact,
            stream: None,
            timeout: Duration::from_secs(5),
            poll: Duration::from_micros(100),
            req: Vec::with_capacity(1024),
            buf: Vec::with_capacity(4096),
            limit: 64 << 20,
        };
        c.reconnect()?;
        Ok(c)
    }

    /// Sets how long a call looks for its reply, yielding the CPU between looks, before it
    /// sleeps (default 100 µs; zero sleeps at once). As with `PortOptions::read_poll`, the
    /// server's I/O thread then usually runs on the caller's CPU and the reply needs no
    /// cross-CPU wake-up: on this project's VM the round trip's p99 fell from 170-250 µs to
    /// 11-105 µs. Real-time threads (`SCHED_FIFO`, `SCHED_RR`) never poll.
    pub fn set_reply_poll(&mut self, poll: Duration) {
        self.poll = poll;
    }

    /// Sets the per-call timeout (default 5 s).
    pub fn set_timeout(&mut self, t: Duration) {
        self.timeout = t;
        if let Some(s) = &self.stream {
            let _ = s.set_read_timeout(Some(t));
        }
    }

    fn reconnect(&mut self) -> Result<(), PortError> {
        let addr = self.contact.addr()?;
        let io = |context: &str| {
            let context = context.to_string();
            move |e| PortError::Io { context, source: e }
        };
        let mut s = TcpStream::connect_timeout(&addr, self.timeout).map_err(io("connect"))?;
        s.set_nodelay(true).map_err(io("nodelay"))?;
        s.set_read_timeout(Some(self.timeout)).map_err(io("timeout"))?;
        let mut hdr = Vec::new();
        wire::encode_header(Carrier::Tcp, &self.name, &mut hdr);
        s.write_all(&hdr).map_err(io("handshake"))?;
        let mut r = [0u8; 8];
        s.read_exact(&mut r).map_err(io("handshake reply"))?;
        if wire::parse_ya_number(&r).is_none() {
            if wire::is_refusal(&r) {
                let mut text = r.to_vec();
                let mut more = [0u8; 512];
                while !text.contains(&b'\n') && text.len() < 4096 {
                    match s.read(&mut more) {
                        Ok(n) if n > 0 => text.extend_from_slice(&more[..n]),
                        _ => break,
                    }
                }
                let reason = wire::refusal_reason(&text).unwrap_or_default();
                return Err(PortError::Refused { port: self.target.clone(), reason });
            }
            return Err(PortError::Protocol(format!("bad handshake reply {:02x?}", r)));
        }
        self.stream = Some(s);
        Ok(())
    }

    /// Sends `request` (encoded Bottle bytes) and writes the reply's bytes into `reply`.
    /// Allocation-free once the buffers have grown to the message size.
    pub fn call_encoded(&mut self, request: &[u8], reply: &mut Vec<u8>) -> Result<(), PortError> {
        self.req.clear();
        wire::encode_message(&Command::Data { reply: true, envelope: None }, request, &mut self.req);
        if self.stream.is_none() {
            self.reconnect()?;
        }
        let r = self.exchange(reply);
        if r.is_err() {
            self.stream = None; // the connection state is unknown: start afresh next time
        }
        r
    }

    fn exchange(&mut self, reply: &mut Vec<u8>) -> Result<(), PortError> {
        let timeout = self.timeout;
        let Some(s) = self.stream.as_mut() else {
            return Err(PortError::NoReply(self.target.clone()));
        };
        s.write_all(&self.req).map_err(|e| PortError::Io { context: "rpc write".into(), source: e })?;
        self.buf.clear();
        let deadline = Instant::now() + timeout;
        let mut chunk = [0u8; 16 * 1024];
        let mut poll_until =
            (!self.poll.is_zero() && !crate::os::real_time_thread()).then(|| Instant::now() + self.poll.min(timeout));
        // Bytes present at the last look for the reply's end. It is looked for again only when
        // the bytes have doubled since, or end in an ack (the reply's last bytes): a large
        // reply arriving in many reads costs linear work, not a rescan per read.
        let mut looked = 0usize;
        loop {
            let worth = looked == 0 || self.buf.len() >= 2 * looked || self.buf.ends_with(&wire::ACK);
            if worth {
                looked = self.buf.len().max(1);
            }
            if let Some(p) = if worth { parse_reply(&self.buf, self.limit)? } else { None } {
                reply.clear();
                return match p {
                    Parsed::Reply { reply_len, .. } => {
                        reply.extend_from_slice(&self.buf[..reply_len]);
                        Ok(())
                    }
                    Parsed::Text { text_len, .. } => {
                        let t = String::from_utf8_lossy(&self.buf[..text_len]).into_owned();
                        Bottle::new().with(t.trim_end().to_string()).encode_into(reply);
                        Ok(())
                    }
                    Parsed::NoReply => Err(PortError::NoReply(self.target.clone())),
                };
            }
            if Instant::now() > deadline {
                return Err(PortError::Timeout("rpc call", timeout));
            }
            if let Some(until) = poll_until {
                // Look for the reply, yielding between looks, before sleeping in `read`: the
                // server's I/O thread, woken on this CPU, then runs here (see
                // `PortOptions::read_poll`).
                match crate::os::try_read(s, &mut chunk) {
                    Some(Ok(0)) => return Err(PortError::NoReply(self.target.clone())),
                    Some(Ok(n)) => {
                        self.buf.extend_from_slice(&chunk[..n]);
                        continue;
                    }
                    Some(Err(e)) => return Err(PortError::Io { context: "rpc read".into(), source: e }),
                    None if Instant::now() < until => {
                        std::thread::yield_now();
                        continue;
                    }
                    None => poll_until = None,
                }
            }
            let n = match s.read(&mut chunk) {
                Ok(0) => return Err(PortError::NoReply(self.target.clone())),
                Ok(n) => n,
                Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {
                    return Err(PortError::Timeout("rpc call", timeout))
                }
                Err(e) => return Err(PortError::Io { context: "rpc read".into(), source: e }),
            };
            self.buf.extend_from_slice(&chunk[..n]);
        }
    }

    /// Sends a Bottle and waits for the reply Bottle.
    pub fn call(&mut self, request: &Bottle) -> Result<Bottle, PortError> {
        let req = request.encode();
        let mut rep = Vec::new();
        self.call_encoded(&req, &mut rep)?;
        Ok(Bottle::decode(&rep)?)
    }

    /// Typed call through serde.
    pub fn call_typed<Req: serde::Serialize, Rep: serde::de::DeserializeOwned>(
        &mut self,
        req: &Req,
    ) -> Result<Rep, PortError> {
        let b = crate::serde::to_bytes(req)?;
        let mut rep = Vec::new();
        self.call_encoded(&b, &mut rep)?;
        Ok(crate::serde::from_bytes(&rep)?)
    }

    /// Async call: runs the blocking exchange off the async threads.
    pub async fn call_async(client: Arc<Mutex<RpcClient>>, request: Bottle) -> Result<Bottle, PortError> {
        crate::runtime::handle()
            .spawn_blocking(move || client.locked().call(&request))
            .await
            .map_err(|e| PortError::Protocol(e.to_string()))?
    }
}

impl Drop for RpcClient {
    fn drop(&mut self) {
        if let Some(mut s) = self.stream.take() {
            let mut msg = Vec::new();
            wire::encode_message(&Command::Close, &[], &mut msg);
            let _ = s.write_all(&msg);
        }
    }
}

/// An RPC server port: requests come in as [`Message`]s to answer with [`Message::reply`], or
/// are answered inline by a handler ([`RpcServer::serve`]).
#[derive(Clone, Debug)]
pub struct RpcServer {
    port: Port,
}

impl RpcServer {
    /// Wraps an open port (opened through [`Port::builder`]'s `rpc_server`).
    pub(crate) fn from_port(port: Port) -> RpcServer {
        RpcServer { port }
    }

    /// Closes the server (see [`Port::close`]): requests not yet answered end their
    /// connections, so their clients get [`PortError::NoReply`] at once.
    pub async fn close(&self) -> Result<(), PortError> {
        self.port.close().await
    }

    /// Blocking [`RpcServer::close`].
    pub fn close_blocking(&self) -> Result<(), PortError> {
        self.port.close_blocking()
    }

    /// The underlying port.
    pub fn port(&self) -> &Port {
        &self.port
    }

    /// Waits for the next request.
    pub async fn read(&self) -> Result<Message, PortError> {
        self.port.read().await
    }

    /// Blocking wait for the next request (`Ok(None)` on timeout).
    pub fn read_blocking(&self, timeout: Option<Duration>) -> Result<Option<Message>, PortError> {
        self.port.read_blocking(timeout)
    }

    /// Answers every request inline with `f`, on the connection's own task (lowest latency).
    /// An undecodable request gets `[fail]`.
    pub fn serve(&self, f: impl Fn(&Bottle) -> Bottle + Send + Sync + 'static) {
        self.port.set_request_handler(move |req, out| match Bottle::decode(req) {
            Ok(b) => f(&b).encode_into(out),
            Err(e) => Bottle::new().with(crate::vocab("fail")).with(e.to_string()).encode_into(out),
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reply_parsing_distinguishes_reply_text_and_silence() {
        let mut b = Bottle::new().with(1).encode();
        let n = b.len();
        b.extend_from_slice(&wire::ACK);
        assert_eq!(parse_reply(&b, 1 << 20).unwrap(), Some(Parsed::Reply { reply_len: n, total: n + 8 }));
        assert_eq!(parse_reply(&b[..n + 3], 1 << 20).unwrap(), None);
        assert_eq!(parse_reply(&wire::ACK, 1 << 20).unwrap(), Some(Parsed::NoReply));
        let mut t = b"registration name /root ip 127.0.0.1 port 10000 type tcp\r\n*** end of message\r\n".to_vec();
        let tl = t.len();
        t.extend_from_slice(&wire::ACK);
        assert_eq!(parse_reply(&t, 1 << 20).unwrap(), Some(Parsed::Text { text_len: tl, total: tl + 8 }));
    }
}
