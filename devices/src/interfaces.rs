//! Device interfaces, modelled on YARP's (`IEncoders`, `IControlMode`, `ITorqueControl`,
//! `IPositionControl`, `IPositionDirect`, `IVelocityControl`, `IControlLimits`, `IPidControl`,
//! `ISixAxisForceTorqueSensors`, `IThreeAxis...`/`IOrientationSensors`), with typed errors
//! instead of `bool` and slices whose length is checked.

use crate::error::{DeviceError, Result};

/// YARP's `Stamp`, the one type that ports and devices share: an `i32` count that wraps
/// from `i32::MAX` to 0 (negative for no stamp) and the time (device clock: wall or
/// simulated) of the data it goes with.
pub use yarp_lite::Stamp;

pub use wbi::ControlMode;

/// YARP's vocabs for control modes (what `remote_controlboard` sends: `idl`, `pos`, `posd`,
/// `vel`, `torq`).
pub trait ControlModeVocab: Sized {
    /// YARP's vocab for the mode.
    fn vocab(self) -> &'static str;
    /// The mode of a YARP vocab.
    fn from_vocab(v: &str) -> Option<Self>;
}

impl ControlModeVocab for ControlMode {
    fn vocab(self) -> &'static str {
        match self {
            ControlMode::Idle => "idl",
            ControlMode::Position => "pos",
            ControlMode::PositionDirect => "posd",
            ControlMode::Velocity => "vel",
            ControlMode::Torque => "torq",
        }
    }

    fn from_vocab(v: &str) -> Option<ControlMode> {
        Some(match v {
            "idl" => ControlMode::Idle,
            "pos" => ControlMode::Position,
            "posd" => ControlMode::PositionDirect,
            "vel" => ControlMode::Velocity,
            "torq" => ControlMode::Torque,
            _ => return None,
        })
    }
}

/// Checks that `buf` has one entry per axis.
pub fn check_axes(what: &'static str, len: usize, axes: usize) -> Result<()> {
    if len != axes {
        return Err(DeviceError::Size { what, got: len, expected: axes });
    }
    Ok(())
}

/// Checks that every value is finite (NaN or infinite references are refused, not integrated).
pub fn check_finite(what: &'static str, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(axis) => Err(DeviceError::NotFinite { what, axis }),
        None => Ok(()),
    }
}

pub use crate::proto::JointType;

/// What a board reports an axis's control mode to be: one of the modes a client can set
/// ([`ControlMode`]), or one of the states real boards also report (a fault, calibration,
/// current or PWM control...). Decoding never fails: an unknown vocab is kept as it came.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum BoardMode {
    /// A mode our traits control.
    Control(ControlMode),
    /// `hwfa`: hardware fault; the axis must be reset before it moves again.
    HardwareFault,
    /// `cfgn`: not configured yet (boards start so).
    NotConfigured,
    /// `cfgy`: configured, not yet in a control mode.
    Configured,
    /// `cal`: calibrating.
    Calibrating,
    /// `cald`: calibration done.
    CalibrationDone,
    /// `icur`: current control.
    Current,
    /// `ipwm`: open-loop PWM.
    Pwm,
    /// `mix`: mixed position and velocity.
    Mixed,
    /// `unkw`: the board does not know.
    Unknown,
    /// Any other vocab, as received.
    Other(yarp_lite::Vocab),
}

impl BoardMode {
    /// The vocab on the wire.
    pub fn vocab(self) -> yarp_lite::Vocab {
        use crate::proto::vocab as v;
        match self {
            BoardMode::Control(m) => yarp_lite::Vocab::new(m.vocab()),
            BoardMode::HardwareFault => v::CM_HW_FAULT,
            BoardMode::NotConfigured => v::CM_NOT_CONFIGURED,
            BoardMode::Configured => v::CM_CONFIGURED,
            BoardMode::Calibrating => v::CM_CALIBRATING,
            BoardMode::CalibrationDone => v::CM_CALIB_DONE,
            BoardMode::Current => v::CM_CURRENT,
            BoardMode::Pwm => v::CM_PWM,
            BoardMode::Mixed => v::CM_MIXED,
            BoardMode::Unknown => v::CM_UNKNOWN,
            BoardMode::Other(x) => x,
        }
    }

