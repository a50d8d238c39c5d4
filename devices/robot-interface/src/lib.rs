//! # robot-interface: devices from a TOML file, served on the network
//!
//! YARP's `yarprobotinterface` for this project: it starts the devices a TOML file names, in
//! the file's order (the simulated iCub first in `icub-sim.toml`), and serves those with a
//! `[device.serve]` table as YARP control boards, sensor servers and (for simulations) the
//! gazebo-yarp-plugins clock ([`devices::nws::Host`]).
//!
//! Why a crate of its own, nested under `devices/`: it links the drivers it ships
//! (`sim-device`'s `sim_icub`), and `sim-device` depends on `devices`. Inside `devices` the
//! binary would need `devices → sim-device → devices`, a cycle Cargo refuses; here the chain
//! is `robot-interface → sim-device → devices → {yarp-lite, wbi}`.
//!
//! The file (see `icub-sim.toml` beside this crate's manifest):
//!
//! ```toml
//! [network]                      # optional
//! name_server = "127.0.0.1:10000"  # default: yarp.conf, as YARP's tools find it
//! serve_name_server = false        # true: run one in this process at that address
//!
//! [[device]]
//! name = "icub"
//! driver = "sim_icub"            # or a YARP name meaning the same (see `DRIVER_ALIASES`)
//! params = {}                    # the driver's parameters
//!
//! [device.serve]                 # optional: devices::nws::HostConfig
//! robot = "icubSim"
//! clock = "lockstep"             # or "realtime"
//! [[device.serve.parts]]
//! name = "torso"
//! axes = ["torso_yaw", "torso_roll", "torso_pitch"]
//! ```

mod config;
pub mod xml;

pub use config::{
    DeviceEntry, InterfaceConfig, InterfaceError, NetworkConfig, DRIVER_ALIASES, ICUB_SIM_FULL_TOML, ICUB_SIM_TOML,
};

use std::path::Path;

use devices::nws::{Host, HostStatus};
use devices::{DeviceConfig, Network, Registry};
use yarp_lite::name::NameServer;

impl InterfaceConfig {
    /// Reads and parses a file: TOML, or yarprobotinterface's XML robot file (`.xml`, see
    /// [`xml`]).
    pub fn load(path: &Path) -> Result<InterfaceConfig, InterfaceError> {
        if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("xml")) {
            return xml::load(path, &axis_names);
        }
        let text = std::fs::read_to_string(path)
            .map_err(|source| InterfaceError::Read { path: path.display().to_string(), source })?;
        InterfaceConfig::parse(&text)
    }
}

/// A driver's axis names, from a device made for the asking (for XML wrappers that select
/// axes by index).
fn axis_names(driver: &str, params: &toml::Table) -> Result<Vec<String>, InterfaceError> {
    let ours = DRIVER_ALIASES.iter().find(|(y, _)| *y == driver).map_or(driver, |(_, o)| *o);
    let params = serde_json::to_value(params).map_err(|e| InterfaceError::Config(e.to_string()))?;
    let dc = DeviceConfig { name: "axes".into(), driver: ours.to_string(), params };
    let dev = registry().create(&dc).map_err(|source| InterfaceError::Device { name: driver.into(), source })?;
    let info = dev.axis_info().ok_or_else(|| InterfaceError::Config(format!("{driver} has no axes to serve")))?;
    (0..info.axes())
        .map(|a| {
            info.axis_name(a)
                .map(str::to_string)
                .map_err(|source| InterfaceError::Device { name: driver.into(), source })
        })
        .collect()
}

/// Every driver this binary ships, under our names and YARP's.
pub fn registry() -> Registry {
    let mut r = Registry::new();
    sim_device::register(&mut r);
    r
}

/// The running devices and servers. [`Running::stop`] (or drop) closes every port.
pub struct Running {
    hosts: Vec<(String, Host)>,
    _name_server: Option<NameServer>,
    /// The network in use.
    pub net: Network,
}

