//! The Whole-Body Interface over devices: [`WholeBody`] implements `wbi`'s
//! [`WholeBodyStates`], [`WholeBodyActuators`] and [`WholeBodySensors`] over any set of
//! control boards and sensors, local (the simulator in-process) or remote (YARP control
//! boards and sensor servers, ours or real), behind the same code:
//!
//! - WBI joints are mapped to (board, axis) by name; F/T sensors to (device, sensor) by name.
//! - [`WholeBody::update`] is the one call that reads everything and makes a stamped
//!   snapshot; the trait getters answer from it. Over the network in lockstep,
//!   [`WholeBody::wait_for_tick`] first waits until every board has published the tick.
//! - [`WholeBodyActuators::set_references`] sends every board's references at once (one
//!   message per board when all its axes are in one streaming mode), and
//!   [`WholeBody::flush`] waits until the servers have queued them: commands reach every
//!   part in the same control tick.
//! - The base pose and velocity come from [`wbi::estimation::BaseEstimator`] (leg kinematics
//!   with the contact foot, switched on the feet's F/T sensors), or, for comparison, from a
//!   simulator's ground truth ([`BaseSource::GroundTruth`], local simulations only).
//! - Joint velocities: the boards' own estimates ([`VelocityFilter::Device`], the default:
//!   iCub's boards estimate them in firmware), or encoder differences through a first-order
//!   low-pass ([`VelocityFilter::LowPass`]).
//! - Contact wrenches at the feet ([`WholeBody::contact_wrenches`]): from the foot F/T
//!   sensors, what the floor exerts on the robot, world-aligned axes at each sole frame's
//!   origin, force first.

use std::time::Duration;

use nalgebra::{DVector, Vector6};
use wbi::dynamics::State;
use wbi::estimation::{BaseEstimator, BaseEstimatorConfig, LowPass};
use wbi::interface::{
    ControlMode, Estimate, ImuReading, JointSelector, SensorKind, Stamped, WbiError, WholeBodyActuators,
    WholeBodyRobot, WholeBodySensors, WholeBodyStates,
};
use wbi::spatial::{Force, Se3, V3};
use wbi::{Model, Time};

use crate::device::Device;
use crate::error::DeviceError;
use crate::interfaces::*;
use crate::nwc::{Network, RemoteClock, RemoteControlBoard, RemoteSensors};
use crate::proto::lockstep;

mod barrier;
mod config;
mod remote;

pub use config::{Barrier, BaseSource, VelocityFilter, WholeBodyConfig};
pub use remote::{measured_other_joints, remote_icub, ICUB_FOOT_FT, ICUB_PARTS};

/// A board or sensor server whose state a `stepWithCommands` reply carries.
#[derive(Clone, Copy, Debug)]
enum StateOf {
    Board(usize),
    Sensor(usize),
}

/// The reusable buffers of the `stepWithCommands` exchange.
struct Exchange {
    req: Vec<u8>,
    reply: Vec<u8>,
    spans: lockstep::ReplySpans,
    /// What each state of the reply goes to, and that port's name.
    states: Vec<(StateOf, String)>,
    /// When the last reply came.
    last: std::time::Instant,
}

/// An exchange's state older than this is refreshed (`stepWithCommands 0`) by the next
/// update: with the streams detached nothing else renews it, and another client may have
/// stepped the clock meanwhile.
const EXCHANGE_REFRESH: Duration = Duration::from_millis(20);

/// One consistent reading of the whole robot.
#[derive(Clone, Debug)]
pub struct Snapshot {
    /// Joint positions, velocities (per the filter) and torques, WBI order.
    pub q: DVector<f64>,
    /// Joint velocities.
    pub qd: DVector<f64>,
    /// Joint torques (measured or estimated by the boards).
    pub tau: DVector<f64>,
    /// The full state (base pose and MIXED velocity included), for the model.
    pub state: State,
    /// F/T measurements, one per model sensor (their frames and directions).
    pub ft: Vec<Force>,
    /// The stamp of the first board; `consistent` tells whether every board and F/T sensor
    /// had the same count (the readings are all of one tick).
    pub stamp: Stamp,
    /// Whether every board's stamp had the same count.
    pub consistent: bool,
}

