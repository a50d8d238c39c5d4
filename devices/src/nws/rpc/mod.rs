//! The control board's vocab RPC (`/<robot>/<part>/rpc:i`), answered as YARP 3.5's
//! `controlBoard_nws_yarp` answers it (its `RPCMessagesParser`):
//!
//! - a getter answers `[is] <echo> <value...> [tsta] <count> <time> [ok]`, where the echo is
//!   the request's second item (the interface vocab for `[torq]`, `[pid]` and `[iimp]`
//!   requests), except that `[icmd]` getters echo their method (`[cmds]`, `[cmog]`) and
//!   `[get] [icmd] [cmod] j` the joint, and `[intm]` getters answer without `[is] <echo>`,
//!   as YARP's do;
//! - a setter answers `[ok]`; any failure answers `[fail] "<reason>"` (real clients read item 0
//!   only, and the reason helps humans at `yarp rpc`);
//! - `[get] [prot]` answers `[prot] 1 9 0 [ok]`, without a stamp.
//!
//! Values are in wire units: degrees (deg/s, N m/deg...) for revolute joints. References
//! (torque, velocity, position, position-direct) are saturated to the device's limits, as the
//! firmware saturates them, and what a request did that the safety layer acts on (the axes it
//! gave references or modes, the saturations) is returned in [`RpcEffects`]. A string where a
//! vocab is expected is read as that vocab, as YARP reads it, so `yarp rpc` users may type
//! `get encs` as well as `[get] [encs]`. A pure function of the request and the device: no
//! ports, no threads, testable alone.

use yarp_lite::{Bottle, Stamp, Value, Vocab};

use crate::device::Device;
use crate::error::{DeviceError, Result};
use crate::interfaces::*;
use crate::proto::vocab as v;

mod pid;
mod request;

use request::*;
pub use request::{vocab_of, RpcEffects};

use super::part::Part;
use crate::proto::controlboard::CommandKind;

/// YARP 3.5's control-board protocol version.
pub const PROTOCOL_VERSION: (i32, i32, i32) = (1, 9, 0);

/// The reply stamps' counter (their own, as YARP's), and the time they carry: the epoch by
/// default, as YARP's on a real-time clock, or the time [`RpcStamps::set_time`] last gave
/// (a simulation's, as gazebo's).
#[derive(Debug, Default)]
pub struct RpcStamps {
    stamp: Option<Stamp>,
    time: Option<f64>,
}

impl RpcStamps {
    /// The time the next replies' stamps carry (until set again).
    pub fn set_time(&mut self, time: f64) {
        self.time = Some(time);
    }

    fn next(&mut self) -> Stamp {
        let now = self.time.unwrap_or_else(|| {
            std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
        });
        let s = match self.stamp {
            None => Stamp::new(0, now),
            Some(s) => s.next(now),
        };
        self.stamp = Some(s);
        s
    }
}

pub use crate::proto::refusals::*;

/// Why this board refuses a request YARP 3.5's `controlBoard_nws_yarp` parses, from its verb,
/// its second item and its third (`[get] [pid] [err]`); `None` for one it answers (or does
/// not know: that failure names the vocab).
pub fn refusal(verb: Vocab, what: Vocab, sub: Vocab) -> Option<&'static str> {
    let w = |t: &str| what == Vocab::new(t);
    let set = verb == v::SET;
    Some(match () {
        _ if w("icur") => NO_CURRENT,
        _ if w("ipwm") || w("pwm") || w("pwml") => NO_PWM,
        _ if w("reca") => NO_CALIBRATION,
        _ if w("ivar") && sub != Vocab::new("lvar") => {
            "this board has no remote variables ([get] [ivar] [lvar] lists none)"
        }
        _ if set && ["ere", "eres", "enc", "encs", "mre", "mres", "mnc", "mncs", "mcpr"].iter().any(|t| w(t)) => {
            FIXED_ENCODERS
        }
        _ if w("mcpr") => "the simulated motor encoders are the joint encoders, with no counts per revolution",
        _ if ["aen", "adi", "maxc", "acpk", "acno", "acu", "acus", "asta", "asts", "avsu"].iter().any(|t| w(t)) => {
            NO_AMPLIFIER
        }
        _ if ["tmpl", "tmp", "tmps"].iter().any(|t| w(t)) => NO_TEMPERATURE,
        _ if set && w("gbxr") => "the simulated motors are rigidly geared to their joints: the ratio is 1, fixed",
        _ if ["acc", "accs", "accg"].iter().any(|t| w(t)) => NO_REF_ACCELERATION,
        _ if set && what == v::VEL_LIMITS => {
            "the velocity limits come from the robot's model and stay fixed while it is served"
        }
        _ => return None,
    })
}

