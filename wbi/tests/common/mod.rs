//! Helpers shared by wbi's integration tests (`mod common;` in each).

use nalgebra::DVector;
use wbi::dynamics::{self, Data, State};
use wbi::ft::FrameWrench;
use wbi::spatial::Force;
use wbi::Model;

/// The wrenches acting on frames, summed per body in body coordinates (RNEA's `f_ext`).
pub fn body_wrenches(m: &Model, acting: &[FrameWrench]) -> Vec<Force> {
    let mut fext = vec![Force::ZERO; m.bodies.len()];
    for c in acting {
        let fr = &m.frames[c.frame];
        fext[fr.body] = fext[fr.body].add(&fr.placement.act_force(&c.wrench));
    }
    fext
}

/// Makes `nu_dot` a motion the wrenches `fext` and some joint torques can produce: nothing
/// pushes the free base, so its acceleration solves `M_bb ν̇_b = −(the base rows at ν̇_b = 0)`.
/// The joint accelerations are kept.
pub fn free_base_acceleration(m: &Model, d: &mut Data, st: &State, fext: &[Force], nu_dot: &mut DVector<f64>) {
    nu_dot.rows_mut(0, 6).fill(0.0);
    dynamics::rnea(m, d, st, nu_dot, Some(fext)).unwrap();
    let base_rows = d.tau.rows(0, 6).into_owned();
    dynamics::crba(m, d, st).unwrap();
    let mbb = d.mass_matrix.fixed_view::<6, 6>(0, 0).into_owned();
    let ab = mbb.cholesky().unwrap().solve(&(-base_rows));
    nu_dot.rows_mut(0, 6).copy_from(&ab);
}
