//! The simulator as a `devices` driver (`sim_icub`), created from a [`SimConfig`] given as the
//! device's JSON parameters.

use devices::interfaces::{
    AxisInfo, ControlLimits, ControlModes, Encoders, Impedance, InertialSensors, InteractionModes, MotorParameters,
    PidControl, PositionControl, PositionDirect, Simulation, SixAxisForceTorqueSensors, TorqueControl, VelocityControl,
};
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

impl Device for SimRobot {
    fn driver(&self) -> &str {
        "sim_icub"
    }
    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
    fn as_any_mut(&mut self) -> &mut dyn std::any::Any {
        self
    }
    fn axis_info(&self) -> Option<&dyn AxisInfo> {
        Some(self)
    }
    fn encoders(&self) -> Option<&dyn Encoders> {
        Some(self)
    }
    fn control_modes(&mut self) -> Option<&mut dyn ControlModes> {
        Some(self)
    }
    fn torque_control(&mut self) -> Option<&mut dyn TorqueControl> {
        Some(self)
    }
    fn position_control(&mut self) -> Option<&mut dyn PositionControl> {
        Some(self)
    }
    fn position_direct(&mut self) -> Option<&mut dyn PositionDirect> {
        Some(self)
    }
    fn velocity_control(&mut self) -> Option<&mut dyn VelocityControl> {
        Some(self)
    }
    fn control_limits(&mut self) -> Option<&mut dyn ControlLimits> {
        Some(self)
    }
    fn pid_control(&mut self) -> Option<&mut dyn PidControl> {
        Some(self)
    }
    fn motor_parameters(&mut self) -> Option<&mut dyn MotorParameters> {
        Some(self)
    }
    fn ft_sensors(&self) -> Option<&dyn SixAxisForceTorqueSensors> {
        Some(self)
    }
    fn inertial_sensors(&self) -> Option<&dyn InertialSensors> {
        Some(self)
    }
    fn interaction_modes(&mut self) -> Option<&mut dyn InteractionModes> {
        Some(self)
    }
    fn impedance(&mut self) -> Option<&mut dyn Impedance> {
        Some(self)
    }
    fn simulation(&mut self) -> Option<&mut dyn Simulation> {
        Some(self)
    }
}
