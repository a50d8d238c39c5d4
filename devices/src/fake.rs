//! `fake_motion_control`: an n-axis device that tracks its references ideally, as YARP's
//! `fakeMotionControl` does. For tests, examples and wiring without a robot.

use serde::Deserialize;

use crate::device::{Device, DeviceConfig};
use crate::error::{DeviceError, Result};
use crate::interfaces::*;

/// Parameters of `fake_motion_control`.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FakeParams {
    /// Axis names (their number is the number of axes).
    pub axes: Vec<String>,
    /// Position limits per axis (default ±π).
    #[serde(default)]
    pub limits: Option<Vec<(f64, f64)>>,
    /// Torque limit per axis (default 50 N m).
    #[serde(default)]
    pub max_torque: Option<f64>,
    /// The step of [`Simulation::step`] (s; default 0.001).
    #[serde(default)]
    pub step_size: Option<f64>,
    /// Names of fake six-axis F/T sensors (default none). Sensor k at time t measures
    /// `(k+1, −(k+1), 10 (k+1) + t, 0.1, 0.2, 0.3 + t)`.
    #[serde(default)]
    pub ft_sensors: Vec<String>,
    /// Name of a fake IMU (default none): rpy `(0.01, 0.02, t)` rad, gyro `(0.1, 0.2, 0.3)`
    /// rad/s, proper acceleration `(0, 0, 9.81)` m/s².
    #[serde(default)]
    pub imu: Option<String>,
}

/// The fake device.
#[derive(Clone, Debug)]
pub struct FakeMotionControl {
    names: Vec<String>,
    pos: Vec<f64>,
    vel: Vec<f64>,
    acc: Vec<f64>,
    modes: Vec<ControlMode>,
    target: Vec<f64>,
    ref_speed: Vec<f64>,
    ref_vel: Vec<f64>,
    ref_torque: Vec<f64>,
    limits: Vec<(f64, f64)>,
    max_torque: f64,
    pids: Vec<[Pid; 3]>,
    pid_enabled: Vec<[bool; 3]>,
    motors: Vec<MotorParams>,
    ft_names: Vec<String>,
    imu_name: Option<String>,
    interaction: Vec<InteractionMode>,
    impedance: Vec<ImpedanceParams>,
    step_size: f64,
    ticks: u64,
    initial: Option<Box<FakeMotionControl>>,
    stamp: Stamp,
}