    /// The mode a vocab names (`fidl`, force idle, reads as idle).
    pub fn from_vocab(x: yarp_lite::Vocab) -> BoardMode {
        use crate::proto::vocab as v;
        if x == v::CM_FORCE_IDLE {
            return BoardMode::Control(ControlMode::Idle);
        }
        if let Some(m) = ControlMode::from_vocab(&x.as_string()) {
            return BoardMode::Control(m);
        }
        match x {
            v::CM_HW_FAULT => BoardMode::HardwareFault,
            v::CM_NOT_CONFIGURED => BoardMode::NotConfigured,
            v::CM_CONFIGURED => BoardMode::Configured,
            v::CM_CALIBRATING => BoardMode::Calibrating,
            v::CM_CALIB_DONE => BoardMode::CalibrationDone,
            v::CM_CURRENT => BoardMode::Current,
            v::CM_PWM => BoardMode::Pwm,
            v::CM_MIXED => BoardMode::Mixed,
            v::CM_UNKNOWN => BoardMode::Unknown,
            other => BoardMode::Other(other),
        }
    }

    /// The controllable mode, if it is one.
    pub fn control_mode(self) -> Option<ControlMode> {
        match self {
            BoardMode::Control(m) => Some(m),
            _ => None,
        }
    }
}

/// Axes and their names.
pub trait AxisInfo {
    /// Number of axes (joints).
    fn axes(&self) -> usize;
    /// Name of an axis.
    fn axis_name(&self, axis: usize) -> Result<&str>;
    /// The kind of an axis (revolute unless the device says otherwise).
    fn joint_type(&self, axis: usize) -> Result<JointType> {
        if axis >= self.axes() {
            return Err(DeviceError::OutOfRange { what: "axis", index: axis, count: self.axes() });
        }
        Ok(JointType::Revolute)
    }
    /// The index of a named axis.
    fn axis_index(&self, name: &str) -> Result<usize> {
        (0..self.axes())
            .find(|&a| self.axis_name(a).ok() == Some(name))
            .ok_or_else(|| DeviceError::UnknownAxis(name.into()))
    }
}

/// Joint encoders.
pub trait Encoders: AxisInfo {
    /// Positions of all axes (rad or m) into `out`; the stamp of the sample.
    fn encoders(&self, out: &mut [f64]) -> Result<Stamp>;
    /// Velocities of all axes.
    fn encoder_speeds(&self, out: &mut [f64]) -> Result<Stamp>;
    /// Accelerations of all axes.
    fn encoder_accelerations(&self, out: &mut [f64]) -> Result<Stamp>;
}

/// Control modes.
pub trait ControlModes: AxisInfo {
    /// The mode of one axis.
    fn control_mode(&self, axis: usize) -> Result<ControlMode>;
    /// The modes of all axes.
    fn control_modes(&self, out: &mut [ControlMode]) -> Result<()>;
    /// Sets the mode of one axis.
    fn set_control_mode(&mut self, axis: usize, mode: ControlMode) -> Result<()>;
    /// Sets the modes of all axes.
    fn set_control_modes(&mut self, modes: &[ControlMode]) -> Result<()> {
        check_axes("modes", modes.len(), self.axes())?;
        for (a, m) in modes.iter().enumerate() {
            self.set_control_mode(a, *m)?;
        }
        Ok(())
    }
    /// What the board reports for every axis, faults and foreign modes included (never
    /// fails on a mode [`ControlMode`] lacks). Devices that only have [`ControlMode`]s need
    /// not override it.
    fn board_modes(&self, out: &mut [BoardMode]) -> Result<()> {
        check_axes("board modes", out.len(), self.axes())?;
        for (a, o) in out.iter_mut().enumerate() {
            *o = BoardMode::Control(self.control_mode(a)?);
        }
        Ok(())
    }
}

/// Joint torque control.
pub trait TorqueControl: AxisInfo {
    /// Sets the torque reference of one axis (N m); refused unless finite.
    fn set_ref_torque(&mut self, axis: usize, torque: f64) -> Result<()>;
    /// Sets the torque references of all axes.
    fn set_ref_torques(&mut self, torques: &[f64]) -> Result<()>;
    /// The torque references.
    fn ref_torques(&self, out: &mut [f64]) -> Result<()>;
    /// Measured (estimated) joint torques.
    fn torques(&self, out: &mut [f64]) -> Result<Stamp>;
    /// The allowed torque range of an axis.
    fn torque_range(&self, axis: usize) -> Result<(f64, f64)>;
}

