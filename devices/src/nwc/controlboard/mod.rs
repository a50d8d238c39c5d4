//! [`RemoteControlBoard`]: our device traits over YARP 3.5's control-board protocol, for
//! any server that speaks it (ours, or real YARP's `controlBoard_nws_yarp` in front of any
//! device). It opens the ports `remote_controlboard` opens, with the same names:
//! `<local>/rpc:o` → `<remote>/rpc:i`, `<local>/command:o` → `<remote>/command:i`, and asks
//! `<remote>/stateExt:o` to send to `<local>/stateExt:i`.
//!
//! - Getters of measured state (encoders, torques, modes) answer from the newest `stateExt`
//!   message; if it is older than `stale_after` (wall time since it arrived) they fail with
//!   [`DeviceError::Stale`] rather than return old data. While the server is paused it keeps
//!   republishing, so a paused simulation is not stale.
//! - Streamed references (torque, velocity, position direct) go on `command:i`, one
//!   message per call, without waiting; [`RemoteControlBoard::flush`] waits until the
//!   server has queued them (the lockstep barrier).
//! - Everything else is an RPC round trip.
//!
//! Units: radians in our traits, degrees at the wire for revolute joints.

use std::sync::Mutex;
use std::time::{Duration, Instant};

use yarp_lite::{Bottle, Carrier, InputPolicy, Network, Port, RpcClient, Stamp, Value, Vocab};

use crate::device::{Device, DeviceConfig};
use crate::error::{DeviceError, Result};
use crate::interfaces::*;
use crate::proto::controlboard::{field, CommandKind, JointData, StreamCommand};
use crate::proto::vocab as v;
use crate::proto::JointType;

use super::comm;

mod interfaces;

/// How to reach a board.
#[derive(Clone, Debug, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct RemoteParams {
    /// The server's prefix (`/icubSim/left_leg`).
    pub remote: String,
    /// Our ports' prefix (`/ctrl/left_leg`).
    pub local: String,
    /// Carrier of the streams (`tcp` or `udp`; default `tcp`, whose acks make
    /// [`RemoteControlBoard::flush`] a barrier).
    #[serde(default = "default_carrier")]
    pub carrier: String,
    /// Carrier the server sends `stateExt` with (default: the same as `carrier`; `fast_tcp`
    /// saves an ack per message, the staleness check does not need them).
    #[serde(default)]
    pub state_carrier: Option<String>,
    /// Measured state older than this (s, wall time since arrival) is an error.
    #[serde(default = "default_stale")]
    pub stale_after: f64,
    /// RPC timeout (s).
    #[serde(default = "default_rpc_timeout")]
    pub rpc_timeout: f64,
}

fn default_carrier() -> String {
    "tcp".into()
}
fn default_stale() -> f64 {
    0.1
}
fn default_rpc_timeout() -> f64 {
    2.0
}

impl RemoteParams {
    /// Parameters with the defaults.
    pub fn new(remote: &str, local: &str) -> RemoteParams {
        RemoteParams {
            remote: remote.into(),
            local: local.into(),
            carrier: default_carrier(),
            state_carrier: None,
            stale_after: default_stale(),
            rpc_timeout: default_rpc_timeout(),
        }
    }
}

/// The newest state, decoded.
struct Cache {
    jd: JointData,
    stamp: Stamp,
    arrived: Option<Instant>,
    /// Messages decoded, outages and restarts seen, messages that did not decode.
    received: u64,
    outages: u64,
    restarts: u64,
    bad: u64,
    in_outage: bool,
}

/// Counters of a [`RemoteControlBoard`]'s state stream.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RemoteCounters {
    /// Messages that arrived at `stateExt:i` (the newest is kept, older ones are replaced).
    pub arrived: u64,
    /// Messages decoded (one per read that found a new one).
    pub decoded: u64,
    /// Outages: times a getter found the state older than `stale_after` (counted once per
    /// outage; the log says how long it lasted when the stream resumes).
    pub outages: u64,
    /// Times the stamp count went backwards (the server restarted or was reset).
    pub restarts: u64,
    /// Messages that did not decode.
    pub bad: u64,
}