/// The Whole-Body Interface over a set of devices.
pub struct WholeBody {
    model: Model,
    boards: Vec<Box<dyn Device>>,
    sensors: Vec<Box<dyn Device>>,
    /// Per WBI joint: (board, axis).
    joints: Vec<(usize, usize)>,
    /// Per board: the WBI joint of each axis (`None` if the WBI does not use it).
    axes_of: Vec<Vec<Option<usize>>>,
    /// Per model F/T sensor: (device among boards then sensors, sensor index), if served.
    ft_map: Vec<Option<(usize, usize)>>,
    /// The IMU the base estimator fuses: (device among boards then sensors, IMU index).
    imu_map: Option<(usize, usize)>,
    cfg: WholeBodyConfig,
    estimator: Option<BaseEstimator>,
    truth: Option<(Se3, Vector6<f64>)>,
    lowpass: LowPass,
    prev: Option<(Vec<f64>, f64)>,
    snap: Snapshot,
    /// The modes the boards report (newest state).
    modes: Vec<ControlMode>,
    /// The modes set through this interface: references are sent for these (the reported
    /// ones lag a tick behind a mode change over the network).
    commanded: Vec<Option<ControlMode>>,
    scratch: Vec<Vec<f64>>,
    mode_scratch: Vec<Vec<BoardMode>>,
    /// Per board axis, the wire units per SI unit (degrees for revolute joints), for
    /// [`WholeBodyConfig::wire_rounding`].
    wire_scale: Vec<Vec<f64>>,
    refs: Vec<Vec<f64>>,
    clock: Option<RemoteClock>,
    exchange: Option<Exchange>,
    step_size: Option<f64>,
    local_step: Option<f64>,
    /// The stamp count the next update must reach (after a step of a remote clock).
    expect: Option<i32>,
    /// The simulated time the next update must reach, where the server's stamps carry the
    /// clock's time (waited on instead of [`Self::expect`]'s count).
    expect_time: Option<f64>,
    /// Whether the remote clock's server stamps its states with the clock's time (decided
    /// when it is connected): then the standard barrier waits on time, which a server
    /// publishing on a period of its own (not once a tick, as gazebo's) also satisfies.
    time_stamps: bool,
    /// Updates whose readings came from different ticks.
    mixed_updates: u64,
    timeout: Duration,
}

fn dev_err(e: DeviceError) -> WbiError {
    match e {
        DeviceError::NotReady(s) => WbiError::NotReady(s),
        DeviceError::Stale { .. } => WbiError::NotReady(e.to_string()),
        DeviceError::Communication(s) => WbiError::Communication(s),
        DeviceError::NotFinite { what, axis } => WbiError::OutOfBounds {
            what: format!("{what} of axis {axis}"),
            value: f64::NAN,
            min: f64::MIN,
            max: f64::MAX,
        },
        e => WbiError::Communication(e.to_string()),
    }
}

fn pose_from(x: &[f64; 7]) -> Se3 {
    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(x[3], x[4], x[5], x[6]));
    Se3::new(q.to_rotation_matrix().into_inner(), V3::new(x[0], x[1], x[2]))
}

impl WholeBody {
    /// Builds the interface for `model`'s joints over `boards` (control boards, in any
    /// order; their axes are found by name) and `sensors` (devices with F/T sensors or IMUs;
    /// the boards' own sensors are found too).
    pub fn new(
        model: Model,
        boards: Vec<Box<dyn Device>>,
        sensors: Vec<Box<dyn Device>>,
        cfg: WholeBodyConfig,
    ) -> Result<WholeBody, WbiError> {
        let mut joints = Vec::with_capacity(model.n_joints());
        let mut axes_of: Vec<Vec<Option<usize>>> = Vec::new();
        for b in &boards {
            let info = b.axis_info().ok_or(WbiError::NotImplemented("a board without axes"))?;
            axes_of.push(vec![None; info.axes()]);
        }
        for (k, j) in model.joints.iter().enumerate() {
            let found = boards.iter().enumerate().find_map(|(bi, b)| {
                let info = b.axis_info()?;
                info.axis_index(&j.name).ok().map(|a| (bi, a))
            });
            let (bi, a) =
                found.ok_or_else(|| WbiError::UnknownJoint(format!("{} is on none of the boards", j.name)))?;
            axes_of[bi][a] = Some(k);
            joints.push((bi, a));
        }
        let mut ft_map = Vec::with_capacity(model.ft_sensors.len());
        for s in &model.ft_sensors {
            let found = boards.iter().chain(sensors.iter()).enumerate().find_map(|(di, d)| {
                let f = d.ft_sensors()?;
                (0..f.ft_sensor_count()).find(|&i| f.ft_sensor_name(i).ok() == Some(s.name.as_str())).map(|i| (di, i))
            });
            ft_map.push(found);
        }
        // The base estimator needs its feet's sensors; others may be absent (reported missing).
        if let BaseSource::Estimated(c) = &cfg.base {
            for name in &c.foot_sensors {
                let k = model.ft_sensors.iter().position(|s| &s.name == name);
                if k.is_none_or(|k| ft_map[k].is_none()) {
                    return Err(WbiError::UnknownSensor(format!(
                        "F/T sensor {name} (the base estimator needs it) is on no device"
                    )));
                }
            }
        }
        let imu_map = match &cfg.base {
            BaseSource::Estimated(BaseEstimatorConfig { imu: Some(f), .. }) => {
                let found = boards.iter().chain(sensors.iter()).enumerate().find_map(|(di, d)| {
                    let s = d.inertial_sensors()?;
                    (0..s.imu_count()).find(|&i| s.imu_name(i).ok() == Some(f.sensor.as_str())).map(|i| (di, i))
                });
                Some(found.ok_or_else(|| WbiError::UnknownSensor(format!("IMU {} is on no device", f.sensor)))?)
            }
            _ => None,
        };
        let world_sole = cfg.world_sole.as_ref().map(pose_from).unwrap_or(Se3::IDENTITY);
        let estimator = match &cfg.base {
            BaseSource::Estimated(c) if model.base_dofs() == 6 => {
                Some(BaseEstimator::new(&model, c.clone(), world_sole)?)
            }
            _ => None,
        };
        let n = model.n_joints();
        let mut boards = boards;
        let local_step = match boards.as_mut_slice() {
            [b] => b.simulation().map(|s| s.step_size()),
            _ => None,
        };
        // Per board: positions, velocities and torques, one after the other.
        let scratch = boards.iter().map(|b| vec![0.0; 3 * b.axis_info().map_or(0, |i| i.axes())]).collect();
        let refs = boards.iter().map(|b| vec![0.0; b.axis_info().map_or(0, |i| i.axes())]).collect();
        let mode_scratch =
            boards.iter().map(|b| vec![BoardMode::Unknown; b.axis_info().map_or(0, |i| i.axes())]).collect();
        let mut wire_scale = Vec::with_capacity(boards.len());
        for b in &boards {
            let info = b.axis_info().ok_or(WbiError::NotImplemented("a board without axes"))?;
            wire_scale.push(
                (0..info.axes())
                    .map(|a| info.joint_type(a).map(|t| t.wire_scale()))
                    .collect::<Result<Vec<f64>, _>>()
                    .map_err(dev_err)?,
            );
        }
        let cutoff = match cfg.velocity {
            VelocityFilter::LowPass { cutoff_hz } if cutoff_hz.is_finite() && cutoff_hz > 0.0 => cutoff_hz,
            VelocityFilter::LowPass { cutoff_hz } => {
                return Err(WbiError::OutOfBounds {
                    what: "cutoff_hz".into(),
                    value: cutoff_hz,
                    min: 0.0,
                    max: f64::INFINITY,
                })
            }
            VelocityFilter::Device => f64::INFINITY,
        };
        Ok(WholeBody {
            snap: Snapshot {
                q: DVector::zeros(n),
                qd: DVector::zeros(n),
                tau: DVector::zeros(n),
                state: State::zeros(&model),
                ft: vec![Force::ZERO; model.ft_sensors.len()],
                stamp: Stamp::NONE,
                consistent: false,
            },
            lowpass: LowPass::new(n, cutoff),
            prev: None,
            modes: vec![ControlMode::Idle; n],
            commanded: vec![None; n],
            scratch,
            mode_scratch,
            wire_scale,
            refs,
            clock: None,
            exchange: None,
            step_size: None,
            local_step,
            expect: None,
            expect_time: None,
            time_stamps: false,
            mixed_updates: 0,
            timeout: Duration::from_secs(5),
            estimator,
            truth: None,
            model,
            boards,
            sensors,
            joints,
            axes_of,
            ft_map,
            imu_map,
            cfg,
        })
    }

