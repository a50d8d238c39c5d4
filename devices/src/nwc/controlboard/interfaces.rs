//! The device interfaces of a remote control board: each getter one vocab RPC (or the
//! newest streamed state), each setter an RPC or a streamed command, in YARP's units on the
//! wire (degrees for revolute joints) and ours (radians) in the traits.

use yarp_lite::{Bottle, Value, Vocab};

use super::RemoteControlBoard;
use crate::error::{DeviceError, Result};
use crate::interfaces::*;
use crate::proto::controlboard::{field, CommandKind};
use crate::proto::pid as pid_wire;
use crate::proto::vocab as v;
use crate::proto::JointType;

impl AxisInfo for RemoteControlBoard {
    fn axes(&self) -> usize {
        self.names.len()
    }
    fn axis_name(&self, axis: usize) -> Result<&str> {
        Ok(&self.names[self.axis(axis)?])
    }
    fn joint_type(&self, axis: usize) -> Result<JointType> {
        Ok(self.types[self.axis(axis)?])
    }
}

impl Encoders for RemoteControlBoard {
    fn encoders(&self, out: &mut [f64]) -> Result<Stamp> {
        self.state_into(field::POSITION, out, true)
    }
    fn encoder_speeds(&self, out: &mut [f64]) -> Result<Stamp> {
        self.state_into(field::VELOCITY, out, true)
    }
    fn encoder_accelerations(&self, out: &mut [f64]) -> Result<Stamp> {
        self.state_into(field::ACCELERATION, out, true)
    }
}

impl ControlModes for RemoteControlBoard {
    fn control_mode(&self, axis: usize) -> Result<ControlMode> {
        let a = self.axis(axis)?;
        let c = self.fresh()?;
        let m = BoardMode::from_vocab(Vocab(c.jd.control_modes.0[a] as u32));
        m.control_mode().ok_or(DeviceError::ForeignMode { axis: a, mode: m.vocab().as_string() })
    }
    fn control_modes(&self, out: &mut [ControlMode]) -> Result<()> {
        check_axes("modes", out.len(), self.names.len())?;
        for (a, o) in out.iter_mut().enumerate() {
            *o = self.control_mode(a)?;
        }
        Ok(())
    }
    fn board_modes(&self, out: &mut [BoardMode]) -> Result<()> {
        check_axes("board modes", out.len(), self.names.len())?;
        let c = self.fresh()?;
        for (o, &m) in out.iter_mut().zip(&c.jd.control_modes.0) {
            *o = BoardMode::from_vocab(Vocab(m as u32));
        }
        Ok(())
    }
    fn set_control_mode(&mut self, axis: usize, mode: ControlMode) -> Result<()> {
        let a = self.axis(axis)?;
        self.set(vec![
            Value::Vocab(v::ICONTROLMODE),
            Value::Vocab(v::CM_MODE),
            Value::Int32(a as i32),
            Value::Vocab(Vocab::new(mode.vocab())),
        ])
    }
    fn set_control_modes(&mut self, modes: &[ControlMode]) -> Result<()> {
        check_axes("modes", modes.len(), self.names.len())?;
        self.set(vec![
            Value::Vocab(v::ICONTROLMODE),
            Value::Vocab(v::CM_MODES),
            Value::List(modes.iter().map(|m| Value::Vocab(Vocab::new(m.vocab()))).collect()),
        ])
    }
}

impl TorqueControl for RemoteControlBoard {
    fn set_ref_torque(&mut self, axis: usize, torque: f64) -> Result<()> {
        let a = self.axis(axis)?;
        self.stream(CommandKind::Torque, Some(a), &[torque])
    }
    fn set_ref_torques(&mut self, torques: &[f64]) -> Result<()> {
        check_axes("torques", torques.len(), self.names.len())?;
        self.stream(CommandKind::Torque, None, torques)
    }
    fn ref_torques(&self, out: &mut [f64]) -> Result<()> {
        check_axes("torques", out.len(), self.names.len())?;
        let v = self.get(vec![Value::Vocab(v::TORQUE), Value::Vocab(v::REFS)])?;
        copy_list(v.first(), out, |_, x| x)
    }
    fn torques(&self, out: &mut [f64]) -> Result<Stamp> {
        self.state_into(field::TORQUE, out, false)
    }
    fn torque_range(&self, axis: usize) -> Result<(f64, f64)> {
        let a = self.axis(axis)?;
        let v = self.get(vec![Value::Vocab(v::TORQUE), Value::Vocab(v::RANGE), Value::Int32(a as i32)])?;
        pair(&v)
    }
}

