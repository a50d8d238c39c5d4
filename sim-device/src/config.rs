//! Simulation parameters, read from JSON (every field has a documented default, so `{}` is a
//! valid configuration) and validated before anything is built.

use std::collections::BTreeMap;

use devices::interfaces::{ImpedanceParams, MotorParams, Pid, PidKind};
use serde::{Deserialize, Serialize};

use crate::SimError;

/// Everything the simulated robot needs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// The URDF (default: the official `iCubGazeboV2_5` found as [`wbi::icub::find_model`]
    /// does: `$ICUB_URDF`, then the `icub-models` Python package).
    pub urdf: Option<String>,
    /// The torque-controlled joints, in axis order (default: the thesis's 23). Every other
    /// joint is locked at its `initial_positions` entry (default 0).
    pub joints: Vec<String>,
    /// Physics and firmware period (s). Default 0.001 (the 1 kHz of iCub's joint firmware).
    pub dt: f64,
    /// Constraint-solver iterations per step. Default 1: with reduced-coordinate
    /// multibodies contacts are as good as with 4 and the step is 3× faster
    /// (`shared/design/sim-notes.md`).
    pub solver_iterations: usize,
    /// How far apart (m) a robot collider and the floor get contact constraints before they
    /// touch. Default 0.005: it covers 5 m/s of approach per 1 ms step (a fall from standing
    /// lands at about 3.4 m/s), and leaves out the ankle links hovering 15 mm above the floor,
    /// which at rapier's 0.02 doubled the contact constraints of standing for no force.
    pub contact_prediction_distance: f64,
    /// Coulomb friction coefficient between the soles (and any other collider) and the floor.
    /// Default 1.0.
    pub floor_friction: f64,
    /// Give every link the convex hull of its collision mesh, so that a falling robot lands on
    /// the floor (default true; the soles' boxes are always there). Links never collide with
    /// each other.
    pub mesh_collisions: bool,
    /// Hang the robot from a fixed base (as iCub on its pole) instead of standing on the
    /// floor. Default false.
    pub fixed_base: bool,
    /// Height of the lowest sole point above the floor at the start (m). Default 0 (standing);
    /// a hanging (`fixed_base`) robot is placed at least 0.3 m up.
    pub start_height: f64,
    /// Initial joint positions (rad) by joint name, locked joints included. Joints not listed
    /// start at the home pose ([`SimConfig::home_pose`]) or 0.
    pub initial_positions: BTreeMap<String, f64>,
    /// Level the soles by solving the ankle pitch and roll of the initial pose (default true;
    /// only when the model has iCub's leg joints and the base floats).
    pub level_feet: bool,
    /// Per-joint parameters; missing joints use [`JointConfig::default_for`].
    pub joint_params: BTreeMap<String, JointConfig>,
    /// F/T sensor imperfections (all six sensors).
    pub ft: FtConfig,
    /// IMU imperfections.
    pub imu: ImuConfig,
    /// Seed of the (deterministic) noise generator.
    pub seed: u64,
    /// The joints' control mode at start: idle (default; the robot falls unless something
    /// controls it, as a real one whose boards start idle) or position, holding the initial
    /// pose (what a server running in real time wants before its first client connects).
    pub start_mode: StartMode,
    /// How the joint torques the firmware closes its loop on are estimated (default: from
    /// what the robot senses, with an estimation model a few percent off).
    pub estimator: EstimatorConfig,
    /// `idealized` overrides, in one switch, everything that makes the simulator unlike the
    /// thesis's simulations: no joint friction, the exact estimator, no sensor noise, the exact
    /// model (default `realistic`: the configuration as given).
    pub profile: Profile,
    /// Injected faults: joints whose torque measurement stops arriving at a time (the
    /// simulator's RPC injects them too). The firmware then faults the joint (`hwfa`).
    pub faults: Vec<FaultSpec>,
    /// How long a joint's firmware goes without its torque measurement before it faults the
    /// joint, turning its motor off (s).
    pub torque_timeout: f64,
    /// Joints whose firmware has position control only, as iCub's neck and wrists (no joint
    /// torque sensing): they start holding their initial position whatever `start_mode`
    /// says, and refuse torque mode and compliant interaction. Default: the neck and wrists
    /// ([`wbi::icub::NECK_AND_WRISTS`]); names not among `joints` have no effect (those
    /// joints are locked).
    pub position_only: Vec<String>,
}

