//! A robot with one foot bolted to the ground: the custom set-up of thesis §8.1.1.1.
//!
//! The thesis integrates the floating-base dynamics (7.10) under the contact constraint
//! (2.19) with correction terms. Under that constraint the joint angles are minimum
//! coordinates, so [`BoltedFoot`] integrates the same dynamics exactly as they are there: the
//! fixed-base dynamics of the tree re-rooted at the bolted foot (`wbi` walks the URDF
//! backwards from the foot), with `(q_j, q̇_j)` as the state, by the articulated-body algorithm
//! and fourth-order Runge-Kutta at a small step. The constraint then holds by construction
//! (no drift, no correction terms) and no contact model, friction or penetration is involved:
//! what a controller does to the zero dynamics shows undamped.
//!
//! A controller sees the floating-base model it was written for, through the same Whole-Body
//! Interface as any robot: the joints' exact state, and the base pose and velocity that put
//! the bolted foot where it is, at rest. The torques it sends are held over each tick (ZOH),
//! as a real robot's are. The plant may carry a payload the controller's model does not know
//! (a point mass at a frame), to see what a model error does.

use nalgebra::{DVector, Vector6};
use wbi::dynamics::{self, Data, State};
use wbi::spatial::{skew, Inertia, Se3, V3};
use wbi::{
    ControlMode, Estimate, JointSelector, Model, ModelOptions, Stamped, Time, WbiError, WholeBodyActuators,
    WholeBodyRobot, WholeBodyStates,
};

use crate::SimError;

/// How the bolted-foot robot is built and integrated.
#[derive(Clone, Debug, PartialEq)]
pub struct BoltedFootConfig {
    /// The bolted frame (a link of the URDF, e.g. `l_sole`).
    pub foot: String,
    /// Its world pose.
    pub foot_pose: Se3,
    /// One tick of the robot's clock (s): what [`WholeBodyRobot::step_clock`] advances.
    pub tick: f64,
    /// Runge-Kutta steps per tick.
    pub substeps: u32,
    /// Apply the URDF's viscous joint damping (off by default: the thesis's set-up has none).
    pub joint_damping: bool,
    /// A point mass (kg) at a frame's origin that the plant carries and the controller's model
    /// does not.
    pub payload: Option<(String, f64)>,
    /// Stiffness (N m/rad) and damping (N m s/rad) of position mode, which holds the posture
    /// the joint had when it entered it, on the plant's own gravity torques.
    pub hold_gains: (f64, f64),
}

impl Default for BoltedFootConfig {
    fn default() -> Self {
        BoltedFootConfig {
            foot: "l_sole".into(),
            foot_pose: Se3::IDENTITY,
            tick: 1e-3,
            substeps: 4,
            joint_damping: false,
            payload: None,
            hold_gains: (200.0, 10.0),
        }
    }
}

/// The robot with one foot bolted to the ground (module docs).
pub struct BoltedFoot {
    cfg: BoltedFootConfig,
    /// The controllers' floating-base model, and its state as the robot is now.
    model: Model,
    /// The floating-base model of the plant as it is (with the payload).
    truth: Model,
    data: Data,
    st: State,
    foot_frame: usize,
    /// The fixed-base plant rooted at the foot (same joints, same order).
    plant: Model,
    pdata: Data,
    pst: State,
    damping: DVector<f64>,
    q: DVector<f64>,
    qd: DVector<f64>,
    qdd: DVector<f64>,
    tau_cmd: DVector<f64>,
    tau: DVector<f64>,
    modes: Vec<ControlMode>,
    hold: DVector<f64>,
    /// RK4's stages.
    k: [DVector<f64>; 10],
    base_velocity: Vector6<f64>,
    t: f64,
}

fn model_err(e: impl std::fmt::Display) -> SimError {
    SimError::Model(e.to_string())
}

fn wbi_err(e: SimError) -> WbiError {
    WbiError::Communication(e.to_string())
}

