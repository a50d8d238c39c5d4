//! Devices created by driver name from a serde configuration.
//!
//! Device crates register their drivers' factories with a [`Registry`]; `sim-device`
//! registers the simulated iCub, and a server binary links the crates whose devices it
//! offers (Cargo forbids the cycle a `devices → sim-device` dependency would make). The
//! registry knows its own drivers only by their factories, which the caller registers:
//! [`Registry::with_builtin`] adds this crate's.

use std::collections::BTreeMap;

use crate::device::{Device, DeviceConfig, Factory};
use crate::error::{DeviceError, Result};

/// Known drivers.
#[derive(Clone)]
pub struct Registry {
    drivers: BTreeMap<String, Factory>,
}

impl Default for Registry {
    fn default() -> Self {
        Registry::new()
    }
}

impl Registry {
    /// A registry with this crate's drivers (`fake_motion_control`).
    pub fn new() -> Registry {
        let mut r = Registry { drivers: BTreeMap::new() };
        r.register("fake_motion_control", crate::fake::FakeMotionControl::factory);
        r.register("remote_controlboard", crate::nwc::RemoteControlBoard::factory);
        r.register("multipleanalogsensorsclient", crate::nwc::RemoteSensors::factory);
        r
    }

    /// Adds (or replaces) a driver.
    pub fn register(&mut self, driver: &str, factory: Factory) {
        self.drivers.insert(driver.to_string(), factory);
    }

    /// Driver names.
    pub fn drivers(&self) -> Vec<&str> {
        self.drivers.keys().map(String::as_str).collect()
    }

    /// Creates a device.
    pub fn create(&self, config: &DeviceConfig) -> Result<Box<dyn Device>> {
        let f = self
            .drivers
            .get(&config.driver)
            .ok_or_else(|| DeviceError::UnknownDriver(config.driver.clone(), self.drivers().join(", ")))?;
        f(config)
    }

    /// Parses a JSON device list (`[{"name": .., "driver": .., "params": {..}}, ..]`) and creates
    /// every device, stopping at the first error (named after the device).
    pub fn create_all(&self, json: &str) -> Result<Vec<(String, Box<dyn Device>)>> {
        let configs: Vec<DeviceConfig> = serde_json::from_str(json).map_err(|e| DeviceError::Config(e.to_string()))?;
        configs
            .iter()
            .map(|c| {
                self.create(c)
                    .map(|d| (c.name.clone(), d))
                    .map_err(|e| DeviceError::Config(format!("device {}: {e}", c.name)))
            })
            .collect()
    }
}
