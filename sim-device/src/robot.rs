//! The simulated robot: physics, firmware, sensors and torque estimation in one loop, and
//! the `devices` traits on top.

use std::path::PathBuf;

use devices::interfaces::{
    check_axes, AxisInfo, ControlLimits, ControlModes, Encoders, Impedance, ImpedanceParams, ImuMeasure,
    InertialSensors, InteractionMode, InteractionModes, MotorParameters, MotorParams, Pid, PidControl, PidKind,
    PositionControl, PositionDirect, Simulation, SixAxisForceTorqueSensors, TorqueControl, VelocityControl,
};
use devices::{ControlMode, ControlModeVocab, DeviceError, Stamp};
use nalgebra::{DVector, Vector3};
use wbi::dynamics::{self, Data, State};
use wbi::ft::{estimate_joint_torques, ft_sensor_wrenches, FrameWrench};
use wbi::spatial::{Force, Se3};
use wbi::{Model, ModelOptions};

use crate::config::{EstimatorSource, JointConfig, SimConfig};
use crate::estimator::{perturbed, SensedEstimator};
use crate::firmware::JointFirmware;
use crate::physics::{Collisions, World, WorldOptions};
use crate::rng::Noise;
use crate::SimError;

type DResult<T> = std::result::Result<T, DeviceError>;

/// How close to a joint limit (rad) the end stop may be pushing.
const END_STOP_MARGIN: f64 = 0.01;

/// A foot of the robot, for ground-truth contact wrenches.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Foot {
    /// Left.
    Left,
    /// Right.
    Right,
}

/// The simulated iCub (or any URDF robot): advance it with [`SimRobot::step`].
pub struct SimRobot {
    config: SimConfig,
    /// The simulated robot: the URDF with the configured model errors (its truth).
    truth: Model,
    /// The URDF as given: what the estimator and the robot's users describe it with.
    nominal: Model,
    data: Data,
    /// The sensed estimator (`None`: the exact one).
    estimator: Option<SensedEstimator>,
    /// The external-wrench port's wrenches of the last step, in their frames.
    known: Vec<FrameWrench>,
    world: World,
    firmware: Vec<JointFirmware>,
    /// State after the last step, and before it.
    st: State,
    prev: State,
    nu_dot: DVector<f64>,
    tau_true: DVector<f64>,
    /// The part of `tau_true` that the joints' end stops applied in the last step.
    end_stop: DVector<f64>,
    tau_est: DVector<f64>,
    tau_cmd: Vec<f64>,
    damping: Vec<f64>,
    ft_true: Vec<Force>,
    ft_meas: Vec<Force>,
    ft_offset_estimate: Vec<Force>,
    ft_corrected: Vec<Force>,
    /// Contact wrenches of the last step, and the collider each comes from.
    contacts: Vec<FrameWrench>,
    contact_colliders: Vec<usize>,
    collider_poses: Vec<Se3>,
    body_coms: Vec<Vector3<f64>>,
    foot_colliders: [Vec<usize>; 2],
    sole_frames: [Option<usize>; 2],
    /// World poses of the sole frames at the start of the last step.
    sole_poses: [Se3; 2],
    imu_frame: Option<usize>,
    imu: ImuMeasure,
    /// Scratch for [`SimRobot::static_ft_force_error`].
    still: State,
    zero_acc: DVector<f64>,
    ft_static: Vec<Force>,
    noise: Noise,
    /// External wrenches: frame, world force and torque at the frame origin, end time.
    external: Vec<(usize, Force, f64)>,
    /// Their frames' world rotations at the start of the step.
    external_rot: Vec<nalgebra::Matrix3<f64>>,
    ticks: u64,
    time: f64,
    count: i32,
}