impl BoltedFoot {
    /// The robot of the URDF `urdf` (text), its joints those of `model` (the controllers'
    /// floating-base model of the same URDF), at joint positions `q0`, at rest.
    pub fn new(model: Model, urdf: &str, q0: &DVector<f64>, cfg: BoltedFootConfig) -> Result<BoltedFoot, SimError> {
        if !(cfg.tick.is_finite() && cfg.tick > 0.0 && cfg.tick <= 0.01) {
            return Err(SimError::Config(format!("tick = {} must be in (0, 0.01] s", cfg.tick)));
        }
        if cfg.substeps == 0 || cfg.substeps > 1000 {
            return Err(SimError::Config(format!("substeps = {} must be in 1..=1000", cfg.substeps)));
        }
        if !model.floating {
            return Err(SimError::Config("the controllers' model must have a floating base".into()));
        }
        let n = model.n_joints();
        if q0.len() != n || q0.iter().any(|v| !v.is_finite()) {
            return Err(SimError::Config(format!("q0 must be {n} finite joint positions")));
        }
        let foot_frame = model.frame(&cfg.foot).ok_or_else(|| SimError::Model(format!("no frame {}", cfg.foot)))?;
        let names: Vec<&str> = model.joints.iter().map(|j| j.name.as_str()).collect();
        let opts = ModelOptions { base: Some(&cfg.foot), joints: Some(&names), fixed_base: true, ..Default::default() };
        let mut plant = Model::from_urdf_str(urdf, &opts).map_err(model_err)?;
        if plant.joints.iter().zip(&model.joints).any(|(a, b)| a.name != b.name) {
            return Err(SimError::Model("the plant's joints are not the model's".into()));
        }
        // The plant's world is its root, the foot: gravity seen from the foot.
        plant.gravity = cfg.foot_pose.rot.transpose() * model.gravity;
        let mut truth = model.clone();
        if let Some((frame, mass)) = &cfg.payload {
            if !(mass.is_finite() && *mass >= 0.0) {
                return Err(SimError::Config(format!("payload mass {mass} must be finite, ≥ 0")));
            }
            for m in [&mut plant, &mut truth] {
                let f = m.frame(frame).ok_or_else(|| SimError::Model(format!("no frame {frame} for the payload")))?;
                let (body, at) = (m.frames[f].body, m.frames[f].placement.pos);
                let point = Inertia { mass: *mass, com: at, rot: nalgebra::Matrix3::zeros() };
                m.bodies[body].inertia = m.bodies[body].inertia.add(&point);
            }
        }
        let damping = if cfg.joint_damping {
            DVector::from_iterator(n, plant.joints.iter().map(|j| j.damping))
        } else {
            DVector::zeros(n)
        };
        let z = || DVector::zeros(n);
        let mut robot = BoltedFoot {
            data: Data::new(&model),
            st: State::zeros(&model),
            pdata: Data::new(&plant),
            pst: State::zeros(&plant),
            foot_frame,
            damping,
            q: q0.clone(),
            qd: z(),
            qdd: z(),
            tau_cmd: z(),
            tau: z(),
            modes: vec![ControlMode::Torque; n],
            hold: q0.clone(),
            k: std::array::from_fn(|_| z()),
            base_velocity: Vector6::zeros(),
            t: 0.0,
            plant,
            model,
            truth,
            cfg,
        };
        robot.update_floating().map_err(model_err)?;
        robot.joint_accelerations_now().map_err(model_err)?;
        Ok(robot)
    }

    /// [`BoltedFoot::new`] at the simulator's home pose ([`crate::SimConfig::home_pose`]), the
    /// soles levelled by the ankles as the simulator levels them.
    pub fn at_home(model: Model, urdf: &str, cfg: BoltedFootConfig) -> Result<BoltedFoot, SimError> {
        let mut st = State::zeros(&model);
        for (name, v) in crate::SimConfig::home_pose() {
            if let Some(j) = model.joint(&name) {
                st.joint_pos[j] = v;
            }
        }
        let mut data = Data::new(&model);
        crate::robot::level_feet(&model, &mut data, &mut st)?;
        BoltedFoot::new(model, urdf, &st.joint_pos, cfg)
    }

    /// The fixed-base plant rooted at the foot.
    pub fn plant(&self) -> &Model {
        &self.plant
    }

    /// The robot's time (s).
    pub fn time(&self) -> f64 {
        self.t
    }

    /// Puts the robot at `(q, q̇)` (sizes and finiteness checked), keeping its time.
    pub fn set_joint_state(&mut self, q: &DVector<f64>, qd: &DVector<f64>) -> Result<(), WbiError> {
        let n = self.q.len();
        for (what, v) in [("q", q), ("qd", qd)] {
            if v.len() != n {
                return Err(WbiError::Size { what, got: v.len(), expected: n });
            }
            if let Some(&x) = v.iter().find(|x| !x.is_finite()) {
                return Err(WbiError::OutOfBounds { what: what.into(), value: x, min: f64::MIN, max: f64::MAX });
            }
        }
        self.q.copy_from(q);
        self.qd.copy_from(qd);
        self.update_floating()?;
        Ok(())
    }

