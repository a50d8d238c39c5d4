//! The safety layer's events on `/<robot>/safety:o`, one Bottle each:
//!
//! ```text
//! (refused  part client reason)                   a streamed command refused whole
//! (watchdog part client time (axes...) last)      a client's axes put in the safe mode
//! (saturated part client count)                   references saturated to a limit
//! (fault part axis on|off time)                   an axis's hardware fault ([hwfa]) starts or ends
//! ```
//!
//! `time` is the robot time of the trip and `last` that of the client's last reference (s);
//! `axes` are indices into the part.

use yarp_lite::{Bottle, Value};

use super::ProtoError;

/// Most axes one watchdog event lists.
pub const MAX_AXES: usize = 1024;

/// One safety event.
#[derive(Clone, Debug, PartialEq)]
pub enum SafetyEvent {
    /// A streamed command refused whole (malformed, non-finite, out of range, leased away).
    Refused {
        /// The part it was sent to.
        part: String,
        /// The client (its port name without the last component).
        client: String,
        /// Why.
        reason: String,
    },
    /// A client's axes put in the safe mode after its watchdog expired.
    Watchdog {
        /// The part.
        part: String,
        /// The client.
        client: String,
        /// Robot time of the trip (s).
        time: f64,
        /// The part's axes put in the safe mode.
        axes: Vec<usize>,
        /// Robot time of the client's last reference (s).
        last: f64,
    },
    /// References saturated to a limit: every RPC that saturates, and a stream's first
    /// saturation and every 1000th (the part's counter has them all).
    Saturated {
        /// The part.
        part: String,
        /// The client.
        client: String,
        /// Values saturated: by this request, or by the stream so far.
        count: u64,
    },
    /// An axis's hardware fault (`hwfa`: its motor off) starts (`on`) or ends.
    Fault {
        /// The part.
        part: String,
        /// The part's axis, by name.
        axis: String,
        /// Whether it starts.
        on: bool,
        /// Robot time (s).
        time: f64,
    },
}

impl SafetyEvent {
    /// The event's Bottle.
    pub fn to_bottle(&self) -> Bottle {
        match self {
            SafetyEvent::Refused { part, client, reason } => Bottle::from_values(vec![
                Value::from("refused"),
                Value::String(part.clone()),
                Value::String(client.clone()),
                Value::String(reason.clone()),
            ]),
            SafetyEvent::Watchdog { part, client, time, axes, last } => Bottle::from_values(vec![
                Value::from("watchdog"),
                Value::String(part.clone()),
                Value::String(client.clone()),
                Value::Float64(*time),
                Value::List(axes.iter().map(|&j| Value::Int32(j as i32)).collect()),
                Value::Float64(*last),
            ]),
            SafetyEvent::Fault { part, axis, on, time } => Bottle::from_values(vec![
                Value::from("fault"),
                Value::String(part.clone()),
                Value::String(axis.clone()),
                Value::from(if *on { "on" } else { "off" }),
                Value::Float64(*time),
            ]),
            SafetyEvent::Saturated { part, client, count } => Bottle::from_values(vec![
                Value::from("saturated"),
                Value::String(part.clone()),
                Value::String(client.clone()),
                Value::Int64(i64::try_from(*count).unwrap_or(i64::MAX)),
            ]),
        }
    }