/// A remote control board.
pub struct RemoteControlBoard {
    params: RemoteParams,
    net: Network,
    rpc: Mutex<RpcClient>,
    command: Port,
    state: Port,
    names: Vec<String>,
    types: Vec<JointType>,
    scale: Vec<f64>,
    cache: Mutex<Cache>,
    cmd: StreamCommand,
    cmd_buf: Vec<u8>,
    stale_after: Duration,
    carriers: (Carrier, Carrier),
    last_retry: Mutex<Option<Instant>>,
    basis: Stamp,
    /// `<remote>/command:i` and `<remote>/stateExt:o`.
    remote_ports: (String, String),
    /// Streamed commands kept for a `stepWithCommands` exchange instead of being written.
    deferred: Option<Deferred>,
    /// True once the state stream is no longer subscribed (states come in exchanges).
    detached: bool,
}

/// Encoded streamed commands, one after another, with the stamp each was computed from.
#[derive(Default)]
struct Deferred {
    buf: Vec<u8>,
    spans: Vec<(std::ops::Range<usize>, Stamp)>,
}

impl std::fmt::Debug for RemoteControlBoard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RemoteControlBoard").field("remote", &self.params.remote).finish()
    }
}

fn is_ok(b: &Bottle) -> bool {
    b.get(0).and_then(Value::as_vocab) == Some(v::OK)
}

fn fail_reason(b: &Bottle) -> String {
    match b.get(1).and_then(Value::as_str) {
        Some(s) => s.to_string(),
        None => format!("the board answered {}", b.to_text()),
    }
}

