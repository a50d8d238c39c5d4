//! # devices: device interfaces and drivers
//!
//! The local interfaces of robot devices ([`interfaces`]), modelled on YARP's device
//! interfaces but with typed errors ([`DeviceError`]) and checked slice lengths; a
//! [`Registry`] that creates devices by driver name from a serde configuration; and
//! `fake_motion_control`, an ideal n-axis device ([`fake::FakeMotionControl`]).
//!
//! The network servers and remote clients (YARP's `controlBoard_nws_yarp` /
//! `remote_controlboard` layout) come with milestone M4.
#![warn(missing_docs)]

pub mod device;
pub mod error;
pub mod fake;
pub mod interfaces;
pub mod nwc;
pub mod nws;
pub mod proto;
pub mod realtime;
pub mod registry;
pub mod whole_body;

pub use device::{Device, DeviceConfig};
pub use error::{DeviceError, Result};
pub use interfaces::{ControlMode, ControlModeVocab, Stamp};
pub use registry::Registry;
/// How a client finds a robot: the name server (`Network::default_network()` reads
/// `yarp.conf`, as YARP's tools do).
pub use yarp_lite::Network;
