//! State estimation from joint encoders and F/T sensors, the one estimator every robot
//! behind the Whole-Body Interface uses (local, remote or simulated):
//!
//! - [`BaseEstimator`]: the floating base's pose and velocity from leg kinematics. The foot in
//!   contact is the anchor: while it stays in contact its sole is fixed in the world, so
//!   `world_H_base = world_H_sole · (base_H_sole)⁻¹`, and the base velocity is the one that
//!   keeps the sole still (`J_sole ν = 0`, solved for the base block). Contact is decided
//!   from the feet's F/T sensors (vertical contact force above a threshold, with
//!   hysteresis); when the anchor lifts off and the other foot is loaded, the other foot
//!   becomes the anchor, at the world pose the current estimate gives it (so the estimate
//!   is continuous across the switch).
//! - [`static_contact_wrench`]: the wrench the environment applies beyond an F/T sensor
//!   (e.g. the floor on a foot), from its measurement and the weight of what lies beyond it.
//! - [`LowPass`]: the first-order filter for velocities from encoder differences.

use nalgebra::{DMatrix, Matrix6, Vector6};

use crate::dynamics::{self, Data, DynamicsError, State};
use crate::interface::WbiError;
use crate::model::Model;
use crate::spatial::{Force, Motion, Se3, V3};

/// The wrench the environment applies to the part of the robot beyond F/T sensor `sensor`
/// (seen from the base), from the sensor's `measured` wrench (its frame and direction), in
/// world coordinates about the world origin, force first. Quasi-static: the part's own
/// acceleration is neglected and its weight is included, which for a foot standing on the
/// floor is exact up to the foot's acceleration times its mass. `data` must hold the forward
/// kinematics of the current state (with the base pose).
pub fn static_contact_wrench(
    model: &Model,
    data: &Data,
    sensor: usize,
    measured: &Force,
) -> Result<Force, DynamicsError> {
    let s = model.ft_sensors.get(sensor).ok_or(DynamicsError::NoFrame(sensor))?;
    let b = s.split.body;
    // What the upstream part exerts on the downstream part, in body coordinates (the map
    // from that wrench to the measurement is its own inverse: sign changes only).
    let up_on_down =
        crate::ft::downstream_to_measured(s, &crate::ft::sensor_in_body(model, data, s).act_force(measured));
    // Static balance of the downstream part: contact + upstream + weight = 0, where the
    // weight is −I·a_g with a_g the gravity-cancelling acceleration (−g) in body coordinates.
    let world_b = &data.omi[b];
    let a_g = Motion::new(world_b.rot.transpose() * (-model.gravity), V3::zeros());
    let mut hold = s.split.downstream_inertia.mul(&a_g);
    // Bodies hanging beyond the sensor add their weight too.
    for &c in &s.split.downstream_bodies {
        let sub = subtree_weight_wrench(model, data, c);
        hold = hold.add(&world_b.inv_act_force(&sub));
    }
    let contact_body = hold.sub(&up_on_down);
    Ok(world_b.act_force(&contact_body))
}

/// The wrench (world coordinates, about the world origin) that holds body `c`'s subtree
/// against gravity. Bodies are stored parents before children, so the subtree is `c` and
/// the later bodies whose chain of parents reaches it (no allocation).
fn subtree_weight_wrench(model: &Model, data: &Data, c: usize) -> Force {
    let mut total = Force::ZERO;
    for (k, body) in model.bodies.iter().enumerate().skip(c) {
        let mut a = Some(k);
        while let Some(x) = a.filter(|&x| x > c) {
            a = model.bodies[x].parent;
        }
        if a != Some(c) {
            continue;
        }
        let x = &data.omi[k];
        let acc = Motion::new(x.rot.transpose() * (-model.gravity), V3::zeros());
        total = total.add(&x.act_force(&body.inertia.mul(&acc)));
    }
    total
}

/// Moves a world-coordinates wrench about the world origin to world-aligned axes at `p`.
pub fn wrench_at(w: &Force, p: &V3) -> Vector6<f64> {
    let m = w.ang - p.cross(&w.lin);
    Vector6::new(w.lin.x, w.lin.y, w.lin.z, m.x, m.y, m.z)
}

