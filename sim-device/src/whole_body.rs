//! The simulator behind the Whole-Body Interface, in this process: what `icub-sim`, the
//! simulator's tests and its benchmark run their controllers through (the same
//! `devices::wholebody::WholeBody` a remote robot is driven through, so a controller written
//! against the WBI traits is exercised on the simulator exactly as it will be on a robot).

use controllers::gravity_comp::{GravityCompConfig, GravityCompensation};
use controllers::Controller;
use devices::wholebody::{WholeBody, WholeBodyConfig};
use wbi::spatial::Se3;
use wbi::WholeBodyRobot;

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
    WholeBody::new(model, vec![Box::new(robot)], vec![], cfg).map_err(|e| SimError::Control(e.to_string()))
}

/// The simulator inside a [`whole_body`].
pub fn sim_of(wb: &mut WholeBody) -> Result<&mut SimRobot, SimError> {
    wb.boards_mut()
        .first_mut()
        .and_then(|b| b.as_any_mut().downcast_mut::<SimRobot>())
        .ok_or_else(|| SimError::Config("this Whole-Body Interface holds no simulator".into()))
}

/// [`whole_body`] over `robot`, held by `controllers`' gravity compensation with its default
/// gains: configured on the current posture and started (every joint in torque mode).
pub fn gravity_compensated(robot: SimRobot) -> Result<(WholeBody, GravityCompensation), SimError> {
    let mut wb = whole_body(robot)?;
    let mut c = GravityCompensation::new(GravityCompConfig::default());
    let control = |e: &dyn std::fmt::Display| SimError::Control(e.to_string());
    WholeBodyRobot::update(&mut wb).map_err(|e| control(&e))?;
    c.configure(&mut wb).map_err(|e| control(&e))?;
    c.start(&mut wb).map_err(|e| control(&e))?;
    Ok((wb, c))
}

/// One control tick of `c` on `wb` without stepping: read, compute, send the references.
pub fn control(wb: &mut WholeBody, c: &mut dyn Controller) -> Result<(), SimError> {
    let err = |e: &dyn std::fmt::Display| SimError::Control(e.to_string());
    let t = WholeBodyRobot::update(wb).map_err(|e| err(&e))?.unwrap_or_default();
    c.step(t, wb).map_err(|e| err(&e))?;
    wb.commit().map_err(|e| err(&e))
}

/// One lockstep tick: [`control`], then one step of the simulator.
pub fn tick(wb: &mut WholeBody, c: &mut dyn Controller) -> Result<(), SimError> {
    control(wb, c)?;
    sim_of(wb)?.step()
}

/// A pose as `[x y z qw qx qy qz]`.
fn pose7(p: &Se3) -> [f64; 7] {
    let q = nalgebra::UnitQuaternion::from_matrix(&p.rot);
    [p.pos.x, p.pos.y, p.pos.z, q.w, q.i, q.j, q.k]
}

impl crate::clock::HoldsSim for WholeBody {
    fn sim(&mut self) -> Result<&mut SimRobot, SimError> {
        sim_of(self)
    }
}
