//! The joint-torque estimator the simulated firmware closes its torque loop on, from what the
//! robot senses (thesis §3.1.1: iCub has no joint torque sensors):
//!
//! 1. **Encoders** report the joint positions rounded to their resolution (the joint
//!    encoders'). Velocities come from differences of the finer motor encoders through a
//!    first-order low-pass, and accelerations from differences of the filtered velocities
//!    through another.
//! 2. **The base** pose and velocity come from [`wbi::estimation::BaseEstimator`]: leg
//!    kinematics with the foot in contact, its tilt corrected by the IMU. It is the same
//!    estimator the Whole-Body Interface over devices uses.
//! 3. **The base acceleration** comes from the IMU ([`wbi::estimation::imu_base_acceleration`]):
//!    the accelerometer, and the gyroscope's derivative through a low-pass.
//! 4. **The torques** come from [`wbi::ft::estimate_joint_torques`], with the F/T measurements,
//!    the external wrenches known to act, and one unknown wrench per subtree at the configured
//!    contact frames.
//!
//! All of it runs on the *nominal* model, the URDF: the simulated robot is the URDF with
//! seeded errors ([`crate::config::ModelErrorConfig`]). Nothing allocates per update.

use nalgebra::{DVector, Vector3};
use wbi::dynamics::{Data, State};
use wbi::estimation::{BaseEstimator, BaseEstimatorConfig, ImuFusion, LowPass};
use wbi::ft::{estimate_joint_torques, FrameWrench};
use wbi::spatial::{Force, Se3};
use wbi::{ImuReading, Model};

use crate::config::{EstimatorConfig, ModelErrorConfig};
use crate::rng::Noise;
use crate::SimError;

/// The estimator of a [`crate::SimRobot`] in [`crate::config::EstimatorSource::Sensed`] mode.
pub struct SensedEstimator {
    cfg: EstimatorConfig,
    /// The joint and motor encoders' resolutions (rad; 0: exact).
    lsb: f64,
    motor_lsb: f64,
    data: Data,
    base: BaseEstimator,
    /// The base's pose when it is fixed to the world (iCub on its pole): the leg kinematics
    /// then says nothing, and the base stays where it was fixed, at rest (no velocity, no
    /// acceleration).
    fixed_base: Option<Se3>,
    imu_frame: usize,
    velocity: LowPass,
    acceleration: LowPass,
    gyro_rate: LowPass,
    /// Joint encoder positions; motor encoder positions (this update and the last); filtered
    /// velocities and accelerations.
    q: Vec<f64>,
    qm: Vec<f64>,
    qm_prev: Vec<f64>,
    qd: Vec<f64>,
    qd_prev: Vec<f64>,
    qdd: Vec<f64>,
    gyro_prev: Vector3<f64>,
    gyro_dot: [f64; 3],
    st: State,
    nu_dot: DVector<f64>,
    contact_frames: Vec<usize>,
    contact_wrenches: Vec<Force>,
    started: bool,
}

