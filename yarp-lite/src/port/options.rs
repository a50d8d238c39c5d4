//! How ports are opened: input policies, [`PortOptions`] and [`PortBuilder`].

use std::net::SocketAddr;
use std::time::Duration;

use super::{Network, Port, PortError};
pub use crate::transport::output::OutputPolicy;
use crate::transport::shm;

/// What a reading port keeps when messages arrive faster than they are read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InputPolicy {
    /// Keep only the newest message (what a controller wants from a state stream).
    Latest,
    /// Keep up to this many, dropping the oldest when full (drops are counted).
    Fifo(usize),
    /// Keep up to this many and stop reading the sockets when full, so that writers feel
    /// back-pressure: nothing is dropped here.
    Lossless(usize),
}

/// Options of a port.
#[derive(Clone, Debug)]
pub struct PortOptions {
    /// Input queue policy.
    pub input: InputPolicy,
    /// Output queue policy.
    pub output: OutputPolicy,
    /// Largest message accepted from the network, in bytes.
    pub max_message: usize,
    /// Longest text line accepted from the network, in bytes (default 1 MiB): a text-carrier
    /// Bottle with all its continuation lines, the text handshake, admin commands. Enforced as
    /// the bytes arrive, so a peer that never ends its line costs at most this much memory.
    pub max_text: usize,
    /// Connections accepted at once (default 1024), handshakes in progress included; past
    /// it a connection is refused with a text line saying why, which a yarp-lite sender
    /// reports as [`PortError::Refused`].
    pub max_connections: usize,
    /// udp inputs kept at once (default 64). A udp input is never ended for being idle (a
    /// real `remote_controlboard` sends its `[add]` once; a paused simulation sends nothing
    /// for a while); past this bound the longest-idle one is evicted for the new one.
    pub max_udp_inputs: usize,
    /// Local address to listen on (default all interfaces, any free TCP port).
    pub listen: SocketAddr,
    /// How long [`Port::read_blocking`] keeps looking at an empty queue, yielding the CPU
    /// between looks, before it sleeps (default 100 µs; zero sleeps at once). The library's
    /// I/O thread that receives the message is usually woken on the reader's CPU; a
    /// yielding reader lets it run there and finds the message without being woken from
    /// another CPU, which costs tens of microseconds on a VM whose idle CPUs halt (ping-pong
    /// here: 23-31 µs instead of 80-110 µs). The price is at most this much CPU per read
    /// that has to wait. Threads under a real-time policy (`SCHED_FIFO`, `SCHED_RR`) never
    /// poll: their yield would keep the I/O thread off their CPU.
    pub read_poll: Duration,
    /// Bytes of the shared-memory ring of each `shm` output connection at first (default
    /// 1 MiB, reserved in memory when the connection opens; kept within 64 KiB..=1 GiB). A
    /// message larger than the ring waits while the connection is renewed with a ring that
    /// holds four of it; one larger than 1 GiB is dropped and counted. Set it to a few times
    /// the largest message to skip the renewal.
    pub shm_ring: usize,
    /// Serve each `tcp` / `fast_tcp` input connection on a thread of its own, with blocking
    /// reads that look for the next message (yielding) for `read_poll` first, instead of on
    /// the library's I/O runtime (default false). For RPC servers whose requests are
    /// latency-critical and whose handlers compute (a lockstep simulation's step): a request
    /// then needs no wake-up of a runtime thread (~20 µs a request here), and a request
    /// filter ([`crate::Port::set_request_filter`]) may compute without holding one. A thread per
    /// connection: for ports with few peers.
    pub input_threads: bool,
}

impl Default for PortOptions {
    fn default() -> Self {
        PortOptions {
            input: InputPolicy::Fifo(100),
            output: OutputPolicy::non_blocking(64),
            max_message: 64 << 20,
            max_text: 1 << 20,
            max_connections: 1024,
            max_udp_inputs: 64,
            listen: "0.0.0.0:0".parse().unwrap(),
            read_poll: Duration::from_micros(100),
            shm_ring: shm::DEFAULT_RING,
            input_threads: false,
        }
    }
}

/// How a port is opened: its name, its network and its options, then one of the `open`
/// methods for the kind of port wanted. Each kind opens async or blocking, the blocking
/// twin running the async one on the library's runtime.
///
/// ```no_run
/// use yarp_lite::{InputPolicy, Network, Port};
/// let net = Network::default_network()?;
/// let state = Port::builder("/ctrl/state:i").network(&net).input(InputPolicy::Latest).open_blocking()?;
/// let typed = Port::builder("/ctrl/ref:o").network(&net).buffered_blocking::<Vec<f64>>()?;
/// let rpc = Port::builder("/ctrl/rpc:i").network(&net).rpc_server_blocking()?;
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Debug)]
#[must_use = "a builder opens nothing until one of its `open` methods is called"]
pub struct PortBuilder {
    name: String,
    net: Option<Network>,
    opts: PortOptions,
    input_set: bool,
}