    /// The joint accelerations the torques held now produce at the current state (what the
    /// next tick integrates from).
    pub fn joint_accelerations_now(&mut self) -> Result<&DVector<f64>, WbiError> {
        let (q, qd, mut qdd) =
            (std::mem::take(&mut self.q), std::mem::take(&mut self.qd), std::mem::take(&mut self.qdd));
        let r = self.acceleration_into(&q, &qd, &mut qdd);
        (self.q, self.qd, self.qdd) = (q, qd, qdd);
        r?;
        Ok(&self.qdd)
    }

    /// The plant's kinetic and gravitational energy (J): their sum is what joint torques and
    /// damping alone change.
    pub fn energy(&mut self) -> Result<(f64, f64), WbiError> {
        self.pst.joint_pos.copy_from(&self.q);
        self.pst.nu.copy_from(&self.qd);
        dynamics::crba(&self.plant, &mut self.pdata, &self.pst)?;
        dynamics::com_and_jacobian(&self.plant, &mut self.pdata, &self.pst)?;
        let m = &self.pdata.mass_matrix;
        let kinetic = 0.5 * (m * &self.qd).dot(&self.qd);
        let mass: f64 = self.plant.total_mass();
        Ok((kinetic, -mass * self.plant.gravity.dot(&self.pdata.com)))
    }

    /// The joint torques applied now: the references in torque mode, the hold in position
    /// mode, nothing when idle; less the damping.
    fn applied(&mut self, q: &DVector<f64>, qd: &DVector<f64>) -> Result<(), dynamics::DynamicsError> {
        let holding = self.modes.iter().any(|m| matches!(m, ControlMode::Position | ControlMode::PositionDirect));
        if holding {
            self.pst.joint_pos.copy_from(q);
            dynamics::gravity_forces(&self.plant, &mut self.pdata, &self.pst)?;
        }
        let (kp, kd) = self.cfg.hold_gains;
        for j in 0..q.len() {
            let t = match self.modes[j] {
                ControlMode::Torque => self.tau_cmd[j],
                ControlMode::Position | ControlMode::PositionDirect => {
                    self.pdata.tau[j] + kp * (self.hold[j] - q[j]) - kd * qd[j]
                }
                ControlMode::Idle | ControlMode::Velocity => 0.0,
            };
            self.tau[j] = t - self.damping[j] * qd[j];
        }
        Ok(())
    }

    /// q̈ of the plant at `(q, q̇)` under the torques applied there, into `out`.
    fn acceleration_into(
        &mut self,
        q: &DVector<f64>,
        qd: &DVector<f64>,
        out: &mut DVector<f64>,
    ) -> Result<(), dynamics::DynamicsError> {
        self.applied(q, qd)?;
        self.pst.joint_pos.copy_from(q);
        self.pst.nu.copy_from(qd);
        dynamics::aba(&self.plant, &mut self.pdata, &self.pst, &self.tau)?;
        out.copy_from(&self.pdata.nu_dot);
        Ok(())
    }

    /// One RK4 step of `h` with the references held (the stages in preallocated buffers).
    fn rk4(&mut self, h: f64) -> Result<(), SimError> {
        let [mut q0, mut v0, mut qs, mut v2, mut v3, mut v4, mut k1, mut k2, mut k3, mut k4] =
            std::mem::take(&mut self.k);
        q0.copy_from(&self.q);
        v0.copy_from(&self.qd);
        let r = (|| -> Result<(), dynamics::DynamicsError> {
            self.acceleration_into(&q0, &v0, &mut k1)?;
            qs.copy_from(&q0);
            qs.axpy(h / 2.0, &v0, 1.0);
            v2.copy_from(&v0);
            v2.axpy(h / 2.0, &k1, 1.0);
            self.acceleration_into(&qs, &v2, &mut k2)?;
            qs.copy_from(&q0);
            qs.axpy(h / 2.0, &v2, 1.0);
            v3.copy_from(&v0);
            v3.axpy(h / 2.0, &k2, 1.0);
            self.acceleration_into(&qs, &v3, &mut k3)?;
            qs.copy_from(&q0);
            qs.axpy(h, &v3, 1.0);
            v4.copy_from(&v0);
            v4.axpy(h, &k3, 1.0);
            self.acceleration_into(&qs, &v4, &mut k4)?;
            for j in 0..q0.len() {
                self.q[j] = q0[j] + h / 6.0 * (v0[j] + 2.0 * v2[j] + 2.0 * v3[j] + v4[j]);
                self.qd[j] = v0[j] + h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
            }
            Ok(())
        })();
        self.k = [q0, v0, qs, v2, v3, v4, k1, k2, k3, k4];
        r.map_err(model_err)?;
        if self.q.iter().chain(self.qd.iter()).any(|x| !x.is_finite()) {
            return Err(SimError::Diverged(self.t));
        }
        Ok(())
    }

