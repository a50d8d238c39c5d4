//! [`RemoteBaseState`]: a simulation's true floating-base state, streamed as
//! gazebo-yarp-plugins' `gazebo_basestate` behind an `analogServer` streams it (ours and
//! gazebo's: `/<robot>/floating_base/state:o`, a vector of 18 values, see
//! [`crate::interfaces::BaseState`]). Read-only: a subscription, the newest message kept;
//! when none has come for [`RESUBSCRIBE_AFTER`] (a robot restarted has new ports), it
//! subscribes again, at most that often.

use std::sync::Mutex;
use std::time::{Duration, Instant};

use yarp_lite::{Carrier, InputPolicy, Network, Port, Stamp};

use crate::error::{DeviceError, Result};
use crate::interfaces::BaseState;

use super::comm;

/// Silence after which a subscription is made again.
pub const RESUBSCRIBE_AFTER: Duration = Duration::from_millis(500);

/// A subscription to a base-state port.
pub struct RemoteBaseState {
    port: Port,
    net: Network,
    remote: String,
    last_try: Mutex<Instant>,
    detached: bool,
    carrier: Carrier,
    last: Mutex<Option<(BaseState, Stamp, Instant)>>,
    scratch: Mutex<Vec<f64>>,
}

impl RemoteBaseState {
    /// Subscribes `local` to `remote` (e.g. `/icubSim/floating_base/state:o`); fails if the
    /// robot does not publish it.
    pub fn connect(net: &Network, remote: &str, local: &str) -> Result<RemoteBaseState> {
        Self::connect_with(net, remote, local, Carrier::Tcp)
    }

    /// [`RemoteBaseState::connect`] with the stream sent over `carrier` (`fast_tcp`: no acks).
    pub fn connect_with(net: &Network, remote: &str, local: &str, carrier: Carrier) -> Result<RemoteBaseState> {
        let port = Port::builder(local).network(net).input(InputPolicy::Latest).open_blocking().map_err(comm(local))?;
        super::subscribe(net, remote, port.name(), carrier)?;
        Ok(RemoteBaseState {
            port,
            net: net.clone(),
            remote: remote.to_string(),
            last_try: Mutex::new(Instant::now()),
            detached: false,
            carrier,
            last: Mutex::new(None),
            scratch: Mutex::new(Vec::with_capacity(18)),
        })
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
        let silent = last.is_none_or(|(_, _, at)| at.elapsed() > RESUBSCRIBE_AFTER);
        let mut tried = self.last_try.lock().unwrap_or_else(|p| p.into_inner());
        if silent && !self.detached && tried.elapsed() > RESUBSCRIBE_AFTER {
            *tried = Instant::now();
            // Best effort: a robot still away is tried again later.
            let _ = super::subscribe(&self.net, &self.remote, self.port.name(), self.carrier);
        }
        Ok(last.map(|(b, s, at)| (b, s, at.elapsed())))
    }

    /// Stops the stream (a reader with nobody to show it to): the robot's port is
    /// disconnected from ours, and not asked again until [`RemoteBaseState::attach`].
    pub fn detach(&mut self) -> Result<()> {
        if self.detached {
            return Ok(());
        }
        self.detached = true;
        let (net, from, to) = (self.net.clone(), self.remote.clone(), self.port.name().to_string());
        yarp_lite::runtime::block_on(async move { yarp_lite::port::disconnect(&net, &from, &to).await })
            .map_err(|e| DeviceError::Communication(e.to_string()))?
            .map_err(comm("disconnect the base state"))?;
        Ok(())
    }

    /// Subscribes again after [`RemoteBaseState::detach`].
    pub fn attach(&mut self) -> Result<()> {
        if !self.detached {
            return Ok(());
        }
        self.detached = false;
        super::subscribe(&self.net, &self.remote, self.port.name(), self.carrier)
    }
}
