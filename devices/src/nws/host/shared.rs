//! The state a host's threads share (the device and its parts under one lock, the clock's
//! control, the encoded outputs), and the small helpers every thread uses.

use std::sync::atomic::AtomicBool;
use std::sync::{Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use yarp_lite::{Bottle, InputPolicy, Network, Port, RpcServer, Stamp, Value};

use crate::device::Device;
use crate::interfaces::*;
use crate::proto::controlboard::{JointData, StreamCommand};
use crate::proto::sensors::SensorData;
use crate::realtime::RealtimeSetup;

use crate::nws::part::Part;
use crate::nws::safety::{PartSafety, SafetyConfig, Via};

use super::config::*;

pub(super) struct PartRt {
    pub(super) part: Part,
    pub(super) safety: PartSafety,
    pub(super) jd: JointData,
    pub(super) positions: Vec<f64>,
    pub(super) cmd: StreamCommand,
    /// Scratch for whole-device reads.
    pub(super) all: Vec<f64>,
    pub(super) modes: Vec<BoardMode>,
}

pub(super) struct SensorRt {
    pub(super) spec: SensorServerSpec,
    pub(super) ft: Vec<usize>,
    pub(super) imu: Vec<usize>,
    pub(super) data: SensorData,
    /// `base_state`: the last values read.
    pub(super) base: [f64; 18],
}

pub(super) struct Slot {
    pub(super) dev: Box<dyn Device>,
    pub(super) parts: Vec<PartRt>,
    pub(super) sensors: Vec<SensorRt>,
    /// Device axes in the safe mode since a watchdog trip (until a client sets their mode
    /// through any part that serves them).
    pub(super) tripped: Vec<bool>,
    /// Per part, the parts that share a device axis with it (itself included): their leases
    /// exclude each other.
    pub(super) overlaps: Vec<Vec<usize>>,
    /// Scratch for the damping safe mode's velocities.
    pub(super) qd: Vec<f64>,
    /// Per device axis, the robot time of its last velocity reference (NaN: none pending
    /// expiry).
    pub(super) velocity_since: Vec<f64>,
    /// Per device axis, whether it reported a hardware fault at the last reading.
    pub(super) faulted: Vec<bool>,
    /// Fault events read with the state, for the status port.
    pub(super) fault_events: Vec<crate::proto::safety::SafetyEvent>,
}

impl Slot {
    /// Notes that `client` sent references to part `i`'s `axes` at `now` (`via` a stream or
    /// RPC, or the exchange): feeds its watchdog there, and takes those device axes off other
    /// clients' watches, through every part that serves them.
    pub(super) fn arm(
        &mut self,
        cfg: &SafetyConfig,
        i: usize,
        client: &str,
        axes: impl IntoIterator<Item = usize> + Clone,
        now: f64,
        via: Via,
    ) {
        self.parts[i].safety.arm(cfg, client, axes.clone(), now, via);
        for j in axes {
            let Some(&a) = self.parts[i].part.axes.get(j) else { continue };
            for &k in &self.overlaps[i] {
                let rt = &mut self.parts[k];
                if let Some(jk) = rt.part.axes.iter().position(|&x| x == a) {
                    rt.safety.hand_over(client, jk);
                }
            }
        }
    }

    /// Notes velocity references to part `i`'s `joints` at `now`, for their expiry.
    pub(super) fn velocity_referenced(&mut self, i: usize, joints: &[usize], now: f64) {
        for &j in joints {
            if let Some(&a) = self.parts[i].part.axes.get(j) {
                self.velocity_since[a] = now;
            }
        }
    }

    /// Whether `client` may command part `i` now: no other client holds a fresh lease on it
    /// or on a part sharing its axes. Takes (or renews) the lease on `i`.
    pub(super) fn lease_check(&mut self, cfg: &SafetyConfig, i: usize, client: &str, now: f64) -> Result<(), String> {
        if !cfg.lease {
            return Ok(());
        }
        for &k in &self.overlaps[i] {
            if let Some(holder) = self.parts[k].safety.leased_by_other(cfg, client, now) {
                let via = if k == i {
                    String::new()
                } else {
                    format!(" through {}, which shares its axes", self.parts[k].part.name)
                };
                return Err(format!(
                    "the part is leased by {holder}{via} (a lease lapses {:.3} s after its holder's last reference)",
                    cfg.lease_timeout
                ));
            }
        }
        self.parts[i].safety.take_lease(client, now);
        Ok(())
    }
}

#[derive(Default)]
pub(super) struct Ctl {
    pub(super) running: bool,
    pub(super) pending: u64,
    /// Pauses and resets so far: a `stepSimulationAndWait` running inline ends at the next
    /// tick when this changes.
    pub(super) cancels: u64,
    /// Ticks requested in all, and done in all.
    pub(super) requested: u64,
    pub(super) done: u64,
    pub(super) time_origin: f64,
    pub(super) stamp: Stamp,
    pub(super) time: f64,
    pub(super) late: u64,
    pub(super) late_stalls: u64,
    pub(super) lateness: [u64; 8],
    pub(super) overhead_sum: Duration,
    pub(super) overhead_max: Duration,
    pub(super) overhead_n: u64,
    pub(super) realtime: RealtimeSetup,
}

pub(super) struct Shared {
    pub(super) slot: Mutex<Slot>,
    /// The encoded state and the ports it goes to: whoever ticks (the clock thread, or the
    /// clock's RPC thread for `stepSimulationAndWait`) holds it for the tick and its writes.
    pub(super) out: Mutex<Option<Outputs>>,
    pub(super) ctl: Mutex<Ctl>,
    pub(super) wake: Condvar,
    pub(super) ticked: Condvar,
    pub(super) stop: AtomicBool,
    pub(super) cfg: HostConfig,
    pub(super) step_size: f64,
    /// Whether the device is a simulation: its stamps carry simulated time (as gazebo's);
    /// a hardware device's carry the epoch (as YARP's on a real robot).
    pub(super) simulated: bool,
    pub(super) start: Instant,
    pub(super) status: Option<Port>,
    /// Safety events waiting to be written to `status`.
    pub(super) events: Mutex<Vec<Bottle>>,
    /// Requests waiting for `out` (a long `stepSimulationAndWait` lets them in between its
    /// chunks).
    pub(super) out_waiters: std::sync::atomic::AtomicUsize,
}

/// Takes `out` as a request does, counted among its waiters.
pub(super) fn lock_out(shared: &Shared) -> std::sync::MutexGuard<'_, Option<Outputs>> {
    use std::sync::atomic::Ordering::SeqCst;
    shared.out_waiters.fetch_add(1, SeqCst);
    let g = lock(&shared.out);
    shared.out_waiters.fetch_sub(1, SeqCst);
    g
}

