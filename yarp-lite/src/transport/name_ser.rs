//! `NAME_SER`: the name server's one-command text connections (`NAME_SERVER <command>`).
//! Only the receiving half lives here: the name client is blocking and writes its line
//! itself.

use std::net::SocketAddr;
use std::sync::Arc;

use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;

use super::buf::Buf;
use super::delivery::{ConnError, Handler};
use super::link::{Dial, DialError, Link, Transport};
use super::text::read_line;
use crate::wire::Carrier;

/// `NAME_SER` connections (receive only).
pub(crate) struct NameSer;

impl Transport for NameSer {
    async fn serve<H: Handler>(
        mut s: TcpStream,
        buf: &mut Buf,
        _carrier: Carrier,
        peer: SocketAddr,
        h: &Arc<H>,
    ) -> Result<(), ConnError> {
        // "NAME_SER" was the magic; the rest of the line is "VER <command>".
        let Some(line) = read_line(&mut s, buf, h.text_limit(), None).await? else {
            return Ok(());
        };
        let line = line.strip_prefix("VER").unwrap_or(&line).trim().to_string();
        match h.clone().on_name_ser(line, peer) {
            Some(f) => {
                let reply = f.await;
                s.write_all(reply.as_bytes()).await?;
            }
            None => {
                s.write_all(b"*** error: this port is not a name server\r\n*** end of message\r\n").await?;
            }
        }
        let _ = s.shutdown().await;
        Ok(())
    }

    async fn answer(_s: TcpStream, _dial: Dial) -> Result<Link, DialError> {
        // The name client speaks it, blocking, on its own.
        Err(DialError::CannotSend("name_ser"))
    }
}
