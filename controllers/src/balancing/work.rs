//! The balancing controller's state between steps (every buffer allocated at configure),
//! and the linear algebra and inverse kinematics its equations share.

use nalgebra::{DMatrix, DVector, Vector3, Vector6};
use wbi::dynamics::State;
use wbi::spatial::Se3;
use wbi::{RobotModel, WholeBodyModel, WholeBodyRobot};

use super::config::{BalancingConfig, ForceChoice, JointMove};
use crate::contact::ContactPatch;
use crate::linalg::chol_solve;
use crate::runner::ControlError;
use crate::wrench_qp::{ContactPose, WrenchQp};

/// What the last step computed.
#[derive(Clone, Debug, Default)]
pub struct BalancingStatus {
    /// CoM and its reference (world).
    pub com: Vector3<f64>,
    /// The CoM reference.
    pub com_ref: Vector3<f64>,
    /// Its velocity: the momentum reference is `(m ẋ_r, 0)`.
    pub com_ref_velocity: Vector3<f64>,
    /// The centroidal momentum (linear, angular about the CoM).
    pub momentum: Vector6<f64>,
    /// Whether the QP met the demand, or how much it left.
    pub relaxed: Option<f64>,
    /// `‖q − q_r‖` (rad): what unstable zero dynamics make grow.
    pub posture_error: f64,
}

/// The buffers of one set of contacts (allocated at configure; `n_c` its contacts).
pub(super) struct ContactSet {
    /// Indices into the configured feet.
    pub(super) members: Vec<usize>,
    pub(super) sole_frames: Vec<usize>,
    pub(super) patches: Vec<ContactPatch>,
    pub(super) poses: Vec<ContactPose>,
    pub(super) qp: WrenchQp,
    /// The stacked sole Jacobians (6n_c × nv) and J̇ν.
    pub(super) jc: DMatrix<f64>,
    pub(super) jdnu: DVector<f64>,
    /// M⁻¹ Jᵀ (nv × 6n_c), Λ = J M⁻¹ B (6n_c × n), the factor of S = Λ Lᵀ.
    pub(super) y: DMatrix<f64>,
    pub(super) lam: DMatrix<f64>,
    /// L of the pseudo-inverse `Λ† = Lᵀ S⁻¹`, stored transposed like Λ (6n_c × n).
    pub(super) lt: DMatrix<f64>,
    pub(super) s: DMatrix<f64>,
    /// The wrenches in the patches' frames, stacked, and a scratch of 6n_c.
    pub(super) f: DVector<f64>,
    pub(super) rhs: DVector<f64>,
    /// The torques are `τ = A f + b`, f the stacked sole wrenches (n × 6n_c); A with the
    /// wrenches in the patches' frames (what the QP solves for); the least-torque objective
    /// AᵀA, Aᵀb.
    pub(super) a: DMatrix<f64>,
    pub(super) a_contact: DMatrix<f64>,
    pub(super) hessian: DMatrix<f64>,
    /// The planned normal forces, low-passed, for the CoP weighting (NaN: none yet).
    pub(super) fz_filtered: Vec<f64>,
    pub(super) linear: DVector<f64>,
    /// M_b⁻¹ [M_bj  J_bᵀ] (6 × (n + 6n_c)).
    pub(super) mb_inv: DMatrix<f64>,
    /// Ĵ_jᵀ (n × 6n_c), Jᵀ (nv × 6n_c) and a 6n_c × 6n_c scratch.
    pub(super) jhat_t: DMatrix<f64>,
    pub(super) jc_t: DMatrix<f64>,
    pub(super) w_nc: DMatrix<f64>,
}