impl RemoteControlBoard {
    /// Connects: opens the ports, checks the protocol version, reads the axes, their names
    /// and types, and waits (up to the RPC timeout) for the first state message.
    pub fn connect(net: &Network, params: RemoteParams) -> Result<RemoteControlBoard> {
        let parse = |c: &str| match c {
            "tcp" => Ok(Carrier::Tcp),
            "udp" => Ok(Carrier::Udp),
            "fast_tcp" => Ok(Carrier::FastTcp),
            c => Err(DeviceError::Config(format!("carrier {c:?}: use tcp, udp or fast_tcp"))),
        };
        let carrier = parse(&params.carrier)?;
        let state_carrier = parse(params.state_carrier.as_deref().unwrap_or(&params.carrier))?;
        for (what, x) in [("stale_after", params.stale_after), ("rpc_timeout", params.rpc_timeout)] {
            if !(x.is_finite() && x > 0.0) {
                return Err(DeviceError::Config(format!("{what} = {x} must be positive")));
            }
        }
        let remote = params.remote.trim_end_matches('/').to_string();
        let local = params.local.trim_end_matches('/').to_string();
        let mut rpc = RpcClient::connect_as(net, &format!("{remote}/rpc:i"), &format!("{local}/rpc:o"))
            .map_err(comm(&format!("{remote}/rpc:i")))?;
        rpc.set_timeout(Duration::from_secs_f64(params.rpc_timeout));
        let prot = rpc
            .call(&Bottle::from_values(vec![Value::Vocab(v::GET), Value::Vocab(v::PROTOCOL)]))
            .map_err(comm("[get] [prot]"))?;
        match prot.get(1).and_then(Value::as_i32) {
            Some(1) => {}
            Some(m) => {
                return Err(DeviceError::Communication(format!(
                    "{remote} speaks control-board protocol {m}.x; this client speaks 1.x"
                )))
            }
            None => {
                return Err(DeviceError::Communication(format!("{remote}: [get] [prot] answered {}", prot.to_text())))
            }
        }
        let axes = rpc
            .call(&Bottle::from_values(vec![Value::Vocab(v::GET), Value::Vocab(v::AXES)]))
            .map_err(comm("[get] [axes]"))?;
        let n = match (axes.get(2).and_then(Value::as_i64), is_ok_last(&axes)) {
            (Some(n), true) if n > 0 && n as usize <= crate::proto::controlboard::MAX_AXES => n as usize,
            _ => return Err(DeviceError::Communication(format!("{remote}: [get] [axes] answered {}", axes.to_text()))),
        };
        let mut names = Vec::with_capacity(n);
        let mut types = Vec::with_capacity(n);
        for j in 0..n {
            let r = rpc
                .call(&Bottle::from_values(vec![
                    Value::Vocab(v::GET),
                    Value::Vocab(v::INFO_NAME),
                    Value::Int32(j as i32),
                ]))
                .map_err(comm("[get] [name]"))?;
            names.push(match (r.get(2).and_then(Value::as_str), is_ok_last(&r)) {
                (Some(s), true) => s.to_string(),
                _ => format!("axis{j}"),
            });
            let r = rpc
                .call(&Bottle::from_values(vec![
                    Value::Vocab(v::GET),
                    Value::Vocab(v::INFO_TYPE),
                    Value::Int32(j as i32),
                ]))
                .map_err(comm("[get] [type]"))?;
            let t = r.get(2).and_then(Value::as_i64).map(|x| Vocab(x as u32)).and_then(JointType::from_vocab);
            types.push(if is_ok_last(&r) { t.unwrap_or_default() } else { JointType::Revolute });
        }
        let command = Port::builder(&format!("{local}/command:o"))
            .network(net)
            .open_blocking()
            .map_err(comm(&format!("{local}/command:o")))?;
        command.connect_to_blocking(&format!("{remote}/command:i"), carrier).map_err(comm("connect command:o"))?;
        let state = Port::builder(&format!("{local}/stateExt:i"))
            .network(net)
            .input(InputPolicy::Latest)
            .open_blocking()
            .map_err(comm(&format!("{local}/stateExt:i")))?;
        let me = RemoteControlBoard {
            scale: types.iter().map(|t| t.wire_scale()).collect(),
            names,
            types,
            net: net.clone(),
            rpc: Mutex::new(rpc),
            command,
            state,
            cache: Mutex::new(Cache {
                jd: JointData::with_axes(n),
                stamp: Stamp::NONE,
                arrived: None,
                received: 0,
                outages: 0,
                restarts: 0,
                bad: 0,
                in_outage: false,
            }),
            cmd: StreamCommand { values: Vec::with_capacity(n), joints: Vec::with_capacity(n), ..Default::default() },
            cmd_buf: Vec::with_capacity(64 + 8 * n),
            stale_after: Duration::from_secs_f64(params.stale_after),
            carriers: (carrier, state_carrier),
            last_retry: Mutex::new(None),
            basis: Stamp::NONE,
            remote_ports: (format!("{remote}/command:i"), format!("{remote}/stateExt:o")),
            deferred: None,
            detached: false,
            params,
        };
        me.subscribe(state_carrier)?;
        me.wait_for_state(Duration::from_secs_f64(me.params.rpc_timeout))?;
        Ok(me)
    }

    /// Asks the server's `stateExt:o` to send to our `stateExt:i`.
    fn subscribe(&self, carrier: Carrier) -> Result<()> {
        super::subscribe(&self.net, &self.remote_ports.1, self.state.name(), carrier)
    }

    /// After an outage: connects again whatever was lost, at most every 250 ms (a restarted
    /// server has new ports; a stopped one unregistered them, so our output to it is gone).
    /// Best effort: what fails is tried again at the next stale read.
    fn reconnect(&self) {
        {
            let mut last = self.last_retry.lock().unwrap_or_else(|p| p.into_inner());
            if last.is_some_and(|t| t.elapsed() < Duration::from_millis(250)) {
                return;
            }
            *last = Some(Instant::now());
        }
        let remote = self.params.remote.trim_end_matches('/');
        if self.command.outputs().is_empty() {
            let _ = self.command.connect_to_blocking(&format!("{remote}/command:i"), self.carriers.0);
        }
        if !self.detached {
            let _ = self.subscribe(self.carriers.1);
        }
        let local = self.params.local.trim_end_matches('/');
        if let Ok(mut c) = RpcClient::connect_as(&self.net, &format!("{remote}/rpc:i"), &format!("{local}/rpc:o")) {
            c.set_timeout(Duration::from_secs_f64(self.params.rpc_timeout));
            *self.rpc.lock().unwrap_or_else(|p| p.into_inner()) = c;
        }
    }