impl SimRobot {
    /// Builds the robot from a configuration.
    pub fn new(config: SimConfig) -> Result<SimRobot, SimError> {
        config.validate()?;
        let config = config.with_profile();
        let path: PathBuf = wbi::icub::find_model(config.urdf.as_deref(), "iCubGazeboV2_5")
            .map_err(|e| SimError::Model(e.to_string()))?;
        if !path.is_file() {
            return Err(SimError::Model(format!(
                "URDF {} not found (give a path, set ICUB_URDF, or pip install icub-models)",
                path.display()
            )));
        }
        let joints: Vec<&str> = config.joints.iter().map(String::as_str).collect();
        let mut initial = SimConfig::home_pose();
        initial.retain(|k, _| joints.contains(&k.as_str()));
        initial.extend(config.initial_positions.iter().map(|(k, v)| (k.clone(), *v)));
        for name in config.joint_params.keys() {
            if !joints.contains(&name.as_str()) {
                return Err(SimError::Config(format!("joint_params names {name}, which is not a controlled joint")));
            }
        }
        let locked: Vec<(&str, f64)> =
            initial.iter().filter(|(k, _)| !joints.contains(&k.as_str())).map(|(k, v)| (k.as_str(), *v)).collect();
        let nominal = Model::from_urdf_file(
            &path,
            &ModelOptions { joints: Some(&joints), locked: &locked, ..Default::default() },
        )
        .map_err(|e| SimError::Model(e.to_string()))?;
        let model = perturbed(&nominal, &config.estimator.model_error);
        let mut data = Data::new(&model);
        let mut st = State::zeros(&model);
        for (k, j) in model.joints.iter().enumerate() {
            let q = initial.get(&j.name).copied().unwrap_or(0.0);
            if q < j.limits.0 || q > j.limits.1 {
                return Err(SimError::Config(format!(
                    "initial position {q} of {} is outside its limits [{}, {}]",
                    j.name, j.limits.0, j.limits.1
                )));
            }
            st.joint_pos[k] = q;
        }
        let floating = !config.fixed_base;
        if floating && config.level_feet {
            level_feet(&model, &mut data, &mut st)?;
        }
        // Stand on the floor: the lowest point of the sole boxes at z = 0 (fixed base: hang
        // the robot with its soles 0.3 m above the floor).
        let urdf = urdf_rs::read_file(&path).map_err(|e| SimError::Model(e.to_string()))?;
        let lowest = lowest_box_point(&model, &mut data, &st, &urdf)?;
        let lift = if floating { config.start_height } else { config.start_height.max(0.3) };
        st.base.pos.z += lift - lowest.unwrap_or(0.0);
        let collisions =
            if config.mesh_collisions { Collisions::PrimitivesAndMeshHulls } else { Collisions::Primitives };
        let opts = WorldOptions {
            dt: config.dt,
            solver_iterations: config.solver_iterations,
            prediction_distance: config.contact_prediction_distance,
            friction: config.floor_friction,
            fixed_base: config.fixed_base,
            collisions,
        };
        let mut world = World::new(&model, &urdf, &path, &st, &opts)?;
        // Each joint's firmware, with its inertia to bound the friction slope.
        dynamics::crba(&model, &mut data, &st).map_err(|e| SimError::Model(e.to_string()))?;
        let mut firmware = Vec::with_capacity(model.n_joints());
        let mut armature = Vec::with_capacity(model.n_joints());
        for (k, j) in model.joints.iter().enumerate() {
            let c = config.joint_params.get(&j.name).copied().unwrap_or_else(|| JointConfig::default_for(&j.name));
            let vi = model.base_dofs() + k;
            let inertia = data.mass_matrix[(vi, vi)] + c.armature;
            firmware.push(JointFirmware::new(c, j.limits, st.joint_pos[k], inertia, config.dt));
            armature.push(c.armature);
        }
        world.set_armature(&model, &armature);
        let colliders_of = |link: &str| -> Vec<usize> {
            world.colliders.iter().enumerate().filter(|(_, c)| c.link == link).map(|(i, _)| i).collect()
        };
        let foot_colliders = [colliders_of("l_foot"), colliders_of("r_foot")];
        let estimator = match config.estimator.source {
            EstimatorSource::Exact => None,
            EstimatorSource::Sensed => {
                // The world is where the left sole starts, as a robot's estimator is started.
                dynamics::forward_kinematics(&model, &mut data, &st).map_err(sim_model)?;
                let f =
                    model.frame("l_sole").ok_or_else(|| SimError::Model("the sensed estimator needs l_sole".into()))?;
                let sole = dynamics::frame_pose(&model, &data, f).map_err(sim_model)?;
                let fixed = config.fixed_base.then_some(st.base);
                Some(SensedEstimator::new(&nominal, &config.estimator, sole, fixed, st.joint_pos.as_slice())?)
            }
        };
        let n = model.n_joints();
        let ns = model.ft_sensors.len();
        let nc = world.colliders.len();
        let nb = model.bodies.len();
        let mut robot = SimRobot {
            sole_frames: [model.frame("l_sole"), model.frame("r_sole")],
            sole_poses: [Se3::IDENTITY; 2],
            imu_frame: model.frame("imu_frame"),
            noise: Noise::new(config.seed),
            prev: st.clone(),
            nu_dot: DVector::zeros(model.nv()),
            tau_true: DVector::zeros(n),
            end_stop: DVector::zeros(n),
            tau_est: DVector::zeros(n),
            tau_cmd: vec![0.0; n],
            damping: vec![0.0; n],
            ft_true: vec![Force::ZERO; ns],
            ft_meas: vec![Force::ZERO; ns],
            ft_offset_estimate: vec![Force::ZERO; ns],
            ft_corrected: vec![Force::ZERO; ns],
            contacts: Vec::with_capacity(nc),
            contact_colliders: Vec::with_capacity(nc),
            collider_poses: vec![Se3::IDENTITY; nc],
            body_coms: vec![Vector3::zeros(); nb],
            foot_colliders,
            imu: ImuMeasure::default(),
            still: st.clone(),
            zero_acc: DVector::zeros(model.nv()),
            ft_static: vec![Force::ZERO; ns],
            external: Vec::with_capacity(8),
            external_rot: Vec::with_capacity(8),
            ticks: 0,
            time: 0.0,
            count: 0,
            st,
            config,
            truth: model,
            nominal,
            estimator,
            known: Vec::with_capacity(64),
            data,
            world,
            firmware,
        };
        let mut st = robot.st.clone();
        robot.world.read_state(&robot.truth, &mut st);
        robot.st = st;
        robot.prev = robot.st.clone();
        if robot.config.start_mode == crate::config::StartMode::Position {
            for k in 0..robot.firmware.len() {
                let q = robot.st.joint_pos[k];
                robot.firmware[k].set_mode(ControlMode::Position, q);
            }
        }
        Ok(robot)
    }