/// Position control with trajectory generation.
pub trait PositionControl: AxisInfo {
    /// Moves one axis to `position` at its reference speed.
    fn position_move(&mut self, axis: usize, position: f64) -> Result<()>;
    /// Moves all axes.
    fn position_moves(&mut self, positions: &[f64]) -> Result<()>;
    /// Sets the reference speed of one axis (rad/s).
    fn set_ref_speed(&mut self, axis: usize, speed: f64) -> Result<()>;
    /// Whether one axis has reached its target.
    fn motion_done(&self, axis: usize) -> Result<bool>;
    /// The position target of one axis.
    fn target_position(&self, axis: usize) -> Result<f64>;
    /// The reference speed of one axis (rad/s).
    fn ref_speed(&self, axis: usize) -> Result<f64>;
    /// Stops one axis where it is.
    fn stop(&mut self, axis: usize) -> Result<()>;
}

/// Streamed position references.
pub trait PositionDirect: AxisInfo {
    /// Sets the position reference of one axis.
    fn set_position(&mut self, axis: usize, position: f64) -> Result<()>;
    /// Sets the position references of all axes.
    fn set_positions(&mut self, positions: &[f64]) -> Result<()>;
    /// The position reference of one axis.
    fn ref_position(&self, axis: usize) -> Result<f64>;
}

/// Velocity control.
pub trait VelocityControl: AxisInfo {
    /// Sets the velocity reference of one axis.
    fn velocity_move(&mut self, axis: usize, velocity: f64) -> Result<()>;
    /// Sets the velocity references of all axes.
    fn velocity_moves(&mut self, velocities: &[f64]) -> Result<()>;
    /// The velocity reference of one axis.
    fn ref_velocity(&self, axis: usize) -> Result<f64>;
}

/// How a joint reacts to the world (YARP's `IInteractionMode`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum InteractionMode {
    /// The control mode's reference is tracked as stiffly as the firmware can.
    #[default]
    Stiff,
    /// Joint impedance: in position-like modes the firmware commands the torque
    /// `k (q_ref − q) − d q̇ + offset` through its torque loop, as iCub's boards do.
    Compliant,
}

impl InteractionMode {
    /// YARP's vocab (`stif`, `comp`).
    pub fn vocab(self) -> yarp_lite::Vocab {
        match self {
            InteractionMode::Stiff => crate::proto::vocab::IM_STIFF,
            InteractionMode::Compliant => crate::proto::vocab::IM_COMPLIANT,
        }
    }

    /// The mode a vocab names.
    pub fn from_vocab(x: yarp_lite::Vocab) -> Option<InteractionMode> {
        match x {
            crate::proto::vocab::IM_STIFF => Some(InteractionMode::Stiff),
            crate::proto::vocab::IM_COMPLIANT => Some(InteractionMode::Compliant),
            _ => None,
        }
    }
}

/// Interaction modes.
pub trait InteractionModes: AxisInfo {
    /// The interaction mode of one axis.
    fn interaction_mode(&self, axis: usize) -> Result<InteractionMode>;
    /// Sets it.
    fn set_interaction_mode(&mut self, axis: usize, mode: InteractionMode) -> Result<()>;
}

/// Joint impedance parameters (SI units: N m/rad, N m s/rad, N m).
#[derive(Clone, Copy, Debug, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct ImpedanceParams {
    /// Stiffness k.
    pub stiffness: f64,
    /// Damping d.
    pub damping: f64,
    /// Torque offset.
    pub offset: f64,
}

/// Joint impedance (YARP's `IImpedanceControl`), used in [`InteractionMode::Compliant`].
pub trait Impedance: AxisInfo {
    /// The impedance of one axis.
    fn impedance(&self, axis: usize) -> Result<ImpedanceParams>;
    /// Sets it (finite, non-negative stiffness and damping).
    fn set_impedance(&mut self, axis: usize, params: ImpedanceParams) -> Result<()>;
    /// The allowed (min, max) stiffness and (min, max) damping.
    fn impedance_limits(&self, axis: usize) -> Result<((f64, f64), (f64, f64))>;
}

/// A device whose time is simulated: it advances only when stepped, and its stamps carry
/// simulated time. The host steps it in lockstep (on a client's request) or against the
/// wall clock.
pub trait Simulation {
    /// Advances one step of [`Simulation::step_size`] seconds.
    fn step(&mut self) -> Result<()>;
    /// The simulated time (s).
    fn time(&self) -> f64;
    /// The step (s).
    fn step_size(&self) -> f64;
    /// Steps done since the start (or the last reset).
    fn ticks(&self) -> u64;
    /// Restores the initial state (time 0, initial pose, modes and references).
    fn reset(&mut self) -> Result<()>;
    /// Applies an external wrench to a link for `duration` seconds of simulated time (as
    /// gazebo-yarp-plugins' `externalwrench`): force then torque, world axes, N and N m,
    /// acting at the link frame's origin. Several wrenches add up.
    fn apply_external_wrench(&mut self, link: &str, wrench: [f64; 6], duration: f64) -> Result<()>;
    /// Fault injection: keeps axis `axis`'s torque measurement from arriving (`stale`), or
    /// lets it arrive again. A simulated firmware faults the joint when it goes missing.
    fn set_torque_measurement_stale(&mut self, axis: usize, stale: bool) -> Result<()> {
        let _ = (axis, stale);
        Err(DeviceError::NotImplemented("fault injection"))
    }
    /// The simulated floating base's true state, as gazebo-yarp-plugins' `gazebo_basestate`
    /// gives it ([`BaseState`]); `None` for a fixed base or a simulation without one.
    fn base_state(&self) -> Option<BaseState> {
        None
    }
    /// The link [`Simulation::base_state`] describes (`root_link` for the iCub).
    fn base_link(&self) -> Option<&str> {
        None
    }
}

