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

/// Axes and their names.
pub trait AxisInfo {
    /// Number of axes (joints).
    fn axes(&self) -> usize;
    /// Name of an axis.
    fn axis_name(&self, axis: usize) -> Result<&str>;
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
    /// Stops one axis where it is.
    fn stop(&mut self, axis: usize) -> Result<()>;
}

/// Streamed position references.
pub trait PositionDirect: AxisInfo {
    /// Sets the position reference of one axis.
    fn set_position(&mut self, axis: usize, position: f64) -> Result<()>;
    /// Sets the position references of all axes.
    fn set_positions(&mut self, positions: &[f64]) -> Result<()>;
}

/// Velocity control.
pub trait VelocityControl: AxisInfo {
    /// Sets the velocity reference of one axis.
    fn velocity_move(&mut self, axis: usize, velocity: f64) -> Result<()>;
    /// Sets the velocity references of all axes.
    fn velocity_moves(&mut self, velocities: &[f64]) -> Result<()>;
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

/// PID gains, as YARP's `Pid`: output = kp e + ki ∫e + kd ė, integral clamped to `max_int`,
/// output clamped to `max_output`.
#[derive(Clone, Copy, Debug, PartialEq, Default, serde::Serialize, serde::Deserialize)]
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
}

impl Pid {
    /// Refuses negative or non-finite gains and clamps.
    pub fn validate(&self, what: &'static str) -> Result<()> {
        for (name, v) in [
            ("kp", self.kp),
            ("ki", self.ki),
            ("kd", self.kd),
            ("max_int", self.max_int),
            ("max_output", self.max_output),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(DeviceError::InvalidValue {
                    what,
                    reason: format!("{name} = {v} must be finite and non-negative"),
                });
            }
        }
        Ok(())
    }
}

/// Firmware PID gains.
pub trait PidControl: AxisInfo {
    /// The gains of one loop of one axis.
    fn pid(&self, kind: PidKind, axis: usize) -> Result<Pid>;
    /// Sets them (validated).
    fn set_pid(&mut self, kind: PidKind, axis: usize, pid: Pid) -> Result<()>;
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
