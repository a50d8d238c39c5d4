//! # sim-device: a torque-controlled simulated iCub on rapier3d
//!
//! [`SimRobot`] loads a URDF (the official iCub by default) into rapier3d as one
//! reduced-coordinate multibody with a free-floating root, built from the same [`wbi::Model`]
//! the controllers use, and runs, every millisecond and in this order:
//!
//! 1. the joint firmware of thesis §3.2.2 ([`firmware`]): in torque mode
//!    `V = [k_ff τ_d + PI(τ_d − τ̂)]/k_τ + (k_c/k_τ) sign(θ̇) + (k_v/k_τ) θ̇` on the torque *estimated* from the
//!    F/T sensors, position and velocity PIDs otherwise, the motor model with its voltage and
//!    torque saturations, and the Coulomb and viscous friction the motor fights;
//! 2. one physics step, the joint torques applied exactly (as opposite body torques about each
//!    axis), contacts between the robot and the floor only;
//! 3. the sensors: six F/T sensors measuring the wrench through their fixed joints (a
//!    Newton-Euler balance of what lies beyond them, with the floor's contact wrenches; plus
//!    noise and offset), the head IMU, encoders;
//! 4. joint torques estimated from the F/T sensors ([`wbi::ft::joint_torques_from_ft`]), which
//!    the firmware closes its loop on at the next tick, as on the real robot.
//!
//! Nothing in the loop depends on the wall clock: same configuration and commands, same
//! bits. Whoever steps it keeps the time: a `devices::nws::Host` serving it (in lockstep or
//! at 1 kHz against the wall clock), or a controller's loop in the same process through the
//! Whole-Body Interface ([`whole_body`]).
//!
//! [`bolted::BoltedFoot`] is the other simulator: the robot with one foot bolted to the
//! ground, its constrained dynamics integrated exactly in minimum coordinates (thesis §8.1.1.1).
//!
//! [`SimRobot`] implements the `devices` traits (encoders, control modes, torque, position,
//! position-direct and velocity control, limits, PIDs, motor parameters, F/T sensors, IMU), so
//! code written against them drives it; [`register`] adds the `sim_icub` driver to a
//! [`devices::Registry`].
#![warn(missing_docs)]

pub mod bolted;
pub mod config;
pub mod device;
pub mod estimator;
pub mod firmware;
pub mod physics;
mod rng;
pub mod robot;
pub mod whole_body;

pub use config::{
    EstimatorConfig, EstimatorSource, FaultSpec, FtConfig, ImuConfig, JointConfig, ModelErrorConfig, Profile,
    SimConfig, StartMode,
};
pub use device::register;
pub use robot::{Foot, SimRobot};

/// Errors building or running the simulator.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// A bad configuration value.
    #[error("configuration: {0}")]
    Config(String),
    /// The model cannot be loaded or simulated.
    #[error("model: {0}")]
    Model(String),
    /// The simulation produced non-finite values.
    #[error("the simulation diverged at t = {0} s")]
    Diverged(f64),
}