    /// Steps a remote simulation's clock (gazebo-yarp-plugins' `ClockServer` at
    /// `clock_rpc`, e.g. `/clock/rpc`) in [`WholeBodyRobot::step_clock`]; asks it its step.
    /// Uses the one-round-trip [`Barrier::Exchange`] when the server has it.
    pub fn use_remote_clock(&mut self, net: &Network, clock_rpc: &str, local: &str) -> Result<(), WbiError> {
        self.use_remote_clock_with(net, clock_rpc, local, Barrier::Exchange)
    }

    /// [`WholeBody::use_remote_clock`] with the barrier chosen.
    pub fn use_remote_clock_with(
        &mut self,
        net: &Network,
        clock_rpc: &str,
        local: &str,
        barrier: Barrier,
    ) -> Result<(), WbiError> {
        let mut c = RemoteClock::connect(net, clock_rpc, local).map_err(dev_err)?;
        let step = c.step_size();
        self.step_size = Some(step);
        // Do the boards' stamps carry the clock's time? Compared while nothing steps: the
        // newest state of a paused simulation is stamped with the time the clock reports.
        let t = c.time().map_err(dev_err)?;
        self.time_stamps =
            self.remote_stamps().is_some_and(|ts| !ts.is_empty() && ts.iter().all(|&x| (x - t).abs() <= 0.5 * step));
        self.clock = Some(c);
        self.set_barrier(barrier)
    }

    /// Whether the standard barrier waits on the stamps' time (the server stamps its states
    /// with its clock's time) rather than on their count.
    pub fn waits_on_time(&self) -> bool {
        self.time_stamps
    }

    /// Overrides what [`WholeBody::use_remote_clock`] decided: wait on the stamps' time
    /// (`true`) or on their count (`false`, for servers whose stamps carry another clock).
    pub fn set_waits_on_time(&mut self, on: bool) {
        self.time_stamps = on;
    }

