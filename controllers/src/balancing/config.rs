//! The balancing controller's configuration: gains, contacts, the CoM reference, the
//! contact switch and the moves, as a serde type (`controllers/wbc/configs/*.toml`).

use super::super::contact::Friction;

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
    /// Diagonal postural K_p of the joints named here (N m/rad), in place of `kp_legs` and
    /// `kp_arms` (e.g. the diagonal of Lemma 8.1's gains, to compare the two postural tasks
    /// at equal diagonal stiffness).
    #[serde(skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub kp_joints: std::collections::BTreeMap<String, f64>,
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
    /// Minimum torque norm: the weighted wrench norm (with the CoP weighting) added with this
    /// factor, so that the problem stays strictly convex whatever the contacts. 0 is the
    /// thesis's (6.24) exactly, the least joint torques alone; on the iCub's two feet its
    /// Hessian is positive definite, so it is well posed (docs/controllers.md gives how far
    /// the default moves the optimum).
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

/// A foot leaving contact: from `start`, over `transfer` seconds, its minimum normal force
/// falls to zero along `1 − e`, `e` a quintic from 0 to 1, and its load goes to the other
/// feet as `load_transfer` says; then the foot leaves the contact set, and the postural task
/// may lift it.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct FootLift {
    /// The foot (one of `feet`, not the only one).
    pub foot: String,
    /// Start (s after the controller's first step).
    pub start: f64,
    /// Duration of the load transfer (s, > 0).
    pub transfer: f64,
    /// How the load goes.
    #[serde(default)]
    pub load_transfer: LoadTransfer,
}

/// How a leaving foot's load goes to the other feet over a [`FootLift`]'s transfer, with
/// `c = 1 − e` falling from 1 to 0.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LoadTransfer {
    /// Ours: the leaving foot's weights in the wrench QP rise as `1 / c²`, so the QP itself
    /// moves the load. (Writing the foot's wrench as `c f̃` with `f̃` the QP's variable, the
    /// contact Jacobian scaled by `c` in both the momentum and the torque maps, gives exactly
    /// these weights on `f̃`'s regularization: this is the consistent reading of a smoothing
    /// coefficient, and under the exact (6.24), with no regularization, it would do nothing.)
    #[default]
    Weighted,
    /// The thesis's ch. 9, as we read it: "a smoothing coefficient in the contact Jacobians".
    /// The thesis gives no formula; as in its group's balancing controllers, `c` multiplies
    /// the leaving foot's rows of `J` and `J̇ν` in (6.17), and the wrenches are the blend
    /// `c f_all + (1 − c) f_rest` of the solution with every foot and the one without the
    /// leaving foot (the least wrench norm: with one foot left it is the only one). Scaling
    /// rows of a full-row-rank `Λ` leaves its null space and `Λ† C` unchanged, so in the
    /// torques the leaving foot's planned wrench counts as `c` times itself: it fades in
    /// the plan as `c` and in the torques as `c²`. Under [`ForceChoice::MinTorqueNorm`] the
    /// least-torque objective sees the scaled map too, so the leaving foot's wrench grows
    /// cheap in torque as `c` falls (on the iCub the exact (6.24) then loads it, and the
    /// torques miss the planned momentum: `wbc scenario one-foot`).
    JacobianSmoothing,
    /// [`LoadTransfer::JacobianSmoothing`] with the least-torque objective on the unscaled
    /// map (the torques the wrenches would take without the coefficient); `c` scales the
    /// leaving foot's wrench in the torques sent only. Ours: a variant of the reading.
    JacobianSmoothingCommandOnly,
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
            kp_joints: Default::default(),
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
    /// The thesis's plain gains (6.6): no angular integral (K_i^h = 0) and the diagonal
    /// postural gains (6.12); everything else the default's (K_ω, the projector), so that
    /// against [`BalancingConfig::integral_diagonal`] only K_i^h differs.
    pub fn plain() -> BalancingConfig {
        BalancingConfig { k_angular_integral: 0.0, postural: Postural::Diagonal, ..Default::default() }
    }

    /// Lemma 8.1's gains, the default: the angular integral (8.2a) and the projected postural
    /// gains (8.2b)-(8.2c), with the inertia-weighted projector (with the least-norm one they
    /// do not hold the 5 %-wrong robot: see [`Projector::Inertia`]).
    pub fn integral_projected() -> BalancingConfig {
        BalancingConfig { postural: Postural::Projected, projector: Projector::Inertia, ..Default::default() }
    }

    /// The angular integral (8.2a) with the diagonal postural gains (6.12): Lemma 8.1's first
    /// half only. Against [`BalancingConfig::integral_projected`] only the postural gains
    /// differ.
    pub fn integral_diagonal() -> BalancingConfig {
        BalancingConfig { postural: Postural::Diagonal, ..Default::default() }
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
