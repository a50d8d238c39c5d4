//! Why the served simulated robot refuses what YARP's control-board protocol offers and it
//! does not have: the reasons its RPC and its command stream give, word for word
//! (`docs/controlboard-vocabs.md` lists every request with its reason).

/// Why the simulated motors have no current to set or read.
pub const NO_CURRENT: &str = "the simulated motors have no current loop: their torque is commanded directly, through \
                              the firmware's torque loop (thesis §3.2.2); there is no current to set or read";
/// Why they have no PWM.
pub const NO_PWM: &str =
    "the simulated motors are torque sources with no PWM stage: there is no duty cycle to set or read";
/// Why they have no amplifier figures.
pub const NO_AMPLIFIER: &str = "the simulated motors have no amplifier: no currents, current or PWM limits, status or \
                                supply voltage";
/// Why nothing is calibrated.
pub const NO_CALIBRATION: &str =
    "the simulated joints need no calibration: their encoders are absolute and they start calibrated";
/// Why encoders cannot be set.
pub const FIXED_ENCODERS: &str =
    "the simulated encoders are absolute and fixed to their joints: they cannot be set, reset or rescaled";
/// Why there is no temperature.
pub const NO_TEMPERATURE: &str = "the simulated motors have no temperature sensing";
/// Why there is no reference acceleration.
pub const NO_REF_ACCELERATION: &str =
    "this firmware's position moves take a reference speed ([vel]), not a reference acceleration";
