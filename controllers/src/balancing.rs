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
use wbi::spatial::Se3;
use wbi::{ControlMode, JointSelector, RobotModel, Time, WholeBodyModel, WholeBodyRobot};

use crate::contact::{ContactPatch, Friction};
use crate::linalg::{chol_solve, cholesky};
use crate::runner::{ControlError, Controller};
use crate::wrench_qp::{ContactPose, Objective, WrenchQp, WrenchStatus};

/// Gains, contacts and the CoM reference.
///
/// The thesis's two postural choices are combinations of two settings:
/// - **the plain gains** ((6.6) and (6.12), whose zero dynamics §8.1 shows unstable):
///   `k_angular_integral = 0` and `postural = "diagonal"`;
/// - **Lemma 8.1's**: `k_angular_integral > 0` ((8.2a)) and `postural = "projected"`
///   ((8.2b)-(8.2c)).
///
/// The default is the angular integral of (8.2a) with the diagonal postural gains: on the
/// simulated robot, 5 % off its model and controlled at 100 Hz, it is the one that holds
/// (docs/controllers.md gives the measurements of all three).
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct BalancingConfig {
    /// The soles in contact (their URDF boxes give the patches).
    pub feet: Vec<String>,
    /// Friction of the contacts (the simulator's floor friction should match `mu`).
    pub friction: Friction,
    /// How far inside the feet's edges the CoPs must stay (m): the patches' rectangles are
    /// shrunk by this much, against model and torque errors.
    pub cop_margin: f64,
    /// K_i of the CoM position (1/s²).
    pub k_com_position: f64,
    /// K_p of the CoM velocity (1/s).
    pub k_com_velocity: f64,
    /// K_ω of the angular momentum (1/s).
    pub k_angular: f64,
    /// K_i^h of the angular momentum's integral (1/s²), `∫ L_G dt` fed back: 0 is (6.6)'s
    /// choice; Lemma 8.1 needs it > 0 (8.2a).
    pub k_angular_integral: f64,
    /// How `∫ L_G dt` is obtained: integrated, or (8.5)'s approximation.
    pub angular_integral: AngularIntegral,
    /// The postural task's gains: diagonal (6.12), or Lemma 8.1's projected ones.
    pub postural: Postural,
    /// Diagonal postural K_p of legs and torso (N m/rad).
    pub kp_legs: f64,
    /// Diagonal postural K_p of the arms (N m/rad). Stiffer than gravity compensation's: the
    /// arms must resist the momentum task's minimum-norm torques (at 10 N m/rad the left
    /// shoulder swung by more than a radian during the CoM sinusoid).
    pub kp_arms: f64,
    /// Diagonal postural K_d = K_p × this (s). At 100 Hz the band that held the simulated
    /// robot over 16 seeds is about 0.035-0.05: at 0.025 light feet rocked on 2 of 16, at
    /// 0.07 the arms' damping goes unstable in discrete time (K_d dt / I near 2).
    pub kd_over_kp: f64,
    /// Lemma 8.1: K̄_p (1/s²) of `K_p = K̄_p N_Λ M̄_j`.
    pub kbar_p: f64,
    /// Lemma 8.1: K̄_d (1/s) of `K_d = K̄_d N_Λ M̄_j`.
    pub kbar_d: f64,
    /// Which of the wrenches that meet the momentum rate (ch. 7).
    pub force_choice: ForceChoice,
    /// Whether the wrenches obey the contact inequalities (friction, CoP, normal force); without
    /// them they come in closed form, as (6.16) and (6.24).
    pub inequalities: bool,
    /// QP weights per contact variable: tangential force (1/N²) and torque (1/(N m)²).
    pub force_weight: f64,
    /// Weight of the normal force (1/N²). Below the tangential one it lets the QP move the
    /// vertical load between the feet as statics asks, rather than keep it even and move the
    /// CoPs instead.
    pub normal_force_weight: f64,
    /// Weight of the contact torques.
    pub torque_weight: f64,
    /// Scale each contact's torque weights by `(m g / n_c / f_z)²`, its last normal force
    /// `f_z` (at least a quarter of `m g / n_c`, so at most 16 times): the cost of a contact torque becomes that of its CoP's
    /// displacement, so a lightly loaded foot keeps its CoP near the centre and the loaded
    /// one takes the moments. Without it the least weighted norm splits the torques evenly,
    /// driving the light foot's CoP to its edge (thesis ch. 7's sensitivity).
    pub cop_weighting: bool,
    /// Minimum torque norm: the weighted wrench norm added with this factor, so that the
    /// problem stays strictly convex.
    pub torque_norm_regularization: f64,
    /// CoM reference: a sinusoid about the initial CoM, amplitude (m) per world axis.
    pub com_amplitude: [f64; 3],
    /// Its frequency (Hz).
    pub com_frequency: f64,
    /// The sinusoid's amplitude rises from zero over this time (s), smoothly (a quintic), so
    /// that the reference starts at rest instead of with a step in velocity.
    pub com_ramp: f64,
    /// When the sinusoid starts (s from the first step; e.g. after a foot has lifted).
    pub com_start: f64,
    /// The pseudo-inverse of (6.17)-(6.18) and its null-space projector.
    pub projector: Projector,
    /// A smooth shift of the CoM reference towards a foot (added to the sinusoid).
    pub com_shift: Option<ComShift>,
    /// A foot leaving contact (thesis ch. 9): its load transferred away, then dropped from
    /// the contact set.
    pub foot_lift: Option<FootLift>,
    /// Moves of the postural reference, joint by joint (e.g. lifting the free leg, moving
    /// the arms).
    pub posture_moves: Vec<JointMove>,
    /// Hand (or any frame's) position tasks through inverse kinematics feeding the postural
    /// reference (§6.1.2.3).
    pub hand_tasks: Vec<HandTask>,
}

