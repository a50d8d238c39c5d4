//! Name server client: YARP's one-command-per-connection text protocol (`NAME_SERVER ...`),
//! which both real `yarpserver` and `yarp-lite server` speak. Every call is bounded by a timeout.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::Duration;

use super::conf::{ConfError, NameServerConfig};

/// Where a port can be reached.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Contact {
    /// Port name, e.g. `/robot/state:o`.
    pub name: String,
    /// Host (IP address as registered).
    pub host: String,
    /// TCP port.
    pub port: u16,
    /// Carrier the port was registered with (normally `tcp`).
    pub carrier: String,
}

impl Contact {
    /// Socket address of the port.
    pub fn addr(&self) -> Result<SocketAddr, NameError> {
        use std::net::ToSocketAddrs;
        if let Ok(ip) = self.host.parse::<std::net::IpAddr>() {
            return Ok(SocketAddr::new(ip, self.port));
        }
        (self.host.as_str(), self.port)
            .to_socket_addrs()
            .ok()
            .and_then(|mut a| a.next())
            .ok_or_else(|| NameError::BadReply(format!("unresolvable host {}", self.host)))
    }

    /// [`Contact::addr`] for async code: a host name is resolved by tokio's resolver (on
    /// the blocking pool), never on an async worker; an IP address needs no lookup.
    pub async fn resolve(&self) -> Result<SocketAddr, NameError> {
        if let Ok(ip) = self.host.parse::<std::net::IpAddr>() {
            return Ok(SocketAddr::new(ip, self.port));
        }
        tokio::net::lookup_host((self.host.as_str(), self.port))
            .await
            .ok()
            .and_then(|mut a| a.next())
            .ok_or_else(|| NameError::BadReply(format!("unresolvable host {}", self.host)))
    }

    /// YARP's text form, `tcp://host:port/name`.
    pub fn uri(&self) -> String {
        format!("{}://{}:{}{}", self.carrier, self.host, self.port, self.name)
    }
}

/// Errors talking to the name server.
#[derive(Debug, thiserror::Error)]
pub enum NameError {
    /// Configuration problem (no yarp.conf, ...).
    #[error(transparent)]
    Config(#[from] ConfError),
    /// Could not connect to the name server.
    #[error("cannot reach the name server at {addr}: {source} (is `yarp-lite server` or `yarpserver` running? check {conf})")]
    Unreachable {
        /// Address tried.
        addr: SocketAddr,
        /// The socket error.
        source: std::io::Error,
        /// The config file consulted.
        conf: String,
    },
    /// The name server did not answer in time.
    #[error("the name server at {addr} did not answer within {timeout:?}")]
    Timeout {
        /// Address tried.
        addr: SocketAddr,
        /// The bound.
        timeout: Duration,
    },
    /// The answer could not be understood.
    #[error("unexpected name server reply: {0}")]
    BadReply(String),
    /// The name is registered to a port that is alive.
    #[error("the name {name} is in use by a live port at {uri}")]
    NameInUse {
        /// The name.
        name: String,
        /// Where the live owner is.
        uri: String,
    },
    /// The name is not a valid YARP port name.
    #[error("invalid port name {0:?}: names start with '/' and contain no spaces")]
    InvalidName(String),
    /// Another I/O error.
    #[error("name server I/O: {0}")]
    Io(std::io::Error),
    /// The name server refused the connection and said why (e.g. it has too many).
    #[error("the name server refused the connection: {0}")]
    Refused(String),
}

/// A client of the name server.
#[derive(Clone, Debug)]
pub struct NameClient {
    addr: SocketAddr,
    timeout: Duration,
}

/// Checks a port name: starts with `/`, no whitespace, not too long.
pub fn check_port_name(name: &str) -> Result<(), NameError> {
    if !name.starts_with('/')
        || name.len() < 2
        || name.len() > 900
        || name.chars().any(|c| c.is_whitespace() || c == '"')
    {
        return Err(NameError::InvalidName(name.to_string()));
    }
    Ok(())
}

impl NameClient {
    /// A client for the server at `addr`, each call bounded by `timeout`.
    pub fn new(addr: SocketAddr, timeout: Duration) -> Self {
        NameClient { addr, timeout }
    }

    /// A client for the server named by `yarp.conf` (see [`NameServerConfig`]).
    pub fn from_config() -> Result<Self, NameError> {
        let c = NameServerConfig::load()?;
        Ok(NameClient::new(c.addr()?, Duration::from_secs(2)))
    }

    /// The server's address.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Sends one command (e.g. `query /foo`) and returns the reply text up to and including
    /// the terminating line (`*** end of message` or a `[...]` line).
    pub fn raw(&self, command: &str) -> Result<String, NameError> {
        let map_io = |e: std::io::Error| {
            if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) {
                NameError::Timeout { addr: self.addr, timeout: self.timeout }
            } else {
                NameError::Io(e)
            }
        };
        let mut s = TcpStream::connect_timeout(&self.addr, self.timeout).map_err(|e| {
            if e.kind() == std::io::ErrorKind::TimedOut {
                NameError::Timeout { addr: self.addr, timeout: self.timeout }
            } else {
                NameError::Unreachable {
                    addr: self.addr,
                    source: e,
                    conf: NameServerConfig::file_for(&NameServerConfig::namespace()).display().to_string(),
                }
            }
        })?;
        s.set_read_timeout(Some(self.timeout)).map_err(NameError::Io)?;
        s.set_write_timeout(Some(self.timeout)).map_err(NameError::Io)?;
        let _ = s.set_nodelay(true);
        s.write_all(format!("NAME_SERVER {command}\r\n").as_bytes()).map_err(map_io)?;
        let deadline = std::time::Instant::now() + self.timeout;
        let mut buf = Vec::with_capacity(256);
        let mut chunk = [0u8; 4096];
        // Where the first line not yet looked at starts: each byte is scanned once.
        let mut scanned = 0usize;
        loop {
            if let Some(end) = reply_end(&buf, &mut scanned) {
                buf.truncate(end);
                break;
            }
            if std::time::Instant::now() > deadline {
                return Err(NameError::Timeout { addr: self.addr, timeout: self.timeout });
            }
            if buf.len() > 16 << 20 {
                return Err(NameError::BadReply("reply larger than 16 MiB".into()));
            }
            let n = s.read(&mut chunk).map_err(map_io)?;
            if n == 0 {
                break;
            }
            buf.extend_from_slice(&chunk[..n]);
        }
        if crate::wire::is_refusal(&buf) {
            return Err(NameError::Refused(crate::wire::refusal_reason(&buf).unwrap_or_default()));
        }
        Ok(String::from_utf8_lossy(&buf).into_owned())
    }