    /// The floating model's state: the base where it puts the foot at its pose, and the base
    /// velocity that keeps the foot still (MIXED: `ω_B = −J_ω,j q̇`,
    /// `ṗ_B = S(p_F − p_B) ω_B − J_v,j q̇`).
    fn update_floating(&mut self) -> Result<(), WbiError> {
        self.st.base = Se3::IDENTITY;
        self.st.joint_pos.copy_from(&self.q);
        self.st.nu.fill(0.0);
        dynamics::forward_kinematics(&self.model, &mut self.data, &self.st)?;
        let foot_in_base = dynamics::frame_pose(&self.model, &self.data, self.foot_frame)?;
        self.st.base = self.cfg.foot_pose.compose(&foot_in_base.inverse());
        dynamics::forward_kinematics(&self.model, &mut self.data, &self.st)?;
        dynamics::frame_jacobian(&self.model, &mut self.data, &self.st, self.foot_frame)?;
        let j = &self.data.jacobian;
        let n = self.q.len();
        let (mut v, mut w) = (V3::zeros(), V3::zeros());
        for r in 0..3 {
            for k in 0..n {
                v[r] += j[(r, 6 + k)] * self.qd[k];
                w[r] += j[(3 + r, 6 + k)] * self.qd[k];
            }
        }
        let foot = dynamics::frame_pose(&self.model, &self.data, self.foot_frame)?;
        let w_b = -w;
        let v_b = skew(&(foot.pos - self.st.base.pos)) * w_b - v;
        self.base_velocity = Vector6::new(v_b.x, v_b.y, v_b.z, w_b.x, w_b.y, w_b.z);
        self.st.nu.fixed_rows_mut::<6>(0).copy_from(&self.base_velocity);
        self.st.nu.rows_mut(6, n).copy_from(&self.qd);
        Ok(())
    }

    /// The floating model's full state (base from the foot) as the robot is now.
    pub fn floating_state(&self) -> &State {
        &self.st
    }

    /// The wrench the ground exerts on the bolted foot (force, torque about the foot's
    /// origin; world), from the inverse dynamics of the plant's floating-base model (payload
    /// included) at the current state and accelerations: `J_bᵀ f = (M ν̇ + h)_b`.
    pub fn foot_wrench(&mut self) -> Result<Vector6<f64>, WbiError> {
        let n = self.q.len();
        let qdd = self.joint_accelerations_now()?.clone();
        // ν̇_b from the constraint: J ν̇ + J̇ν = 0 with the base columns solved.
        let jdnu = dynamics::frame_bias_acceleration(&self.model, &mut self.data, &self.st, self.foot_frame)?;
        dynamics::forward_kinematics(&self.model, &mut self.data, &self.st)?;
        dynamics::frame_jacobian(&self.model, &mut self.data, &self.st, self.foot_frame)?;
        let j = self.data.jacobian.clone();
        let mut rhs = Vector6::new(jdnu.lin.x, jdnu.lin.y, jdnu.lin.z, jdnu.ang.x, jdnu.ang.y, jdnu.ang.z);
        for r in 0..6 {
            for k in 0..n {
                rhs[r] += j[(r, 6 + k)] * qdd[k];
            }
        }
        let jb = j.fixed_view::<6, 6>(0, 0).into_owned();
        let ab = jb.lu().solve(&(-rhs)).ok_or_else(|| WbiError::NotReady("singular foot Jacobian".into()))?;
        let mut acc = DVector::zeros(6 + n);
        acc.fixed_rows_mut::<6>(0).copy_from(&ab);
        acc.rows_mut(6, n).copy_from(&qdd);
        dynamics::rnea(&self.truth, &mut self.data, &self.st, &acc, None)?;
        let base_rows = self.data.tau.fixed_rows::<6>(0).into_owned();
        jb.transpose().lu().solve(&base_rows).ok_or_else(|| WbiError::NotReady("singular foot Jacobian".into()))
    }

    fn check_joint(&self, joint: usize) -> Result<(), WbiError> {
        if joint < self.q.len() {
            Ok(())
        } else {
            Err(WbiError::UnknownJoint(joint.to_string()))
        }
    }
}

