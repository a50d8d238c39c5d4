//! Opening a port: [`PortBuilder`], from [`Port::builder`].

use std::net::SocketAddr;

use super::handle::Port;
use super::network::Network;
use super::options::{InputPolicy, OutputPolicy, PortOptions};
use super::PortError;

impl Port {
    /// Starts opening a port named `name` (see [`PortBuilder`]): the one way to open any
    /// kind of port, async ([`PortBuilder::open`]) or blocking ([`PortBuilder::open_blocking`]).
    pub fn builder(name: &str) -> PortBuilder {
        PortBuilder::new(name)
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