/// A first-order low-pass filter, `y += (1 − e^(−2π f_c Δt)) (x − y)`, for velocities from
/// encoder differences (its time constant is 1/(2π f_c); Δt comes from the samples' stamps).
#[derive(Clone, Debug)]
pub struct LowPass {
    cutoff_hz: f64,
    y: Vec<f64>,
    started: bool,
}

impl LowPass {
    /// A filter of `n` channels with cutoff `cutoff_hz` (infinite: no filtering).
    pub fn new(n: usize, cutoff_hz: f64) -> LowPass {
        LowPass { cutoff_hz, y: vec![0.0; n], started: false }
    }

    /// Filters `x` sampled `dt` seconds after the previous sample, in place.
    pub fn apply(&mut self, x: &mut [f64], dt: f64) {
        let alpha = if !self.started || !self.cutoff_hz.is_finite() || dt <= 0.0 {
            1.0
        } else {
            1.0 - (-2.0 * std::f64::consts::PI * self.cutoff_hz * dt).exp()
        };
        for (y, x) in self.y.iter_mut().zip(x.iter_mut()) {
            *y += alpha * (*x - *y);
            *x = *y;
        }
        self.started = true;
    }
}

/// Parameters of the [`BaseEstimator`].
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct BaseEstimatorConfig {
    /// Contact frames (sole frames), in order; the first one starts as the anchor.
    pub feet: Vec<String>,
    /// The F/T sensor of each foot (model sensor names), for contact detection.
    pub foot_sensors: Vec<String>,
    /// A foot is in contact above this vertical contact force (N)...
    pub contact_on: f64,
    /// ...and leaves contact below this one (N).
    pub contact_off: f64,
    /// The IMU whose gravity direction corrects the base's tilt (roll and pitch), if any.
    pub imu: Option<ImuFusion>,
    /// The anchor moves to another foot in contact when it carries this many times the
    /// anchor's normal force (≥ 1; infinite: only when the anchor leaves contact). A lightly
    /// loaded foot rocks and slides on its contact where a loaded one does not.
    pub anchor_switch_ratio: f64,
    /// The base velocity from every foot in contact, each weighted by its normal force
    /// (least squares of `J_b ν_b = −J_j q̇` over the feet), instead of the anchor alone.
    pub velocity_from_all_feet: bool,
}

/// How the IMU corrects the kinematic estimate: a complementary filter on the base's tilt.
/// Leg kinematics is exact as long as the anchor foot is where the estimator thinks, and
/// tilts with it when it is not (an uneven floor, a foot that rolled, a wrong start pose);
/// the IMU's gravity direction does not drift. Each update turns the base's estimated
/// vertical a fraction `gain` of the way to the IMU's (yaw is left to kinematics: the IMU's
/// yaw drifts), and the anchor foot's pose with it, so the correction persists.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct ImuFusion {
    /// The IMU's name on the robot (`head_imu` on the simulated iCub).
    pub sensor: String,
    /// The model frame the IMU measures (`imu_frame` on iCub).
    pub frame: String,
    /// Fraction of the tilt error corrected per update (0.002 at 1 kHz: a 0.5 s time constant).
    pub gain: f64,
}

impl Default for BaseEstimatorConfig {
    fn default() -> Self {
        BaseEstimatorConfig {
            feet: vec!["l_sole".into(), "r_sole".into()],
            foot_sensors: vec!["l_foot_ft".into(), "r_foot_ft".into()],
            contact_on: 30.0,
            contact_off: 15.0,
            imu: None,
            anchor_switch_ratio: 1.5,
            velocity_from_all_feet: false,
        }
    }
}

/// The base pose and velocity from leg kinematics with the contact foot (see the module).
#[derive(Clone, Debug)]
pub struct BaseEstimator {
    feet: Vec<usize>,
    sensors: Vec<usize>,
    cfg: BaseEstimatorConfig,
    anchor: usize,
    anchor_pose: Se3,
    contact: Vec<bool>,
    st: State,
    data: Data,
    jac: DMatrix<f64>,
    rhs: Vector6<f64>,
    /// Contact wrenches of the last update (world-aligned at each sole, force first).
    wrenches: Vec<Vector6<f64>>,
    switches: u64,
    imu_frame: Option<usize>,
}

