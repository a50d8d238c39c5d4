//! # yarp-lite: a YARP 3.x wire-compatible middleware
//!
//! yarp-lite speaks YARP's own protocols byte for byte, so its ports, name server and tools
//! sit in a real YARP network: `yarp read` can read our writers, `yarp connect` can connect
//! our ports, our RPC clients can call real YARP device servers, and real YARP ports can
//! register on `yarp-lite server`.
//!
//! ## A tour
//!
//! - **Bottles** ([`Bottle`], [`Value`]): YARP's self-describing lists, with the binary and
//!   text encodings of YARP 3.5 ([`bottle`]).
//! - **Typed messages** ([`serde`](mod@crate::serde)): any `Serialize`/`Deserialize` type travels as a
//!   Bottle, written and read without building a Bottle tree (`Vec<f64>` is a `yarp::sig::Vector`).
//! - **Connections** ([`wire`]): carriers `tcp` (acked), `fast_tcp`, `udp`, `text`, `text_ack`; the
//!   handshake, message index, port commands, envelopes, replies and acks, as sans-I/O codecs.
//!   Plus `shm` ([`Carrier::Shm`]), our own carrier between ports on one host: messages go
//!   through a shared-memory ring, at about twice loopback TCP's rate for large ones (real
//!   YARP ports refuse it).
//! - **Name server** ([`name`]): [`name::NameClient`] for any YARP name server located through
//!   `yarp.conf`, and [`name::NameServer`], what `yarp-lite server` runs.
//! - **Ports** ([`port`]): [`Port`] (many writers in, many readers out), [`BufferedPort<T>`]
//!   with an explicit queue policy whose drops are counted, [`RpcClient`]/[`RpcServer`], and the
//!   port admin protocol so `yarp connect/disconnect/ping` work on our ports.
//!
//! ## Async and blocking
//!
//! Sockets live on the library's own runtime ([`runtime`]). Async code awaits methods such as
//! [`Port::read`]; a control thread calls their `_blocking` twins or the always-non-blocking
//! [`Port::write`], and never owns a runtime.
//!
//! ```no_run
//! use yarp_lite::{Bottle, Carrier, InputPolicy, Network, Port};
//! let net = Network::default_network()?;               // yarp.conf, like every YARP tool
//! let out = Port::builder("/demo/out").network(&net).open_blocking()?;
//! let inp = Port::builder("/demo/in").network(&net).input(InputPolicy::Fifo(10)).open_blocking()?;
//! out.connect_to_blocking("/demo/in", Carrier::Tcp)?;
//! out.write(&Bottle::from_text("hello 1 2.5")?)?;
//! let msg = inp.read_blocking(None)?.unwrap();
//! assert_eq!(msg.bottle()?.to_text(), "hello 1 2.5");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![warn(missing_docs)]

pub mod bottle;
pub mod name;
mod os;
pub mod port;
pub mod runtime;
pub mod serde;
pub mod stamp;
mod sync;
mod transport;
pub mod wire;

pub use bottle::{vocab, BoolEncoding, Bottle, DecodeError, Limits, Value, Vocab};
pub use port::rpc::{RpcClient, RpcServer};
pub use port::typed::BufferedPort;
pub use port::{InputPolicy, Message, Network, OutputPolicy, Port, PortBuilder, PortError, PortOptions, PortStats};
pub use stamp::Stamp;
pub use wire::Carrier;
