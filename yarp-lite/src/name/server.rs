//! `yarp-lite server`: a name server speaking YARP's protocol, so real YARP tools and ports
//! can use it (and ours can use a real `yarpserver`).
//!
//! Unlike `yarpserver`, registering a name that a live port owns is refused, and `gc`
//! (`yarp-lite name clean`) removes registrations whose port no longer listens.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use super::client::{is_alive, Contact};
use crate::sync::Relock;
use crate::transport::delivery::{self as input, BoxFuture, ConnState, Delivery, Handler, Later, Payload};
use crate::{Bottle, Value};

#[derive(Clone, Debug)]
struct Entry {
    contact: Contact,
    props: BTreeMap<String, Vec<String>>,
}

struct State {
    /// Registrations in the order they were made (what `list` prints).
    entries: Vec<Entry>,
    next_mcast: u32,
    next_tmp: u32,
}

/// Most properties (`set` keys) one registration keeps.
const MAX_PROPERTIES: usize = 64;

/// The bounds of a name server: what a misbehaving or hostile client can make it hold.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NameServerOptions {
    /// Connections served at once (default 256; name-server connections are short, one
    /// command each). Past it a connection gets a `* Error.` line and is closed.
    pub max_connections: usize,
    /// Registrations kept (default 10 000); past it `register` answers an error.
    pub max_names: usize,
}

impl Default for NameServerOptions {
    fn default() -> Self {
        NameServerOptions { max_connections: 256, max_names: 10_000 }
    }
}

/// A running name server.
pub struct NameServer {
    addr: SocketAddr,
    inner: Arc<Inner>,
}

struct Inner {
    state: Mutex<State>,
    host: String,
    port: u16,
    closed: AtomicBool,
    inputs: input::Inputs,
    shutdown: tokio::sync::Notify,
    /// Refuse names owned by live ports (YARP would silently steal them).
    exclusive: bool,
    opts: NameServerOptions,
    /// Itself, for commands that run off the async threads.
    me: std::sync::Weak<Inner>,
}

impl NameServer {
    /// Starts a name server listening on `addr`; `host` is the address it registers itself
    /// under (what clients get for `/root`).
    pub async fn start(addr: SocketAddr, host: Option<String>) -> std::io::Result<NameServer> {
        NameServer::start_with(addr, host, NameServerOptions::default()).await
    }

    /// [`NameServer::start`] from a plain thread (not from inside an async task): for a
    /// program that runs a name server beside its ports, or a test's private one on
    /// `127.0.0.1:0`.
    pub fn start_blocking(addr: SocketAddr, host: Option<String>) -> std::io::Result<NameServer> {
        crate::runtime::block_on(NameServer::start(addr, host))
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::WouldBlock, e))?
    }

    /// [`NameServer::start`] with explicit bounds.
    pub async fn start_with(
        addr: SocketAddr,
        host: Option<String>,
        opts: NameServerOptions,
    ) -> std::io::Result<NameServer> {
        let listener = tokio::net::TcpListener::bind(addr).await?;
        let local = listener.local_addr()?;
        let host =
            host.unwrap_or_else(
                || {
                    if local.ip().is_unspecified() {
                        "127.0.0.1".into()
                    } else {
                        local.ip().to_string()
                    }
                },
            );
        let inner = Arc::new_cyclic(|me| Inner {
            state: Mutex::new(State { entries: Vec::new(), next_mcast: 3, next_tmp: 1 }),
            host: host.clone(),
            port: local.port(),
            closed: AtomicBool::new(false),
            inputs: Mutex::new(Vec::new()),
            shutdown: tokio::sync::Notify::new(),
            exclusive: true,
            opts: opts.clone(),
            me: me.clone(),
        });
        {
            let mut st = inner.state.locked();
            st.entries.push(Entry {
                contact: Contact {
                    name: "/root".into(),
                    host: host.clone(),
                    port: local.port(),
                    carrier: "tcp".into(),
                },
                props: BTreeMap::new(),
            });
            st.entries.push(Entry {
                contact: Contact {
                    name: "fallback".into(),
                    host: "224.2.1.1".into(),
                    port: local.port(),
                    carrier: "mcast".into(),
                },
                props: BTreeMap::new(),
            });
        }
        let i2 = inner.clone();
        let slots = crate::transport::Slots::new(opts.max_connections);
        tokio::spawn(async move {
            loop {
                let accepted = tokio::select! {
                    a = listener.accept() => a,
                    _ = i2.shutdown.notified() => return,
                };
                match accepted {
                    Ok((s, _)) => crate::transport::dispatch(s, i2.clone(), &slots, "the name server"),
                    Err(e) => {
                        tracing::warn!("name server accept: {e}");
                        tokio::time::sleep(Duration::from_millis(10)).await;
                    }
                }
            }
        });
        Ok(NameServer { addr: local, inner })
    }

    /// Where it listens.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Stops accepting connections.
    pub fn stop(&self) {
        self.inner.closed.store(true, Ordering::SeqCst);
        // notify_one stores a permit, so the accept loop sees it even between two accepts.
        self.inner.shutdown.notify_one();
        for c in self.inner.inputs.locked().iter() {
            c.kill();
        }
    }

    /// Executes one command line (`register /x`, `query /x`, `bot list`, ...) and returns the
    /// reply text exactly as it goes on the wire.
    pub fn execute(&self, line: &str) -> String {
        match self.inner.execute(line, None) {
            Answer::Text(t) => t,
            Answer::Bottle(b) => b.to_text() + "\r\n",
        }
    }
}

