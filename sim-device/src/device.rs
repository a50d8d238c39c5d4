//! The simulator as a `devices` driver (`sim_icub`), created from a [`SimConfig`] given as the
//! device's JSON parameters.

use devices::{Device, DeviceConfig, DeviceError, Registry};

use crate::{SimConfig, SimRobot};

impl SimRobot {
    /// The `devices` factory of the `sim_icub` driver.
    pub fn factory(config: &DeviceConfig) -> devices::Result<Box<dyn Device>> {
        let params = if config.params.is_null() { serde_json::json!({}) } else { config.params.clone() };
        let sim: SimConfig =
            serde_json::from_value(params).map_err(|e| DeviceError::Config(format!("sim_icub parameters: {e}")))?;
        let robot = SimRobot::new(sim).map_err(|e| DeviceError::Config(e.to_string()))?;
        Ok(Box::new(robot))
    }
}

/// Adds the `sim_icub` driver to a registry.
pub fn register(registry: &mut Registry) {
    registry.register("sim_icub", SimRobot::factory);
}

devices::impl_device!(
    SimRobot,
    "sim_icub",
    [
        axis_info,
        encoders,
        control_modes,
        torque_control,
        position_control,
        position_direct,
        velocity_control,
        control_limits,
        pid_control,
        motor_parameters,
        ft_sensors,
        inertial_sensors,
        interaction_modes,
        impedance,
        simulation
    ]
);
