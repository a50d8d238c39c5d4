//! Network wrapper clients: a client for each thing a robot serves, over YARP's device
//! protocols, for our servers and real YARP's alike:
//! - [`RemoteControlBoard`]: a control board (`remote_controlboard`), behind our device traits;
//! - [`RemoteSensors`]: a sensor server (`multipleanalogsensorsclient`);
//! - [`RemoteClock`]: a simulation's clock (gazebo-yarp-plugins' `ClockServer`, and our
//!   `stepWithCommands` exchange);
//! - [`RemoteWrench`]: a simulation's external wrenches (`externalwrench`);
//! - [`SafetyEvents`]: the safety layer's events;
//! - [`RobotMonitor`]: a host's status, the external wrenches applied and the safety events,
//!   for viewers.
//!
//! A client finds the robot through a [`Network`] (`Network::default_network()` reads
//! `yarp.conf` as YARP's tools do).

pub mod base_state;
pub mod clock;
pub mod controlboard;
pub mod monitor;
pub mod safety;
pub mod sensors;
pub mod wrench;

pub use base_state::RemoteBaseState;
pub use clock::RemoteClock;
pub use controlboard::{RemoteControlBoard, RemoteCounters, RemoteParams};
pub use monitor::{Monitored, RobotMonitor};
pub use safety::SafetyEvents;
pub use sensors::{RemoteSensorParams, RemoteSensors};
pub use wrench::RemoteWrench;
pub use yarp_lite::{Carrier, Network};

use yarp_lite::PortError;

use crate::error::{DeviceError, Result};

/// A port error as a device's communication error, saying what was being done.
pub(crate) fn comm(context: &str) -> impl Fn(PortError) -> DeviceError + '_ {
    move |e| DeviceError::Communication(format!("{context}: {e}"))
}

/// Asks the server's output `from` to send to our input `to` (its admin `[add]`, as YARP's
/// clients subscribe to a server's streams).
pub(crate) fn subscribe(net: &Network, from: &str, to: &str, carrier: Carrier) -> Result<()> {
    let (net, from, to) = (net.clone(), from.to_string(), to.to_string());
    let what = format!("connect {from}");
    yarp_lite::runtime::block_on(async move { yarp_lite::port::connect(&net, &from, &to, Some(carrier)).await })
        .map_err(|e| DeviceError::Communication(e.to_string()))?
        .map_err(comm(&what))?;
    Ok(())
}

/// A driver's parameters from its configuration, and the network of the environment's
/// name server (as YARP's tools find it): what every network client's factory needs.
pub(crate) fn factory_setup<T: serde::de::DeserializeOwned>(
    c: &crate::device::DeviceConfig,
    driver: &str,
) -> Result<(T, Network)> {
    let p = serde_json::from_value(c.params.clone()).map_err(|e| DeviceError::Config(format!("{driver}: {e}")))?;
    let net = Network::default_network().map_err(|e| DeviceError::Communication(e.to_string()))?;
    Ok((p, net))
}