impl Drop for NameServer {
    fn drop(&mut self) {
        self.stop();
    }
}

enum Answer {
    Text(String),
    Bottle(Bottle),
}

const END: &str = "*** end of message\r\n";

fn reg_line(c: &Contact) -> String {
    format!("registration name {} ip {} port {} type {}\r\n", c.name, c.host, c.port, c.carrier)
}

fn reg_bottle(c: &Contact) -> Bottle {
    let pair = |k: &str, v: Value| Value::List(Bottle::new().with(k).with(v));
    Bottle::new()
        .with("port")
        .with(pair("name", c.name.clone().into()))
        .with(pair("ip", c.host.clone().into()))
        .with(pair("port_number", Value::Int32(c.port as i32)))
        .with(pair("carrier", c.carrier.clone().into()))
}

impl Inner {
    fn execute(&self, line: &str, peer: Option<SocketAddr>) -> Answer {
        let words: Vec<String> = Bottle::from_text(line)
            .map(|b| b.iter().map(|v| v.as_word().unwrap_or_else(|| v.to_text())).collect())
            .unwrap_or_else(|_| line.split_whitespace().map(str::to_owned).collect());
        let mut w: Vec<&str> = words.iter().map(String::as_str).collect();
        if w.first() == Some(&"NAME_SERVER") {
            w.remove(0);
        }
        let bot = w.first() == Some(&"bot");
        if bot {
            w.remove(0);
        }
        let cmd = w.first().copied().unwrap_or("help");
        let arg = |i: usize| w.get(i).copied();
        let mut st = self.state.locked();
        match cmd {
            "register" => {
                let mut name = arg(1).unwrap_or("...").to_string();
                let carrier = arg(2).filter(|s| *s != "...").unwrap_or("tcp").to_string();
                let host = arg(3).filter(|s| *s != "...").map(str::to_owned).unwrap_or_else(|| {
                    if carrier == "mcast" {
                        String::new()
                    } else {
                        peer.map(|p| p.ip().to_string()).unwrap_or_else(|| self.host.clone())
                    }
                });
                let port_req: Option<u16> = arg(4).and_then(|p| p.parse().ok());
                if name == "..." {
                    name = format!("/tmp/port/{}", st.next_tmp);
                    st.next_tmp = st.next_tmp.wrapping_add(1);
                }
                if !name.starts_with('/') {
                    return Answer::Text(format!("*** error: port names start with '/': {name}\r\n{END}"));
                }
                if let Some(i) = st.entries.iter().position(|e| e.contact.name == name) {
                    let old = st.entries[i].contact.clone();
                    let same = Some(old.port) == port_req && old.host == host;
                    if self.exclusive && !same && old.carrier != "mcast" {
                        drop(st);
                        let alive = is_alive(&old, Duration::from_millis(300));
                        st = self.state.locked();
                        if alive {
                            return Answer::Text(format!(
                                "*** error: name {name} is in use by a live port at {}\r\n{END}",
                                old.uri()
                            ));
                        }
                    }
                    st.entries.retain(|e| e.contact.name != name);
                }
                let (host, port) = if carrier == "mcast" {
                    let n = st.next_mcast;
                    st.next_mcast = st.next_mcast.wrapping_add(1);
                    (format!("224.1.{}.{}", 1 + n / 255, n % 255), self.alloc_port(&st, None))
                } else {
                    let port = port_req.unwrap_or_else(|| self.alloc_port(&st, Some(&host)));
                    (host, port)
                };
                if st.entries.len() >= self.opts.max_names {
                    return Answer::Text(format!(
                        "*** error: the name server's table is full ({} names); unregister some or raise max_names\r\n{END}",
                        self.opts.max_names
                    ));
                }
                let c = Contact { name, host, port, carrier };
                st.entries.push(Entry { contact: c.clone(), props: BTreeMap::new() });
                if bot {
                    Answer::Bottle(reg_bottle(&c))
                } else {
                    Answer::Text(reg_line(&c) + END)
                }
            }
            "unregister" => {
                let name = arg(1).unwrap_or("");
                // Unregistering a port also removes what it owns (mcast groups).
                let owned: Vec<String> = st
                    .entries
                    .iter()
                    .find(|e| e.contact.name == name)
                    .and_then(|e| e.props.get("owns").cloned())
                    .unwrap_or_default();
                st.entries.retain(|e| e.contact.name != name && !owned.contains(&e.contact.name));
                if bot {
                    Answer::Bottle(Bottle::new())
                } else {
                    Answer::Text(END.into())
                }
            }
            "query" => {
                let e = st.entries.iter().find(|e| Some(e.contact.name.as_str()) == arg(1));
                match (e, bot) {
                    (Some(e), true) => Answer::Bottle(reg_bottle(&e.contact)),
                    (None, true) => Answer::Bottle(Bottle::new()),
                    (Some(e), false) => Answer::Text(reg_line(&e.contact) + END),
                    (None, false) => Answer::Text(END.into()),
                }
            }
            "list" => {
                let prefix = arg(1).unwrap_or("");
                let sel: Vec<&Entry> = st.entries.iter().filter(|e| e.contact.name.starts_with(prefix)).collect();
                if bot {
                    let mut b = Bottle::new().with("ports");
                    for e in sel {
                        b.push(Value::List(reg_bottle(&e.contact)));
                    }
                    Answer::Bottle(b)
                } else {
                    let mut s: String = sel.iter().map(|e| reg_line(&e.contact)).collect();
                    s.push_str(END);
                    Answer::Text(s)
                }
            }
            "set" | "get" | "check" => {
                let name = arg(1).unwrap_or("").to_string();
                let key = arg(2).unwrap_or("").to_string();
                let Some(e) = st.entries.iter_mut().find(|e| e.contact.name == name) else {
                    return if bot { Answer::Bottle(Bottle::new()) } else { Answer::Text(END.into()) };
                };
                if cmd == "set" {
                    let mut vals: Vec<String> = w.iter().skip(3).map(|s| s.to_string()).collect();
                    vals.sort();
                    if !e.props.contains_key(&key) && e.props.len() >= MAX_PROPERTIES {
                        return Answer::Text(format!(
                            "*** error: port {name} has {MAX_PROPERTIES} properties, the most a name keeps\r\n{END}"
                        ));
                    }
                    e.props.insert(key.clone(), vals);
                }
                let vals = e.props.get(&key).cloned().unwrap_or_default();
                if cmd == "check" {
                    let v = arg(3).unwrap_or("");
                    let present = vals.iter().any(|x| x == v);
                    return Answer::Text(format!("port {name} property {key} value {v} present {present}\r\n{END}"));
                }
                if bot {
                    Answer::Bottle(vals.into_iter().map(Value::String).collect())
                } else {
                    Answer::Text(format!("port {name} property {key} = {}\r\n{END}", vals.join(" ")))
                }
            }
            "route" => {
                let from = arg(1).unwrap_or("");
                let to = arg(2).unwrap_or("");
                let car = st
                    .entries
                    .iter()
                    .find(|e| e.contact.name == to)
                    .map(|e| e.contact.carrier.clone())
                    .unwrap_or("tcp".into());
                Answer::Text(format!("port {from} route {to} = {car}:/{to}\r\n{END}"))
            }
            "announce" => Answer::Text("[ok]\r\n".into()),
            "gc" => {
                let candidates: Vec<Contact> = st
                    .entries
                    .iter()
                    .map(|e| e.contact.clone())
                    .filter(|c| c.name != "/root" && c.carrier != "mcast" && c.name != "fallback")
                    .collect();
                drop(st);
                let dead: Vec<String> = candidates
                    .into_iter()
                    .filter(|c| !is_alive(c, Duration::from_millis(300)))
                    .map(|c| c.name)
                    .collect();
                let mut st = self.state.locked();
                st.entries.retain(|e| !dead.contains(&e.contact.name));
                let mut s: String = dead.iter().map(|n| format!("removed {n}\r\n")).collect();
                s.push_str("garbage collection done.\r\n");
                s.push_str(END);
                Answer::Text(s)
            }
            _ => Answer::Text(format!(
                "Here are some ways to use the name server:\r\n\
                 +   register $portname\r\n+   register $portname $carrier $ipAddress $portNumber\r\n\
                 +   query $portname\r\n+   unregister $portname\r\n+   list [$prefix]\r\n\
                 +   set $portname $property $value\r\n+   get $portname $property\r\n\
                 +   check $portname $property $value\r\n+   route $port1 $port2\r\n+   gc\r\n\
                 +   bot $command   (Bottle replies)\r\n{END}"
            )),
        }
    }