/// A floating base's state in the world frame, in gazebo-yarp-plugins' `gazebo_basestate`
/// layout: 18 values, position (m) and roll, pitch, yaw (rad, `R = Rz(yaw) Ry(pitch)
/// Rx(roll)`), linear and angular velocity (m/s, rad/s), linear and angular acceleration
/// (m/s², rad/s²).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct BaseState {
    /// The 18 values, in that order.
    pub values: [f64; 18],
}

/// Joint limits.
pub trait ControlLimits: AxisInfo {
    /// Position limits (lower, upper).
    fn limits(&self, axis: usize) -> Result<(f64, f64)>;
    /// Sets the position limits.
    fn set_limits(&mut self, axis: usize, lower: f64, upper: f64) -> Result<()>;
    /// Velocity limit (maximum absolute speed).
    fn velocity_limit(&self, axis: usize) -> Result<f64>;
}

/// Which firmware loop a PID belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum PidKind {
    /// Position loop.
    Position,
    /// Velocity loop.
    Velocity,
    /// Torque loop.
    Torque,
}

/// A firmware loop's gains and limits, as YARP's `Pid`: the output is
/// `kff r + kp e + ki ∫e + kd ė + offset` (plus, in a torque loop, the friction compensation
/// `stiction_up`/`stiction_down` by the sign of the speed), with the error `e = r − y`
/// clamped to `±error_limit` first, the integral to `±max_int` and the output to
/// `±max_output`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Pid {
    /// Proportional gain.
    pub kp: f64,
    /// Integral gain.
    pub ki: f64,
    /// Derivative gain.
    pub kd: f64,
    /// Integral clamp (absolute).
    pub max_int: f64,
    /// Output clamp (absolute).
    pub max_output: f64,
    /// Constant added to the output (YARP's `offset`, `[set] [pid] [off]`).
    #[serde(default)]
    pub offset: f64,
    /// YARP's `scale`: the fixed-point shift of iCub's boards. Carried as given; loops in
    /// floating point use the gains as they are.
    #[serde(default)]
    pub scale: f64,
    /// Friction compensation added while moving positively (YARP's `stiction_up_val`).
    #[serde(default)]
    pub stiction_up: f64,
    /// Friction compensation subtracted while moving negatively (`stiction_down_val`).
    #[serde(default)]
    pub stiction_down: f64,
    /// Feed-forward gain on the reference.
    #[serde(default)]
    pub kff: f64,
    /// The largest error the loop acts on (YARP's error limit, `[set] [pid] [lim]`):
    /// larger errors are clamped to it. Default: none (infinite).
    #[serde(default = "no_error_limit")]
    pub error_limit: f64,
}

fn no_error_limit() -> f64 {
    f64::INFINITY
}

impl Default for Pid {
    fn default() -> Pid {
        Pid {
            kp: 0.0,
            ki: 0.0,
            kd: 0.0,
            max_int: 0.0,
            max_output: 0.0,
            offset: 0.0,
            scale: 0.0,
            stiction_up: 0.0,
            stiction_down: 0.0,
            kff: 0.0,
            error_limit: f64::INFINITY,
        }
    }
}

impl Pid {
    /// Gains and clamps only: offset, stiction and feed-forward 0, no error limit.
    pub fn gains(kp: f64, ki: f64, kd: f64, max_int: f64, max_output: f64) -> Pid {
        Pid { kp, ki, kd, max_int, max_output, ..Default::default() }
    }