/// A frame's origin moved by `offset` (m, world) from where it is at configure, along a
/// quintic from `start` over `duration`: at configure, inverse kinematics finds the posture
/// nearest the start with the feet where they are, the CoM at its start and the frame at the
/// target; the postural reference then moves to it (Lemma 8.1 with `q_r` set by a Cartesian
/// task, as §6.1.2.3 does). Several tasks: in order of start, each solved from the posture
/// the earlier ones reach while holding their targets.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct HandTask {
    /// The frame (e.g. `r_hand`).
    pub frame: String,
    /// Start (s after the controller's first step).
    pub start: f64,
    /// Duration (s, > 0).
    pub duration: f64,
    /// The displacement of the frame's origin (m, world).
    pub offset: [f64; 3],
}

/// The CoM reference moved, from its start, `fraction` of the way to above a foot's patch
/// centre (horizontally), along a quintic from `start` over `duration` seconds.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct ComShift {
    /// The foot (one of `feet`).
    pub foot: String,
    /// Start (s after the controller's first step).
    pub start: f64,
    /// Duration (s, > 0).
    pub duration: f64,
    /// Fraction of the way (1: above the patch centre).
    pub fraction: f64,
    /// Move the postural reference with it, to the posture (from inverse kinematics at
    /// configure) that puts the CoM there with both feet where they are, nearest the start:
    /// the posture then follows the CoM instead of pulling it back (§6.1.2.3's Cartesian tasks
    /// mapped to joint references).
    #[serde(default = "yes")]
    pub with_posture: bool,
}

fn yes() -> bool {
    true
}

/// A foot leaving contact: from `start`, over `transfer` seconds, its wrench's weights in the
/// QP rise smoothly (by `1 / (1 − e)²`, `e` a quintic from 0 to 1) and its minimum normal
/// force falls to zero, so the QP moves its load to the other feet; then the foot leaves the
/// contact set, and the postural task may lift it.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct FootLift {
    /// The foot (one of `feet`, not the only one).
    pub foot: String,
    /// Start (s after the controller's first step).
    pub start: f64,
    /// Duration of the load transfer (s, > 0).
    pub transfer: f64,
}

/// A joint's postural reference moved from its start value by `offset` (rad) along a
/// quintic from `start` over `duration`, plus a sinusoid of `amplitude` (rad) and
/// `frequency` (Hz) that rises with the same quintic.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct JointMove {
    /// The joint's name.
    pub joint: String,
    /// Start (s after the controller's first step).
    pub start: f64,
    /// Duration of the move (s, > 0).
    pub duration: f64,
    /// Offset (rad).
    pub offset: f64,
    /// Sinusoid amplitude (rad).
    pub amplitude: f64,
    /// Sinusoid frequency (Hz).
    pub frequency: f64,
}

impl Default for JointMove {
    fn default() -> Self {
        JointMove { joint: String::new(), start: 0.0, duration: 1.0, offset: 0.0, amplitude: 0.0, frequency: 0.0 }
    }
}

impl Default for BalancingConfig {
    fn default() -> Self {
        BalancingConfig {
            feet: vec!["l_sole".into(), "r_sole".into()],
            friction: Friction { mu: 1.0, torsional: 0.01, min_normal: 5.0 },
            cop_margin: 0.01,
            k_com_position: 50.0,
            // Under critical damping (14): at 100 Hz on one foot, 14 makes the planned CoP
            // flip between the foot's edges tick to tick.
            k_com_velocity: 7.0,
            // 2 √K_i^h: the angular loop critically damped.
            k_angular: 9.0,
            k_angular_integral: 20.0,
            angular_integral: AngularIntegral::Integrated,
            postural: Postural::Projected,
            kp_legs: 30.0,
            kp_arms: 50.0,
            kd_over_kp: 0.04,
            kbar_p: 100.0,
            kbar_d: 20.0,
            force_choice: ForceChoice::MinWrenchNorm,
            inequalities: true,
            force_weight: 1.0,
            normal_force_weight: 1.0,
            torque_weight: 100.0,
            cop_weighting: true,
            torque_norm_regularization: 1e-3,
            com_amplitude: [0.0; 3],
            com_frequency: 0.0,
            com_ramp: 1.0,
            com_start: 0.0,
            projector: Projector::Inertia,
            com_shift: None,
            foot_lift: None,
            posture_moves: Vec::new(),
            hand_tasks: Vec::new(),
        }
    }
}

impl BalancingConfig {
    /// The thesis's plain gains (6.6): no angular integral, diagonal postural gains, the
    /// least-norm projector (the §8.1 divergence probe).
    pub fn plain() -> BalancingConfig {
        BalancingConfig {
            k_angular_integral: 0.0,
            k_angular: 2.0,
            postural: Postural::Diagonal,
            projector: Projector::MinimumNorm,
            ..Default::default()
        }
    }

    /// Lemma 8.1's gains, the default: the angular integral (8.2a) and the projected postural
    /// gains (8.2b)-(8.2c), with the inertia-weighted projector (with the least-norm one they
    /// do not hold the 5 %-wrong robot: see [`Projector::Inertia`]).
    pub fn integral_projected() -> BalancingConfig {
        BalancingConfig { postural: Postural::Projected, projector: Projector::Inertia, ..Default::default() }
    }

