//! A controller run's telemetry, published for viewers (`wbc view`) and monitors
//! (`yarp read ... /wbc/telemetry:o`): each control step, one `yarp::sig::Vector` of the
//! [`FIELDS`], float64, stamped with the step's count and robot time. The default port is
//! [`DEFAULT_PORT`]. Writing encodes into a buffer kept from one step to the next: no
//! allocation per step.

use std::sync::Mutex;
use std::time::{Duration, Instant};

use yarp_lite::{Carrier, InputPolicy, Network, Port, Stamp};

use crate::error::{DeviceError, Result};
use crate::nwc::{comm, subscribe};
use crate::proto::controlboard::{decode_state_vector, encode_state_vector};

/// The port our runs publish on by default.
pub const DEFAULT_PORT: &str = "/wbc/telemetry:o";

/// What each message carries, in order: the CoM's reference and the CoM (world, m), the
/// momentum error `‖H − H_r‖` and the joint-error norm `‖q − q_r‖` (rad).
pub const FIELDS: [&str; 8] =
    ["com_ref_x", "com_ref_y", "com_ref_z", "com_x", "com_y", "com_z", "momentum_error", "joint_error"];

/// One step's telemetry.
pub type Telemetry = [f64; FIELDS.len()];

/// The writer of a run's telemetry.
pub struct TelemetryWriter {
    port: Port,
    buf: Mutex<(Vec<u8>, i32)>,
}

impl TelemetryWriter {
    /// Opens the output port `name` (e.g. [`DEFAULT_PORT`]).
    pub fn open(net: &Network, name: &str) -> Result<TelemetryWriter> {
        let port = Port::builder(name).network(net).open_blocking().map_err(comm(name))?;
        Ok(TelemetryWriter { port, buf: Mutex::new((Vec::with_capacity(128), 0)) })
    }

    /// The port's name.
    pub fn name(&self) -> &str {
        self.port.name()
    }

    /// Publishes one step's values at robot time `time`.
    pub fn write(&self, time: f64, values: &Telemetry) -> Result<()> {
        let mut b = self.buf.lock().unwrap_or_else(|p| p.into_inner());
        let (buf, count) = &mut *b;
        encode_state_vector(values, buf);
        *count = count.wrapping_add(1);
        self.port.write_stamped(buf, Stamp::new(*count, time)).map_err(comm(self.port.name()))
    }
}

/// The newest message and the decoder's buffer.
struct Latest {
    value: Option<(Telemetry, Stamp, Instant)>,
    scratch: Vec<f64>,
}

/// A subscription to a run's telemetry, the newest message kept.
pub struct TelemetryReader {
    port: Port,
    last: Mutex<Latest>,
}

impl TelemetryReader {
    /// Subscribes `local` to `remote`; fails if nothing publishes it.
    pub fn connect(net: &Network, remote: &str, local: &str) -> Result<TelemetryReader> {
        let port = Port::builder(local).network(net).input(InputPolicy::Latest).open_blocking().map_err(comm(local))?;
        subscribe(net, remote, port.name(), Carrier::Tcp)?;
        Ok(TelemetryReader {
            port,
            last: Mutex::new(Latest { value: None, scratch: Vec::with_capacity(FIELDS.len()) }),
        })
    }

    /// The newest values, their stamp and how long ago they arrived (`None`: none yet). A
    /// message that is not [`FIELDS`]'s count of numbers is an error.
    pub fn latest(&self) -> Result<Option<(Telemetry, Stamp, Duration)>> {
        let mut g = self.last.lock().unwrap_or_else(|p| p.into_inner());
        let Latest { value: last, scratch } = &mut *g;
        while let Some(m) = self.port.try_read() {
            decode_state_vector(m.data(), scratch)
                .map_err(|e| DeviceError::Communication(format!("telemetry: {e}")))?;
            let v: Telemetry = scratch.as_slice().try_into().map_err(|_| {
                DeviceError::Communication(format!(
                    "telemetry has {} values, this message {}",
                    FIELDS.len(),
                    scratch.len()
                ))
            })?;
            *last = Some((v, m.stamp(), m.arrived));
        }
        Ok(last.map(|(v, s, at)| (v, s, at.elapsed())))
    }
}
