//! The joint firmware of thesis §3.2.2, one instance per joint, run at the physics rate:
//! the torque PI with friction compensation, position / velocity PIDs, the motor model with
//! its voltage and torque saturations, and the friction the motor fights.

use devices::interfaces::{ImpedanceParams, InteractionMode, PidKind, PidState};
use devices::ControlMode;

use crate::config::JointConfig;

/// `sign(v)` made linear inside `±band`.
#[inline]
pub fn smooth_sign(v: f64, band: f64) -> f64 {
    (v / band).clamp(-1.0, 1.0)
}

/// State and references of one joint's firmware.
#[derive(Clone, Debug)]
pub struct JointFirmware {
    /// Parameters.
    pub config: JointConfig,
    /// Friction band actually used (≥ the configured one; see [`JointFirmware::new`]).
    pub band: f64,
    /// Position limits (rad).
    pub limits: (f64, f64),
    /// Control mode.
    pub mode: ControlMode,
    /// Torque reference (N m).
    pub torque_ref: f64,
    /// Position-mode target (rad).
    pub position_target: f64,
    /// Position-direct reference (rad).
    pub position_direct_ref: f64,
    /// Velocity reference (rad/s).
    pub velocity_ref: f64,
    /// Reference speed of position moves (rad/s).
    pub ref_speed: f64,
    /// Stiff, or compliant (joint impedance through the torque loop).
    pub interaction: InteractionMode,
    /// The impedance used in compliant interaction.
    pub impedance: ImpedanceParams,
    /// The setpoint the position PID tracks (rad) and its rate (rad/s).
    setpoint: f64,
    setpoint_rate: f64,
    torque_integral: f64,
    position_integral: f64,
    /// Last motor command (V).
    pub command: f64,
    /// Motor torque after saturation (N m).
    pub motor_torque: f64,
    /// The torque the joint receives: motor minus friction (N m), the ground truth (after
    /// [`JointFirmware::finish`]).
    pub joint_torque: f64,
    /// The friction's constant part this step, applied explicitly (N m).
    friction_explicit: f64,
    /// The friction's slope this step (N m s/rad), integrated implicitly by the physics.
    friction_slope: f64,
    /// The estimated torque and the speed of the last tick: where a loop switched on starts.
    last_tau_est: f64,
    last_qd: f64,
    /// The torque loop's last error (for its derivative; NaN: none yet).
    torque_error_prev: f64,
    /// Whether the position loop (which the velocity mode runs too) and the torque loop are
    /// enabled.
    position_enabled: bool,
    torque_enabled: bool,
    /// The loops' last tick: reference, error and output.
    position_state: LoopState,
    torque_state: LoopState,
}

/// One loop's last tick, as the PID interface reports it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct LoopState {
    reference: f64,
    error: f64,
    output: f64,
}

impl JointFirmware {
    /// A firmware in idle mode at position `q`. `inertia` (kg m², the joint's diagonal entry
    /// of the mass matrix) widens the friction band where an explicit step of `dt` would
    /// make the friction's slope unstable (slope ≤ inertia / (4 dt)).
    pub fn new(config: JointConfig, limits: (f64, f64), q: f64, inertia: f64, dt: f64) -> JointFirmware {
        let at_rest = config.stiction.map_or(config.motor.k_c, |s| s.breakaway.max(config.motor.k_c));
        let band = config.friction_band.max(4.0 * at_rest * dt / inertia.max(1e-9));
        JointFirmware {
            config,
            band,
            limits,
            mode: ControlMode::Idle,
            torque_ref: 0.0,
            position_target: q,
            position_direct_ref: q,
            velocity_ref: 0.0,
            ref_speed: config.ref_speed,
            interaction: InteractionMode::Stiff,
            impedance: config.impedance,
            setpoint: q,
            setpoint_rate: 0.0,
            torque_integral: 0.0,
            position_integral: 0.0,
            command: 0.0,
            motor_torque: 0.0,
            joint_torque: 0.0,
            friction_explicit: 0.0,
            friction_slope: 0.0,
            last_tau_est: 0.0,
            last_qd: 0.0,
            torque_error_prev: f64::NAN,
            position_enabled: true,
            torque_enabled: true,
            position_state: LoopState::default(),
            torque_state: LoopState::default(),
        }
    }

