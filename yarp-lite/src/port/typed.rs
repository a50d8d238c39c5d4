//! [`BufferedPort<T>`]: a port that sends and receives one serde type.

use std::marker::PhantomData;
use std::time::Duration;

use serde::de::DeserializeOwned;
use serde::Serialize;

use super::{InputPolicy, Network, Port, PortError, PortOptions, PortStats};
use crate::wire::Carrier;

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
    /// Opens a typed port with the given input policy.
    pub async fn open(net: &Network, name: &str, input: InputPolicy) -> Result<Self, PortError> {
        let opts = PortOptions { input, ..Default::default() };
        Ok(BufferedPort { port: Port::open_with(net, name, opts).await?, _t: PhantomData })
    }

    /// Opens a typed port with full options.
    pub async fn open_with(net: &Network, name: &str, opts: PortOptions) -> Result<Self, PortError> {
        Ok(BufferedPort { port: Port::open_with(net, name, opts).await?, _t: PhantomData })
    }

    /// Blocking [`BufferedPort::open`].
    pub fn open_blocking(net: &Network, name: &str, input: InputPolicy) -> Result<Self, PortError> {
        crate::runtime::block_on(Self::open(net, name, input))?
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
        Ok(self.port.write_typed(v, None)?)
    }

    /// Sends a value with a YARP `Stamp` envelope (count, time in seconds).
    pub fn write_stamped(&self, v: &T, count: i32, time: f64) -> Result<(), PortError> {
        Ok(self.port.write_typed(v, Some(super::StampText::new(count, time).as_str()))?)
    }

    /// Waits for the next value.
    pub async fn read(&self) -> Result<T, PortError> {
        let m = self.port.read().await?;
        Ok(crate::serde::from_bytes(m.data())?)
    }

    /// Waits for the next value and its envelope stamp, read together.
    pub async fn read_stamped(&self) -> Result<(T, Option<(i32, f64)>), PortError> {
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
    /// Returns the stamp if there was one; `Ok(None)` on timeout leaves `place` untouched.
    pub fn read_into(&self, place: &mut T, timeout: Option<Duration>) -> Result<Option<Option<(i32, f64)>>, PortError> {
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

    /// Blocking [`BufferedPort::connect_to`].
    pub fn connect_to_blocking(&self, target: &str, carrier: Carrier) -> Result<(), PortError> {
        self.port.connect_to_blocking(target, carrier)
    }
}
