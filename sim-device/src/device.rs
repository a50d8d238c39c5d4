//! The simulator as a `devices` driver (`sim_icub`): created from a [`SimConfig`] given as
//! the device's JSON parameters, and the device interfaces it implements (encoders, control
//! modes, torque, position, position-direct and velocity control, limits, PIDs, motor
//! parameters, F/T sensors, IMU, the simulation), each on its firmware and sensors.

use devices::interfaces::*;
use devices::{ControlMode, ControlModeVocab, Device, DeviceConfig, DeviceError, Registry, Stamp};

use nalgebra::Vector3;
use wbi::spatial::Force;

use crate::firmware::JointFirmware;

type DResult<T> = std::result::Result<T, DeviceError>;

use crate::{SimConfig, SimRobot};

impl SimRobot {
    /// The `devices` factory of the `sim_icub` driver.
    pub fn factory(config: &DeviceConfig) -> devices::Result<Box<dyn Device>> {
        let params = if config.params.is_null() { serde_json::json!({}) } else { config.params.clone() };
        let sim: SimConfig =
            serde_json::from_value(params).map_err(|e| DeviceError::Config(format!("sim_icub parameters: {e}")))?;
        let robot = SimRobot::new(sim).map_err(|e| DeviceError::Config(e.to_string()))?;
        Ok(Box::new(robot))
    }
}

/// Adds the `sim_icub` driver to a registry.
pub fn register(registry: &mut Registry) {
    registry.register("sim_icub", SimRobot::factory);
}

devices::impl_device!(
    SimRobot,
    "sim_icub",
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
        ft_sensors,
        inertial_sensors,
        interaction_modes,
        impedance,
        simulation
    ]
);

impl AxisInfo for SimRobot {
    fn axes(&self) -> usize {
        self.firmware.len()
    }
    fn axis_name(&self, axis: usize) -> DResult<&str> {
        self.axis(axis)?;
        Ok(&self.truth.joints[axis].name)
    }
}

impl Encoders for SimRobot {
    // With the sensed estimator the encoders report what it reads: positions at the encoders'
    // resolution, filtered velocities and accelerations (as a robot's control boards do).
    fn encoders(&self, out: &mut [f64]) -> DResult<Stamp> {
        check_axes("encoders", out.len(), self.axes())?;
        match &self.estimator {
            Some(e) => out.copy_from_slice(e.encoders()),
            None => out.copy_from_slice(self.st.joint_pos.as_slice()),
        }
        Ok(self.stamp())
    }
    fn encoder_speeds(&self, out: &mut [f64]) -> DResult<Stamp> {
        check_axes("encoder speeds", out.len(), self.axes())?;
        let nb = self.truth.base_dofs();
        match &self.estimator {
            Some(e) => out.copy_from_slice(e.velocities()),
            None => out.copy_from_slice(&self.st.nu.as_slice()[nb..]),
        }
        Ok(self.stamp())
    }
    fn encoder_accelerations(&self, out: &mut [f64]) -> DResult<Stamp> {
        check_axes("encoder accelerations", out.len(), self.axes())?;
        let nb = self.truth.base_dofs();
        match &self.estimator {
            Some(e) => out.copy_from_slice(e.accelerations()),
            None => out.copy_from_slice(&self.nu_dot.as_slice()[nb..]),
        }
        Ok(self.stamp())
    }
}

impl ControlModes for SimRobot {
    // A joint its firmware has faulted reports `hwfa`, which our traits cannot set.
    fn control_mode(&self, axis: usize) -> DResult<ControlMode> {
        self.axis(axis)?;
        if self.hw_fault[axis] {
            return Err(DeviceError::ForeignMode { axis, mode: "hwfa".into() });
        }
        Ok(self.firmware[axis].mode)
    }
    fn control_modes(&self, out: &mut [ControlMode]) -> DResult<()> {
        check_axes("control modes", out.len(), self.axes())?;
        for (a, o) in out.iter_mut().enumerate() {
            *o = self.control_mode(a)?;
        }
        Ok(())
    }
    fn board_modes(&self, out: &mut [BoardMode]) -> DResult<()> {
        check_axes("board modes", out.len(), self.axes())?;
        for ((o, f), &fault) in out.iter_mut().zip(&self.firmware).zip(&self.hw_fault) {
            *o = if fault { BoardMode::HardwareFault } else { BoardMode::Control(f.mode) };
        }
        Ok(())
    }
    fn set_control_mode(&mut self, axis: usize, mode: ControlMode) -> DResult<()> {
        self.axis(axis)?;
        if self.hw_fault[axis] {
            // As iCub's boards: a fault is cleared by idle (or force idle), then a mode.
            let name = &self.config.joints[axis];
            if mode != ControlMode::Idle {
                return Err(DeviceError::Refused(format!(
                    "{name} is in hardware fault [hwfa] (its torque measurement stopped): set [idl] or [fidl] first"
                )));
            }
            if self.stale_torque[axis] {
                return Err(DeviceError::Refused(format!(
                    "{name} stays in hardware fault [hwfa]: its torque measurement is still missing"
                )));
            }
            self.clear_fault(axis);
        }
        if mode == ControlMode::Torque && self.position_only[axis] {
            return Err(DeviceError::Refused(position_only_reason(&self.config.joints[axis])));
        }
        let q = self.st.joint_pos[axis];
        self.firmware[axis].set_mode(mode, q);
        Ok(())
    }
}