    /// What a loop is doing (`Velocity`: the position loop as the velocity mode runs it, its
    /// reference and error in speed).
    pub fn pid_state(&self, kind: PidKind) -> PidState {
        let stiff = self.interaction == InteractionMode::Stiff;
        match kind {
            PidKind::Position => PidState {
                reference: self.position_state.reference,
                error: self.position_state.error,
                output: self.position_state.output,
                enabled: self.position_enabled,
            },
            PidKind::Velocity => {
                let running = stiff && self.mode == ControlMode::Velocity;
                PidState {
                    reference: self.velocity_ref,
                    error: self.velocity_ref - self.last_qd,
                    output: if running { self.position_state.output } else { 0.0 },
                    enabled: self.position_enabled,
                }
            }
            PidKind::Torque => PidState {
                reference: self.torque_state.reference,
                error: self.torque_state.error,
                output: self.torque_state.output,
                enabled: self.torque_enabled,
            },
        }
    }

    /// Enables or disables a loop; a loop enabled again starts from a zero integral.
    pub fn set_pid_enabled(&mut self, kind: PidKind, enabled: bool) {
        let flag = match kind {
            PidKind::Torque => &mut self.torque_enabled,
            PidKind::Position | PidKind::Velocity => &mut self.position_enabled,
        };
        if *flag != enabled {
            *flag = enabled;
            self.reset_pid(kind);
        }
    }

    /// Zeroes a loop's integral and derivative memory.
    pub fn reset_pid(&mut self, kind: PidKind) {
        match kind {
            PidKind::Torque => {
                self.torque_integral = 0.0;
                self.torque_error_prev = f64::NAN;
            }
            PidKind::Position | PidKind::Velocity => self.position_integral = 0.0,
        }
    }

    /// Changes mode, starting the new loop bumplessly: position loops from the current
    /// position; the torque loop with its reference at the torque the joint is estimated to
    /// exert and its integral set so that the motor command does not jump (the joint keeps
    /// its torque until a new reference comes, instead of dipping while the integral winds
    /// up).
    pub fn set_mode(&mut self, mode: ControlMode, q: f64) {
        if mode == self.mode {
            return;
        }
        self.mode = mode;
        self.torque_integral = 0.0;
        self.position_integral = 0.0;
        self.setpoint = q;
        self.setpoint_rate = 0.0;
        self.position_target = q;
        self.position_direct_ref = q;
        self.velocity_ref = 0.0;
        if mode == ControlMode::Torque {
            self.torque_ref = self.last_tau_est;
            self.start_torque_loop(self.torque_ref);
        }
    }

    /// Sets the torque integral so that the loop's first command, for the desired torque
    /// `tau_d`, equals the last command (at the last tick's estimated torque and speed).
    fn start_torque_loop(&mut self, tau_d: f64) {
        let id = self.config.identified();
        let pid = &self.config.torque_pid;
        let friction = id.k_c * smooth_sign(self.last_qd, self.band) + id.k_v * self.last_qd;
        let e = (tau_d - self.last_tau_est).clamp(-pid.error_limit, pid.error_limit);
        let i0 = self.command * id.k_tau - pid.kff * tau_d - pid.kp * e - pid.offset - friction;
        self.torque_integral = i0.clamp(-pid.max_int, pid.max_int);
        self.torque_error_prev = f64::NAN;
    }

    /// The motor command of the last tick (V).
    pub fn command(&self) -> f64 {
        self.command
    }

    /// The torque the motor delivered in the last tick, after the gearbox (N m).
    pub fn motor_torque(&self) -> f64 {
        self.motor_torque
    }

    /// The torque that reached the link in the last tick (N m): the ground truth.
    pub fn joint_torque(&self) -> f64 {
        self.joint_torque
    }

