//! Two streams of ours that a host publishes beside YARP's standard ports, for viewers and
//! monitors (`wbc view`, `yarp read`):
//!
//! - `/<robot>/status:o`, [`HostStatusMessage`], ten times a second of wall time:
//!   `(time T) (ticks N) (ticks_per_s R) (late_ticks N) (running 0|1) (trips N) (refused N)
//!   (clients "/a" "/b" ...)`. `ticks_per_s` is measured over the last publication interval;
//!   `clients` are the distinct port-name prefixes (first path segment, e.g. `/wbc`) of the
//!   connections to the robot's control ports (the parts' `rpc:i` and `command:i`, the
//!   clock's RPC): a controller that opens a port per part is one client.
//! - `/<robot>/applyExternalWrench/applied:o`, [`AppliedWrench`], one message per accepted
//!   request of the wrench server: `link fx fy fz tx ty tz duration start`, world axes at the
//!   link frame's origin (N, N m), the duration (s) and the robot time it starts at.
//!
//! Each state stream also has a monitor twin ([`monitor_port`]): the same messages at most
//! every [`MONITOR_PERIOD`], for viewers.
//!
//! A property list, not positions, so that a reader of an older or newer host finds what it
//! knows and ignores the rest.

use yarp_lite::{Bottle, Value};

use super::ProtoError;

/// How often a host writes its monitor twins (wall time): the newest state for a display.
pub const MONITOR_PERIOD: std::time::Duration = std::time::Duration::from_millis(10);

/// The monitor twin of a host's stream `port` (e.g. `/icubSim/all_joints/stateExt:o` →
/// `/icubSim/monitor/all_joints/stateExt:o`): the same messages, at most one every
/// [`MONITOR_PERIOD`] of wall time, for readers that show the newest state and need no more
/// (`wbc view`). A reader of every tick (a controller) reads the stream itself.
pub fn monitor_port(robot: &str, port: &str) -> String {
    let robot = robot.trim_end_matches('/');
    match port.strip_prefix(robot).filter(|r| r.starts_with('/')) {
        Some(rest) => format!("{robot}/monitor{rest}"),
        None => format!("/monitor{port}"),
    }
}

/// The most client names a status message carries (the rest are counted only).
pub const MAX_CLIENTS: usize = 32;

/// What a host reports of itself (see the module).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct HostStatusMessage {
    /// Robot time (s).
    pub time: f64,
    /// Ticks done.
    pub ticks: u64,
    /// Ticks per second of wall time, over the last interval.
    pub ticks_per_s: f64,
    /// Ticks that ended after their deadline (real time).
    pub late_ticks: u64,
    /// Whether the clock runs by itself (real time) rather than waiting for steps.
    pub running: bool,
    /// Watchdog trips, all parts.
    pub trips: u64,
    /// Streamed commands refused, all parts.
    pub refused: u64,
    /// Connected clients (port-name prefixes), at most [`MAX_CLIENTS`].
    pub clients: Vec<String>,
}

fn count(v: u64) -> Value {
    Value::Int64(v.min(i64::MAX as u64) as i64)
}

fn entry(key: &str, v: Value) -> Value {
    Value::List(Bottle::from_values(vec![Value::from(key), v]))
}

/// The value of `key` in a property list (`(key value ...)` entries).
fn lookup<'a>(b: &'a Bottle, key: &str) -> Option<&'a Bottle> {
    b.iter().filter_map(Value::as_list).find(|l| l.get(0).and_then(Value::as_str) == Some(key))
}

fn number(b: &Bottle, key: &'static str) -> Result<f64, ProtoError> {
    lookup(b, key).and_then(|l| l.get(1)).and_then(Value::as_f64).ok_or_else(|| ProtoError::Layout {
        what: key,
        expected: "(key number)",
        found: b.to_text().chars().take(80).collect(),
    })
}

fn whole(b: &Bottle, key: &'static str) -> Result<u64, ProtoError> {
    let x = number(b, key)?;
    if x.is_finite() && x >= 0.0 {
        Ok(x as u64)
    } else {
        Err(ProtoError::Layout { what: key, expected: "a count ≥ 0", found: x.to_string() })
    }
}

impl HostStatusMessage {
    /// The message's bottle.
    pub fn to_bottle(&self) -> Bottle {
        let clients = Bottle::from_values(
            std::iter::once(Value::from("clients"))
                .chain(self.clients.iter().take(MAX_CLIENTS).map(|c| Value::String(c.clone())))
                .collect(),
        );
        Bottle::from_values(vec![
            entry("time", Value::Float64(self.time)),
            entry("ticks", count(self.ticks)),
            entry("ticks_per_s", Value::Float64(self.ticks_per_s)),
            entry("late_ticks", count(self.late_ticks)),
            entry("running", Value::Int32(self.running as i32)),
            entry("trips", count(self.trips)),
            entry("refused", count(self.refused)),
            Value::List(clients),
        ])
    }

    /// Reads a status message; unknown entries are ignored, a missing or ill-typed known one
    /// is an error naming it.
    pub fn parse(b: &Bottle) -> Result<HostStatusMessage, ProtoError> {
        let clients = lookup(b, "clients")
            .map(|l| l.iter().skip(1).take(MAX_CLIENTS).filter_map(Value::as_str).map(str::to_string).collect())
            .unwrap_or_default();
        Ok(HostStatusMessage {
            time: number(b, "time")?,
            ticks: whole(b, "ticks")?,
            ticks_per_s: number(b, "ticks_per_s")?,
            late_ticks: whole(b, "late_ticks")?,
            running: number(b, "running")? != 0.0,
            trips: whole(b, "trips")?,
            refused: whole(b, "refused")?,
            clients,
        })
    }
}