impl FakeMotionControl {
    /// Creates the device.
    pub fn new(p: FakeParams) -> Result<FakeMotionControl> {
        let n = p.axes.len();
        if n == 0 {
            return Err(DeviceError::Config("axes is empty".into()));
        }
        let limits = p.limits.unwrap_or_else(|| vec![(-std::f64::consts::PI, std::f64::consts::PI); n]);
        check_axes("limits", limits.len(), n)?;
        for (a, (lo, hi)) in limits.iter().enumerate() {
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(DeviceError::Config(format!("limits of axis {a} are not an interval: [{lo}, {hi}]")));
            }
        }
        let step_size = p.step_size.unwrap_or(0.001);
        if !(step_size.is_finite() && step_size > 0.0) {
            return Err(DeviceError::Config(format!("step_size = {step_size} must be positive")));
        }
        let max_torque = p.max_torque.unwrap_or(50.0);
        if !(max_torque.is_finite() && max_torque > 0.0) {
            return Err(DeviceError::Config(format!("max_torque = {max_torque} must be positive")));
        }
        Ok(FakeMotionControl {
            names: p.axes,
            pos: vec![0.0; n],
            vel: vec![0.0; n],
            acc: vec![0.0; n],
            modes: vec![ControlMode::Position; n],
            target: vec![0.0; n],
            ref_speed: vec![1.0; n],
            ref_vel: vec![0.0; n],
            ref_torque: vec![0.0; n],
            limits,
            max_torque,
            pids: vec![[Pid::default(); 3]; n],
            pid_enabled: vec![[true; 3]; n],
            motors: vec![MotorParams::default(); n],
            ft_names: p.ft_sensors,
            imu_name: p.imu,
            interaction: vec![InteractionMode::Stiff; n],
            impedance: vec![ImpedanceParams::default(); n],
            step_size,
            ticks: 0,
            initial: None,
            stamp: Stamp::new(0, 0.0),
        })
        .map(|mut d: FakeMotionControl| {
            d.initial = Some(Box::new(d.clone()));
            d
        })
    }

    /// The registry factory.
    pub fn factory(c: &DeviceConfig) -> Result<Box<dyn Device>> {
        let p: FakeParams = serde_json::from_value(c.params.clone()).map_err(|e| DeviceError::Config(e.to_string()))?;
        Ok(Box::new(FakeMotionControl::new(p)?))
    }

    /// Advances time by `dt` seconds: each axis follows its reference in its mode.
    pub fn advance(&mut self, dt: f64) {
        for a in 0..self.names.len() {
            let old_v = self.vel[a];
            let p = self.pos[a];
            let new = match self.modes[a] {
                ControlMode::Idle | ControlMode::Torque => p,
                ControlMode::Position => {
                    let step = self.ref_speed[a] * dt;
                    p + (self.target[a] - p).clamp(-step, step)
                }
                ControlMode::PositionDirect => self.target[a],
                ControlMode::Velocity => p + self.ref_vel[a] * dt,
            };
            let (lo, hi) = self.limits[a];
            let new = new.clamp(lo, hi);
            self.vel[a] = if dt > 0.0 { (new - p) / dt } else { 0.0 };
            self.acc[a] = if dt > 0.0 { (self.vel[a] - old_v) / dt } else { 0.0 };
            self.pos[a] = new;
        }
        self.stamp = self.stamp.next(self.stamp.time + dt);
        self.ticks += 1;
    }

    fn axis(&self, a: usize) -> Result<usize> {
        if a >= self.names.len() {
            return Err(DeviceError::OutOfRange { what: "axis", index: a, count: self.names.len() });
        }
        Ok(a)
    }

    fn need(&self, a: usize, mode: ControlMode, what: &'static str) -> Result<()> {
        let m = self.modes[self.axis(a)?];
        if m != mode {
            return Err(DeviceError::WrongMode { axis: a, mode: m.vocab(), what, needed: mode.vocab() });
        }
        Ok(())
    }

    fn in_limits(&self, a: usize, what: &'static str, v: f64) -> Result<f64> {
        check_finite(what, &[v]).map_err(|_| DeviceError::NotFinite { what, axis: a })?;
        let (min, max) = self.limits[a];
        if v < min || v > max {
            return Err(DeviceError::OutOfBounds { what, axis: a, value: v, min, max });
        }
        Ok(v)
    }
}

impl AxisInfo for FakeMotionControl {
    fn axes(&self) -> usize {
        self.names.len()
    }
    fn axis_name(&self, axis: usize) -> Result<&str> {
        Ok(&self.names[self.axis(axis)?])
    }
}

impl Encoders for FakeMotionControl {
    fn encoders(&self, out: &mut [f64]) -> Result<Stamp> {
        check_axes("encoders", out.len(), self.axes())?;
        out.copy_from_slice(&self.pos);
        Ok(self.stamp)
    }
    fn encoder_speeds(&self, out: &mut [f64]) -> Result<Stamp> {
        check_axes("encoder speeds", out.len(), self.axes())?;
        out.copy_from_slice(&self.vel);
        Ok(self.stamp)
    }
    fn encoder_accelerations(&self, out: &mut [f64]) -> Result<Stamp> {
        check_axes("encoder accelerations", out.len(), self.axes())?;
        out.copy_from_slice(&self.acc);
        Ok(self.stamp)
    }
}

impl ControlModes for FakeMotionControl {
    fn control_mode(&self, axis: usize) -> Result<ControlMode> {
        Ok(self.modes[self.axis(axis)?])
    }
    fn control_modes(&self, out: &mut [ControlMode]) -> Result<()> {
        check_axes("modes", out.len(), self.axes())?;
        out.copy_from_slice(&self.modes);
        Ok(())
    }
    fn set_control_mode(&mut self, axis: usize, mode: ControlMode) -> Result<()> {
        let a = self.axis(axis)?;
        // Entering a mode starts from where the axis is (no jump).
        self.target[a] = self.pos[a];
        self.ref_vel[a] = 0.0;
        self.modes[a] = mode;
        Ok(())
    }
}

