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
/// `tau` (one per joint).
pub fn joint_torques_from_ft(
    model: &Model,
    data: &mut Data,
    st: &State,
    nu_dot: &DVector<f64>,
    measured: &[Force],
    tau: &mut DVector<f64>,
) -> Result<(), DynamicsError> {
    check(model, st)?;
    check_len("nu_dot", nu_dot.len(), model.nv())?;
    check_finite("nu_dot", nu_dot.as_slice())?;
    check_len("measured wrenches", measured.len(), model.ft_sensors.len())?;
    check_len("tau", tau.len(), model.n_joints())?;
    for m in measured {
        check_finite("measured wrench", m.lin.as_slice())?;
        check_finite("measured wrench", m.ang.as_slice())?;
    }
    // Every body's motion and own Newton-Euler wrench, not yet accumulated.
    rnea_forward(model, data, st, Some(nu_dot), None, true);
    for (s, m) in model.ft_sensors.iter().zip(measured) {
        // The holding body keeps its upstream part and pushes the downstream part with the
        // measured wrench (the measurement's map is an involution: apply it again to invert).
        let b = s.split.body;
        let (v, a) = (data.v[b], data.a[b]);
        let inertia = &s.split.downstream_inertia;
        let down = inertia.mul(&a).add(&v.cross_force(&inertia.mul(&v)));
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
    Ok(())
}
