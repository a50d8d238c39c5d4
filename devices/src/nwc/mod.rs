//! Network wrapper clients: our device traits implemented over YARP's device protocols, for
//! our servers and real YARP's alike.

pub mod controlboard;
pub mod sensors;

pub use controlboard::{RemoteControlBoard, RemoteCounters, RemoteParams};
pub use sensors::{RemoteSensorParams, RemoteSensors};
