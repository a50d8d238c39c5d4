//! The server's safety layer, which protects the robot whatever the client:
//!
//! - **Watchdog per client.** A client is the sender's port name without its last component
//!   (`/ctrl/command:o` and `/ctrl/rpc:o` are both `/ctrl`, as `remote_controlboard` names
//!   its ports). Every reference it sends (streamed or by RPC), and every control mode it
//!   sets, re-arms its watchdog on the axes it touched, and takes those axes off every other
//!   client's watchdog (through every part that serves them): the client that commanded an
//!   axis last answers for it, so a controller that has handed over, or gone, no longer
//!   trips the axes another now drives. When no reference has come for longer than the timeout, measured on
//!   the robot's clock (simulated time for a simulation, so a paused or single-stepped
//!   simulation never trips it and a client that has gone trips at the first step after its
//!   timeout, whoever steps), its axes still in torque, velocity or position-direct mode go
//!   to the safe mode: position hold, or damping (torque mode, `τ = −d q̇` every tick). The
//!   event is logged and published on the status port. A tripped axis stays safe until a
//!   client sets its control mode again, through any part that serves it (trips belong to
//!   the device's axes, not to the part they were commanded through).
//! - **Limits.** Streamed references are clamped to the device's torque range, velocity limit
//!   and position limits (counted); RPC references outside them fail with the reason.
//! - **Non-finite references** are refused whole, counted and reported: a stream cannot answer.
//! - **Lease (optional).** The first client to send a reference to a part holds it; another
//!   client's references and setters are refused with a clear error until the holder has
//!   sent nothing for `lease_timeout`. Parts that share axes (`all_joints` and `left_leg`)
//!   share their leases: a client holding one is refused on the other to everyone else.

use std::collections::BTreeMap;

use serde::Deserialize;

/// What the joints of a silent client go to.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum SafeMode {
    /// Position control, holding where the joint is.
    PositionHold,
    /// Torque control with `τ = −damping · q̇` (N m s/rad), applied every tick.
    Damping {
        /// The damping.
        damping: f64,
    },
}

/// Safety parameters of a server.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// Seconds of robot time without a reference before a client's joints go safe.
    pub watchdog_timeout: f64,
    /// What they go to.
    pub safe_mode: SafeMode,
    /// Whether one client at a time holds each part.
    pub lease: bool,
    /// Seconds without a reference after which a lease lapses.
    pub lease_timeout: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        SafetyConfig { watchdog_timeout: 0.05, safe_mode: SafeMode::PositionHold, lease: false, lease_timeout: 1.0 }
    }
}

impl SafetyConfig {
    /// Refuses non-positive or non-finite times and negative damping.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.watchdog_timeout.is_finite() && self.watchdog_timeout > 0.0) {
            return Err(format!("watchdog_timeout = {} must be positive", self.watchdog_timeout));
        }
        if !(self.lease_timeout.is_finite() && self.lease_timeout > 0.0) {
            return Err(format!("lease_timeout = {} must be positive", self.lease_timeout));
        }
        if let SafeMode::Damping { damping } = self.safe_mode {
            if !(damping.is_finite() && damping >= 0.0) {
                return Err(format!("damping = {damping} must be finite and non-negative"));
            }
        }
        Ok(())
    }
}

/// The client a sender port belongs to: its name without the last component.
pub fn client_of(sender: &str) -> &str {
    match sender.rfind('/') {
        Some(0) | None => sender,
        Some(i) => &sender[..i],
    }
}

/// Counters of one part's safety layer.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct SafetyCounters {
    /// Streamed commands applied.
    pub commands: u64,
    /// Streamed commands refused (non-finite, malformed, out-of-range joints, lease).
    pub refused: u64,
    /// Values clamped to a limit.
    pub clamped: u64,
    /// Watchdog trips.
    pub trips: u64,
}

/// One client's watchdog on one part.
#[derive(Clone, Debug, Default)]
pub(crate) struct Watch {
    /// Robot time of its last reference.
    pub(crate) last: f64,
    /// The part axes it has sent references to.
    pub(crate) axes: Vec<bool>,
}

/// The safety state of one part.
#[derive(Clone, Debug, Default)]
pub(crate) struct PartSafety {
    pub(crate) watches: BTreeMap<String, Watch>,
    /// The part's axis count.
    axes: usize,
    /// The lease holder and the time of its last reference.
    pub(crate) lease: Option<(String, f64)>,
    pub(crate) counters: SafetyCounters,
}

impl PartSafety {
    pub(crate) fn new(axes: usize) -> Self {
        PartSafety { axes, ..Default::default() }
    }

    /// Takes part axis `a` off every client's watch but `client`'s: the client that commands
    /// an axis last is the one whose silence puts it in the safe mode (a controller that has
    /// handed over, or gone, no longer trips the axes another one now drives).
    pub(crate) fn hand_over(&mut self, client: &str, a: usize) {
        for (c, w) in self.watches.iter_mut() {
            if c != client {
                if let Some(x) = w.axes.get_mut(a) {
                    *x = false;
                }
            }
        }
    }

    /// Notes that `client` sent references to `axes` at `now`.
    pub(crate) fn arm(&mut self, client: &str, axes: impl IntoIterator<Item = usize>, now: f64) {
        let n = self.axes;
        // Looked up before inserting: a known client costs no allocation.
        if !self.watches.contains_key(client) {
            self.watches.insert(client.to_string(), Watch { last: now, axes: vec![false; n] });
        }
        let w = self.watches.get_mut(client).expect("inserted above");
        w.last = now;
        for a in axes {
            if a < n {
                w.axes[a] = true;
            }
        }
        if let Some((holder, t)) = &mut self.lease {
            if holder == client {
                *t = now;
            }
        }
    }

    /// Another client than `client` holding this part's lease at `now`, if any.
    pub(crate) fn leased_by_other(&self, cfg: &SafetyConfig, client: &str, now: f64) -> Option<&str> {
        match &self.lease {
            Some((holder, t)) if holder != client && now - *t <= cfg.lease_timeout + 1e-9 => Some(holder),
            _ => None,
        }
    }

    /// Takes (or renews) the lease for `client`.
    pub(crate) fn take_lease(&mut self, client: &str, now: f64) {
        match &mut self.lease {
            Some((holder, t)) if holder == client => *t = now,
            _ => self.lease = Some((client.to_string(), now)),
        }
    }

    /// The clients whose watchdog has expired at `now`, removed, with their axes and the
    /// robot time of their last reference.
    pub(crate) fn expired(&mut self, cfg: &SafetyConfig, now: f64) -> Vec<(String, Vec<usize>, f64)> {
        let mut out = Vec::new();
        self.watches.retain(|c, w| {
            // A nanosecond of slack: robot times are sums of float steps.
            if now - w.last > cfg.watchdog_timeout + 1e-9 {
                out.push((c.clone(), w.axes.iter().enumerate().filter(|(_, &x)| x).map(|(a, _)| a).collect(), w.last));
                false
            } else {
                true
            }
        });
        out
    }
}