    /// Refuses negative or non-finite gains and clamps, a non-finite offset, scale or
    /// feed-forward, and an error limit that is not positive.
    pub fn validate(&self, what: &'static str) -> Result<()> {
        let invalid = |reason: String| Err(DeviceError::InvalidValue { what, reason });
        for (name, v) in [
            ("kp", self.kp),
            ("ki", self.ki),
            ("kd", self.kd),
            ("max_int", self.max_int),
            ("max_output", self.max_output),
            ("stiction_up", self.stiction_up),
            ("stiction_down", self.stiction_down),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return invalid(format!("{name} = {v} must be finite and non-negative"));
            }
        }
        for (name, v) in [("offset", self.offset), ("scale", self.scale), ("kff", self.kff)] {
            if !v.is_finite() {
                return invalid(format!("{name} = {v} must be finite"));
            }
        }
        if self.error_limit.is_nan() || self.error_limit <= 0.0 {
            return invalid(format!("error_limit = {} must be positive (inf: none)", self.error_limit));
        }
        Ok(())
    }
}

/// What one loop of one axis is doing, as YARP's `IPidControl` getters report it.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct PidState {
    /// The reference the loop tracks (its last tick's).
    pub reference: f64,
    /// Reference minus measurement, before the error limit (its last tick's).
    pub error: f64,
    /// The loop's output (its last tick's; 0 when the loop is not running).
    pub output: f64,
    /// Whether the loop is enabled (a disabled loop outputs nothing).
    pub enabled: bool,
}

/// Firmware PID gains and the loops' state.
pub trait PidControl: AxisInfo {
    /// The gains of one loop of one axis.
    fn pid(&self, kind: PidKind, axis: usize) -> Result<Pid>;
    /// Sets them (validated).
    fn set_pid(&mut self, kind: PidKind, axis: usize, pid: Pid) -> Result<()>;
    /// What the loop is doing.
    fn pid_state(&self, _kind: PidKind, _axis: usize) -> Result<PidState> {
        Err(DeviceError::NotImplemented("PID state"))
    }
    /// Enables or disables the loop (disabled, it outputs nothing: the motor is off while
    /// the joint is in a mode that runs it).
    fn set_pid_enabled(&mut self, _kind: PidKind, _axis: usize, _enabled: bool) -> Result<()> {
        Err(DeviceError::NotImplemented("PID enable"))
    }
    /// Resets the loop's integral (and derivative memory).
    fn reset_pid(&mut self, _kind: PidKind, _axis: usize) -> Result<()> {
        Err(DeviceError::NotImplemented("PID reset"))
    }
}

/// Motor and friction parameters of one joint (thesis §3.2.2): the motor voltage is
/// `V = PI(τ − τ_d) + (k_c / k_τ) sign(θ̇) + (k_v / k_τ) θ̇` in torque mode.
#[derive(Clone, Copy, Debug, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct MotorParams {
    /// Torque per unit of motor command (N m per PWM unit or volt): k_τ.
    pub k_tau: f64,
    /// Coulomb friction (N m): k_c.
    pub k_c: f64,
    /// Viscous friction (N m s/rad): k_v.
    pub k_v: f64,
    /// Largest motor command (saturation).
    pub max_command: f64,
}

/// Motor and friction parameters.
pub trait MotorParameters: AxisInfo {
    /// The parameters of one axis.
    fn motor_params(&self, axis: usize) -> Result<MotorParams>;
    /// Sets them.
    fn set_motor_params(&mut self, axis: usize, params: MotorParams) -> Result<()>;
}

/// Six-axis force/torque sensors.
pub trait SixAxisForceTorqueSensors {
    /// Number of sensors.
    fn ft_sensor_count(&self) -> usize;
    /// A sensor's name.
    fn ft_sensor_name(&self, sensor: usize) -> Result<&str>;
    /// The frame its wrench is expressed in.
    fn ft_sensor_frame(&self, sensor: usize) -> Result<&str>;
    /// The measured wrench (force, then torque) into `out`.
    fn ft_measure(&self, sensor: usize, out: &mut [f64; 6]) -> Result<Stamp>;
}

/// One inertial measurement.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct ImuMeasure {
    /// Orientation as roll, pitch, yaw (rad), YARP's convention for IMUs.
    pub rpy: [f64; 3],
    /// Angular velocity in the sensor frame (rad/s).
    pub gyro: [f64; 3],
    /// Proper acceleration in the sensor frame (m/s²).
    pub accel: [f64; 3],
}

/// Inertial measurement units.
pub trait InertialSensors {
    /// Number of IMUs.
    fn imu_count(&self) -> usize;
    /// An IMU's name.
    fn imu_name(&self, imu: usize) -> Result<&str>;
    /// Its frame.
    fn imu_frame(&self, imu: usize) -> Result<&str>;
    /// A measurement.
    fn imu_measure(&self, imu: usize) -> Result<(ImuMeasure, Stamp)>;
}