/// Why a position-only joint refuses torque mode and compliant interaction.
fn position_only_reason(joint: &str) -> String {
    format!(
        "{joint} is position-controlled only, as iCub's neck and wrists (no joint torque sensing): \
         [pos], [posd], [vel] or [idl], stiff"
    )
}

/// One kind of joint reference: its name in errors, the mode it needs, whether it must lie
/// inside the joint limits, and where the firmware keeps it.
struct Reference {
    what: &'static str,
    mode: ControlMode,
    bounded: bool,
    slot: fn(&mut JointFirmware) -> &mut f64,
}

const TORQUE_REF: Reference =
    Reference { what: "torque reference", mode: ControlMode::Torque, bounded: false, slot: |f| &mut f.torque_ref };
const POSITION_TARGET: Reference =
    Reference { what: "position target", mode: ControlMode::Position, bounded: true, slot: |f| &mut f.position_target };
const POSITION_DIRECT_REF: Reference = Reference {
    what: "position reference",
    mode: ControlMode::PositionDirect,
    bounded: false,
    slot: |f| &mut f.position_direct_ref,
};
const VELOCITY_REF: Reference = Reference {
    what: "velocity reference",
    mode: ControlMode::Velocity,
    bounded: false,
    slot: |f| &mut f.velocity_ref,
};

impl SimRobot {
    /// Refuses a reference that is not finite, comes in the wrong mode, or (for bounded ones)
    /// lies outside the limits: it is never stored, let alone integrated.
    fn check_reference(&self, r: &Reference, axis: usize, v: f64) -> DResult<()> {
        if !v.is_finite() {
            return Err(DeviceError::NotFinite { what: r.what, axis });
        }
        let f = &self.firmware[axis];
        if f.mode != r.mode {
            return Err(DeviceError::WrongMode { axis, mode: f.mode.vocab(), what: r.what, needed: r.mode.vocab() });
        }
        let (lo, hi) = f.limits;
        if r.bounded && (v < lo || v > hi) {
            return Err(DeviceError::OutOfBounds { what: r.what, axis, value: v, min: lo, max: hi });
        }
        Ok(())
    }

    fn set_reference(&mut self, r: &Reference, axis: usize, v: f64) -> DResult<()> {
        self.axis(axis)?;
        self.check_reference(r, axis, v)?;
        *(r.slot)(&mut self.firmware[axis]) = v;
        Ok(())
    }

    /// All or nothing: every axis is checked before any changes.
    fn set_references(&mut self, r: &Reference, values: &[f64]) -> DResult<()> {
        check_axes(r.what, values.len(), self.axes())?;
        for (axis, &v) in values.iter().enumerate() {
            self.check_reference(r, axis, v)?;
        }
        for (f, &v) in self.firmware.iter_mut().zip(values) {
            *(r.slot)(f) = v;
        }
        Ok(())
    }
}

impl TorqueControl for SimRobot {
    fn set_ref_torque(&mut self, axis: usize, torque: f64) -> DResult<()> {
        self.set_reference(&TORQUE_REF, axis, torque)
    }
    fn set_ref_torques(&mut self, torques: &[f64]) -> DResult<()> {
        self.set_references(&TORQUE_REF, torques)
    }
    fn ref_torques(&self, out: &mut [f64]) -> DResult<()> {
        check_axes("torque references", out.len(), self.axes())?;
        for (o, f) in out.iter_mut().zip(&self.firmware) {
            *o = f.torque_ref;
        }
        Ok(())
    }
    fn torques(&self, out: &mut [f64]) -> DResult<Stamp> {
        check_axes("torques", out.len(), self.axes())?;
        out.copy_from_slice(self.tau_est.as_slice());
        Ok(self.stamp())
    }
    fn torque_range(&self, axis: usize) -> DResult<(f64, f64)> {
        self.axis(axis)?;
        let t = self.firmware[axis].config.max_torque;
        Ok((-t, t))
    }
}