    /// Switches the barrier of the remote clock's steps. [`Barrier::Exchange`] asks the
    /// server once (`stepWithCommands 0`): if it answers, the boards keep their streamed
    /// commands for the exchanges and the state streams are detached (the replies carry the
    /// state); if not, the streams stay and the barrier is [`Barrier::Streams`].
    pub fn set_barrier(&mut self, barrier: Barrier) -> Result<(), WbiError> {
        if barrier == Barrier::Exchange && self.exchange.is_some() {
            return Ok(());
        }
        let mut states = Vec::new();
        for (bi, b) in self.boards.iter().enumerate() {
            if let Some(r) = b.as_any().downcast_ref::<RemoteControlBoard>() {
                states.push((StateOf::Board(bi), r.state_source().to_string()));
            }
        }
        for (si, b) in self.sensors.iter().enumerate() {
            if let Some(r) = b.as_any().downcast_ref::<RemoteSensors>() {
                states.push((StateOf::Sensor(si), r.state_source().to_string()));
            }
        }
        if barrier == Barrier::Streams || self.clock.is_none() || states.is_empty() {
            if self.exchange.take().is_some() {
                // Back to the streams: the kept commands go out, the state streams come back.
                for b in &mut self.boards {
                    if let Some(r) = b.as_any_mut().downcast_mut::<RemoteControlBoard>() {
                        r.defer_commands(false).map_err(dev_err)?;
                        r.attach_state_stream().map_err(dev_err)?;
                    }
                }
                for b in &mut self.sensors {
                    if let Some(r) = b.as_any_mut().downcast_mut::<RemoteSensors>() {
                        r.attach_stream().map_err(dev_err)?;
                    }
                }
            }
            return Ok(());
        }
        let mut x = Exchange {
            req: Vec::with_capacity(4096),
            reply: Vec::with_capacity(16 << 10),
            spans: lockstep::ReplySpans::default(),
            states,
            last: std::time::Instant::now(),
        };
        let clock = self.clock.as_mut().expect("checked");
        let names = x.states.iter().map(|(_, n)| n.as_str());
        if !clock.has_exchange(names, &mut x.req, &mut x.reply, &mut x.spans).map_err(dev_err)? {
            // Any other ClockServer: the standard barrier.
            return Ok(());
        }
        for b in &mut self.boards {
            if let Some(r) = b.as_any_mut().downcast_mut::<RemoteControlBoard>() {
                r.defer_commands(true).map_err(dev_err)?;
                r.detach_state_stream().map_err(dev_err)?;
            }
        }
        for b in &mut self.sensors {
            if let Some(r) = b.as_any_mut().downcast_mut::<RemoteSensors>() {
                r.detach_stream().map_err(dev_err)?;
            }
        }
        self.exchange = Some(x);
        self.accept_exchange_states()
    }

    /// The barrier in use.
    pub fn barrier(&self) -> Barrier {
        if self.exchange.is_some() {
            Barrier::Exchange
        } else {
            Barrier::Streams
        }
    }

    /// Hands the states of the last exchange's reply to their boards and sensor servers.
    fn accept_exchange_states(&mut self) -> Result<(), WbiError> {
        let Some(x) = &self.exchange else { return Ok(()) };
        if x.spans.states.len() != x.states.len() {
            return Err(WbiError::Communication(format!(
                "stepWithCommands returned {} states for {} ports",
                x.spans.states.len(),
                x.states.len()
            )));
        }
        let stamp = Stamp::new(x.spans.count, x.spans.time);
        for ((to, _), r) in x.states.iter().zip(&x.spans.states) {
            let bytes = &x.reply[r.clone()];
            match *to {
                StateOf::Board(bi) => {
                    let b = self.boards[bi].as_any().downcast_ref::<RemoteControlBoard>().expect("a remote board");
                    b.accept_state(bytes, stamp).map_err(dev_err)?;
                }
                StateOf::Sensor(si) => {
                    let s = self.sensors[si].as_any().downcast_ref::<RemoteSensors>().expect("a remote sensor");
                    s.accept_measurement(bytes, stamp).map_err(dev_err)?;
                }
            }
        }
        Ok(())
    }

    /// One `stepWithCommands` exchange: every board's kept commands, `ticks` steps, and the
    /// last tick's state into the boards and sensor servers.
    fn exchange_step(&mut self, ticks: u32) -> Result<(), WbiError> {
        let (Some(x), Some(clock)) = (&mut self.exchange, &mut self.clock) else {
            return Err(WbiError::NotReady("no exchange barrier".into()));
        };
        let remotes = || {
            self.boards.iter().filter_map(|b| b.as_any().downcast_ref::<RemoteControlBoard>()).flat_map(|r| {
                r.deferred().map(move |(bytes, stamp)| (r.command_target(), r.command_sender(), stamp.count, bytes))
            })
        };
        let n = remotes().count();
        lockstep::encode_request(
            &mut x.req,
            ticks,
            ExactLen(remotes(), n),
            x.states.iter().map(|(_, name)| name.as_str()),
        );
        clock.exchange(&x.req, &mut x.reply, &mut x.spans).map_err(dev_err)?;
        for b in &mut self.boards {
            if let Some(r) = b.as_any_mut().downcast_mut::<RemoteControlBoard>() {
                r.clear_deferred();
            }
        }
        self.expect = None;
        self.expect_time = None;
        x.last = std::time::Instant::now();
        self.accept_exchange_states()
    }

    /// The last snapshot.
    pub fn snapshot(&self) -> &Snapshot {
        &self.snap
    }

    /// The boards (e.g. to step a local simulation: `boards_mut()[0].simulation()`).
    pub fn boards_mut(&mut self) -> &mut [Box<dyn Device>] {
        &mut self.boards
    }

    /// Sets the ground truth the [`BaseSource::GroundTruth`] source returns (base pose and
    /// MIXED velocity), for the next [`WholeBody::update`].
    pub fn set_ground_truth(&mut self, pose: Se3, velocity: Vector6<f64>) {
        self.truth = Some((pose, velocity));
    }

