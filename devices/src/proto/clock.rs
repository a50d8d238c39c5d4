//! gazebo-yarp-plugins' clock on the wire: `/clock` streams the simulated time as a Bottle
//! `(seconds nanoseconds)` of int32 (what YARP's `NetworkClock` reads when a process runs
//! with `YARP_CLOCK=/clock`), and `/clock/rpc` serves the thrift `ClockServer` service.
//!
//! Thrift requests from a generated client are plain lists whose first item is the
//! function's name as a string (`writeTag` writes names longer than four characters as
//! strings); `yarp rpc` sends the same words as text. Replies: `()` for a void call, `(x)`
//! for a double, `([done])` for a oneway call that was sent with a reply wanted.

use yarp_lite::{Bottle, Value};

use super::vocab as v;
use super::ProtoError;

/// One `ClockServer` request.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ClockRequest {
    /// `oneway pauseSimulation()`.
    Pause,
    /// `oneway continueSimulation()`.
    Continue,
    /// `oneway stepSimulation(i32 n = 1)`.
    Step(u32),
    /// `stepSimulationAndWait(i32 n = 1)`: replies once the steps are done.
    StepAndWait(u32),
    /// `resetSimulationTime()`.
    ResetTime,
    /// `double getSimulationTime()`.
    GetTime,
    /// `double getStepSize()`.
    GetStepSize,
    /// `oneway resetSimulation()`.
    Reset,
    /// `help [function]`.
    Help,
}

/// The largest step count one request may ask for (a minute at 1 kHz... times a hundred:
/// a bound against a typo, not a policy).
pub const MAX_STEPS: u32 = 6_000_000;

impl ClockRequest {
    /// Decodes a request Bottle.
    pub fn parse(b: &Bottle) -> Result<ClockRequest, ProtoError> {
        let name = match b.get(0) {
            Some(Value::String(s)) => s.as_str(),
            Some(Value::Vocab(x)) => return Err(ProtoError::Unknown(format!("[{x}]"))),
            other => {
                return Err(ProtoError::Layout {
                    what: "ClockServer request",
                    expected: "a function name",
                    found: format!("{other:?}"),
                })
            }
        };
        let steps = || -> Result<u32, ProtoError> {
            match b.get(1) {
                None => Ok(1),
                Some(x) => match x.as_i64() {
                    Some(n) if n >= 0 && n <= MAX_STEPS as i64 => Ok(n as u32),
                    _ => Err(ProtoError::Layout {
                        what: "numberOfSteps",
                        expected: "an integer in [0, 6000000]",
                        found: x.to_text(),
                    }),
                },
            }
        };
        Ok(match name {
            "pauseSimulation" => ClockRequest::Pause,
            "continueSimulation" => ClockRequest::Continue,
            "stepSimulation" => ClockRequest::Step(steps()?),
            "stepSimulationAndWait" => ClockRequest::StepAndWait(steps()?),
            "resetSimulationTime" => ClockRequest::ResetTime,
            "getSimulationTime" => ClockRequest::GetTime,
            "getStepSize" => ClockRequest::GetStepSize,
            "resetSimulation" => ClockRequest::Reset,
            "help" => ClockRequest::Help,
            other => return Err(ProtoError::Unknown(other.to_string())),
        })
    }

    /// Encodes the request as a generated thrift client sends it.
    pub fn to_bottle(self) -> Bottle {
        let (name, n) = match self {
            ClockRequest::Pause => ("pauseSimulation", None),
            ClockRequest::Continue => ("continueSimulation", None),
            ClockRequest::Step(n) => ("stepSimulation", Some(n)),
            ClockRequest::StepAndWait(n) => ("stepSimulationAndWait", Some(n)),
            ClockRequest::ResetTime => ("resetSimulationTime", None),
            ClockRequest::GetTime => ("getSimulationTime", None),
            ClockRequest::GetStepSize => ("getStepSize", None),
            ClockRequest::Reset => ("resetSimulation", None),
            ClockRequest::Help => ("help", None),
        };
        // A plain (unspecialised) list, as `writeListHeader` writes it.
        let mut items = vec![Value::String(name.into())];
        if let Some(n) = n {
            items.push(Value::Int32(n as i32));
        }
        Bottle::plain_from_values(items)
    }

    /// True for the thrift `oneway` functions (the caller does not wait for a reply).
    pub fn is_oneway(self) -> bool {
        matches!(self, ClockRequest::Pause | ClockRequest::Continue | ClockRequest::Step(_) | ClockRequest::Reset)
    }
}

/// The reply to a oneway call that was sent wanting one: `([done])`.
pub fn done_reply() -> Bottle {
    Bottle::from_values(vec![Value::Vocab(v::DONE)])
}

/// The `/clock` message for `time` seconds: `(seconds nanoseconds)`.
pub fn time_message(time: f64) -> Bottle {
    let t = time.max(0.0);
    let mut secs = t.floor();
    let mut nanos = ((t - secs) * 1e9).round();
    if nanos >= 1e9 {
        secs += 1.0;
        nanos -= 1e9;
    }
    let secs = secs.min(i32::MAX as f64) as i32;
    Bottle::from_values(vec![Value::Int32(secs), Value::Int32(nanos as i32)])
}

/// The time a `/clock` message carries.
pub fn parse_time_message(b: &Bottle) -> Result<f64, ProtoError> {
    match (b.get(0).and_then(Value::as_i64), b.get(1).and_then(Value::as_i64), b.len()) {
        (Some(s), Some(ns), 2) if (0..1_000_000_000).contains(&ns) => Ok(s as f64 + ns as f64 * 1e-9),
        _ => Err(ProtoError::Layout { what: "/clock", expected: "(seconds nanoseconds)", found: b.to_text() }),
    }
}