impl TorqueControl for FakeMotionControl {
    fn set_ref_torque(&mut self, axis: usize, torque: f64) -> Result<()> {
        self.need(axis, ControlMode::Torque, "set_ref_torque")?;
        if !torque.is_finite() {
            return Err(DeviceError::NotFinite { what: "torque reference", axis });
        }
        if torque.abs() > self.max_torque {
            return Err(DeviceError::OutOfBounds {
                what: "torque reference",
                axis,
                value: torque,
                min: -self.max_torque,
                max: self.max_torque,
            });
        }
        self.ref_torque[axis] = torque;
        Ok(())
    }
    fn set_ref_torques(&mut self, torques: &[f64]) -> Result<()> {
        check_axes("torques", torques.len(), self.axes())?;
        check_finite("torque reference", torques)?;
        for (a, t) in torques.iter().enumerate() {
            self.set_ref_torque(a, *t)?;
        }
        Ok(())
    }
    fn ref_torques(&self, out: &mut [f64]) -> Result<()> {
        check_axes("torques", out.len(), self.axes())?;
        out.copy_from_slice(&self.ref_torque);
        Ok(())
    }
    fn torques(&self, out: &mut [f64]) -> Result<Stamp> {
        check_axes("torques", out.len(), self.axes())?;
        for ((o, m), r) in out.iter_mut().zip(&self.modes).zip(&self.ref_torque) {
            *o = if *m == ControlMode::Torque { *r } else { 0.0 };
        }
        Ok(self.stamp)
    }
    fn torque_range(&self, axis: usize) -> Result<(f64, f64)> {
        self.axis(axis)?;
        Ok((-self.max_torque, self.max_torque))
    }
}

impl PositionControl for FakeMotionControl {
    fn position_move(&mut self, axis: usize, position: f64) -> Result<()> {
        self.need(axis, ControlMode::Position, "position_move")?;
        self.target[axis] = self.in_limits(axis, "position target", position)?;
        Ok(())
    }
    fn position_moves(&mut self, positions: &[f64]) -> Result<()> {
        check_axes("positions", positions.len(), self.axes())?;
        for (a, p) in positions.iter().enumerate() {
            self.in_limits(a, "position target", *p)?;
            self.need(a, ControlMode::Position, "position_moves")?;
        }
        self.target.copy_from_slice(positions);
        Ok(())
    }
    fn set_ref_speed(&mut self, axis: usize, speed: f64) -> Result<()> {
        let a = self.axis(axis)?;
        if !(speed.is_finite() && speed > 0.0) {
            return Err(DeviceError::InvalidValue {
                what: "reference speed",
                reason: format!("{speed} must be positive"),
            });
        }
        self.ref_speed[a] = speed;
        Ok(())
    }
    fn motion_done(&self, axis: usize) -> Result<bool> {
        let a = self.axis(axis)?;
        Ok(self.modes[a] != ControlMode::Position || (self.pos[a] - self.target[a]).abs() < 1e-9)
    }
    fn stop(&mut self, axis: usize) -> Result<()> {
        let a = self.axis(axis)?;
        self.target[a] = self.pos[a];
        self.ref_vel[a] = 0.0;
        Ok(())
    }
    fn target_position(&self, axis: usize) -> Result<f64> {
        Ok(self.target[self.axis(axis)?])
    }
    fn ref_speed(&self, axis: usize) -> Result<f64> {
        Ok(self.ref_speed[self.axis(axis)?])
    }
}

impl PositionDirect for FakeMotionControl {
    fn set_position(&mut self, axis: usize, position: f64) -> Result<()> {
        self.need(axis, ControlMode::PositionDirect, "set_position")?;
        self.target[axis] = self.in_limits(axis, "position reference", position)?;
        Ok(())
    }
    fn set_positions(&mut self, positions: &[f64]) -> Result<()> {
        check_axes("positions", positions.len(), self.axes())?;
        for (a, p) in positions.iter().enumerate() {
            self.in_limits(a, "position reference", *p)?;
            self.need(a, ControlMode::PositionDirect, "set_positions")?;
        }
        self.target.copy_from_slice(positions);
        Ok(())
    }
    fn ref_position(&self, axis: usize) -> Result<f64> {
        Ok(self.target[self.axis(axis)?])
    }
}

