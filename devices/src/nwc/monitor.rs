//! [`RobotMonitor`]: the streams a viewer or a monitor reads beside the joint states: the
//! host's status (`/<robot>/status:o`), the external wrenches applied
//! (`/<robot>/applyExternalWrench/applied:o`), both ours ([`crate::proto::status`]), and the
//! safety events (`/<robot>/safety:o`). Each is subscribed to where the robot publishes it;
//! a robot served by something else (real YARP, gazebo) has none of them, and
//! [`RobotMonitor::missing`] names them. Read-only, never blocking: [`RobotMonitor::poll`]
//! takes what has arrived.

use std::time::{Duration, Instant};

use yarp_lite::{Carrier, InputPolicy, Network, Port};

use crate::error::Result;
use crate::proto::safety::SafetyEvent;
use crate::proto::status::{AppliedWrench, HostStatusMessage};

use super::{comm, subscribe};

/// The newest of what a robot's monitor streams carried.
#[derive(Clone, Debug, Default)]
pub struct Monitored {
    /// The newest status, and when it arrived.
    pub status: Option<(HostStatusMessage, Instant)>,
    /// The newest external wrench applied.
    pub push: Option<AppliedWrench>,
    /// Safety events so far, and the newest one's text.
    pub events: u64,
    /// The newest event, as its bottle's text.
    pub last_event: Option<String>,
    /// Messages that were not what their stream carries (skipped), and the newest error.
    pub bad_messages: u64,
    /// The newest error.
    pub last_error: Option<String>,
}

/// Subscriptions to a robot's monitor streams (see the module).
pub struct RobotMonitor {
    net: Network,
    /// The robot's streams found at connection, and our input for each (status, applied,
    /// safety), for subscribing again after the robot restarts.
    found: Vec<(String, String)>,
    last_try: Instant,
    status: Option<Port>,
    applied: Option<Port>,
    safety: Option<Port>,
    missing: Vec<String>,
    seen: Monitored,
}

impl RobotMonitor {
    /// Subscribes ports under `local` to those of `robot`'s streams that its name server
    /// lists.
    pub fn connect(net: &Network, robot: &str, local: &str) -> Result<RobotMonitor> {
        let robot = robot.trim_end_matches('/');
        let (mut missing, mut found) = (Vec::new(), Vec::new());
        let mut open = |remote: String, name: &str, policy: InputPolicy| -> Result<Option<Port>> {
            let listed = net.client().and_then(|c| c.query(&remote).ok().flatten()).is_some();
            if !listed {
                missing.push(remote);
                return Ok(None);
            }
            let l = format!("{local}/{name}");
            let port = Port::builder(&l).network(net).input(policy).open_blocking().map_err(comm(&l))?;
            subscribe(net, &remote, port.name(), Carrier::Tcp)?;
            found.push((remote, port.name().to_string()));
            Ok(Some(port))
        };
        let status = open(format!("{robot}/status:o"), "status:i", InputPolicy::Latest)?;
        let applied = open(format!("{robot}/applyExternalWrench/applied:o"), "applied:i", InputPolicy::Fifo(16))?;
        let safety = open(format!("{robot}/safety:o"), "safety:i", InputPolicy::Fifo(64))?;
        Ok(RobotMonitor {
            net: net.clone(),
            found,
            last_try: Instant::now(),
            status,
            applied,
            safety,
            missing,
            seen: Monitored::default(),
        })
    }

    /// The streams this robot does not publish.
    pub fn missing(&self) -> &[String] {
        &self.missing
    }

    /// Takes every message that has arrived, and returns the newest of each stream. A
    /// message that does not parse is counted and skipped.
    pub fn poll(&mut self) -> &Monitored {
        let seen = &mut self.seen;
        let mut bad = |e: String| {
            seen.bad_messages += 1;
            seen.last_error = Some(e);
        };
        let mut take =
            |port: &Option<Port>, f: &mut dyn FnMut(yarp_lite::Bottle) -> std::result::Result<(), String>| {
                let Some(p) = port else { return };
                while let Some(m) = p.try_read() {
                    let r = m.bottle().map_err(|e| e.to_string()).and_then(&mut *f);
                    if let Err(e) = r {
                        bad(format!("{}: {e}", p.name()));
                    }
                }
            };
        let mut status = None;
        take(&self.status, &mut |b| {
            status = Some(HostStatusMessage::parse(&b).map_err(|e| e.to_string())?);
            Ok(())
        });
        let mut push = None;
        take(&self.applied, &mut |b| {
            push = Some(AppliedWrench::parse(&b).map_err(|e| e.to_string())?);
            Ok(())
        });
        let (mut events, mut last) = (0, None);
        take(&self.safety, &mut |b| {
            SafetyEvent::parse(&b).map_err(|e| e.to_string())?;
            events += 1;
            last = Some(b.to_text());
            Ok(())
        });
        if let Some(s) = status {
            self.seen.status = Some((s, Instant::now()));
        }
        // The status comes ten times a second: silent for half a second, the robot went away
        // (or restarted, with new ports): subscribe again, at most that often.
        let silent = self.seen.status.as_ref().is_none_or(|(_, at)| at.elapsed() > Duration::from_millis(500));
        if self.status.is_some() && silent && self.last_try.elapsed() > Duration::from_millis(500) {
            self.last_try = Instant::now();
            for (remote, local) in &self.found {
                let _ = subscribe(&self.net, remote, local, Carrier::Tcp);
            }
        }
        if push.is_some() {
            self.seen.push = push;
        }
        self.seen.events += events;
        if last.is_some() {
            self.seen.last_event = last;
        }
        &self.seen
    }

    /// The newest status, if one came within `max_age`.
    pub fn fresh_status(&self, max_age: Duration) -> Option<&HostStatusMessage> {
        self.seen.status.as_ref().filter(|(_, at)| at.elapsed() <= max_age).map(|(s, _)| s)
    }
}
