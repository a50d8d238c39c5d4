//! The reader of a robot's safety events (`/<robot>/safety:o`, `crate::proto::safety`).

use std::time::Duration;

use yarp_lite::{Network, Port};

use crate::error::{DeviceError, Result};
use crate::proto::safety::SafetyEvent;

use super::{comm, subscribe};

/// Our input subscribed to a robot's `safety:o`.
pub struct SafetyEvents {
    port: Port,
}

impl SafetyEvents {
    /// Opens `local` and subscribes it to `ROBOT/safety:o` (`robot` is the prefix, e.g.
    /// `/icubSim`).
    pub fn connect(net: &Network, robot: &str, local: &str) -> Result<SafetyEvents> {
        let port = Port::builder(local).network(net).open_blocking().map_err(comm(local))?;
        let from = format!("{}/safety:o", robot.trim_end_matches('/'));
        subscribe(net, &from, local, yarp_lite::Carrier::Tcp)?;
        Ok(SafetyEvents { port })
    }

    /// The next event, waiting at most `timeout` (`Ok(None)` when none came); a message
    /// that is not an event is an error naming it.
    pub fn next(&self, timeout: Duration) -> Result<Option<SafetyEvent>> {
        let Some(m) = self.port.read_blocking(Some(timeout)).map_err(comm("safety:o"))? else { return Ok(None) };
        let b = m.bottle().map_err(|e| DeviceError::Communication(format!("safety:o: {e}")))?;
        SafetyEvent::parse(&b).map(Some).map_err(|e| DeviceError::Communication(format!("safety:o: {e}")))
    }

    /// Waits up to `timeout` for an event that `want` accepts, skipping the others.
    pub fn wait_for(
        &self,
        timeout: Duration,
        mut want: impl FnMut(&SafetyEvent) -> bool,
    ) -> Result<Option<SafetyEvent>> {
        let deadline = std::time::Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            if let Some(e) = self.next(left)? {
                if want(&e) {
                    return Ok(Some(e));
                }
            }
        }
    }
}
