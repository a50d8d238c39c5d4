//! The server's safety layer, which protects the robot whatever the client, and behaves as
//! iCub's firmware does towards one-off commands:
//!
//! - **References stay until replaced.** A torque, position-direct or position reference sent
//!   once (by `yarp rpc`, a GUI, or a single `command:i` message: YARP 3.5's
//!   `remote_controlboard` sends a GUI's single torque that way, so the port alone cannot tell
//!   a one-off from a stream) is kept, in its mode, until another replaces it.
//! - **Velocity references expire.** A velocity reference not renewed within
//!   `velocity_timeout` (0.1 s, as YARP's `fakeMotionControl`) is replaced by zero velocity;
//!   the joint stays in velocity mode.
//! - **Watchdog, for streaming clients only.** A client is the sender's port name without its
//!   last component (`/ctrl/command:o` and `/ctrl/rpc:o` are both `/ctrl`, as
//!   `remote_controlboard` names its ports). It *streams* to a part once it has sent
//!   `streaming.count` references in a row each within `1 / streaming.min_rate_hz` of robot
//!   time of the one before (defaults 10 at 20 Hz or faster; references at the same robot
//!   instant neither count nor break the run), or at once when it uses the lockstep exchange
//!   (`stepWithCommands`) or asks for it (`[set] [wdog] 1` on the part's RPC). Mode changes
//!   and single references never make a client streaming. When a streaming client has sent
//!   no reference for longer than the watchdog's timeout, measured on the robot's clock
//!   (simulated time for a simulation, so a paused or single-stepped simulation never trips
//!   it and a client that has gone trips at the first step after its timeout, whoever steps),
//!   its axes still in torque, velocity or position-direct mode go to the safe mode: position
//!   hold, or damping (torque mode, `τ = −d q̇` every tick). The event is logged and published
//!   on the status port. A tripped axis stays safe until a client sets its control mode
//!   again, through any part that serves it (trips belong to the device's axes, not to the
//!   part they were commanded through). Every reference takes the axes it names off every
//!   other client's watchdog (through every part that serves them): the client that
//!   commanded an axis last answers for it. The timeout is set per part with
//!   `part_watchdog_timeouts` (`inf` turns a part's watchdog off).
//! - **Limits.** Position, velocity and torque references outside the device's limits are
//!   saturated to them, as the firmware does, on every path (RPC, stream, exchange); each
//!   saturation is counted and reported on the status port.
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

/// When a client counts as streaming to a part (and so falls under the watchdog).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct StreamingRule {
    /// References in a row that make a client streaming.
    pub count: u32,
    /// The slowest rate (Hz, robot time) at which they still count as a row.
    pub min_rate_hz: f64,
}

impl Default for StreamingRule {
    fn default() -> Self {
        StreamingRule { count: 10, min_rate_hz: 20.0 }
    }
}

/// Safety parameters of a server.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// Seconds of robot time without a reference before a streaming client's joints go safe.
    pub watchdog_timeout: f64,
    /// Per part (by name), a timeout in place of `watchdog_timeout`; `inf` turns the part's
    /// watchdog off.
    pub part_watchdog_timeouts: BTreeMap<String, f64>,
    /// What they go to.
    pub safe_mode: SafeMode,
    /// When a client streams.
    pub streaming: StreamingRule,
    /// Seconds of robot time after which a velocity reference not renewed becomes zero
    /// velocity (the mode stays).
    pub velocity_timeout: f64,
    /// Whether one client at a time holds each part.
    pub lease: bool,
    /// Seconds without a reference after which a lease lapses.
    pub lease_timeout: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        SafetyConfig {
            watchdog_timeout: 0.05,
            part_watchdog_timeouts: BTreeMap::new(),
            safe_mode: SafeMode::PositionHold,
            streaming: StreamingRule::default(),
            velocity_timeout: 0.1,
            lease: false,
            lease_timeout: 1.0,
        }
    }
}

impl SafetyConfig {
    /// The watchdog timeout of part `part`.
    pub fn timeout_of(&self, part: &str) -> f64 {
        self.part_watchdog_timeouts.get(part).copied().unwrap_or(self.watchdog_timeout)
    }

    /// Refuses non-positive or non-finite times and negative damping.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.watchdog_timeout.is_finite() && self.watchdog_timeout > 0.0) {
            return Err(format!("watchdog_timeout = {} must be positive", self.watchdog_timeout));
        }
        for (part, t) in &self.part_watchdog_timeouts {
            if t.is_nan() || *t <= 0.0 {
                return Err(format!("part_watchdog_timeouts.{part} = {t} must be positive (inf: no watchdog)"));
            }
        }
        if !(self.velocity_timeout.is_finite() && self.velocity_timeout > 0.0) {
            return Err(format!("velocity_timeout = {} must be positive", self.velocity_timeout));
        }
        let r = self.streaming;
        if r.count == 0 || !(r.min_rate_hz.is_finite() && r.min_rate_hz > 0.0) {
            return Err(format!(
                "streaming = {{ count = {}, min_rate_hz = {} }}: the count must be at least 1 and the rate positive",
                r.count, r.min_rate_hz
            ));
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

/// Whether a command named as coming from `sender` may act over the connection of the port
/// `connection` (a `stepWithCommands` request's): the two belong to one client when the
/// sender's port is named under the connection's prefix, the connection's name without its
/// last component (`/wbc/clock:o` carries the commands of `/wbc/all_joints/command:o`, not
/// those of `/other/...`). So no client re-arms another's watchdog or takes its lease by
/// naming it.
pub fn same_client(connection: &str, sender: &str) -> bool {
    let root = client_of(connection);
    root != connection && sender.len() > root.len() && sender.starts_with(root) && sender.as_bytes()[root.len()] == b'/'
}

/// Counters of one part's safety layer.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct SafetyCounters {
    /// Streamed commands applied.
    pub commands: u64,
    /// Streamed commands refused (non-finite, malformed, out-of-range joints, lease).
    pub refused: u64,
    /// Values saturated to a limit (streamed, exchanged or by RPC).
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
    /// References in the current row (see [`StreamingRule`]).
    pub(crate) row: u32,
    /// Whether it streams: only then does its silence trip its axes.
    pub(crate) streaming: bool,
    /// Its streamed values saturated so far.
    pub(crate) saturated: u64,
}