    /// Advances the simulation by one period: firmware, physics, sensors, estimation.
    pub fn step(&mut self) -> Result<(), SimError> {
        let dt = self.config.dt;
        let nb = self.truth.base_dofs();
        for (k, f) in self.firmware.iter_mut().enumerate() {
            (self.tau_cmd[k], self.damping[k]) = f.tick(self.st.joint_pos[k], self.st.nu[nb + k], self.tau_est[k], dt);
        }
        // Where the colliders and centres of mass are at the start of the step.
        dynamics::forward_kinematics(&self.truth, &mut self.data, &self.st).map_err(sim_model)?;
        for (i, c) in self.world.colliders.iter().enumerate() {
            self.collider_poses[i] = dynamics::frame_pose(&self.truth, &self.data, c.frame).map_err(sim_model)?;
        }
        for (i, b) in self.truth.bodies.iter().enumerate() {
            self.body_coms[i] = self.data.omi[i].apply(&b.inertia.com);
        }
        for (pose, frame) in self.sole_poses.iter_mut().zip(self.sole_frames) {
            if let Some(f) = frame {
                *pose = dynamics::frame_pose(&self.truth, &self.data, f).map_err(sim_model)?;
            }
        }
        self.world.apply_joint_torques(&self.truth, &self.tau_cmd, &self.damping);
        self.external_rot.clear();
        for (frame, w, _) in &self.external {
            let x = dynamics::frame_pose(&self.truth, &self.data, *frame).map_err(sim_model)?;
            self.world.add_external_wrench(self.truth.frames[*frame].body, &w.lin, &w.ang, &x.pos);
            self.external_rot.push(x.rot);
        }
        self.world.step();
        std::mem::swap(&mut self.prev, &mut self.st);
        self.world.read_state(&self.truth, &mut self.st);
        for (k, f) in self.firmware.iter_mut().enumerate() {
            self.tau_true[k] = f.finish(self.prev.nu[nb + k], self.st.nu[nb + k], dt);
        }
        for i in 0..self.nu_dot.len() {
            self.nu_dot[i] = (self.st.nu[i] - self.prev.nu[i]) / dt;
        }
        if self.st.nu.iter().any(|v| !v.is_finite()) || self.st.joint_pos.iter().any(|v| !v.is_finite()) {
            return Err(SimError::Diverged(self.time));
        }
        self.world.contact_wrenches(
            &self.collider_poses,
            &self.body_coms,
            &mut self.contacts,
            &mut self.contact_colliders,
        );
        // External wrenches act on the robot as contacts do: the F/T sensors and the
        // estimator must see them (in frame axes, about the frame origin).
        for ((frame, w, _), r) in self.external.iter().zip(&self.external_rot) {
            self.contacts
                .push(FrameWrench { frame: *frame, wrench: Force::new(r.transpose() * w.lin, r.transpose() * w.ang) });
        }
        // The sensors and the estimator describe the step that just ended: the state at its
        // start with the acceleration it produced.
        ft_sensor_wrenches(&self.truth, &mut self.data, &self.prev, &self.nu_dot, &self.contacts, &mut self.ft_true)
            .map_err(sim_model)?;
        // End stops: rapier's limit constraints push on a joint but leave no impulse to read.
        // Near a limit the torque through the joint is what inverse dynamics of the step's
        // motion and contacts says (the RNEA that just ran, in `data.tau`); elsewhere the
        // firmware's own account stands, and stays an independent check of the physics.
        for (k, j) in self.truth.joints.iter().enumerate() {
            let (lo, hi) = j.limits;
            let near = |q: f64| q <= lo + END_STOP_MARGIN || q >= hi - END_STOP_MARGIN;
            self.end_stop[k] = if near(self.prev.joint_pos[k]) || near(self.st.joint_pos[k]) {
                self.data.tau[nb + k] - self.tau_true[k]
            } else {
                0.0
            };
            self.tau_true[k] += self.end_stop[k];
        }
        let ftc = self.config.ft;
        for k in 0..self.ft_true.len() {
            let mut m = self.ft_true[k];
            for a in 0..3 {
                m.lin[a] += ftc.offset[a] + ftc.force_noise * self.noise.gaussian();
                m.ang[a] += ftc.offset[3 + a] + ftc.torque_noise * self.noise.gaussian();
            }
            self.ft_meas[k] = m;
            self.ft_corrected[k] = m.sub(&self.ft_offset_estimate[k]);
        }
        self.update_imu()?;
        self.known.clear();
        let pushes = self.contacts.len() - self.external.len();
        self.known.extend_from_slice(&self.contacts[pushes..]);
        match &mut self.estimator {
            // The oracle: the true motion, the true model, every push known.
            None => estimate_joint_torques(
                &self.truth,
                &mut self.data,
                &self.prev,
                &self.nu_dot,
                &self.ft_corrected,
                &self.known,
                &[],
                &mut self.tau_est,
                &mut [],
            )
            .map_err(sim_model)?,
            Some(e) => {
                let imu = wbi::ImuReading {
                    orientation: wbi::spatial::rpy_to_rot(self.imu.rpy),
                    angular_velocity: Vector3::from(self.imu.gyro),
                    linear_acceleration: Vector3::from(self.imu.accel),
                };
                e.update(
                    &self.nominal,
                    dt,
                    self.st.joint_pos.as_slice(),
                    &imu,
                    &self.ft_corrected,
                    &self.known,
                    &mut self.tau_est,
                )?;
            }
        }
        self.time += dt;
        self.ticks += 1;
        let t = self.time;
        // Half a step of slack: a wrench for 10 ms lasts 10 steps, whatever the rounding.
        self.external.retain(|(_, _, end)| *end > t + 0.5 * dt);
        self.count = Stamp::new(self.count, self.time).next(self.time).count;
        Ok(())
    }