    /// The angular integral (8.2a) with the diagonal postural gains (6.12) and the thesis's
    /// least-norm projector: Lemma 8.1's first half only.
    pub fn integral_diagonal() -> BalancingConfig {
        BalancingConfig { postural: Postural::Diagonal, projector: Projector::MinimumNorm, ..Default::default() }
    }
}

/// Which gains the postural task uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Postural {
    /// (6.12): `−K_d (q̇ − q̇_r) − K_p (q − q_r)` with diagonal gains.
    Diagonal,
    /// Lemma 8.1 (8.2b)-(8.2c): `K_p = K̄_p N_Λ M̄_j`, `K_d = K̄_d N_Λ M̄_j`, with `M̄_j` the joint
    /// block of Lemma 7.1's decoupled mass matrix, `M_jj − M_jb M_b⁻¹ M_bj`. The lemma is for
    /// one contact; on two feet `N_Λ` is the projector of both feet's stacked constraints.
    #[default]
    Projected,
}

/// The pseudo-inverse `Λ†` of `Λ = J M⁻¹ B` in (6.17), and with it the projector
/// `N_Λ = 1 − Λ† Λ` of the postural torque (any right inverse meets the contact constraint).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Projector {
    /// The thesis's least-norm `Λ† = Λᵀ (Λ Λᵀ)⁻¹`: `N_Λ` is orthogonal.
    MinimumNorm,
    /// The least `τᵀ M̄_j⁻¹ τ` (dynamically consistent) `Λ† = M̄_j Λᵀ (Λ M̄_j Λᵀ)⁻¹`. Then
    /// `N_Λ M̄_j = M̄_j − Ĵ_jᵀ (Ĵ_j M̄_j⁻¹ Ĵ_jᵀ)⁻¹ Ĵ_j` is the constrained joint inertia, symmetric,
    /// and Lemma 8.1's gains leave to the momentum task the joint directions contact forces
    /// move (`M̄_j⁻¹ Ĵ_jᵀ`) rather than `M̄_j⁻² Ĵ_jᵀ`, which the light arms dominate.
    #[default]
    Inertia,
}

/// How the angular momentum's integral is obtained.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum AngularIntegral {
    /// Summed tick by tick.
    #[default]
    Integrated,
    /// (8.5): `∫ H dt ≈ J̄_G(q_r) (q − q_r)`, with `J̄_G` the momentum's joint map under the
    /// first foot's constraint at the reference posture: no integration of measurement noise.
    Approximated,
}

/// Which contact wrenches, of all those meeting the momentum rate (ch. 7).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ForceChoice {
    /// The least weighted wrench norm ((6.16) with γ = 0).
    #[default]
    MinWrenchNorm,
    /// The least joint-torque norm ((6.24)): the torques of (6.17) are affine in the wrenches.
    MinTorqueNorm,
}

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
struct ContactSet {
    /// Indices into the configured feet.
    members: Vec<usize>,
    sole_frames: Vec<usize>,
    patches: Vec<ContactPatch>,
    poses: Vec<ContactPose>,
    qp: WrenchQp,
    /// The stacked sole Jacobians (6n_c × nv) and J̇ν.
    jc: DMatrix<f64>,
    jdnu: DVector<f64>,
    /// M⁻¹ Jᵀ (nv × 6n_c), Λ = J M⁻¹ B (6n_c × n), the factor of S = Λ Lᵀ.
    y: DMatrix<f64>,
    lam: DMatrix<f64>,
    /// L of the pseudo-inverse `Λ† = Lᵀ S⁻¹`, stored transposed like Λ (6n_c × n).
    lt: DMatrix<f64>,
    s: DMatrix<f64>,
    /// The wrenches in the patches' frames, stacked, and a scratch of 6n_c.
    f: DVector<f64>,
    rhs: DVector<f64>,
    /// The torques are `τ = A f + b`, f the stacked sole wrenches (n × 6n_c); A with the
    /// wrenches in the patches' frames (what the QP solves for); the least-torque objective
    /// AᵀA, Aᵀb.
    a: DMatrix<f64>,
    a_contact: DMatrix<f64>,
    hessian: DMatrix<f64>,
    /// The planned normal forces, low-passed, for the CoP weighting (NaN: none yet).
    fz_filtered: Vec<f64>,
    linear: DVector<f64>,
    /// M_b⁻¹ [M_bj  J_bᵀ] (6 × (n + 6n_c)).
    mb_inv: DMatrix<f64>,
    /// Ĵ_jᵀ (n × 6n_c), Jᵀ (nv × 6n_c) and a 6n_c × 6n_c scratch.
    jhat_t: DMatrix<f64>,
    jc_t: DMatrix<f64>,
    w_nc: DMatrix<f64>,
}

