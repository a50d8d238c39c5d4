//! Six-axis F/T sensors in the dynamics: the wrench each sensor transmits, and joint torques
//! estimated from measured wrenches (what iCub's whole-body dynamics estimator does, since
//! iCub has no joint torque sensors, thesis §3.1.1).
//!
//! Both use the split of the tree at each sensor ([`FtSplit`](crate::model::FtSplit)): the
//! wrench through a sensor is the Newton-Euler balance of everything downstream of it; a
//! joint torque is the Newton-Euler balance of its subtree, where each sensor met on the way
//! replaces everything beyond it by its measurement. External wrenches are thus needed only
//! where they act upstream of every sensor: on iCub the feet contacts act beyond the ankle
//! sensors, so standing needs none.
//!
//! Like [`crate::dynamics`], nothing here allocates.

use nalgebra::DVector;

use crate::dynamics::{check, check_finite, check_len, rnea_forward, rnea_inner, Data, DynamicsError, State};
use crate::model::{FtSensor, Model};
use crate::sensors::MeasureDirection;
use crate::spatial::{Force, Se3};

/// A wrench applied to the robot at a frame, expressed in that frame about its origin.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameWrench {
    /// Frame index ([`Model::frame`]).
    pub frame: usize,
    /// Force then torque, frame coordinates.
    pub wrench: Force,
}

/// Placement of sensor `s`'s measurement frame in the body that holds it (after kinematics).
pub(crate) fn sensor_in_body(model: &Model, data: &Data, s: &FtSensor) -> Se3 {
    let f = &model.frames[s.frame];
    let b = s.split.body;
    if f.body == b {
        f.placement
    } else {
        data.omi[b].inverse().compose(&data.omi[f.body]).compose(&f.placement)
    }
}

/// Maps "the wrench the upstream part exerts on the downstream part" (body coordinates) to
/// the sensor's measurement (its direction convention, its frame), and back.
pub(crate) fn downstream_to_measured(s: &FtSensor, w: &Force) -> Force {
    let p2c = if s.split.downstream_is_child { *w } else { Force::ZERO.sub(w) };
    match s.direction {
        MeasureDirection::ParentToChild => p2c,
        MeasureDirection::ChildToParent => Force::ZERO.sub(&p2c),
    }
}

/// The wrench each F/T sensor measures (in its frame and with its URDF direction), for the
/// motion (`st`, `nu_dot`, MIXED) under the external wrenches `external` (e.g. contacts),
/// written to `out` (one per [`Model::ft_sensors`]). Gravity is included.
pub fn ft_sensor_wrenches(
    model: &Model,
    data: &mut Data,
    st: &State,
    nu_dot: &DVector<f64>,
    external: &[FrameWrench],
    out: &mut [Force],
) -> Result<(), DynamicsError> {
    check(model, st)?;
    check_len("nu_dot", nu_dot.len(), model.nv())?;
    check_finite("nu_dot", nu_dot.as_slice())?;
    check_len("sensor wrenches", out.len(), model.ft_sensors.len())?;
    for e in external {
        if e.frame >= model.frames.len() {
            return Err(DynamicsError::NoFrame(e.frame));
        }
        check_finite("external wrench", e.wrench.lin.as_slice())?;
        check_finite("external wrench", e.wrench.ang.as_slice())?;
    }
    let mut fext = std::mem::take(&mut data.fext);
    fext.iter_mut().for_each(|f| *f = Force::ZERO);
    for e in external {
        let fr = &model.frames[e.frame];
        fext[fr.body] = fext[fr.body].add(&fr.placement.act_force(&e.wrench));
    }
    rnea_inner(model, data, st, Some(nu_dot), Some(&fext), true);
    data.fext = fext;
    for (k, s) in model.ft_sensors.iter().enumerate() {
        let b = s.split.body;
        let (v, a) = (data.v[b], data.a[b]);
        let inertia = &s.split.downstream_inertia;
        let mut w = inertia.mul(&a).add(&v.cross_force(&inertia.mul(&v)));
        for e in external.iter().filter(|e| s.split.downstream_frames.contains(&e.frame)) {
            w = w.sub(&model.frames[e.frame].placement.act_force(&e.wrench));
        }
        for &c in &s.split.downstream_bodies {
            // After the backward pass `f[c]` is the whole wrench body c's subtree receives.
            w = w.add(&data.limi[c].act_force(&data.f[c]));
        }
        out[k] = sensor_in_body(model, data, s).inv_act_force(&downstream_to_measured(s, &w));
    }
    Ok(())
}

