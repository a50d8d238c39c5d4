//! Network wrapper servers: a device's parts served as YARP 3.5 control boards
//! (`controlBoard_nws_yarp`'s ports, vocabs and units), the simulation's clock, and the
//! safety layer that protects the robot whatever the client.

pub mod host;
mod limits;
pub mod part;
pub mod rpc;
pub mod safety;

pub use host::{
    ClockMode, Host, HostConfig, HostError, HostStatus, SensorServerKind, SensorServerSpec, MAX_STEP_SECONDS,
};
pub use part::{Part, PartSpec};
pub use safety::{SafeMode, SafetyConfig, SafetyCounters};