impl BaseEstimator {
    /// An estimator for `model` whose first foot starts in contact at `world_sole` (its world
    /// pose, e.g. on the floor where the robot was placed).
    pub fn new(model: &Model, cfg: BaseEstimatorConfig, world_sole: Se3) -> Result<BaseEstimator, WbiError> {
        if cfg.feet.is_empty() || cfg.feet.len() != cfg.foot_sensors.len() {
            return Err(WbiError::Size { what: "foot sensors", got: cfg.foot_sensors.len(), expected: cfg.feet.len() });
        }
        if !(cfg.contact_off.is_finite() && cfg.contact_on.is_finite() && cfg.contact_off <= cfg.contact_on) {
            return Err(WbiError::OutOfBounds {
                what: "contact_off".into(),
                value: cfg.contact_off,
                min: f64::NEG_INFINITY,
                max: cfg.contact_on,
            });
        }
        if cfg.anchor_switch_ratio.is_nan() || cfg.anchor_switch_ratio < 1.0 {
            return Err(WbiError::OutOfBounds {
                what: "anchor_switch_ratio".into(),
                value: cfg.anchor_switch_ratio,
                min: 1.0,
                max: f64::INFINITY,
            });
        }
        if model.base_dofs() != 6 {
            return Err(WbiError::NotImplemented("base estimation of a fixed-base model"));
        }
        let feet = cfg
            .feet
            .iter()
            .map(|f| model.frame(f).ok_or_else(|| WbiError::UnknownFrame(f.clone())))
            .collect::<Result<Vec<_>, _>>()?;
        let sensors = cfg
            .foot_sensors
            .iter()
            .map(|s| {
                model.ft_sensors.iter().position(|x| &x.name == s).ok_or_else(|| WbiError::UnknownSensor(s.clone()))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let imu_frame = match &cfg.imu {
            Some(f) => {
                if !(f.gain.is_finite() && (0.0..=1.0).contains(&f.gain)) {
                    return Err(WbiError::OutOfBounds { what: "imu gain".into(), value: f.gain, min: 0.0, max: 1.0 });
                }
                Some(model.frame(&f.frame).ok_or_else(|| WbiError::UnknownFrame(f.frame.clone()))?)
            }
            None => None,
        };
        let n = feet.len();
        Ok(BaseEstimator {
            imu_frame,
            contact: vec![true; n],
            wrenches: vec![Vector6::zeros(); n],
            feet,
            sensors,
            anchor: 0,
            anchor_pose: world_sole,
            st: State::zeros(model),
            data: Data::new(model),
            jac: DMatrix::zeros(6, model.nv()),
            rhs: Vector6::zeros(),
            cfg,
            switches: 0,
        })
    }

    /// Updates from joint positions and velocities and the F/T sensors' measurements (one
    /// per model sensor, their frames and directions); returns the base pose and velocity
    /// (MIXED) in `st`'s base fields, and leaves the whole state in `st`.
    pub fn update(
        &mut self,
        model: &Model,
        q: &[f64],
        qd: &[f64],
        ft: &[Force],
        st: &mut State,
    ) -> Result<(), DynamicsError> {
        self.update_with_imu(model, q, qd, ft, None, st)
    }

    /// [`BaseEstimator::update`] with the IMU's orientation (its frame in the world, any yaw),
    /// used when the configuration has [`ImuFusion`].
    pub fn update_with_imu(
        &mut self,
        model: &Model,
        q: &[f64],
        qd: &[f64],
        ft: &[Force],
        imu: Option<&nalgebra::Matrix3<f64>>,
        st: &mut State,
    ) -> Result<(), DynamicsError> {
        let nb = model.base_dofs();
        for (what, got) in [("joint positions", q.len()), ("joint velocities", qd.len())] {
            if got != model.n_joints() {
                return Err(DynamicsError::Size { what, got, expected: model.n_joints() });
            }
        }
        if st.joint_pos.len() != model.n_joints() || st.nu.len() != model.nv() {
            return Err(DynamicsError::Size { what: "state", got: st.nu.len(), expected: model.nv() });
        }
        if ft.len() != model.ft_sensors.len() {
            return Err(DynamicsError::Size {
                what: "F/T measurements",
                got: ft.len(),
                expected: model.ft_sensors.len(),
            });
        }
        self.st.joint_pos.copy_from_slice(q);
        self.st.nu.fill(0.0);
        self.st.nu.as_mut_slice()[nb..].copy_from_slice(qd);
        // Base pose from the anchored sole.
        self.st.base = Se3::IDENTITY;
        dynamics::forward_kinematics(model, &mut self.data, &self.st)?;
        let base_sole = dynamics::frame_pose(model, &self.data, self.feet[self.anchor])?;
        self.st.base = self.anchor_pose.compose(&base_sole.inverse());
        if let (Some(f), Some(r_imu), Some(fusion)) = (self.imu_frame, imu, &self.cfg.imu) {
            // The world's vertical in base axes, by kinematics and by the IMU.
            let base_imu = dynamics::frame_pose(model, &self.data, f)?.rot;
            let z = V3::new(0.0, 0.0, 1.0);
            let e_kin = self.st.base.rot.transpose() * z;
            let e_imu = (r_imu * base_imu.transpose()).transpose() * z;
            let axis = e_kin.cross(&e_imu);
            let angle = axis.norm().atan2(e_kin.dot(&e_imu));
            if axis.norm() > 1e-12 {
                let q = nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), fusion.gain * angle);
                // R' = R Qᵀ turns the base's vertical (Rᵀ z) towards the IMU's.
                self.st.base.rot *= q.matrix().transpose();
                self.anchor_pose = self.st.base.compose(&base_sole);
            }
        }
        dynamics::forward_kinematics(model, &mut self.data, &self.st)?;
        // Contacts from the feet's F/T sensors, at this pose.
        for (k, &s) in self.sensors.iter().enumerate() {
            let w = static_contact_wrench(model, &self.data, s, &ft[s])?;
            let sole = dynamics::frame_pose(model, &self.data, self.feet[k])?;
            self.wrenches[k] = wrench_at(&w, &sole.pos);
            let fz = self.wrenches[k][2];
            self.contact[k] = if self.contact[k] { fz > self.cfg.contact_off } else { fz > self.cfg.contact_on };
        }
        // The most loaded foot in contact, and whether it should take the anchor.
        let fz = |k: usize| self.wrenches[k][2];
        let heaviest = (0..self.feet.len()).filter(|&k| self.contact[k]).max_by(|&a, &b| fz(a).total_cmp(&fz(b)));
        let switch_to = match heaviest {
            Some(k) if !self.contact[self.anchor] => Some(k),
            Some(k) if k != self.anchor && fz(k) > self.cfg.anchor_switch_ratio * fz(self.anchor).max(0.0) => Some(k),
            _ => None,
        };
        if let Some(k) = switch_to {
            // Switch anchor: the new foot stays where the estimate puts it now.
            self.anchor_pose = dynamics::frame_pose(model, &self.data, self.feet[k])?;
            self.anchor = k;
            self.switches += 1;
        }
        // Base velocity: the soles in contact do not move, J_b ν_b = −J_j q̇ for each; the
        // anchor alone, or all of them weighted by their normal force.
        let total: f64 = (0..self.feet.len()).filter(|&k| self.contact[k]).map(|k| fz(k).max(0.0)).sum();
        let mut normal = Matrix6::zeros();
        let mut rhs = Vector6::zeros();
        for k in 0..self.feet.len() {
            let w = if !self.cfg.velocity_from_all_feet || total <= 0.0 {
                if k == self.anchor {
                    1.0
                } else {
                    continue;
                }
            } else if self.contact[k] {
                fz(k).max(0.0) / total
            } else {
                continue;
            };
            if w <= 0.0 {
                continue;
            }
            dynamics::frame_jacobian(model, &mut self.data, &self.st, self.feet[k])?;
            self.jac.copy_from(&self.data.jacobian);
            for r in 0..6 {
                self.rhs[r] = -(0..qd.len()).map(|c| self.jac[(r, nb + c)] * qd[c]).sum::<f64>();
            }
            for i in 0..6 {
                for j in 0..6 {
                    normal[(i, j)] += w * (0..6).map(|r| self.jac[(r, i)] * self.jac[(r, j)]).sum::<f64>();
                }
                rhs[i] += w * (0..6).map(|r| self.jac[(r, i)] * self.rhs[r]).sum::<f64>();
            }
        }
        let vb = normal.lu().solve(&rhs).ok_or(DynamicsError::Singular("the sole Jacobians' base blocks"))?;
        self.st.nu.as_mut_slice()[..6].copy_from_slice(vb.as_slice());
        st.base = self.st.base;
        st.joint_pos.copy_from(&self.st.joint_pos);
        st.nu.copy_from(&self.st.nu);
        Ok(())
    }