impl ContactSet {
    pub(super) fn new(
        members: Vec<usize>,
        all: &[ContactPatch],
        c: &BalancingConfig,
        nv: usize,
        n: usize,
    ) -> Result<ContactSet, ControlError> {
        let patches: Vec<ContactPatch> = members.iter().map(|&k| all[k].clone()).collect();
        let weights =
            [c.force_weight, c.force_weight, c.normal_force_weight, c.torque_weight, c.torque_weight, c.torque_weight];
        let mut qp =
            WrenchQp::new(&patches, &c.friction, weights, 1e4).map_err(|e| ControlError::Config(e.to_string()))?;
        if c.force_choice == ForceChoice::MinTorqueNorm {
            qp = qp.with_quadratic_objective().map_err(|e| ControlError::Config(e.to_string()))?;
        }
        let nc = 6 * patches.len();
        Ok(ContactSet {
            sole_frames: patches.iter().map(|p| p.frame).collect(),
            poses: vec![ContactPose { rot: nalgebra::Matrix3::identity(), pos: Vector3::zeros() }; patches.len()],
            patches,
            members,
            qp,
            jc: DMatrix::zeros(nc, nv),
            jdnu: DVector::zeros(nc),
            y: DMatrix::zeros(nv, nc),
            lam: DMatrix::zeros(nc, n),
            lt: DMatrix::zeros(nc, n),
            s: DMatrix::zeros(nc, nc),
            f: DVector::zeros(nc),
            rhs: DVector::zeros(nc),
            a: DMatrix::zeros(n, nc),
            a_contact: DMatrix::zeros(n, nc),
            hessian: DMatrix::zeros(nc, nc),
            fz_filtered: vec![f64::NAN; nc / 6],
            linear: DVector::zeros(nc),
            mb_inv: DMatrix::zeros(6, n + nc),
            jhat_t: DMatrix::zeros(n, nc),
            jc_t: DMatrix::zeros(nv, nc),
            w_nc: DMatrix::zeros(nc, nc),
        })
    }
}

/// A [`JointMove`] resolved to its joint's index.
pub(super) struct Move {
    pub(super) joint: usize,
    pub(super) cfg: JointMove,
}

/// The buffers of one step (allocated at configure).
pub(super) struct Work {
    pub(super) rm: RobotModel,
    pub(super) st: State,
    pub(super) q: DVector<f64>,
    pub(super) qd: DVector<f64>,
    /// The postural reference now, and at the start.
    pub(super) q_ref: DVector<f64>,
    pub(super) q0: DVector<f64>,
    /// The postural reference's rate.
    pub(super) qd_ref: DVector<f64>,
    pub(super) kp: DVector<f64>,
    pub(super) kd: DVector<f64>,
    pub(super) m: DMatrix<f64>,
    pub(super) l: DMatrix<f64>,
    pub(super) h: DVector<f64>,
    pub(super) g: DVector<f64>,
    pub(super) jk: DMatrix<f64>,
    /// Scratch of max(nv, 6 n_c).
    pub(super) scratch: DVector<f64>,
    pub(super) phi: DVector<f64>,
    pub(super) b: DVector<f64>,
    pub(super) tau: DVector<f64>,
    pub(super) tau_out: Vec<f64>,
    /// The contact sets: all feet, and (with a foot lift) the others; the one in use.
    pub(super) sets: Vec<ContactSet>,
    pub(super) active: usize,
    /// The lifted foot's index in `sets[0]`, and the transfer's progress (0 to 1).
    pub(super) lift: Option<(usize, f64)>,
    /// During a transfer by a smoothing coefficient, `c` (1 to 0) and whether it also scales
    /// the map the least-torque objective sees ([`super::LoadTransfer`]); otherwise `None`.
    pub(super) smoothing: Option<(f64, bool)>,
    /// The wrenches the torques are made of (the active set's, or the transfer's blend), in
    /// the active set's order (room for every foot).
    pub(super) wrenches: Vec<Vector6<f64>>,
    /// The CoM shift's horizontal displacement (world) at full shift, and the postural
    /// reference's at full shift.
    pub(super) com_shift: Vector3<f64>,
    pub(super) shift_posture: DVector<f64>,
    pub(super) moves: Vec<Move>,
    /// When the contact set switched (s), and `q − q_r` then.
    pub(super) switched_at: Option<f64>,
    pub(super) switch_offset: DVector<f64>,
    /// The hand tasks: start, duration and the posture change at their end.
    pub(super) hands: Vec<(f64, f64, DVector<f64>)>,
    pub(super) com0: Vector3<f64>,
    pub(super) t0: Option<f64>,
    pub(super) last_t: Option<f64>,
    /// `∫ L_G dt`.
    pub(super) angular_integral: Vector3<f64>,
    /// (8.5): the angular rows of J̄_G at the reference posture (3 × n).
    pub(super) jg_bar: DMatrix<f64>,
    pub(super) post: DVector<f64>,
    pub(super) post_d: DVector<f64>,
    pub(super) mass: f64,
}