impl VelocityControl for FakeMotionControl {
    fn velocity_move(&mut self, axis: usize, velocity: f64) -> Result<()> {
        self.need(axis, ControlMode::Velocity, "velocity_move")?;
        if !velocity.is_finite() {
            return Err(DeviceError::NotFinite { what: "velocity reference", axis });
        }
        self.ref_vel[axis] = velocity;
        Ok(())
    }
    fn velocity_moves(&mut self, velocities: &[f64]) -> Result<()> {
        check_axes("velocities", velocities.len(), self.axes())?;
        check_finite("velocity reference", velocities)?;
        for a in 0..self.axes() {
            self.need(a, ControlMode::Velocity, "velocity_moves")?;
        }
        self.ref_vel.copy_from_slice(velocities);
        Ok(())
    }
    fn ref_velocity(&self, axis: usize) -> Result<f64> {
        Ok(self.ref_vel[self.axis(axis)?])
    }
}

impl InteractionModes for FakeMotionControl {
    fn interaction_mode(&self, axis: usize) -> Result<InteractionMode> {
        Ok(self.interaction[self.axis(axis)?])
    }
    fn set_interaction_mode(&mut self, axis: usize, mode: InteractionMode) -> Result<()> {
        let a = self.axis(axis)?;
        self.interaction[a] = mode;
        Ok(())
    }
}

impl Impedance for FakeMotionControl {
    fn impedance(&self, axis: usize) -> Result<ImpedanceParams> {
        Ok(self.impedance[self.axis(axis)?])
    }
    fn set_impedance(&mut self, axis: usize, p: ImpedanceParams) -> Result<()> {
        let a = self.axis(axis)?;
        check_impedance(&p, self.impedance_limits(a)?)?;
        self.impedance[a] = p;
        Ok(())
    }
    fn impedance_limits(&self, axis: usize) -> Result<((f64, f64), (f64, f64))> {
        self.axis(axis)?;
        Ok(((0.0, 1000.0), (0.0, 100.0)))
    }
}

/// Refuses impedance parameters that are not finite or lie outside the limits.
pub fn check_impedance(p: &ImpedanceParams, (k, d): ((f64, f64), (f64, f64))) -> Result<()> {
    let ok = p.offset.is_finite()
        && p.stiffness.is_finite()
        && p.damping.is_finite()
        && (k.0..=k.1).contains(&p.stiffness)
        && (d.0..=d.1).contains(&p.damping);
    if !ok {
        return Err(DeviceError::InvalidValue {
            what: "impedance",
            reason: format!(
                "stiffness {} must lie in [{}, {}], damping {} in [{}, {}], all finite",
                p.stiffness, k.0, k.1, p.damping, d.0, d.1
            ),
        });
    }
    Ok(())
}

impl SixAxisForceTorqueSensors for FakeMotionControl {
    fn ft_sensor_count(&self) -> usize {
        self.ft_names.len()
    }
    fn ft_sensor_name(&self, sensor: usize) -> Result<&str> {
        self.ft_names.get(sensor).map(String::as_str).ok_or(DeviceError::OutOfRange {
            what: "F/T sensor",
            index: sensor,
            count: self.ft_names.len(),
        })
    }
    fn ft_sensor_frame(&self, sensor: usize) -> Result<&str> {
        self.ft_sensor_name(sensor)
    }
    fn ft_measure(&self, sensor: usize, out: &mut [f64; 6]) -> Result<Stamp> {
        self.ft_sensor_name(sensor)?;
        let k = sensor as f64 + 1.0;
        let t = self.stamp.time;
        *out = [k, -k, 10.0 * k + t, 0.1, 0.2, 0.3 + t];
        Ok(self.stamp)
    }
}

impl InertialSensors for FakeMotionControl {
    fn imu_count(&self) -> usize {
        usize::from(self.imu_name.is_some())
    }
    fn imu_name(&self, imu: usize) -> Result<&str> {
        match (imu, &self.imu_name) {
            (0, Some(n)) => Ok(n),
            _ => Err(DeviceError::OutOfRange { what: "IMU", index: imu, count: self.imu_count() }),
        }
    }
    fn imu_frame(&self, imu: usize) -> Result<&str> {
        self.imu_name(imu)
    }
    fn imu_measure(&self, imu: usize) -> Result<(ImuMeasure, Stamp)> {
        self.imu_name(imu)?;
        let m = ImuMeasure { rpy: [0.01, 0.02, self.stamp.time], gyro: [0.1, 0.2, 0.3], accel: [0.0, 0.0, 9.81] };
        Ok((m, self.stamp))
    }
}