/// Answers one request on `part` of `dev`.
pub fn respond(part: &Part, dev: &mut dyn Device, req: &Bottle, stamps: &mut RpcStamps) -> Bottle {
    respond_with(part, dev, req, stamps, &mut RpcEffects::default())
}

/// Answers one request on `part` of `dev`, and says in `fx` (cleared first) what it did.
pub fn respond_with(
    part: &Part,
    dev: &mut dyn Device,
    req: &Bottle,
    stamps: &mut RpcStamps,
    fx: &mut RpcEffects,
) -> Bottle {
    *fx = RpcEffects::default();
    let r = Req(req);
    if r.vocab(0) == v::GET && r.vocab(1) == v::PROTOCOL {
        let (a, b, c) = PROTOCOL_VERSION;
        return Bottle::from_values(vec![
            Value::Vocab(v::PROTOCOL),
            Value::Int32(a),
            Value::Int32(b),
            Value::Int32(c),
            Value::Vocab(v::OK),
        ]);
    }
    let calibration = ["calj", "cljp", "cal", "cald", "park"].iter().any(|t| r.vocab(0) == Vocab::new(t));
    let answer = if calibration {
        Err(DeviceError::Refused(NO_CALIBRATION.into()))
    } else if req.len() < 2 {
        Err(bad("a request is [get] or [set] followed by what (e.g. [get] [axes])".into()))
    } else {
        match r.vocab(0) {
            x @ (v::GET | v::SET) => match refusal(x, r.vocab(1), r.vocab(2)) {
                Some(why) => Err(DeviceError::Refused(why.into())),
                None if x == v::GET => get(part, dev, &r),
                None => set(part, dev, &r, fx),
            },
            x => Err(DeviceError::InvalidValue {
                what: "request",
                reason: format!("[{x}]: requests start with [get] or [set]"),
            }),
        }
    };
    match answer {
        Ok(Answer::Set) => Bottle::from_values(vec![Value::Vocab(v::OK)]),
        Ok(a @ (Answer::Get(_) | Answer::GetBare(_))) => {
            let (mut items, bare) = match a {
                Answer::Get(x) => (x, false),
                Answer::GetBare(x) => (x, true),
                Answer::Set => unreachable!(),
            };
            let mut out = Vec::with_capacity(items.len() + 6);
            if !bare {
                out.push(Value::Vocab(v::IS));
                out.push(match req.get(1) {
                    // A bare word is echoed as the vocab it was read as.
                    Some(Value::String(_)) | None => Value::Vocab(r.vocab(1)),
                    Some(x) => x.clone(),
                });
            }
            out.append(&mut items);
            let s = stamps.next();
            out.push(Value::Vocab(v::TIMESTAMP));
            out.push(Value::Int32(s.count));
            out.push(Value::Float64(s.time));
            out.push(Value::Vocab(v::OK));
            Bottle::from_values(out)
        }
        Err(e) => Bottle::from_values(vec![Value::Vocab(v::FAIL), Value::String(e.to_string())]),
    }
}