    /// Contact wrenches at the feet from the last update (see the module's convention), and
    /// which feet are in contact; empty with a ground-truth base.
    pub fn contact_wrenches(&self) -> (&[Vector6<f64>], &[bool]) {
        match &self.estimator {
            Some(e) => (e.contact_wrenches(), e.contacts()),
            None => (&[], &[]),
        }
    }

    /// The base estimator (anchor foot, switches).
    pub fn estimator(&self) -> Option<&BaseEstimator> {
        self.estimator.as_ref()
    }

    /// Waits until every remote board's server has queued the references sent so far.
    pub fn flush(&mut self, timeout: Duration) -> Result<(), WbiError> {
        for b in &mut self.boards {
            if let Some(r) = b.as_any_mut().downcast_mut::<RemoteControlBoard>() {
                r.flush(timeout).map_err(dev_err)?;
            }
        }
        Ok(())
    }

    /// Reads every board and sensor once and makes the snapshot: joints, F/T, the base. After
    /// a step of a remote clock it first waits until every remote board and sensor server has
    /// published the tick stepped to (never an older one).
    pub fn update(&mut self) -> Result<&Snapshot, WbiError> {
        if self.exchange.as_ref().is_some_and(|x| x.last.elapsed() > EXCHANGE_REFRESH) {
            self.exchange_step(0)?;
        }
        if let Some(t) = self.expect_time.take() {
            self.wait_for_time(t, self.timeout)?;
            self.expect = None;
        }
        if let Some(count) = self.expect.take() {
            self.wait_for_tick(count, self.timeout)?;
        }
        let mut first: Option<Stamp> = None;
        let mut consistent = true;
        for (bi, b) in self.boards.iter_mut().enumerate() {
            let n = self.axes_of[bi].len();
            let (q, rest) = self.scratch[bi].split_at_mut(n);
            let (qd, tau) = rest.split_at_mut(n);
            let modes = &mut self.mode_scratch[bi];
            // A remote board: everything from its one newest message. Otherwise, the traits.
            let s = match b.as_any_mut().downcast_mut::<RemoteControlBoard>() {
                Some(r) => {
                    let s = r.read_consistent(q, qd, tau, modes).map_err(dev_err)?;
                    // The references computed from this reading say so.
                    r.set_command_basis(s);
                    s
                }
                None => {
                    let enc = b.encoders().ok_or(WbiError::NotImplemented("encoders"))?;
                    let mut s = enc.encoders(q).map_err(dev_err)?;
                    enc.encoder_speeds(qd).map_err(dev_err)?;
                    if self.cfg.wire_rounding {
                        // The stamp and readings as a network reader would get them (the
                        // rounding is one the round trip leaves where it is).
                        s = s.as_carried();
                        for ((x, v), &k) in q.iter_mut().zip(qd.iter_mut()).zip(&self.wire_scale[bi]) {
                            if k != 1.0 {
                                *x = (*x * k) / k;
                                *v = (*v * k) / k;
                            }
                        }
                    }
                    if let Some(tc) = b.torque_control() {
                        let _ = tc.torques(tau);
                    }
                    if let Some(cm) = b.control_modes() {
                        cm.board_modes(modes).map_err(dev_err)?;
                    }
                    s
                }
            };
            match first {
                None => first = Some(s),
                Some(f) => consistent &= f.count == s.count,
            }
            for (a, k) in self.axes_of[bi].iter().enumerate() {
                if let Some(k) = *k {
                    self.snap.q[k] = q[a];
                    if self.cfg.velocity == VelocityFilter::Device {
                        self.snap.qd[k] = qd[a];
                    }
                    self.snap.tau[k] = tau[a];
                    self.modes[k] = modes[a].control_mode().unwrap_or(ControlMode::Idle);
                }
            }
        }
        let stamp = first.unwrap_or(Stamp::NONE);
        if let VelocityFilter::LowPass { .. } = self.cfg.velocity {
            match &mut self.prev {
                Some((q0, t0)) if stamp.time > *t0 => {
                    let dt = stamp.time - *t0;
                    for ((v, q), q0) in self.snap.qd.iter_mut().zip(self.snap.q.iter()).zip(q0.iter_mut()) {
                        *v = (q - *q0) / dt;
                        *q0 = *q;
                    }
                    *t0 = stamp.time;
                    self.lowpass.apply(self.snap.qd.as_mut_slice(), dt);
                }
                Some(_) => {}
                None => self.prev = Some((self.snap.q.as_slice().to_vec(), stamp.time)),
            }
        }
        // The tick of the first reading that is not the boards' (an F/T sensor's), if any.
        let mut other_tick: Option<(i32, usize)> = None;
        for (s, &(di, i)) in self.ft_map.iter().enumerate().filter_map(|(s, m)| m.as_ref().map(|m| (s, m))) {
            let d = if di < self.boards.len() { &self.boards[di] } else { &self.sensors[di - self.boards.len()] };
            let mut w = [0.0; 6];
            let st = d
                .ft_sensors()
                .ok_or(WbiError::NotImplemented("F/T sensors"))?
                .ft_measure(i, &mut w)
                .map_err(dev_err)?;
            // Another tick: over half a step away in time where the step is known (devices
            // with stamps of their own count apart), else another count.
            let apart = |f: &Stamp| match self.step_size.or(self.local_step) {
                Some(dt) => (st.time - f.time).abs() > 0.5 * dt,
                None => f.count != st.count,
            };
            if let Some(f) = first.filter(|f| f.is_valid() && st.is_valid() && apart(f)) {
                consistent = false;
                other_tick.get_or_insert((st.count.wrapping_sub(f.count), s));
            }
            self.snap.ft[s] = Force::new(V3::new(w[0], w[1], w[2]), V3::new(w[3], w[4], w[5]));
        }
        self.snap.state.joint_pos.copy_from(&self.snap.q);
        let nb = self.model.base_dofs();
        self.snap.state.nu.rows_mut(nb, self.model.n_joints()).copy_from(&self.snap.qd);
        match (&mut self.estimator, &self.cfg.base) {
            (Some(e), _) => {
                let imu = match self.imu_map {
                    Some((di, i)) => {
                        let d = if di < self.boards.len() {
                            &self.boards[di]
                        } else {
                            &self.sensors[di - self.boards.len()]
                        };
                        let (m, _) = d
                            .inertial_sensors()
                            .ok_or(WbiError::NotImplemented("IMU"))?
                            .imu_measure(i)
                            .map_err(dev_err)?;
                        Some(nalgebra::Rotation3::from_euler_angles(m.rpy[0], m.rpy[1], m.rpy[2]).into_inner())
                    }
                    None => None,
                };
                let Snapshot { q, qd, ft, state, .. } = &mut self.snap;
                e.update_with_imu(&self.model, q.as_slice(), qd.as_slice(), ft, imu.as_ref(), state)?;
            }
            (None, BaseSource::GroundTruth) if nb == 6 => {
                let (pose, vel) = self.truth.ok_or_else(|| WbiError::NotReady("no ground truth given".into()))?;
                self.snap.state.base = pose;
                self.snap.state.nu.rows_mut(0, 6).copy_from(&vel);
            }
            _ => {}
        }
        self.snap.stamp = stamp;
        self.snap.consistent = consistent;
        if !consistent {
            // Readings of several ticks in one snapshot: counted and reported (the first,
            // then every 1000th), never passed off as one tick's.
            self.mixed_updates += 1;
            if self.mixed_updates % 1000 == 1 {
                let what = match other_tick {
                    Some((d, s)) => {
                        format!("F/T sensor {} is {d:+} ticks off the boards'", self.model.ft_sensors[s].name)
                    }
                    None => "the boards' stamps differ".to_string(),
                };
                tracing::warn!(
                    "update at stamp {}: readings from different ticks ({what}); {} such updates so far",
                    stamp.count,
                    self.mixed_updates
                );
            }
        }
        Ok(&self.snap)
    }

