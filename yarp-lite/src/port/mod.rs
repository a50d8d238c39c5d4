//! Ports: named endpoints that stream Bottles to each other over TCP, YARP style.
//!
//! A [`Port`] listens for input connections (from any number of writers) and owns output
//! connections (to any number of readers). Writes never block the caller beyond the bound set
//! by its [`OutputPolicy`]; reads take from a queue with an explicit [`InputPolicy`]; every drop
//! is counted in [`PortStats`]. Dropping the port unregisters its name and closes its
//! connections.

mod admin;
mod admin_client;
mod builder;
mod core;
mod error;
mod handle;
mod handler;
mod message;
mod network;
mod options;
pub mod rpc;
pub mod typed;

pub use admin_client::{admin_request, connect, disconnect};
pub use builder::PortBuilder;
pub use core::{PortStats, RequestHandler};
pub use error::PortError;
pub use handle::Port;
pub use message::Message;
pub use network::Network;
pub use options::{InputPolicy, OutputPolicy, PortOptions};