    /// Decodes an event.
    pub fn parse(b: &Bottle) -> Result<SafetyEvent, ProtoError> {
        let text = |k: usize, what: &'static str| -> Result<String, ProtoError> {
            b.get(k).and_then(Value::as_str).map(str::to_string).ok_or_else(|| ProtoError::Layout {
                what,
                expected: "a string",
                found: b.get(k).map_or("nothing".into(), Value::to_text),
            })
        };
        let number = |k: usize, what: &'static str| -> Result<f64, ProtoError> {
            b.get(k).and_then(Value::as_f64).ok_or_else(|| ProtoError::Layout {
                what,
                expected: "a number",
                found: b.get(k).map_or("nothing".into(), Value::to_text),
            })
        };
        match b.get(0).and_then(Value::as_str) {
            Some("refused") if b.len() == 4 => Ok(SafetyEvent::Refused {
                part: text(1, "part")?,
                client: text(2, "client")?,
                reason: text(3, "reason")?,
            }),
            Some("watchdog") if b.len() == 6 => {
                let list = match b.get(4) {
                    Some(Value::List(l)) => l,
                    other => {
                        return Err(ProtoError::Layout {
                            what: "axes",
                            expected: "a list",
                            found: other.map_or("nothing".into(), Value::to_text),
                        })
                    }
                };
                if list.len() > MAX_AXES {
                    return Err(ProtoError::TooLong { what: "axes", got: list.len(), limit: MAX_AXES });
                }
                let axes = list
                    .iter()
                    .map(|v| v.as_i64().filter(|&a| (0..MAX_AXES as i64).contains(&a)).map(|a| a as usize))
                    .collect::<Option<Vec<_>>>()
                    .ok_or_else(|| ProtoError::Layout {
                        what: "axes",
                        expected: "axis indices",
                        found: list.to_text(),
                    })?;
                Ok(SafetyEvent::Watchdog {
                    part: text(1, "part")?,
                    client: text(2, "client")?,
                    time: number(3, "time")?,
                    axes,
                    last: number(5, "last")?,
                })
            }
            Some("fault") if b.len() == 5 => Ok(SafetyEvent::Fault {
                part: text(1, "part")?,
                axis: text(2, "axis")?,
                on: match b.get(3).and_then(Value::as_str) {
                    Some("on") => true,
                    Some("off") => false,
                    _ => {
                        return Err(ProtoError::Layout {
                            what: "fault",
                            expected: "on or off",
                            found: b.get(3).map_or("nothing".into(), Value::to_text),
                        })
                    }
                },
                time: number(4, "time")?,
            }),
            Some("saturated") if b.len() == 4 => Ok(SafetyEvent::Saturated {
                part: text(1, "part")?,
                client: text(2, "client")?,
                count: b.get(3).and_then(Value::as_i64).and_then(|c| u64::try_from(c).ok()).ok_or_else(|| {
                    ProtoError::Layout {
                        what: "count",
                        expected: "a non-negative integer",
                        found: b.get(3).map_or("nothing".into(), Value::to_text),
                    }
                })?,
            }),
            _ => Err(ProtoError::Layout {
                what: "safety event",
                expected: "(refused part client reason), (watchdog part client time (axes) last), (saturated part client count) or (fault part axis on|off time)",
                found: b.to_text(),
            }),
        }
    }

    /// The part the event is about.
    pub fn part(&self) -> &str {
        match self {
            SafetyEvent::Refused { part, .. }
            | SafetyEvent::Watchdog { part, .. }
            | SafetyEvent::Saturated { part, .. }
            | SafetyEvent::Fault { part, .. } => part,
        }
    }

    /// The client the event is about.
    pub fn client(&self) -> &str {
        match self {
            SafetyEvent::Refused { client, .. }
            | SafetyEvent::Watchdog { client, .. }
            | SafetyEvent::Saturated { client, .. } => client,
            // A fault is the robot's, not a client's.
            SafetyEvent::Fault { .. } => "",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn events_round_trip_and_bad_ones_are_named() {
        for e in [
            SafetyEvent::Refused { part: "left_leg".into(), client: "/ctrl".into(), reason: "NaN at axis 2".into() },
            SafetyEvent::Watchdog {
                part: "all_joints".into(),
                client: "/c".into(),
                time: 1.25,
                axes: vec![0, 3],
                last: 1.2,
            },
            SafetyEvent::Saturated { part: "torso".into(), client: "/gui".into(), count: 3 },
            SafetyEvent::Fault { part: "left_leg".into(), axis: "l_knee".into(), on: true, time: 2.01 },
        ] {
            assert_eq!(SafetyEvent::parse(&e.to_bottle()).unwrap(), e);
        }
        for bad in [
            "(refused a b)",
            "(watchdog p c 1.0 (0 -1) 0.5)",
            "(watchdog p c x (0) 0.5)",
            "(saturated p c -1)",
            "(saturated p c)",
            "(hello)",
            "()",
        ] {
            let b = Bottle::from_text(bad).unwrap();
            assert!(SafetyEvent::parse(&b).is_err(), "{bad}");
        }
    }
}