    /// Whether a position move has reached its target.
    pub fn motion_done(&self) -> bool {
        (self.setpoint - self.position_target).abs() < 1e-9
    }

    /// The friction the joint really has at speed `qd` (N m, opposing motion when positive).
    pub fn friction(&self, qd: f64) -> f64 {
        self.coulomb(qd) * smooth_sign(qd, self.band) + self.config.motor.k_v * qd
    }

    /// The Coulomb friction's magnitude at speed `qd`: `k_c`, or with stiction the Stribeck
    /// curve from the breakaway friction at rest.
    fn coulomb(&self, qd: f64) -> f64 {
        let k_c = self.config.motor.k_c;
        match self.config.stiction {
            None => k_c,
            Some(s) => k_c + (s.breakaway - k_c) * (-(qd / s.stribeck_velocity).powi(2)).exp(),
        }
    }

    /// One firmware tick: from the measured position `q`, speed `qd` and estimated torque
    /// `tau_est`, computes the motor command. Returns `(τ₀, c)`: the joint receives
    /// `τ₀ − c θ̇⁺` over the step, where `θ̇⁺` is the speed at its end. The friction's slope `c`
    /// must be integrated implicitly (a stiff friction on a light link is unstable
    /// otherwise); the firmware's own terms, computed from the sampled speed, are explicit as
    /// on the real, digital, controller.
    pub fn tick(&mut self, q: f64, qd: f64, tau_est: f64, dt: f64) -> (f64, f64) {
        self.last_tau_est = tau_est;
        self.last_qd = qd;
        let id = self.config.identified();
        // The loops' references and errors are reported whether or not they run.
        self.position_state = LoopState { reference: self.setpoint, error: self.setpoint - q, output: 0.0 };
        self.torque_state = LoopState { reference: self.torque_ref, error: self.torque_ref - tau_est, output: 0.0 };
        let command = match self.mode {
            ControlMode::Idle => 0.0,
            ControlMode::Torque => self.torque_loop(self.torque_ref, tau_est, qd, dt),
            ControlMode::Position | ControlMode::PositionDirect | ControlMode::Velocity
                if self.interaction == InteractionMode::Compliant =>
            {
                // Joint impedance, as iCub's boards do it: τ_d = k (q_d − q) − d q̇ + offset,
                // tracked by the torque loop on the estimated torque.
                self.advance_setpoint(dt);
                let p = self.impedance;
                let tau_d = p.stiffness * (self.setpoint - q) - p.damping * qd + p.offset;
                self.torque_loop(tau_d, tau_est, qd, dt)
            }
            ControlMode::Position | ControlMode::PositionDirect | ControlMode::Velocity => {
                self.advance_setpoint(dt);
                let pid = &self.config.position_pid;
                let e_measured = self.setpoint - q;
                let u = if self.position_enabled {
                    let e = e_measured.clamp(-pid.error_limit, pid.error_limit);
                    self.position_integral =
                        (self.position_integral + pid.ki * e * dt).clamp(-pid.max_int, pid.max_int);
                    (pid.kp * e + pid.kd * (self.setpoint_rate - qd) + self.position_integral + pid.offset)
                        .clamp(-pid.max_output, pid.max_output)
                } else {
                    0.0
                };
                self.position_state = LoopState { reference: self.setpoint, error: e_measured, output: u };
                u / id.k_tau
            }
        };
        let m = &self.config.motor;
        self.command = command.clamp(-m.max_command, m.max_command);
        self.motor_torque = (m.k_tau * self.command).clamp(-self.config.max_torque, self.config.max_torque);
        // Inside the band the Coulomb friction is a slope (at its value at rest: the breakaway
        // friction with stiction); outside, a constant.
        if qd.abs() < self.band {
            self.friction_explicit = 0.0;
            self.friction_slope = self.coulomb(0.0) / self.band + m.k_v;
        } else {
            self.friction_explicit = self.coulomb(qd) * qd.signum();
            self.friction_slope = m.k_v;
        }
        (self.motor_torque - self.friction_explicit, self.friction_slope)
    }

