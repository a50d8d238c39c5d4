//! [`RemoteBaseState`]: a simulation's true floating-base state, streamed as
//! gazebo-yarp-plugins' `gazebo_basestate` behind an `analogServer` streams it (ours and
//! gazebo's: `/<robot>/floating_base/state:o`, a vector of 18 values, see
//! [`crate::interfaces::BaseState`]). Read-only: a subscription, the newest message kept.

use std::sync::Mutex;
use std::time::{Duration, Instant};

use yarp_lite::{Carrier, InputPolicy, Network, Port, Stamp};

use crate::error::{DeviceError, Result};
use crate::interfaces::BaseState;

use super::comm;

/// A subscription to a base-state port.
pub struct RemoteBaseState {
    port: Port,
    last: Mutex<Option<(BaseState, Stamp, Instant)>>,
    scratch: Mutex<Vec<f64>>,
}

impl RemoteBaseState {
    /// Subscribes `local` to `remote` (e.g. `/icubSim/floating_base/state:o`); fails if the
    /// robot does not publish it.
    pub fn connect(net: &Network, remote: &str, local: &str) -> Result<RemoteBaseState> {
        let port = Port::builder(local).network(net).input(InputPolicy::Latest).open_blocking().map_err(comm(local))?;
        super::subscribe(net, remote, port.name(), Carrier::Tcp)?;
        Ok(RemoteBaseState { port, last: Mutex::new(None), scratch: Mutex::new(Vec::with_capacity(18)) })
    }

    /// The newest state, its stamp, and how long ago it arrived (`None`: none yet). A
    /// message that is not 18 numbers is an error.
    pub fn latest(&self) -> Result<Option<(BaseState, Stamp, Duration)>> {
        let mut last = self.last.lock().unwrap_or_else(|p| p.into_inner());
        while let Some(m) = self.port.try_read() {
            let mut v = self.scratch.lock().unwrap_or_else(|p| p.into_inner());
            crate::proto::controlboard::decode_state_vector(m.data(), &mut v)
                .map_err(|e| DeviceError::Communication(format!("base state: {e}")))?;
            let values: [f64; 18] = v
                .as_slice()
                .try_into()
                .map_err(|_| DeviceError::Communication(format!("a base state has 18 values, this one {}", v.len())))?;
            *last = Some((BaseState { values }, m.stamp(), m.arrived));
        }
        Ok(last.map(|(b, s, at)| (b, s, at.elapsed())))
    }
}