    /// The next port after the server's own that no registration uses and, when `host` is
    /// an address of this machine, that nothing else is bound to: real YARP ports listen on
    /// the number they are given, and one taken by an unrelated socket (an ephemeral client
    /// port, say) would leave them unable to start. Remote hosts cannot be checked from
    /// here; YARP does not check at all.
    fn alloc_port(&self, st: &State, host: Option<&str>) -> u16 {
        let local_ip = host.and_then(|h| h.parse::<std::net::IpAddr>().ok());
        let mut p = self.port.saturating_add(2);
        loop {
            let registered = st.entries.iter().any(|e| e.contact.port == p && e.contact.carrier != "mcast");
            let in_use = !registered
                && local_ip.is_some_and(|ip| {
                    matches!(
                        std::net::TcpListener::bind((ip, p)),
                        Err(ref e) if e.kind() == std::io::ErrorKind::AddrInUse
                    )
                });
            if (!registered && !in_use) || p == u16::MAX {
                return p;
            }
            p += 1;
        }
    }
}

impl Handler for Inner {
    fn local_port(&self) -> u16 {
        self.port
    }
    fn limits(&self) -> usize {
        1 << 20
    }
    fn text_limit(&self) -> usize {
        // Name-server commands and replies are short; real YARP's longest (a `list` reply)
        // goes the other way.
        64 << 10
    }
    fn inputs(&self) -> &input::Inputs {
        &self.inputs
    }
    fn is_closed(&self) -> bool {
        self.closed.load(Ordering::SeqCst)
    }
    fn on_data(
        &self,
        conn: &ConnState,
        _reply: bool,
        _env: Option<&str>,
        data: &mut Payload<'_>,
        answer: &mut Vec<u8>,
    ) -> Delivery {
        let Ok(b) = Bottle::decode(data.bytes()) else {
            Bottle::new().with(crate::vocab("fail")).encode_into(answer);
            return Delivery::Replied;
        };
        let line = b.iter().map(|v| v.as_word().unwrap_or_else(|| v.to_text())).collect::<Vec<_>>().join(" ");
        let Some(me) = self.me.upgrade() else {
            return Delivery::Done;
        };
        let peer = conn.info.peer;
        // Commands may probe liveness (a registration that takes over a name, `gc`): they
        // run on the blocking pool, never on an async worker. Old-style answers are raw text
        // even on binary connections (as yarpserver does); `bot` commands get Bottles.
        let (tx, rx) = tokio::sync::oneshot::channel();
        crate::runtime::handle().spawn_blocking(move || {
            let later = match me.execute(&line, Some(peer)) {
                Answer::Text(t) => Later { bytes: t.into_bytes(), raw: true },
                Answer::Bottle(b) => Later { bytes: b.encode(), raw: false },
            };
            let _ = tx.send(later);
        });
        let _ = answer;
        Delivery::Later(rx)
    }
    fn on_admin(self: Arc<Self>, cmd: Bottle) -> BoxFuture<Bottle> {
        Box::pin(async move {
            match cmd.get(0).and_then(Value::as_word).as_deref() {
                Some("ver") => Bottle::new().with(crate::vocab("ver")).with(1).with(2).with(3),
                // Its input connections, as any YARP port lists them (`yarpserver` is one).
                Some("list") if cmd.get(1).and_then(Value::as_word).as_deref() == Some("in") => self
                    .inputs
                    .locked()
                    .iter()
                    .filter(|c| c.is_alive())
                    .map(|c| Value::String(c.info.from.clone()))
                    .collect(),
                Some("list") => Bottle::new(),
                Some("help") => crate::wire::admin_help(),
                _ => Bottle::new().with(crate::vocab("fail")).with("send [help] for list of valid commands"),
            }
        })
    }
    fn on_name_ser(self: Arc<Self>, line: String, peer: SocketAddr) -> Option<BoxFuture<String>> {
        Some(Box::pin(async move {
            // Commands that probe liveness block briefly: keep them off the async threads.
            let me = self.clone();
            crate::runtime::handle()
                .spawn_blocking(move || match me.execute(&line, Some(peer)) {
                    Answer::Text(t) => t,
                    Answer::Bottle(b) => b.to_text() + "\r\n",
                })
                .await
                .unwrap_or_default()
        }))
    }
}