impl Running {
    /// The names of every port served, per device.
    pub fn ports(&self) -> Vec<(String, Vec<String>)> {
        self.hosts.iter().map(|(n, h)| (n.clone(), h.port_names())).collect()
    }

    /// The hosts (for status).
    pub fn hosts(&self) -> impl Iterator<Item = (&str, &Host)> {
        self.hosts.iter().map(|(n, h)| (n.as_str(), h))
    }

    /// Stops every server in reverse order, unregistering their ports.
    pub fn stop(mut self) -> Result<(), InterfaceError> {
        let mut first = None;
        while let Some((name, h)) = self.hosts.pop() {
            if let Err(e) = h.stop() {
                first.get_or_insert(InterfaceError::Network(format!("{name}: {e}")));
            }
        }
        first.map_or(Ok(()), Err)
    }
}

/// Starts everything `cfg` names.
pub fn start(cfg: &InterfaceConfig) -> Result<Running, InterfaceError> {
    let name_server = match (cfg.network.serve_name_server, cfg.network.name_server) {
        (true, Some(addr)) => Some(
            NameServer::start_blocking(addr, None)
                .map_err(|e| InterfaceError::Network(format!("name server at {addr}: {e}")))?,
        ),
        _ => None,
    };
    let net = match (&name_server, cfg.network.name_server) {
        (Some(ns), _) => Network::with_name_server(ns.addr()),
        (None, Some(addr)) => Network::with_name_server(addr),
        (None, None) => Network::default_network().map_err(|e| {
            InterfaceError::Network(format!(
                "{e} (start a name server, e.g. `yarp-lite server`, or set [network] name_server)"
            ))
        })?,
    };
    let registry = registry();
    let mut hosts = Vec::new();
    for d in &cfg.devices {
        let driver = DRIVER_ALIASES.iter().find(|(y, _)| *y == d.driver).map_or(d.driver.as_str(), |(_, ours)| ours);
        let params = serde_json::to_value(&d.params).map_err(|e| InterfaceError::Config(e.to_string()))?;
        let dc = DeviceConfig { name: d.name.clone(), driver: driver.to_string(), params };
        let dev = registry.create(&dc).map_err(|source| InterfaceError::Device { name: d.name.clone(), source })?;
        let Some(serve) = &d.serve else {
            tracing::warn!("device {:?} is started but not served (no [device.serve])", d.name);
            continue;
        };
        let host = Host::start(&net, dev, serve.clone())
            .map_err(|source| InterfaceError::Serve { name: d.name.clone(), source })?;
        hosts.push((d.name.clone(), host));
    }
    Ok(Running { hosts, _name_server: name_server, net })
}

/// Starts everything `cfg` names, calls `started` with what runs, serves until `stop` says so
/// (polled every 20 ms), then stops every server and returns each host's last status: what
/// `robot-interface --config` and `wbc serve` do.
pub fn serve(
    cfg: &InterfaceConfig,
    started: impl FnOnce(&Running),
    mut stop: impl FnMut() -> bool,
) -> Result<Vec<(String, HostStatus)>, InterfaceError> {
    let running = start(cfg)?;
    started(&running);
    while !stop() {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let statuses = running.hosts().map(|(n, h)| (n.to_string(), h.status())).collect();
    running.stop()?;
    Ok(statuses)
}

static STOP: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, std::sync::atomic::Ordering::SeqCst);
}

/// Makes SIGINT and SIGTERM set a flag that [`stop_requested`] reads (instead of killing the
/// process, so that every port is unregistered on the way out).
pub fn catch_signals() {
    // SAFETY: installs an async-signal-safe handler (one atomic store).
    unsafe {
        libc::signal(libc::SIGINT, on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t);
    }
}

/// Whether SIGINT or SIGTERM has arrived since [`catch_signals`].
pub fn stop_requested() -> bool {
    STOP.load(std::sync::atomic::Ordering::SeqCst)
}