impl SensedEstimator {
    /// An estimator on the nominal `model`, its first foot (the left sole) anchored at
    /// `world_sole`, starting from the encoders `q`; with `fixed_base`, the base fixed there.
    pub fn new(
        model: &Model,
        cfg: &EstimatorConfig,
        world_sole: Se3,
        fixed_base: Option<Se3>,
        q: &[f64],
    ) -> Result<SensedEstimator, SimError> {
        let est = |e: wbi::WbiError| SimError::Model(format!("estimator: {e}"));
        let imu_frame = model
            .frame("imu_frame")
            .ok_or_else(|| SimError::Model("the sensed estimator needs an imu_frame".into()))?;
        let base_cfg = BaseEstimatorConfig {
            imu: Some(ImuFusion { sensor: "head_imu".into(), frame: "imu_frame".into(), gain: 0.002 }),
            ..Default::default()
        };
        let base = BaseEstimator::new(model, base_cfg, world_sole).map_err(est)?;
        let mut contact_frames = cfg
            .contact_frames
            .iter()
            .map(|f| {
                model
                    .frame(f)
                    .ok_or_else(|| SimError::Config(format!("estimator contact frame {f} is not in the model")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        if fixed_base.is_some() {
            // On the pole the base's subtree has its contact at the base (the pole holds the
            // robot up there), which changes no joint's torque: a contact assumed elsewhere in
            // it would take the pole's wrench for a push.
            contact_frames.retain(|&f| wbi::ft::subtree_of_frame(model, f).map(|x| x.0) != Some(None));
        }
        // One unknown per subtree: refuse a list the estimator would refuse at every step.
        for (i, &f) in contact_frames.iter().enumerate() {
            let sub = wbi::ft::subtree_of_frame(model, f).map(|x| x.0);
            if let Some(&g) =
                contact_frames[..i].iter().find(|&&g| wbi::ft::subtree_of_frame(model, g).map(|x| x.0) == sub)
            {
                return Err(SimError::Config(format!(
                    "estimator contact frames {} and {} lie in the same subtree between F/T sensors",
                    model.frames[g].name, model.frames[f].name
                )));
            }
        }
        let n = model.n_joints();
        let res = |counts: f64| if counts > 0.0 { std::f64::consts::TAU / counts } else { 0.0 };
        let mut e = SensedEstimator {
            lsb: res(cfg.encoder_counts_per_rev),
            motor_lsb: res(cfg.motor_encoder_counts_per_rev),
            data: Data::new(model),
            base,
            fixed_base,
            imu_frame,
            velocity: LowPass::new(n, cfg.velocity_cutoff_hz),
            acceleration: LowPass::new(n, cfg.acceleration_cutoff_hz),
            gyro_rate: LowPass::new(3, cfg.gyro_derivative_cutoff_hz),
            q: vec![0.0; n],
            qm: vec![0.0; n],
            qm_prev: vec![0.0; n],
            qd: vec![0.0; n],
            qd_prev: vec![0.0; n],
            qdd: vec![0.0; n],
            gyro_prev: Vector3::zeros(),
            gyro_dot: [0.0; 3],
            st: State::zeros(model),
            nu_dot: DVector::zeros(model.nv()),
            contact_wrenches: vec![Force::ZERO; contact_frames.len()],
            contact_frames,
            started: false,
            cfg: cfg.clone(),
        };
        e.read_encoders(q);
        e.qm_prev.copy_from_slice(&e.qm);
        Ok(e)
    }

    /// Rounds true positions to the joint and motor encoders' resolutions.
    fn read_encoders(&mut self, q_true: &[f64]) {
        let round = |q: f64, lsb: f64| if lsb > 0.0 { (q / lsb).round() * lsb } else { q };
        for (k, &q) in q_true.iter().enumerate() {
            self.q[k] = round(q, self.lsb);
            self.qm[k] = round(q, self.motor_lsb);
        }
    }

    /// One update, `dt` after the last: encoders `q_true` (rounded here), the IMU, the F/T
    /// measurements (offsets removed) and the external wrenches known to act. Writes the joint
    /// torques to `tau`.
    #[allow(clippy::too_many_arguments)]
    pub fn update(
        &mut self,
        model: &Model,
        dt: f64,
        q_true: &[f64],
        imu: &ImuReading,
        ft: &[Force],
        known: &[FrameWrench],
        tau: &mut DVector<f64>,
    ) -> Result<(), SimError> {
        let dynamics = |e: wbi::DynamicsError| SimError::Model(format!("estimator: {e}"));
        self.read_encoders(q_true);
        for k in 0..self.q.len() {
            self.qd[k] = (self.qm[k] - self.qm_prev[k]) / dt;
        }
        self.velocity.apply(&mut self.qd, dt);
        for k in 0..self.q.len() {
            self.qdd[k] = if self.started { (self.qd[k] - self.qd_prev[k]) / dt } else { 0.0 };
        }
        self.acceleration.apply(&mut self.qdd, dt);
        for a in 0..3 {
            self.gyro_dot[a] = if self.started { (imu.angular_velocity[a] - self.gyro_prev[a]) / dt } else { 0.0 };
        }
        self.gyro_rate.apply(&mut self.gyro_dot, dt);
        self.gyro_prev = imu.angular_velocity;
        self.qm_prev.copy_from_slice(&self.qm);
        self.qd_prev.copy_from_slice(&self.qd);
        self.started = true;
        // The IMU's orientation as it reports it (any yaw: only its tilt is used).
        let nb = model.base_dofs();
        match self.fixed_base {
            Some(pose) => {
                self.st.base = pose;
                self.st.joint_pos.copy_from_slice(&self.q);
                self.st.nu.fill(0.0);
                self.st.nu.as_mut_slice()[nb..].copy_from_slice(&self.qd);
            }
            None => {
                self.base
                    .update_with_imu(model, &self.q, &self.qd, ft, Some(&imu.orientation), &mut self.st)
                    .map_err(dynamics)?;
            }
        }
        if self.fixed_base.is_some() {
            self.nu_dot.as_mut_slice()[..nb].fill(0.0);
        } else {
            let base_acc = wbi::estimation::imu_base_acceleration(
                model,
                &mut self.data,
                &self.st,
                &self.qdd,
                self.imu_frame,
                &Vector3::from(self.gyro_dot),
                &imu.linear_acceleration,
            )
            .map_err(dynamics)?;
            self.nu_dot.as_mut_slice()[..nb].copy_from_slice(base_acc.as_slice());
        }
        self.nu_dot.as_mut_slice()[nb..].copy_from_slice(&self.qdd);
        let known = if self.cfg.known_external { known } else { &[] };
        estimate_joint_torques(
            model,
            &mut self.data,
            &self.st,
            &self.nu_dot,
            ft,
            known,
            &self.contact_frames,
            tau,
            &mut self.contact_wrenches,
        )
        .map_err(dynamics)
    }

    /// The encoder positions of the last update (rad).
    pub fn encoders(&self) -> &[f64] {
        &self.q
    }

    /// The filtered joint velocities of the last update (rad/s).
    pub fn velocities(&self) -> &[f64] {
        &self.qd
    }

    /// The filtered joint accelerations of the last update (rad/s²).
    pub fn accelerations(&self) -> &[f64] {
        &self.qdd
    }

    /// The estimated state of the last update (base from the base estimator).
    pub fn state(&self) -> &State {
        &self.st
    }

    /// The estimated base acceleration and joint accelerations (MIXED).
    pub fn acceleration(&self) -> &DVector<f64> {
        &self.nu_dot
    }

    /// The unknown wrenches found at the contact frames (frame coordinates, force first), with
    /// their frames.
    pub fn contact_wrenches(&self) -> impl Iterator<Item = (usize, &Force)> {
        self.contact_frames.iter().copied().zip(self.contact_wrenches.iter())
    }
}

/// The URDF model with the seeded errors of `e`: the simulated robot's truth.
pub fn perturbed(model: &Model, e: &ModelErrorConfig) -> Model {
    let mut m = model.clone();
    if e.mass == 0.0 && e.com == 0.0 && e.inertia == 0.0 {
        return m;
    }
    let mut rng = Noise::new(e.seed ^ 0x6d6f_6465_6c00);
    for k in 0..m.bodies.len() {
        let sm = 1.0 + e.mass * rng.symmetric();
        let dc = Vector3::new(rng.symmetric(), rng.symmetric(), rng.symmetric()) * e.com;
        // Scaled as a whole, a rotational inertia stays a physical one (the triangle
        // inequalities of its principal moments hold).
        let si = 1.0 + e.inertia * rng.symmetric();
        let change = |i: &mut wbi::spatial::Inertia| {
            i.mass *= sm;
            i.com += dc;
            i.rot *= si;
        };
        change(&mut m.bodies[k].inertia);
        // The part of the body beyond an F/T sensor in it changes alike, so that the part
        // before the sensor (the difference) stays a physical body.
        for s in m.ft_sensors.iter_mut().filter(|s| s.split.body == k) {
            change(&mut s.split.downstream_inertia);
        }
    }
    m
}
