//! The `text` and `text_ack` carriers: one Bottle per text line (or several, while brackets
//! stay open), as people type them. The receiving half is here; senders write through the
//! stream pump of [`tcp`](super::tcp), which frames each message as text for these carriers.

use std::net::SocketAddr;
use std::sync::Arc;

use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;

use super::buf::Buf;
use super::delivery::{deliver, flush, Answer, ConnError, ConnState, Handler, InputInfo, OpenInput, Payload};
use super::link::{Dial, DialError, Link, Transport, HANDSHAKE_TIMEOUT};
use crate::wire::{self, Carrier, Command};
use crate::Bottle;

/// Appends an answer as a text line.
fn text_answer(kind: Answer, answer: &[u8], out: &mut Vec<u8>) {
    match kind {
        Answer::Bottle => {
            let t = Bottle::decode(answer).map(|b| b.to_text()).unwrap_or_default();
            out.extend_from_slice(t.as_bytes());
            out.extend_from_slice(b"\r\n");
        }
        Answer::Raw => out.extend_from_slice(answer),
        Answer::Nothing | Answer::Closed => out.extend_from_slice(b"\r\n"),
    }
}

/// Reads one line; `None` at end of stream or when `conn` closes.
pub(crate) async fn read_line(
    s: &mut TcpStream,
    buf: &mut Buf,
    limit: usize,
    conn: Option<&ConnState>,
) -> Result<Option<String>, ConnError> {
    let mut lines = wire::LineReader::new(limit);
    loop {
        if let Some((line, n)) = lines.next_line(buf.filled())? {
            buf.consume(n);
            return Ok(Some(line));
        }
        let more = match conn {
            Some(c) => tokio::select! {
                r = buf.fill(s, 4096) => r?,
                _ = c.wait_closed() => return Ok(None),
            },
            None => {
                tokio::time::timeout(HANDSHAKE_TIMEOUT, buf.fill(s, 4096)).await.map_err(|_| ConnError::Truncated)??
            }
        };
        if !more {
            return Ok(None);
        }
    }
}

/// Reads a text Bottle, which may continue over several lines.
async fn read_text_bottle(s: &mut TcpStream, buf: &mut Buf, limit: usize) -> Result<Bottle, ConnError> {
    let mut reader = wire::TextBottleReader::new(limit);
    loop {
        if let Some((t, n)) = reader.next_bottle(buf.filled())? {
            buf.consume(n);
            return Bottle::from_text(&t).map_err(|e| ConnError::Text(e.to_string()));
        }
        if !buf.fill(s, 4096).await? {
            return Err(ConnError::Truncated);
        }
    }
}

/// The `text` and `text_ack` carriers.
pub(crate) struct Text;

impl Transport for Text {
    async fn serve<H: Handler>(
        mut s: TcpStream,
        buf: &mut Buf,
        carrier: Carrier,
        peer: SocketAddr,
        h: &Arc<H>,
    ) -> Result<(), ConnError> {
        let Some(from) = read_line(&mut s, buf, h.text_limit(), None).await? else {
            return Ok(());
        };
        let from = from.trim().to_string();
        s.write_all(format!("Welcome {from}\r\n").as_bytes()).await?;
        let conn = OpenInput::open(h, &InputInfo { from, carrier, peer });
        text_loop(&mut s, buf, carrier, h, &conn).await
    }

    async fn answer(mut s: TcpStream, dial: Dial) -> Result<Link, DialError> {
        if dial.carrier == Carrier::TextAck {
            // "Welcome <name>\r\n"; plain `text` receivers answer nothing.
            let mut buf = Buf::new();
            let welcome = tokio::time::timeout(HANDSHAKE_TIMEOUT, read_line(&mut s, &mut buf, 4096, None)).await;
            match welcome {
                Ok(Ok(Some(_))) => {}
                Ok(Ok(None)) => return Err(DialError::Protocol(format!("{} closed before its welcome", dial.target))),
                Ok(Err(e)) => return Err(DialError::Protocol(format!("{}: {e}", dial.target))),
                Err(_) => return Err(DialError::Timeout("text_ack handshake", HANDSHAKE_TIMEOUT)),
            }
            // Whatever followed the welcome would be acks: none can have come yet.
        }
        Ok(Link::Tcp(s))
    }
}

async fn text_loop<H: Handler>(
    s: &mut TcpStream,
    buf: &mut Buf,
    carrier: Carrier,
    h: &Arc<H>,
    conn: &ConnState,
) -> Result<(), ConnError> {
    let limit = h.text_limit();
    let acks = carrier.acks();
    let mut out = Vec::with_capacity(1024);
    let mut answer = Vec::with_capacity(1024);
    loop {
        let Some(line) = read_line(s, buf, limit, Some(conn)).await? else {
            return Ok(());
        };
        match wire::command_from_str(&line) {
            Command::Data { reply, envelope } => {
                let bytes = read_text_bottle(s, buf, limit).await?.encode();
                let a = deliver(
                    h,
                    conn,
                    Some(&mut *s),
                    &mut out,
                    reply,
                    envelope.as_deref(),
                    Payload::Slice(&bytes),
                    &mut answer,
                )
                .await?;
                match a {
                    Answer::Closed => return Ok(()),
                    Answer::Nothing if !reply => {}
                    a => text_answer(a, &answer, &mut out),
                }
            }
            Command::Admin => {
                let b = read_text_bottle(s, buf, limit).await.unwrap_or_default();
                let r = h.clone().on_admin(b).await;
                text_answer(Answer::Bottle, &r.encode(), &mut out);
            }
            Command::Close => {
                if acks {
                    out.extend_from_slice(b"<ACK>\r\n");
                }
                flush(s, &mut out).await?;
                return Ok(());
            }
            Command::Other(ref c) if c == "*" => {
                let r = h.clone().on_admin(Bottle::new().with(crate::vocab("desc"))).await;
                for t in r.iter().filter_map(|v| v.as_str()) {
                    out.extend_from_slice(t.as_bytes());
                    out.extend_from_slice(b"\r\n");
                }
                out.extend_from_slice(b"*** end of message\r\n");
            }
            Command::RemoveInput(from) => h.remove_input(&from),
            Command::Other(_) => {
                if line.trim().is_empty() {
                    continue;
                }
            }
        }
        if acks {
            out.extend_from_slice(b"<ACK>\r\n");
        }
        flush(s, &mut out).await?;
    }
}