/// A configuration error's message under the key it is about.
pub(super) fn under_key(key: &str, e: ControlError) -> ControlError {
    match e {
        ControlError::Config(m) => ControlError::Config(format!("{key}: {m}")),
        other => ControlError::Config(format!("{key}: {other}")),
    }
}

pub(super) fn comp(e: impl std::fmt::Display) -> ControlError {
    ControlError::Computation(e.to_string())
}

/// The quintic envelope `10u³ − 15u⁴ + 6u⁵`, `u = s / duration`, and its first two time
/// derivatives: from 0 to 1 with zero velocity and acceleration at both ends.
pub(super) fn ramp(s: f64, duration: f64) -> (f64, f64, f64) {
    if duration <= 0.0 || s >= duration {
        return (1.0, 0.0, 0.0);
    }
    let u = (s / duration).max(0.0);
    let e = u * u * u * (10.0 - 15.0 * u + 6.0 * u * u);
    let de = 30.0 * u * u * (1.0 - u) * (1.0 - u) / duration;
    let dde = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u) / (duration * duration);
    (e, de, dde)
}

/// `out = M̄_j x = M_jj x − M_jbᵀ (M_b⁻¹ M_bj) x`, `mb_inv`'s first n columns holding
/// `M_b⁻¹ M_bj`: two matrix-vector products, without forming `M̄_j`.
pub(super) fn mbar_times(
    m: &DMatrix<f64>,
    mb_inv: &DMatrix<f64>,
    x: &nalgebra::DVectorView<f64>,
    out: &mut DVector<f64>,
) {
    let n = out.len();
    let mut y = Vector6::zeros();
    for r in 0..6 {
        y[r] = (0..n).map(|k| mb_inv[(r, k)] * x[k]).sum();
    }
    out.gemv(1.0, &m.view((6, 6), (n, n)), x, 0.0);
    out.gemv_tr(-1.0, &m.view((0, 6), (6, n)), &y, 1.0);
}

/// `x ← N_Λ x = x − Lᵀ S⁻¹ Λ x`, the projection onto the null space of the set's
/// `Λ = J M⁻¹ B` along the range of the chosen pseudo-inverse ([`Projector`]).
pub(super) fn project_nullspace(set: &mut ContactSet, x: &mut DVector<f64>) {
    let nc = set.jc.nrows();
    set.rhs.gemv(1.0, &set.lam, x, 0.0);
    chol_solve(&set.s, nc, set.rhs.as_mut_slice());
    x.gemv_tr(-1.0, &set.lt, &set.rhs, 1.0);
}

/// (8.5)'s map at the reference posture: with the first foot fixed, the base velocity is
/// `−J_b⁻¹ J_j q̇`, so `H = (A_j − A_b J_b⁻¹ J_j) q̇ = J̄_G q̇`; its angular rows into `jg_bar`.
/// Runs once, at configure (it allocates).
pub(super) fn reduced_momentum_map(w: &mut Work) -> Result<(), ControlError> {
    let model = w.rm.model();
    let (nv, n) = (model.nv(), model.n_joints());
    let mut cmm = DMatrix::zeros(6, nv);
    w.rm.centroidal_momentum_matrix(&mut cmm)?;
    let mut j = DMatrix::zeros(6, nv);
    w.rm.frame_jacobian(w.sets[0].sole_frames[0], &mut j)?;
    let jb = j.fixed_view::<6, 6>(0, 0).into_owned();
    let jb_inv = jb.try_inverse().ok_or_else(|| comp("the foot Jacobian's base block is singular"))?;
    let jj = j.columns(6, n).into_owned();
    let base = -(jb_inv * jj);
    let jg = cmm.columns(6, n) + cmm.fixed_columns::<6>(0) * base;
    w.jg_bar.copy_from(&jg.rows(3, 3));
    Ok(())
}

