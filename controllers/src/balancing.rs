//! Momentum-based balancing (thesis ch. 6), against the WBI traits only.
//!
//! Each step:
//! 1. **The desired momentum rate** (6.5), with the classical gains (6.6). The linear part
//!    drives the CoM to its reference with an integral (position) and a proportional
//!    (velocity) term; the angular part drives the angular momentum to zero:
//!    `Ḣ^d = [m ẍ_r − K_i m (x_G − x_r) − K_p m (ẋ_G − ẋ_r); −K_ω L_G]`.
//! 2. **The contact wrenches** of the feet that produce it with the least weighted norm, inside
//!    their friction pyramids and feet (`wrench_qp`, the persistent clarabel QP).
//! 3. **The torques** (6.17), which produce those wrenches under the rigid-contact constraint
//!    `J ν̇ + J̇ν = 0`, with the postural task (6.12) in the null space:
//!    `τ = Λ† [J M⁻¹ (h − Jᵀ f) − J̇ν] + N_Λ (ĝ_j − Ĵ_jᵀ f − K_d q̇ − K_p (q − q_r))`, where
//!    `Λ = J M⁻¹ B` and `N_Λ = 1 − Λ†Λ`.
//!
//!    (6.15) as printed leaves `J̇ν` outside the pseudo-inverse's bracket; (6.13) and (6.17)
//!    put it inside, which is what the constraint requires.
//!
//! The wrenches are computed in each contact patch's frame and applied at the sole frames
//! (world-aligned, about their origins), whose Jacobians the WBI gives. Nothing is allocated
//! per step by this code (the QP solver makes one allocation of its own).

use nalgebra::{DMatrix, DVector, Vector3, Vector6};
use wbi::dynamics::State;
use wbi::{ControlMode, JointSelector, RobotModel, Time, WholeBodyModel, WholeBodyRobot};

use crate::contact::{ContactPatch, Friction};
use crate::runner::{ControlError, Controller};
use crate::wrench_qp::{ContactPose, WrenchQp, WrenchStatus};

/// Gains, contacts and the CoM reference.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct BalancingConfig {
    /// The soles in contact (their URDF boxes give the patches).
    pub feet: Vec<String>,
    /// Friction of the contacts (the simulator's floor friction should match `mu`).
    pub friction: Friction,
    /// K_i of the CoM position (1/s²).
    pub k_com_position: f64,
    /// K_p of the CoM velocity (1/s).
    pub k_com_velocity: f64,
    /// K_ω of the angular momentum (1/s).
    pub k_angular: f64,
    /// Postural K_p of legs and torso (N m/rad), and of the arms.
    pub kp_legs: f64,
    /// Postural K_p of the arms (N m/rad). Stiffer than gravity compensation's: the arms must
    /// resist the momentum task's minimum-norm torques (at 10 N m/rad the left shoulder swung
    /// by more than a radian during the CoM sinusoid).
    pub kp_arms: f64,
    /// Postural K_d = K_p × this (s).
    pub kd_over_kp: f64,
    /// QP weights per contact variable: force (1/N²) and torque (1/(N m)²).
    pub force_weight: f64,
    /// Weight of the contact torques.
    pub torque_weight: f64,
    /// The postural task's gains: the plain ones of (6.12) (the default for now), whose zero
    /// dynamics the thesis shows unstable (§8.1), or Lemma 8.1's, which are not yet tuned to
    /// hold the simulated robot (docs/controllers.md).
    pub postural: Postural,
    /// Lemma 8.1: K_i^h on the angular momentum (1/s²), `∫ L_G dt` fed back (> 0).
    pub k_angular_integral: f64,
    /// Lemma 8.1: K̄_p (1/s²) of `K_p = K̄_p N_Λ M_j`.
    pub kbar_p: f64,
    /// Lemma 8.1: K̄_d (1/s) of `K_d = K̄_d N_Λ M_j`.
    pub kbar_d: f64,
    /// CoM reference: a sinusoid about the initial CoM, amplitude (m) per world axis.
    pub com_amplitude: [f64; 3],
    /// Its frequency (Hz).
    pub com_frequency: f64,
}

impl Default for BalancingConfig {
    fn default() -> Self {
        BalancingConfig {
            feet: vec!["l_sole".into(), "r_sole".into()],
            friction: Friction { mu: 1.0, torsional: 0.01, min_normal: 5.0 },
            k_com_position: 50.0,
            k_com_velocity: 14.0,
            k_angular: 2.0,
            kp_legs: 30.0,
            kp_arms: 50.0,
            kd_over_kp: 1.0 / 40.0,
            force_weight: 1.0,
            torque_weight: 100.0,
            postural: Postural::Plain,
            k_angular_integral: 5.0,
            kbar_p: 100.0,
            kbar_d: 20.0,
            com_amplitude: [0.0; 3],
            com_frequency: 0.0,
        }
    }
}