fn get(part: &Part, dev: &mut dyn Device, r: &Req) -> Result<Answer> {
    let n = part.len();
    let what = r.vocab(1);
    Ok(match what {
        v::AXES => Answer::Get(vec![Value::Int32(n as i32)]),
        // The motor encoders are the joint encoders: the motors are rigidly geared, ratio 1.
        v::MOTORS_NUMBER | v::MOTOR_ENCODERS_NUMBER => Answer::Get(vec![Value::Int32(n as i32)]),
        v::GEARBOX_RATIO => {
            r.axis(part, 2)?;
            Answer::Get(vec![Value::Float64(1.0)])
        }
        v::REMOTE_VARIABLES => Answer::Get(vec![Value::List(Bottle::new())]),
        v::MOTOR_ENCODER
        | v::MOTOR_ENCODERS
        | v::MOTOR_ENCODER_SPEED
        | v::MOTOR_ENCODER_SPEEDS
        | v::MOTOR_ENCODER_ACC
        | v::MOTOR_ENCODER_ACCS => {
            let joint = match what {
                v::MOTOR_ENCODER => v::ENCODER,
                v::MOTOR_ENCODERS => v::ENCODERS,
                v::MOTOR_ENCODER_SPEED => v::ENCODER_SPEED,
                v::MOTOR_ENCODER_SPEEDS => v::ENCODER_SPEEDS,
                v::MOTOR_ENCODER_ACC => v::ENCODER_ACC,
                _ => v::ENCODER_ACCS,
            };
            let mut items: Vec<Value> = r.0.iter().cloned().collect();
            items[1] = Value::Vocab(joint);
            return get(part, dev, &Req(&Bottle::from_values(items)));
        }
        v::ENCODER | v::ENCODERS | v::ENCODER_SPEED | v::ENCODER_SPEEDS | v::ENCODER_ACC | v::ENCODER_ACCS => {
            let enc = dev.encoders().ok_or(DeviceError::NotImplemented("encoders"))?;
            let info = dev.axis_info().ok_or(DeviceError::NotImplemented("axis info"))?;
            let mut all = vec![0.0; info.axes()];
            match what {
                v::ENCODER | v::ENCODERS => enc.encoders(&mut all)?,
                v::ENCODER_SPEED | v::ENCODER_SPEEDS => enc.encoder_speeds(&mut all)?,
                _ => enc.encoder_accelerations(&mut all)?,
            };
            let wire = |j: usize| all[part.axes[j]] * part.scale[j];
            if matches!(what, v::ENCODER | v::ENCODER_SPEED | v::ENCODER_ACC) {
                Answer::Get(vec![Value::Float64(wire(r.axis(part, 2)?))])
            } else {
                Answer::Get(vec![float_list((0..n).map(wire))])
            }
        }
        v::INFO_NAME => {
            let j = r.axis(part, 2)?;
            Answer::Get(vec![Value::String(part.names[j].clone())])
        }
        v::INFO_TYPE => {
            let j = r.axis(part, 2)?;
            Answer::Get(vec![Value::Int32(part.types[j].vocab().0 as i32)])
        }
        v::ICONTROLMODE => {
            let cm = need(dev.control_modes(), "control modes")?;
            let mut all = vec![BoardMode::Unknown; cm.axes()];
            cm.board_modes(&mut all)?;
            // YARP echoes the method here (`[cmds]`, `[cmog]`), not the interface.
            let echo = |x: Value| Answer::GetBare(vec![Value::Vocab(v::IS), Value::Vocab(r.vocab(2)), x]);
            match r.vocab(2) {
                v::CM_MODES => echo(vocab_list(part.axes.iter().map(|&a| all[a].vocab()))),
                v::CM_MODE => {
                    let j = r.axis(part, 3)?;
                    // YARP echoes the joint here, not the interface.
                    return Ok(Answer::GetBare(vec![
                        Value::Vocab(v::IS),
                        Value::Int32(j as i32),
                        Value::Vocab(all[part.axes[j]].vocab()),
                    ]));
                }
                v::CM_MODE_GROUP => {
                    let js = group(part, r, 3)?;
                    echo(vocab_list(js.iter().map(|&j| all[part.axes[j]].vocab())))
                }
                x => return Err(bad(format!("[get] [icmd] [{x}] is not known"))),
            }
        }
        v::TORQUE => {
            let tc = need(dev.torque_control(), "torque control")?;
            match r.vocab(2) {
                v::AXES => Answer::Get(vec![Value::Int32(n as i32)]),
                v::TRQ | v::TRQS | v::REF | v::REFS => {
                    let mut all = vec![0.0; tc.axes()];
                    if matches!(r.vocab(2), v::TRQ | v::TRQS) {
                        tc.torques(&mut all)?;
                    } else {
                        tc.ref_torques(&mut all)?;
                    }
                    if matches!(r.vocab(2), v::TRQ | v::REF) {
                        Answer::Get(vec![Value::Float64(all[part.axes[r.axis(part, 3)?]])])
                    } else {
                        Answer::Get(vec![float_list(part.axes.iter().map(|&a| all[a]))])
                    }
                }
                v::RANGE => {
                    let (lo, hi) = tc.torque_range(part.axes[r.axis(part, 3)?])?;
                    Answer::Get(vec![Value::Float64(lo), Value::Float64(hi)])
                }
                v::RANGES => {
                    let mut lo = Vec::with_capacity(n);
                    let mut hi = Vec::with_capacity(n);
                    for &a in &part.axes {
                        let (l, h) = tc.torque_range(a)?;
                        lo.push(l);
                        hi.push(h);
                    }
                    Answer::Get(vec![float_list(lo), float_list(hi)])
                }
                v::MOTOR_PARAMS => {
                    let j = r.axis(part, 3)?;
                    let mp = need(dev.motor_parameters(), "motor parameters")?.motor_params(part.axes[j])?;
                    // (bemf bemf_scale ktau ktau_scale): the viscous constant stands for the
                    // back-EMF one (both multiply the joint velocity), per wire units.
                    Answer::Get(vec![float_list([mp.k_v / part.scale[j], 0.0, mp.k_tau, 0.0])])
                }
                x => return Err(bad(format!("[get] [torq] [{x}] is not known"))),
            }
        }
        v::POSITION_MOVE | v::POSITION_MOVES | v::POSITION_MOVE_GROUP => {
            let pc = need(dev.position_control(), "position control")?;
            per_axis(part, r, what, v::POSITION_MOVE, v::POSITION_MOVE_GROUP, |a| pc.target_position(a), true)?
        }
        v::REF_SPEED | v::REF_SPEEDS | v::REF_SPEED_GROUP => {
            let pc = need(dev.position_control(), "position control")?;
            per_axis(part, r, what, v::REF_SPEED, v::REF_SPEED_GROUP, |a| pc.ref_speed(a), true)?
        }
        v::MOTION_DONE | v::MOTION_DONES | v::MOTION_DONE_GROUP => {
            let pc = need(dev.position_control(), "position control")?;
            let axes: Vec<usize> = match what {
                v::MOTION_DONE => vec![r.axis(part, 2)?],
                v::MOTION_DONES => (0..n).collect(),
                _ => group(part, r, 2)?,
            };
            let mut done = true;
            for j in axes {
                done &= pc.motion_done(part.axes[j])?;
            }
            Answer::Get(vec![Value::Int32(done as i32)])
        }
        v::POSITION_DIRECT | v::POSITION_DIRECTS | v::POSITION_DIRECT_GROUP => {
            let pd = need(dev.position_direct(), "position direct")?;
            per_axis(part, r, what, v::POSITION_DIRECT, v::POSITION_DIRECT_GROUP, |a| pd.ref_position(a), true)?
        }
        v::VELOCITY_MOVE | v::VELOCITY_MOVES | v::VELOCITY_MOVE_GROUP => {
            let vc = need(dev.velocity_control(), "velocity control")?;
            per_axis(part, r, what, v::VELOCITY_MOVE, v::VELOCITY_MOVE_GROUP, |a| vc.ref_velocity(a), true)?
        }
        v::LIMITS => {
            let j = r.axis(part, 2)?;
            let (lo, hi) = need(dev.control_limits(), "limits")?.limits(part.axes[j])?;
            Answer::Get(vec![Value::Float64(lo * part.scale[j]), Value::Float64(hi * part.scale[j])])
        }
        v::VEL_LIMITS => {
            let j = r.axis(part, 2)?;
            let max = need(dev.control_limits(), "limits")?.velocity_limit(part.axes[j])?;
            Answer::Get(vec![Value::Float64(0.0), Value::Float64(max * part.scale[j])])
        }
        v::PID => pid::get(part, dev, r)?,
        v::INTERACTION => {
            let im = need(dev.interaction_modes(), "interaction modes")?;
            let js: Vec<usize> = match r.vocab(2) {
                v::IM_MODE => vec![r.axis(part, 3)?],
                v::IM_MODES => (0..n).collect(),
                v::IM_MODE_GROUP => group(part, r, 3)?,
                x => return Err(bad(format!("[get] [intm] [{x}] is not known"))),
            };
            let modes =
                js.iter().map(|&j| im.interaction_mode(part.axes[j]).map(|m| m.vocab())).collect::<Result<Vec<_>>>()?;
            if r.vocab(2) == v::IM_MODE {
                Answer::GetBare(vec![Value::Vocab(modes[0])])
            } else {
                Answer::GetBare(vec![vocab_list(modes)])
            }
        }
        v::IMPEDANCE => {
            let imp = need(dev.impedance(), "impedance")?;
            let j = r.axis(part, 3)?;
            let a = part.axes[j];
            let s = part.scale[j];
            match r.vocab(2) {
                v::IMP_PARAM => {
                    let p = imp.impedance(a)?;
                    Answer::Get(vec![float_list([p.stiffness / s, p.damping / s])])
                }
                v::IMP_OFFSET => Answer::Get(vec![float_list([imp.impedance(a)?.offset])]),
                v::LIMITS => {
                    let ((k0, k1), (d0, d1)) = imp.impedance_limits(a)?;
                    Answer::Get(vec![float_list([k0 / s, k1 / s, d0 / s, d1 / s])])
                }
                x => return Err(bad(format!("[get] [iimp] [{x}] is not known"))),
            }
        }
        x => return Err(bad(format!("[get] [{x}] is not known to this board"))),
    })
}