/// The torque-controlled joints and the position-only ones together: `iCubGazeboV2_5`'s 32
/// revolute joints, the thesis's 23 first, then the neck and wrists (a `joints` value that
/// serves iCub's `head` part and arms to the wrist).
pub fn all_icub_joints() -> Vec<String> {
    wbi::icub::THESIS_JOINTS.iter().chain(wbi::icub::NECK_AND_WRISTS.iter()).map(|s| s.to_string()).collect()
}

/// One injected fault: `joint`'s torque measurement is stale from `from` (s of simulated
/// time) until `until` (never, if absent).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultSpec {
    /// The joint.
    pub joint: String,
    /// When its torque measurement stops arriving.
    pub stale_torque_from: f64,
    /// When it arrives again.
    #[serde(default)]
    pub until: Option<f64>,
}

/// The simulator's fidelity profile.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Profile {
    /// The configuration as given.
    #[default]
    Realistic,
    /// No joint friction (Coulomb, viscous, stiction), the exact estimator, no F/T, IMU or
    /// encoder noise, the exact model: the conditions of the thesis's simulations (its §8.1
    /// zero-dynamics divergence was shown without friction, which would mask it).
    Idealized,
}

/// Where the estimated joint torques come from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EstimatorSource {
    /// What iCub senses (default): quantized encoders differentiated through low-pass
    /// filters, the IMU, the F/T sensors, and the base from the IMU and the leg in contact
    /// (`wbi::estimation`), with the nominal model (the URDF) while the simulated robot is the
    /// URDF with `model_error`.
    #[default]
    Sensed,
    /// The simulator's own state and acceleration with the true model and every external
    /// wrench known: torques exact up to the F/T noise (an oracle, for comparison).
    Exact,
}

/// The joint-torque estimator and what it senses.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorConfig {
    /// Sensed (default) or exact.
    pub source: EstimatorSource,
    /// Joint encoder counts per revolution: the encoders report positions rounded to
    /// 2π / counts. Default 4096, iCub's 12-bit AEA absolute joint encoders (1.53 mrad);
    /// 0 reports exact positions.
    pub encoder_counts_per_rev: f64,
    /// Motor encoder counts per joint revolution, for the joint velocities and accelerations:
    /// iCub's motors carry incremental encoders behind 100:1 harmonic drives, far finer than
    /// the joint encoders. Default 204800 (512 lines, ×4 quadrature, ×100); 0: exact.
    pub motor_encoder_counts_per_rev: f64,
    /// Cutoff (Hz) of the first-order low-pass through which joint velocities come from
    /// motor-encoder differences. Default 100: our choice, iCub's firmware estimator is not
    /// documented in our sources. Controllers damp with these velocities: at 20-30 Hz the lag
    /// made gravity compensation's PD unstable on the standing robot, at 50 Hz and above it
    /// held.
    pub velocity_cutoff_hz: f64,
    /// Cutoff (Hz) of the low-pass through which joint accelerations come from differences of
    /// the filtered velocities. Default 10: the motor encoders' rounding, differentiated twice,
    /// is ~10 rad/s² of noise at 1 kHz; at 100 Hz it doubled the torque error of standing.
    pub acceleration_cutoff_hz: f64,
    /// Cutoff (Hz) of the low-pass on the gyroscope's derivative (the base's angular
    /// acceleration). Default 10.
    pub gyro_derivative_cutoff_hz: f64,
    /// How the simulated robot differs from the model the estimator and the controllers use.
    pub model_error: ModelErrorConfig,
    /// Whether the estimator is told of the wrenches applied through the external-wrench port
    /// (default false: a push it must find through the F/T sensors).
    pub known_external: bool,
    /// Frames where an unknown external wrench may act, at most one per subtree between F/T
    /// sensors (iCub's estimator assumes one contact per subtree). Default: the chest (the
    /// base's subtree), both thighs (between the leg and foot sensors), both hands (beyond the
    /// arm sensors) and both soles (beyond the foot sensors).
    pub contact_frames: Vec<String>,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        EstimatorConfig {
            source: EstimatorSource::Sensed,
            encoder_counts_per_rev: 4096.0,
            motor_encoder_counts_per_rev: 204800.0,
            velocity_cutoff_hz: 100.0,
            acceleration_cutoff_hz: 10.0,
            gyro_derivative_cutoff_hz: 10.0,
            model_error: ModelErrorConfig::default(),
            known_external: false,
            contact_frames: ["chest", "l_upper_leg", "r_upper_leg", "l_hand", "r_hand", "l_sole", "r_sole"]
                .map(String::from)
                .to_vec(),
        }
    }
}

