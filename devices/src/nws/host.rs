//! The host: one device on its clock thread, its parts served as YARP control boards, and,
//! for a simulation, the network clock.
//!
//! The clock thread owns the timing. Each tick, in this order and under one short lock of
//! the device:
//! 1. every part's `command:i` queue is drained and applied (through the safety layer);
//! 2. expired watchdogs put their clients' joints in the safe mode;
//! 3. the simulation steps (a hardware device is only read);
//! 4. every part's state is read into its `jointData`.
//!
//! Then, with the lock released, every part's `stateExt:o` and `state:o` and the `/clock`
//! port are written with **one stamp** (count = tick, time = the device's time after the
//! tick). RPC requests are answered on their own threads under the same lock, which is never
//! held across any I/O.
//!
//! # Lockstep: the barrier
//!
//! In lockstep the simulation advances only when a client asks (`stepSimulation` or
//! `stepSimulationAndWait` on `/clock/rpc`). A step applies the commands the server has
//! **received** before it starts the step: those queued at the part's `command:i` when the
//! clock thread takes the tick. A client makes this exact by flushing its command ports
//! before it asks for the step ([`yarp_lite::Port::flush_blocking`]: on the default acked
//! `tcp` carrier the server acks a message once it is queued), which
//! [`crate::nwc::RemoteControlBoard::flush`] does. The reply to `stepSimulationAndWait(n)`
//! is sent after the n-th tick's state has been written, and that state carries the stamp
//! count of that tick, so a client that waits for that count (never an older one) reads the
//! state of the tick it asked for. With both, two runs of the same client give the same bits.
//! Over `udp` (no acks) the barrier holds only as far as the network delivers in order.
//!
//! While paused, every part's last state is written again every `republish`
//! with its stamp unchanged (default every 5 ms, half the real sensor client's 10 ms
//! timeout), so that real clients' timeouts do not fire.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde::Deserialize;
use yarp_lite::{Bottle, InputPolicy, Message, Network, Port, PortError, RpcServer, Stamp, Value};

use crate::device::Device;
use crate::error::DeviceError;
use crate::interfaces::*;
use crate::proto::clock::{self as clockproto, ClockRequest};
use crate::proto::controlboard::{field, CommandKind, JointData, StreamCommand};
use crate::proto::lockstep;
use crate::proto::safety::SafetyEvent;
use crate::proto::sensors::{self as sensorproto, Category, Measurement, Metadata, SensorData, CATEGORIES};
use crate::realtime::{RealtimeOptions, RealtimeScope, RealtimeSetup};
use wbi::time::{sleep_until, thread_cpu_time};

use super::part::{Part, PartSpec};
use super::rpc::{self, RpcStamps};
use super::safety::{client_of, PartSafety, SafeMode, SafetyConfig, SafetyCounters};

/// How the host's time advances.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ClockMode {
    /// A simulation advances only when a client steps it (`/clock/rpc`); deterministic.
    #[default]
    Lockstep,
    /// Ticks at the device's step against the wall clock (a simulation runs in real time;
    /// a hardware device is read and published each period).
    Realtime,
}

/// What a host serves.
#[derive(Clone, Debug, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct HostConfig {
    /// Port prefix: parts are served as `/<robot>/<part>/...` (`icubSim` for the simulator).
    pub robot: String,
    /// The parts.
    pub parts: Vec<PartSpec>,
    /// Lockstep or real time.
    #[serde(default)]
    pub clock: ClockMode,
    /// The clock ports' name (`/clock`, as gazebo-yarp-plugins); only for simulations.
    #[serde(default = "default_clock_port")]
    pub clock_port: String,
    /// The period of a hardware device's publication, and of a real-time simulation's ticks
    /// when it has none of its own (s).
    #[serde(default = "default_period")]
    pub period: f64,
    /// While paused, how often the last state is written again (s).
    #[serde(default = "default_republish")]
    pub republish: f64,
    /// The safety layer.
    #[serde(default)]
    pub safety: SafetyConfig,
    /// Sensor servers.
    #[serde(default)]
    pub sensors: Vec<SensorServerSpec>,
    /// With `clock = "realtime"`, the OS measures the clock thread takes for its ticks
    /// (memory lock, `SCHED_FIFO`, CPU pin, idle polling) and the spin before each deadline;
    /// `[device.serve.realtime]` in robot-interface's file. Refused measures are logged and
    /// reported in [`HostStatus::realtime`].
    #[serde(default)]
    pub realtime: RealtimeOptions,
}

/// Which YARP sensor server a [`SensorServerSpec`] imitates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorServerKind {
    /// `multipleanalogsensorsserver`: `<name>/measures:o` and `<name>/rpc:o`.
    MultipleAnalog,
    /// `analogServer`: `<name>` streams one F/T sensor's six values (legacy iCub ports).
    Analog,
    /// `inertial` (`ServerInertial`): `<name>` streams one IMU's 12 values.
    Inertial,
}

/// One sensor server: the device's F/T sensors and IMUs it publishes, by name.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct SensorServerSpec {
    /// Which server.
    pub kind: SensorServerKind,
    /// Its name (`/icubSim/left_foot`; for `analog` and `inertial`, the port's own name).
    pub name: String,
    /// F/T sensors, by the device's names.
    #[serde(default)]
    pub ft: Vec<String>,
    /// IMUs, by the device's names.
    #[serde(default)]
    pub imu: Vec<String>,
}

fn default_clock_port() -> String {
    "/clock".into()
}
fn default_period() -> f64 {
    0.001
}
fn default_republish() -> f64 {
    // Half the real multipleanalogsensorsclient's 10 ms timeout.
    0.005
}

/// Why a host did not start.
#[derive(Debug, thiserror::Error)]
pub enum HostError {
    /// A bad configuration.
    #[error("configuration: {0}")]
    Config(String),
    /// The device refused something.
    #[error(transparent)]
    Device(#[from] DeviceError),
    /// A port could not open.
    #[error("port {name}: {source}")]
    Port {
        /// Which port.
        name: String,
        /// Why.
        source: PortError,
    },
}

/// What the host is doing, for status and tests.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct HostStatus {
    /// Ticks done.
    pub ticks: u64,
    /// The device time (s) after the last tick.
    pub time: f64,
    /// True while a simulation runs freely (real time) rather than waiting for steps.
    pub running: bool,
    /// Per part: name and safety counters.
    pub parts: Vec<(String, SafetyCounters)>,
    /// Ticks that ended after their deadline (real time only).
    pub late_ticks: u64,
    /// Of those, the ticks that used less than a period of the clock thread's CPU time: the
    /// thread was kept off the CPU (a stall of the machine, or a wait), not slowed by its work.
    pub late_stalls: u64,
    /// Real time: per tick, the clock thread's CPU time outside the device's step (draining
    /// the commands, the safety layer, reading and encoding the state, writing it to every
    /// port): the network layer's own work in the tick's budget. Mean (µs).
    pub overhead_mean_us: f64,
    /// Its maximum (µs).
    pub overhead_max_us: f64,
    /// Streamed commands by lateness: `[k]` counts those applied k ticks after the tick they
    /// were computed from could first have taken them (0: on time), the last bin k ≥ 7. Only
    /// commands stamped with the state they were computed from (our clients stamp them; real
    /// YARP clients do not) are counted.
    pub command_lateness: [u64; 8],
    /// The real-time measures in force on the clock thread, and those the OS refused.
    pub realtime: RealtimeSetup,
}

struct PartRt {
    part: Part,
    safety: PartSafety,
    jd: JointData,
    positions: Vec<f64>,
    cmd: StreamCommand,
    /// Scratch for whole-device reads.
    all: Vec<f64>,
    modes: Vec<BoardMode>,
}