    /// The torque loop of thesis §3.2.2 on the desired torque `tau_d`: feed-forward and PID
    /// on the error to the estimated torque, plus the identified friction, over the
    /// identified `k_τ`. Disabled, it outputs nothing (the motor off).
    fn torque_loop(&mut self, tau_d: f64, tau_est: f64, qd: f64, dt: f64) -> f64 {
        let id = self.config.identified();
        let pid = &self.config.torque_pid;
        let e_measured = tau_d - tau_est;
        if !self.torque_enabled {
            self.torque_state = LoopState { reference: tau_d, error: e_measured, output: 0.0 };
            return 0.0;
        }
        let e = e_measured.clamp(-pid.error_limit, pid.error_limit);
        self.torque_integral = (self.torque_integral + pid.ki * e * dt).clamp(-pid.max_int, pid.max_int);
        let derivative = if self.torque_error_prev.is_nan() { 0.0 } else { (e - self.torque_error_prev) / dt };
        self.torque_error_prev = e;
        let u = (pid.kff * tau_d + pid.kp * e + self.torque_integral + pid.kd * derivative + pid.offset)
            .clamp(-pid.max_output, pid.max_output);
        self.torque_state = LoopState { reference: tau_d, error: e_measured, output: u };
        (u + id.k_c * smooth_sign(qd, self.band) + id.k_v * qd) / id.k_tau
    }

    /// Switches interaction mode bumplessly: the loops restart from the current position,
    /// and the torque loop of the compliant mode from the last command.
    pub fn set_interaction(&mut self, mode: InteractionMode, q: f64) {
        if mode == self.interaction {
            return;
        }
        self.interaction = mode;
        self.torque_integral = 0.0;
        self.position_integral = 0.0;
        self.setpoint = q;
        self.setpoint_rate = 0.0;
        let position_like =
            matches!(self.mode, ControlMode::Position | ControlMode::PositionDirect | ControlMode::Velocity);
        if mode == InteractionMode::Compliant && position_like {
            // The impedance's torque at the current position, as the first tick computes it.
            let p = self.impedance;
            self.start_torque_loop(-p.damping * self.last_qd + p.offset);
        }
    }

    /// Completes the tick once the speed at the end of the step `qd_end` is known (it was
    /// `qd_start` at the beginning, `dt` earlier); returns the torque the link received
    /// ([`JointFirmware::joint_torque`]): the motor's, less friction, less what accelerated
    /// the rotor (`armature · θ̈`).
    pub fn finish(&mut self, qd_start: f64, qd_end: f64, dt: f64) -> f64 {
        let rotor = self.config.armature * (qd_end - qd_start) / dt;
        self.joint_torque = self.motor_torque - self.friction_explicit - self.friction_slope * qd_end - rotor;
        self.joint_torque
    }

