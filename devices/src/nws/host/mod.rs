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
//!
//! Where things are: the configuration, errors and status ([`config`]); the state the
//! threads share ([`shared`]); reading, encoding and writing the state ([`state`]); streamed
//! commands through the safety layer ([`commands`]); the tick and the clock thread
//! ([`tick`]); the one-round-trip exchange ([`exchange`]); the RPC services ([`services`]);
//! and here, [`Host`]: opening every port and starting the threads.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use yarp_lite::{InputPolicy, Network, Port, PortError, RpcServer, Stamp};

use crate::device::Device;
use crate::error::DeviceError;
use crate::interfaces::*;
use crate::proto::clock::ClockRequest;
use crate::proto::controlboard::{JointData, StreamCommand};
use crate::proto::lockstep;
use crate::realtime::RealtimeScope;

use crate::nws::part::Part;
use crate::nws::safety::PartSafety;

mod commands;
mod config;
mod exchange;
mod services;
mod shared;
mod state;
mod status;
mod tick;

pub use config::{ClockMode, HostConfig, HostError, HostStatus, SensorServerKind, SensorServerSpec};
pub use services::MAX_STEP_SECONDS;
pub use status::STATUS_PERIOD;

use exchange::*;
use services::*;
use shared::*;
use state::*;
use tick::*;

struct PartPorts {
    rpc: RpcServer,
    command: Port,
    state_ext: Port,
    state: Port,
    /// `stateExt:o`'s monitor twin (`proto::status::monitor_port`).
    monitor: Port,
}

