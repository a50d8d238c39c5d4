//! The simulator behind the Whole-Body Interface, in this process: the same
//! `devices::whole_body::WholeBody` a remote robot is driven through, so that a controller
//! written against the WBI traits runs on the simulator exactly as it will on a robot.

use devices::whole_body::{WholeBody, WholeBodyConfig};
use wbi::spatial::Se3;

use crate::{SimError, SimRobot};

/// The WBI over `robot`, its base estimated from leg kinematics with the foot in contact
/// (switched on the feet's F/T sensors), anchored where the simulator put the left sole.
pub fn whole_body(robot: SimRobot) -> Result<WholeBody, SimError> {
    let sole = robot.frame_pose("l_sole").ok_or_else(|| SimError::Model("the model has no l_sole frame".into()))?;
    whole_body_with(robot, WholeBodyConfig { world_sole: Some(pose7(&sole)), ..Default::default() })
}

/// [`whole_body`] with a configuration of one's own (e.g. the ground truth as the base).
pub fn whole_body_with(robot: SimRobot, cfg: WholeBodyConfig) -> Result<WholeBody, SimError> {
    let model = robot.model().clone();
    WholeBody::new(model, vec![Box::new(robot)], vec![], cfg).map_err(|e| SimError::Config(e.to_string()))
}

/// The simulator inside a [`whole_body`].
pub fn sim_of(wb: &mut WholeBody) -> Result<&mut SimRobot, SimError> {
    wb.boards_mut()
        .first_mut()
        .and_then(|b| b.as_any_mut().downcast_mut::<SimRobot>())
        .ok_or_else(|| SimError::Config("this Whole-Body Interface holds no simulator".into()))
}

/// A pose as `[x y z qw qx qy qz]`.
fn pose7(p: &Se3) -> [f64; 7] {
    let q = nalgebra::UnitQuaternion::from_matrix(&p.rot);
    [p.pos.x, p.pos.y, p.pos.z, q.w, q.i, q.j, q.k]
}
