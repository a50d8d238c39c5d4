//! The name server: where ports register and find each other.
//!
//! [`NameClient`] talks to any YARP name server (real `yarpserver` or [`NameServer`]);
//! [`NameServerConfig`] finds it through YARP's `yarp.conf` rules, so real YARP tools and
//! yarp-lite share one namespace.

mod client;
mod conf;
mod server;

pub use client::{check_port_name, is_alive, parse_registrations, Contact, NameClient, NameError};
pub use conf::{ConfError, NameServerConfig};
pub use server::{NameServer, NameServerOptions};
