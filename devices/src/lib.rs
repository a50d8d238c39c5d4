//! # devices: device interfaces and drivers
//!
//! The local interfaces of robot devices ([`interfaces`]), modelled on YARP's device
//! interfaces but with typed errors ([`DeviceError`]) and checked slice lengths; the
//! [`Device`] trait and a [`Registry`] that creates devices by driver name from a serde
//! configuration; `fake_motion_control`, an ideal n-axis device ([`fake::FakeMotionControl`]);
//! the network servers ([`nws`]: YARP's `controlBoard_nws_yarp`, `multipleanalogsensorsserver`
//! and gazebo-yarp-plugins' clock, with the safety layer) and clients ([`nwc`]:
//! `remote_controlboard`, `multipleanalogsensorsclient`, the clock, external wrenches, safety
//! events), their wire messages ([`proto`]), the real-time set-up of a clock thread
//! ([`realtime`]), and the Whole-Body Interface over any set of devices ([`whole_body`]).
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
pub mod telemetry;
pub mod whole_body;

pub use device::{Device, DeviceConfig};
pub use error::{DeviceError, Result};
pub use interfaces::{ControlMode, ControlModeVocab, Stamp};
pub use registry::Registry;
/// How a client finds a robot: the name server (`Network::default_network()` reads
/// `yarp.conf`, as YARP's tools do).
pub use yarp_lite::Network;