    /// The contact wrench of each foot at the last update: what the floor exerts on the
    /// robot, world-aligned axes at the sole frame's origin, force first (N, N m).
    pub fn contact_wrenches(&self) -> &[Vector6<f64>] {
        &self.wrenches
    }

    /// Which feet are in contact.
    pub fn contacts(&self) -> &[bool] {
        &self.contact
    }

    /// The anchor foot (index into the configured feet) and anchor switches so far.
    pub fn anchor(&self) -> (usize, u64) {
        (self.anchor, self.switches)
    }

    /// Restarts with the first foot anchored at `world_sole`.
    pub fn reset(&mut self, world_sole: Se3) {
        self.anchor = 0;
        self.anchor_pose = world_sole;
        self.contact.iter_mut().for_each(|c| *c = true);
    }
}

/// The base acceleration from an IMU, as iCub's estimator takes the floating base's motion from
/// it. Its inputs are the state (base pose and velocity as estimated, joints from encoders),
/// the joint accelerations, and the IMU's readings in its own frame:
/// - `gyro_dot`: the gyroscope's derivative (rad/s², filtered);
/// - `accel`: the accelerometer's proper acceleration `Rᵀ (p̈ − g)` (m/s²).
///
/// The base acceleration is returned MIXED: ṗ̈_B and ω̇_B, world axes. The rigid chain from the
/// base to the IMU gives it:
/// - `ω̇_B = ω̇_I − (J_ω,s s̈ + (J̇ν)_ω)`;
/// - `p̈_B = p̈_I + S(p_I − p_B) ω̇_B − (J_v,s s̈ + (J̇ν)_v)`, with `p̈_I = R accel + g`.
///
/// Gravity enters through the accelerometer. So the torques estimated from this acceleration
/// depend on the base's orientation only through the IMU's own (the world's vertical
/// cancels), and a drifting yaw changes nothing. `data` gets this state's kinematics.
#[allow(clippy::too_many_arguments)]
pub fn imu_base_acceleration(
    model: &Model,
    data: &mut Data,
    st: &State,
    joint_acc: &[f64],
    imu_frame: usize,
    gyro_dot: &V3,
    accel: &V3,
) -> Result<Vector6<f64>, DynamicsError> {
    let nb = model.base_dofs();
    if nb != 6 {
        return Err(DynamicsError::Size {
            what: "base DoFs (the IMU gives a floating base's motion)",
            got: nb,
            expected: 6,
        });
    }
    dynamics::check_len("joint accelerations", joint_acc.len(), model.n_joints())?;
    dynamics::check_finite("joint accelerations", joint_acc)?;
    dynamics::check_finite("gyroscope derivative", gyro_dot.as_slice())?;
    dynamics::check_finite("accelerometer", accel.as_slice())?;
    let jdnu = dynamics::frame_bias_acceleration(model, data, st, imu_frame)?;
    dynamics::frame_jacobian(model, data, st, imu_frame)?;
    let x = dynamics::frame_pose(model, data, imu_frame)?;
    let j = &data.jacobian;
    let joints = |r: usize| (0..joint_acc.len()).map(|k| j[(r, nb + k)] * joint_acc[k]).sum::<f64>();
    let lin_j = V3::new(joints(0), joints(1), joints(2)) + jdnu.lin;
    let ang_j = V3::new(joints(3), joints(4), joints(5)) + jdnu.ang;
    let w_dot = x.rot * gyro_dot - ang_j;
    let p_ddot_imu = x.rot * accel + model.gravity;
    let p_ddot = p_ddot_imu + (x.pos - st.base.pos).cross(&w_dot) - lin_j;
    Ok(Vector6::new(p_ddot.x, p_ddot.y, p_ddot.z, w_dot.x, w_dot.y, w_dot.z))
}