impl EstimatorConfig {
    /// The oracle: the exact estimator on a simulated robot that is exactly its URDF.
    pub fn exact() -> EstimatorConfig {
        EstimatorConfig { source: EstimatorSource::Exact, model_error: ModelErrorConfig::NONE, ..Default::default() }
    }
}

/// Seeded per-link errors: the simulated robot is the URDF with each body's mass and
/// rotational inertia scaled by `1 + u` (u uniform in ±`mass`, ±`inertia`) and its centre of
/// mass moved by up to ±`com` metres on each axis. The estimator and the controllers keep the
/// URDF, as on a robot whose identified model is that far off.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelErrorConfig {
    /// Relative mass error bound. Default 0.05.
    pub mass: f64,
    /// Centre-of-mass error bound per axis (m). Default 0.005.
    pub com: f64,
    /// Relative rotational-inertia error bound. Default 0.05.
    pub inertia: f64,
    /// Seed of the errors (independent of the noise's).
    pub seed: u64,
}

impl Default for ModelErrorConfig {
    fn default() -> Self {
        ModelErrorConfig { mass: 0.05, com: 0.005, inertia: 0.05, seed: 7 }
    }
}

impl ModelErrorConfig {
    /// No error: the simulated robot is the URDF.
    pub const NONE: ModelErrorConfig = ModelErrorConfig { mass: 0.0, com: 0.0, inertia: 0.0, seed: 0 };
}

/// The joints' control mode at start.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StartMode {
    /// Motors off.
    #[default]
    Idle,
    /// Position control holding the initial pose.
    Position,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            urdf: None,
            joints: wbi::icub::THESIS_JOINTS.iter().map(|s| s.to_string()).collect(),
            dt: 0.001,
            solver_iterations: 1,
            contact_prediction_distance: 0.005,
            floor_friction: 1.0,
            mesh_collisions: true,
            fixed_base: false,
            start_height: 0.0,
            initial_positions: BTreeMap::new(),
            level_feet: true,
            joint_params: BTreeMap::new(),
            ft: FtConfig::default(),
            imu: ImuConfig::default(),
            seed: 1,
            start_mode: StartMode::Idle,
            estimator: EstimatorConfig::default(),
            profile: Profile::Realistic,
            faults: Vec::new(),
            torque_timeout: 0.01,
            position_only: wbi::icub::NECK_AND_WRISTS.iter().map(|s| s.to_string()).collect(),
        }
    }
}

/// Motor, friction and firmware parameters of one joint (thesis §3.2.2).
///
/// The motor gives `τ_m = k_τ V` for a command `V` (volts), saturated at `±max_command`
/// and then at `±max_torque`; the joint receives `τ = τ_m − k_c σ(θ̇) − k_v θ̇`, where
/// `σ` is the sign function made linear inside `±friction_band` rad/s (an explicit 1 kHz
/// step cannot integrate a discontinuous friction without chattering). In torque mode the
/// firmware applies `V = [k_ff τ_d + PID(τ_d − τ̂) + offset] / k̂_τ + (k̂_c σ(θ̇) + k̂_v θ̇) / k̂_τ`,
/// where τ̂ is the torque estimated from the F/T sensors and the hatted constants are the
/// *identified* ones (`identified`, default equal to the true ones).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointConfig {
    /// The motor and friction as they are.
    pub motor: MotorParams,
    /// The motor and friction as the firmware believes them (default: `motor`).
    #[serde(default)]
    pub identified: Option<MotorParams>,
    /// Largest joint torque the drive delivers (N m).
    pub max_torque: f64,
    /// Width of the linear zone of the Coulomb friction (rad/s); raised where needed so that
    /// the friction stays stable on the joint's inertia.
    pub friction_band: f64,
    /// Torque PID, in N m per N m of error; output clamp in N m. Its feed-forward `kff` is 1
    /// by default, as iCub's firmware; 0 gives the thesis's law as printed in §3.2.2 (PI on
    /// the torque error alone, the reference reached only as the integral winds up). Its
    /// stiction fields are not used: the friction compensation is the identified `k_c`
    /// (which the PID interface reports and sets as them).
    pub torque_pid: Pid,
    /// Position PID (N m/rad, N m s/rad), used in position, position-direct and velocity
    /// modes. It has no feed-forward or friction compensation (they must be 0).
    pub position_pid: Pid,
    /// Reference speed of position moves (rad/s).
    pub ref_speed: f64,
    /// Reflected rotor inertia, rotor inertia × gear ratio² (kg m²). The motor accelerates it
    /// besides the link, so the torque reaching the link (what the F/T sensors see and the
    /// firmware's torque loop closes on) falls short of the motor's by `armature · θ̈`, as on
    /// the real robot, and the joint responds more slowly. Default 0: the rigid-body model
    /// alone, as the controllers' model assumes; iCub's brushless motors behind 100:1
    /// harmonic drives are of order 0.01-0.1 kg m² (not identified here).
    #[serde(default)]
    pub armature: f64,
    /// Stiction: a breakaway friction above the Coulomb one at rest, decaying to it with speed
    /// (Stribeck). Off by default: our sources give no figure for iCub's joints. The firmware
    /// does not know of it (it compensates the Coulomb and viscous friction only).
    #[serde(default)]
    pub stiction: Option<Stiction>,
    /// Joint impedance of the compliant interaction mode at start-up (N m/rad, N m s/rad,
    /// N m); a client changes it through the impedance interface.
    #[serde(default = "default_impedance")]
    pub impedance: ImpedanceParams,
}