    /// Moves the position setpoint: towards the target at the reference speed (position),
    /// to the direct reference (position-direct), or by the velocity reference (velocity);
    /// always inside the joint limits.
    fn advance_setpoint(&mut self, dt: f64) {
        let (lo, hi) = self.limits;
        let previous = self.setpoint;
        self.setpoint = match self.mode {
            ControlMode::Position => {
                let step = self.ref_speed * dt;
                let d = (self.position_target - self.setpoint).clamp(-step, step);
                self.setpoint + d
            }
            ControlMode::PositionDirect => self.position_direct_ref,
            ControlMode::Velocity => self.setpoint + self.velocity_ref * dt,
            _ => self.setpoint,
        }
        .clamp(lo, hi);
        self.setpoint_rate = (self.setpoint - previous) / dt;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::unsupported_pid_fields;
    use devices::interfaces::Pid;

    #[test]
    fn torque_mode_compensates_friction_and_saturates() {
        let mut c = JointConfig::default_for("l_elbow");
        c.torque_pid.kff = 1.0;
        c.torque_pid.ki = 0.0;
        c.torque_pid.kp = 0.0;
        let mut f = JointFirmware::new(c, (-1.0, 1.0), 0.0, 1.0, 0.001);
        f.set_mode(ControlMode::Torque, 0.0);
        f.torque_ref = 1.5;
        // Moving joint, identified friction = true friction: the joint gets exactly τ_d.
        f.tick(0.0, 0.7, 0.0, 0.001);
        let tau = f.finish(0.7, 0.7, 1e-3);
        assert!((tau - 1.5).abs() < 1e-12, "{tau}");
        // Saturation of the drive.
        f.torque_ref = 1e6;
        f.tick(0.0, 0.0, 0.0, 0.001);
        let tau = f.finish(0.0, 0.0, 1e-3);
        assert!((f.motor_torque - c.max_torque.min(c.motor.k_tau * c.motor.max_command)).abs() < 1e-12);
        assert!(tau <= c.max_torque);
    }

    #[test]
    fn the_torque_loop_applies_its_offset_derivative_and_error_limit_as_its_formula_says() {
        let mut c = JointConfig::default_for("l_elbow");
        c.torque_pid = Pid { kp: 2.0, ki: 0.0, kd: 0.01, kff: 1.0, offset: 0.3, error_limit: 0.5, ..c.torque_pid };
        let mut f = JointFirmware::new(c, (-1.0, 1.0), 0.0, 1.0, 0.001);
        f.set_mode(ControlMode::Torque, 0.0);
        // The switch started the integral bumplessly (cancelling the offset): zeroed here.
        f.reset_pid(PidKind::Torque);
        f.torque_ref = 1.0;
        // At rest (no friction compensation): u = kff τ_d + kp clamp(e) + offset, no derivative
        // on the first tick; the command is u / k_τ.
        f.tick(0.0, 0.0, 0.8, 0.001);
        let u = 1.0 + 2.0 * 0.2 + 0.3;
        assert!((f.command * c.motor.k_tau - u).abs() < 1e-12, "{} vs {u}", f.command * c.motor.k_tau);
        let st = f.pid_state(PidKind::Torque);
        assert!((st.output - u).abs() < 1e-12 && (st.error - 0.2).abs() < 1e-12 && st.reference == 1.0);
        // The error past its limit is clamped (and reported unclamped); the derivative acts on
        // the clamped error's change: (0.5 − 0.2) / 1 ms.
        f.tick(0.0, 0.0, -1.0, 0.001);
        let u = 1.0 + 2.0 * 0.5 + 0.01 * (0.5 - 0.2) / 0.001 + 0.3;
        assert!((f.command * c.motor.k_tau - u).abs() < 1e-9, "{} vs {u}", f.command * c.motor.k_tau);
        assert!((f.pid_state(PidKind::Torque).error - 2.0).abs() < 1e-12);
        // Disabled: no output, the motor off; the position loop is not running (output 0).
        f.set_pid_enabled(PidKind::Torque, false);
        f.tick(0.0, 0.0, 0.8, 0.001);
        assert_eq!(f.command, 0.0);
        assert!(!f.pid_state(PidKind::Torque).enabled && f.pid_state(PidKind::Torque).output == 0.0);
        assert_eq!(f.pid_state(PidKind::Position).output, 0.0);
    }

    #[test]
    fn the_position_loop_integral_resets_and_its_state_is_its_last_tick() {
        let mut c = JointConfig::default_for("l_elbow");
        c.position_pid = Pid::gains(10.0, 100.0, 0.0, 5.0, 20.0);
        let mut f = JointFirmware::new(c, (-1.0, 1.0), 0.0, 1.0, 0.001);
        f.set_mode(ControlMode::PositionDirect, 0.0);
        f.position_direct_ref = 0.1;
        for _ in 0..10 {
            f.tick(0.0, 0.0, 0.0, 0.001);
        }
        // Ten ticks of ki e dt = 100 × 0.1 × 0.001 each.
        let st = f.pid_state(PidKind::Position);
        assert!((st.output - (10.0 * 0.1 + 10.0 * 0.01)).abs() < 1e-12, "{st:?}");
        assert!((st.reference - 0.1).abs() < 1e-15 && (st.error - 0.1).abs() < 1e-15);
        f.reset_pid(PidKind::Position);
        f.tick(0.0, 0.0, 0.0, 0.001);
        assert!((f.pid_state(PidKind::Position).output - (1.0 + 0.01)).abs() < 1e-12);
        assert!(unsupported_pid_fields(PidKind::Position, &Pid { kff: 1.0, ..c.position_pid }).is_some());
        assert!(unsupported_pid_fields(PidKind::Torque, &Pid { stiction_up: 0.2, ..c.torque_pid }).is_some());
        assert!(unsupported_pid_fields(PidKind::Torque, &c.torque_pid).is_none());
    }

    #[test]
    fn idle_joints_only_feel_friction() {
        let c = JointConfig::default_for("l_knee");
        let mut f = JointFirmware::new(c, (-2.0, 0.1), 0.0, 1.0, 0.001);
        f.tick(0.0, 1.0, 5.0, 0.001);
        let tau = f.finish(1.0, 1.0, 1e-3);
        assert!((tau + c.motor.k_c + c.motor.k_v).abs() < 1e-12);
        // Slow: inside the band the friction is the implicit slope.
        let (t0, slope) = f.tick(0.0, 0.001, 5.0, 0.001);
        assert_eq!(t0, 0.0);
        assert!((f.finish(0.002, 0.002, 1e-3) + slope * 0.002).abs() < 1e-15);
    }

    #[test]
    fn stiction_holds_harder_at_rest_and_decays_to_coulomb_with_speed() {
        let mut c = JointConfig::default_for("l_knee");
        let k_c = c.motor.k_c;
        c.stiction = Some(crate::config::Stiction { breakaway: 2.5 * k_c, stribeck_velocity: 1.0 });
        let mut f = JointFirmware::new(c, (-2.0, 0.1), 0.0, 1.0, 0.001);
        // Just outside the band: the breakaway friction; fast: Coulomb and viscous.
        let slow = f.band * 1.01;
        assert!((f.friction(slow) - c.motor.k_v * slow - 2.5 * k_c).abs() < 0.01 * k_c);
        assert!((f.friction(6.0) - k_c - 6.0 * c.motor.k_v).abs() < 1e-12);
        // Idle and moving fast, the joint gets −(Coulomb + viscous), as without stiction...
        f.tick(0.0, 6.0, 0.0, 0.001);
        assert!((f.finish(6.0, 6.0, 1e-3) + k_c + 6.0 * c.motor.k_v).abs() < 1e-12);
        // ...and at rest the band's slope is the breakaway friction's.
        let (_, slope) = f.tick(0.0, 0.0, 0.0, 0.001);
        assert!((slope - (2.5 * k_c / f.band + c.motor.k_v)).abs() < 1e-9);
        // A breakaway below the Coulomb friction is refused.
        c.stiction = Some(crate::config::Stiction { breakaway: 0.5 * k_c, stribeck_velocity: 0.1 });
        assert!(c.validate("l_knee").is_err());
    }

    #[test]
    fn position_setpoints_ramp_at_the_reference_speed_inside_the_limits() {
        let c = JointConfig::default_for("l_knee");
        let mut f = JointFirmware::new(c, (-2.0, 0.1), 0.0, 1.0, 0.001);
        f.set_mode(ControlMode::Position, 0.0);
        f.position_target = 5.0;
        for _ in 0..1000 {
            f.tick(0.0, 0.0, 0.0, 0.001);
        }
        assert!((f.setpoint - 0.1).abs() < 1e-12, "clamped at the upper limit: {}", f.setpoint);
        f.position_target = -0.4;
        f.tick(0.0, 0.0, 0.0, 0.001);
        assert!((f.setpoint - (0.1 - c.ref_speed * 0.001)).abs() < 1e-12);
    }
}
