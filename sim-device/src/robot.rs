//! The simulated robot: physics, firmware, sensors and torque estimation in one loop, and
//! the `devices` traits on top.

use std::path::PathBuf;

use devices::interfaces::ImuMeasure;
use devices::{ControlMode, DeviceError, Stamp};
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
    pub(crate) config: SimConfig,
    /// The simulated robot: the URDF with the configured model errors (its truth).
    pub(crate) truth: Model,
    /// The URDF as given: what the estimator and the robot's users describe it with.
    nominal: Model,
    data: Data,
    /// The sensed estimator (`None`: the exact one).
    pub(crate) estimator: Option<SensedEstimator>,
    /// The external-wrench port's wrenches of the last step, in their frames.
    known: Vec<FrameWrench>,
    world: World,
    pub(crate) firmware: Vec<JointFirmware>,
    /// State after the last step, and before it.
    pub(crate) st: State,
    prev: State,
    pub(crate) nu_dot: DVector<f64>,
    tau_true: DVector<f64>,
    /// The part of `tau_true` that the joints' end stops applied in the last step.
    end_stop: DVector<f64>,
    pub(crate) tau_est: DVector<f64>,
    tau_cmd: Vec<f64>,
    damping: Vec<f64>,
    ft_true: Vec<Force>,
    pub(crate) ft_meas: Vec<Force>,
    pub(crate) ft_offset_estimate: Vec<Force>,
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
    pub(crate) imu_frame: Option<usize>,
    pub(crate) imu: ImuMeasure,
    /// Scratch for [`SimRobot::static_ft_force_error`].
    still: State,
    zero_acc: DVector<f64>,
    ft_static: Vec<Force>,
    noise: Noise,
    /// External wrenches: frame, world force and torque at the frame origin, end time.
    pub(crate) external: Vec<(usize, Force, f64)>,
    /// Their frames' world rotations at the start of the step.
    external_rot: Vec<nalgebra::Matrix3<f64>>,
    pub(crate) ticks: u64,
    pub(crate) time: f64,
    count: i32,
    /// Per joint: its torque measurement made stale by the simulator's RPC.
    pub(crate) stale_torque: Vec<bool>,
    /// Per joint: when its torque measurement last arrived (simulated time).
    torque_seen: Vec<f64>,
    /// Per joint: faulted by its firmware (`hwfa`, motor off) until set idle.
    pub(crate) hw_fault: Vec<bool>,
    /// Per axis: its firmware has position control only (`SimConfig::position_only`).
    pub(crate) position_only: Vec<bool>,
    /// The configured faults' joints, as indices (parallel to `config.faults`).
    fault_axes: Vec<usize>,
    /// The torque estimates before a step's estimation: what a stale measurement keeps.
    tau_held: DVector<f64>,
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
            stale_torque: vec![false; n],
            torque_seen: vec![0.0; n],
            hw_fault: vec![false; n],
            position_only: config.joints.iter().map(|j| config.position_only.contains(j)).collect(),
            fault_axes: config
                .faults
                .iter()
                .map(|f| config.joints.iter().position(|j| *j == f.joint).expect("validated"))
                .collect(),
            tau_held: DVector::zeros(n),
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
        let all = robot.config.start_mode == crate::config::StartMode::Position;
        for k in 0..robot.firmware.len() {
            if all || robot.position_only[k] {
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
        // The torque measurements a fault keeps from arriving keep their last values.
        self.tau_held.copy_from(&self.tau_est);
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
        self.torque_faults();
        self.time += dt;
        self.ticks += 1;
        let t = self.time;
        // Half a step of slack: a wrench for 10 ms lasts 10 steps, whatever the rounding.
        self.external.retain(|(_, _, end)| *end > t + 0.5 * dt);
        self.count = Stamp::new(self.count, self.time).next(self.time).count;
        Ok(())
    }

    /// Whether joint `k`'s torque measurement is kept from arriving now (by the RPC, or a
    /// configured fault).
    fn torque_stale(&self, k: usize) -> bool {
        self.stale_torque[k]
            || self.config.faults.iter().zip(&self.fault_axes).any(|(f, &a)| {
                a == k && self.time + 1e-9 >= f.stale_torque_from && f.until.is_none_or(|u| self.time + 1e-9 < u)
            })
    }

    /// The firmware's watch on its torque measurements: a stale one keeps its last value;
    /// one missing for longer than `torque_timeout` faults the joint (`hwfa`): its motor off
    /// (idle) until a client sets it idle again, with the measurement back.
    fn torque_faults(&mut self) {
        for k in 0..self.tau_est.len() {
            if self.torque_stale(k) {
                self.tau_est[k] = self.tau_held[k];
            } else {
                self.torque_seen[k] = self.time;
            }
            if !self.hw_fault[k] && self.time - self.torque_seen[k] > self.config.torque_timeout + 1e-9 {
                self.hw_fault[k] = true;
                let q = self.st.joint_pos[k];
                self.firmware[k].set_mode(ControlMode::Idle, q);
            }
        }
    }

    /// Ends joint `k`'s fault: its measurement counts as arrived now.
    pub(crate) fn clear_fault(&mut self, k: usize) {
        self.hw_fault[k] = false;
        self.torque_seen[k] = self.time;
    }

    /// Makes joint `k`'s torque measurement stale (`on`) or lets it arrive again.
    pub fn set_torque_stale(&mut self, k: usize, on: bool) -> Result<(), SimError> {
        let n = self.stale_torque.len();
        let s = self
            .stale_torque
            .get_mut(k)
            .ok_or_else(|| SimError::Config(format!("joint {k} is out of range (the robot has {n})")))?;
        *s = on;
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

    pub(crate) fn stamp(&self) -> Stamp {
        Stamp { count: self.count, time: self.time }
    }

    pub(crate) fn axis(&self, axis: usize) -> DResult<()> {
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
pub fn level_feet(model: &Model, data: &mut Data, st: &mut State) -> Result<(), SimError> {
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
