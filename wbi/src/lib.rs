//! # wbi: the Whole-Body Interface and a floating-base dynamics model
//!
//! [`Model`] is an immutable kinematic tree built from a URDF (fixed joints merged, a chosen
//! list of joints kept, the others locked; every link addressable as a frame). [`Data`] holds
//! every work buffer, allocated once. The algorithms in [`dynamics`] (kinematics, RNEA, CRBA,
//! bias and gravity forces, CoM and its Jacobian, frame Jacobians and `J̇ν`, centroidal
//! momentum matrix, ABA, the change of variables T(q) of (7.9)) use the MIXED velocity
//! representation of the thesis. [`interface`] defines the Whole-Body Interface traits that
//! controllers are written against; [`RobotModel`] implements [`WholeBodyModel`] in any
//! [`VelocityRepresentation`].
#![warn(missing_docs)]

pub mod dynamics;
pub mod estimation;
pub mod ft;
pub mod icub;
pub mod interface;
pub mod model;
pub mod sensors;
pub mod spatial;
pub mod time;

pub use dynamics::{Data, DynamicsError, State};
pub use interface::{
    ControlMode, Estimate, ImuReading, JointSelector, RobotModel, SensorKind, Stamped, VelocityRepresentation,
    WbiError, WholeBodyActuators, WholeBodyModel, WholeBodyRobot, WholeBodySensors, WholeBodyStates,
};
pub use model::{Model, ModelError, ModelOptions};
pub use time::Time;