impl PositionControl for SimRobot {
    fn position_move(&mut self, axis: usize, position: f64) -> DResult<()> {
        self.set_reference(&POSITION_TARGET, axis, position)
    }
    fn position_moves(&mut self, positions: &[f64]) -> DResult<()> {
        self.set_references(&POSITION_TARGET, positions)
    }
    fn set_ref_speed(&mut self, axis: usize, speed: f64) -> DResult<()> {
        self.axis(axis)?;
        if !(speed.is_finite() && speed > 0.0) {
            return Err(DeviceError::InvalidValue { what: "reference speed", reason: format!("{speed} must be > 0") });
        }
        self.firmware[axis].ref_speed = speed;
        Ok(())
    }
    fn motion_done(&self, axis: usize) -> DResult<bool> {
        self.axis(axis)?;
        Ok(self.firmware[axis].motion_done())
    }
    fn stop(&mut self, axis: usize) -> DResult<()> {
        self.axis(axis)?;
        let q = self.st.joint_pos[axis];
        let f = &mut self.firmware[axis];
        f.position_target = q.clamp(f.limits.0, f.limits.1);
        f.velocity_ref = 0.0;
        Ok(())
    }
    fn target_position(&self, axis: usize) -> DResult<f64> {
        self.axis(axis)?;
        Ok(self.firmware[axis].position_target)
    }
    fn ref_speed(&self, axis: usize) -> DResult<f64> {
        self.axis(axis)?;
        Ok(self.firmware[axis].ref_speed)
    }
}

impl PositionDirect for SimRobot {
    fn set_position(&mut self, axis: usize, position: f64) -> DResult<()> {
        self.set_reference(&POSITION_DIRECT_REF, axis, position)
    }
    fn set_positions(&mut self, positions: &[f64]) -> DResult<()> {
        self.set_references(&POSITION_DIRECT_REF, positions)
    }
    fn ref_position(&self, axis: usize) -> DResult<f64> {
        self.axis(axis)?;
        Ok(self.firmware[axis].position_direct_ref)
    }
}

impl VelocityControl for SimRobot {
    fn velocity_move(&mut self, axis: usize, velocity: f64) -> DResult<()> {
        self.set_reference(&VELOCITY_REF, axis, velocity)
    }
    fn velocity_moves(&mut self, velocities: &[f64]) -> DResult<()> {
        self.set_references(&VELOCITY_REF, velocities)
    }
    fn ref_velocity(&self, axis: usize) -> DResult<f64> {
        self.axis(axis)?;
        Ok(self.firmware[axis].velocity_ref)
    }
}

impl InteractionModes for SimRobot {
    fn interaction_mode(&self, axis: usize) -> DResult<InteractionMode> {
        self.axis(axis)?;
        Ok(self.firmware[axis].interaction)
    }
    fn set_interaction_mode(&mut self, axis: usize, mode: InteractionMode) -> DResult<()> {
        self.axis(axis)?;
        if mode == InteractionMode::Compliant && self.position_only[axis] {
            return Err(DeviceError::Refused(position_only_reason(&self.config.joints[axis])));
        }
        let q = self.st.joint_pos[axis];
        self.firmware[axis].set_interaction(mode, q);
        Ok(())
    }
}

impl Impedance for SimRobot {
    fn impedance(&self, axis: usize) -> DResult<ImpedanceParams> {
        self.axis(axis)?;
        Ok(self.firmware[axis].impedance)
    }
    fn set_impedance(&mut self, axis: usize, params: ImpedanceParams) -> DResult<()> {
        self.axis(axis)?;
        devices::fake::check_impedance(&params, crate::config::IMPEDANCE_LIMITS)?;
        self.firmware[axis].impedance = params;
        Ok(())
    }
    fn impedance_limits(&self, axis: usize) -> DResult<((f64, f64), (f64, f64))> {
        self.axis(axis)?;
        Ok(crate::config::IMPEDANCE_LIMITS)
    }
}

