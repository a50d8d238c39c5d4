//! The error type of every device call (YARP's `ReturnValue`, typed).

/// Why a device call failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DeviceError {
    /// The device does not provide this.
    #[error("not implemented by this device: {0}")]
    NotImplemented(&'static str),
    /// The device is not ready (starting, calibrating, no data yet).
    #[error("device not ready: {0}")]
    NotReady(String),
    /// An axis or sensor index out of range.
    #[error("{what} index {index} out of range (the device has {count})")]
    OutOfRange {
        /// Axis, sensor, ...
        what: &'static str,
        /// The index given.
        index: usize,
        /// How many there are.
        count: usize,
    },
    /// An unknown axis name.
    #[error("unknown axis {0:?}")]
    UnknownAxis(String),
    /// A buffer of the wrong length.
    #[error("{what} has {got} entries, expected {expected}")]
    Size {
        /// Which argument.
        what: &'static str,
        /// Its length.
        got: usize,
        /// Expected length.
        expected: usize,
    },
    /// A NaN or infinite reference: refused, never integrated.
    #[error("{what} for axis {axis} is not finite")]
    NotFinite {
        /// Which reference.
        what: &'static str,
        /// The axis.
        axis: usize,
    },
    /// A reference outside its allowed range.
    #[error("{what} = {value} for axis {axis} is outside [{min}, {max}]")]
    OutOfBounds {
        /// Which reference.
        what: &'static str,
        /// The axis.
        axis: usize,
        /// The value.
        value: f64,
        /// Lower bound.
        min: f64,
        /// Upper bound.
        max: f64,
    },
    /// A reference the current control mode does not take.
    #[error("axis {axis} is in {mode} mode; {what} needs {needed} mode")]
    WrongMode {
        /// The axis.
        axis: usize,
        /// Its mode.
        mode: &'static str,
        /// The call.
        what: &'static str,
        /// The mode it needs.
        needed: &'static str,
    },
    /// A bad parameter value.
    #[error("invalid {what}: {reason}")]
    InvalidValue {
        /// Which parameter.
        what: &'static str,
        /// Why.
        reason: String,
    },
    /// A bad device configuration.
    #[error("configuration: {0}")]
    Config(String),
    /// No driver with that name is registered.
    #[error("no device driver named {0:?} (known: {1})")]
    UnknownDriver(String, String),
    /// The device could not be reached.
    #[error("communication: {0}")]
    Communication(String),
    /// The newest data from a remote device is older than allowed (it stopped streaming).
    #[error("{what} is stale: the last message arrived {age_ms:.1} ms ago (limit {limit_ms:.1} ms)")]
    Stale {
        /// What is stale.
        what: String,
        /// Its age.
        age_ms: f64,
        /// The limit.
        limit_ms: f64,
    },
    /// An axis is in a state our traits cannot name (a fault, calibration, current or PWM
    /// control): see [`crate::interfaces::BoardMode`].
    #[error("axis {axis} reports mode [{mode}], not one this interface controls")]
    ForeignMode {
        /// The axis.
        axis: usize,
        /// The vocab it reports.
        mode: String,
    },
    /// A server refused the request and said why.
    #[error("refused: {0}")]
    Refused(String),
}

/// Result of a device call.
pub type Result<T> = std::result::Result<T, DeviceError>;