    /// Updates so far whose readings came from different ticks (their stamps' counts
    /// differ): in lockstep none; in real time, readings that a tick's publication did not
    /// bring together.
    pub fn mixed_updates(&self) -> u64 {
        self.mixed_updates
    }

    fn time(&self) -> Option<Time> {
        self.snap.stamp.is_valid().then_some(Time(self.snap.stamp.time))
    }
}

impl WholeBodyStates for WholeBody {
    fn available(&self) -> Vec<Estimate> {
        let mut v =
            vec![Estimate::JointPosition, Estimate::JointVelocity, Estimate::JointTorque, Estimate::ForceTorque];
        if self.model.base_dofs() == 6 {
            v.extend([Estimate::BasePose, Estimate::BaseVelocity]);
        }
        v
    }
    fn joint_positions(&mut self, out: &mut DVector<f64>) -> Result<Option<Time>, WbiError> {
        check(out, self.snap.q.len(), "joint positions")?;
        out.copy_from(&self.snap.q);
        Ok(self.time())
    }
    fn joint_velocities(&mut self, out: &mut DVector<f64>) -> Result<Option<Time>, WbiError> {
        check(out, self.snap.qd.len(), "joint velocities")?;
        out.copy_from(&self.snap.qd);
        Ok(self.time())
    }
    fn joint_torques(&mut self, out: &mut DVector<f64>) -> Result<Option<Time>, WbiError> {
        check(out, self.snap.tau.len(), "joint torques")?;
        out.copy_from(&self.snap.tau);
        Ok(self.time())
    }
    fn base_pose(&mut self) -> Result<Stamped<Se3>, WbiError> {
        Ok(Stamped { value: self.snap.state.base, time: self.time() })
    }
    fn base_velocity(&mut self) -> Result<Stamped<Vector6<f64>>, WbiError> {
        if self.model.base_dofs() != 6 {
            return Err(WbiError::NotImplemented("base velocity of a fixed base"));
        }
        Ok(Stamped { value: Vector6::from_iterator(self.snap.state.nu.rows(0, 6).iter().copied()), time: self.time() })
    }
    fn force_torque(&mut self, sensor: usize) -> Result<Stamped<Vector6<f64>>, WbiError> {
        if self.ft_map.get(sensor).is_none_or(Option::is_none) {
            return Err(WbiError::UnknownSensor(format!("F/T sensor {sensor} is not served")));
        }
        let f = &self.snap.ft[sensor];
        Ok(Stamped { value: Vector6::new(f.lin.x, f.lin.y, f.lin.z, f.ang.x, f.ang.y, f.ang.z), time: self.time() })
    }
}