/// The clock thread's ports and the encoded state it writes (the last one is written again
/// while paused).
pub(super) struct Outputs {
    pub(super) parts: Vec<PartOut>,
    pub(super) sensors: Vec<SensorOut>,
    pub(super) clock: Option<Port>,
    /// When the monitor twins were last written.
    pub(super) monitor_at: std::cell::Cell<Option<Instant>>,
}

pub(super) struct SensorOut {
    pub(super) port: Port,
    /// Its monitor twin (`proto::status::monitor_port`).
    pub(super) monitor: Option<Port>,
    pub(super) buf: Vec<u8>,
}

pub(super) struct PartOut {
    pub(super) state_ext: Port,
    /// `stateExt:o`'s monitor twin.
    pub(super) monitor: Port,
    pub(super) state: Port,
    pub(super) command: Port,
    pub(super) ext_buf: Vec<u8>,
    pub(super) state_buf: Vec<u8>,
}

pub(super) fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// The robot's clock: the simulation's time, or wall time since start for hardware.
pub(super) fn now(shared: &Shared, slot: &mut Slot) -> f64 {
    match slot.dev.simulation() {
        Some(s) => s.time(),
        None => shared.start.elapsed().as_secs_f64(),
    }
}

/// Seconds since the Unix epoch: the time YARP stamps carry on a real-time clock.
pub(super) fn epoch() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}

/// The time a stamp made now carries: the simulation's time of the last tick (after
/// `resetTime`), or the epoch for hardware.
pub(super) fn stamp_time(shared: &Shared) -> f64 {
    if shared.simulated {
        lock(&shared.ctl).time
    } else {
        epoch()
    }
}

/// Queues a safety event; it is written after the tick, with no device lock held.
pub(super) fn report(shared: &Shared, event: Bottle) {
    if shared.status.is_some() {
        let mut q = lock(&shared.events);
        // A bound, should a flood of refusals outrun the writes.
        if q.len() < 256 {
            q.push(event);
        }
    }
}

/// The largest message a control port (a part's RPC and commands, the sensors', the
/// wrench's, the status port's) accepts: its largest message, a PID list or a command for a
/// whole body, is a few kilobytes; a bigger one is refused at the wire, whoever sends it.
pub(super) const CONTROL_MESSAGE_LIMIT: usize = 64 << 10;

/// The largest `/clock/rpc` message: a `stepWithCommands` carries every part's command and
/// the names of every state it wants back.
pub(super) const CLOCK_MESSAGE_LIMIT: usize = 1 << 20;

pub(super) fn open(net: &Network, name: &str, input: Option<InputPolicy>) -> Result<Port, HostError> {
    let mut b = Port::builder(name).network(net).max_message(CONTROL_MESSAGE_LIMIT);
    if let Some(p) = input {
        b = b.input(p);
    }
    b.open_blocking().map_err(|source| HostError::Port { name: name.into(), source })
}

pub(super) fn rpc_server(net: &Network, name: &str) -> Result<RpcServer, HostError> {
    Port::builder(name)
        .network(net)
        .max_message(CONTROL_MESSAGE_LIMIT)
        .rpc_server_blocking()
        .map_err(|source| HostError::Port { name: name.into(), source })
}

/// Starts a named thread, or says the system would not.
pub(super) fn spawn(name: &str, f: impl FnOnce() + Send + 'static) -> Result<JoinHandle<()>, HostError> {
    std::thread::Builder::new()
        .name(name.into())
        .spawn(f)
        .map_err(|e| HostError::Config(format!("cannot start the {name} thread: {e}")))
}

/// The `[fail] "<why>"` reply.
pub(super) fn fail(why: String) -> Bottle {
    Bottle::from_values(vec![Value::Vocab(crate::proto::vocab::FAIL), Value::String(why)])
}