/// A getter with single (`[x] j`), all (`[xs]`) and group (`[xg] n (js)`) forms.
fn per_axis(
    part: &Part,
    r: &Req,
    what: Vocab,
    one: Vocab,
    grp: Vocab,
    mut f: impl FnMut(usize) -> Result<f64>,
    scaled: bool,
) -> Result<Answer> {
    let scale = |j: usize| if scaled { part.scale[j] } else { 1.0 };
    if what == one {
        let j = r.axis(part, 2)?;
        return Ok(Answer::Get(vec![Value::Float64(f(part.axes[j])? * scale(j))]));
    }
    let js: Vec<usize> = if what == grp { group(part, r, 2)? } else { (0..part.len()).collect() };
    let xs = js.iter().map(|&j| f(part.axes[j]).map(|x| x * scale(j))).collect::<Result<Vec<_>>>()?;
    Ok(Answer::Get(vec![float_list(xs)]))
}

/// A setter's joints and wire values, in its single (`[x] j v`), all (`[xs] (v...)`) and
/// group (`[xg] n (j...) (v...)`) forms.
fn wire_targets(part: &Part, r: &Req, what: Vocab, one: Vocab, grp: Vocab) -> Result<(Vec<usize>, Vec<f64>)> {
    let (js, si) = targets(part, r, what, one, grp)?;
    let wire = js.iter().zip(si).map(|(&j, x)| x * part.scale[j]).collect();
    Ok((js, wire))
}

