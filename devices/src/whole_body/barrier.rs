//! The standard barrier's read side: waiting until every remote board and sensor server has
//! published the tick stepped to, by stamp count or by stamp time.

use std::time::Duration;

use wbi::interface::WbiError;

use super::{dev_err, WholeBody};
use crate::nwc::{RemoteControlBoard, RemoteSensors};

impl WholeBody {
    /// The newest stamp times of every remote board and sensor server (`None` if one has
    /// no state yet).
    pub(super) fn remote_stamps(&mut self) -> Option<Vec<f64>> {
        let mut out = Vec::new();
        for b in self.boards.iter_mut().chain(self.sensors.iter_mut()) {
            let any = b.as_any_mut();
            if let Some(r) = any.downcast_mut::<RemoteControlBoard>() {
                out.push(r.wait_for_time(f64::NEG_INFINITY, self.timeout).ok()?.time);
            } else if let Some(r) = any.downcast_mut::<RemoteSensors>() {
                out.push(r.wait_for_time(f64::NEG_INFINITY, self.timeout).ok()?.time);
            }
        }
        Some(out)
    }

    /// Waits until every remote board has published a stamp count of at least `count` (the
    /// lockstep barrier's read side); local boards are always current.
    pub fn wait_for_tick(&mut self, count: i32, timeout: Duration) -> Result<(), WbiError> {
        for b in self.boards.iter_mut().chain(self.sensors.iter_mut()) {
            let any = b.as_any_mut();
            if let Some(r) = any.downcast_mut::<RemoteControlBoard>() {
                r.wait_for_stamp(count, timeout).map_err(dev_err)?;
            } else if let Some(r) = any.downcast_mut::<RemoteSensors>() {
                r.wait_for_stamp(count, timeout).map_err(dev_err)?;
            }
        }
        Ok(())
    }

    /// Waits until every remote board and sensor server has published a state stamped at
    /// `time` or later (within half a step, for the time's rounding).
    pub fn wait_for_time(&mut self, time: f64, timeout: Duration) -> Result<(), WbiError> {
        let slack = 0.5 * self.step_size.unwrap_or(0.0);
        for b in self.boards.iter_mut().chain(self.sensors.iter_mut()) {
            let any = b.as_any_mut();
            if let Some(r) = any.downcast_mut::<RemoteControlBoard>() {
                r.wait_for_time(time - slack, timeout).map_err(dev_err)?;
            } else if let Some(r) = any.downcast_mut::<RemoteSensors>() {
                r.wait_for_time(time - slack, timeout).map_err(dev_err)?;
            }
        }
        Ok(())
    }
}