impl ContactSet {
    fn new(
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
struct Move {
    joint: usize,
    cfg: JointMove,
}

/// The buffers of one step (allocated at configure).
struct Work {
    rm: RobotModel,
    st: State,
    q: DVector<f64>,
    qd: DVector<f64>,
    /// The postural reference now, and at the start.
    q_ref: DVector<f64>,
    q0: DVector<f64>,
    /// The postural reference's rate.
    qd_ref: DVector<f64>,
    kp: DVector<f64>,
    kd: DVector<f64>,
    m: DMatrix<f64>,
    l: DMatrix<f64>,
    h: DVector<f64>,
    g: DVector<f64>,
    jk: DMatrix<f64>,
    /// Scratch of max(nv, 6 n_c).
    scratch: DVector<f64>,
    phi: DVector<f64>,
    b: DVector<f64>,
    tau: DVector<f64>,
    tau_out: Vec<f64>,
    /// The contact sets: all feet, and (with a foot lift) the others; the one in use.
    sets: Vec<ContactSet>,
    active: usize,
    /// The lifted foot's index in `sets[0]`, and the transfer's progress (0 to 1).
    lift: Option<(usize, f64)>,
    /// The CoM shift's horizontal displacement (world) at full shift, and the postural
    /// reference's at full shift.
    com_shift: Vector3<f64>,
    shift_posture: DVector<f64>,
    moves: Vec<Move>,
    /// When the contact set switched (s), and `q − q_r` then.
    switched_at: Option<f64>,
    switch_offset: DVector<f64>,
    /// The hand tasks: start, duration and the posture change at their end.
    hands: Vec<(f64, f64, DVector<f64>)>,
    com0: Vector3<f64>,
    t0: Option<f64>,
    last_t: Option<f64>,
    /// `∫ L_G dt`.
    angular_integral: Vector3<f64>,
    /// (8.5): the angular rows of J̄_G at the reference posture (3 × n).
    jg_bar: DMatrix<f64>,
    post: DVector<f64>,
    post_d: DVector<f64>,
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

    /// Its configuration.
    pub fn config(&self) -> &BalancingConfig {
        &self.cfg
    }

    /// What the last step computed.
    pub fn status(&self) -> &BalancingStatus {
        &self.status
    }

    /// The contact wrenches of the last step (each in its patch's contact frame, force
    /// first), for the feet in contact ([`MomentumBalancing::contact_feet`]).
    pub fn wrenches(&self) -> &[Vector6<f64>] {
        self.work.as_ref().map(|w| w.sets[w.active].qp.wrenches()).unwrap_or(&[])
    }

    /// The contact patches (after the CoP margin), in the order of [`MomentumBalancing::wrenches`].
    pub fn patches(&self) -> &[ContactPatch] {
        self.work.as_ref().map(|w| w.sets[w.active].patches.as_slice()).unwrap_or(&[])
    }

    /// The feet in contact now, as indices into the configured `feet`.
    pub fn contact_feet(&self) -> &[usize] {
        self.work.as_ref().map(|w| w.sets[w.active].members.as_slice()).unwrap_or(&[])
    }

    /// The contact frames' world poses at the last step, in the order of the patches.
    pub fn contact_poses(&self) -> &[ContactPose] {
        self.work.as_ref().map(|w| w.sets[w.active].poses.as_slice()).unwrap_or(&[])
    }

    /// The torques of the last step.
    pub fn torques(&self) -> &[f64] {
        self.work.as_ref().map(|w| w.tau_out.as_slice()).unwrap_or(&[])
    }

    /// The reference posture `q_r`.
    pub fn posture(&self) -> Option<&DVector<f64>> {
        self.work.as_ref().map(|w| &w.q_ref)
    }
}

/// A configuration error's message under the key it is about.
fn under_key(key: &str, e: ControlError) -> ControlError {
    match e {
        ControlError::Config(m) => ControlError::Config(format!("{key}: {m}")),
        other => ControlError::Config(format!("{key}: {other}")),
    }
}

fn comp(e: impl std::fmt::Display) -> ControlError {
    ControlError::Computation(e.to_string())
}

/// The quintic envelope `10u³ − 15u⁴ + 6u⁵`, `u = s / duration`, and its first two time
/// derivatives: from 0 to 1 with zero velocity and acceleration at both ends.
fn ramp(s: f64, duration: f64) -> (f64, f64, f64) {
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
fn mbar_times(m: &DMatrix<f64>, mb_inv: &DMatrix<f64>, x: &nalgebra::DVectorView<f64>, out: &mut DVector<f64>) {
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
fn project_nullspace(set: &mut ContactSet, x: &mut DVector<f64>) {
    let nc = set.jc.nrows();
    set.rhs.gemv(1.0, &set.lam, x, 0.0);
    chol_solve(&set.s, nc, set.rhs.as_mut_slice());
    x.gemv_tr(-1.0, &set.lt, &set.rhs, 1.0);
}

impl Controller for MomentumBalancing {
    fn configure(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        let c = &self.cfg;
        c.friction.validate().map_err(|e| ControlError::Config(format!("friction: {e}")))?;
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
            ("cop_margin", c.cop_margin),
            ("com_ramp", c.com_ramp),
            ("com_start", c.com_start),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ControlError::Config(format!("{what} = {v} must be finite and >= 0")));
            }
        }
        for (what, v) in [
            ("force_weight", c.force_weight),
            ("normal_force_weight", c.normal_force_weight),
            ("torque_weight", c.torque_weight),
            ("torque_norm_regularization", c.torque_norm_regularization),
        ] {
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
            return Err(ControlError::Config("feet: no foot in contact".into()));
        }
        let patches = c
            .feet
            .iter()
            .map(|f| ContactPatch::from_sole_box(&model, f).and_then(|p| p.shrunk(c.cop_margin)))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| ControlError::Config(format!("feet / cop_margin: {e}")))?;
        let foot_index = |what: &str, foot: &str| {
            c.feet
                .iter()
                .position(|f| f == foot)
                .ok_or_else(|| ControlError::Config(format!("{what}.foot = {foot} is not one of feet {:?}", c.feet)))
        };
        let n = model.n_joints();
        let nv = model.nv();
        let mut sets = vec![ContactSet::new((0..patches.len()).collect(), &patches, c, nv, n)?];
        let mut lift = None;
        if let Some(fl) = &c.foot_lift {
            let k = foot_index("foot_lift", &fl.foot)?;
            if patches.len() < 2 {
                return Err(ControlError::Config("foot_lift: the only foot in contact cannot leave it".into()));
            }
            for (what, v) in [("foot_lift.start", fl.start), ("foot_lift.transfer", fl.transfer)] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(ControlError::Config(format!("{what} = {v} must be finite and >= 0")));
                }
            }
            sets.push(ContactSet::new((0..patches.len()).filter(|&j| j != k).collect(), &patches, c, nv, n)?);
            lift = Some((k, 0.0));
        }
        let mut moves = Vec::with_capacity(c.posture_moves.len());
        for (i, mv) in c.posture_moves.iter().enumerate() {
            let joint = model.joints.iter().position(|j| j.name == mv.joint).ok_or_else(|| {
                ControlError::Config(format!("posture_moves[{i}].joint = {} is not a joint", mv.joint))
            })?;
            for (what, v) in [
                ("start", mv.start),
                ("duration", mv.duration),
                ("offset", mv.offset),
                ("amplitude", mv.amplitude),
                ("frequency", mv.frequency),
            ] {
                if !v.is_finite() || (what != "offset" && what != "amplitude" && v < 0.0) {
                    return Err(ControlError::Config(format!(
                        "posture_moves[{i}].{what} = {v} must be finite (and >= 0)"
                    )));
                }
            }
            moves.push(Move { joint, cfg: mv.clone() });
        }
        let nc_max = sets[0].jc.nrows();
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
            q0: q.clone(),
            qd_ref: DVector::zeros(n),
            q,
            kp,
            kd,
            m: DMatrix::zeros(nv, nv),
            l: DMatrix::zeros(nv, nv),
            h: DVector::zeros(nv),
            g: DVector::zeros(nv),
            jk: DMatrix::zeros(6, nv),
            scratch: DVector::zeros(nv.max(nc_max)),
            phi: DVector::zeros(n),
            b: DVector::zeros(n),
            tau: DVector::zeros(n),
            tau_out: vec![0.0; n],
            sets,
            active: 0,
            lift,
            com_shift: Vector3::zeros(),
            shift_posture: DVector::zeros(n),
            moves,
            hands: Vec::new(),
            switched_at: None,
            switch_offset: DVector::zeros(n),
            com0: Vector3::zeros(),
            t0: None,
            last_t: None,
            angular_integral: Vector3::zeros(),
            jg_bar: DMatrix::zeros(3, n),
            post: DVector::zeros(n),
            post_d: DVector::zeros(n),
            mass,
        };
        // The CoM reference is centred where the robot is now.
        read_state(&mut work, robot)?;
        work.com0 = work.rm.com()?;
        if let Some(sh) = &c.com_shift {
            let k = foot_index("com_shift", &sh.foot)?;
            if !(sh.start.is_finite() && sh.start >= 0.0 && sh.duration.is_finite() && sh.fraction.is_finite()) {
                return Err(ControlError::Config("com_shift: start, duration and fraction must be finite".into()));
            }
            let p = &work.sets[0].patches[k];
            let x = work.rm.frame_pose(p.frame)?;
            let cp = p.world_pose(&x);
            // The rectangle's centre in the contact frame, then in the world.
            let centre = cp.pos + cp.rot * Vector3::new((p.x.1 - p.x.0) / 2.0, (p.y.1 - p.y.0) / 2.0, 0.0);
            let d = (centre - work.com0) * sh.fraction;
            work.com_shift = Vector3::new(d.x, d.y, 0.0);
            if sh.with_posture {
                let target = work.com0 + work.com_shift;
                let from = work.st.clone();
                let q = posture_for(&mut work, &target, &from, &[]).map_err(|e| under_key("com_shift", e))?.joint_pos;
                work.shift_posture = q - &work.q0;
            }
        }
        // The hand tasks in order of start, each solved from the posture the earlier ones
        // reach, holding their targets: the posture changes then add up exactly.
        let mut order: Vec<usize> = (0..c.hand_tasks.len()).collect();
        order.sort_by(|&a, &b| c.hand_tasks[a].start.total_cmp(&c.hand_tasks[b].start));
        let mut held: Vec<(usize, Vector3<f64>)> = Vec::new();
        let mut from = work.st.clone();
        for i in order {
            let task = &c.hand_tasks[i];
            let what = format!("hand_tasks[{i}]");
            let frame = work
                .rm
                .model()
                .frame(&task.frame)
                .ok_or_else(|| ControlError::Config(format!("{what}.frame = {} is not a frame", task.frame)))?;
            if !(task.start.is_finite()
                && task.start >= 0.0
                && task.duration.is_finite()
                && task.duration > 0.0
                && task.offset.iter().all(|v| v.is_finite()))
            {
                return Err(ControlError::Config(format!(
                    "{what}: start must be finite and >= 0, duration > 0, offset finite"
                )));
            }
            let target = work.rm.frame_pose(frame)?.pos + Vector3::from(task.offset);
            held.retain(|(f, _)| *f != frame);
            held.push((frame, target));
            let com = work.com0;
            let next = posture_for(&mut work, &com, &from, &held).map_err(|e| under_key(&what, e))?;
            work.hands.push((task.start, task.duration, &next.joint_pos - &from.joint_pos));
            from = next;
        }
        if c.angular_integral == AngularIntegral::Approximated {
            reduced_momentum_map(&mut work)?;
        }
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
        let t0 = *w.t0.get_or_insert(t.0);
        let s = t.0 - t0;
        // The contact schedule: a foot's load transferred away, then the foot dropped.
        if let (Some(fl), Some((k, progress))) = (&c.foot_lift, w.lift.as_mut()) {
            if s >= fl.start + fl.transfer {
                if w.active == 0 {
                    w.switched_at = Some(s);
                }
                w.active = 1;
            } else if s >= fl.start {
                let (e, _, _) = ramp(s - fl.start, fl.transfer);
                *progress = e;
                w.sets[0].qp.set_min_normal(*k, c.friction.min_normal * (1.0 - e)).map_err(comp)?;
            }
        }
        // The postural reference.
        w.q_ref.copy_from(&w.q0);
        w.qd_ref.fill(0.0);
        for mv in &w.moves {
            let u = s - mv.cfg.start;
            if u > 0.0 {
                let (e, de, _) = ramp(u, mv.cfg.duration);
                let om = std::f64::consts::TAU * mv.cfg.frequency;
                let (wave, dwave) = ((om * u).sin(), om * (om * u).cos());
                w.q_ref[mv.joint] += e * (mv.cfg.offset + mv.cfg.amplitude * wave);
                w.qd_ref[mv.joint] += de * (mv.cfg.offset + mv.cfg.amplitude * wave) + e * mv.cfg.amplitude * dwave;
            }
        }
        for (start, duration, dq) in &w.hands {
            if s > *start {
                let (e, de, _) = ramp(s - start, *duration);
                w.q_ref.axpy(e, dq, 1.0);
                w.qd_ref.axpy(de, dq, 1.0);
            }
        }
        let nv = w.m.nrows();
        let n = w.q.len();
        w.rm.mass_matrix(&mut w.m)?;
        w.rm.bias_forces(&mut w.h)?;
        w.rm.gravity_forces(&mut w.g)?;
        let set = &mut w.sets[w.active];
        let nc = set.jc.nrows();
        for (k, &sole) in set.sole_frames.iter().enumerate() {
            w.rm.frame_jacobian(sole, &mut w.jk)?;
            set.jc.view_mut((6 * k, 0), (6, nv)).copy_from(&w.jk);
            let jd = w.rm.frame_bias_acceleration(sole)?;
            set.jdnu.rows_mut(6 * k, 6).copy_from(&jd);
            let x = w.rm.frame_pose(sole)?;
            let cp = set.patches[k].world_pose(&x);
            set.poses[k] = ContactPose { rot: cp.rot, pos: cp.pos };
        }
        let com = w.rm.com()?;
        let hmom = w.rm.centroidal_momentum()?;
        // 1. The desired momentum rate (6.5)-(6.6), on a CoM sinusoid about the start (and a
        // shift towards a foot).
        let om = std::f64::consts::TAU * c.com_frequency;
        let amp = Vector3::from(c.com_amplitude);
        let u = s - c.com_start;
        let (mut x_r, mut xd_r, mut xdd_r) = if om > 0.0 && u > 0.0 {
            // e(u) A sin(ω u), e the ramp's envelope, u the time since the sinusoid's start.
            let (e, de, dde) = ramp(u, c.com_ramp);
            let (sn, cs) = (om * u).sin_cos();
            let (y, dy, ddy) = (sn, om * cs, -om * om * sn);
            (w.com0 + amp * (e * y), amp * (de * y + e * dy), amp * (dde * y + 2.0 * de * dy + e * ddy))
        } else {
            (w.com0, Vector3::zeros(), Vector3::zeros())
        };
        if let Some(sh) = &c.com_shift {
            if s > sh.start {
                let (e, de, dde) = ramp(s - sh.start, sh.duration);
                w.q_ref.axpy(e, &w.shift_posture, 1.0);
                w.qd_ref.axpy(de, &w.shift_posture, 1.0);
                x_r += w.com_shift * e;
                xd_r += w.com_shift * de;
                xdd_r += w.com_shift * dde;
            }
        }
        // A bumpless switch: the joints the contacts held (the leaving leg, with model error
        // not where q_r says) would jump towards q_r when their new postural stiffness comes
        // in. The offset q − q_r at the switch fades out over a second instead.
        if let Some(t_switch) = w.switched_at {
            if t_switch == s {
                w.switch_offset.copy_from(&w.q);
                w.switch_offset -= &w.q_ref;
            }
            let (e, de, _) = ramp(s - t_switch, 1.0);
            w.q_ref.axpy(1.0 - e, &w.switch_offset, 1.0);
            w.qd_ref.axpy(-de, &w.switch_offset, 1.0);
        }
        let m = w.mass;
        let v_g = hmom.fixed_rows::<3>(0) / m;
        let lin = (xdd_r - (com - x_r) * c.k_com_position - (v_g - xd_r) * c.k_com_velocity) * m;
        let dt = w.last_t.map(|l| (t.0 - l).max(0.0)).unwrap_or(0.0);
        w.last_t = Some(t.0);
        let l_g = hmom.fixed_rows::<3>(3).into_owned();
        match c.angular_integral {
            AngularIntegral::Integrated => w.angular_integral += l_g * dt,
            AngularIntegral::Approximated => {
                for r in 0..3 {
                    w.angular_integral[r] = (0..n).map(|k| w.jg_bar[(r, k)] * (w.q[k] - w.q_ref[k])).sum();
                }
            }
        }
        let ang = -l_g * c.k_angular - w.angular_integral * c.k_angular_integral;
        let g = w.rm.model().gravity;
        // The contacts must produce Ḣ^d − m g.
        let rate = Vector6::new(lin.x - m * g.x, lin.y - m * g.y, lin.z - m * g.z, ang.x, ang.y, ang.z);

        // 2. The torques of (6.17) as an affine function of the sole wrenches, τ = A f + b.
        // M = L Lᵀ; Y = M⁻¹ Jᵀ; Λ = J M⁻¹ B = (Y's joint rows)ᵀ; S = Λ Λᵀ.
        w.l.copy_from(&w.m);
        cholesky(&mut w.l, nv).map_err(comp)?;
        for i in 0..nc {
            for r in 0..nv {
                w.scratch[r] = set.jc[(i, r)];
            }
            chol_solve(&w.l, nv, &mut w.scratch.as_mut_slice()[..nv]);
            for r in 0..nv {
                set.y[(r, i)] = w.scratch[r];
            }
        }
        set.lam.tr_copy_from(&set.y.rows(6, n));
        // M_b⁻¹ [M_bj  J_bᵀ]: the decoupling of Lemma 7.1, for ĝ_j, Ĵ_j and M̄_j.
        let mb = w.m.fixed_view::<6, 6>(0, 0).into_owned();
        let mb_chol = mb.cholesky().ok_or_else(|| comp("the base block of M is not positive definite"))?;
        for k in 0..n + nc {
            let col = if k < n {
                w.m.fixed_view::<6, 1>(0, 6 + k).into_owned()
            } else {
                set.jc.fixed_view::<1, 6>(k - n, 0).transpose()
            };
            set.mb_inv.fixed_view_mut::<6, 1>(0, k).copy_from(&mb_chol.solve(&col));
        }
        // Ĵ_jᵀ = J_jᵀ − M_jb M_b⁻¹ J_bᵀ.
        set.jhat_t.tr_copy_from(&set.jc.columns(6, n));
        set.jhat_t.gemm_tr(-1.0, &w.m.view((0, 6), (6, n)), &set.mb_inv.columns(n, nc), 1.0);
        // The pseudo-inverse Λ† = Lᵀ S⁻¹ with S = Λ Lᵀ: the least-norm one (L = Λ), or the
        // least M̄_j⁻¹-weighted one (L = Λ M̄_j = Ĵ_j, S = Ĵ_j M̄_j⁻¹ Ĵ_jᵀ).
        match c.projector {
            Projector::MinimumNorm => {
                set.lt.copy_from(&set.lam);
                set.s.gemm_tr(1.0, &set.y.rows(6, n), &set.y.rows(6, n), 0.0);
            }
            Projector::Inertia => {
                set.lt.tr_copy_from(&set.jhat_t);
                set.s.gemm_tr(1.0, &set.y.rows(6, n), &set.jhat_t, 0.0);
            }
        }
        cholesky(&mut set.s, nc).map_err(comp)?;
        // b: (6.17) at f = 0. Λ† [J M⁻¹ h − J̇ν] = Lᵀ S⁻¹ [Yᵀ h − J̇ν].
        set.rhs.copy_from(&set.jdnu);
        set.rhs.gemv_tr(1.0, &set.y, &w.h, -1.0);
        chol_solve(&set.s, nc, set.rhs.as_mut_slice());
        w.b.gemv_tr(1.0, &set.lt, &set.rhs, 0.0);
        // φ(0) = ĝ_j − postural feedback, ĝ_j = g_j − M_jb M_b⁻¹ g_b (zero up to round-off:
        // gravity acts on the CoM only, (7.11c), but the model's g is used as it is).
        let gb = mb_chol.solve(&w.g.fixed_rows::<6>(0).into_owned());
        for k in 0..n {
            let mbj_t: f64 = (0..6).map(|r| w.m[(r, 6 + k)] * gb[r]).sum();
            w.phi[k] = w.g[6 + k] - mbj_t;
        }
        match c.postural {
            Postural::Diagonal => {
                for k in 0..n {
                    w.phi[k] -= w.kd[k] * (w.qd[k] - w.qd_ref[k]) + w.kp[k] * (w.q[k] - w.q_ref[k]);
                }
            }
            Postural::Projected => {
                // φ −= N_Λ v, v = K̄_p N_Λ M̄_j (q − q_r) + K̄_d N_Λ M̄_j (q̇ − q̇_r).
                // M̄_j x = M_jj x − M_jbᵀ (M_b⁻¹ M_bj x), with M_b⁻¹ M_bj already in mb_inv.
                for k in 0..n {
                    w.scratch[k] = w.q[k] - w.q_ref[k];
                }
                mbar_times(&w.m, &set.mb_inv, &w.scratch.rows(0, n), &mut w.post);
                project_nullspace(set, &mut w.post);
                for k in 0..n {
                    w.scratch[k] = w.qd[k] - w.qd_ref[k];
                }
                mbar_times(&w.m, &set.mb_inv, &w.scratch.rows(0, n), &mut w.post_d);
                project_nullspace(set, &mut w.post_d);
                for k in 0..n {
                    w.post[k] = c.kbar_p * w.post[k] + c.kbar_d * w.post_d[k];
                }
                project_nullspace(set, &mut w.post);
                w.phi -= &w.post;
            }
        }
        // b += N_Λ φ(0) = φ − Lᵀ S⁻¹ Λ φ.
        set.rhs.gemv(1.0, &set.lam, &w.phi, 0.0);
        chol_solve(&set.s, nc, set.rhs.as_mut_slice());
        w.b += &w.phi;
        w.b.gemv_tr(-1.0, &set.lt, &set.rhs, 1.0);
        // A = −Λ† (J M⁻¹ Jᵀ) − N_Λ Ĵ_jᵀ with N_Λ = 1 − Lᵀ S⁻¹ Λ,
        // i.e. A = Lᵀ S⁻¹ (Λ Ĵ_jᵀ − J M⁻¹ Jᵀ) − Ĵ_jᵀ.
        // (gemm_tr, not gemm: nalgebra's gemm packs through a heap buffer at these sizes.)
        set.w_nc.gemm_tr(1.0, &set.y.rows(6, n), &set.jhat_t, 0.0);
        set.jc_t.tr_copy_from(&set.jc);
        set.w_nc.gemm_tr(-1.0, &set.jc_t, &set.y, 1.0);
        for col in 0..nc {
            chol_solve(&set.s, nc, set.w_nc.column_mut(col).as_mut_slice());
        }
        set.a.copy_from(&set.jhat_t);
        set.a.gemm_tr(1.0, &set.lt, &set.w_nc, -1.0);
        // The wrenches the QP solves for are in the patches' frames: f_sole = T f_contact with
        // T = [R 0; S(p_c − p_sole) R  R] per contact.
        for k in 0..set.sole_frames.len() {
            let p = set.poses[k];
            let x = w.rm.frame_pose(set.sole_frames[k])?;
            let sr = wbi::spatial::skew(&(p.pos - x.pos)) * p.rot;
            for row in 0..n {
                for j in 0..3 {
                    let (mut force, mut torque) = (0.0, 0.0);
                    for i in 0..3 {
                        force += set.a[(row, 6 * k + i)] * p.rot[(i, j)] + set.a[(row, 6 * k + 3 + i)] * sr[(i, j)];
                        torque += set.a[(row, 6 * k + 3 + i)] * p.rot[(i, j)];
                    }
                    set.a_contact[(row, 6 * k + j)] = force;
                    set.a_contact[(row, 6 * k + 3 + j)] = torque;
                }
            }
        }
        // 3. The contact wrenches. The weights: CoP-weighted torques, and a foot being
        // unloaded made expensive.
        let transfer = match w.lift {
            Some((k, e)) if w.active == 0 && e > 0.0 => Some((k, 1.0 / (1.0 - e).max(1e-3).powi(2))),
            _ => None,
        };
        if c.cop_weighting || transfer.is_some() {
            let nominal = m * g.norm() / set.patches.len() as f64;
            for k in 0..set.patches.len() {
                let cop = if c.cop_weighting {
                    // At most 16 times: the weights follow the last solution, and a foot
                    // near zero load would otherwise flip them from tick to tick.
                    // Low-passed (a fifth of the way per tick): the weights do not follow a
                    // single tick's solution.
                    let last = set.qp.wrenches()[k][2];
                    let fz_f = &mut set.fz_filtered[k];
                    *fz_f = if fz_f.is_nan() { last } else { *fz_f + 0.2 * (last - *fz_f) };
                    let fz = fz_f.max(0.25 * nominal);
                    (nominal / fz).powi(2)
                } else {
                    1.0
                };
                let leaving = match transfer {
                    Some((j, scale)) if j == k => scale,
                    _ => 1.0,
                };
                let (fw, fn_, tw) =
                    (c.force_weight * leaving, c.normal_force_weight * leaving, c.torque_weight * cop * leaving);
                set.qp.set_weights(k, [fw, fw, fn_, tw, tw, tw]).map_err(comp)?;
            }
        }
        let objective = match c.force_choice {
            ForceChoice::MinWrenchNorm => Objective::MinWrenchNorm,
            ForceChoice::MinTorqueNorm => {
                set.hessian.gemm_tr(1.0, &set.a_contact, &set.a_contact, 0.0);
                set.linear.gemv_tr(1.0, &set.a_contact, &w.b, 0.0);
                Objective::Quadratic {
                    hessian: &set.hessian,
                    linear: &set.linear,
                    regularization: c.torque_norm_regularization,
                }
            }
        };
        let status = set.qp.solve_with(&set.poses, &com, &rate, &objective, c.inequalities).map_err(comp)?;
        self.status = BalancingStatus {
            com,
            com_ref: x_r,
            com_ref_velocity: xd_r,
            momentum: hmom,
            posture_error: w.q.iter().zip(w.q_ref.iter()).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt(),
            relaxed: match status {
                WrenchStatus::Solved => None,
                WrenchStatus::Relaxed { residual } => Some(residual),
            },
        };
        // 4. τ = A_contact f + b.
        for k in 0..set.sole_frames.len() {
            set.f.rows_mut(6 * k, 6).copy_from(&set.qp.wrenches()[k]);
        }
        w.tau.copy_from(&w.b);
        w.tau.gemv(1.0, &set.a_contact, &set.f, 1.0);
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

/// (8.5)'s map at the reference posture: with the first foot fixed, the base velocity is
/// `−J_b⁻¹ J_j q̇`, so `H = (A_j − A_b J_b⁻¹ J_j) q̇ = J̄_G q̇`; its angular rows into `jg_bar`.
/// Runs once, at configure (it allocates).
fn reduced_momentum_map(w: &mut Work) -> Result<(), ControlError> {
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
fn posture_for(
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
