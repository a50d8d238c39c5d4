//! The configuration a robot-interface starts from: its devices, their drivers and
//! parameters, how each is served, and where the name server is.

use std::net::SocketAddr;

use devices::nws::HostConfig;
use serde::Deserialize;

/// The ready configuration of the simulated iCub.
pub const ICUB_SIM_TOML: &str = include_str!("../icub-sim.toml");

/// The ready configuration of the simulated iCub with its head and wrists (the `head` part,
/// arms to the wrist; slower: see the file).
pub const ICUB_SIM_FULL_TOML: &str = include_str!("../icub-sim-full.toml");

/// YARP driver names that mean what one of ours does.
pub const DRIVER_ALIASES: &[(&str, &str)] = &[
    ("fakeMotionControl", "fake_motion_control"),
    ("remote_controlboard", "remote_controlboard"),
    ("multipleanalogsensorsclient", "multipleanalogsensorsclient"),
];

/// Why the interface did not start.
#[derive(Debug, thiserror::Error)]
pub enum InterfaceError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not a valid configuration.
    #[error("configuration: {0}")]
    Config(String),
    /// A device did not start.
    #[error("device {name:?}: {source}")]
    Device {
        /// Its name.
        name: String,
        /// Why.
        source: devices::DeviceError,
    },
    /// A server did not start.
    #[error("serving {name:?}: {source}")]
    Serve {
        /// The device.
        name: String,
        /// Why.
        source: devices::nws::HostError,
    },
    /// The network (name server) is not reachable or configured.
    #[error("network: {0}")]
    Network(String),
}

/// The whole file.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InterfaceConfig {
    /// Where the name server is.
    #[serde(default)]
    pub network: NetworkConfig,
    /// The devices, started in this order.
    #[serde(rename = "device", default)]
    pub devices: Vec<DeviceEntry>,
}

/// The `[network]` table.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkConfig {
    /// The name server's address (default: from yarp.conf).
    pub name_server: Option<SocketAddr>,
    /// Run a name server in this process at `name_server`.
    #[serde(default)]
    pub serve_name_server: bool,
}

/// One `[[device]]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeviceEntry {
    /// Its name.
    pub name: String,
    /// The driver.
    pub driver: String,
    /// The driver's parameters.
    #[serde(default)]
    pub params: toml::Table,
    /// How to serve it, if at all (`[device.serve.realtime]`: the clock thread's real-time
    /// measures with `clock = "realtime"`).
    pub serve: Option<HostConfig>,
}

impl InterfaceConfig {
    /// Parses a configuration.
    pub fn parse(text: &str) -> Result<InterfaceConfig, InterfaceError> {
        let c: InterfaceConfig = toml::from_str(text).map_err(|e| InterfaceError::Config(e.to_string()))?;
        c.check()?;
        Ok(c)
    }

    /// Refuses a configuration with no device, two devices of one name, or a name server to
    /// serve at no address.
    pub fn check(&self) -> Result<(), InterfaceError> {
        let c = self;
        if c.devices.is_empty() {
            return Err(InterfaceError::Config("no [[device]] to start".into()));
        }
        let mut names: Vec<&str> = c.devices.iter().map(|d| d.name.as_str()).collect();
        names.sort();
        if let Some(w) = names.windows(2).find(|w| w[0] == w[1]) {
            return Err(InterfaceError::Config(format!("two devices are named {:?}", w[0])));
        }
        if c.network.serve_name_server && c.network.name_server.is_none() {
            return Err(InterfaceError::Config("serve_name_server needs name_server = \"ip:port\"".into()));
        }
        Ok(())
    }
}