fn pair(v: &[Value]) -> Result<(f64, f64)> {
    match (v.first().and_then(Value::as_f64), v.get(1).and_then(Value::as_f64)) {
        (Some(a), Some(b)) => Ok((a, b)),
        _ => Err(DeviceError::Communication("expected two numbers in the reply".into())),
    }
}

fn copy_list(v: Option<&Value>, out: &mut [f64], f: impl Fn(usize, f64) -> f64) -> Result<()> {
    let l = v.and_then(Value::as_list).ok_or_else(|| DeviceError::Communication("expected a list".into()))?;
    check_axes("reply", l.len(), out.len())?;
    for (j, (o, x)) in out.iter_mut().zip(l.iter()).enumerate() {
        *o = f(j, x.as_f64().ok_or_else(|| DeviceError::Communication("expected numbers".into()))?);
    }
    Ok(())
}

impl PositionControl for RemoteControlBoard {
    fn position_move(&mut self, axis: usize, position: f64) -> Result<()> {
        let a = self.axis(axis)?;
        check_finite("position target", &[position])?;
        self.set(vec![Value::Vocab(v::POSITION_MOVE), Value::Int32(a as i32), Value::Float64(position * self.scale[a])])
    }
    fn position_moves(&mut self, positions: &[f64]) -> Result<()> {
        check_axes("positions", positions.len(), self.names.len())?;
        check_finite("position target", positions)?;
        let wire = positions.iter().zip(&self.scale).map(|(x, s)| Value::Float64(x * s)).collect();
        self.set(vec![Value::Vocab(v::POSITION_MOVES), Value::List(wire)])
    }
    fn set_ref_speed(&mut self, axis: usize, speed: f64) -> Result<()> {
        let a = self.axis(axis)?;
        self.set(vec![Value::Vocab(v::REF_SPEED), Value::Int32(a as i32), Value::Float64(speed * self.scale[a])])
    }
    fn motion_done(&self, axis: usize) -> Result<bool> {
        let a = self.axis(axis)?;
        let v = self.get(vec![Value::Vocab(v::MOTION_DONE), Value::Int32(a as i32)])?;
        v.first().and_then(Value::as_bool).ok_or_else(|| DeviceError::Communication("expected a boolean".into()))
    }
    fn stop(&mut self, axis: usize) -> Result<()> {
        let a = self.axis(axis)?;
        self.set(vec![Value::Vocab(v::STOP), Value::Int32(a as i32)])
    }
    fn target_position(&self, axis: usize) -> Result<f64> {
        let a = self.axis(axis)?;
        Ok(self.get_f64(vec![Value::Vocab(v::POSITION_MOVE), Value::Int32(a as i32)])? / self.scale[a])
    }
    fn ref_speed(&self, axis: usize) -> Result<f64> {
        let a = self.axis(axis)?;
        Ok(self.get_f64(vec![Value::Vocab(v::REF_SPEED), Value::Int32(a as i32)])? / self.scale[a])
    }
}

impl PositionDirect for RemoteControlBoard {
    fn set_position(&mut self, axis: usize, position: f64) -> Result<()> {
        let a = self.axis(axis)?;
        self.stream(CommandKind::PositionDirect, Some(a), &[position])
    }
    fn set_positions(&mut self, positions: &[f64]) -> Result<()> {
        check_axes("positions", positions.len(), self.names.len())?;
        self.stream(CommandKind::PositionDirect, None, positions)
    }
    fn ref_position(&self, axis: usize) -> Result<f64> {
        let a = self.axis(axis)?;
        Ok(self.get_f64(vec![Value::Vocab(v::POSITION_DIRECT), Value::Int32(a as i32)])? / self.scale[a])
    }
}

impl VelocityControl for RemoteControlBoard {
    fn velocity_move(&mut self, axis: usize, velocity: f64) -> Result<()> {
        let a = self.axis(axis)?;
        self.stream(CommandKind::Velocity, Some(a), &[velocity])
    }
    fn velocity_moves(&mut self, velocities: &[f64]) -> Result<()> {
        check_axes("velocities", velocities.len(), self.names.len())?;
        self.stream(CommandKind::Velocity, None, velocities)
    }
    fn ref_velocity(&self, axis: usize) -> Result<f64> {
        let a = self.axis(axis)?;
        Ok(self.get_f64(vec![Value::Vocab(v::VELOCITY_MOVE), Value::Int32(a as i32)])? / self.scale[a])
    }
}

