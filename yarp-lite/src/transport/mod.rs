//! The transport layer, under both ports and the name server: how bytes become messages and
//! back, for every carrier.
//!
//! - [`delivery`]: what receiving carriers hand their messages to (the [`Handler`] a port
//!   or the name server implements, [`deliver`], payloads, the state of an input).
//! - [`accept`]: a slot under the endpoint's cap for each accepted socket, then the carrier
//!   its first 8 bytes name.
//! - One module per carrier, each holding its receiving and its sending half behind
//!   [`Transport`]: [`tcp`] (`tcp`, `fast_tcp`), [`text`] (`text`, `text_ack`), [`udp`],
//!   [`shm`], and [`name_ser`] (receive only). A new carrier is one new module and one line
//!   in [`accept::serve`] and [`dial`].
//! - [`output`]: the sending side common to every carrier (queues, direct writes, the
//!   connection task that reconnects).
//!
//! Nothing here knows ports or the name server: they reach it through [`Handler`] and
//! [`output::OutputOwner`].

pub(crate) mod accept;
pub(crate) mod buf;
pub(crate) mod connection;
pub(crate) mod delivery;
pub(crate) mod dial;
pub(crate) mod link;
pub(crate) mod name_ser;
pub(crate) mod output;
pub(crate) mod ring;
pub(crate) mod shm;
pub(crate) mod tcp;
pub(crate) mod text;
pub(crate) mod threaded;
pub(crate) mod udp;

pub(crate) use accept::{dispatch, Slots};
pub(crate) use link::DialError;