/// Stribeck friction: the Coulomb friction's magnitude at speed `v` is
/// `k_c + (breakaway − k_c) exp(−(v / stribeck_velocity)²)`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stiction {
    /// Friction at rest (N m), at least the Coulomb friction `k_c`.
    pub breakaway: f64,
    /// Speed (rad/s) over which the friction decays from the breakaway to the Coulomb value.
    pub stribeck_velocity: f64,
}

fn default_impedance() -> ImpedanceParams {
    ImpedanceParams { stiffness: 20.0, damping: 0.5, offset: 0.0 }
}

/// The impedance a compliant joint accepts: (min, max) stiffness (N m/rad) and damping
/// (N m s/rad). Above these the torque loop's 1 ms lag makes the joint chatter.
pub const IMPEDANCE_LIMITS: ((f64, f64), (f64, f64)) = ((0.0, 500.0), (0.0, 20.0));

/// Why a PID cannot be one of this firmware's (its loops' fields it does not have), if so.
pub fn unsupported_pid_fields(kind: PidKind, pid: &Pid) -> Option<&'static str> {
    match kind {
        PidKind::Torque if pid.stiction_up != pid.stiction_down => Some(
            "the torque loop's friction compensation is symmetric (the identified Coulomb friction k_c): \
             stiction_up and stiction_down must be equal",
        ),
        PidKind::Position | PidKind::Velocity
            if pid.kff != 0.0 || pid.stiction_up != 0.0 || pid.stiction_down != 0.0 =>
        {
            Some(
                "the position loop (which the velocity mode runs too) has no feed-forward or friction \
                 compensation: kff, stiction_up and stiction_down must be 0",
            )
        }
        _ => None,
    }
}

impl JointConfig {
    /// iCub-like defaults by joint name: legs and torso carry the body, so their motors are
    /// stronger and their friction larger than the arms'.
    pub fn default_for(joint: &str) -> JointConfig {
        let leg_or_torso =
            joint.contains("hip") || joint.contains("knee") || joint.contains("ankle") || joint.contains("torso");
        let (k_tau, k_c, k_v, max_torque, kp, kd) =
            if leg_or_torso { (2.0, 0.4, 0.2, 40.0, 200.0, 4.0) } else { (1.0, 0.2, 0.1, 20.0, 40.0, 0.8) };
        JointConfig {
            motor: MotorParams { k_tau, k_c, k_v, max_command: 24.0 },
            identified: None,
            max_torque,
            friction_band: 0.05,
            torque_pid: Pid { kff: 1.0, ..Pid::gains(0.2, 300.0, 0.0, max_torque, max_torque) },
            position_pid: Pid::gains(kp, 0.0, kd, max_torque, max_torque),
            ref_speed: 0.5,
            armature: 0.0,
            stiction: None,
            impedance: default_impedance(),
        }
    }

    /// The constants the firmware uses.
    pub fn identified(&self) -> MotorParams {
        self.identified.unwrap_or(self.motor)
    }