impl PortBuilder {
    pub(crate) fn new(name: &str) -> PortBuilder {
        PortBuilder { name: name.to_string(), net: None, opts: PortOptions::default(), input_set: false }
    }

    /// The network (name server) to register on; without it, the process-wide network of
    /// `yarp.conf` ([`Network::default_network`]).
    pub fn network(mut self, net: &Network) -> Self {
        self.net = Some(net.clone());
        self
    }

    /// All options at once (replaces any set before). Their input policy counts as chosen
    /// (see [`PortBuilder::rpc_server`]) only when it is not the default one.
    pub fn options(mut self, opts: PortOptions) -> Self {
        self.input_set = opts.input != PortOptions::default().input;
        self.opts = opts;
        self
    }

    /// The input queue's policy ([`PortOptions::input`]).
    pub fn input(mut self, policy: InputPolicy) -> Self {
        self.opts.input = policy;
        self.input_set = true;
        self
    }

    /// The output queues' policy ([`PortOptions::output`]).
    pub fn output(mut self, policy: OutputPolicy) -> Self {
        self.opts.output = policy;
        self
    }

    /// The local address to listen on ([`PortOptions::listen`]).
    pub fn listen(mut self, addr: SocketAddr) -> Self {
        self.opts.listen = addr;
        self
    }

    /// The largest message accepted ([`PortOptions::max_message`]).
    pub fn max_message(mut self, bytes: usize) -> Self {
        self.opts.max_message = bytes;
        self
    }

    /// The most connections accepted at once ([`PortOptions::max_connections`]).
    pub fn max_connections(mut self, n: usize) -> Self {
        self.opts.max_connections = n;
        self
    }

    /// The longest text line accepted ([`PortOptions::max_text`]).
    pub fn max_text(mut self, bytes: usize) -> Self {
        self.opts.max_text = bytes;
        self
    }

    async fn parts(self) -> Result<(Network, String, PortOptions), PortError> {
        let net = match self.net {
            Some(n) => n,
            // Reading yarp.conf and resolving its host block: off the async workers.
            None => crate::runtime::handle()
                .spawn_blocking(Network::default_network)
                .await
                .map_err(|e| PortError::Protocol(e.to_string()))??,
        };
        Ok((net, self.name, self.opts))
    }

    /// Opens a plain [`Port`]: reads queue by the input policy, requests that want a reply
    /// are taken as plain data.
    pub async fn open(self) -> Result<Port, PortError> {
        let (net, name, opts) = self.parts().await?;
        Port::open_inner(net, name, opts, false).await
    }

    /// Blocking [`PortBuilder::open`].
    pub fn open_blocking(self) -> Result<Port, PortError> {
        crate::runtime::block_on(self.open())?
    }

    /// Opens a [`BufferedPort<T>`](crate::BufferedPort), carrying one serde type.
    pub async fn buffered<T: serde::Serialize + serde::de::DeserializeOwned>(
        self,
    ) -> Result<crate::BufferedPort<T>, PortError> {
        Ok(crate::BufferedPort::from_port(self.open().await?))
    }

    /// Blocking [`PortBuilder::buffered`].
    pub fn buffered_blocking<T: serde::Serialize + serde::de::DeserializeOwned>(
        self,
    ) -> Result<crate::BufferedPort<T>, PortError> {
        crate::runtime::block_on(self.buffered())?
    }

    /// Opens an [`RpcServer`](crate::RpcServer): requests are answered through
    /// [`Message::reply`] or a handler. Unless an input policy was chosen, requests queue
    /// losslessly up to 1000 (a client past that waits: nothing is dropped), never by the
    /// plain ports' default `Fifo(100)`, which would drop requests.
    pub async fn rpc_server(mut self) -> Result<crate::RpcServer, PortError> {
        if !self.input_set {
            self.opts.input = InputPolicy::Lossless(1000);
        }
        let (net, name, opts) = self.parts().await?;
        Ok(crate::RpcServer::from_port(Port::open_inner(net, name, opts, true).await?))
    }

    /// Blocking [`PortBuilder::rpc_server`].
    pub fn rpc_server_blocking(self) -> Result<crate::RpcServer, PortError> {
        crate::runtime::block_on(self.rpc_server())?
    }
}
