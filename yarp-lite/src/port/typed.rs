//! [`BufferedPort<T>`]: a port that sends and receives one serde type.

use std::marker::PhantomData;
use std::time::Duration;

use serde::de::DeserializeOwned;
use serde::Serialize;

use super::{Port, PortError, PortStats};
use crate::wire::Carrier;
use crate::Stamp;

/// A port carrying values of type `T` (see [`crate::serde`] for the wire mapping), with an
/// explicit input queue policy. Writes serialize straight into recycled frames and reads can
/// decode into an existing value: a fixed-size message costs no allocation in steady state.
pub struct BufferedPort<T> {
    port: Port,
    _t: PhantomData<fn() -> T>,
}

impl<T> std::fmt::Debug for BufferedPort<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BufferedPort").field("port", &self.port).finish()
    }
}

impl<T: Serialize + DeserializeOwned> BufferedPort<T> {
    /// Wraps an open port (opened through [`Port::builder`]'s `buffered`).
    pub(crate) fn from_port(port: Port) -> Self {
        BufferedPort { port, _t: PhantomData }
    }

    /// The underlying untyped port.
    pub fn port(&self) -> &Port {
        &self.port
    }

    /// Counters, drops included.
    pub fn stats(&self) -> PortStats {
        self.port.stats()
    }

    /// Sends a value to every output.
    pub fn write(&self, v: &T) -> Result<(), PortError> {
        self.port.write_typed(v, None)
    }

    /// Sends a value with a YARP [`Stamp`] envelope.
    pub fn write_stamped(&self, v: &T, stamp: Stamp) -> Result<(), PortError> {
        self.port.write_typed(v, Some(stamp.to_envelope().as_str()))
    }

    /// Waits for the next value.
    pub async fn read(&self) -> Result<T, PortError> {
        let m = self.port.read().await?;
        Ok(crate::serde::from_bytes(m.data())?)
    }

    /// Waits for the next value and its envelope stamp, read together.
    /// The stamp is [`Stamp::NONE`] when the sender attached none.
    pub async fn read_stamped(&self) -> Result<(T, Stamp), PortError> {
        let m = self.port.read().await?;
        Ok((crate::serde::from_bytes(m.data())?, m.stamp()))
    }

    /// Blocking read with an optional timeout (`Ok(None)` when it expires).
    pub fn read_blocking(&self, timeout: Option<Duration>) -> Result<Option<T>, PortError> {
        match self.port.read_blocking(timeout)? {
            Some(m) => Ok(Some(crate::serde::from_bytes(m.data())?)),
            None => Ok(None),
        }
    }

    /// Blocking read into `place`, reusing its allocations (`Vec`s keep their capacity).
    /// Returns the message's stamp ([`Stamp::NONE`] when it had none); `Ok(None)` on timeout
    /// leaves `place` untouched.
    pub fn read_into(&self, place: &mut T, timeout: Option<Duration>) -> Result<Option<Stamp>, PortError> {
        match self.port.read_blocking(timeout)? {
            Some(m) => {
                crate::serde::from_bytes_in_place(m.data(), place)?;
                Ok(Some(m.stamp()))
            }
            None => Ok(None),
        }
    }

    /// Connects this port's output to `target`.
    pub async fn connect_to(&self, target: &str, carrier: Carrier) -> Result<(), PortError> {
        self.port.connect_to(target, carrier).await
    }

    /// Closes the port (see [`Port::close`]).
    pub async fn close(&self) -> Result<(), PortError> {
        self.port.close().await
    }

    /// Blocking [`BufferedPort::close`].
    pub fn close_blocking(&self) -> Result<(), PortError> {
        self.port.close_blocking()
    }

    /// Blocking [`BufferedPort::connect_to`].
    pub fn connect_to_blocking(&self, target: &str, carrier: Carrier) -> Result<(), PortError> {
        self.port.connect_to_blocking(target, carrier)
    }
}
