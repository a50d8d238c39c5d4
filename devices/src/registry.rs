//! Devices created by driver name from a serde configuration.
//!
//! A [`Device`] exposes the interfaces it implements through accessors (like YARP's
//! `PolyDriver::view`): `None` means "not implemented by this device". Device crates register
//! their drivers' factories with a [`Registry`]; `sim-device` registers the simulated iCub,
//! and a server binary links the crates whose devices it offers (Cargo forbids the cycle a
//! `devices → sim-device` dependency would make).

use std::collections::BTreeMap;

use serde::Deserialize;

use crate::error::{DeviceError, Result};
use crate::interfaces::*;

/// A device driver instance.
pub trait Device: Send {
    /// The driver's name (e.g. `fake_motion_control`).
    fn driver(&self) -> &str;
    /// The concrete driver, read-only (downcast with `downcast_ref`).
    fn as_any(&self) -> &dyn std::any::Any;
    /// The concrete driver, for calls beyond the interfaces (downcast with `downcast_mut`).
    fn as_any_mut(&mut self) -> &mut dyn std::any::Any;
    /// Axis names and count.
    fn axis_info(&self) -> Option<&dyn AxisInfo> {
        None
    }
    /// Encoders.
    fn encoders(&self) -> Option<&dyn Encoders> {
        None
    }
    /// Control modes.
    fn control_modes(&mut self) -> Option<&mut dyn ControlModes> {
        None
    }
    /// Torque control.
    fn torque_control(&mut self) -> Option<&mut dyn TorqueControl> {
        None
    }
    /// Position control.
    fn position_control(&mut self) -> Option<&mut dyn PositionControl> {
        None
    }
    /// Position direct.
    fn position_direct(&mut self) -> Option<&mut dyn PositionDirect> {
        None
    }
    /// Velocity control.
    fn velocity_control(&mut self) -> Option<&mut dyn VelocityControl> {
        None
    }
    /// Joint limits.
    fn control_limits(&mut self) -> Option<&mut dyn ControlLimits> {
        None
    }
    /// Firmware PIDs.
    fn pid_control(&mut self) -> Option<&mut dyn PidControl> {
        None
    }
    /// Motor and friction parameters.
    fn motor_parameters(&mut self) -> Option<&mut dyn MotorParameters> {
        None
    }
    /// Interaction modes.
    fn interaction_modes(&mut self) -> Option<&mut dyn InteractionModes> {
        None
    }
    /// Joint impedance.
    fn impedance(&mut self) -> Option<&mut dyn Impedance> {
        None
    }
    /// The simulation, for devices whose time is simulated.
    fn simulation(&mut self) -> Option<&mut dyn Simulation> {
        None
    }
    /// F/T sensors.
    fn ft_sensors(&self) -> Option<&dyn SixAxisForceTorqueSensors> {
        None
    }
    /// IMUs.
    fn inertial_sensors(&self) -> Option<&dyn InertialSensors> {
        None
    }
}

/// How to create one device.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DeviceConfig {
    /// Instance name (e.g. `left_leg`).
    pub name: String,
    /// Driver name, as registered.
    pub driver: String,
    /// Driver-specific parameters.
    #[serde(default)]
    pub params: serde_json::Value,
}

/// Creates a device from its parameters.
pub type Factory = fn(&DeviceConfig) -> Result<Box<dyn Device>>;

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