impl Simulation for SimRobot {
    fn step(&mut self) -> DResult<()> {
        SimRobot::step(self).map_err(|e| DeviceError::NotReady(e.to_string()))
    }
    fn time(&self) -> f64 {
        self.time
    }
    fn step_size(&self) -> f64 {
        self.config.dt
    }
    fn ticks(&self) -> u64 {
        self.ticks
    }
    fn reset(&mut self) -> DResult<()> {
        // The initial state is what the configuration builds: build it again.
        let offsets: Vec<[f64; 6]> =
            self.ft_offset_estimate.iter().map(|f| [f.lin.x, f.lin.y, f.lin.z, f.ang.x, f.ang.y, f.ang.z]).collect();
        let mut fresh = SimRobot::new(self.config.clone()).map_err(|e| DeviceError::Config(e.to_string()))?;
        // The F/T calibration is the sensors', not the episode's: it survives a reset.
        fresh.set_ft_offset_estimates(&offsets).map_err(|e| DeviceError::Config(e.to_string()))?;
        *self = fresh;
        Ok(())
    }
    fn set_torque_measurement_stale(&mut self, axis: usize, stale: bool) -> DResult<()> {
        self.axis(axis)?;
        self.set_torque_stale(axis, stale).map_err(|e| DeviceError::Config(e.to_string()))
    }
    /// The truth after the last step; the accelerations are those of that step. A fixed
    /// base (on its pole) is at rest where it hangs.
    fn base_state(&self) -> Option<BaseState> {
        let st = &self.st;
        let (roll, pitch, yaw) = nalgebra::Rotation3::from_matrix_unchecked(st.base.rot).euler_angles();
        let mut v = [0.0; 18];
        v[..3].copy_from_slice(st.base.pos.as_slice());
        v[3..6].copy_from_slice(&[roll, pitch, yaw]);
        if !self.config.fixed_base {
            v[6..12].copy_from_slice(&st.nu.as_slice()[..6]);
            v[12..].copy_from_slice(&self.nu_dot.as_slice()[..6]);
        }
        Some(BaseState { values: v })
    }
    fn base_link(&self) -> Option<&str> {
        Some(self.truth.bodies[0].name.as_str())
    }
    fn apply_external_wrench(&mut self, link: &str, wrench: [f64; 6], duration: f64) -> DResult<()> {
        let frame = self.truth.frame(link).ok_or_else(|| DeviceError::InvalidValue {
            what: "link",
            reason: format!("{link:?} is not a link or frame of the model"),
        })?;
        if !(wrench.iter().all(|x| x.is_finite()) && duration.is_finite() && duration >= 0.0) {
            return Err(DeviceError::InvalidValue {
                what: "external wrench",
                reason: "the wrench and the duration must be finite, the duration >= 0".into(),
            });
        }
        if self.external.len() >= 64 {
            return Err(DeviceError::InvalidValue { what: "external wrench", reason: "64 are already acting".into() });
        }
        let f =
            Force::new(Vector3::new(wrench[0], wrench[1], wrench[2]), Vector3::new(wrench[3], wrench[4], wrench[5]));
        self.external.push((frame, f, self.time + duration));
        Ok(())
    }
}

impl ControlLimits for SimRobot {
    fn limits(&self, axis: usize) -> DResult<(f64, f64)> {
        self.axis(axis)?;
        Ok(self.firmware[axis].limits)
    }
    fn set_limits(&mut self, axis: usize, lower: f64, upper: f64) -> DResult<()> {
        self.axis(axis)?;
        // Software limits may only narrow the mechanical ones the physics enforces.
        let (lo, hi) = self.truth.joints[axis].limits;
        if !(lower.is_finite() && upper.is_finite() && lower < upper && lower >= lo && upper <= hi) {
            return Err(DeviceError::InvalidValue {
                what: "joint limits",
                reason: format!("[{lower}, {upper}] must be an interval inside [{lo}, {hi}]"),
            });
        }
        self.firmware[axis].limits = (lower, upper);
        Ok(())
    }
    fn velocity_limit(&self, axis: usize) -> DResult<f64> {
        self.axis(axis)?;
        Ok(self.truth.joints[axis].velocity_limit)
    }
}