    /// Refuses negative, zero or non-finite values where they make no sense.
    pub fn validate(&self, joint: &str) -> Result<(), SimError> {
        let bad = |what: &str, v: f64| SimError::Config(format!("joint {joint}: {what} = {v} is invalid"));
        for (what, m) in [("motor", self.motor), ("identified", self.identified())] {
            for (name, v) in [("k_c", m.k_c), ("k_v", m.k_v)] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(bad(&format!("{what}.{name}"), v));
                }
            }
            for (name, v) in [("k_tau", m.k_tau), ("max_command", m.max_command)] {
                if !(v.is_finite() && v > 0.0) {
                    return Err(bad(&format!("{what}.{name}"), v));
                }
            }
        }
        for (what, v) in [("max_torque", self.max_torque), ("friction_band", self.friction_band)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(what, v));
            }
        }
        for (what, v) in
            [("torque_pid.kff", self.torque_pid.kff), ("ref_speed", self.ref_speed), ("armature", self.armature)]
        {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(what, v));
            }
        }
        if let Some(st) = &self.stiction {
            if !(st.breakaway.is_finite() && st.breakaway >= self.motor.k_c) {
                return Err(bad("stiction.breakaway (must be ≥ motor.k_c)", st.breakaway));
            }
            if !(st.stribeck_velocity.is_finite() && st.stribeck_velocity > 0.0) {
                return Err(bad("stiction.stribeck_velocity", st.stribeck_velocity));
            }
        }
        devices::fake::check_impedance(&self.impedance, IMPEDANCE_LIMITS)
            .map_err(|e| SimError::Config(format!("joint {joint}: {e}")))?;
        self.torque_pid.validate("torque_pid").map_err(|e| SimError::Config(format!("joint {joint}: {e}")))?;
        self.position_pid.validate("position_pid").map_err(|e| SimError::Config(format!("joint {joint}: {e}")))?;
        for (what, kind, pid) in
            [("torque_pid", PidKind::Torque, &self.torque_pid), ("position_pid", PidKind::Position, &self.position_pid)]
        {
            if let Some(why) = unsupported_pid_fields(kind, pid) {
                return Err(SimError::Config(format!("joint {joint}: {what}: {why}")));
            }
        }
        if self.torque_pid.stiction_up != 0.0 {
            return Err(SimError::Config(format!(
                "joint {joint}: torque_pid: the friction compensation is identified.k_c, not the PID's stiction \
                 (leave stiction_up and stiction_down 0)"
            )));
        }
        Ok(())
    }
}

/// Imperfections of the six-axis F/T sensors.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FtConfig {
    /// Standard deviation of the white noise on each force axis (N). Default 0.05.
    pub force_noise: f64,
    /// Standard deviation of the white noise on each torque axis (N m). Default 0.002.
    pub torque_noise: f64,
    /// Constant offset added to every reading (force then torque). Default 0. The
    /// estimator removes it after [`crate::SimRobot::calibrate_ft_offsets`].
    pub offset: [f64; 6],
}

impl Default for FtConfig {
    fn default() -> Self {
        FtConfig { force_noise: 0.05, torque_noise: 0.002, offset: [0.0; 6] }
    }
}

/// Imperfections of the head IMU.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImuConfig {
    /// Gyroscope noise (rad/s). Default 0.001.
    pub gyro_noise: f64,
    /// Accelerometer noise (m/s²). Default 0.01.
    pub accel_noise: f64,
}

impl Default for ImuConfig {
    fn default() -> Self {
        ImuConfig { gyro_noise: 0.001, accel_noise: 0.01 }
    }
}

impl SimConfig {
    /// Parses JSON (unknown fields are errors, missing ones take their defaults).
    pub fn from_json(text: &str) -> Result<SimConfig, SimError> {
        serde_json::from_str(text).map_err(|e| SimError::Config(format!("bad simulator config: {e}")))
    }

    /// iCub's usual home pose for balancing: arms slightly forward and out, elbows bent,
    /// knees slightly bent.
    pub fn home_pose() -> BTreeMap<String, f64> {
        let mut m = BTreeMap::new();
        for side in ["l", "r"] {
            for (j, v) in [
                ("shoulder_pitch", -0.5),
                ("shoulder_roll", 0.4),
                ("shoulder_yaw", 0.0),
                ("elbow", 0.8),
                ("hip_pitch", 0.2),
                ("knee", -0.35),
                ("ankle_pitch", -0.15),
            ] {
                m.insert(format!("{side}_{j}"), v);
            }
        }
        m
    }