impl WholeBodyStates for BoltedFoot {
    fn available(&self) -> Vec<Estimate> {
        vec![
            Estimate::JointPosition,
            Estimate::JointVelocity,
            Estimate::JointAcceleration,
            Estimate::JointTorque,
            Estimate::BasePose,
            Estimate::BaseVelocity,
        ]
    }
    fn joint_positions(&mut self, out: &mut DVector<f64>) -> Result<Option<Time>, WbiError> {
        copy_out("joint positions", &self.q, out)?;
        Ok(Some(Time(self.t)))
    }
    fn joint_velocities(&mut self, out: &mut DVector<f64>) -> Result<Option<Time>, WbiError> {
        copy_out("joint velocities", &self.qd, out)?;
        Ok(Some(Time(self.t)))
    }
    fn joint_accelerations(&mut self, out: &mut DVector<f64>) -> Result<Option<Time>, WbiError> {
        copy_out("joint accelerations", &self.qdd, out)?;
        Ok(Some(Time(self.t)))
    }
    fn joint_torques(&mut self, out: &mut DVector<f64>) -> Result<Option<Time>, WbiError> {
        copy_out("joint torques", &self.tau, out)?;
        Ok(Some(Time(self.t)))
    }
    fn base_pose(&mut self) -> Result<Stamped<Se3>, WbiError> {
        Ok(Stamped { value: self.st.base, time: Some(Time(self.t)) })
    }
    fn base_velocity(&mut self) -> Result<Stamped<Vector6<f64>>, WbiError> {
        Ok(Stamped { value: self.base_velocity, time: Some(Time(self.t)) })
    }
    fn force_torque(&mut self, _sensor: usize) -> Result<Stamped<Vector6<f64>>, WbiError> {
        Err(WbiError::NotImplemented("F/T sensors on the bolted-foot robot"))
    }
}

fn copy_out(what: &'static str, v: &DVector<f64>, out: &mut DVector<f64>) -> Result<(), WbiError> {
    if out.len() != v.len() {
        return Err(WbiError::Size { what, got: out.len(), expected: v.len() });
    }
    out.copy_from(v);
    Ok(())
}

impl WholeBodyActuators for BoltedFoot {
    /// Torque, position (a hold of the posture at the switch) and idle; velocity is refused.
    fn set_control_mode(&mut self, joints: JointSelector, mode: ControlMode) -> Result<(), WbiError> {
        if mode == ControlMode::Velocity {
            return Err(WbiError::NotImplemented("velocity mode on the bolted-foot robot"));
        }
        let range = match joints {
            JointSelector::All => 0..self.q.len(),
            JointSelector::One(j) => {
                self.check_joint(j)?;
                j..j + 1
            }
        };
        for j in range {
            if mode != self.modes[j] {
                self.hold[j] = self.q[j];
                self.tau_cmd[j] = 0.0;
            }
            self.modes[j] = mode;
        }
        Ok(())
    }
    fn control_mode(&mut self, joint: usize) -> Result<ControlMode, WbiError> {
        self.check_joint(joint)?;
        Ok(self.modes[joint])
    }
    /// Torques (N m) in torque mode, positions (rad) in position mode.
    fn set_references(&mut self, joints: JointSelector, refs: &[f64]) -> Result<(), WbiError> {
        let (start, len) = match joints {
            JointSelector::All => (0, self.q.len()),
            JointSelector::One(j) => {
                self.check_joint(j)?;
                (j, 1)
            }
        };
        if refs.len() != len {
            return Err(WbiError::Size { what: "references", got: refs.len(), expected: len });
        }
        if let Some(v) = refs.iter().find(|v| !v.is_finite()) {
            return Err(WbiError::OutOfBounds { what: "reference".into(), value: *v, min: f64::MIN, max: f64::MAX });
        }
        for (k, &v) in refs.iter().enumerate() {
            match self.modes[start + k] {
                ControlMode::Position | ControlMode::PositionDirect => self.hold[start + k] = v,
                _ => self.tau_cmd[start + k] = v,
            }
        }
        Ok(())
    }
}

impl WholeBodyRobot for BoltedFoot {
    fn model(&self) -> &Model {
        &self.model
    }
    fn update(&mut self) -> Result<Option<Time>, WbiError> {
        self.update_floating()?;
        Ok(Some(Time(self.t)))
    }
    fn commit(&mut self) -> Result<(), WbiError> {
        Ok(())
    }
    fn step_clock(&mut self, ticks: u32) -> Result<(), WbiError> {
        let h = self.cfg.tick / self.cfg.substeps as f64;
        let t0 = self.t;
        for k in 0..ticks as u64 * self.cfg.substeps as u64 {
            self.rk4(h).map_err(wbi_err)?;
            // From the start of the call, so that the steps' round-off does not accumulate.
            self.t = t0 + (k + 1) as f64 * h;
        }
        self.joint_accelerations_now()?;
        self.update_floating()
    }
    fn step_size(&self) -> Option<f64> {
        Some(self.cfg.tick)
    }
}
