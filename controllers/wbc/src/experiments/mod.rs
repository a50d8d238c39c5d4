//! The thesis's experiments, each reporting the thesis's claims beside our numbers
//! (`crate::report`):
//! - [`scenarios`]: the balancing scenarios of ch. 6-9 on the simulated iCub, in this
//!   process or against a served robot, run through [`balance`];
//! - [`bolted`]: §8.1.1.1's bolted-foot set-up and the zero dynamics linearized;
//! - [`pushes`]: the largest pushes survived, against baselines;
//! - [`runs`]: one balancing run on a fresh robot, what the scenarios share;
//! - [`four_bar`]: §7.3's analytic four-bar linkage;
//! - [`adaptive`]: ch. 4's simulations (§4.3);
//! - [`poc`]: ch. 5's prioritized optimal control on the iCub's upper body (§5.5).

pub mod adaptive;
pub mod balance;
pub mod bolted;
pub mod four_bar;
pub mod poc;
pub mod pushes;
pub mod runs;
pub mod scenarios;
