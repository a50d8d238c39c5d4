//! A device instance and the interfaces it exposes.
//!
//! A [`Device`] exposes the interfaces it implements through accessors (like YARP's
//! `PolyDriver::view`): `None` means "not implemented by this device". A device that
//! implements an interface on itself declares it with [`crate::impl_device!`] instead of
//! writing each accessor.

use serde::Deserialize;

use crate::error::Result;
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

/// Implements [`Device`] for a type that implements the listed interfaces on itself: its
/// driver name, `as_any`, and one accessor per interface returning the device.
///
/// ```
/// use devices::interfaces::AxisInfo;
///
/// /// A one-axis board that can only name its axis.
/// struct MyBoard;
///
/// impl AxisInfo for MyBoard {
///     fn axes(&self) -> usize {
///         1
///     }
///     fn axis_name(&self, _axis: usize) -> devices::Result<&str> {
///         Ok("elbow")
///     }
/// }
///
/// devices::impl_device!(MyBoard, "my_board", [axis_info]);
///
/// let board: Box<dyn devices::Device> = Box::new(MyBoard);
/// assert_eq!(board.driver(), "my_board");
/// assert_eq!(board.axis_info().unwrap().axis_name(0).unwrap(), "elbow");
/// assert!(board.encoders().is_none());
/// ```
///
/// The accessors: `axis_info`, `encoders`, `control_modes`, `torque_control`,
/// `position_control`, `position_direct`, `velocity_control`, `control_limits`,
/// `pid_control`, `motor_parameters`, `interaction_modes`, `impedance`, `simulation`,
/// `ft_sensors`, `inertial_sensors`.
#[macro_export]
macro_rules! impl_device {
    ($ty:ty, $driver:expr, [$($accessor:ident),* $(,)?]) => {
        impl $crate::Device for $ty {
            fn driver(&self) -> &str {
                $driver
            }
            fn as_any(&self) -> &dyn ::std::any::Any {
                self
            }
            fn as_any_mut(&mut self) -> &mut dyn ::std::any::Any {
                self
            }
            $( $crate::impl_device!(@accessor $accessor); )*
        }
    };
    (@accessor axis_info) => { $crate::impl_device!(@shared axis_info, AxisInfo); };
    (@accessor encoders) => { $crate::impl_device!(@shared encoders, Encoders); };
    (@accessor ft_sensors) => { $crate::impl_device!(@shared ft_sensors, SixAxisForceTorqueSensors); };
    (@accessor inertial_sensors) => { $crate::impl_device!(@shared inertial_sensors, InertialSensors); };
    (@accessor control_modes) => { $crate::impl_device!(@unique control_modes, ControlModes); };
    (@accessor torque_control) => { $crate::impl_device!(@unique torque_control, TorqueControl); };
    (@accessor position_control) => { $crate::impl_device!(@unique position_control, PositionControl); };
    (@accessor position_direct) => { $crate::impl_device!(@unique position_direct, PositionDirect); };
    (@accessor velocity_control) => { $crate::impl_device!(@unique velocity_control, VelocityControl); };
    (@accessor control_limits) => { $crate::impl_device!(@unique control_limits, ControlLimits); };
    (@accessor pid_control) => { $crate::impl_device!(@unique pid_control, PidControl); };
    (@accessor motor_parameters) => { $crate::impl_device!(@unique motor_parameters, MotorParameters); };
    (@accessor interaction_modes) => { $crate::impl_device!(@unique interaction_modes, InteractionModes); };
    (@accessor impedance) => { $crate::impl_device!(@unique impedance, Impedance); };
    (@accessor simulation) => { $crate::impl_device!(@unique simulation, Simulation); };
    (@shared $name:ident, $iface:ident) => {
        fn $name(&self) -> ::std::option::Option<&dyn $crate::interfaces::$iface> {
            ::std::option::Option::Some(self)
        }
    };
    (@unique $name:ident, $iface:ident) => {
        fn $name(&mut self) -> ::std::option::Option<&mut dyn $crate::interfaces::$iface> {
            ::std::option::Option::Some(self)
        }
    };
}