    /// Checks everything that does not need the model.
    pub fn validate(&self) -> Result<(), SimError> {
        if !(self.dt.is_finite() && self.dt > 0.0 && self.dt <= 0.01) {
            return Err(SimError::Config(format!("dt = {} must be in (0, 0.01] s", self.dt)));
        }
        if self.solver_iterations == 0 || self.solver_iterations > 100 {
            return Err(SimError::Config(format!("solver_iterations = {} must be in 1..=100", self.solver_iterations)));
        }
        let d = self.contact_prediction_distance;
        if !(d.is_finite() && d > 0.0 && d <= 0.1) {
            return Err(SimError::Config(format!("contact_prediction_distance = {d} must be in (0, 0.1] m")));
        }
        if !(self.floor_friction.is_finite() && self.floor_friction >= 0.0) {
            return Err(SimError::Config(format!("floor_friction = {} must be finite, ≥ 0", self.floor_friction)));
        }
        if !(self.start_height.is_finite() && self.start_height >= 0.0) {
            return Err(SimError::Config(format!("start_height = {} must be finite, ≥ 0", self.start_height)));
        }
        if self.joints.is_empty() {
            return Err(SimError::Config("no torque-controlled joints listed".into()));
        }
        for (j, v) in &self.initial_positions {
            if !v.is_finite() {
                return Err(SimError::Config(format!("initial position of {j} is not finite")));
            }
        }
        for (j, c) in &self.joint_params {
            c.validate(j)?;
        }
        if !(self.torque_timeout.is_finite() && self.torque_timeout > 0.0) {
            return Err(SimError::Config(format!("torque_timeout = {} must be positive", self.torque_timeout)));
        }
        for f in &self.faults {
            if !self.joints.contains(&f.joint) {
                return Err(SimError::Config(format!("fault on {:?}: not a torque-controlled joint", f.joint)));
            }
            let until_ok = f.until.is_none_or(|u| u.is_finite() && u > f.stale_torque_from);
            if !(f.stale_torque_from.is_finite() && f.stale_torque_from >= 0.0 && until_ok) {
                return Err(SimError::Config(format!(
                    "fault on {}: from {} until {:?} is not an interval of time",
                    f.joint, f.stale_torque_from, f.until
                )));
            }
        }
        let ft = &self.ft;
        for v in [ft.force_noise, ft.torque_noise, self.imu.gyro_noise, self.imu.accel_noise] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(SimError::Config(format!("sensor noise {v} must be finite, ≥ 0")));
            }
        }
        if ft.offset.iter().any(|v| !v.is_finite()) {
            return Err(SimError::Config("F/T offset is not finite".into()));
        }
        let e = &self.estimator;
        for (what, v) in [
            ("encoder_counts_per_rev", e.encoder_counts_per_rev),
            ("motor_encoder_counts_per_rev", e.motor_encoder_counts_per_rev),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(SimError::Config(format!("{what} = {v} must be finite, ≥ 0 (0: exact)")));
            }
        }
        for (what, v) in [
            ("velocity_cutoff_hz", e.velocity_cutoff_hz),
            ("acceleration_cutoff_hz", e.acceleration_cutoff_hz),
            ("gyro_derivative_cutoff_hz", e.gyro_derivative_cutoff_hz),
        ] {
            if v.is_nan() || v <= 0.0 {
                return Err(SimError::Config(format!("{what} = {v} must be > 0 (infinite: no filtering)")));
            }
        }
        let me = &e.model_error;
        for (what, v, max) in [("mass", me.mass, 0.5), ("com", me.com, 0.05), ("inertia", me.inertia, 0.5)] {
            if !(v.is_finite() && (0.0..=max).contains(&v)) {
                return Err(SimError::Config(format!("model_error.{what} = {v} must be in [0, {max}]")));
            }
        }
        Ok(())
    }

    /// The configuration with [`Profile::Idealized`] applied (unchanged for `realistic`).
    pub fn with_profile(&self) -> SimConfig {
        let mut c = self.clone();
        if c.profile == Profile::Idealized {
            c.ft.force_noise = 0.0;
            c.ft.torque_noise = 0.0;
            c.imu.gyro_noise = 0.0;
            c.imu.accel_noise = 0.0;
            c.estimator.source = EstimatorSource::Exact;
            c.estimator.encoder_counts_per_rev = 0.0;
            c.estimator.motor_encoder_counts_per_rev = 0.0;
            c.estimator.model_error = ModelErrorConfig::NONE;
            for j in &c.joints {
                let p = c.joint_params.entry(j.clone()).or_insert_with(|| JointConfig::default_for(j));
                p.motor.k_c = 0.0;
                p.motor.k_v = 0.0;
                p.identified = None;
                p.stiction = None;
            }
        }
        c
    }
}
