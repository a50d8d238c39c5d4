//! What `wbc`'s runs report, apart from the experiments that produce it: the thesis's
//! claims beside our numbers ([`claim`]), and a balancing run's record ([`log`]), metrics
//! ([`metrics`]), files ([`files`]) and figures ([`plot`]).

pub mod claim;
pub mod files;
pub mod log;
pub mod metrics;
pub mod plot;

pub use claim::{CheckedAgainst, Claim, Info, Report, COMMIT};
pub use files::{write_csv, write_outputs, BASE_POSE_COLUMNS};
pub use log::{FootSample, Log, Sample};
pub use metrics::{metrics, Metrics};