/// How a reference arrived, for deciding whether its client streams.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Via {
    /// `command:i` or RPC: streaming once the rate rule says so.
    Reference,
    /// The lockstep exchange: streaming at once.
    Exchange,
}

/// The safety state of one part.
#[derive(Clone, Debug, Default)]
pub(crate) struct PartSafety {
    pub(crate) watches: BTreeMap<String, Watch>,
    /// The clients that asked for the watchdog (`[set] [wdog] 1`).
    pub(crate) requested: Vec<String>,
    /// The part's axis count.
    axes: usize,
    /// The part's watchdog timeout (infinite: none).
    pub(crate) timeout: f64,
    /// The lease holder and the time of its last reference.
    pub(crate) lease: Option<(String, f64)>,
    pub(crate) counters: SafetyCounters,
}

impl PartSafety {
    pub(crate) fn new(axes: usize, timeout: f64) -> Self {
        PartSafety { axes, timeout, ..Default::default() }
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

    /// Notes that `client` sent references to `axes` at `now`, `via` a stream, an RPC or the
    /// exchange, and decides whether it now streams.
    pub(crate) fn arm(
        &mut self,
        cfg: &SafetyConfig,
        client: &str,
        axes: impl IntoIterator<Item = usize>,
        now: f64,
        via: Via,
    ) {
        let n = self.axes;
        // Looked up before inserting: a known client costs no allocation.
        if !self.watches.contains_key(client) {
            self.watches.insert(
                client.to_string(),
                Watch { last: now, axes: vec![false; n], row: 0, streaming: false, saturated: 0 },
            );
        }
        let asked = self.requested.iter().any(|c| c == client);
        let w = self.watches.get_mut(client).expect("inserted above");
        let dt = now - w.last;
        // Robot times are sums of float steps: a nanosecond of slack either way.
        if w.row == 0 || dt > 1.0 / cfg.streaming.min_rate_hz + 1e-9 {
            w.row = 1;
        } else if dt > 1e-9 {
            w.row = w.row.saturating_add(1);
        }
        w.streaming |= via == Via::Exchange || asked || w.row >= cfg.streaming.count;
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

    /// `client` asks for (or declines) the watchdog on this part: with it, its next reference
    /// makes it streaming; without, the rate rule decides again.
    pub(crate) fn request(&mut self, client: &str, on: bool) {
        self.requested.retain(|c| c != client);
        if on {
            self.requested.push(client.to_string());
            if let Some(w) = self.watches.get_mut(client) {
                w.streaming = true;
            }
        } else if let Some(w) = self.watches.get_mut(client) {
            w.streaming = false;
            w.row = 0;
        }
    }

    /// Adds `n` streamed saturations to `client`'s count (after [`Self::arm`]); the count,
    /// when it is one to report: the first, then every 1000th, so a stream cannot flood.
    pub(crate) fn note_saturated(&mut self, client: &str, n: u64) -> Option<u64> {
        let w = self.watches.get_mut(client)?;
        let before = w.saturated;
        w.saturated += n;
        (n > 0 && (before == 0 || before / 1000 != w.saturated / 1000)).then_some(w.saturated)
    }

    /// Whether `client` streams to this part.
    pub(crate) fn is_streaming(&self, client: &str) -> bool {
        self.watches.get(client).is_some_and(|w| w.streaming)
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

    /// The streaming clients whose watchdog has expired at `now`, removed, with their axes
    /// and the robot time of their last reference. Clients that do not stream and have been
    /// silent as long are forgotten without a trip (their row is broken anyway).
    pub(crate) fn expired(&mut self, cfg: &SafetyConfig, now: f64) -> Vec<(String, Vec<usize>, f64)> {
        let mut out = Vec::new();
        let forget = 1.0 / cfg.streaming.min_rate_hz;
        let timeout = self.timeout;
        self.watches.retain(|c, w| {
            // A nanosecond of slack: robot times are sums of float steps.
            let silent = now - w.last;
            if w.streaming && silent > timeout + 1e-9 {
                out.push((c.clone(), w.axes.iter().enumerate().filter(|(_, &x)| x).map(|(a, _)| a).collect(), w.last));
                false
            } else {
                w.streaming || silent <= forget + 1e-9
            }
        });
        out
    }
}