/// The posture (base and joints) with the first contact set's feet at their current poses,
/// the CoM at `target` and frames' origins at points, nearest the posture `from`:
/// Gauss-Newton on the base pose and the joints, each step the least-norm correction of the
/// task errors plus a pull towards the current joints in what the tasks leave free. Runs at
/// configure (it allocates); leaves the model at the current state again.
pub(super) fn posture_for(
    w: &mut Work,
    target: &Vector3<f64>,
    from: &State,
    hands: &[(usize, Vector3<f64>)],
) -> Result<State, ControlError> {
    let model = w.rm.model().clone();
    let (nv, n) = (model.nv(), model.n_joints());
    let soles = w.sets[0].sole_frames.clone();
    let now = w.st.clone();
    w.rm.set_state(&now)?;
    let goals: Vec<Se3> = soles.iter().map(|&f| w.rm.frame_pose(f)).collect::<Result<_, _>>()?;
    let start = from.clone();
    let mut st = start.clone();
    st.nu.fill(0.0);
    // The CoM's three coordinates (its height too stays the reference's), then the hand's.
    let feet_rows = 6 * soles.len();
    let rows = feet_rows + 3 + 3 * hands.len();
    let (mut a, mut e) = (DMatrix::zeros(rows, nv), DVector::zeros(rows));
    let (mut jf, mut jc) = (DMatrix::zeros(6, nv), DMatrix::zeros(3, nv));
    let mut converged = false;
    for _ in 0..400 {
        w.rm.set_state(&st)?;
        for (k, (&f, goal)) in soles.iter().zip(&goals).enumerate() {
            let x = w.rm.frame_pose(f)?;
            w.rm.frame_jacobian(f, &mut jf)?;
            a.view_mut((6 * k, 0), (6, nv)).copy_from(&jf);
            let rot = nalgebra::Rotation3::from_matrix_unchecked(x.rot * goal.rot.transpose()).scaled_axis();
            e.fixed_rows_mut::<3>(6 * k).copy_from(&(x.pos - goal.pos));
            e.fixed_rows_mut::<3>(6 * k + 3).copy_from(&rot);
        }
        let com = w.rm.com()?;
        w.rm.com_jacobian(&mut jc)?;
        a.view_mut((feet_rows, 0), (3, nv)).copy_from(&jc);
        e.fixed_rows_mut::<3>(feet_rows).copy_from(&(com - target));
        for (k, &(frame, goal)) in hands.iter().enumerate() {
            w.rm.frame_jacobian(frame, &mut jf)?;
            a.view_mut((feet_rows + 3 + 3 * k, 0), (3, nv)).copy_from(&jf.rows(0, 3));
            e.fixed_rows_mut::<3>(feet_rows + 3 + 3 * k).copy_from(&(w.rm.frame_pose(frame)?.pos - goal));
        }
        // A micrometre (and microradian): the pull's steps leave ~1e-7 of the feet's error.
        if e.norm() < 1e-6 {
            converged = true;
            break;
        }
        // Δν = d + Aᵀ (A Aᵀ)⁻¹ (−e − A d), d pulling the joints back towards the start.
        let mut d = DVector::zeros(nv);
        for k in 0..n {
            d[6 + k] = -0.1 * (st.joint_pos[k] - start.joint_pos[k]);
        }
        let aat = &a * a.transpose() + DMatrix::identity(rows, rows) * 1e-12;
        let lam = aat.cholesky().ok_or_else(|| comp("the posture's tasks are singular"))?.solve(&(-&e - &a * &d));
        let mut dnu = d + a.transpose() * lam;
        // Steps of at most 0.05 (m, rad): the linearization holds.
        let norm = dnu.norm();
        if norm > 0.05 {
            dnu *= 0.05 / norm;
        }
        st.base.pos += dnu.fixed_rows::<3>(0);
        let dr = nalgebra::Rotation3::from_scaled_axis(dnu.fixed_rows::<3>(3).into_owned());
        st.base.rot = dr.matrix() * st.base.rot;
        for k in 0..n {
            st.joint_pos[k] += dnu[6 + k];
        }
    }
    w.rm.set_state(&now)?;
    if !converged {
        return Err(ControlError::Config(
            "no posture meets the task with the feet kept and the CoM at its reference".into(),
        ));
    }
    Ok(st)
}

/// The robot's state into the model.
pub(super) fn read_state(w: &mut Work, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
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
