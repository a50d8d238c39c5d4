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
    ControlMode, Estimate, ImuReading, JointSelector, SensorKind, Stamped, Time, WbiError, WholeBodyActuators,
    WholeBodyRobot, WholeBodySensors, WholeBodyStates,
};
use wbi::spatial::{Force, Se3, V3};
use wbi::Model;

use crate::error::DeviceError;
use crate::interfaces::*;
use crate::nwc::{RemoteControlBoard, RemoteSensors};
use crate::proto::clock::ClockRequest;
use crate::registry::Device;

/// Where the base state comes from.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BaseSource {
    /// Leg kinematics with the contact foot (the only source on a real robot).
    Estimated(BaseEstimatorConfig),
    /// The simulator's ground truth, read from a local simulation through
    /// [`WholeBody::set_ground_truth`]: for comparing estimators and controllers, never
    /// available on a real robot.
    GroundTruth,
}

/// How joint velocities are obtained.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum VelocityFilter {
    /// The boards' own velocity estimates.
    Device,
    /// Encoder differences over the stamps' times, low-passed at `cutoff_hz`.
    LowPass {
        /// Cutoff frequency (Hz).
        cutoff_hz: f64,
    },
}

/// What a [`WholeBody`] is built with.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
pub struct WholeBodyConfig {
    /// The base state's source.
    pub base: BaseSource,
    /// Joint velocities.
    pub velocity: VelocityFilter,
    /// World pose of the first foot's sole at start (default: the identity, the sole on the
    /// floor at the world origin).
    #[serde(default)]
    pub world_sole: Option<[f64; 7]>,
}

impl Default for WholeBodyConfig {
    fn default() -> Self {
        WholeBodyConfig {
            base: BaseSource::Estimated(BaseEstimatorConfig::default()),
            velocity: VelocityFilter::Device,
            world_sole: None,
        }
    }
}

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
    /// The stamp of the first board; `consistent` tells whether every board had the same count.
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
    refs: Vec<Vec<f64>>,
    clock: Option<yarp_lite::RpcClient>,
    step_size: Option<f64>,
    local_step: Option<f64>,
    /// The stamp count the next update must reach (after a step of a remote clock).
    expect: Option<i32>,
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
            refs,
            clock: None,
            step_size: None,
            local_step,
            expect: None,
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
    pub fn use_remote_clock(&mut self, net: &yarp_lite::Network, clock_rpc: &str, local: &str) -> Result<(), WbiError> {
        let mut c = yarp_lite::RpcClient::connect_as(net, clock_rpc, local)
            .map_err(|e| WbiError::Communication(e.to_string()))?;
        let r = c.call(&ClockRequest::GetStepSize.to_bottle()).map_err(|e| WbiError::Communication(e.to_string()))?;
        let dt = r.get(0).and_then(yarp_lite::Value::as_f64).filter(|d| d.is_finite() && *d > 0.0);
        self.step_size = Some(dt.ok_or_else(|| WbiError::Communication(format!("getStepSize answered {r}")))?);
        self.clock = Some(c);
        Ok(())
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
                    let s = enc.encoders(q).map_err(dev_err)?;
                    enc.encoder_speeds(qd).map_err(dev_err)?;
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
        for (s, &(di, i)) in self.ft_map.iter().enumerate().filter_map(|(s, m)| m.as_ref().map(|m| (s, m))) {
            let d = if di < self.boards.len() { &self.boards[di] } else { &self.sensors[di - self.boards.len()] };
            let mut w = [0.0; 6];
            d.ft_sensors().ok_or(WbiError::NotImplemented("F/T sensors"))?.ft_measure(i, &mut w).map_err(dev_err)?;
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
        Ok(&self.snap)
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

    fn commit(&mut self) -> Result<(), WbiError> {
        let t = self.timeout;
        self.flush(t)
    }

    /// A remote clock: `stepSimulationAndWait(ticks)`, then the next update waits for that
    /// tick's state. A single local simulation: steps it.
    fn step_clock(&mut self, ticks: u32) -> Result<(), WbiError> {
        if let Some(c) = &mut self.clock {
            c.call(&ClockRequest::StepAndWait(ticks).to_bottle())
                .map_err(|e| WbiError::Communication(e.to_string()))?;
            let last = self.snap.stamp;
            if last.is_valid() {
                self.expect = Some(last.count.wrapping_add(ticks as i32));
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
        let last = self.snap.stamp;
        if !last.is_valid() {
            return Err(WbiError::NotReady("no state read yet".into()));
        }
        self.expect = Some(last.count.wrapping_add(1));
        Ok(())
    }
}