impl ControlLimits for RemoteControlBoard {
    fn limits(&self, axis: usize) -> Result<(f64, f64)> {
        let a = self.axis(axis)?;
        let (lo, hi) = pair(&self.get(vec![Value::Vocab(v::LIMITS), Value::Int32(a as i32)])?)?;
        Ok((lo / self.scale[a], hi / self.scale[a]))
    }
    fn set_limits(&mut self, axis: usize, lower: f64, upper: f64) -> Result<()> {
        let a = self.axis(axis)?;
        let s = self.scale[a];
        self.set(vec![
            Value::Vocab(v::LIMITS),
            Value::Int32(a as i32),
            Value::Float64(lower * s),
            Value::Float64(upper * s),
        ])
    }
    fn velocity_limit(&self, axis: usize) -> Result<f64> {
        let a = self.axis(axis)?;
        let (_, hi) = pair(&self.get(vec![Value::Vocab(v::VEL_LIMITS), Value::Int32(a as i32)])?)?;
        Ok(hi / self.scale[a])
    }
}

fn pid_vocab(kind: PidKind) -> Vocab {
    match kind {
        PidKind::Position => v::PIDTYPE_POSITION,
        PidKind::Velocity => v::PIDTYPE_VELOCITY,
        PidKind::Torque => v::PIDTYPE_TORQUE,
    }
}

impl RemoteControlBoard {
    /// `[get] [pid] <what> <type> a`'s one value.
    fn pid_value(&self, what: Vocab, kind: PidKind, a: usize) -> Result<f64> {
        let r = self.get(vec![
            Value::Vocab(v::PID),
            Value::Vocab(what),
            Value::Vocab(pid_vocab(kind)),
            Value::Int32(a as i32),
        ])?;
        r.first()
            .and_then(Value::as_f64)
            .ok_or_else(|| DeviceError::Communication(format!("[get] [pid] [{what}]: expected a number, got {r:?}")))
    }

    /// Wire units per SI unit of a loop's error.
    fn pid_scale(&self, kind: PidKind, a: usize) -> f64 {
        if kind == PidKind::Torque {
            1.0
        } else {
            self.scale[a]
        }
    }
}

impl PidControl for RemoteControlBoard {
    fn pid(&self, kind: PidKind, axis: usize) -> Result<Pid> {
        let a = self.axis(axis)?;
        let r = self.get(vec![
            Value::Vocab(v::PID),
            Value::Vocab(v::PID),
            Value::Vocab(pid_vocab(kind)),
            Value::Int32(a as i32),
        ])?;
        let l = r
            .first()
            .and_then(Value::as_list)
            .ok_or_else(|| DeviceError::Communication("expected a PID list".into()))?;
        let x = pid_wire::fields(l).map_err(DeviceError::Communication)?;
        let s = self.pid_scale(kind, a);
        // The error limit is not among the 10 fields: asked apart.
        let limit = self.pid_value(v::LIM, kind, a)? / s;
        Ok(pid_wire::from_wire(&x, s, limit))
    }
    fn set_pid(&mut self, kind: PidKind, axis: usize, pid: Pid) -> Result<()> {
        let a = self.axis(axis)?;
        pid.validate("pid")?;
        let s = self.pid_scale(kind, a);
        let head = |what| {
            vec![Value::Vocab(v::PID), Value::Vocab(what), Value::Vocab(pid_vocab(kind)), Value::Int32(a as i32)]
        };
        let mut req = head(v::PID);
        req.push(pid_wire::to_value(&pid, s));
        self.set(req)?;
        let mut req = head(v::LIM);
        req.push(Value::Float64(pid.error_limit * s));
        self.set(req)
    }
    fn pid_state(&self, kind: PidKind, axis: usize) -> Result<PidState> {
        let a = self.axis(axis)?;
        let s = self.pid_scale(kind, a);
        Ok(PidState {
            reference: self.pid_value(v::REF, kind, a)? / s,
            error: self.pid_value(v::ERR, kind, a)? / s,
            output: self.pid_value(v::OUTPUT, kind, a)?,
            enabled: self.pid_value(v::ENABLE, kind, a)? != 0.0,
        })
    }
    fn set_pid_enabled(&mut self, kind: PidKind, axis: usize, enabled: bool) -> Result<()> {
        let a = self.axis(axis)?;
        let what = if enabled { v::ENABLE } else { v::DISABLE };
        self.set(vec![Value::Vocab(v::PID), Value::Vocab(what), Value::Vocab(pid_vocab(kind)), Value::Int32(a as i32)])
    }
    fn reset_pid(&mut self, kind: PidKind, axis: usize) -> Result<()> {
        let a = self.axis(axis)?;
        self.set(vec![
            Value::Vocab(v::PID),
            Value::Vocab(v::RESET),
            Value::Vocab(pid_vocab(kind)),
            Value::Int32(a as i32),
        ])
    }
}

