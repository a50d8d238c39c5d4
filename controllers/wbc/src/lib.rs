//! # wbc: whole-body controllers on a robot, local or over the network
//!
//! The application on top of the workspace: it puts the robot (the simulated iCub in this
//! process, one served by `robot-interface`, or one of our own served in a child process)
//! together with the controllers, and reports what they do.
//!
//! - [`robots`]: which robot, and how to reach it.
//! - [`gravity`]: gravity compensation holding the robot up, the one path every command that
//!   runs it takes.
//! - [`sim`]: `wbc sim`, the simulator in this process with its ground truth.
//! - [`demo`]: `wbc demo`, balancing over TCP and in-process.
//! - [`experiments`]: the thesis's scenarios, the four-bar, ch. 4's and ch. 5's experiments.
//! - [`report`]: the claims beside our numbers, the balancing runs' logs, metrics, CSV and plots.
//! - [`bench`]: the closed loop's benchmarks against same-run baselines.
//! - [`cli`]: the command line.
//!
//! The `wbc` binary parses its command line and calls these.
#![warn(missing_docs)]

pub mod bench;
pub mod cli;
pub mod demo;
pub mod experiments;
pub mod gravity;
pub mod report;
pub mod robots;
pub mod sim;
pub mod view;