/// Joint torques estimated from measured F/T wrenches (`measured`, one per sensor, in the
/// sensors' frames and conventions, offsets already removed), for the motion (`st`,
/// `nu_dot`), assuming no external wrench acts upstream of the sensors. Written to
/// `tau` (one per joint). [`estimate_joint_torques`] with no known and no unknown wrench.
pub fn joint_torques_from_ft(
    model: &Model,
    data: &mut Data,
    st: &State,
    nu_dot: &DVector<f64>,
    measured: &[Force],
    tau: &mut DVector<f64>,
) -> Result<(), DynamicsError> {
    estimate_joint_torques(model, data, st, nu_dot, measured, &[], &[], tau, &mut [])
}

/// Which subtree between F/T sensors a frame lies in: `None` for the base's, `Some(k)` for the
/// part downstream of sensor `k`; with the body that subtree hangs from (the base, or the
/// body holding sensor `k`).
pub fn subtree_of_frame(model: &Model, frame: usize) -> Option<(Option<usize>, usize)> {
    let f = model.frames.get(frame)?;
    for (k, s) in model.ft_sensors.iter().enumerate() {
        if s.split.downstream_frames.contains(&frame) {
            return Some((Some(k), s.split.body));
        }
    }
    let mut x = f.body;
    loop {
        for (k, s) in model.ft_sensors.iter().enumerate() {
            if s.split.downstream_bodies.contains(&x) {
                return Some((Some(k), s.split.body));
            }
        }
        match model.bodies[x].parent {
            Some(p) => x = p,
            None => return Some((None, 0)),
        }
    }
}

