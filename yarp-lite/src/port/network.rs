//! The network a port lives on ([`Network`]): its name server, and the watchdog that
//! registers ports again when the name server forgets them.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, Weak};
use std::time::Duration;

use super::PortError;
use crate::name::{Contact, NameClient, NameError};
use crate::sync::Relock;
use crate::wire::Carrier;

/// The network a port lives on: which name server, with which timeouts.
#[derive(Clone)]
pub struct Network {
    pub(crate) inner: Arc<NetInner>,
}

pub(crate) struct NetInner {
    pub(crate) client: Option<NameClient>,
    pub(crate) ports: Mutex<Vec<Weak<dyn Registered>>>,
    pub(crate) watchdog: AtomicBool,
    pub(crate) reregister_period: Duration,
}

impl std::fmt::Debug for Network {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Network").field("name_server", &self.inner.client.as_ref().map(|c| c.addr())).finish()
    }
}

/// A port as the name watchdog sees it: its name, where it listens, whether it is closing.
pub(crate) trait Registered: Send + Sync {
    /// The port's name.
    fn name(&self) -> &str;
    /// Its registration as it holds it.
    fn contact(&self) -> Contact;
    /// Records a new registration.
    fn set_contact(&self, c: Contact);
    /// Whether it is closing (or closed).
    fn is_closed(&self) -> bool;
}

static DEFAULT_NET: std::sync::OnceLock<Mutex<Option<Network>>> = std::sync::OnceLock::new();

impl Network {
    /// A network whose name server is at `addr`.
    pub fn with_name_server(addr: SocketAddr) -> Network {
        Network::from_client(Some(NameClient::new(addr, Duration::from_secs(2))))
    }

    /// The process-wide network of the name server `yarp.conf` names (see
    /// [`crate::name::NameServerConfig`]), as every YARP tool finds it: read on first use,
    /// then shared by every caller in the process (one name-watchdog thread for all its
    /// ports). A test or a program with a name server of its own uses
    /// [`Network::with_name_server`].
    pub fn default_network() -> Result<Network, NameError> {
        let cell = DEFAULT_NET.get_or_init(|| Mutex::new(None));
        let mut g = cell.locked();
        if let Some(n) = g.as_ref() {
            return Ok(n.clone());
        }
        let n = Network::from_client(Some(NameClient::from_config()?));
        *g = Some(n.clone());
        Ok(n)
    }

    fn from_client(client: Option<NameClient>) -> Network {
        Network {
            inner: Arc::new(NetInner {
                client,
                ports: Mutex::new(Vec::new()),
                watchdog: AtomicBool::new(false),
                reregister_period: Duration::from_millis(1000),
            }),
        }
    }

    /// The name server's address.
    pub fn name_server(&self) -> Option<SocketAddr> {
        self.inner.client.as_ref().map(|c| c.addr())
    }

    /// The name server client.
    pub fn client(&self) -> Option<&NameClient> {
        self.inner.client.as_ref()
    }

    pub(crate) fn client_or_err(&self) -> Result<NameClient, PortError> {
        self.inner
            .client
            .clone()
            .ok_or_else(|| PortError::Name(NameError::BadReply("no name server configured".into())))
    }

    /// Looks up a port (off the async threads: the name client is blocking and bounded).
    pub async fn lookup(&self, name: &str) -> Result<Option<Contact>, PortError> {
        let nc = self.client_or_err()?;
        let name = name.to_string();
        let r = crate::runtime::handle().spawn_blocking(move || nc.query(&name)).await;
        Ok(r.map_err(|e| PortError::Protocol(e.to_string()))??)
    }

    pub(crate) fn forget(&self, name: &str) {
        self.inner.ports.locked().retain(|w| w.upgrade().map(|c| c.name() != name).unwrap_or(false));
    }

    /// Keeps `port` registered while it lives: the watchdog registers it again when the name
    /// server forgets it.
    pub(crate) fn track<R: Registered + 'static>(&self, port: &Arc<R>) {
        let weak: Weak<R> = Arc::downgrade(port);
        let weak: Weak<dyn Registered> = weak;
        self.inner.ports.locked().push(weak);
        if !self.inner.watchdog.swap(true, Ordering::SeqCst) {
            let inner = Arc::downgrade(&self.inner);
            let spawned =
                std::thread::Builder::new().name("yarp-lite-names".into()).spawn(move || reregister_loop(inner));
            if let Err(e) = spawned {
                // The ports work without it; only a name server restart goes unrepaired.
                tracing::error!("cannot start the name watchdog thread: {e}");
                self.inner.watchdog.store(false, Ordering::SeqCst);
            }
        }
    }
}

/// Re-registers live ports whose registration vanished (e.g. the name server restarted).
fn reregister_loop(inner: Weak<NetInner>) {
    loop {
        let Some(net) = inner.upgrade() else { return };
        let period = net.reregister_period;
        let ports: Vec<Arc<dyn Registered>> = net.ports.locked().iter().filter_map(Weak::upgrade).collect();
        net.ports.locked().retain(|w| w.strong_count() > 0);
        if let Some(nc) = net.client.clone() {
            drop(net);
            for p in ports {
                if p.is_closed() {
                    continue;
                }
                let me = p.contact();
                match nc.query(p.name()) {
                    Ok(Some(c)) if c.port == me.port => {}
                    Ok(_) => {
                        tracing::info!(port = %p.name(), "registration missing: registering again");
                        if let Ok(c) = register(&nc, p.name(), me.port) {
                            p.set_contact(c);
                        }
                        // The port may have closed since the look above, and the name been
                        // missing because it unregistered itself: undo, or it stays stale.
                        if p.is_closed() {
                            if let Ok(Some(c)) = nc.query(p.name()) {
                                if c.port == me.port {
                                    let _ = nc.unregister(p.name());
                                }
                            }
                        }
                    }
                    Err(_) => {} // name server down: try again next period
                }
            }
        } else {
            drop(net);
        }
        std::thread::sleep(period);
    }
}

pub(crate) fn register(nc: &NameClient, name: &str, port: u16) -> Result<Contact, NameError> {
    let c = nc.register_exclusive(name, Some("tcp"), None, Some(port))?;
    let _ = nc.set(name, "offers", &[Carrier::OFFERS]);
    let _ = nc.set(name, "accepts", &[Carrier::OFFERS]);
    let _ = nc.set(name, "process", &[&std::process::id().to_string()]);
    Ok(c)
}