/// The client prefix of a connection's port name: its first path segment (`/wbc/left_leg/rpc`
/// → `/wbc`).
pub fn client_prefix(port: &str) -> &str {
    let rest = port.strip_prefix('/').unwrap_or(port);
    match rest.find('/') {
        Some(k) => &port[..k + (port.len() - rest.len())],
        None => port,
    }
}

/// One external wrench a simulation accepted (see the module).
#[derive(Clone, Debug, PartialEq)]
pub struct AppliedWrench {
    /// The link it acts on.
    pub link: String,
    /// Force, then torque: world axes at the link frame's origin (N, N m).
    pub wrench: [f64; 6],
    /// How long it acts (s of robot time).
    pub duration: f64,
    /// The robot time it starts at.
    pub start: f64,
}

impl AppliedWrench {
    /// The message's bottle.
    pub fn to_bottle(&self) -> Bottle {
        let mut b = Bottle::from_values(vec![Value::String(self.link.clone())]);
        for v in self.wrench.into_iter().chain([self.duration, self.start]) {
            b.push(Value::Float64(v));
        }
        b
    }

    /// Reads one: a link name and eight finite numbers.
    pub fn parse(b: &Bottle) -> Result<AppliedWrench, ProtoError> {
        let layout = |found: String| ProtoError::Layout {
            what: "applied wrench",
            expected: "link fx fy fz tx ty tz duration start",
            found,
        };
        let link = b.get(0).and_then(Value::as_str).ok_or_else(|| layout(b.to_text()))?;
        let nums: Vec<f64> = b.iter().skip(1).filter_map(Value::as_f64).collect();
        if b.len() != 9 || nums.len() != 8 || !nums.iter().all(|x| x.is_finite()) {
            return Err(layout(b.to_text().chars().take(120).collect()));
        }
        Ok(AppliedWrench {
            link: link.to_string(),
            wrench: [nums[0], nums[1], nums[2], nums[3], nums[4], nums[5]],
            duration: nums[6],
            start: nums[7],
        })
    }

    /// Whether it acts at robot time `t`.
    pub fn acts_at(&self, t: f64) -> bool {
        t >= self.start && t < self.start + self.duration
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_and_applied_wrench_round_trip_and_bad_ones_are_named() {
        let s = HostStatusMessage {
            time: 1.5,
            ticks: 1500,
            ticks_per_s: 998.5,
            late_ticks: 3,
            running: true,
            trips: 1,
            refused: 2,
            clients: vec!["/wbc".into(), "/wbcview".into()],
        };
        let b = Bottle::from_text(&s.to_bottle().to_text()).unwrap();
        assert_eq!(HostStatusMessage::parse(&b).unwrap(), s);
        // Entries in any order, unknown ones ignored.
        let b = Bottle::from_text(
            "(extra 1) (refused 0) (trips 0) (running 0) (late_ticks 0) (ticks_per_s 0.0) (ticks 7) (time 0.007)",
        )
        .unwrap();
        let r = HostStatusMessage::parse(&b).unwrap();
        assert_eq!((r.ticks, r.clients.len()), (7, 0));
        let missing = Bottle::from_text("(time 1.0) (ticks 2)").unwrap();
        assert!(matches!(HostStatusMessage::parse(&missing), Err(ProtoError::Layout { what: "ticks_per_s", .. })));
        let negative = Bottle::from_text(
            "(time 1.0) (ticks -2) (ticks_per_s 0.0) (late_ticks 0) (running 0) (trips 0) (refused 0)",
        )
        .unwrap();
        assert!(matches!(HostStatusMessage::parse(&negative), Err(ProtoError::Layout { what: "ticks", .. })));

        let w =
            AppliedWrench { link: "chest".into(), wrench: [10.0, 0.0, 0.0, 0.0, 0.0, 1.0], duration: 0.1, start: 2.0 };
        assert_eq!(AppliedWrench::parse(&Bottle::from_text(&w.to_bottle().to_text()).unwrap()).unwrap(), w);
        assert!(w.acts_at(2.0) && w.acts_at(2.099) && !w.acts_at(2.1) && !w.acts_at(1.999));
        for bad in ["chest 1 2 3", "1 2 3 4 5 6 7 8 9", "chest 1 2 3 4 5 6 7 inf", "chest 1 2 3 4 5 6 7 8 9"] {
            assert!(AppliedWrench::parse(&Bottle::from_text(bad).unwrap()).is_err(), "{bad}");
        }
        assert_eq!(client_prefix("/wbc/left_leg/rpc"), "/wbc");
        assert_eq!(client_prefix("/yarprpc"), "/yarprpc");
        assert_eq!(client_prefix("noslash/x"), "noslash");
        assert_eq!(
            monitor_port("/icubSim", "/icubSim/all_joints/stateExt:o"),
            "/icubSim/monitor/all_joints/stateExt:o"
        );
        assert_eq!(monitor_port("/icubSim/", "/icubSim/left_foot/measures:o"), "/icubSim/monitor/left_foot/measures:o");
        assert_eq!(monitor_port("/icubSim", "/icubSimX/a:o"), "/monitor/icubSimX/a:o");
    }
}
