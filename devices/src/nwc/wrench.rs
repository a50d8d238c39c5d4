//! The client of a simulation's external-wrench port, gazebo-yarp-plugins' `externalwrench`
//! (`/<robot>/applyExternalWrench/rpc:i`): `link fx fy fz tx ty tz duration`, world axes at
//! the link frame's origin, N, N m and s.

use yarp_lite::{Bottle, Network, RpcClient, Value};

use crate::error::{DeviceError, Result};
use crate::proto::vocab;

use super::comm;

/// A connection to a robot's external-wrench RPC port.
pub struct RemoteWrench {
    rpc: RpcClient,
    name: String,
}

impl RemoteWrench {
    /// Connects `local` to `ROBOT/applyExternalWrench/rpc:i` (`robot` is the prefix, e.g.
    /// `/icubSim`).
    pub fn connect(net: &Network, robot: &str, local: &str) -> Result<RemoteWrench> {
        let name = format!("{}/applyExternalWrench/rpc:i", robot.trim_end_matches('/'));
        let rpc = RpcClient::connect_as(net, &name, local).map_err(comm(&name))?;
        Ok(RemoteWrench { rpc, name })
    }

    /// Applies `wrench` (force then torque, world axes at `link`'s origin) for `duration`
    /// seconds of robot time from the next tick.
    pub fn apply(&mut self, link: &str, wrench: [f64; 6], duration: f64) -> Result<()> {
        if !(wrench.iter().all(|v| v.is_finite()) && duration.is_finite() && duration > 0.0) {
            return Err(DeviceError::Config(format!(
                "an external wrench must be finite and last a positive time: {wrench:?} for {duration} s"
            )));
        }
        let mut b = Bottle::new();
        b.push(Value::String(link.into()));
        for v in wrench.into_iter().chain([duration]) {
            b.push(Value::Float64(v));
        }
        let reply = self.rpc.call(&b).map_err(comm(&self.name))?;
        if reply.get(0).and_then(Value::as_vocab) != Some(vocab::OK) {
            return Err(DeviceError::Communication(format!("{} answered {reply}", self.name)));
        }
        Ok(())
    }
}