struct SensorRt {
    spec: SensorServerSpec,
    ft: Vec<usize>,
    imu: Vec<usize>,
    data: SensorData,
}

struct Slot {
    dev: Box<dyn Device>,
    parts: Vec<PartRt>,
    sensors: Vec<SensorRt>,
    /// Device axes in the safe mode since a watchdog trip (until a client sets their mode
    /// through any part that serves them).
    tripped: Vec<bool>,
    /// Per part, the parts that share a device axis with it (itself included): their leases
    /// exclude each other.
    overlaps: Vec<Vec<usize>>,
    /// Scratch for the damping safe mode's velocities.
    qd: Vec<f64>,
}

impl Slot {
    /// Notes that `client` sent references to part `i`'s `axes` at `now`: arms its watchdog
    /// there, and takes those device axes off other clients' watches, through every part
    /// that serves them.
    fn arm(&mut self, i: usize, client: &str, axes: impl IntoIterator<Item = usize> + Clone, now: f64) {
        self.parts[i].safety.arm(client, axes.clone(), now);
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

    /// Whether `client` may command part `i` now: no other client holds a fresh lease on it
    /// or on a part sharing its axes. Takes (or renews) the lease on `i`.
    fn lease_check(&mut self, cfg: &SafetyConfig, i: usize, client: &str, now: f64) -> Result<(), String> {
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
struct Ctl {
    running: bool,
    pending: u64,
    /// Ticks requested in all, and done in all.
    requested: u64,
    done: u64,
    time_origin: f64,
    stamp: Stamp,
    time: f64,
    late: u64,
    late_stalls: u64,
    lateness: [u64; 8],
    overhead_sum: Duration,
    overhead_max: Duration,
    overhead_n: u64,
    realtime: RealtimeSetup,
}

struct Shared {
    slot: Mutex<Slot>,
    /// The encoded state and the ports it goes to: whoever ticks (the clock thread, or the
    /// clock's RPC thread for `stepSimulationAndWait`) holds it for the tick and its writes.
    out: Mutex<Option<Outputs>>,
    ctl: Mutex<Ctl>,
    wake: Condvar,
    ticked: Condvar,
    stop: AtomicBool,
    cfg: HostConfig,
    step_size: f64,
    start: Instant,
    status: Option<Port>,
    /// Safety events waiting to be written to `status`.
    events: Mutex<Vec<Bottle>>,
}

struct SensorPorts {
    stream: Port,
    rpc: Option<RpcServer>,
}

struct PartPorts {
    rpc: RpcServer,
    command: Port,
    state_ext: Port,
    state: Port,
}

/// A running host. Dropping it stops the threads and closes every port.
pub struct Host {
    shared: Arc<Shared>,
    ports: Vec<PartPorts>,
    sensor_ports: Vec<SensorPorts>,
    clock: Option<Port>,
    clock_rpc: Option<RpcServer>,
    wrench: Option<RpcServer>,
    threads: Vec<JoinHandle<()>>,
}

fn open(net: &Network, name: &str, input: Option<InputPolicy>) -> Result<Port, HostError> {
    let mut b = Port::builder(name).network(net);
    if let Some(p) = input {
        b = b.input(p);
    }
    b.open_blocking().map_err(|source| HostError::Port { name: name.into(), source })
}

fn rpc_server(net: &Network, name: &str) -> Result<RpcServer, HostError> {
    Port::builder(name)
        .network(net)
        .rpc_server_blocking()
        .map_err(|source| HostError::Port { name: name.into(), source })
}

/// Starts a named thread, or says the system would not.
fn spawn(name: &str, f: impl FnOnce() + Send + 'static) -> Result<JoinHandle<()>, HostError> {
    std::thread::Builder::new()
        .name(name.into())
        .spawn(f)
        .map_err(|e| HostError::Config(format!("cannot start the {name} thread: {e}")))
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl Host {
    /// Resolves the parts against the device, opens every port, publishes the initial state
    /// (tick 0) and starts the clock thread. A simulation in lockstep then waits for steps.
    /// With `clock = "realtime"` the clock thread first takes the measures of
    /// [`HostConfig::realtime`].
    pub fn start(net: &Network, mut dev: Box<dyn Device>, cfg: HostConfig) -> Result<Host, HostError> {
        cfg.safety.validate().map_err(HostError::Config)?;
        cfg.realtime.validate().map_err(HostError::Config)?;
        for (what, x) in [("period", cfg.period), ("republish", cfg.republish)] {
            if !(x.is_finite() && x > 0.0) {
                return Err(HostError::Config(format!("{what} = {x} must be positive")));
            }
        }
        if cfg.parts.is_empty() {
            return Err(HostError::Config("no parts to serve".into()));
        }
        let prefix = format!("/{}", cfg.robot.trim_matches('/'));
        let axes = dev.axis_info().map(|i| i.axes()).ok_or(DeviceError::NotImplemented("axis info"))?;
        let mut parts = Vec::new();
        for spec in &cfg.parts {
            if parts.iter().any(|p: &PartRt| p.part.name == spec.name) {
                return Err(HostError::Config(format!("part {:?} is listed twice", spec.name)));
            }
            let part = Part::resolve(spec, &*dev)?;
            let n = part.len();
            parts.push(PartRt {
                safety: PartSafety::new(n),
                jd: JointData::with_axes(n),
                positions: vec![0.0; n],
                cmd: StreamCommand::default(),
                all: vec![0.0; axes],
                modes: vec![BoardMode::Unknown; axes],
                part,
            });
        }
        let mut sensors = Vec::new();
        let mut sensor_ports = Vec::new();
        for spec in &cfg.sensors {
            let (rt, meta) = resolve_sensors(spec, &*dev)?;
            sensor_ports.push(open_sensor_ports(net, spec, meta)?);
            sensors.push(rt);
        }
        let (simulated, step_size, time) = match dev.simulation() {
            Some(s) => (true, s.step_size(), s.time()),
            None => (false, cfg.period, 0.0),
        };
        let mut ports = Vec::new();
        for p in &parts {
            let base = format!("{prefix}/{}", p.part.name);
            ports.push(PartPorts {
                rpc: rpc_server(net, &format!("{base}/rpc:i"))?,
                // Commands are drained each tick; a client streaming faster than the tick
                // rate keeps its newest 64 (drops are counted by the port).
                command: open(net, &format!("{base}/command:i"), Some(InputPolicy::Fifo(64)))?,
                state_ext: open(net, &format!("{base}/stateExt:o"), None)?,
                state: open(net, &format!("{base}/state:o"), None)?,
            });
        }
        let status = Some(open(net, &format!("{prefix}/safety:o"), None)?);
        // gazebo-yarp-plugins' externalwrench: `link fx fy fz tx ty tz duration`.
        let wrench =
            if simulated { Some(rpc_server(net, &format!("{prefix}/applyExternalWrench/rpc:i"))?) } else { None };
        // The clock's RPC last: a client that finds it registered finds every other port.
        let (clock, clock_rpc) = if simulated {
            let stream = open(net, &cfg.clock_port, None)?;
            let name = format!("{}/rpc", cfg.clock_port);
            // A lockstep client asks for the next step a few hundred microseconds after the
            // last reply: the RPC thread keeps looking (yielding) that long instead of sleeping,
            // which saves a thread wake-up per tick (see `PortOptions::read_poll`).
            // Each client's connection has a thread of its own that reads its socket directly
            // (no runtime thread to wake per request), and `stepWithCommands` ticks there.
            let opts = yarp_lite::PortOptions {
                read_poll: Duration::from_millis(2),
                input_threads: true,
                ..Default::default()
            };
            let rpc = Port::builder(&name)
                .network(net)
                .options(opts)
                .rpc_server_blocking()
                .map_err(|source| HostError::Port { name: name.clone(), source })?;
            (Some(stream), Some(rpc))
        } else {
            (None, None)
        };
        let running = !simulated || cfg.clock == ClockMode::Realtime;
        let overlaps = parts
            .iter()
            .map(|p| (0..parts.len()).filter(|&k| parts[k].part.axes.iter().any(|a| p.part.axes.contains(a))).collect())
            .collect();
        let shared = Arc::new(Shared {
            slot: Mutex::new(Slot { dev, parts, sensors, tripped: vec![false; axes], overlaps, qd: vec![0.0; axes] }),
            out: Mutex::new(None),
            ctl: Mutex::new(Ctl { running, stamp: Stamp::new(0, time), time, ..Default::default() }),
            wake: Condvar::new(),
            ticked: Condvar::new(),
            stop: AtomicBool::new(false),
            step_size,
            start: Instant::now(),
            status,
            events: Mutex::new(Vec::new()),
            cfg,
        });
        let mut host =
            Host { shared: shared.clone(), ports, sensor_ports, clock, clock_rpc, wrench, threads: Vec::new() };
        // Tick 0: the state before any step.
        let mut outputs = host.outputs();
        {
            let mut slot = lock(&shared.slot);
            read_state(&mut slot)?;
            encode_all(&slot, &mut outputs);
        }
        write_all(&shared, &outputs, Stamp::new(0, time));
        *lock(&shared.out) = Some(outputs);
        for (i, p) in host.ports.iter().enumerate() {
            let rpc = p.rpc.port().clone();
            let sh = shared.clone();
            host.threads.push(spawn(&format!("rpc {i}"), move || serve_part_rpc(&sh, i, &rpc))?);
        }
        if let Some(c) = &host.clock_rpc {
            let rpc = c.port().clone();
            // A `stepWithCommands` of a few ticks is answered on the connection's own input
            // thread: the hand-offs to this host's RPC thread and back would cost the lockstep
            // tick two thread wake-ups. Longer ones, and every other request, go to the RPC
            // thread (a connection served by the I/O runtime, e.g. a text one, is never held
            // long).
            let sh = shared.clone();
            let scratch = Mutex::new(CombinedScratch::default());
            rpc.set_request_filter(move |req, reply| {
                if !lockstep::is_request(req) {
                    return false;
                }
                let mut s = lock(&scratch);
                match lockstep::decode_request(req, &mut s.req) {
                    Ok(()) if s.req.ticks <= INLINE_TICKS => {
                        step_with_commands(&sh, req, &mut s, reply);
                        true
                    }
                    _ => false,
                }
            });
            let sh = shared.clone();
            host.threads.push(spawn("clock rpc", move || serve_clock(&sh, &rpc))?);
        }
        if let Some(w) = &host.wrench {
            let rpc = w.port().clone();
            let sh = shared.clone();
            host.threads.push(spawn("wrench rpc", move || serve_wrench(&sh, &rpc))?);
        }
        let sh = shared.clone();
        host.threads.push(spawn("clock", move || {
            // Undone when the thread ends.
            let _scope = (sh.cfg.clock == ClockMode::Realtime).then(|| {
                let (scope, setup) = RealtimeScope::apply(&sh.cfg.realtime);
                for r in &setup.refused {
                    tracing::warn!("{}: real-time measure refused: {r}", sh.cfg.robot);
                }
                lock(&sh.ctl).realtime = setup;
                scope
            });
            clock_thread(&sh)
        })?);
        Ok(host)
    }

    fn outputs(&self) -> Outputs {
        Outputs {
            parts: self
                .ports
                .iter()
                .map(|p| PartOut {
                    state_ext: p.state_ext.clone(),
                    state: p.state.clone(),
                    command: p.command.clone(),
                    ext_buf: Vec::with_capacity(4096),
                    state_buf: Vec::with_capacity(1024),
                })
                .collect(),
            sensors: self
                .sensor_ports
                .iter()
                .map(|p| SensorOut { port: p.stream.clone(), buf: Vec::with_capacity(1024) })
                .collect(),
            clock: self.clock.clone(),
        }
    }

    /// The names of every port this host serves.
    pub fn port_names(&self) -> Vec<String> {
        let mut v = Vec::new();
        for p in &self.ports {
            for port in [p.rpc.port(), &p.command, &p.state_ext, &p.state] {
                v.push(port.name().to_string());
            }
        }
        for p in &self.sensor_ports {
            v.push(p.stream.name().to_string());
            if let Some(r) = &p.rpc {
                v.push(r.port().name().to_string());
            }
        }
        if let (Some(c), Some(r)) = (&self.clock, &self.clock_rpc) {
            v.push(c.name().to_string());
            v.push(r.port().name().to_string());
        }
        if let Some(w) = &self.wrench {
            v.push(w.port().name().to_string());
        }
        if let Some(s) = &self.shared.status {
            v.push(s.name().to_string());
        }
        v
    }

    /// What the host is doing.
    pub fn status(&self) -> HostStatus {
        let c = lock(&self.shared.ctl);
        let slot = lock(&self.shared.slot);
        HostStatus {
            ticks: c.done,
            time: c.time,
            running: c.running,
            parts: slot.parts.iter().map(|p| (p.part.name.clone(), p.safety.counters)).collect(),
            late_ticks: c.late,
            late_stalls: c.late_stalls,
            overhead_mean_us: c.overhead_sum.as_secs_f64() * 1e6 / c.overhead_n.max(1) as f64,
            overhead_max_us: c.overhead_max.as_secs_f64() * 1e6,
            command_lateness: c.lateness,
            realtime: c.realtime.clone(),
        }
    }

    /// Runs `f` on the device under the host's lock (between ticks): for tests and for
    /// calls beyond the served interfaces (e.g. ground truth of a simulation).
    pub fn with_device<R>(&self, f: impl FnOnce(&mut dyn Device) -> R) -> R {
        let mut slot = lock(&self.shared.slot);
        f(&mut *slot.dev)
    }

    /// Asks for `n` ticks and waits until they are done (what `stepSimulationAndWait` does).
    pub fn step_and_wait(&self, n: u64) {
        step_and_wait(&self.shared, n);
    }

    /// Stops the clock thread and closes every port (unregistering their names).
    pub fn stop(mut self) -> Result<(), PortError> {
        self.shutdown()
    }

    fn shutdown(&mut self) -> Result<(), PortError> {
        self.shared.stop.store(true, Ordering::SeqCst);
        self.shared.wake.notify_all();
        self.shared.ticked.notify_all();
        let mut first_err = None;
        let mut note = |r: Result<(), PortError>| {
            if let Err(e) = r {
                first_err.get_or_insert(e);
            }
        };
        for p in &self.ports {
            note(p.rpc.close_blocking());
            note(p.command.close_blocking());
            note(p.state_ext.close_blocking());
            note(p.state.close_blocking());
        }
        for p in &self.sensor_ports {
            note(p.stream.close_blocking());
            if let Some(r) = &p.rpc {
                note(r.close_blocking());
            }
        }
        if let Some(c) = &self.clock {
            note(c.close_blocking());
        }
        if let Some(c) = &self.clock_rpc {
            note(c.close_blocking());
        }
        if let Some(w) = &self.wrench {
            note(w.close_blocking());
        }
        if let Some(s) = &self.shared.status {
            note(s.close_blocking());
        }
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
        first_err.map_or(Ok(()), Err)
    }
}

impl Drop for Host {
    fn drop(&mut self) {
        if !self.threads.is_empty() {
            let _ = self.shutdown();
        }
    }
}

/// The clock thread's ports and the encoded state it writes (the last one is written again
/// while paused).
struct Outputs {
    parts: Vec<PartOut>,
    sensors: Vec<SensorOut>,
    clock: Option<Port>,
}

struct SensorOut {
    port: Port,
    buf: Vec<u8>,
}

struct PartOut {
    state_ext: Port,
    state: Port,
    command: Port,
    ext_buf: Vec<u8>,
    state_buf: Vec<u8>,
}

/// The robot's clock: the simulation's time, or wall time since start for hardware.
fn now(shared: &Shared, slot: &mut Slot) -> f64 {
    match slot.dev.simulation() {
        Some(s) => s.time(),
        None => shared.start.elapsed().as_secs_f64(),
    }
}

fn step_and_wait(shared: &Shared, n: u64) {
    let mut c = lock(&shared.ctl);
    c.pending += n;
    c.requested += n;
    let target = c.requested;
    shared.wake.notify_all();
    while c.done < target && !shared.stop.load(Ordering::SeqCst) {
        c = shared.ticked.wait(c).unwrap_or_else(|p| p.into_inner());
    }
}

fn clock_thread(shared: &Shared) {
    let period = Duration::from_secs_f64(shared.step_size);
    let republish = Duration::from_secs_f64(shared.cfg.republish);
    let mut deadline = Instant::now() + period;
    loop {
        if shared.stop.load(Ordering::SeqCst) {
            return;
        }
        // Decide: tick, or (paused) write the last state again.
        let (tick, realtime) = {
            let mut c = lock(&shared.ctl);
            loop {
                if shared.stop.load(Ordering::SeqCst) {
                    return;
                }
                if c.running {
                    break (true, true);
                }
                if c.pending > 0 {
                    c.pending -= 1;
                    break (true, false);
                }
                let (g, t) = shared.wake.wait_timeout(c, republish).unwrap_or_else(|p| p.into_inner());
                c = g;
                if t.timed_out() && c.pending == 0 && !c.running {
                    break (false, false);
                }
            }
        };
        let mut guard = lock(&shared.out);
        let Some(out) = guard.as_mut() else { return };
        if !tick {
            let stamp = lock(&shared.ctl).stamp;
            write_all(shared, out, stamp);
            continue;
        }
        let cpu0 = if realtime { thread_cpu_time() } else { None };
        if tick_and_publish(shared, out, None, realtime).is_err() {
            continue;
        }
        drop(guard);
        if realtime {
            let now = Instant::now();
            if now > deadline {
                let mut c = lock(&shared.ctl);
                c.late += 1;
                // Late, yet the tick used less than a period of this thread's CPU: it was kept
                // off the CPU (the machine's stall, or a lock), not slowed by its own work.
                if let (Some(a), Some(b)) = (cpu0, thread_cpu_time()) {
                    if b.saturating_sub(a) < period {
                        c.late_stalls += 1;
                    }
                }
                drop(c);
                // No burst to catch up: the next tick is one period from now.
                deadline = now + period;
            } else {
                sleep_until(deadline, shared.cfg.realtime.spin());
                deadline += period;
            }
        } else {
            deadline = Instant::now() + period;
        }
    }
}

fn reset_simulation(shared: &Shared, out: &mut Outputs) {
    let r = {
        let mut slot = lock(&shared.slot);
        let r = match slot.dev.simulation() {
            Some(s) => s.reset(),
            None => Ok(()),
        };
        for p in &mut slot.parts {
            p.safety = PartSafety::new(p.part.len());
        }
        slot.tripped.fill(false);
        let r = r.and_then(|_| read_state(&mut slot));
        encode_all(&slot, out);
        r
    };
    if let Err(e) = r {
        tracing::error!("resetSimulation: {e}");
    }
    let stamp = {
        let mut c = lock(&shared.ctl);
        c.time_origin = 0.0;
        c.stamp = c.stamp.next(0.0);
        c.time = 0.0;
        c.stamp
    };
    write_all(shared, out, stamp);
}

/// One tick, its publication with the next stamp, and the count of ticks done.
/// With `measure` (real time), the clock thread's CPU time outside the device's step is
/// added to the host's overhead figures.
fn tick_and_publish(
    shared: &Shared,
    out: &mut Outputs,
    extra: Option<Extra<'_>>,
    measure: bool,
) -> Result<(), DeviceError> {
    let cpu0 = if measure { thread_cpu_time() } else { None };
    let (time, lateness, step_cpu) = match do_tick(shared, out, extra, measure) {
        Ok(t) => t,
        Err(e) => {
            tracing::error!("tick failed: {e}; the simulation is paused");
            let mut c = lock(&shared.ctl);
            c.running = false;
            c.pending = 0;
            c.done = c.requested;
            shared.ticked.notify_all();
            return Err(e);
        }
    };
    let stamp = {
        let mut c = lock(&shared.ctl);
        let t = time - c.time_origin;
        c.stamp = c.stamp.next(t);
        c.time = t;
        for (a, b) in c.lateness.iter_mut().zip(lateness) {
            *a += b;
        }
        c.stamp
    };
    write_all(shared, out, stamp);
    let overhead = match (cpu0, thread_cpu_time(), step_cpu) {
        (Some(a), Some(b), Some(step)) => Some(b.saturating_sub(a).saturating_sub(step)),
        _ => None,
    };
    {
        let mut c = lock(&shared.ctl);
        c.done += 1;
        if c.running {
            c.requested = c.requested.max(c.done);
        }
        if let Some(o) = overhead {
            c.overhead_sum += o;
            c.overhead_max = c.overhead_max.max(o);
            c.overhead_n += 1;
        }
    }
    shared.ticked.notify_all();
    Ok(())
}

/// Commands carried by a `stepWithCommands` request, for its first tick.
#[derive(Clone, Copy)]
struct Extra<'a> {
    bytes: &'a [u8],
    req: &'a lockstep::Request,
    /// The part of each command.
    parts: &'a [usize],
}

impl Extra<'_> {
    fn apply(&self, shared: &Shared, slot: &mut Slot, now: f64, mut lateness: impl FnMut(Stamp)) {
        for (c, &i) in self.req.commands.iter().zip(self.parts) {
            lateness(Stamp::new(c.basis, 0.0));
            let client = client_of(lockstep::text(self.bytes, &c.sender));
            apply_stream(shared, slot, i, &self.bytes[c.data.clone()], client, now);
        }
    }
}

/// One tick under the device lock; returns the device time after it. `extra`'s commands are
/// applied after those queued on the parts' `command:i` (they were sent after them).
/// With `measure`, also the CPU time of the device's step.
fn do_tick(
    shared: &Shared,
    out: &mut Outputs,
    extra: Option<Extra<'_>>,
    measure: bool,
) -> Result<(f64, [u64; 8], Option<Duration>), DeviceError> {
    // The newest state the clients could have computed from (read before the device lock:
    // `status()` takes the two in the other order).
    let published = lock(&shared.ctl).stamp.count;
    let mut lateness = [0u64; 8];
    let mut slot = lock(&shared.slot);
    let t0 = now(shared, &mut slot);
    let slot = &mut *slot;
    let mut count = |s: Stamp| {
        if s.is_valid() {
            // Computed from tick c, it could first be applied at tick c + 1; this tick is
            // published + 1.
            let late = published.wrapping_sub(s.count).clamp(0, 7) as usize;
            lateness[late] += 1;
        }
    };
    for (i, o) in out.parts.iter().enumerate() {
        while let Some(m) = o.command.try_read() {
            count(m.stamp());
            apply_stream(shared, slot, i, m.data(), client_of(&m.from), t0);
        }
    }
    if let Some(x) = extra {
        x.apply(shared, slot, t0, count);
    }
    watchdogs(shared, slot, t0)?;
    damping(shared, slot)?;
    let s0 = if measure { thread_cpu_time() } else { None };
    if let Some(s) = slot.dev.simulation() {
        s.step()?;
    }
    let step_cpu = s0.zip(thread_cpu_time()).map(|(a, b)| b.saturating_sub(a));
    read_state(slot)?;
    encode_all(slot, out);
    Ok((now(shared, slot), lateness, step_cpu))
}

/// Queues a safety event; it is written after the tick, with no device lock held.
fn report(shared: &Shared, event: Bottle) {
    if shared.status.is_some() {
        let mut q = lock(&shared.events);
        // A bound, should a flood of refusals outrun the writes.
        if q.len() < 256 {
            q.push(event);
        }
    }
}

/// Applies one streamed command (its encoded Bottle `data`, from `client`) to part `i`,
/// through the safety layer.
fn apply_stream(shared: &Shared, slot: &mut Slot, i: usize, data: &[u8], client: &str, now: f64) {
    let cfg = &shared.cfg.safety;
    let rt = &mut slot.parts[i];
    let refuse = |rt: &mut PartRt, why: String| {
        rt.safety.counters.refused += 1;
        // Logged at the first refusal and then every 1000th, so a bad stream cannot flood the log.
        if rt.safety.counters.refused % 1000 == 1 {
            tracing::warn!(part = %rt.part.name, %client, "command refused: {why} ({} so far)", rt.safety.counters.refused);
            let event = SafetyEvent::Refused { part: rt.part.name.clone(), client: client.to_string(), reason: why };
            report(shared, event.to_bottle());
        }
    };
    if let Err(e) = rt.cmd.decode_from(data) {
        return refuse(rt, e.to_string());
    }
    if let Err(why) = slot.lease_check(cfg, i, client, now) {
        return refuse(&mut slot.parts[i], why);
    }
    let rt = &mut slot.parts[i];
    let n = rt.part.len();
    let cmd = &rt.cmd;
    if cmd.all && cmd.values.len() != n {
        let why = format!("{} values for a part of {n} axes", cmd.values.len());
        return refuse(rt, why);
    }
    if let Some(j) = cmd.joints.iter().find(|&&j| j >= n) {
        let why = format!("joint {j} is out of range (the part has {n})");
        return refuse(rt, why);
    }
    if cmd.values.iter().any(|x| !x.is_finite()) {
        return refuse(rt, "a value is not finite".into());
    }
    let kind = cmd.kind.expect("decoded");
    if rt.cmd.all {
        // The all-joint form names every axis (no allocation: the list keeps its capacity).
        rt.cmd.joints.clear();
        rt.cmd.joints.extend(0..n);
    }
    let cmd = std::mem::take(&mut rt.cmd);
    let r = apply_values(&mut *slot.dev, &slot.parts[i].part, kind, &cmd.joints, &cmd.values);
    match r {
        Ok(clamped) => {
            let rt = &mut slot.parts[i];
            rt.safety.counters.commands += 1;
            rt.safety.counters.clamped += clamped;
            slot.arm(i, client, cmd.joints.iter().copied(), now);
        }
        Err(e) => refuse(&mut slot.parts[i], e.to_string()),
    }
    slot.parts[i].cmd = cmd;
}

/// Applies wire-unit values to part axes, clamped to the device's limits; returns how many
/// were clamped.
fn apply_values(
    dev: &mut dyn Device,
    part: &Part,
    kind: CommandKind,
    joints: &[usize],
    values: &[f64],
) -> Result<u64, DeviceError> {
    let mut clamped = 0;
    let mut clamp = |x: f64, (lo, hi): (f64, f64)| {
        let y = x.clamp(lo, hi);
        if y != x {
            clamped += 1;
        }
        y
    };
    for (&j, &x) in joints.iter().zip(values) {
        let a = part.axes[j];
        match kind {
            CommandKind::Torque => {
                let tc = dev.torque_control().ok_or(DeviceError::NotImplemented("torque control"))?;
                let range = tc.torque_range(a)?;
                tc.set_ref_torque(a, clamp(x, range))?;
            }
            CommandKind::Velocity => {
                let m = match dev.control_limits() {
                    Some(l) => l.velocity_limit(a)?,
                    None => f64::INFINITY,
                };
                let v = clamp(x / part.scale[j], (-m, m));
                dev.velocity_control().ok_or(DeviceError::NotImplemented("velocity control"))?.velocity_move(a, v)?;
            }
            CommandKind::PositionDirect | CommandKind::PositionMove => {
                let lim = match dev.control_limits() {
                    Some(l) => l.limits(a)?,
                    None => (f64::NEG_INFINITY, f64::INFINITY),
                };
                let q = clamp(x / part.scale[j], lim);
                if kind == CommandKind::PositionDirect {
                    dev.position_direct().ok_or(DeviceError::NotImplemented("position direct"))?.set_position(a, q)?;
                } else {
                    dev.position_control()
                        .ok_or(DeviceError::NotImplemented("position control"))?
                        .position_move(a, q)?;
                }
            }
        }
    }
    Ok(clamped)
}

fn streaming(m: ControlMode) -> bool {
    matches!(m, ControlMode::Torque | ControlMode::Velocity | ControlMode::PositionDirect)
}

/// Puts the joints of clients whose watchdog expired in the safe mode.
fn watchdogs(shared: &Shared, slot: &mut Slot, now: f64) -> Result<(), DeviceError> {
    let cfg = &shared.cfg.safety;
    for i in 0..slot.parts.len() {
        let expired = slot.parts[i].safety.expired(cfg, now);
        for (client, axes, last) in expired {
            let mut safe = Vec::new();
            for j in axes {
                let a = slot.parts[i].part.axes[j];
                let cm = slot.dev.control_modes().ok_or(DeviceError::NotImplemented("control modes"))?;
                if !cm.control_mode(a).is_ok_and(streaming) {
                    continue;
                }
                go_safe(&mut *slot.dev, cfg.safe_mode, a)?;
                slot.tripped[a] = true;
                safe.push(j);
            }
            let rt = &mut slot.parts[i];
            if rt.safety.lease.as_ref().is_some_and(|(h, _)| *h == client) {
                rt.safety.lease = None;
            }
            if safe.is_empty() {
                continue;
            }
            rt.safety.counters.trips += 1;
            tracing::warn!(
                part = %rt.part.name, %client, t = now,
                "watchdog: no reference for over {} s; axes {safe:?} to {:?}", cfg.watchdog_timeout, cfg.safe_mode
            );
            let event = SafetyEvent::Watchdog {
                part: rt.part.name.clone(),
                client: client.clone(),
                time: now,
                axes: safe,
                last,
            };
            report(shared, event.to_bottle());
        }
    }
    Ok(())
}

fn go_safe(dev: &mut dyn Device, mode: SafeMode, a: usize) -> Result<(), DeviceError> {
    let cm = dev.control_modes().ok_or(DeviceError::NotImplemented("control modes"))?;
    match mode {
        SafeMode::PositionHold => {
            cm.set_control_mode(a, ControlMode::Position)?;
            let enc = dev.encoders().ok_or(DeviceError::NotImplemented("encoders"))?;
            let mut q = vec![0.0; enc.axes()];
            enc.encoders(&mut q)?;
            let (lo, hi) = match dev.control_limits() {
                Some(l) => l.limits(a)?,
                None => (f64::NEG_INFINITY, f64::INFINITY),
            };
            dev.position_control()
                .ok_or(DeviceError::NotImplemented("position control"))?
                .position_move(a, q[a].clamp(lo, hi))?;
        }
        SafeMode::Damping { .. } => {
            cm.set_control_mode(a, ControlMode::Torque)?;
        }
    }
    Ok(())
}

/// Damping safe mode: `τ = −d q̇` on every tripped axis still in torque mode.
fn damping(shared: &Shared, slot: &mut Slot) -> Result<(), DeviceError> {
    let SafeMode::Damping { damping } = shared.cfg.safety.safe_mode else { return Ok(()) };
    if !slot.tripped.iter().any(|&t| t) {
        return Ok(());
    }
    let Slot { dev, tripped, qd, .. } = slot;
    dev.encoders().ok_or(DeviceError::NotImplemented("encoders"))?.encoder_speeds(qd)?;
    for a in (0..tripped.len()).filter(|&a| tripped[a]) {
        let torque = dev.control_modes().map(|c| c.control_mode(a).ok() == Some(ControlMode::Torque));
        if torque == Some(true) {
            if let Some(tc) = dev.torque_control() {
                let (lo, hi) = tc.torque_range(a)?;
                tc.set_ref_torque(a, (-damping * qd[a]).clamp(lo, hi))?;
            }
        }
    }
    Ok(())
}

/// Reads every part's state into its `jointData` (wire units) and position vector, and
/// every sensor server's measurements.
fn read_state(slot: &mut Slot) -> Result<(), DeviceError> {
    read_sensors(slot)?;
    let dev = &mut *slot.dev;
    for rt in &mut slot.parts {
        let n = rt.part.len();
        let (enc, ok) = match dev.encoders() {
            Some(e) => (Some(e), true),
            None => (None, false),
        };
        for (f, read) in [(field::POSITION, 0), (field::VELOCITY, 1), (field::ACCELERATION, 2)] {
            let valid = match enc {
                Some(e) => match read {
                    0 => e.encoders(&mut rt.all).is_ok(),
                    1 => e.encoder_speeds(&mut rt.all).is_ok(),
                    _ => e.encoder_accelerations(&mut rt.all).is_ok(),
                },
                None => false,
            };
            let (v, flag) = &mut rt.jd.floats[f];
            for ((x, &a), s) in v.iter_mut().zip(&rt.part.axes).zip(&rt.part.scale) {
                *x = if valid { rt.all[a] * s } else { 0.0 };
            }
            *flag = valid && ok;
        }
        for j in 0..n {
            rt.positions[j] = rt.jd.floats[field::POSITION].0[j];
        }
        // Motor-side quantities: the simulated motors are rigidly geared to their joints.
        let (joint, motor) = rt.jd.floats.split_at_mut(field::MOTOR_POSITION);
        for (m, j) in motor.iter_mut().zip(joint.iter()).take(3) {
            m.0.copy_from_slice(&j.0);
            m.1 = j.1;
        }
        let torque_ok = match dev.torque_control() {
            Some(t) => t.torques(&mut rt.all).is_ok(),
            None => false,
        };
        for j in 0..n {
            rt.jd.floats[field::TORQUE].0[j] = if torque_ok { rt.all[rt.part.axes[j]] } else { 0.0 };
        }
        rt.jd.floats[field::TORQUE].1 = torque_ok;
        // No PWM or current sensing: n zeros, flagged invalid (every vector must be n long).
        for f in [field::PWM, field::CURRENT] {
            rt.jd.floats[f].0.iter_mut().for_each(|x| *x = 0.0);
            rt.jd.floats[f].1 = false;
        }
        let modes_ok = match dev.control_modes() {
            Some(c) => c.board_modes(&mut rt.modes).is_ok(),
            None => false,
        };
        for j in 0..n {
            rt.jd.control_modes.0[j] = if modes_ok { rt.modes[rt.part.axes[j]].vocab().0 as i32 } else { 0 };
        }
        rt.jd.control_modes.1 = modes_ok;
        let mut im_ok = true;
        for j in 0..n {
            let m = match dev.interaction_modes() {
                Some(im) => im.interaction_mode(rt.part.axes[j]).ok(),
                None => Some(InteractionMode::Stiff),
            };
            im_ok &= m.is_some();
            rt.jd.interaction_modes.0[j] = m.unwrap_or_default().vocab().0 as i32;
        }
        rt.jd.interaction_modes.1 = im_ok;
    }
    Ok(())
}

/// Encodes every part's state (under the device lock: a copy, no I/O).
fn encode_all(slot: &Slot, out: &mut Outputs) {
    for (rt, o) in slot.parts.iter().zip(&mut out.parts) {
        rt.jd.encode(&mut o.ext_buf);
        crate::proto::controlboard::encode_state_vector(&rt.positions, &mut o.state_buf);
    }
    for (rt, o) in slot.sensors.iter().zip(&mut out.sensors) {
        match rt.spec.kind {
            SensorServerKind::MultipleAnalog => rt.data.encode(&mut o.buf),
            SensorServerKind::Analog => crate::proto::controlboard::encode_state_vector(
                &rt.data.categories[Category::ForceTorque as usize][0].values,
                &mut o.buf,
            ),
            SensorServerKind::Inertial => {
                let c = &rt.data.categories;
                let mut v = [0.0; 12];
                v[..3].copy_from_slice(&c[Category::Orientation as usize][0].values);
                v[3..6].copy_from_slice(&c[Category::Accelerometers as usize][0].values);
                v[6..9].copy_from_slice(&c[Category::Gyroscopes as usize][0].values);
                crate::proto::controlboard::encode_state_vector(&v, &mut o.buf);
            }
        }
    }
}

/// Writes every part's encoded state and the clock, all with `stamp`, and the safety events
/// of the tick (no device lock held).
fn write_all(shared: &Shared, out: &Outputs, stamp: Stamp) {
    if let Some(status) = &shared.status {
        let events = std::mem::take(&mut *lock(&shared.events));
        for e in &events {
            let _ = status.write(e);
        }
    }
    // One envelope for the tick (formatting it per port costs more than the writes).
    let env = stamp.to_envelope();
    let env = Some(env.as_str());
    for o in &out.parts {
        let _ = o.state_ext.write_encoded(&o.ext_buf, env);
        let _ = o.state.write_encoded(&o.state_buf, env);
    }
    for o in &out.sensors {
        let _ = o.port.write_encoded(&o.buf, env);
    }
    if let Some(c) = &out.clock {
        let _ = c.write(&clockproto::time_message(stamp.time));
    }
}

/// The `[fail] "<why>"` reply.
fn fail(why: String) -> Bottle {
    Bottle::from_values(vec![Value::Vocab(crate::proto::vocab::FAIL), Value::String(why)])
}

/// Answers the requests of an RPC port on this thread with `answer(request, sender)`, until
/// the host stops or the port closes; an undecodable request gets `[fail]`.
fn serve_requests(shared: &Shared, port: &Port, mut answer: impl FnMut(&Bottle, &str) -> Bottle) {
    serve_messages(shared, port, |m| {
        let reply = match m.bottle() {
            Ok(req) => answer(&req, &m.from),
            Err(e) => fail(e.to_string()),
        };
        m.reply(&reply);
    })
}

/// Hands each message of an RPC port to `f` (which replies), until the host stops or the
/// port closes.
fn serve_messages(shared: &Shared, port: &Port, mut f: impl FnMut(Message)) {
    loop {
        match port.read_blocking(Some(Duration::from_millis(200))) {
            Ok(Some(m)) => f(m),
            Ok(None) if shared.stop.load(Ordering::SeqCst) => return,
            Ok(None) => continue,
            Err(_) => return,
        }
    }
}

fn serve_part_rpc(shared: &Shared, i: usize, port: &Port) {
    let mut stamps = RpcStamps::default();
    serve_requests(shared, port, |req, from| answer_part(shared, i, req, client_of(from), &mut stamps));
}

/// Answers one RPC request on part `i`: setters pass the lease, references arm the
/// watchdog, mode changes clear a trip.
fn answer_part(shared: &Shared, i: usize, req: &Bottle, client: &str, stamps: &mut RpcStamps) -> Bottle {
    use crate::proto::vocab as v;
    let mut guard = lock(&shared.slot);
    let slot = &mut *guard;
    let t = now(shared, slot);
    let is_set = req.get(0).and_then(Value::as_vocab) == Some(v::SET);
    if is_set {
        if let Err(why) = slot.lease_check(&shared.cfg.safety, i, client, t) {
            return fail(why);
        }
    }
    let reply = rpc::respond(&slot.parts[i].part, &mut *slot.dev, req, stamps);
    let ok = reply.get(0).and_then(Value::as_vocab) == Some(v::OK);
    if is_set && ok {
        let what = req.get(1).and_then(Value::as_vocab).unwrap_or_default();
        let sub = req.get(2).and_then(Value::as_vocab).unwrap_or_default();
        let n = slot.parts[i].part.len();
        let axis =
            |k: usize| req.get(k).and_then(Value::as_i64).and_then(|j| usize::try_from(j).ok()).filter(|&j| j < n);
        if what == v::ICONTROLMODE {
            // A mode set ends a trip on those axes, and makes the client answerable for them:
            // its watchdog now covers them (a client that puts an axis in a streaming mode
            // must stream to it), and no earlier client's silence trips them any more.
            let axes: Vec<usize> = match sub {
                v::CM_MODE => axis(3).into_iter().collect(),
                v::CM_MODE_GROUP => match req.get(4).and_then(Value::as_list) {
                    Some(l) => l
                        .iter()
                        .filter_map(Value::as_i64)
                        .filter_map(|j| usize::try_from(j).ok())
                        .filter(|&j| j < n)
                        .collect(),
                    None => Vec::new(),
                },
                _ => (0..n).collect(),
            };
            for &j in &axes {
                let a = slot.parts[i].part.axes[j];
                slot.tripped[a] = false;
            }
            slot.arm(i, client, axes.iter().copied(), t);
        } else if what == v::TORQUE && sub == v::REF {
            if let Some(j) = axis(3) {
                slot.arm(i, client, [j], t);
            }
        } else if what == v::TORQUE && sub == v::REFS || what == v::VELOCITY_MOVES {
            slot.arm(i, client, 0..n, t);
        }
    }
    reply
}

fn serve_clock(shared: &Shared, port: &Port) {
    let mut scratch = CombinedScratch::default();
    let mut reply = Vec::with_capacity(16 << 10);
    serve_messages(shared, port, |m| {
        if lockstep::is_request(m.data()) {
            step_with_commands(shared, m.data(), &mut scratch, &mut reply);
            // The reply's buffer goes to the connection; this one keeps its capacity.
            m.reply_encoded(reply.clone());
            return;
        }
        let r = match m
            .bottle()
            .map_err(|e| e.to_string())
            .and_then(|b| ClockRequest::parse(&b).map_err(|e| e.to_string()))
        {
            Ok(r) => {
                let reply = clock_request(shared, r);
                if r.is_oneway() {
                    clockproto::done_reply()
                } else {
                    reply
                }
            }
            Err(e) => fail(e),
        };
        m.reply(&r);
    });
}

/// The most ticks a `stepWithCommands` is answered with on the I/O runtime (~2 ms of physics).
const INLINE_TICKS: u32 = 10;

/// Where a `stepWithCommands` reply's state comes from.
#[derive(Clone, Copy)]
enum StateSource {
    StateExt(usize),
    State(usize),
    Sensor(usize),
}

/// The clock RPC thread's reusable lists for `stepWithCommands`.
#[derive(Default)]
struct CombinedScratch {
    req: lockstep::Request,
    parts: Vec<usize>,
    states: Vec<StateSource>,
}

/// `stepWithCommands` (see [`crate::proto::lockstep`]): the commands applied at the first
/// tick, `n` ticks inline on this thread, and the reply with the last tick's state.
fn step_with_commands(shared: &Shared, bytes: &[u8], s: &mut CombinedScratch, reply: &mut Vec<u8>) {
    if let Err(e) = lockstep::decode_request(bytes, &mut s.req) {
        return lockstep::encode_refusal(reply, &e.to_string());
    }
    let mut guard = lock(&shared.out);
    let Some(out) = guard.as_mut() else {
        return lockstep::encode_refusal(reply, "the host is stopping");
    };
    s.parts.clear();
    for c in &s.req.commands {
        let name = lockstep::text(bytes, &c.port);
        match out.parts.iter().position(|p| p.command.name() == name) {
            Some(i) => s.parts.push(i),
            None => return lockstep::encode_refusal(reply, &format!("no part here takes commands at {name}")),
        }
    }
    s.states.clear();
    for r in &s.req.states {
        let name = lockstep::text(bytes, r);
        let found = out.parts.iter().enumerate().find_map(|(i, p)| {
            if p.state_ext.name() == name {
                Some(StateSource::StateExt(i))
            } else if p.state.name() == name {
                Some(StateSource::State(i))
            } else {
                None
            }
        });
        let found = found.or_else(|| out.sensors.iter().position(|o| o.port.name() == name).map(StateSource::Sensor));
        match found {
            Some(f) => s.states.push(f),
            None => return lockstep::encode_refusal(reply, &format!("no state port here is called {name}")),
        }
    }
    {
        let c = lock(&shared.ctl);
        if c.running || c.pending > 0 {
            return lockstep::encode_refusal(
                reply,
                "the simulation is running or has steps queued: stepWithCommands needs it paused",
            );
        }
    }
    let extra = Extra { bytes, req: &s.req, parts: &s.parts };
    if s.req.ticks == 0 {
        // Applied now, they take effect at the next tick, as if queued on command:i.
        let mut slot = lock(&shared.slot);
        let t = now(shared, &mut slot);
        extra.apply(shared, &mut slot, t, |_| {});
    }
    for k in 0..s.req.ticks {
        lock(&shared.ctl).requested += 1;
        if let Err(e) = tick_and_publish(shared, out, (k == 0).then_some(extra), false) {
            return lockstep::encode_refusal(reply, &format!("the tick failed: {e}"));
        }
        if shared.stop.load(Ordering::SeqCst) {
            return lockstep::encode_refusal(reply, "the host is stopping");
        }
    }
    let stamp = lock(&shared.ctl).stamp;
    // The stamp exactly as the ports' envelopes carry it (time to 15 significant digits, as
    // YARP writes it), so that what a client reads does not depend on the barrier.
    let stamp = Stamp::from_envelope(stamp.to_envelope().as_str()).unwrap_or(stamp);
    lockstep::begin_reply(reply, stamp.count, stamp.time, s.states.len());
    for src in &s.states {
        let b = match *src {
            StateSource::StateExt(i) => &out.parts[i].ext_buf,
            StateSource::State(i) => &out.parts[i].state_buf,
            StateSource::Sensor(j) => &out.sensors[j].buf,
        };
        lockstep::push_state(reply, b);
    }
}

fn serve_wrench(shared: &Shared, port: &Port) {
    serve_requests(shared, port, |b, _| {
        let link = b.get(0).and_then(Value::as_word);
        let nums: Vec<f64> = b.iter().skip(1).filter_map(Value::as_f64).collect();
        match (link, nums.len(), b.len()) {
            (Some(link), 7, 8) => {
                let w = [nums[0], nums[1], nums[2], nums[3], nums[4], nums[5]];
                let mut slot = lock(&shared.slot);
                match slot.dev.simulation().map(|s| s.apply_external_wrench(&link, w, nums[6])) {
                    Some(Ok(())) => Bottle::from_values(vec![Value::Vocab(crate::proto::vocab::OK)]),
                    Some(Err(e)) => fail(e.to_string()),
                    None => fail("not a simulation".into()),
                }
            }
            _ => fail("the request is: link fx fy fz tx ty tz duration (world axes, N, N m, s)".into()),
        }
    });
}

fn clock_request(shared: &Shared, req: ClockRequest) -> Bottle {
    match req {
        ClockRequest::Pause => {
            let mut c = lock(&shared.ctl);
            c.running = false;
            c.pending = 0;
            c.requested = c.done;
            shared.ticked.notify_all();
            Bottle::new()
        }
        ClockRequest::Continue => {
            lock(&shared.ctl).running = true;
            shared.wake.notify_all();
            Bottle::new()
        }
        ClockRequest::Step(n) => {
            let mut c = lock(&shared.ctl);
            c.pending += n as u64;
            c.requested += n as u64;
            shared.wake.notify_all();
            Bottle::new()
        }
        ClockRequest::StepAndWait(n) => {
            // Paused and nothing queued: tick here, on this thread, rather than hand each
            // tick to the clock thread and back (two thread wake-ups per tick saved).
            let inline = {
                let c = lock(&shared.ctl);
                !c.running && c.pending == 0
            };
            if inline {
                let mut guard = lock(&shared.out);
                if let Some(out) = guard.as_mut() {
                    for _ in 0..n {
                        {
                            let mut c = lock(&shared.ctl);
                            c.requested += 1;
                        }
                        if tick_and_publish(shared, out, None, false).is_err() || shared.stop.load(Ordering::SeqCst) {
                            break;
                        }
                    }
                }
            } else {
                step_and_wait(shared, n as u64);
            }
            Bottle::new()
        }
        ClockRequest::ResetTime => {
            let mut c = lock(&shared.ctl);
            c.time_origin += c.time;
            c.time = 0.0;
            Bottle::new()
        }
        ClockRequest::GetTime => Bottle::from_values(vec![Value::Float64(lock(&shared.ctl).time)]),
        ClockRequest::GetStepSize => Bottle::from_values(vec![Value::Float64(shared.step_size)]),
        ClockRequest::Reset => {
            {
                let mut c = lock(&shared.ctl);
                c.pending = 0;
                c.requested = c.done;
            }
            let mut guard = lock(&shared.out);
            if let Some(out) = guard.as_mut() {
                reset_simulation(shared, out);
            }
            Bottle::new()
        }
        ClockRequest::Help => Bottle::from_values(vec![
            Value::from("many"),
            Value::List(
                [
                    "pauseSimulation",
                    "continueSimulation",
                    "stepSimulation",
                    "stepSimulationAndWait",
                    "resetSimulationTime",
                    "getSimulationTime",
                    "getStepSize",
                    "resetSimulation",
                ]
                .iter()
                .map(|s| Value::from(*s))
                .collect(),
            ),
        ]),
    }
}

/// Finds a sensor server's sensors on the device, and its metadata.
fn resolve_sensors(
    spec: &SensorServerSpec,
    dev: &dyn Device,
) -> Result<(SensorRt, [Vec<Metadata>; CATEGORIES]), HostError> {
    let bad = |m: String| HostError::Config(format!("sensor server {}: {m}", spec.name));
    let mut meta: [Vec<Metadata>; CATEGORIES] = Default::default();
    let mut ft = Vec::new();
    if !spec.ft.is_empty() {
        let s = dev.ft_sensors().ok_or_else(|| bad("the device has no F/T sensors".into()))?;
        for name in &spec.ft {
            let i = (0..s.ft_sensor_count())
                .find(|&i| s.ft_sensor_name(i).ok() == Some(name.as_str()))
                .ok_or_else(|| bad(format!("no F/T sensor {name:?} on the device")))?;
            ft.push(i);
            let frame = s.ft_sensor_frame(i)?.to_string();
            meta[Category::ForceTorque as usize].push(Metadata { name: name.clone(), frame, extra: String::new() });
        }
    }
    let mut imu = Vec::new();
    if !spec.imu.is_empty() {
        let s = dev.inertial_sensors().ok_or_else(|| bad("the device has no IMU".into()))?;
        for name in &spec.imu {
            let i = (0..s.imu_count())
                .find(|&i| s.imu_name(i).ok() == Some(name.as_str()))
                .ok_or_else(|| bad(format!("no IMU {name:?} on the device")))?;
            imu.push(i);
            let frame = s.imu_frame(i)?.to_string();
            for c in [Category::Gyroscopes, Category::Accelerometers, Category::Orientation] {
                meta[c as usize].push(Metadata { name: name.clone(), frame: frame.clone(), extra: String::new() });
            }
        }
    }
    match spec.kind {
        SensorServerKind::Analog if !(ft.len() == 1 && imu.is_empty()) => {
            return Err(bad("an analog server publishes exactly one F/T sensor".into()))
        }
        SensorServerKind::Inertial if !(imu.len() == 1 && ft.is_empty()) => {
            return Err(bad("an inertial server publishes exactly one IMU".into()))
        }
        SensorServerKind::MultipleAnalog if ft.is_empty() && imu.is_empty() => {
            return Err(bad("it publishes no sensor".into()))
        }
        _ => {}
    }
    let mut data = SensorData::default();
    for (c, m) in data.categories.iter_mut().zip(&meta) {
        let width = |_: &Metadata| Measurement { values: Vec::with_capacity(6), time: 0.0 };
        *c = m.iter().map(width).collect();
    }
    Ok((SensorRt { spec: spec.clone(), ft, imu, data }, meta))
}

fn open_sensor_ports(
    net: &Network,
    spec: &SensorServerSpec,
    meta: [Vec<Metadata>; CATEGORIES],
) -> Result<SensorPorts, HostError> {
    match spec.kind {
        SensorServerKind::MultipleAnalog => {
            let base = spec.name.trim_end_matches('/');
            let stream = open(net, &format!("{base}/measures:o"), None)?;
            let rpc = rpc_server(net, &format!("{base}/rpc:o"))?;
            let reply = sensorproto::metadata_reply(&meta);
            rpc.serve(move |req| {
                if sensorproto::is_get_metadata(req) {
                    reply.clone()
                } else if req.get(0).and_then(Value::as_word).as_deref() == Some("help") {
                    Bottle::from_values(vec![
                        Value::from("many"),
                        Value::List(Bottle::from_values(vec![Value::from("getMetadata")])),
                    ])
                } else {
                    fail(format!("{}: this server answers getMetadata", req.to_text()))
                }
            });
            Ok(SensorPorts { stream, rpc: Some(rpc) })
        }
        SensorServerKind::Analog | SensorServerKind::Inertial => {
            Ok(SensorPorts { stream: open(net, &spec.name, None)?, rpc: None })
        }
    }
}

/// Reads every sensor server's measurements (wire units: degrees for angles and rates).
fn read_sensors(slot: &mut Slot) -> Result<(), DeviceError> {
    let dev = &*slot.dev;
    for rt in &mut slot.sensors {
        if !rt.ft.is_empty() {
            let s = dev.ft_sensors().ok_or(DeviceError::NotImplemented("F/T sensors"))?;
            for (k, &i) in rt.ft.iter().enumerate() {
                let mut w = [0.0; 6];
                let stamp = s.ft_measure(i, &mut w)?;
                let m = &mut rt.data.categories[Category::ForceTorque as usize][k];
                m.values.clear();
                m.values.extend_from_slice(&w);
                m.time = stamp.time;
            }
        }
        if !rt.imu.is_empty() {
            let s = dev.inertial_sensors().ok_or(DeviceError::NotImplemented("IMUs"))?;
            for (k, &i) in rt.imu.iter().enumerate() {
                let (m, stamp) = s.imu_measure(i)?;
                for (c, v, scale) in [
                    (Category::Gyroscopes, m.gyro, 180.0 / std::f64::consts::PI),
                    (Category::Accelerometers, m.accel, 1.0),
                    (Category::Orientation, m.rpy, 180.0 / std::f64::consts::PI),
                ] {
                    let x = &mut rt.data.categories[c as usize][k];
                    x.values.clear();
                    x.values.extend(v.iter().map(|a| a * scale));
                    x.time = stamp.time;
                }
            }
        }
    }
    Ok(())
}