    fn update_imu(&mut self) -> Result<(), SimError> {
        let Some(f) = self.imu_frame else { return Ok(()) };
        let m = &self.truth;
        // Read at the end of the step, as the encoders are: the angular velocity there and the
        // step's acceleration (semi-implicit Euler: the velocity it produced).
        let bias = dynamics::frame_bias_acceleration(m, &mut self.data, &self.st, f).map_err(sim_model)?;
        let x = dynamics::frame_pose(m, &self.data, f).map_err(sim_model)?;
        dynamics::frame_jacobian(m, &mut self.data, &self.st, f).map_err(sim_model)?;
        let j = &self.data.jacobian;
        let row = |r: usize, x: &DVector<f64>| (0..x.len()).map(|c| j[(r, c)] * x[c]).sum::<f64>();
        let w = Vector3::new(row(3, &self.st.nu), row(4, &self.st.nu), row(5, &self.st.nu));
        let a = Vector3::new(row(0, &self.nu_dot), row(1, &self.nu_dot), row(2, &self.nu_dot));
        let rt = x.rot.transpose();
        let w = rt * w;
        let acc = rt * (a + bias.lin - m.gravity);
        let c = self.config.imu;
        for i in 0..3 {
            self.imu.gyro[i] = w[i] + c.gyro_noise * self.noise.gaussian();
            self.imu.accel[i] = acc[i] + c.accel_noise * self.noise.gaussian();
        }
        let r = &x.rot;
        // Roll, pitch, yaw of R = Rz(y) Ry(p) Rx(r).
        self.imu.rpy = [r[(2, 1)].atan2(r[(2, 2)]), (-r[(2, 0)]).clamp(-1.0, 1.0).asin(), r[(1, 0)].atan2(r[(0, 0)])];
        Ok(())
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Physics period (s).
    pub fn dt(&self) -> f64 {
        self.config.dt
    }

    /// The robot's model as its users have it, the URDF: what the estimator and controllers
    /// use. The simulated robot differs from it by the configured model errors.
    pub fn model(&self) -> &Model {
        &self.nominal
    }

    /// The simulated robot's own model: the URDF with the model errors (ground truth).
    pub fn true_model(&self) -> &Model {
        &self.truth
    }

    /// The sensed estimator, when the configuration selects it.
    pub fn estimator(&self) -> Option<&SensedEstimator> {
        self.estimator.as_ref()
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// The true state (base pose, joint positions, MIXED velocity).
    pub fn state(&self) -> &State {
        &self.st
    }

    /// The true generalized acceleration of the last step (MIXED).
    pub fn acceleration(&self) -> &DVector<f64> {
        &self.nu_dot
    }

    /// The torques the links received through their joints in the last step: motor minus
    /// friction minus what accelerated the rotor, plus the end stops' push at the limits.
    /// Ground truth.
    pub fn true_joint_torques(&self) -> &DVector<f64> {
        &self.tau_true
    }

    /// Each joint's firmware (motor command and torque of the last tick), by axis.
    pub fn firmware(&self) -> &[JointFirmware] {
        &self.firmware
    }

    /// The torques the joints' end stops applied in the last step (part of
    /// [`SimRobot::true_joint_torques`]; zero away from the limits).
    pub fn end_stop_torques(&self) -> &DVector<f64> {
        &self.end_stop
    }

    /// The torques estimated from the F/T sensors in the last step (what the firmware sees).
    pub fn estimated_joint_torques(&self) -> &DVector<f64> {
        &self.tau_est
    }

    /// The true wrenches through the F/T sensors (noise-free, offset-free), sensor frames.
    pub fn true_ft_wrenches(&self) -> &[Force] {
        &self.ft_true
    }

    /// The largest distance (N) between a measured F/T force and the force the model predicts
    /// for the robot at rest in its current posture under the last step's contacts: what the
    /// sensors should read when standing still.
    pub fn static_ft_force_error(&mut self) -> Result<f64, SimError> {
        self.still.base = self.st.base;
        self.still.joint_pos.copy_from(&self.st.joint_pos);
        self.still.nu.fill(0.0);
        ft_sensor_wrenches(
            &self.truth,
            &mut self.data,
            &self.still,
            &self.zero_acc,
            &self.contacts,
            &mut self.ft_static,
        )
        .map_err(sim_model)?;
        Ok(self.ft_static.iter().zip(&self.ft_meas).map(|(e, m)| (m.lin - e.lin).norm()).fold(0.0, f64::max))
    }

    /// Calibrates the F/T offsets as on iCub's pole: with nothing touching the robot, steps
    /// the simulation `steps` times and averages, per sensor, the measurement minus the wrench
    /// the model predicts from the motion alone; the estimator subtracts the result from then
    /// on (also returned: force, then torque). Hold the joints still meanwhile (position
    /// mode); on a standing robot, contacts make the prediction unknowable and the calibration
    /// is refused. The noise left in the estimate falls as 1/√steps.
    pub fn calibrate_ft_offsets(&mut self, steps: usize) -> Result<Vec<[f64; 6]>, SimError> {
        if steps == 0 {
            return Err(SimError::Config("F/T calibration needs at least one step".into()));
        }
        let ns = self.ft_meas.len();
        let mut sum = vec![[0.0; 6]; ns];
        for _ in 0..steps {
            self.step()?;
            if let Some(c) = self.contacts.first() {
                return Err(SimError::Config(format!(
                    "F/T calibration needs the robot off the ground, but {} touches the floor (hang it: fixed_base)",
                    self.truth.frames[c.frame].name
                )));
            }
            ft_sensor_wrenches(&self.truth, &mut self.data, &self.prev, &self.nu_dot, &[], &mut self.ft_static)
                .map_err(sim_model)?;
            for (k, acc) in sum.iter_mut().enumerate() {
                let d = self.ft_meas[k].sub(&self.ft_static[k]);
                for a in 0..3 {
                    acc[a] += d.lin[a];
                    acc[3 + a] += d.ang[a];
                }
            }
        }
        let offsets: Vec<[f64; 6]> = sum.iter().map(|acc| acc.map(|v| v / steps as f64)).collect();
        self.set_ft_offset_estimates(&offsets)?;
        Ok(offsets)
    }

    /// Sets the offsets the estimator subtracts from the F/T readings (one per sensor: force,
    /// then torque), as a calibration would find them.
    pub fn set_ft_offset_estimates(&mut self, offsets: &[[f64; 6]]) -> Result<(), SimError> {
        if offsets.len() != self.ft_offset_estimate.len() || offsets.iter().flatten().any(|v| !v.is_finite()) {
            return Err(SimError::Config(format!("{} finite F/T offsets expected", self.ft_offset_estimate.len())));
        }
        for (e, o) in self.ft_offset_estimate.iter_mut().zip(offsets) {
            *e = Force::new(Vector3::new(o[0], o[1], o[2]), Vector3::new(o[3], o[4], o[5]));
        }
        Ok(())
    }

    /// The contact wrenches of the last step, by model frame.
    pub fn contacts(&self) -> &[FrameWrench] {
        &self.contacts
    }

    /// The floor's wrench on a foot in the last step: force then torque, world axes, about
    /// the sole frame's origin (zero without contact or without a sole frame).
    pub fn foot_wrench(&self, foot: Foot) -> [f64; 6] {
        let fi = foot as usize;
        if self.sole_frames[fi].is_none() {
            return [0.0; 6];
        }
        let ps = &self.sole_poses[fi];
        let (mut f, mut m) = (Vector3::zeros(), Vector3::zeros());
        for (w, ci) in self.contacts.iter().zip(&self.contact_colliders) {
            if !self.foot_colliders[fi].contains(ci) {
                continue;
            }
            let x = &self.collider_poses[*ci];
            let fw = x.rot * w.wrench.lin;
            f += fw;
            m += x.rot * w.wrench.ang + (x.pos - ps.pos).cross(&fw);
        }
        [f.x, f.y, f.z, m.x, m.y, m.z]
    }

    /// Total vertical force of the floor on the robot in the last step (N).
    pub fn total_contact_force_z(&self) -> f64 {
        self.contacts
            .iter()
            .zip(&self.contact_colliders)
            .map(|(w, ci)| (self.collider_poses[*ci].rot * w.wrench.lin).z)
            .sum()
    }

    /// World pose of a model frame in the current state.
    pub fn frame_pose(&self, name: &str) -> Option<Se3> {
        let f = self.truth.frame(name)?;
        let mut data = self.data.clone();
        dynamics::forward_kinematics(&self.truth, &mut data, &self.st).ok()?;
        dynamics::frame_pose(&self.truth, &data, f).ok()
    }

    /// Direct access to the physics world (for checks and extensions).
    pub fn world(&self) -> &World {
        &self.world
    }

    /// Mutable access to the physics world. Stepping it directly bypasses the firmware and
    /// the sensors (benchmarks compare against that).
    pub fn world_mut(&mut self) -> &mut World {
        &mut self.world
    }

    fn stamp(&self) -> Stamp {
        Stamp { count: self.count, time: self.time }
    }

    fn axis(&self, axis: usize) -> DResult<()> {
        if axis >= self.firmware.len() {
            return Err(DeviceError::OutOfRange { what: "axis", index: axis, count: self.firmware.len() });
        }
        Ok(())
    }
}

fn sim_model(e: wbi::DynamicsError) -> SimError {
    SimError::Model(e.to_string())
}

/// Solves each leg's ankle pitch and roll so that its sole is level (Newton's method on the
/// sole's z axis), when the model has iCub's sole frames and ankle joints.
fn level_feet(model: &Model, data: &mut Data, st: &mut State) -> Result<(), SimError> {
    for side in ["l", "r"] {
        let (Some(sole), Some(jp), Some(jr)) = (
            model.frame(&format!("{side}_sole")),
            model.joint(&format!("{side}_ankle_pitch")),
            model.joint(&format!("{side}_ankle_roll")),
        ) else {
            continue;
        };
        let tilt = |data: &mut Data, st: &State| -> Result<(f64, f64), SimError> {
            dynamics::forward_kinematics(model, data, st).map_err(sim_model)?;
            let r = dynamics::frame_pose(model, data, sole).map_err(sim_model)?.rot;
            Ok((r[(2, 0)], r[(2, 1)]))
        };
        for _ in 0..20 {
            let (a, b) = tilt(data, st)?;
            if a.abs().max(b.abs()) < 1e-12 {
                break;
            }
            let h = 1e-6;
            let mut jac = nalgebra::Matrix2::zeros();
            for (c, &j) in [jp, jr].iter().enumerate() {
                st.joint_pos[j] += h;
                let (a2, b2) = tilt(data, st)?;
                st.joint_pos[j] -= h;
                jac[(0, c)] = (a2 - a) / h;
                jac[(1, c)] = (b2 - b) / h;
            }
            let Some(inv) = jac.try_inverse() else { break };
            let d = inv * nalgebra::Vector2::new(a, b);
            st.joint_pos[jp] -= d[0];
            st.joint_pos[jr] -= d[1];
        }
        for j in [jp, jr] {
            let (lo, hi) = model.joints[j].limits;
            if st.joint_pos[j] < lo || st.joint_pos[j] > hi {
                return Err(SimError::Config(format!(
                    "levelling the {side} foot needs {} = {:.3}, outside its limits",
                    model.joints[j].name, st.joint_pos[j]
                )));
            }
        }
    }
    Ok(())
}

/// The lowest world z of every box collision of the URDF in configuration `st`.
fn lowest_box_point(
    model: &Model,
    data: &mut Data,
    st: &State,
    urdf: &urdf_rs::Robot,
) -> Result<Option<f64>, SimError> {
    dynamics::forward_kinematics(model, data, st).map_err(sim_model)?;
    let mut lowest: Option<f64> = None;
    for link in &urdf.links {
        let Some(f) = model.frame(&link.name) else { continue };
        for c in &link.collision {
            if let urdf_rs::Geometry::Box { size } = &c.geometry {
                let x = dynamics::frame_pose(model, data, f)
                    .map_err(sim_model)?
                    .compose(&Se3::from_xyz_rpy(c.origin.xyz.0, c.origin.rpy.0));
                for corner in 0..8 {
                    let s = |bit: usize, v: f64| if corner & (1 << bit) != 0 { v / 2.0 } else { -v / 2.0 };
                    let p = x.apply(&Vector3::new(s(0, size[0]), s(1, size[1]), s(2, size[2])));
                    lowest = Some(lowest.map_or(p.z, |l: f64| l.min(p.z)));
                }
            }
        }
    }
    Ok(lowest)
}

impl AxisInfo for SimRobot {
    fn axes(&self) -> usize {
        self.firmware.len()
    }
    fn axis_name(&self, axis: usize) -> DResult<&str> {
        self.axis(axis)?;
        Ok(&self.truth.joints[axis].name)
    }
}

impl Encoders for SimRobot {
    // With the sensed estimator the encoders report what it reads: positions at the encoders'
    // resolution, filtered velocities and accelerations (as a robot's control boards do).
    fn encoders(&self, out: &mut [f64]) -> DResult<Stamp> {
        check_axes("encoders", out.len(), self.axes())?;
        match &self.estimator {
            Some(e) => out.copy_from_slice(e.encoders()),
            None => out.copy_from_slice(self.st.joint_pos.as_slice()),
        }
        Ok(self.stamp())
    }
    fn encoder_speeds(&self, out: &mut [f64]) -> DResult<Stamp> {
        check_axes("encoder speeds", out.len(), self.axes())?;
        let nb = self.truth.base_dofs();
        match &self.estimator {
            Some(e) => out.copy_from_slice(e.velocities()),
            None => out.copy_from_slice(&self.st.nu.as_slice()[nb..]),
        }
        Ok(self.stamp())
    }
    fn encoder_accelerations(&self, out: &mut [f64]) -> DResult<Stamp> {
        check_axes("encoder accelerations", out.len(), self.axes())?;
        let nb = self.truth.base_dofs();
        match &self.estimator {
            Some(e) => out.copy_from_slice(e.accelerations()),
            None => out.copy_from_slice(&self.nu_dot.as_slice()[nb..]),
        }
        Ok(self.stamp())
    }
}

impl ControlModes for SimRobot {
    fn control_mode(&self, axis: usize) -> DResult<ControlMode> {
        self.axis(axis)?;
        Ok(self.firmware[axis].mode)
    }
    fn control_modes(&self, out: &mut [ControlMode]) -> DResult<()> {
        check_axes("control modes", out.len(), self.axes())?;
        for (o, f) in out.iter_mut().zip(&self.firmware) {
            *o = f.mode;
        }
        Ok(())
    }
    fn set_control_mode(&mut self, axis: usize, mode: ControlMode) -> DResult<()> {
        self.axis(axis)?;
        let q = self.st.joint_pos[axis];
        self.firmware[axis].set_mode(mode, q);
        Ok(())
    }
}

/// One kind of joint reference: its name in errors, the mode it needs, whether it must lie
/// inside the joint limits, and where the firmware keeps it.
struct Reference {
    what: &'static str,
    mode: ControlMode,
    bounded: bool,
    slot: fn(&mut JointFirmware) -> &mut f64,
}

const TORQUE_REF: Reference =
    Reference { what: "torque reference", mode: ControlMode::Torque, bounded: false, slot: |f| &mut f.torque_ref };
const POSITION_TARGET: Reference =
    Reference { what: "position target", mode: ControlMode::Position, bounded: true, slot: |f| &mut f.position_target };
const POSITION_DIRECT_REF: Reference = Reference {
    what: "position reference",
    mode: ControlMode::PositionDirect,
    bounded: false,
    slot: |f| &mut f.position_direct_ref,
};
const VELOCITY_REF: Reference = Reference {
    what: "velocity reference",
    mode: ControlMode::Velocity,
    bounded: false,
    slot: |f| &mut f.velocity_ref,
};

impl SimRobot {
    /// Refuses a reference that is not finite, comes in the wrong mode, or (for bounded ones)
    /// lies outside the limits: it is never stored, let alone integrated.
    fn check_reference(&self, r: &Reference, axis: usize, v: f64) -> DResult<()> {
        if !v.is_finite() {
            return Err(DeviceError::NotFinite { what: r.what, axis });
        }
        let f = &self.firmware[axis];
        if f.mode != r.mode {
            return Err(DeviceError::WrongMode { axis, mode: f.mode.vocab(), what: r.what, needed: r.mode.vocab() });
        }
        let (lo, hi) = f.limits;
        if r.bounded && (v < lo || v > hi) {
            return Err(DeviceError::OutOfBounds { what: r.what, axis, value: v, min: lo, max: hi });
        }
        Ok(())
    }

    fn set_reference(&mut self, r: &Reference, axis: usize, v: f64) -> DResult<()> {
        self.axis(axis)?;
        self.check_reference(r, axis, v)?;
        *(r.slot)(&mut self.firmware[axis]) = v;
        Ok(())
    }

    /// All or nothing: every axis is checked before any changes.
    fn set_references(&mut self, r: &Reference, values: &[f64]) -> DResult<()> {
        check_axes(r.what, values.len(), self.axes())?;
        for (axis, &v) in values.iter().enumerate() {
            self.check_reference(r, axis, v)?;
        }
        for (f, &v) in self.firmware.iter_mut().zip(values) {
            *(r.slot)(f) = v;
        }
        Ok(())
    }
}

impl TorqueControl for SimRobot {
    fn set_ref_torque(&mut self, axis: usize, torque: f64) -> DResult<()> {
        self.set_reference(&TORQUE_REF, axis, torque)
    }
    fn set_ref_torques(&mut self, torques: &[f64]) -> DResult<()> {
        self.set_references(&TORQUE_REF, torques)
    }
    fn ref_torques(&self, out: &mut [f64]) -> DResult<()> {
        check_axes("torque references", out.len(), self.axes())?;
        for (o, f) in out.iter_mut().zip(&self.firmware) {
            *o = f.torque_ref;
        }
        Ok(())
    }
    fn torques(&self, out: &mut [f64]) -> DResult<Stamp> {
        check_axes("torques", out.len(), self.axes())?;
        out.copy_from_slice(self.tau_est.as_slice());
        Ok(self.stamp())
    }
    fn torque_range(&self, axis: usize) -> DResult<(f64, f64)> {
        self.axis(axis)?;
        let t = self.firmware[axis].config.max_torque;
        Ok((-t, t))
    }
}

impl PositionControl for SimRobot {
    fn position_move(&mut self, axis: usize, position: f64) -> DResult<()> {
        self.set_reference(&POSITION_TARGET, axis, position)
    }
    fn position_moves(&mut self, positions: &[f64]) -> DResult<()> {
        self.set_references(&POSITION_TARGET, positions)
    }
    fn set_ref_speed(&mut self, axis: usize, speed: f64) -> DResult<()> {
        self.axis(axis)?;
        if !(speed.is_finite() && speed > 0.0) {
            return Err(DeviceError::InvalidValue { what: "reference speed", reason: format!("{speed} must be > 0") });
        }
        self.firmware[axis].ref_speed = speed;
        Ok(())
    }
    fn motion_done(&self, axis: usize) -> DResult<bool> {
        self.axis(axis)?;
        Ok(self.firmware[axis].motion_done())
    }
    fn stop(&mut self, axis: usize) -> DResult<()> {
        self.axis(axis)?;
        let q = self.st.joint_pos[axis];
        let f = &mut self.firmware[axis];
        f.position_target = q.clamp(f.limits.0, f.limits.1);
        f.velocity_ref = 0.0;
        Ok(())
    }
    fn target_position(&self, axis: usize) -> DResult<f64> {
        self.axis(axis)?;
        Ok(self.firmware[axis].position_target)
    }
    fn ref_speed(&self, axis: usize) -> DResult<f64> {
        self.axis(axis)?;
        Ok(self.firmware[axis].ref_speed)
    }
}

impl PositionDirect for SimRobot {
    fn set_position(&mut self, axis: usize, position: f64) -> DResult<()> {
        self.set_reference(&POSITION_DIRECT_REF, axis, position)
    }
    fn set_positions(&mut self, positions: &[f64]) -> DResult<()> {
        self.set_references(&POSITION_DIRECT_REF, positions)
    }
    fn ref_position(&self, axis: usize) -> DResult<f64> {
        self.axis(axis)?;
        Ok(self.firmware[axis].position_direct_ref)
    }
}

impl VelocityControl for SimRobot {
    fn velocity_move(&mut self, axis: usize, velocity: f64) -> DResult<()> {
        self.set_reference(&VELOCITY_REF, axis, velocity)
    }
    fn velocity_moves(&mut self, velocities: &[f64]) -> DResult<()> {
        self.set_references(&VELOCITY_REF, velocities)
    }
    fn ref_velocity(&self, axis: usize) -> DResult<f64> {
        self.axis(axis)?;
        Ok(self.firmware[axis].velocity_ref)
    }
}

impl InteractionModes for SimRobot {
    fn interaction_mode(&self, axis: usize) -> DResult<InteractionMode> {
        self.axis(axis)?;
        Ok(self.firmware[axis].interaction)
    }
    fn set_interaction_mode(&mut self, axis: usize, mode: InteractionMode) -> DResult<()> {
        self.axis(axis)?;
        let q = self.st.joint_pos[axis];
        self.firmware[axis].set_interaction(mode, q);
        Ok(())
    }
}

impl Impedance for SimRobot {
    fn impedance(&self, axis: usize) -> DResult<ImpedanceParams> {
        self.axis(axis)?;
        Ok(self.firmware[axis].impedance)
    }
    fn set_impedance(&mut self, axis: usize, params: ImpedanceParams) -> DResult<()> {
        self.axis(axis)?;
        devices::fake::check_impedance(&params, crate::config::IMPEDANCE_LIMITS)?;
        self.firmware[axis].impedance = params;
        Ok(())
    }
    fn impedance_limits(&self, axis: usize) -> DResult<((f64, f64), (f64, f64))> {
        self.axis(axis)?;
        Ok(crate::config::IMPEDANCE_LIMITS)
    }
}

impl Simulation for SimRobot {
    fn step(&mut self) -> DResult<()> {
        SimRobot::step(self).map_err(|e| DeviceError::NotReady(e.to_string()))
    }
    fn time(&self) -> f64 {
        self.time
    }
    fn step_size(&self) -> f64 {
        self.config.dt
    }
    fn ticks(&self) -> u64 {
        self.ticks
    }
    fn reset(&mut self) -> DResult<()> {
        // The initial state is what the configuration builds: build it again.
        let offsets: Vec<[f64; 6]> =
            self.ft_offset_estimate.iter().map(|f| [f.lin.x, f.lin.y, f.lin.z, f.ang.x, f.ang.y, f.ang.z]).collect();
        let mut fresh = SimRobot::new(self.config.clone()).map_err(|e| DeviceError::Config(e.to_string()))?;
        // The F/T calibration is the sensors', not the episode's: it survives a reset.
        fresh.set_ft_offset_estimates(&offsets).map_err(|e| DeviceError::Config(e.to_string()))?;
        *self = fresh;
        Ok(())
    }
    fn apply_external_wrench(&mut self, link: &str, wrench: [f64; 6], duration: f64) -> DResult<()> {
        let frame = self.truth.frame(link).ok_or_else(|| DeviceError::InvalidValue {
            what: "link",
            reason: format!("{link:?} is not a link or frame of the model"),
        })?;
        if !(wrench.iter().all(|x| x.is_finite()) && duration.is_finite() && duration >= 0.0) {
            return Err(DeviceError::InvalidValue {
                what: "external wrench",
                reason: "the wrench and the duration must be finite, the duration >= 0".into(),
            });
        }
        if self.external.len() >= 64 {
            return Err(DeviceError::InvalidValue { what: "external wrench", reason: "64 are already acting".into() });
        }
        let f =
            Force::new(Vector3::new(wrench[0], wrench[1], wrench[2]), Vector3::new(wrench[3], wrench[4], wrench[5]));
        self.external.push((frame, f, self.time + duration));
        Ok(())
    }
}

impl ControlLimits for SimRobot {
    fn limits(&self, axis: usize) -> DResult<(f64, f64)> {
        self.axis(axis)?;
        Ok(self.firmware[axis].limits)
    }
    fn set_limits(&mut self, axis: usize, lower: f64, upper: f64) -> DResult<()> {
        self.axis(axis)?;
        // Software limits may only narrow the mechanical ones the physics enforces.
        let (lo, hi) = self.truth.joints[axis].limits;
        if !(lower.is_finite() && upper.is_finite() && lower < upper && lower >= lo && upper <= hi) {
            return Err(DeviceError::InvalidValue {
                what: "joint limits",
                reason: format!("[{lower}, {upper}] must be an interval inside [{lo}, {hi}]"),
            });
        }
        self.firmware[axis].limits = (lower, upper);
        Ok(())
    }
    fn velocity_limit(&self, axis: usize) -> DResult<f64> {
        self.axis(axis)?;
        Ok(self.truth.joints[axis].velocity_limit)
    }
}

impl PidControl for SimRobot {
    fn pid(&self, kind: PidKind, axis: usize) -> DResult<Pid> {
        self.axis(axis)?;
        let c = &self.firmware[axis].config;
        Ok(match kind {
            PidKind::Torque => c.torque_pid,
            PidKind::Position | PidKind::Velocity => c.position_pid,
        })
    }
    fn set_pid(&mut self, kind: PidKind, axis: usize, pid: Pid) -> DResult<()> {
        self.axis(axis)?;
        pid.validate("pid")?;
        let c = &mut self.firmware[axis].config;
        match kind {
            PidKind::Torque => c.torque_pid = pid,
            PidKind::Position | PidKind::Velocity => c.position_pid = pid,
        }
        Ok(())
    }
}

impl MotorParameters for SimRobot {
    fn motor_params(&self, axis: usize) -> DResult<MotorParams> {
        self.axis(axis)?;
        Ok(self.firmware[axis].config.identified())
    }
    fn set_motor_params(&mut self, axis: usize, params: MotorParams) -> DResult<()> {
        self.axis(axis)?;
        let mut c = self.firmware[axis].config;
        c.identified = Some(params);
        c.validate(&self.truth.joints[axis].name)
            .map_err(|e| DeviceError::InvalidValue { what: "motor parameters", reason: e.to_string() })?;
        // These are the firmware's (identified) constants; the motor itself does not change.
        self.firmware[axis].config = c;
        Ok(())
    }
}

impl SixAxisForceTorqueSensors for SimRobot {
    fn ft_sensor_count(&self) -> usize {
        self.ft_meas.len()
    }
    fn ft_sensor_name(&self, sensor: usize) -> DResult<&str> {
        self.truth.ft_sensors.get(sensor).map(|s| s.name.as_str()).ok_or(DeviceError::OutOfRange {
            what: "F/T sensor",
            index: sensor,
            count: self.truth.ft_sensors.len(),
        })
    }
    fn ft_sensor_frame(&self, sensor: usize) -> DResult<&str> {
        self.truth
            .ft_sensors
            .get(sensor)
            .map(|s| self.truth.frames[s.frame].name.as_str())
            .ok_or(DeviceError::OutOfRange { what: "F/T sensor", index: sensor, count: self.truth.ft_sensors.len() })
    }
    fn ft_measure(&self, sensor: usize, out: &mut [f64; 6]) -> DResult<Stamp> {
        let m = self.ft_meas.get(sensor).ok_or(DeviceError::OutOfRange {
            what: "F/T sensor",
            index: sensor,
            count: self.ft_meas.len(),
        })?;
        out[..3].copy_from_slice(m.lin.as_slice());
        out[3..].copy_from_slice(m.ang.as_slice());
        Ok(self.stamp())
    }
}

impl InertialSensors for SimRobot {
    fn imu_count(&self) -> usize {
        usize::from(self.imu_frame.is_some())
    }
    fn imu_name(&self, imu: usize) -> DResult<&str> {
        self.imu_frame(imu).map(|_| "head_imu")
    }
    fn imu_frame(&self, imu: usize) -> DResult<&str> {
        match (imu, self.imu_frame) {
            (0, Some(_)) => Ok("imu_frame"),
            _ => Err(DeviceError::OutOfRange { what: "IMU", index: imu, count: self.imu_count() }),
        }
    }
    fn imu_measure(&self, imu: usize) -> DResult<(ImuMeasure, Stamp)> {
        self.imu_frame(imu)?;
        Ok((self.imu, self.stamp()))
    }
}