/// Which gains the postural task uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Postural {
    /// (6.12): `−K_d q̇ − K_p (q − q_r)` with diagonal gains, and no angular integral.
    #[default]
    Plain,
    /// Lemma 8.1: `K_p = K̄_p N_Λ M_j`, `K_d = K̄_d N_Λ M_j`, and `K_i^h > 0` on the angular
    /// momentum. The lemma is for one contact and a zero momentum reference; on two feet the
    /// same gains are used with the stacked contacts' `N_Λ`.
    Lemma81,
}

/// What the last step computed.
#[derive(Clone, Debug, Default)]
pub struct BalancingStatus {
    /// CoM and its reference (world).
    pub com: Vector3<f64>,
    /// The CoM reference.
    pub com_ref: Vector3<f64>,
    /// The centroidal momentum (linear, angular about the CoM).
    pub momentum: Vector6<f64>,
    /// Whether the QP met the demand, or how much it left.
    pub relaxed: Option<f64>,
    /// `‖q − q_r‖` (rad): what unstable zero dynamics make grow.
    pub posture_error: f64,
}

/// The buffers of one step (allocated at configure).
struct Work {
    rm: RobotModel,
    st: State,
    q: DVector<f64>,
    qd: DVector<f64>,
    q_ref: DVector<f64>,
    kp: DVector<f64>,
    kd: DVector<f64>,
    m: DMatrix<f64>,
    l: DMatrix<f64>,
    h: DVector<f64>,
    g: DVector<f64>,
    jc: DMatrix<f64>,
    jk: DMatrix<f64>,
    jdnu: DVector<f64>,
    /// M⁻¹ Jᵀ (nv × 6n_c), Λ (6n_c × n), Λ Λᵀ factor, and vectors.
    y: DMatrix<f64>,
    lam: DMatrix<f64>,
    s: DMatrix<f64>,
    f: DVector<f64>,
    jtf: DVector<f64>,
    rhs: DVector<f64>,
    /// Scratch of max(nv, 6 n_c).
    scratch: DVector<f64>,
    phi: DVector<f64>,
    tau: DVector<f64>,
    tau_out: Vec<f64>,
    poses: Vec<ContactPose>,
    sole_frames: Vec<usize>,
    patches: Vec<ContactPatch>,
    qp: WrenchQp,
    com0: Vector3<f64>,
    t0: Option<f64>,
    last_t: Option<f64>,
    /// `∫ L_G dt`.
    angular_integral: Vector3<f64>,
    /// M_j (K̄_d q̇ + K̄_p (q − q_r)), Lemma 8.1's postural term before its projection.
    post: DVector<f64>,
    mass: f64,
}

/// The controller.
pub struct MomentumBalancing {
    cfg: BalancingConfig,
    work: Option<Box<Work>>,
    status: BalancingStatus,
}

impl MomentumBalancing {
    /// A controller with this configuration (checked at [`Controller::configure`]).
    pub fn new(cfg: BalancingConfig) -> MomentumBalancing {
        MomentumBalancing { cfg, work: None, status: BalancingStatus::default() }
    }

    /// What the last step computed.
    pub fn status(&self) -> &BalancingStatus {
        &self.status
    }

    /// The contact wrenches of the last step (each in its patch's contact frame, force first).
    pub fn wrenches(&self) -> &[Vector6<f64>] {
        self.work.as_ref().map(|w| w.qp.wrenches()).unwrap_or(&[])
    }

    /// The torques of the last step.
    pub fn torques(&self) -> &[f64] {
        self.work.as_ref().map(|w| w.tau_out.as_slice()).unwrap_or(&[])
    }
}

fn comp(e: impl std::fmt::Display) -> ControlError {
    ControlError::Computation(e.to_string())
}

/// In-place Cholesky of the leading `n × n` block of `a` into its lower triangle.
fn cholesky(a: &mut DMatrix<f64>, n: usize) -> Result<(), ControlError> {
    for j in 0..n {
        let mut d = a[(j, j)];
        for k in 0..j {
            d -= a[(j, k)] * a[(j, k)];
        }
        if !(d > 0.0 && d.is_finite()) {
            return Err(ControlError::Computation("a matrix that must be positive definite is not".into()));
        }
        let d = d.sqrt();
        a[(j, j)] = d;
        for i in j + 1..n {
            let mut s = a[(i, j)];
            for k in 0..j {
                s -= a[(i, k)] * a[(j, k)];
            }
            a[(i, j)] = s / d;
        }
    }
    Ok(())
}