/// An iterator of known length (the request's header needs the count first).
struct ExactLen<I>(I, usize);

impl<I: Iterator> Iterator for ExactLen<I> {
    type Item = I::Item;
    fn next(&mut self) -> Option<I::Item> {
        let x = self.0.next()?;
        self.1 = self.1.saturating_sub(1);
        Some(x)
    }
    fn size_hint(&self) -> (usize, Option<usize>) {
        (self.1, Some(self.1))
    }
}

impl<I: Iterator> ExactSizeIterator for ExactLen<I> {}

fn check(out: &DVector<f64>, n: usize, what: &'static str) -> Result<(), WbiError> {
    if out.len() != n {
        return Err(WbiError::Size { what, got: out.len(), expected: n });
    }
    Ok(())
}

impl WholeBodyActuators for WholeBody {
    fn set_control_mode(&mut self, joints: JointSelector, mode: ControlMode) -> Result<(), WbiError> {
        match joints {
            JointSelector::One(k) => {
                let &(bi, a) = self.joints.get(k).ok_or_else(|| WbiError::UnknownJoint(k.to_string()))?;
                let cm = self.boards[bi].control_modes().ok_or(WbiError::NotImplemented("control modes"))?;
                cm.set_control_mode(a, mode).map_err(dev_err)?;
                self.commanded[k] = Some(mode);
            }
            JointSelector::All => {
                for bi in 0..self.boards.len() {
                    let axes = self.axes_of[bi].clone();
                    let cm = self.boards[bi].control_modes().ok_or(WbiError::NotImplemented("control modes"))?;
                    if axes.iter().all(Option::is_some) {
                        cm.set_control_modes(&vec![mode; axes.len()]).map_err(dev_err)?;
                    } else {
                        for (a, k) in axes.iter().enumerate() {
                            if k.is_some() {
                                cm.set_control_mode(a, mode).map_err(dev_err)?;
                            }
                        }
                    }
                }
                self.commanded.iter_mut().for_each(|m| *m = Some(mode));
            }
        }
        Ok(())
    }

    fn control_mode(&mut self, joint: usize) -> Result<ControlMode, WbiError> {
        self.modes.get(joint).copied().ok_or_else(|| WbiError::UnknownJoint(joint.to_string()))
    }

    fn set_references(&mut self, joints: JointSelector, refs: &[f64]) -> Result<(), WbiError> {
        let modes: &Vec<ControlMode> = &self.modes;
        let mode_of = |k: usize| self.commanded[k].unwrap_or(modes[k]);
        if let Some(i) = refs.iter().position(|x| !x.is_finite()) {
            return Err(WbiError::OutOfBounds {
                what: format!("reference {i}"),
                value: refs[i],
                min: f64::MIN,
                max: f64::MAX,
            });
        }
        match joints {
            JointSelector::One(k) => {
                let &(bi, a) = self.joints.get(k).ok_or_else(|| WbiError::UnknownJoint(k.to_string()))?;
                if refs.len() != 1 {
                    return Err(WbiError::Size { what: "references", got: refs.len(), expected: 1 });
                }
                let m = mode_of(k);
                send_one(&mut *self.boards[bi], a, m, refs[0])
            }
            JointSelector::All => {
                if refs.len() != self.joints.len() {
                    return Err(WbiError::Size { what: "references", got: refs.len(), expected: self.joints.len() });
                }
                for bi in 0..self.boards.len() {
                    let axes = &self.axes_of[bi];
                    let mode = axes.iter().flatten().map(|&k| mode_of(k)).next();
                    let uniform = axes.iter().all(|k| k.is_some_and(|k| Some(mode_of(k)) == mode));
                    if let (true, Some(mode)) = (uniform, mode) {
                        // One message for the whole board.
                        let buf = &mut self.refs[bi];
                        for (a, k) in axes.iter().enumerate() {
                            buf[a] = refs[k.expect("uniform")];
                        }
                        let b = &mut *self.boards[bi];
                        let r = match mode {
                            ControlMode::Torque => b.torque_control().map(|t| t.set_ref_torques(buf)),
                            ControlMode::PositionDirect => b.position_direct().map(|p| p.set_positions(buf)),
                            ControlMode::Velocity => b.velocity_control().map(|v| v.velocity_moves(buf)),
                            ControlMode::Position => b.position_control().map(|p| p.position_moves(buf)),
                            ControlMode::Idle => Some(Ok(())),
                        };
                        r.ok_or(WbiError::NotImplemented("that control mode"))?.map_err(dev_err)?;
                    } else {
                        for (a, k) in axes.iter().enumerate() {
                            if let Some(k) = k {
                                send_one(&mut *self.boards[bi], a, mode_of(*k), refs[*k])?;
                            }
                        }
                    }
                }
                Ok(())
            }
        }
    }
}