impl PidControl for SimRobot {
    /// The torque loop's stiction fields report the friction compensation it applies: the
    /// identified Coulomb friction `k_c`.
    fn pid(&self, kind: PidKind, axis: usize) -> DResult<Pid> {
        self.axis(axis)?;
        let c = &self.firmware[axis].config;
        Ok(match kind {
            PidKind::Torque => {
                let k_c = c.identified().k_c;
                Pid { stiction_up: k_c, stiction_down: k_c, ..c.torque_pid }
            }
            PidKind::Position | PidKind::Velocity => c.position_pid,
        })
    }
    /// A torque PID's (equal) stiction fields set the identified `k_c` the loop compensates.
    fn set_pid(&mut self, kind: PidKind, axis: usize, pid: Pid) -> DResult<()> {
        self.axis(axis)?;
        pid.validate("pid")?;
        if let Some(why) = crate::config::unsupported_pid_fields(kind, &pid) {
            return Err(DeviceError::Refused(why.into()));
        }
        let c = &mut self.firmware[axis].config;
        match kind {
            PidKind::Torque => {
                c.identified = Some(MotorParams { k_c: pid.stiction_up, ..c.identified() });
                c.torque_pid = Pid { stiction_up: 0.0, stiction_down: 0.0, ..pid };
            }
            PidKind::Position | PidKind::Velocity => c.position_pid = pid,
        }
        Ok(())
    }
    fn pid_state(&self, kind: PidKind, axis: usize) -> DResult<PidState> {
        self.axis(axis)?;
        Ok(self.firmware[axis].pid_state(kind))
    }
    fn set_pid_enabled(&mut self, kind: PidKind, axis: usize, enabled: bool) -> DResult<()> {
        self.axis(axis)?;
        self.firmware[axis].set_pid_enabled(kind, enabled);
        Ok(())
    }
    fn reset_pid(&mut self, kind: PidKind, axis: usize) -> DResult<()> {
        self.axis(axis)?;
        self.firmware[axis].reset_pid(kind);
        Ok(())
    }
}

impl MotorParameters for SimRobot {
    fn motor_params(&self, axis: usize) -> DResult<MotorParams> {
        self.axis(axis)?;
        Ok(self.firmware[axis].config.identified())
    }
    fn set_motor_params(&mut self, axis: usize, params: MotorParams) -> DResult<()> {
        self.axis(axis)?;
        let mut c = self.firmware[axis].config;
        c.identified = Some(params);
        c.validate(&self.truth.joints[axis].name)
            .map_err(|e| DeviceError::InvalidValue { what: "motor parameters", reason: e.to_string() })?;
        // These are the firmware's (identified) constants; the motor itself does not change.
        self.firmware[axis].config = c;
        Ok(())
    }
}

impl SixAxisForceTorqueSensors for SimRobot {
    fn ft_sensor_count(&self) -> usize {
        self.ft_meas.len()
    }
    fn ft_sensor_name(&self, sensor: usize) -> DResult<&str> {
        self.truth.ft_sensors.get(sensor).map(|s| s.name.as_str()).ok_or(DeviceError::OutOfRange {
            what: "F/T sensor",
            index: sensor,
            count: self.truth.ft_sensors.len(),
        })
    }
    fn ft_sensor_frame(&self, sensor: usize) -> DResult<&str> {
        self.truth
            .ft_sensors
            .get(sensor)
            .map(|s| self.truth.frames[s.frame].name.as_str())
            .ok_or(DeviceError::OutOfRange { what: "F/T sensor", index: sensor, count: self.truth.ft_sensors.len() })
    }
    fn ft_measure(&self, sensor: usize, out: &mut [f64; 6]) -> DResult<Stamp> {
        let m = self.ft_meas.get(sensor).ok_or(DeviceError::OutOfRange {
            what: "F/T sensor",
            index: sensor,
            count: self.ft_meas.len(),
        })?;
        out[..3].copy_from_slice(m.lin.as_slice());
        out[3..].copy_from_slice(m.ang.as_slice());
        Ok(self.stamp())
    }
}

impl InertialSensors for SimRobot {
    fn imu_count(&self) -> usize {
        usize::from(self.imu_frame.is_some())
    }
    fn imu_name(&self, imu: usize) -> DResult<&str> {
        self.imu_frame(imu).map(|_| "head_imu")
    }
    fn imu_frame(&self, imu: usize) -> DResult<&str> {
        match (imu, self.imu_frame) {
            (0, Some(_)) => Ok("imu_frame"),
            _ => Err(DeviceError::OutOfRange { what: "IMU", index: imu, count: self.imu_count() }),
        }
    }
    fn imu_measure(&self, imu: usize) -> DResult<(ImuMeasure, Stamp)> {
        self.imu_frame(imu)?;
        Ok((self.imu, self.stamp()))
    }
}
