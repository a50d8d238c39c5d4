//! `IPidControl` over the control board's RPC (`[get]`/`[set] [pid] <what> <type> ...`), as
//! YARP 3.5's `RPCMessagesParser` lays it out: the gains (`pid`, `pids`, 10 fields each, see
//! [`crate::proto::pid`]), the offset (`off`), the error limit (`lim`, `lims`), the loop's
//! reference (`ref`, `refs`), error (`err`, `errs`) and output (`out`, `outs`), and enabling,
//! disabling and resetting it (`ena`, `dis`, `res`). Types `pos`, `vel` and `trq`; `cur` is
//! refused (the simulated motors have no current loop).
//!
//! A reference set through the PID interface is a reference like any other: `trq` is the
//! torque reference, `vel` the velocity one, `pos` the position-direct reference for a joint
//! in position-direct mode and the position target otherwise, each saturated and seen by
//! the safety layer as the ordinary request would be.

use yarp_lite::Value;

use super::request::{bad, float_list, floats, need, reference, Answer, Req, RpcEffects};
use crate::device::Device;
use crate::error::{DeviceError, Result};
use crate::interfaces::{ControlMode, PidKind};
use crate::nws::part::Part;
use crate::proto::controlboard::CommandKind;
use crate::proto::pid as wire;
use crate::proto::refusals::NO_CURRENT;
use crate::proto::vocab as v;

fn kind_of(x: yarp_lite::Vocab) -> Result<PidKind> {
    Ok(match x {
        v::PIDTYPE_POSITION => PidKind::Position,
        v::PIDTYPE_VELOCITY => PidKind::Velocity,
        v::PIDTYPE_TORQUE => PidKind::Torque,
        v::PIDTYPE_CURRENT => return Err(DeviceError::Refused(NO_CURRENT.into())),
        x => return Err(bad(format!("PID type [{x}]: this board has [pos], [vel] and [trq]"))),
    })
}

/// Wire units per SI unit of the loop's error: position and velocity loops see degrees.
fn scale(kind: PidKind, part: &Part, j: usize) -> f64 {
    match kind {
        PidKind::Torque => 1.0,
        PidKind::Position | PidKind::Velocity => part.scale[j],
    }
}

/// The part's joints a request names: `j` at item 4 for the one-joint forms, all otherwise.
fn joints(part: &Part, r: &Req, one: bool) -> Result<Vec<usize>> {
    Ok(if one { vec![r.axis(part, 4)?] } else { (0..part.len()).collect() })
}

fn values(xs: Vec<f64>, one: bool) -> Answer {
    if one {
        Answer::Get(vec![Value::Float64(xs[0])])
    } else {
        Answer::Get(vec![float_list(xs)])
    }
}

/// `[get] [pid] ...`.
pub(super) fn get(part: &Part, dev: &mut dyn Device, r: &Req) -> Result<Answer> {
    let pc = need(dev.pid_control(), "PIDs")?;
    let kind = kind_of(r.vocab(3))?;
    let what = r.vocab(2);
    let one = [v::PID, v::REF, v::ERR, v::OUTPUT, v::LIM, v::ENABLE].contains(&what);
    let js = joints(part, r, one)?;
    match what {
        v::PID | v::PIDS => {
            let mut all = Vec::with_capacity(js.len());
            for &j in &js {
                all.push(wire::to_value(&pc.pid(kind, part.axes[j])?, scale(kind, part, j)));
            }
            Ok(Answer::Get(if one { all } else { vec![Value::List(all.into_iter().collect())] }))
        }
        v::REF | v::REFS | v::ERR | v::ERRS | v::OUTPUT | v::OUTPUTS => {
            let mut xs = Vec::with_capacity(js.len());
            for &j in &js {
                let st = pc.pid_state(kind, part.axes[j])?;
                let s = scale(kind, part, j);
                xs.push(match what {
                    v::REF | v::REFS => st.reference * s,
                    v::ERR | v::ERRS => st.error * s,
                    _ => st.output,
                });
            }
            Ok(values(xs, one))
        }
        v::LIM | v::LIMS => {
            let mut xs = Vec::with_capacity(js.len());
            for &j in &js {
                xs.push(pc.pid(kind, part.axes[j])?.error_limit * scale(kind, part, j));
            }
            Ok(values(xs, one))
        }
        v::ENABLE => Ok(Answer::Get(vec![Value::Int32(pc.pid_state(kind, part.axes[js[0]])?.enabled as i32)])),
        x => Err(bad(format!("[get] [pid] [{x}] is not known"))),
    }
}