fn set(part: &Part, dev: &mut dyn Device, r: &Req, fx: &mut RpcEffects) -> Result<Answer> {
    let n = part.len();
    let what = r.vocab(1);
    match what {
        v::ICONTROLMODE => {
            let cm = need(dev.control_modes(), "control modes")?;
            let mode = |x: Vocab| {
                if x == v::CM_CURRENT {
                    return Err(DeviceError::Refused(NO_CURRENT.into()));
                }
                if x == v::CM_PWM {
                    return Err(DeviceError::Refused(NO_PWM.into()));
                }
                BoardMode::from_vocab(x)
                    .control_mode()
                    .ok_or_else(|| bad(format!("[{x}] is not a mode this board can be set to")))
            };
            match r.vocab(2) {
                v::CM_MODE => {
                    let j = r.axis(part, 3)?;
                    cm.set_control_mode(part.axes[j], mode(r.vocab(4))?)?;
                    fx.modes_set.push(j);
                }
                v::CM_MODES => {
                    let l = r.list(3)?;
                    if l.len() != n {
                        return Err(bad(format!("{} modes for {n} axes", l.len())));
                    }
                    let modes = l.iter().map(|x| mode(vocab_of(Some(x)))).collect::<Result<Vec<_>>>()?;
                    for (j, m) in modes.into_iter().enumerate() {
                        cm.set_control_mode(part.axes[j], m)?;
                        fx.modes_set.push(j);
                    }
                }
                v::CM_MODE_GROUP => {
                    let js = group(part, r, 3)?;
                    let l = r.list(5)?;
                    if l.len() != js.len() {
                        return Err(bad(format!("{} modes for {} joints", l.len(), js.len())));
                    }
                    let modes = l.iter().map(|x| mode(vocab_of(Some(x)))).collect::<Result<Vec<_>>>()?;
                    for (j, m) in js.into_iter().zip(modes) {
                        cm.set_control_mode(part.axes[j], m)?;
                        fx.modes_set.push(j);
                    }
                }
                _ => {
                    // YARP's legacy form, `[set] [icmd] <anything> j <mode>`, taken as YARP 3.5
                    // takes it: as [cmod].
                    let j = r.axis(part, 3)?;
                    let m = r.vocab(4);
                    if m == Vocab::new("impo") || m == Vocab::new("imve") {
                        return Err(DeviceError::Refused(
                            "the legacy impedance modes are [pos] or [vel] with [set] [intm] [mode] j [comp]".into(),
                        ));
                    }
                    cm.set_control_mode(part.axes[j], mode(m)?)?;
                    fx.modes_set.push(j);
                }
            }
        }
        v::TORQUE => match r.vocab(2) {
            v::REF => {
                let j = r.axis(part, 3)?;
                reference(part, dev, fx, CommandKind::Torque, &[j], &[r.float(4)?])?;
            }
            v::REFS => {
                let x = floats(r.list(3)?, n, "torques")?;
                let js: Vec<usize> = (0..n).collect();
                reference(part, dev, fx, CommandKind::Torque, &js, &x)?;
            }
            v::REFG => {
                // `[set] [torq] [refg] n (joints) (torques)`.
                let js = group(part, r, 3)?;
                let x = floats(r.list(5)?, js.len(), "torques")?;
                reference(part, dev, fx, CommandKind::Torque, &js, &x)?;
            }
            v::TORQUE_MODE => {
                let cm = need(dev.control_modes(), "control modes")?;
                for (j, &a) in part.axes.iter().enumerate() {
                    cm.set_control_mode(a, ControlMode::Torque)?;
                    fx.modes_set.push(j);
                }
            }
            v::MOTOR_PARAMS => {
                let j = r.axis(part, 3)?;
                let x = floats(r.list(4)?, 4, "motor parameters")?;
                let mp = need(dev.motor_parameters(), "motor parameters")?;
                let mut p = mp.motor_params(part.axes[j])?;
                p.k_v = x[0] * part.scale[j];
                p.k_tau = x[2];
                mp.set_motor_params(part.axes[j], p)?;
            }
            x => return Err(bad(format!("[set] [torq] [{x}] is not known"))),
        },
        v::RELATIVE_MOVES | v::RELATIVE_MOVE_GROUP => {
            let (js, mut xs) = wire_targets(part, r, what, v::RELATIVE_MOVE, v::RELATIVE_MOVE_GROUP)?;
            let pc = need(dev.position_control(), "position control")?;
            for (&j, x) in js.iter().zip(&mut xs) {
                *x += pc.target_position(part.axes[j])? * part.scale[j];
            }
            reference(part, dev, fx, CommandKind::PositionMove, &js, &xs)?;
        }
        v::POSITION_MOVE | v::POSITION_MOVES | v::POSITION_MOVE_GROUP | v::RELATIVE_MOVE => {
            let one = if what == v::RELATIVE_MOVE { v::RELATIVE_MOVE } else { v::POSITION_MOVE };
            let (js, mut xs) = wire_targets(part, r, what, one, v::POSITION_MOVE_GROUP)?;
            if what == v::RELATIVE_MOVE {
                let pc = need(dev.position_control(), "position control")?;
                for (&j, x) in js.iter().zip(&mut xs) {
                    *x += pc.target_position(part.axes[j])? * part.scale[j];
                }
            }
            reference(part, dev, fx, CommandKind::PositionMove, &js, &xs)?;
        }
        v::POSITION_DIRECT | v::POSITION_DIRECTS | v::POSITION_DIRECT_GROUP => {
            let (js, xs) = wire_targets(part, r, what, v::POSITION_DIRECT, v::POSITION_DIRECT_GROUP)?;
            reference(part, dev, fx, CommandKind::PositionDirect, &js, &xs)?;
        }
        v::VELOCITY_MOVE | v::VELOCITY_MOVES | v::VELOCITY_MOVE_GROUP => {
            let (js, xs) = wire_targets(part, r, what, v::VELOCITY_MOVE, v::VELOCITY_MOVE_GROUP)?;
            reference(part, dev, fx, CommandKind::Velocity, &js, &xs)?;
        }
        v::REF_SPEED | v::REF_SPEEDS | v::REF_SPEED_GROUP => {
            let (js, xs) = targets(part, r, what, v::REF_SPEED, v::REF_SPEED_GROUP)?;
            let pc = need(dev.position_control(), "position control")?;
            for (j, x) in js.into_iter().zip(xs) {
                pc.set_ref_speed(part.axes[j], x)?;
            }
        }
        v::STOP | v::STOPS | v::STOP_GROUP => {
            let js: Vec<usize> = match what {
                v::STOP => vec![r.axis(part, 2)?],
                v::STOPS => (0..n).collect(),
                _ => group(part, r, 2)?,
            };
            let pc = need(dev.position_control(), "position control")?;
            for j in js {
                pc.stop(part.axes[j])?;
            }
        }
        v::LIMITS => {
            let j = r.axis(part, 2)?;
            let s = part.scale[j];
            need(dev.control_limits(), "limits")?.set_limits(part.axes[j], r.float(3)? / s, r.float(4)? / s)?;
        }
        v::PID => return pid::set(part, dev, r, fx),
        v::INTERACTION => {
            let im = need(dev.interaction_modes(), "interaction modes")?;
            let mode =
                |x: Vocab| InteractionMode::from_vocab(x).ok_or_else(|| bad(format!("[{x}] is not [stif] or [comp]")));
            let (js, modes): (Vec<usize>, Vec<InteractionMode>) = match r.vocab(2) {
                v::IM_MODE => (vec![r.axis(part, 3)?], vec![mode(r.vocab(4))?]),
                v::IM_MODES => {
                    let l = r.list(3)?;
                    if l.len() != n {
                        return Err(bad(format!("{} modes for {n} axes", l.len())));
                    }
                    ((0..n).collect(), l.iter().map(|x| mode(vocab_of(Some(x)))).collect::<Result<_>>()?)
                }
                v::IM_MODE_GROUP => {
                    let js = group(part, r, 3)?;
                    let l = r.list(5)?;
                    if l.len() != js.len() {
                        return Err(bad(format!("{} modes for {} joints", l.len(), js.len())));
                    }
                    (js, l.iter().map(|x| mode(vocab_of(Some(x)))).collect::<Result<_>>()?)
                }
                x => return Err(bad(format!("[set] [intm] [{x}] is not known"))),
            };
            for (j, m) in js.into_iter().zip(modes) {
                im.set_interaction_mode(part.axes[j], m)?;
            }
        }
        v::IMPEDANCE => {
            let imp = need(dev.impedance(), "impedance")?;
            let j = r.axis(part, 3)?;
            let a = part.axes[j];
            let s = part.scale[j];
            let mut p = imp.impedance(a)?;
            match r.vocab(2) {
                v::IMP_PARAM => {
                    let l = r.list(4)?;
                    if l.len() < 2 {
                        return Err(bad("impedance is (stiffness damping)".into()));
                    }
                    let x = floats(&Bottle::from_values(l.items()[..2].to_vec()), 2, "impedance")?;
                    p.stiffness = x[0] * s;
                    p.damping = x[1] * s;
                }
                v::IMP_OFFSET => {
                    let l = r.list(4)?;
                    p.offset = l.get(0).and_then(Value::as_f64).ok_or_else(|| bad("the offset is (torque)".into()))?;
                }
                x => return Err(bad(format!("[set] [iimp] [{x}] is not known"))),
            }
            imp.set_impedance(a, p)?;
        }
        x => return Err(bad(format!("[set] [{x}] is not known to this board"))),
    }
    Ok(Answer::Set)
}

/// A setter's joints and SI values, in its single (`[x] j v`), all (`[xs] (v...)`) and
/// group (`[xg] n (j...) (v...)`) forms.
fn targets(part: &Part, r: &Req, what: Vocab, one: Vocab, grp: Vocab) -> Result<(Vec<usize>, Vec<f64>)> {
    let (js, wire): (Vec<usize>, Vec<f64>) = if what == one {
        (vec![r.axis(part, 2)?], vec![r.float(3)?])
    } else if what == grp {
        let js = group(part, r, 2)?;
        let xs = floats(r.list(4)?, js.len(), "values")?;
        (js, xs)
    } else {
        ((0..part.len()).collect(), floats(r.list(2)?, part.len(), "values")?)
    };
    let si = js.iter().zip(&wire).map(|(&j, &x)| x / part.scale[j]).collect();
    Ok((js, si))
}