fn send_one(b: &mut dyn Device, a: usize, mode: ControlMode, x: f64) -> Result<(), WbiError> {
    let r = match mode {
        ControlMode::Torque => b.torque_control().map(|t| t.set_ref_torque(a, x)),
        ControlMode::PositionDirect => b.position_direct().map(|p| p.set_position(a, x)),
        ControlMode::Velocity => b.velocity_control().map(|v| v.velocity_move(a, x)),
        ControlMode::Position => b.position_control().map(|p| p.position_move(a, x)),
        ControlMode::Idle => Some(Ok(())),
    };
    r.ok_or(WbiError::NotImplemented("that control mode"))?.map_err(dev_err)
}

impl WholeBodySensors for WholeBody {
    fn sensors(&self, kind: SensorKind) -> Vec<String> {
        match kind {
            SensorKind::Encoder => self.model.joints.iter().map(|j| j.name.clone()).collect(),
            SensorKind::ForceTorque => self.model.ft_sensors.iter().map(|s| s.name.clone()).collect(),
            _ => Vec::new(),
        }
    }
    fn read_encoders(&mut self, out: &mut DVector<f64>) -> Result<Option<Time>, WbiError> {
        self.joint_positions(out)
    }
    fn read_force_torque(&mut self, sensor: usize) -> Result<Stamped<Vector6<f64>>, WbiError> {
        self.force_torque(sensor)
    }
    fn read_imu(&mut self, sensor: usize) -> Result<Stamped<ImuReading>, WbiError> {
        for d in self.boards.iter().chain(self.sensors.iter()) {
            if let Some(imu) = d.inertial_sensors() {
                if sensor < imu.imu_count() {
                    let (m, s) = imu.imu_measure(sensor).map_err(dev_err)?;
                    let r = nalgebra::Rotation3::from_euler_angles(m.rpy[0], m.rpy[1], m.rpy[2]).into_inner();
                    return Ok(Stamped {
                        value: ImuReading {
                            orientation: r,
                            angular_velocity: V3::new(m.gyro[0], m.gyro[1], m.gyro[2]),
                            linear_acceleration: V3::new(m.accel[0], m.accel[1], m.accel[2]),
                        },
                        time: s.is_valid().then_some(Time(s.time)),
                    });
                }
            }
        }
        Err(WbiError::UnknownSensor(format!("IMU {sensor}")))
    }
}

impl WholeBodyRobot for WholeBody {
    fn model(&self) -> &Model {
        &self.model
    }

    fn update(&mut self) -> Result<Option<Time>, WbiError> {
        WholeBody::update(self)?;
        Ok(self.time())
    }

    /// Remote boards: the references reach the servers' queues (with the exchange barrier,
    /// the kept ones are streamed first).
    fn commit(&mut self) -> Result<(), WbiError> {
        if self.exchange.is_some() {
            for b in &mut self.boards {
                if let Some(r) = b.as_any_mut().downcast_mut::<RemoteControlBoard>() {
                    r.send_deferred().map_err(dev_err)?;
                }
            }
        }
        let t = self.timeout;
        self.flush(t)
    }

    /// With the exchange barrier: one `stepWithCommands` carrying the references and
    /// bringing back the stepped tick's state. Otherwise commit, then step.
    fn commit_and_step(&mut self, ticks: u32) -> Result<(), WbiError> {
        if self.exchange.is_some() {
            return self.exchange_step(ticks);
        }
        self.commit()?;
        self.step_clock(ticks)
    }

    /// A remote clock: `stepSimulationAndWait(ticks)` (or an exchange without commands),
    /// then the next update waits for that tick's state. A single local simulation: steps it.
    fn step_clock(&mut self, ticks: u32) -> Result<(), WbiError> {
        if self.exchange.is_some() {
            return self.exchange_step(ticks);
        }
        if let Some(c) = &mut self.clock {
            c.step_and_wait(ticks).map_err(dev_err)?;
            let last = self.snap.stamp;
            if last.is_valid() {
                self.expect = Some(last.count.wrapping_add(ticks as i32));
                if self.time_stamps {
                    self.expect_time = Some(last.time + ticks as f64 * c.step_size());
                }
            }
            return Ok(());
        }
        match self.boards.as_mut_slice() {
            [b] => {
                let sim =
                    b.simulation().ok_or(WbiError::NotImplemented("stepping a device that is not a simulation"))?;
                for _ in 0..ticks {
                    sim.step().map_err(dev_err)?;
                }
                Ok(())
            }
            _ => Err(WbiError::NotImplemented("stepping several local devices; serve them with a clock")),
        }
    }

    fn step_size(&self) -> Option<f64> {
        // A remote clock's (asked when connected), else a single local simulation's.
        self.step_size.or(self.local_step)
    }

    fn wait_next(&mut self) -> Result<(), WbiError> {
        if self.exchange.is_some() {
            return Err(WbiError::NotReady(
                "the exchange barrier detaches the state streams (lockstep only): following a robot in real time needs Barrier::Streams".into(),
            ));
        }
        let last = self.snap.stamp;
        if !last.is_valid() {
            return Err(WbiError::NotReady("no state read yet".into()));
        }
        self.expect = Some(last.count.wrapping_add(1));
        Ok(())
    }
}