/// Joint torques from measured F/T wrenches, as iCub's whole-body estimator computes them
/// (thesis §3.1.1), with external wrenches that act between the sensors:
///
/// - `known`: wrenches known to act (e.g. a commanded push), in their frames;
/// - `unknown`: at most one frame per subtree between sensors where an unknown wrench may act
///   (a push on the chest, a hand on a thigh). The sensors bounding the subtree and its own
///   motion determine that wrench (six equations, six unknowns); it is written to
///   `unknown_out` (one per frame, in the frame's coordinates about its origin) and its effect
///   taken out of the torques of the joints between it and the subtree's root.
///
/// Without them, a wrench acting between sensors corrupts the torques of the joints whose side
/// away from the base it acts on. Only the body a frame is on matters, not where on it: a wrench
/// is moved along a rigid body exactly. `measured`, `st` and `nu_dot` are as for
/// [`joint_torques_from_ft`]; nothing is allocated.
#[allow(clippy::too_many_arguments)]
pub fn estimate_joint_torques(
    model: &Model,
    data: &mut Data,
    st: &State,
    nu_dot: &DVector<f64>,
    measured: &[Force],
    known: &[FrameWrench],
    unknown: &[usize],
    tau: &mut DVector<f64>,
    unknown_out: &mut [Force],
) -> Result<(), DynamicsError> {
    check(model, st)?;
    check_len("nu_dot", nu_dot.len(), model.nv())?;
    check_finite("nu_dot", nu_dot.as_slice())?;
    check_len("measured wrenches", measured.len(), model.ft_sensors.len())?;
    check_len("tau", tau.len(), model.n_joints())?;
    check_len("unknown wrenches", unknown_out.len(), unknown.len())?;
    for m in measured {
        check_finite("measured wrench", m.lin.as_slice())?;
        check_finite("measured wrench", m.ang.as_slice())?;
    }
    for e in known {
        if e.frame >= model.frames.len() {
            return Err(DynamicsError::NoFrame(e.frame));
        }
        check_finite("known external wrench", e.wrench.lin.as_slice())?;
        check_finite("known external wrench", e.wrench.ang.as_slice())?;
    }
    // Each frame's subtree, found once (a model has one subtree more than it has sensors, so
    // more unknowns than that cannot all be in different ones).
    const MAX_UNKNOWN: usize = 16;
    if unknown.len() > MAX_UNKNOWN.min(model.ft_sensors.len() + 1) {
        return Err(DynamicsError::Size {
            what: "unknown wrenches (one per subtree between F/T sensors at most)",
            got: unknown.len(),
            expected: MAX_UNKNOWN.min(model.ft_sensors.len() + 1),
        });
    }
    let mut subtrees = [(None, 0usize); MAX_UNKNOWN];
    for (i, &f) in unknown.iter().enumerate() {
        subtrees[i] = subtree_of_frame(model, f).ok_or(DynamicsError::NoFrame(f))?;
        if let Some(j) = (0..i).find(|&j| subtrees[j].0 == subtrees[i].0) {
            return Err(DynamicsError::SameSubtree { first: unknown[j], second: f });
        }
    }
    // Every body's motion and own Newton-Euler wrench, not yet accumulated.
    rnea_forward(model, data, st, Some(nu_dot), None, true);
    // Known wrenches: on the body, unless on a sensor's downstream part (whose balance the
    // measurement replaces; see the residuals below).
    for e in known {
        let fr = &model.frames[e.frame];
        if !model.ft_sensors.iter().any(|s| s.split.downstream_frames.contains(&e.frame)) {
            data.f[fr.body] = data.f[fr.body].sub(&fr.placement.act_force(&e.wrench));
        }
    }
    for (s, m) in model.ft_sensors.iter().zip(measured) {
        // The holding body keeps its upstream part and pushes the downstream part with the
        // measured wrench (the measurement's map is an involution: apply it again to invert).
        let b = s.split.body;
        let down = downstream_own_wrench(data, s);
        let w = downstream_to_measured(s, &sensor_in_body(model, data, s).act_force(m));
        data.f[b] = data.f[b].sub(&down).add(&w);
    }
    let base_dofs = model.base_dofs();
    for i in (1..model.bodies.len()).rev() {
        let b = &model.bodies[i];
        if let Some(vi) = b.v_index {
            tau[vi - base_dofs] = data.s[i].dot(&data.f[i]);
        }
        if !data.cut[i] {
            let p = b.parent.expect("non-base bodies have parents");
            let fp = data.limi[i].act_force(&data.f[i]);
            data.f[p] = data.f[p].add(&fp);
        }
    }
    for ((&frame, out), &(sub, root)) in unknown.iter().zip(unknown_out.iter_mut()).zip(&subtrees) {
        // What the subtree's motion needs beyond the sensors' wrenches and the known ones, in
        // the root body's coordinates: the unknown wrench.
        let residual = match sub {
            None => data.f[0],
            Some(k) => {
                let s = &model.ft_sensors[k];
                let mut r = downstream_own_wrench(data, s)
                    .sub(&downstream_to_measured(s, &sensor_in_body(model, data, s).act_force(&measured[k])));
                for e in known.iter().filter(|e| s.split.downstream_frames.contains(&e.frame)) {
                    r = r.sub(&model.frames[e.frame].placement.act_force(&e.wrench));
                }
                for &c in &s.split.downstream_bodies {
                    r = r.add(&data.limi[c].act_force(&data.f[c]));
                }
                r
            }
        };
        let world = data.omi[root].act_force(&residual);
        // The joints between the frame and the root carried it in the pass above.
        let mut x = model.frames[frame].body;
        while x != root {
            let b = &model.bodies[x];
            if let Some(vi) = b.v_index {
                tau[vi - base_dofs] -= data.s[x].dot(&data.omi[x].inv_act_force(&world));
            }
            x = b.parent.expect("the root is an ancestor");
        }
        let fr = &model.frames[frame];
        *out = data.omi[fr.body].compose(&fr.placement).inv_act_force(&world);
    }
    Ok(())
}

/// The own Newton-Euler wrench of sensor `s`'s downstream links merged into its body
/// (after [`rnea_forward`]), in the body's coordinates.
fn downstream_own_wrench(data: &Data, s: &FtSensor) -> Force {
    let b = s.split.body;
    let (v, a) = (data.v[b], data.a[b]);
    let inertia = &s.split.downstream_inertia;
    inertia.mul(&a).add(&v.cross_force(&inertia.mul(&v)))
}
