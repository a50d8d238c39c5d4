//! The client side of the port admin protocol: what `yarp connect`, `yarp disconnect` and
//! `yarp admin rpc` send, for any YARP port (ours or real YARP's).

use std::time::Duration;

use super::{Network, PortError};
use crate::wire::Carrier;
use crate::Bottle;

/// Connects `from` to `to` through `from`'s admin protocol, as `yarp connect` does: works for
/// any YARP port (ours or real YARP's).
pub async fn connect(net: &Network, from: &str, to: &str, carrier: Option<Carrier>) -> Result<String, PortError> {
    let target = match carrier {
        Some(c) => format!("{}:/{}", c.name(), to),
        None => to.to_string(),
    };
    let reply = admin_request(net, from, &Bottle::new().with(crate::vocab("add")).with(target.as_str())).await?;
    admin_result(reply)
}

/// Disconnects `from` from `to` through `from`'s admin protocol (`yarp disconnect`).
pub async fn disconnect(net: &Network, from: &str, to: &str) -> Result<String, PortError> {
    let reply = admin_request(net, from, &Bottle::new().with(crate::vocab("del")).with(to)).await?;
    admin_result(reply)
}

fn admin_result(reply: Bottle) -> Result<String, PortError> {
    let msg = reply.get(1).and_then(|v| v.as_str()).unwrap_or("").trim_end().to_string();
    match reply.get(0).and_then(|v| v.as_i32()) {
        Some(0) => Ok(msg),
        _ => Err(PortError::Protocol(if msg.is_empty() { reply.to_text() } else { msg })),
    }
}

/// Sends one admin Bottle to a port (text_ack carrier, sender `admin`, as YARP's tools do)
/// and returns its answer.
pub async fn admin_request(net: &Network, port: &str, cmd: &Bottle) -> Result<Bottle, PortError> {
    let contact = net.lookup(port).await?.ok_or_else(|| PortError::NoSuchPort(port.to_string()))?;
    let addr = contact.resolve().await?;
    let text = cmd.to_text();
    let fut = async move {
        use tokio::io::{AsyncReadExt, AsyncWriteExt};
        let mut s = tokio::net::TcpStream::connect(addr)
            .await
            .map_err(|e| PortError::Io { context: format!("connect to {port}"), source: e })?;
        s.write_all(format!("CONNACK admin\r\na\r\n{text}\r\n").as_bytes())
            .await
            .map_err(|e| PortError::Io { context: "admin write".into(), source: e })?;
        let mut buf = Vec::new();
        let mut chunk = [0u8; 4096];
        loop {
            let text = String::from_utf8_lossy(&buf);
            if let Some(i) = text.find("<ACK>") {
                let body = &text[..i];
                let mut lines = body.lines();
                lines.next(); // Welcome admin
                let reply: String = lines.collect::<Vec<_>>().join("\n");
                let _ = s.write_all(b"q\r\n").await;
                return Bottle::from_text(reply.trim()).map_err(|e| PortError::Protocol(e.to_string()));
            }
            if buf.len() > 1 << 20 {
                return Err(PortError::Protocol("admin reply too long".into()));
            }
            let n = s.read(&mut chunk).await.map_err(|e| PortError::Io { context: "admin read".into(), source: e })?;
            if n == 0 {
                return Err(PortError::NoReply(port.to_string()));
            }
            buf.extend_from_slice(&chunk[..n]);
        }
    };
    tokio::time::timeout(Duration::from_secs(5), fut)
        .await
        .map_err(|_| PortError::Timeout("admin request", Duration::from_secs(5)))?
}