    /// Waits until a state message has arrived.
    fn wait_for_state(&self, timeout: Duration) -> Result<()> {
        let deadline = Instant::now() + timeout;
        loop {
            if self.refresh_wait(Some(Duration::from_millis(20)))?.arrived.is_some() {
                return Ok(());
            }
            if Instant::now() >= deadline {
                return Err(DeviceError::NotReady(format!("no state from {} in {timeout:?}", self.params.remote)));
            }
        }
    }

    /// Takes the newest state message, waiting up to `wait` for one if none is queued.
    fn refresh_wait(&self, wait: Option<Duration>) -> Result<std::sync::MutexGuard<'_, Cache>> {
        let mut c = self.cache.lock().unwrap_or_else(|p| p.into_inner());
        let mut m = self.state.try_read();
        if m.is_none() {
            if let Some(w) = wait {
                m = self.state.read_blocking(Some(w)).map_err(comm("stateExt:i"))?;
            }
        }
        if let Some(m) = m {
            self.take_state(&mut c, m.data(), m.stamp(), m.arrived)?;
        }
        Ok(c)
    }

    /// Takes one state message (its `jointData` bytes, stamp and arrival) into the cache.
    fn take_state(&self, c: &mut Cache, data: &[u8], s: Stamp, arrived: Instant) -> Result<()> {
        match c.jd.decode_from(data) {
            Ok(()) if c.jd.axes() == self.names.len() => {
                // Backwards by more than a wrap's worth of slack: a new server (or a reset).
                let back = s.count.wrapping_sub(c.stamp.count);
                if c.stamp.is_valid() && s.is_valid() && back < 0 {
                    c.restarts += 1;
                    tracing::warn!(remote = %self.params.remote, "stamp went from {} to {}: the server restarted", c.stamp.count, s.count);
                }
                let now = arrived;
                if let (true, Some(t)) = (c.in_outage, c.arrived) {
                    c.in_outage = false;
                    tracing::warn!(
                        remote = %self.params.remote,
                        "state resumed after {:.1} ms without it (stamp {} -> {})",
                        (now - t).as_secs_f64() * 1e3, c.stamp.count, s.count
                    );
                }
                c.stamp = s;
                c.arrived = Some(now);
                c.received += 1;
            }
            Ok(()) => {
                c.bad += 1;
                let got = c.jd.axes();
                c.jd.resize(self.names.len());
                return Err(DeviceError::Communication(format!(
                    "stateExt has {got} axes, the board said {}",
                    self.names.len()
                )));
            }
            Err(e) => {
                c.bad += 1;
                c.jd.resize(self.names.len());
                return Err(DeviceError::Communication(format!("stateExt: {e}")));
            }
        }
        Ok(())
    }

    /// The newest state, or a staleness error (which starts an outage, counted once).
    fn fresh(&self) -> Result<std::sync::MutexGuard<'_, Cache>> {
        let mut c = self.refresh_wait(None)?;
        match c.arrived {
            None => Err(DeviceError::NotReady(format!("no state from {} yet", self.params.remote))),
            Some(t) if t.elapsed() > self.stale_after => {
                if !c.in_outage {
                    c.in_outage = true;
                    c.outages += 1;
                }
                drop(c);
                self.reconnect();
                Err(DeviceError::Stale {
                    what: format!("{}/stateExt:o", self.params.remote),
                    age_ms: t.elapsed().as_secs_f64() * 1e3,
                    limit_ms: self.stale_after.as_secs_f64() * 1e3,
                })
            }
            Some(_) => Ok(c),
        }
    }

    /// The stamp of the newest state.
    pub fn stamp(&self) -> Result<Stamp> {
        Ok(self.fresh()?.stamp)
    }

    /// Waits until the newest state's stamp count is at least `count` (modulo the
    /// wrap from `i32::MAX` to 0): after `stepSimulationAndWait`, the state of the tick asked
    /// for, never an older one.
    pub fn wait_for_stamp(&self, count: i32, timeout: Duration) -> Result<Stamp> {
        let deadline = Instant::now() + timeout;
        loop {
            let now = Instant::now();
            let left = deadline.saturating_duration_since(now);
            let c = self.refresh_wait(Some(left.min(Duration::from_millis(50))))?;
            // Reached or passed, within half the counter's range of `count`.
            if c.stamp.is_valid() && c.stamp.count.wrapping_sub(count) >= 0 {
                return Ok(c.stamp);
            }
            if now >= deadline {
                return Err(DeviceError::Stale {
                    what: format!("{}/stateExt:o waiting for stamp {count}", self.params.remote),
                    age_ms: timeout.as_secs_f64() * 1e3,
                    limit_ms: timeout.as_secs_f64() * 1e3,
                });
            }
        }
    }

    /// Waits until the newest state is stamped at simulated time `time` or later: the
    /// standard barrier's read side where the server stamps its states with its clock's
    /// time, whatever its publication period.
    pub fn wait_for_time(&self, time: f64, timeout: Duration) -> Result<Stamp> {
        let deadline = Instant::now() + timeout;
        loop {
            let now = Instant::now();
            let left = deadline.saturating_duration_since(now);
            let c = self.refresh_wait(Some(left.min(Duration::from_millis(50))))?;
            if c.stamp.is_valid() && c.stamp.time >= time {
                return Ok(c.stamp);
            }
            if now >= deadline {
                return Err(DeviceError::Stale {
                    what: format!("{}/stateExt:o waiting for time {time}", self.params.remote),
                    age_ms: timeout.as_secs_f64() * 1e3,
                    limit_ms: timeout.as_secs_f64() * 1e3,
                });
            }
        }
    }

    /// Waits until every streamed command sent so far is queued at the server (on `tcp`);
    /// see the lockstep barrier in [`crate::nws::host`].
    pub fn flush(&self, timeout: Duration) -> Result<()> {
        self.command.flush_blocking(timeout).map_err(comm("flush command:o"))
    }

    /// What the state stream has brought.
    pub fn counters(&self) -> RemoteCounters {
        let c = self.cache.lock().unwrap_or_else(|p| p.into_inner());
        let s = self.state.stats();
        RemoteCounters {
            arrived: s.received,
            decoded: c.received,
            outages: c.outages,
            restarts: c.restarts,
            bad: c.bad,
        }
    }

    /// Positions, velocities (rad, rad/s), torques and modes all from the one newest message,
    /// with its stamp: a consistent reading of the board (separate getters may each see a
    /// newer message). Invalid quantities are left as they are.
    pub fn read_consistent(
        &self,
        q: &mut [f64],
        qd: &mut [f64],
        tau: &mut [f64],
        modes: &mut [BoardMode],
    ) -> Result<Stamp> {
        let n = self.names.len();
        for (what, len) in
            [("positions", q.len()), ("velocities", qd.len()), ("torques", tau.len()), ("modes", modes.len())]
        {
            check_axes(what, len, n)?;
        }
        let c = self.fresh()?;
        let f = &c.jd.floats;
        if !f[field::POSITION].1 {
            return Err(DeviceError::NotImplemented("the board marks its positions invalid"));
        }
        for j in 0..n {
            q[j] = f[field::POSITION].0[j] / self.scale[j];
            if f[field::VELOCITY].1 {
                qd[j] = f[field::VELOCITY].0[j] / self.scale[j];
            }
            if f[field::TORQUE].1 {
                tau[j] = f[field::TORQUE].0[j];
            }
            modes[j] = BoardMode::from_vocab(Vocab(c.jd.control_modes.0[j] as u32));
        }
        Ok(c.stamp)
    }

    /// The newest `jointData`, in wire units (degrees), with its stamp.
    pub fn joint_data(&self) -> Result<(JointData, Stamp)> {
        let c = self.fresh()?;
        Ok((c.jd.clone(), c.stamp))
    }

    /// Sends one raw RPC request (for requests beyond the traits). After a failed call the
    /// connection is made afresh (the server may have restarted elsewhere); a getter is then
    /// tried once more, a setter is not (it may have been applied before the failure).
    pub fn rpc(&self, req: &Bottle) -> Result<Bottle> {
        let first = self.rpc.lock().unwrap_or_else(|p| p.into_inner()).call(req);
        match first {
            Ok(b) => Ok(b),
            Err(e) => {
                *self.last_retry.lock().unwrap_or_else(|p| p.into_inner()) = None;
                self.reconnect();
                if req.get(0).and_then(Value::as_vocab) != Some(v::GET) {
                    return Err(DeviceError::Communication(format!("rpc: {e}")));
                }
                self.rpc.lock().unwrap_or_else(|p| p.into_inner()).call(req).map_err(comm("rpc"))
            }
        }
    }

    /// Asks the server to watch this client as streaming from its next reference (`on`), or
    /// no longer (`[set] [wdog] 1|0`, our server's extension): a streaming client whose
    /// references stop for the server's watchdog timeout has its axes put in the safe mode.
    /// Without it, our server decides from the references' rate. A YARP server does not know
    /// the request, and refuses it.
    pub fn request_watchdog(&self, on: bool) -> Result<()> {
        self.set(vec![Value::Vocab(v::WATCHDOG), Value::Int32(on as i32)])
    }

    /// Whether the server watches this client as streaming to the part (`[get] [wdog]`).
    pub fn watched_as_streaming(&self) -> Result<bool> {
        let r = self.rpc(&Bottle::from_values(vec![Value::Vocab(v::GET), Value::Vocab(v::WATCHDOG)]))?;
        let ok = r.get(0).and_then(Value::as_vocab) == Some(v::IS) && r.get(3).and_then(Value::as_vocab) == Some(v::OK);
        match (ok, r.get(2).and_then(Value::as_i64)) {
            (true, Some(x)) => Ok(x != 0),
            _ => Err(DeviceError::Refused(fail_reason(&r))),
        }
    }

    /// Closes the ports.
    pub fn close(&self) -> Result<()> {
        self.command.close_blocking().map_err(comm("close"))?;
        self.state.close_blocking().map_err(comm("close"))
    }

    fn axis(&self, j: usize) -> Result<usize> {
        if j >= self.names.len() {
            return Err(DeviceError::OutOfRange { what: "axis", index: j, count: self.names.len() });
        }
        Ok(j)
    }

    fn set(&self, items: Vec<Value>) -> Result<()> {
        let mut req = vec![Value::Vocab(v::SET)];
        req.extend(items);
        let r = self.rpc(&Bottle::from_values(req))?;
        if is_ok(&r) {
            Ok(())
        } else {
            Err(DeviceError::Refused(fail_reason(&r)))
        }
    }

    /// A getter's values (the items between the echo and the stamp).
    fn get(&self, items: Vec<Value>) -> Result<Vec<Value>> {
        let mut req = vec![Value::Vocab(v::GET)];
        req.extend(items);
        let r = self.rpc(&Bottle::from_values(req))?;
        if !is_ok_last(&r) {
            return Err(DeviceError::Refused(fail_reason(&r)));
        }
        let items = r.items();
        let end = items.iter().rposition(|x| x.as_vocab() == Some(v::TIMESTAMP)).unwrap_or(items.len() - 1);
        let start = if items.first().and_then(Value::as_vocab) == Some(v::IS) { 2 } else { 0 };
        Ok(items[start.min(end)..end].to_vec())
    }

    fn get_f64(&self, items: Vec<Value>) -> Result<f64> {
        self.get(items)?
            .first()
            .and_then(Value::as_f64)
            .ok_or_else(|| DeviceError::Communication("expected a number in the reply".into()))
    }

    fn stream(&mut self, kind: CommandKind, joint: Option<usize>, values: &[f64]) -> Result<()> {
        check_finite("reference", values)?;
        self.cmd.kind = Some(kind);
        self.cmd.joints.clear();
        self.cmd.values.clear();
        match joint {
            Some(j) => {
                self.cmd.all = false;
                self.cmd.joints.push(j);
                self.cmd.values.push(values[0] * self.wire_scale(kind, j));
            }
            None => {
                self.cmd.all = true;
                for (j, x) in values.iter().enumerate() {
                    self.cmd.values.push(x * self.wire_scale(kind, j));
                }
            }
        }
        self.cmd.encode(&mut self.cmd_buf).map_err(|e| DeviceError::Communication(e.to_string()))?;
        if let Some(d) = &mut self.deferred {
            let start = d.buf.len();
            d.buf.extend_from_slice(&self.cmd_buf);
            d.spans.push((start..d.buf.len(), self.basis));
            return Ok(());
        }
        if self.basis.is_valid() {
            // Real servers ignore the envelope; ours measure how late the command is.
            self.command.write_stamped(&self.cmd_buf, self.basis).map_err(comm("command:o"))
        } else {
            self.command.write_encoded(&self.cmd_buf, None).map_err(comm("command:o"))
        }
    }

    /// Stamps the streamed commands sent from now on with the stamp of the state they are
    /// computed from (`Stamp::NONE`: unstamped, as YARP's client sends them). Our servers
    /// then count how many ticks late each is applied (`HostStatus::command_lateness`).
    pub fn set_command_basis(&mut self, stamp: Stamp) {
        self.basis = stamp;
    }

    /// Keeps the streamed commands (torque, velocity and position-direct references) for a
    /// `stepWithCommands` exchange ([`crate::proto::lockstep`]) instead of writing them to
    /// `command:o`; [`RemoteControlBoard::send_deferred`] writes them the standard way.
    /// Turning it off writes what is kept.
    pub fn defer_commands(&mut self, on: bool) -> Result<()> {
        match (on, self.deferred.is_some()) {
            (true, false) => {
                self.deferred = Some(Deferred {
                    buf: Vec::with_capacity(4 * self.cmd_buf.capacity()),
                    spans: Vec::with_capacity(8),
                })
            }
            (false, true) => {
                self.send_deferred()?;
                self.deferred = None;
            }
            _ => {}
        }
        Ok(())
    }

    /// The commands kept since the last [`RemoteControlBoard::clear_deferred`]: each one's
    /// encoded Bottle and the stamp it was computed from, in the order they were set.
    pub fn deferred(&self) -> impl ExactSizeIterator<Item = (&[u8], Stamp)> + '_ {
        let d = self.deferred.as_ref();
        let spans = d.map_or(&[][..], |d| &d.spans[..]);
        spans.iter().map(move |(r, s)| (&d.expect("spans come from it").buf[r.clone()], *s))
    }

    /// Forgets the kept commands (once an exchange has carried them).
    pub fn clear_deferred(&mut self) {
        if let Some(d) = &mut self.deferred {
            d.buf.clear();
            d.spans.clear();
        }
    }

    /// Writes the kept commands to `command:o`, as they would have gone without deferral.
    pub fn send_deferred(&mut self) -> Result<()> {
        let Some(d) = &self.deferred else { return Ok(()) };
        for (r, stamp) in &d.spans {
            let bytes = &d.buf[r.clone()];
            if stamp.is_valid() {
                self.command.write_stamped(bytes, *stamp).map_err(comm("command:o"))?;
            } else {
                self.command.write_encoded(bytes, None).map_err(comm("command:o"))?;
            }
        }
        self.clear_deferred();
        Ok(())
    }

    /// The server's `command:i`, where this board's streamed commands go.
    pub fn command_target(&self) -> &str {
        &self.remote_ports.0
    }

    /// The name the commands come from (our `command:o`): the server's watchdog and lease
    /// know the client by it.
    pub fn command_sender(&self) -> &str {
        self.command.name()
    }

    /// The server's `stateExt:o`.
    pub fn state_source(&self) -> &str {
        &self.remote_ports.1
    }

    /// Takes a state message that came another way than the stream (a `stepWithCommands`
    /// reply): the `jointData` bytes as `stateExt:o` publishes them, and their stamp. It
    /// counts as arrived now.
    pub fn accept_state(&self, bytes: &[u8], stamp: Stamp) -> Result<()> {
        let mut c = self.cache.lock().unwrap_or_else(|p| p.into_inner());
        self.take_state(&mut c, bytes, stamp, Instant::now())
    }

    /// Stops the state stream (states then come only through
    /// [`RemoteControlBoard::accept_state`]): the server's `stateExt:o` is disconnected from
    /// our `stateExt:i`, and is not asked again after an outage.
    pub fn detach_state_stream(&mut self) -> Result<()> {
        if self.detached {
            return Ok(());
        }
        self.detached = true;
        let (net, from, to) = (self.net.clone(), self.remote_ports.1.clone(), self.state.name().to_string());
        yarp_lite::runtime::block_on(async move { yarp_lite::port::disconnect(&net, &from, &to).await })
            .map_err(|e| DeviceError::Communication(e.to_string()))?
            .map_err(comm("disconnect stateExt:o"))?;
        // What the stream brought before the disconnect is older than what comes next.
        while self.state.try_read().is_some() {}
        Ok(())
    }

    /// Takes the state from `port` instead of the server's `stateExt:o`: its monitor twin
    /// (`proto::status::monitor_port`, the same messages at a display's rate), for a reader
    /// that shows the newest state. Subscribed at once unless the stream is detached.
    pub fn set_state_source(&mut self, port: &str) -> Result<()> {
        let attached = !self.detached;
        self.detach_state_stream()?;
        self.remote_ports.1 = port.to_string();
        if attached {
            self.attach_state_stream()?;
        }
        Ok(())
    }

    /// Subscribes to the state stream again after [`RemoteControlBoard::detach_state_stream`].
    pub fn attach_state_stream(&mut self) -> Result<()> {
        if !self.detached {
            return Ok(());
        }
        self.detached = false;
        self.subscribe(self.carriers.1)
    }

    fn wire_scale(&self, kind: CommandKind, j: usize) -> f64 {
        match kind {
            CommandKind::Torque => 1.0,
            _ => self.scale[j],
        }
    }

    fn state_into(&self, f: usize, out: &mut [f64], scaled: bool) -> Result<Stamp> {
        check_axes("output", out.len(), self.names.len())?;
        let c = self.fresh()?;
        let (vals, valid) = &c.jd.floats[f];
        if !valid {
            return Err(DeviceError::NotImplemented("the board marks this quantity invalid"));
        }
        for (j, (o, x)) in out.iter_mut().zip(vals).enumerate() {
            *o = if scaled { x / self.scale[j] } else { *x };
        }
        Ok(c.stamp)
    }
}

fn is_ok_last(b: &Bottle) -> bool {
    b.items().last().and_then(Value::as_vocab) == Some(v::OK)
}

impl RemoteControlBoard {
    /// The registry factory of the `remote_controlboard` driver (parameters:
    /// [`RemoteParams`]; the name server from the environment, as YARP's tools find it).
    pub fn factory(c: &DeviceConfig) -> Result<Box<dyn Device>> {
        let (p, net) = super::factory_setup::<RemoteParams>(c, "remote_controlboard")?;
        Ok(Box::new(RemoteControlBoard::connect(&net, p)?))
    }
}

crate::impl_device!(
    RemoteControlBoard,
    "remote_controlboard",
    [
        axis_info,
        encoders,
        control_modes,
        torque_control,
        position_control,
        position_direct,
        velocity_control,
        control_limits,
        pid_control,
        motor_parameters,
        interaction_modes,
        impedance
    ]
);
