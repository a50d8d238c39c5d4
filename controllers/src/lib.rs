//! # controllers: whole-body controllers against the WBI traits
//!
//! Every controller implements [`Controller`] (configure → start → step(t) → stop) and sees
//! the robot only through [`wbi::WholeBodyRobot`]: the same controller runs on the simulator
//! in-process, on a simulator or a robot over the network, or on anything else that
//! implements the traits. [`runner::run`] is the loop: lockstep (the robot's time advances
//! when the loop has sent its references) or fixed-rate real time (deadline misses counted).
//!
//! - [`gravity_comp::GravityCompensation`]: PD + gravity and contact-force compensation,
//!   thesis (6.11).
//! - [`contact`]: the feet's contact patches and the inequalities on their wrenches
//!   (thesis §2.4), for the balancing controllers.
//! - [`wrench_qp::WrenchQp`]: the contact wrenches of a desired momentum rate, from a
//!   persistent clarabel QP updated in place each tick (thesis §6.1.2).
//! - [`balancing::MomentumBalancing`]: momentum-based balancing on the feet (thesis ch. 6:
//!   (6.5), the wrench QP, the torques of (6.17) with the postural task).
//!
//! - [`adaptive`]: collocated adaptive control (thesis ch. 4: Lemma 4.1, Theorem 4.1,
//!   Proposition 4.1, the law (4.7)) for any system behind a regressor.
//! - [`optimal`]: prioritized optimal control (thesis ch. 5: POC by constraint elimination,
//!   HDDP) over any discrete dynamics, with a fixed-base `wbi` model as one.
#![warn(missing_docs)]

pub mod adaptive;
pub mod balancing;
pub mod contact;
pub mod gravity_comp;
pub mod linalg;
pub mod optimal;
pub mod runner;
pub mod wrench_qp;

pub use runner::{run, run_with, ControlError, Controller, RunStats, Timing, SPIN};