impl MotorParameters for RemoteControlBoard {
    fn motor_params(&self, axis: usize) -> Result<MotorParams> {
        let a = self.axis(axis)?;
        let r = self.get(vec![Value::Vocab(v::TORQUE), Value::Vocab(v::MOTOR_PARAMS), Value::Int32(a as i32)])?;
        let l =
            r.first().and_then(Value::as_list).ok_or_else(|| DeviceError::Communication("expected a list".into()))?;
        let x: Vec<f64> = l.iter().filter_map(Value::as_f64).collect();
        if x.len() != 4 {
            return Err(DeviceError::Communication("motor parameters have 4 fields".into()));
        }
        Ok(MotorParams { k_tau: x[2], k_v: x[0] * self.scale[a], k_c: 0.0, max_command: 0.0 })
    }
    fn set_motor_params(&mut self, axis: usize, p: MotorParams) -> Result<()> {
        let a = self.axis(axis)?;
        let l = [p.k_v / self.scale[a], 0.0, p.k_tau, 0.0].iter().map(|&x| Value::Float64(x)).collect();
        self.set(vec![Value::Vocab(v::TORQUE), Value::Vocab(v::MOTOR_PARAMS), Value::Int32(a as i32), Value::List(l)])
    }
}

impl InteractionModes for RemoteControlBoard {
    fn interaction_mode(&self, axis: usize) -> Result<InteractionMode> {
        let a = self.axis(axis)?;
        let c = self.fresh()?;
        let x = Vocab(c.jd.interaction_modes.0[a] as u32);
        InteractionMode::from_vocab(x).ok_or(DeviceError::ForeignMode { axis: a, mode: x.as_string() })
    }
    fn set_interaction_mode(&mut self, axis: usize, mode: InteractionMode) -> Result<()> {
        let a = self.axis(axis)?;
        self.set(vec![
            Value::Vocab(v::INTERACTION),
            Value::Vocab(v::IM_MODE),
            Value::Int32(a as i32),
            Value::Vocab(mode.vocab()),
        ])
    }
}

impl Impedance for RemoteControlBoard {
    fn impedance(&self, axis: usize) -> Result<ImpedanceParams> {
        let a = self.axis(axis)?;
        let s = self.scale[a];
        let kd = self.get(vec![Value::Vocab(v::IMPEDANCE), Value::Vocab(v::IMP_PARAM), Value::Int32(a as i32)])?;
        let kd = kd.first().and_then(Value::as_list).map(|l| l.iter().filter_map(Value::as_f64).collect::<Vec<_>>());
        let off = self.get(vec![Value::Vocab(v::IMPEDANCE), Value::Vocab(v::IMP_OFFSET), Value::Int32(a as i32)])?;
        let off = off.first().and_then(Value::as_list).and_then(|l| l.get(0).and_then(Value::as_f64));
        match (kd.as_deref(), off) {
            (Some([k, d, ..]), Some(o)) => Ok(ImpedanceParams { stiffness: k * s, damping: d * s, offset: o }),
            _ => Err(DeviceError::Communication("unexpected impedance reply".into())),
        }
    }
    fn set_impedance(&mut self, axis: usize, p: ImpedanceParams) -> Result<()> {
        let a = self.axis(axis)?;
        let s = self.scale[a];
        check_finite("impedance", &[p.stiffness, p.damping, p.offset])?;
        self.set(vec![
            Value::Vocab(v::IMPEDANCE),
            Value::Vocab(v::IMP_PARAM),
            Value::Int32(a as i32),
            Value::List(Bottle::from_values(vec![Value::Float64(p.stiffness / s), Value::Float64(p.damping / s)])),
        ])?;
        self.set(vec![
            Value::Vocab(v::IMPEDANCE),
            Value::Vocab(v::IMP_OFFSET),
            Value::Int32(a as i32),
            Value::List(Bottle::from_values(vec![Value::Float64(p.offset)])),
        ])
    }
    fn impedance_limits(&self, axis: usize) -> Result<((f64, f64), (f64, f64))> {
        let a = self.axis(axis)?;
        let s = self.scale[a];
        let r = self.get(vec![Value::Vocab(v::IMPEDANCE), Value::Vocab(v::LIMITS), Value::Int32(a as i32)])?;
        let x: Vec<f64> = r
            .first()
            .and_then(Value::as_list)
            .map(|l| l.iter().filter_map(Value::as_f64).collect())
            .unwrap_or_default();
        match x[..] {
            [k0, k1, d0, d1] => Ok(((k0 * s, k1 * s), (d0 * s, d1 * s))),
            _ => Err(DeviceError::Communication("impedance limits have 4 fields".into())),
        }
    }
}