/// Solves `L Lᵀ x = b` in place, `L` the leading `n × n` lower triangle of `l`.
fn chol_solve(l: &DMatrix<f64>, n: usize, b: &mut [f64]) {
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= l[(i, k)] * b[k];
        }
        b[i] = s / l[(i, i)];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= l[(k, i)] * b[k];
        }
        b[i] = s / l[(i, i)];
    }
}

impl Controller for MomentumBalancing {
    fn configure(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        let c = &self.cfg;
        c.friction.validate().map_err(|e| ControlError::Config(e.to_string()))?;
        for (what, v) in [
            ("k_com_position", c.k_com_position),
            ("k_com_velocity", c.k_com_velocity),
            ("k_angular", c.k_angular),
            ("kp_legs", c.kp_legs),
            ("kp_arms", c.kp_arms),
            ("kd_over_kp", c.kd_over_kp),
            ("com_frequency", c.com_frequency),
            ("k_angular_integral", c.k_angular_integral),
            ("kbar_p", c.kbar_p),
            ("kbar_d", c.kbar_d),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ControlError::Config(format!("{what} = {v} must be finite and >= 0")));
            }
        }
        for (what, v) in [("force_weight", c.force_weight), ("torque_weight", c.torque_weight)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ControlError::Config(format!("{what} = {v} must be finite and > 0")));
            }
        }
        if c.com_amplitude.iter().any(|a| !a.is_finite()) {
            return Err(ControlError::Config("com_amplitude must be finite".into()));
        }
        let model = robot.model().clone();
        if model.base_dofs() != 6 {
            return Err(ControlError::Config("momentum-based balancing needs a floating base".into()));
        }
        if c.feet.is_empty() {
            return Err(ControlError::Config("no feet in contact".into()));
        }
        let patches = c
            .feet
            .iter()
            .map(|f| ContactPatch::from_sole_box(&model, f))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| ControlError::Config(e.to_string()))?;
        let sole_frames: Vec<usize> = patches.iter().map(|p| p.frame).collect();
        let weights =
            [c.force_weight, c.force_weight, c.force_weight, c.torque_weight, c.torque_weight, c.torque_weight];
        let qp = WrenchQp::new(&patches, &c.friction, weights, 1e4).map_err(|e| ControlError::Config(e.to_string()))?;
        let n = model.n_joints();
        let nv = model.nv();
        let nc = 6 * patches.len();
        let mut q = DVector::zeros(n);
        robot.joint_positions(&mut q)?;
        let kp = DVector::from_fn(n, |k, _| {
            let name = &model.joints[k].name;
            if name.contains("shoulder") || name.contains("elbow") || name.contains("wrist") {
                c.kp_arms
            } else {
                c.kp_legs
            }
        });
        let kd = &kp * c.kd_over_kp;
        let mass = model.total_mass();
        let mut work = Work {
            st: State::zeros(&model),
            rm: RobotModel::new(model),
            qd: DVector::zeros(n),
            q_ref: q.clone(),
            q,
            kp,
            kd,
            m: DMatrix::zeros(nv, nv),
            l: DMatrix::zeros(nv, nv),
            h: DVector::zeros(nv),
            g: DVector::zeros(nv),
            jc: DMatrix::zeros(nc, nv),
            jk: DMatrix::zeros(6, nv),
            jdnu: DVector::zeros(nc),
            y: DMatrix::zeros(nv, nc),
            lam: DMatrix::zeros(nc, n),
            s: DMatrix::zeros(nc, nc),
            f: DVector::zeros(nc),
            jtf: DVector::zeros(nv),
            rhs: DVector::zeros(nc),
            scratch: DVector::zeros(nv.max(nc)),
            phi: DVector::zeros(n),
            tau: DVector::zeros(n),
            tau_out: vec![0.0; n],
            poses: vec![ContactPose { rot: nalgebra::Matrix3::identity(), pos: Vector3::zeros() }; patches.len()],
            sole_frames,
            patches,
            qp,
            com0: Vector3::zeros(),
            t0: None,
            last_t: None,
            angular_integral: Vector3::zeros(),
            post: DVector::zeros(n),
            mass,
        };
        // The CoM reference is centred where the robot is now.
        read_state(&mut work, robot)?;
        work.com0 = work.rm.com()?;
        self.work = Some(Box::new(work));
        Ok(())
    }

    fn start(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        robot.set_control_mode(JointSelector::All, ControlMode::Torque)?;
        Ok(())
    }

    fn step(&mut self, t: Time, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        let c = &self.cfg;
        let Some(w) = self.work.as_deref_mut() else {
            return Err(ControlError::Config("step before configure".into()));
        };
        read_state(w, robot)?;
        let nv = w.m.nrows();
        let n = w.q.len();
        let nc = w.jc.nrows();
        w.rm.mass_matrix(&mut w.m)?;
        w.rm.bias_forces(&mut w.h)?;
        w.rm.gravity_forces(&mut w.g)?;
        for (k, &sole) in w.sole_frames.iter().enumerate() {
            w.rm.frame_jacobian(sole, &mut w.jk)?;
            w.jc.view_mut((6 * k, 0), (6, nv)).copy_from(&w.jk);
            let jd = w.rm.frame_bias_acceleration(sole)?;
            w.jdnu.rows_mut(6 * k, 6).copy_from(&jd);
            let x = w.rm.frame_pose(sole)?;
            let cp = w.patches[k].world_pose(&x);
            w.poses[k] = ContactPose { rot: cp.rot, pos: cp.pos };
        }
        let com = w.rm.com()?;
        let hmom = w.rm.centroidal_momentum()?;
        // 1. The desired momentum rate (6.5)-(6.6), on a CoM sinusoid about the start.
        let t0 = *w.t0.get_or_insert(t.0);
        let om = std::f64::consts::TAU * c.com_frequency;
        let s = t.0 - t0;
        let amp = Vector3::from(c.com_amplitude);
        let (x_r, xd_r, xdd_r) = if om > 0.0 {
            (w.com0 + amp * (om * s).sin(), amp * (om * (om * s).cos()), -amp * (om * om * (om * s).sin()))
        } else {
            (w.com0, Vector3::zeros(), Vector3::zeros())
        };
        let m = w.mass;
        let v_g = hmom.fixed_rows::<3>(0) / m;
        let lin = (xdd_r - (com - x_r) * c.k_com_position - (v_g - xd_r) * c.k_com_velocity) * m;
        let dt = w.last_t.map(|l| (t.0 - l).max(0.0)).unwrap_or(0.0);
        w.last_t = Some(t.0);
        let l_g = hmom.fixed_rows::<3>(3).into_owned();
        let mut ang = -l_g * c.k_angular;
        if c.postural == Postural::Lemma81 {
            w.angular_integral += l_g * dt;
            ang -= w.angular_integral * c.k_angular_integral;
        }
        let g = w.rm.model().gravity;
        // The contacts must produce Ḣ^d − m g.
        let rate = Vector6::new(lin.x - m * g.x, lin.y - m * g.y, lin.z - m * g.z, ang.x, ang.y, ang.z);
        // 2. The contact wrenches.
        let status = w.qp.solve(&w.poses, &com, &rate).map_err(comp)?;
        self.status = BalancingStatus {
            com,
            com_ref: x_r,
            momentum: hmom,
            posture_error: w.q.iter().zip(w.q_ref.iter()).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt(),
            relaxed: match status {
                WrenchStatus::Solved => None,
                WrenchStatus::Relaxed { residual } => Some(residual),
            },
        };
        // At each sole frame: world-aligned, about its origin.
        for k in 0..w.sole_frames.len() {
            let fk = w.qp.wrenches()[k];
            let p = &w.poses[k];
            let force = p.rot * fk.fixed_rows::<3>(0);
            let torque = p.rot * fk.fixed_rows::<3>(3);
            let x = w.rm.frame_pose(w.sole_frames[k])?;
            let moment = torque + (p.pos - x.pos).cross(&force);
            w.f.rows_mut(6 * k, 3).copy_from(&force);
            w.f.rows_mut(6 * k + 3, 3).copy_from(&moment);
        }
        // 3. The torques (6.17). M = L Lᵀ; Y = M⁻¹ Jᵀ; Λ = Yᵀ B.
        w.l.copy_from(&w.m);
        cholesky(&mut w.l, nv)?;
        for i in 0..nc {
            for r in 0..nv {
                w.scratch[r] = w.jc[(i, r)];
            }
            chol_solve(&w.l, nv, &mut w.scratch.as_mut_slice()[..nv]);
            for r in 0..nv {
                w.y[(r, i)] = w.scratch[r];
            }
        }
        for i in 0..nc {
            for k in 0..n {
                w.lam[(i, k)] = w.y[(6 + k, i)];
            }
        }
        // h − Jᵀ f, and the right-hand side J M⁻¹ (h − Jᵀ f) − J̇ν = Yᵀ (h − Jᵀ f) − J̇ν.
        w.jtf.gemv_tr(1.0, &w.jc, &w.f, 0.0);
        for i in 0..nc {
            let mut acc = -w.jdnu[i];
            for r in 0..nv {
                acc += w.y[(r, i)] * (w.h[r] - w.jtf[r]);
            }
            w.rhs[i] = acc;
        }
        // S = Λ Λᵀ = L_s L_sᵀ; Λ† z = Λᵀ S⁻¹ z.
        for i in 0..nc {
            for j in 0..=i {
                let v: f64 = (0..n).map(|k| w.lam[(i, k)] * w.lam[(j, k)]).sum();
                w.s[(i, j)] = v;
                w.s[(j, i)] = v;
            }
        }
        cholesky(&mut w.s, nc)?;
        chol_solve(&w.s, nc, w.rhs.as_mut_slice());
        w.tau.gemv_tr(1.0, &w.lam, &w.rhs, 0.0);
        // The postural task (6.12): φ = ĝ_j − Ĵ_jᵀ f − K_d q̇ − K_p (q − q_r), with
        // ĝ_j − Ĵ_jᵀ f = (g_j − J_jᵀ f) − M_bjᵀ M_b⁻¹ (g_b − J_bᵀ f).
        let mut gb = [0.0; 6];
        for (r, v) in gb.iter_mut().enumerate() {
            *v = w.g[r] - w.jtf[r];
        }
        let mb = w.m.fixed_view::<6, 6>(0, 0).into_owned();
        let mb_inv_gb = mb.cholesky().ok_or_else(|| comp("the base block of M is singular"))?.solve(&Vector6::from(gb));
        for k in 0..n {
            let mbj_t: f64 = (0..6).map(|r| w.m[(r, 6 + k)] * mb_inv_gb[r]).sum();
            w.phi[k] = w.g[6 + k] - w.jtf[6 + k] - mbj_t;
        }
        match c.postural {
            Postural::Plain => {
                for k in 0..n {
                    w.phi[k] -= w.kd[k] * w.qd[k] + w.kp[k] * (w.q[k] - w.q_ref[k]);
                }
            }
            Postural::Lemma81 => {
                // −N_Λ M_j (K̄_d q̇ + K̄_p (q − q_r)).
                for k in 0..n {
                    w.scratch[k] = c.kbar_d * w.qd[k] + c.kbar_p * (w.q[k] - w.q_ref[k]);
                }
                for i in 0..n {
                    w.post[i] = (0..n).map(|k| w.m[(6 + i, 6 + k)] * w.scratch[k]).sum();
                }
                w.rhs.gemv(1.0, &w.lam, &w.post, 0.0);
                chol_solve(&w.s, nc, w.rhs.as_mut_slice());
                w.phi -= &w.post;
                w.phi.gemv_tr(1.0, &w.lam, &w.rhs, 1.0);
            }
        }
        // N_Λ φ = φ − Λᵀ S⁻¹ Λ φ.
        w.rhs.gemv(1.0, &w.lam, &w.phi, 0.0);
        chol_solve(&w.s, nc, w.rhs.as_mut_slice());
        w.tau += &w.phi;
        w.tau.gemv_tr(-1.0, &w.lam, &w.rhs, 1.0);
        if w.tau.iter().any(|v| !v.is_finite()) {
            return Err(comp("non-finite torques (nothing sent)"));
        }
        w.tau_out.copy_from_slice(w.tau.as_slice());
        robot.set_references(JointSelector::All, &w.tau_out)?;
        Ok(())
    }

    fn stop(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        robot.set_control_mode(JointSelector::All, ControlMode::Position)?;
        Ok(())
    }
}

/// The robot's state into the model.
fn read_state(w: &mut Work, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
    robot.joint_positions(&mut w.q)?;
    robot.joint_velocities(&mut w.qd)?;
    w.st.base = robot.base_pose()?.value;
    let vb = robot.base_velocity()?.value;
    w.st.joint_pos.copy_from(&w.q);
    w.st.nu.rows_mut(0, 6).copy_from(&vb);
    w.st.nu.rows_mut(6, w.qd.len()).copy_from(&w.qd);
    w.rm.set_state(&w.st)?;
    Ok(())
}