impl Simulation for FakeMotionControl {
    fn step(&mut self) -> Result<()> {
        self.advance(self.step_size);
        Ok(())
    }
    fn time(&self) -> f64 {
        self.stamp.time
    }
    fn step_size(&self) -> f64 {
        self.step_size
    }
    fn ticks(&self) -> u64 {
        self.ticks
    }
    fn reset(&mut self) -> Result<()> {
        let initial = self.initial.take().ok_or_else(|| DeviceError::NotReady("no initial state".into()))?;
        *self = (*initial).clone();
        self.initial = Some(initial);
        Ok(())
    }
    fn apply_external_wrench(&mut self, link: &str, _wrench: [f64; 6], _duration: f64) -> Result<()> {
        Err(DeviceError::InvalidValue { what: "link", reason: format!("{link:?}: the fake device has no links") })
    }
}

impl ControlLimits for FakeMotionControl {
    fn limits(&self, axis: usize) -> Result<(f64, f64)> {
        Ok(self.limits[self.axis(axis)?])
    }
    fn set_limits(&mut self, axis: usize, lower: f64, upper: f64) -> Result<()> {
        let a = self.axis(axis)?;
        if !(lower.is_finite() && upper.is_finite() && lower < upper) {
            return Err(DeviceError::InvalidValue {
                what: "limits",
                reason: format!("[{lower}, {upper}] is not an interval"),
            });
        }
        self.limits[a] = (lower, upper);
        Ok(())
    }
    fn velocity_limit(&self, axis: usize) -> Result<f64> {
        self.axis(axis)?;
        Ok(f64::INFINITY)
    }
}

impl PidControl for FakeMotionControl {
    fn pid(&self, kind: PidKind, axis: usize) -> Result<Pid> {
        Ok(self.pids[self.axis(axis)?][kind as usize])
    }
    fn set_pid(&mut self, kind: PidKind, axis: usize, pid: Pid) -> Result<()> {
        let a = self.axis(axis)?;
        pid.validate("pid")?;
        self.pids[a][kind as usize] = pid;
        Ok(())
    }
    /// Ideal tracking has no loop: the reference, its error to the state, and no output.
    fn pid_state(&self, kind: PidKind, axis: usize) -> Result<PidState> {
        let a = self.axis(axis)?;
        let (reference, measured) = match kind {
            PidKind::Position => (self.target[a], self.pos[a]),
            PidKind::Velocity => (self.ref_vel[a], self.vel[a]),
            PidKind::Torque => {
                let tau = if self.modes[a] == ControlMode::Torque { self.ref_torque[a] } else { 0.0 };
                (self.ref_torque[a], tau)
            }
        };
        Ok(PidState {
            reference,
            error: reference - measured,
            output: 0.0,
            enabled: self.pid_enabled[a][kind as usize],
        })
    }
    fn set_pid_enabled(&mut self, kind: PidKind, axis: usize, enabled: bool) -> Result<()> {
        let a = self.axis(axis)?;
        self.pid_enabled[a][kind as usize] = enabled;
        Ok(())
    }
    fn reset_pid(&mut self, kind: PidKind, axis: usize) -> Result<()> {
        let _ = (kind, self.axis(axis)?); // no integral to reset
        Ok(())
    }
}

impl MotorParameters for FakeMotionControl {
    fn motor_params(&self, axis: usize) -> Result<MotorParams> {
        Ok(self.motors[self.axis(axis)?])
    }
    fn set_motor_params(&mut self, axis: usize, params: MotorParams) -> Result<()> {
        let a = self.axis(axis)?;
        for (n, v) in
            [("k_tau", params.k_tau), ("k_c", params.k_c), ("k_v", params.k_v), ("max_command", params.max_command)]
        {
            if !(v.is_finite() && v >= 0.0) {
                return Err(DeviceError::InvalidValue {
                    what: "motor parameters",
                    reason: format!("{n} = {v} must be finite and non-negative"),
                });
            }
        }
        self.motors[a] = params;
        Ok(())
    }
}

crate::impl_device!(
    FakeMotionControl,
    "fake_motion_control",
    [
        axis_info,
        encoders,
        control_modes,
        torque_control,
        position_control,
        position_direct,
        velocity_control,
        control_limits,
        pid_control,
        motor_parameters,
        interaction_modes,
        impedance,
        simulation,
        ft_sensors,
        inertial_sensors
    ]
);