    /// Looks a name up; `Ok(None)` when it is not registered.
    pub fn query(&self, name: &str) -> Result<Option<Contact>, NameError> {
        let r = self.raw(&format!("query {name}"))?;
        Ok(parse_registrations(&r).into_iter().next())
    }

    /// Registers `name`. `None` fields are filled in by the server (`...`): the host then is
    /// the address this client connected from.
    pub fn register(
        &self,
        name: &str,
        carrier: Option<&str>,
        host: Option<&str>,
        port: Option<u16>,
    ) -> Result<Contact, NameError> {
        let port_s = port.map(|p| p.to_string());
        let cmd = format!(
            "register {name} {} {} {}",
            carrier.unwrap_or("..."),
            host.unwrap_or("..."),
            port_s.as_deref().unwrap_or("...")
        );
        let r = self.raw(&cmd)?;
        if let Some(e) = r.lines().find(|l| l.starts_with("*** error")) {
            return Err(NameError::BadReply(e.to_string()));
        }
        parse_registrations(&r).into_iter().next().ok_or_else(|| NameError::BadReply(r.trim().to_string()))
    }

    /// Registers `name` only if no live port owns it: a stale registration (its owner does not
    /// accept connections) is replaced, a live one gives [`NameError::NameInUse`].
    pub fn register_exclusive(
        &self,
        name: &str,
        carrier: Option<&str>,
        host: Option<&str>,
        port: Option<u16>,
    ) -> Result<Contact, NameError> {
        check_port_name(name)?;
        if let Some(c) = self.query(name)? {
            if is_alive(&c, Duration::from_millis(300)) {
                return Err(NameError::NameInUse { name: name.to_string(), uri: c.uri() });
            }
        }
        self.register(name, carrier, host, port)
    }

    /// Removes a registration.
    pub fn unregister(&self, name: &str) -> Result<(), NameError> {
        self.raw(&format!("unregister {name}")).map(|_| ())
    }

    /// All registrations (optionally under a prefix).
    pub fn list(&self, prefix: Option<&str>) -> Result<Vec<Contact>, NameError> {
        let r = self.raw(&match prefix {
            Some(p) => format!("list {p}"),
            None => "list".to_string(),
        })?;
        Ok(parse_registrations(&r))
    }

    /// Sets a property of a registration (`set /port key v1 v2 ...`).
    pub fn set(&self, name: &str, key: &str, values: &[&str]) -> Result<(), NameError> {
        self.raw(&format!("set {name} {key} {}", values.join(" "))).map(|_| ())
    }

    /// Announces a new port (subscription bookkeeping; answered with `[ok]`).
    pub fn announce(&self, name: &str) -> Result<(), NameError> {
        self.raw(&format!("announce {name}")).map(|_| ())
    }

    /// Unregisters every port that does not accept connections; returns their names.
    pub fn clean(&self) -> Result<Vec<String>, NameError> {
        let mut removed = Vec::new();
        for c in self.list(None)? {
            if c.name == "/root" || c.name == "fallback" || c.carrier == "mcast" {
                continue;
            }
            if !is_alive(&c, Duration::from_millis(500)) {
                self.unregister(&c.name)?;
                removed.push(c.name);
            }
        }
        Ok(removed)
    }
}

/// True when a TCP connection to the contact succeeds (a live port listens there).
pub fn is_alive(c: &Contact, timeout: Duration) -> bool {
    let Ok(addr) = c.addr() else { return false };
    match TcpStream::connect_timeout(&addr, timeout) {
        Ok(s) => {
            // Say nothing a port would misread: an unknown carrier is just closed.
            drop(s);
            true
        }
        Err(_) => false,
    }
}

/// The end of a name-server reply (just past its first line that starts with `*` or `[`),
/// looking from `from` on; `from` moves past the complete lines already seen.
fn reply_end(buf: &[u8], from: &mut usize) -> Option<usize> {
    while let Some(i) = buf.get(*from..)?.iter().position(|&c| c == b'\n') {
        let line = &buf[*from..*from + i];
        if line.first() == Some(&b'*') || line.first() == Some(&b'[') {
            return Some(*from + i + 1);
        }
        *from += i + 1;
    }
    None
}

/// Parses `registration name N ip H port P type C` lines.
pub fn parse_registrations(text: &str) -> Vec<Contact> {
    text.lines()
        .filter_map(|l| {
            let w: Vec<&str> = l.split_whitespace().collect();
            if w.len() >= 9 && w[0] == "registration" {
                Some(Contact {
                    name: w[2].trim_matches('"').to_string(),
                    host: w[4].trim_matches('"').to_string(),
                    port: w[6].parse().ok()?,
                    carrier: w[8].to_string(),
                })
            } else {
                None
            }
        })
        .collect()
}