/// A running host. Dropping it stops the threads and closes every port.
pub struct Host {
    shared: Arc<Shared>,
    ports: Vec<PartPorts>,
    sensor_ports: Vec<SensorPorts>,
    clock: Option<Port>,
    clock_rpc: Option<RpcServer>,
    wrench: Option<RpcServer>,
    /// What the wrench server applies (ours).
    applied: Option<Port>,
    /// The host's status (ours, [`crate::proto::status`]).
    host_status: Port,
    faults: Option<RpcServer>,
    threads: Vec<JoinHandle<()>>,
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
                safety: PartSafety::new(n, cfg.safety.timeout_of(&spec.name)),
                jd: JointData::with_axes(n),
                positions: vec![0.0; n],
                cmd: StreamCommand::default(),
                all: vec![0.0; axes],
                modes: vec![BoardMode::Unknown; axes],
                part,
            });
        }
        if let Some(p) = cfg.safety.part_watchdog_timeouts.keys().find(|p| !parts.iter().any(|r| r.part.name == **p)) {
            return Err(HostError::Config(format!("part_watchdog_timeouts names {p:?}, which is not a served part")));
        }
        let mut sensors = Vec::new();
        let mut sensor_ports = Vec::new();
        for spec in &cfg.sensors {
            let (rt, meta) = resolve_sensors(spec, &mut *dev)?;
            let mut ports = open_sensor_ports(net, spec, meta)?;
            let monitor = crate::proto::status::monitor_port(&prefix, ports.stream.name());
            ports.monitor = Some(open(net, &monitor, None)?);
            sensor_ports.push(ports);
            sensors.push(rt);
        }
        let (simulated, step_size, time) = match dev.simulation() {
            Some(s) => (true, s.step_size(), s.time()),
            None => (false, cfg.period, epoch()),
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
                monitor: open(net, &crate::proto::status::monitor_port(&prefix, &format!("{base}/stateExt:o")), None)?,
            });
        }
        let status = Some(open(net, &format!("{prefix}/safety:o"), None)?);
        // Fault injection (ours): `stale_torque <axis> on|off`.
        let faults = if simulated { Some(rpc_server(net, &format!("{prefix}/faults/rpc:i"))?) } else { None };
        // gazebo-yarp-plugins' externalwrench: `link fx fy fz tx ty tz duration`.
        let wrench =
            if simulated { Some(rpc_server(net, &format!("{prefix}/applyExternalWrench/rpc:i"))?) } else { None };
        let applied =
            if simulated { Some(open(net, &format!("{prefix}/applyExternalWrench/applied:o"), None)?) } else { None };
        let host_status = open(net, &format!("{prefix}/status:o"), None)?;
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
                max_message: CLOCK_MESSAGE_LIMIT,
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
            slot: Mutex::new(Slot {
                dev,
                parts,
                sensors,
                tripped: vec![false; axes],
                overlaps,
                qd: vec![0.0; axes],
                velocity_since: vec![f64::NAN; axes],
                faulted: vec![false; axes],
                fault_events: Vec::new(),
            }),
            out: Mutex::new(None),
            ctl: Mutex::new(Ctl { running, stamp: Stamp::new(0, time), time, ..Default::default() }),
            wake: Condvar::new(),
            ticked: Condvar::new(),
            stop: AtomicBool::new(false),
            step_size,
            simulated,
            start: Instant::now(),
            status,
            events: Mutex::new(Vec::new()),
            out_waiters: Default::default(),
            cfg,
        });
        let mut host = Host {
            shared: shared.clone(),
            ports,
            sensor_ports,
            clock,
            clock_rpc,
            wrench,
            applied,
            host_status,
            faults,
            threads: Vec::new(),
        };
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
            // tick two thread wake-ups. So are the other ClockServer requests but long steps.
            // Longer ones go to the RPC thread (a connection served by the I/O runtime, e.g. a
            // text one, is never held long).
            let sh = shared.clone();
            let scratch = Mutex::new(CombinedScratch::default());
            rpc.set_request_filter_from(move |from, req, reply| {
                if !lockstep::is_request(req) {
                    // Every ClockServer request but a long step, so that one client's long
                    // step does not hold another's pause or step.
                    let Ok(r) = yarp_lite::Bottle::decode(req)
                        .map_err(|_| ())
                        .and_then(|b| ClockRequest::parse(&b).map_err(|_| ()))
                    else {
                        return false;
                    };
                    if !answered_inline(r, INLINE_TICKS) {
                        return false;
                    }
                    clock_reply(&sh, r).encode_into(reply);
                    return true;
                }
                let mut s = lock(&scratch);
                match lockstep::decode_request(req, &mut s.req) {
                    Ok(()) if s.req.ticks <= INLINE_TICKS => {
                        step_with_commands(&sh, from, req, &mut s, reply);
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
            let applied = host.applied.clone();
            host.threads.push(spawn("wrench rpc", move || serve_wrench(&sh, &rpc, applied.as_ref()))?);
        }
        {
            let control: Vec<Port> = host
                .ports
                .iter()
                .flat_map(|p| [p.rpc.port().clone(), p.command.clone()])
                .chain(host.clock_rpc.iter().map(|c| c.port().clone()))
                .collect();
            let (sh, port) = (shared.clone(), host.host_status.clone());
            host.threads.push(spawn("status", move || status::publish_status(&sh, &port, &control))?);
        }
        if let Some(f) = &host.faults {
            let rpc = f.port().clone();
            let sh = shared.clone();
            host.threads.push(spawn("faults rpc", move || serve_faults(&sh, &rpc))?);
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
                    monitor: p.monitor.clone(),
                    state: p.state.clone(),
                    command: p.command.clone(),
                    ext_buf: Vec::with_capacity(4096),
                    state_buf: Vec::with_capacity(1024),
                })
                .collect(),
            sensors: self
                .sensor_ports
                .iter()
                .map(|p| SensorOut {
                    port: p.stream.clone(),
                    monitor: p.monitor.clone(),
                    buf: Vec::with_capacity(1024),
                })
                .collect(),
            clock: self.clock.clone(),
            monitor_at: std::cell::Cell::new(None),
        }
    }

    /// The names of every port this host serves.
    pub fn port_names(&self) -> Vec<String> {
        let mut v = Vec::new();
        for p in &self.ports {
            for port in [p.rpc.port(), &p.command, &p.state_ext, &p.state, &p.monitor] {
                v.push(port.name().to_string());
            }
        }
        for p in &self.sensor_ports {
            v.push(p.stream.name().to_string());
            if let Some(m) = &p.monitor {
                v.push(m.name().to_string());
            }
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
        if let Some(a) = &self.applied {
            v.push(a.name().to_string());
        }
        v.push(self.host_status.name().to_string());
        if let Some(f) = &self.faults {
            v.push(f.port().name().to_string());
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
            note(p.monitor.close_blocking());
        }
        for p in &self.sensor_ports {
            note(p.stream.close_blocking());
            if let Some(m) = &p.monitor {
                note(m.close_blocking());
            }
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
        if let Some(a) = &self.applied {
            note(a.close_blocking());
        }
        note(self.host_status.close_blocking());
        if let Some(f) = &self.faults {
            note(f.close_blocking());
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