/// `[set] [pid] ...`.
pub(super) fn set(part: &Part, dev: &mut dyn Device, r: &Req, fx: &mut RpcEffects) -> Result<Answer> {
    let kind = kind_of(r.vocab(3))?;
    let n = part.len();
    let what = r.vocab(2);
    if matches!(what, v::REF | v::REFS) {
        return set_references(part, dev, r, fx, kind);
    }
    let pc = need(dev.pid_control(), "PIDs")?;
    match what {
        v::PID => {
            let j = r.axis(part, 4)?;
            let x = wire::fields(r.list(5)?).map_err(bad)?;
            let keep = pc.pid(kind, part.axes[j])?.error_limit;
            pc.set_pid(kind, part.axes[j], wire::from_wire(&x, scale(kind, part, j), keep))?;
        }
        v::PIDS => {
            let l = r.list(4)?;
            if l.len() != n {
                return Err(bad(format!("{} PIDs for {n} axes", l.len())));
            }
            let mut pids = Vec::with_capacity(n);
            for (j, x) in l.iter().enumerate() {
                let b = x.as_list().ok_or_else(|| bad("each PID is a list".into()))?;
                let keep = pc.pid(kind, part.axes[j])?.error_limit;
                pids.push(wire::from_wire(&wire::fields(b).map_err(bad)?, scale(kind, part, j), keep));
            }
            // Validated whole before any is set: a bad one leaves the board as it was.
            for p in &pids {
                p.validate("pid")?;
            }
            for (j, p) in pids.into_iter().enumerate() {
                pc.set_pid(kind, part.axes[j], p)?;
            }
        }
        v::OFFSET => {
            let j = r.axis(part, 4)?;
            let mut p = pc.pid(kind, part.axes[j])?;
            p.offset = r.float(5)?;
            pc.set_pid(kind, part.axes[j], p)?;
        }
        v::LIM | v::LIMS => {
            let (js, xs) = if what == v::LIM {
                (vec![r.axis(part, 4)?], vec![r.float(5)?])
            } else {
                ((0..n).collect(), floats(r.list(4)?, n, "error limits")?)
            };
            let mut pids = Vec::with_capacity(js.len());
            for (&j, &x) in js.iter().zip(&xs) {
                let mut p = pc.pid(kind, part.axes[j])?;
                p.error_limit = x / scale(kind, part, j);
                p.validate("PID error limit")?;
                pids.push(p);
            }
            for (&j, p) in js.iter().zip(pids) {
                pc.set_pid(kind, part.axes[j], p)?;
            }
        }
        v::ENABLE | v::DISABLE => pc.set_pid_enabled(kind, part.axes[r.axis(part, 4)?], what == v::ENABLE)?,
        v::RESET => pc.reset_pid(kind, part.axes[r.axis(part, 4)?])?,
        x => return Err(bad(format!("[set] [pid] [{x}] is not known"))),
    }
    Ok(Answer::Set)
}

/// `[set] [pid] [ref] <type> j x` and `[refs] <type> (x...)`: the ordinary reference of the
/// loop, through the same path (saturation, safety) as its own request.
fn set_references(part: &Part, dev: &mut dyn Device, r: &Req, fx: &mut RpcEffects, kind: PidKind) -> Result<Answer> {
    let n = part.len();
    let (js, xs) = if r.vocab(2) == v::REF {
        (vec![r.axis(part, 4)?], vec![r.float(5)?])
    } else {
        ((0..n).collect(), floats(r.list(4)?, n, "PID references")?)
    };
    let command = |dev: &mut dyn Device, j: usize| -> Result<CommandKind> {
        Ok(match kind {
            PidKind::Torque => CommandKind::Torque,
            PidKind::Velocity => CommandKind::Velocity,
            PidKind::Position => {
                let cm = need(dev.control_modes(), "control modes")?;
                if cm.control_mode(part.axes[j])? == ControlMode::PositionDirect {
                    CommandKind::PositionDirect
                } else {
                    CommandKind::PositionMove
                }
            }
        })
    };
    for (&j, &x) in js.iter().zip(&xs) {
        let k = command(dev, j)?;
        reference(part, dev, fx, k, &[j], &[x])?;
    }
    Ok(Answer::Set)
}
