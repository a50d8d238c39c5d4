//! What a host serves and reports: its configuration, its errors, its status.

use serde::Deserialize;
use yarp_lite::PortError;

use crate::error::DeviceError;
use crate::realtime::{RealtimeOptions, RealtimeSetup};

use crate::nws::part::PartSpec;
use crate::nws::safety::{SafetyConfig, SafetyCounters};

/// How the host's time advances.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ClockMode {
    /// A simulation advances only when a client steps it (`/clock/rpc`); deterministic.
    #[default]
    Lockstep,
    /// Ticks at the device's step against the wall clock (a simulation runs in real time;
    /// a hardware device is read and published each period).
    Realtime,
}

/// What a host serves.
#[derive(Clone, Debug, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct HostConfig {
    /// Port prefix: parts are served as `/<robot>/<part>/...` (`icubSim` for the simulator).
    pub robot: String,
    /// The parts.
    pub parts: Vec<PartSpec>,
    /// Lockstep or real time.
    #[serde(default)]
    pub clock: ClockMode,
    /// The clock ports' name (`/clock`, as gazebo-yarp-plugins); only for simulations.
    #[serde(default = "default_clock_port")]
    pub clock_port: String,
    /// The period of a hardware device's publication, and of a real-time simulation's ticks
    /// when it has none of its own (s).
    #[serde(default = "default_period")]
    pub period: f64,
    /// While paused, how often the last state is written again (s).
    #[serde(default = "default_republish")]
    pub republish: f64,
    /// The safety layer.
    #[serde(default)]
    pub safety: SafetyConfig,
    /// Sensor servers.
    #[serde(default)]
    pub sensors: Vec<SensorServerSpec>,
    /// With `clock = "realtime"`, the OS measures the clock thread takes for its ticks
    /// (memory lock, `SCHED_FIFO`, CPU pin, idle polling) and the spin before each deadline;
    /// `[device.serve.realtime]` in robot-interface's file. Refused measures are logged and
    /// reported in [`HostStatus::realtime`].
    #[serde(default)]
    pub realtime: RealtimeOptions,
}

/// Which YARP sensor server a [`SensorServerSpec`] imitates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorServerKind {
    /// `multipleanalogsensorsserver`: `<name>/measures:o` and `<name>/rpc:o`.
    MultipleAnalog,
    /// `analogServer`: `<name>` streams one F/T sensor's six values (legacy iCub ports).
    Analog,
    /// `inertial` (`ServerInertial`): `<name>` streams one IMU's 12 values.
    Inertial,
    /// `analogServer` over gazebo-yarp-plugins' `gazebo_basestate`: `<name>` (by convention
    /// `/<robot>/floating_base/state:o`) streams a simulation's true floating-base state, the
    /// 18 values of [`crate::interfaces::BaseState`].
    BaseState,
}

/// One sensor server: the device's F/T sensors and IMUs it publishes, by name.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct SensorServerSpec {
    /// Which server.
    pub kind: SensorServerKind,
    /// Its name (`/icubSim/left_foot`; for `analog` and `inertial`, the port's own name).
    pub name: String,
    /// F/T sensors, by the device's names.
    #[serde(default)]
    pub ft: Vec<String>,
    /// IMUs, by the device's names.
    #[serde(default)]
    pub imu: Vec<String>,
    /// `base_state`: the link it publishes, which must be the simulation's floating base
    /// (gazebo's `baseLink`; e.g. `root_link`).
    #[serde(default)]
    pub base_link: Option<String>,
}

pub(super) fn default_clock_port() -> String {
    "/clock".into()
}

pub(super) fn default_period() -> f64 {
    0.001
}

pub(super) fn default_republish() -> f64 {
    // Half the real multipleanalogsensorsclient's 10 ms timeout.
    0.005
}

/// Why a host did not start.
#[derive(Debug, thiserror::Error)]
pub enum HostError {
    /// A bad configuration.
    #[error("configuration: {0}")]
    Config(String),
    /// The device refused something.
    #[error(transparent)]
    Device(#[from] DeviceError),
    /// A port could not open.
    #[error("port {name}: {source}")]
    Port {
        /// Which port.
        name: String,
        /// Why.
        source: PortError,
    },
}

/// What the host is doing, for status and tests.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct HostStatus {
    /// Ticks done.
    pub ticks: u64,
    /// The device time (s) after the last tick.
    pub time: f64,
    /// True while a simulation runs freely (real time) rather than waiting for steps.
    pub running: bool,
    /// Per part: name and safety counters.
    pub parts: Vec<(String, SafetyCounters)>,
    /// Ticks that ended after their deadline (real time only).
    pub late_ticks: u64,
    /// Of those, the ticks that used less than a period of the clock thread's CPU time: the
    /// thread was kept off the CPU (a stall of the machine, or a wait), not slowed by its work.
    pub late_stalls: u64,
    /// Real time: per tick, the clock thread's CPU time outside the device's step (draining
    /// the commands, the safety layer, reading and encoding the state, writing it to every
    /// port): the network layer's own work in the tick's budget. Mean (µs).
    pub overhead_mean_us: f64,
    /// Its maximum (µs).
    pub overhead_max_us: f64,
    /// Streamed commands by lateness: `[k]` counts those applied k ticks after the tick they
    /// were computed from could first have taken them (0: on time), the last bin k ≥ 7. Only
    /// commands stamped with the state they were computed from (our clients stamp them; real
    /// YARP clients do not) are counted.
    pub command_lateness: [u64; 8],
    /// The real-time measures in force on the clock thread, and those the OS refused.
    pub realtime: RealtimeSetup,
}
