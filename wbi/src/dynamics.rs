//! Rigid-body algorithms on a [`Model`], writing into a preallocated [`Data`].
//!
//! Every quantity is in the MIXED representation of the thesis (and iDynTree): the base
//! velocity is the time derivative of the base origin in world coordinates followed by the
//! base angular velocity in world coordinates, then the joint velocities; 6-D vectors are
//! linear first. Internally the sweeps run in body coordinates (Featherstone), and the base
//! rows and columns are converted at the end, which costs a few 3×3 products.
//!
//! No function here allocates: all buffers live in [`Data`], sized once by [`Data::new`].

use nalgebra::{DMatrix, DVector, Matrix6, Vector6};

use crate::model::{JointKind, Model};
use crate::spatial::{skew, Force, Motion, OriginInertia, Se3, M3, V3};

/// The robot's configuration and velocity, MIXED: what every algorithm reads.
#[derive(Clone, Debug, PartialEq)]
pub struct State {
    /// World pose of the base frame (`world_H_base`).
    pub base: Se3,
    /// Joint positions, in the model's joint order.
    pub joint_pos: DVector<f64>,
    /// Generalized velocity ν (6 + n for a floating base): ṗ_B, ω_B (world), ṡ.
    pub nu: DVector<f64>,
}

impl State {
    /// The zero state (base at the origin, joints at zero, at rest).
    pub fn zeros(model: &Model) -> State {
        State { base: Se3::IDENTITY, joint_pos: DVector::zeros(model.n_joints()), nu: DVector::zeros(model.nv()) }
    }
}

/// Errors of the algorithms: wrong sizes or non-finite inputs, named.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DynamicsError {
    /// A vector has the wrong length.
    #[error("{what} has {got} entries, expected {expected}")]
    Size {
        /// Which argument.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The expected length.
        expected: usize,
    },
    /// A NaN or infinity in an input.
    #[error("{what} contains a non-finite value at index {index}")]
    NotFinite {
        /// Which argument.
        what: &'static str,
        /// Where.
        index: usize,
    },
    /// A frame index out of range.
    #[error("frame index {0} out of range")]
    NoFrame(usize),
    /// A matrix that must be invertible is not.
    #[error("{0} is singular")]
    Singular(&'static str),
    /// Two unknown external wrenches were placed in the same subtree between F/T sensors, where
    /// the sensors determine only one.
    #[error("frames {first} and {second} lie in the same subtree between F/T sensors: one unknown wrench per subtree")]
    SameSubtree {
        /// The first frame.
        first: usize,
        /// The second frame.
        second: usize,
    },
}

/// Work buffers and results, allocated once per model (as Pinocchio's `Data`).
#[derive(Clone, Debug)]
pub struct Data {
    /// Placement of each body in its parent (`parent_X_body`), from the last kinematics.
    pub limi: Vec<Se3>,
    /// World placement of each body.
    pub omi: Vec<Se3>,
    /// World placement of each frame, from the last [`frame_placements`].
    pub omf: Vec<Se3>,
    /// Body twists, body coordinates.
    pub v: Vec<Motion>,
    /// Body spatial accelerations, body coordinates.
    pub a: Vec<Motion>,
    /// Body wrenches of the last RNEA, body coordinates.
    pub f: Vec<Force>,
    /// Composite inertias of the subtrees, in the base-centred world-aligned frame (origin at
    /// the base origin, world axes: the frame of MIXED base velocities).
    pub yc: Vec<OriginInertia>,
    /// Each body's joint motion subspace in that frame (zero for the base): the MIXED
    /// Jacobian column of the base origin.
    pub(crate) js: Vec<Motion>,
    /// Bodies from a frame's body up to the root (chain-only kinematics), one slot per body.
    chain: Vec<usize>,
    /// Motion subspace of each body's joint, body coordinates (zero for the base).
    pub(crate) s: Vec<Motion>,
    /// External wrenches per body (F/T sensor algorithms).
    pub(crate) fext: Vec<Force>,
    /// Bodies whose subtree an F/T sensor measures (their wrench is not propagated to the
    /// parent by the torque estimator).
    pub(crate) cut: Vec<bool>,
    /// Generalized forces of the last RNEA / bias / gravity call (6 + n).
    pub tau: DVector<f64>,
    /// Mass matrix of the last CRBA, MIXED.
    pub mass_matrix: DMatrix<f64>,
    /// Centre of mass (world) of the last `com` call.
    pub com: V3,
    /// CoM Jacobian (3 × nv), MIXED.
    pub com_jacobian: DMatrix<f64>,
    /// Centroidal momentum matrix (6 × nv): momentum about the CoM, world-aligned, linear first.
    pub cmm: DMatrix<f64>,
    /// A frame Jacobian (6 × nv), MIXED, from the last `frame_jacobian` call.
    pub jacobian: DMatrix<f64>,
    /// Generalized acceleration ν̇ of the last ABA, MIXED.
    pub nu_dot: DVector<f64>,
    /// The change of variables T(q) of (7.9) from the last [`change_of_variables`] call.
    pub transform: DMatrix<f64>,
    /// Articulated-body inertias (ABA), body coordinates.
    ia: Vec<Matrix6<f64>>,
    /// Articulated bias forces (ABA).
    pa: Vec<Vector6<f64>>,
    /// ABA: `IA S`, `Sᵀ IA S`, `τ − Sᵀ pA` per body.
    u: Vec<Vector6<f64>>,
    d: Vec<f64>,
    uu: Vec<f64>,
    /// Velocity-product accelerations `v × S q̇` (ABA).
    c: Vec<Motion>,
}

impl Data {
    /// Allocates every buffer for `model`.
    pub fn new(model: &Model) -> Data {
        let nb = model.bodies.len();
        let nv = model.nv();
        let mut s = vec![Motion::ZERO; nb];
        for j in &model.joints {
            s[j.body] = match j.kind {
                JointKind::Revolute => Motion::new(V3::zeros(), j.axis),
                JointKind::Prismatic => Motion::new(j.axis, V3::zeros()),
            };
        }
        let mut cut = vec![false; nb];
        for sensor in &model.ft_sensors {
            for &c in &sensor.split.downstream_bodies {
                cut[c] = true;
            }
        }
        Data {
            fext: vec![Force::ZERO; nb],
            cut,
            limi: vec![Se3::IDENTITY; nb],
            omi: vec![Se3::IDENTITY; nb],
            omf: vec![Se3::IDENTITY; model.frames.len()],
            v: vec![Motion::ZERO; nb],
            a: vec![Motion::ZERO; nb],
            f: vec![Force::ZERO; nb],
            yc: vec![OriginInertia::ZERO; nb],
            js: vec![Motion::ZERO; nb],
            chain: vec![0; nb],
            s,
            tau: DVector::zeros(nv),
            mass_matrix: DMatrix::zeros(nv, nv),
            com: V3::zeros(),
            com_jacobian: DMatrix::zeros(3, nv),
            cmm: DMatrix::zeros(6, nv),
            jacobian: DMatrix::zeros(6, nv),
            nu_dot: DVector::zeros(nv),
            transform: DMatrix::identity(nv, nv),
            ia: vec![Matrix6::zeros(); nb],
            pa: vec![Vector6::zeros(); nb],
            u: vec![Vector6::zeros(); nb],
            d: vec![0.0; nb],
            uu: vec![0.0; nb],
            c: vec![Motion::ZERO; nb],
        }
    }
}

/// Checks what position-level algorithms read: joint positions and the base pose.
fn check_positions(model: &Model, st: &State) -> Result<(), DynamicsError> {
    check_len("joint_pos", st.joint_pos.len(), model.n_joints())?;
    check_finite("joint_pos", st.joint_pos.as_slice())?;
    check_finite("base rotation", st.base.rot.as_slice())?;
    check_finite("base position", st.base.pos.as_slice())
}

/// Checks the whole state, velocities included.
pub(crate) fn check(model: &Model, st: &State) -> Result<(), DynamicsError> {
    check_positions(model, st)?;
    check_len("nu", st.nu.len(), model.nv())?;
    check_finite("nu", st.nu.as_slice())
}

pub(crate) fn check_len(what: &'static str, got: usize, expected: usize) -> Result<(), DynamicsError> {
    if got != expected {
        return Err(DynamicsError::Size { what, got, expected });
    }
    Ok(())
}

pub(crate) fn check_finite(what: &'static str, x: &[f64]) -> Result<(), DynamicsError> {
    match x.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(DynamicsError::NotFinite { what, index }),
        None => Ok(()),
    }
}

/// Forward kinematics of every body (positions only).
pub fn forward_kinematics(model: &Model, data: &mut Data, st: &State) -> Result<(), DynamicsError> {
    check(model, st)?;
    fk_positions(model, data, st);
    Ok(())
}

fn fk_positions(model: &Model, data: &mut Data, st: &State) {
    // A fixed base is placed at `st.base` too (usually the identity).
    data.omi[0] = st.base;
    for i in 1..model.bodies.len() {
        fk_body(model, data, st, i);
    }
}

/// Places body `i` (its parent placed already).
#[inline]
fn fk_body(model: &Model, data: &mut Data, st: &State, i: usize) {
    let b = &model.bodies[i];
    let k = b.joint.expect("non-base bodies have joints");
    let j = &model.joints[k];
    let q = st.joint_pos[k];
    data.limi[i] = match j.kind {
        JointKind::Revolute => Se3::new(rotated(&b.placement.rot, &j.axis, q), b.placement.pos),
        JointKind::Prismatic => Se3::new(b.placement.rot, b.placement.pos + b.placement.rot * (j.axis * q)),
    };
    let p = b.parent.expect("non-base bodies have parents");
    data.omi[i] = data.omi[p].compose(&data.limi[i]);
}

/// `p · R(axis, q)`: a placement's rotation followed by the joint's. A joint about a
/// coordinate axis (most of a humanoid's) mixes two columns of `p` (12 products); others
/// take Rodrigues' formula and a full product.
#[inline]
fn rotated(p: &M3, axis: &V3, q: f64) -> M3 {
    let (s, c) = q.sin_cos();
    let mix = |a: usize, b: usize, s: f64| {
        // columns a, b of p · [c −s; s c] in the (a, b) plane
        let (pa, pb) = (p.column(a).into_owned(), p.column(b).into_owned());
        (pa * c + pb * s, pb * c - pa * s)
    };
    let mut r = *p;
    if axis.y == 0.0 && axis.z == 0.0 && axis.x.abs() == 1.0 {
        let (ca, cb) = mix(1, 2, s * axis.x);
        r.set_column(1, &ca);
        r.set_column(2, &cb);
    } else if axis.x == 0.0 && axis.z == 0.0 && axis.y.abs() == 1.0 {
        let (ca, cb) = mix(2, 0, s * axis.y);
        r.set_column(2, &ca);
        r.set_column(0, &cb);
    } else if axis.x == 0.0 && axis.y == 0.0 && axis.z.abs() == 1.0 {
        let (ca, cb) = mix(0, 1, s * axis.z);
        r.set_column(0, &ca);
        r.set_column(1, &cb);
    } else {
        let k = skew(axis);
        r = p * (M3::identity() + k * s + k * k * (1.0 - c));
    }
    r
}

/// Base twist in body coordinates from the MIXED base velocity.
fn base_twist(model: &Model, st: &State) -> Motion {
    if !model.floating {
        return Motion::ZERO;
    }
    let rt = st.base.rot.transpose();
    Motion::new(rt * V3::new(st.nu[0], st.nu[1], st.nu[2]), rt * V3::new(st.nu[3], st.nu[4], st.nu[5]))
}

/// Joint velocity of body `i`'s joint (0 for the base).
#[inline]
fn qdot(model: &Model, st: &State, i: usize) -> f64 {
    model.bodies[i].v_index.map(|vi| st.nu[vi]).unwrap_or(0.0)
}

/// Recursive Newton-Euler: generalized forces `tau = M(q) ν̇ + h(q, ν) − Σ Jᵀ f_ext`, MIXED.
/// `nu_dot` is the MIXED generalized acceleration; `f_ext` (optional) are external wrenches
/// on the bodies, each in its body frame. With `gravity = false` gravity is left out.
pub fn rnea(
    model: &Model,
    data: &mut Data,
    st: &State,
    nu_dot: &DVector<f64>,
    f_ext: Option<&[Force]>,
) -> Result<(), DynamicsError> {
    check(model, st)?;
    check_len("nu_dot", nu_dot.len(), model.nv())?;
    check_finite("nu_dot", nu_dot.as_slice())?;
    if let Some(f) = f_ext {
        check_len("external wrenches", f.len(), model.bodies.len())?;
    }
    rnea_inner(model, data, st, Some(nu_dot), f_ext, true);
    Ok(())
}

/// Bias forces `h(q, ν)` (Coriolis, centrifugal and gravity), MIXED, into `data.tau`.
pub fn bias_forces(model: &Model, data: &mut Data, st: &State) -> Result<(), DynamicsError> {
    check(model, st)?;
    rnea_inner(model, data, st, None, None, true);
    Ok(())
}

/// The joint torques that hold the robot still against gravity when the contact frames
/// `contacts` carry its weight with the least-norm wrenches (thesis §6.1.2.2): with
/// `J_bᵀ f = g_b` solved for the least-norm `f = J_b (J_bᵀ J_b)⁻¹ g_b`, `τ = g_j − J_jᵀ f`.
/// Without contacts, or on a fixed base, `τ = g_j`. `jc` is scratch of `6 · contacts.len()`
/// rows and `nv` columns, `tau` gets one entry per joint; nothing is allocated.
pub fn contact_gravity_torques(
    model: &Model,
    data: &mut Data,
    st: &State,
    contacts: &[usize],
    jc: &mut DMatrix<f64>,
    tau: &mut [f64],
) -> Result<(), DynamicsError> {
    let nb = model.base_dofs();
    let n = model.n_joints();
    check_len("torques", tau.len(), n)?;
    if nb == 6 && !contacts.is_empty() && (jc.nrows() != 6 * contacts.len() || jc.ncols() != model.nv()) {
        return Err(DynamicsError::Size {
            what: "contact Jacobian scratch",
            got: jc.nrows(),
            expected: 6 * contacts.len(),
        });
    }
    gravity_forces(model, data, st)?;
    if nb != 6 || contacts.is_empty() {
        tau.copy_from_slice(&data.tau.as_slice()[nb..]);
        return Ok(());
    }
    // `frame_jacobian` leaves `data.tau` (the gravity torques) as it is.
    for (c, &f) in contacts.iter().enumerate() {
        frame_jacobian(model, data, st, f)?;
        jc.view_mut((6 * c, 0), (6, model.nv())).copy_from(&data.jacobian);
    }
    let g = &data.tau;
    let mut a = Matrix6::zeros();
    for r in 0..6 {
        for c in 0..6 {
            a[(r, c)] = (0..jc.nrows()).map(|k| jc[(k, r)] * jc[(k, c)]).sum();
        }
    }
    let gb = Vector6::from_iterator(g.iter().take(6).copied());
    let lambda = a.cholesky().ok_or(DynamicsError::Singular("the contact Jacobian's base block"))?.solve(&gb);
    // Jᵀ f = Jᵀ J_b λ, column by column, without temporaries.
    for (k, t) in tau.iter_mut().enumerate() {
        let col = jc.column(nb + k);
        let mut s = 0.0;
        for r in 0..jc.nrows() {
            let f_r: f64 = (0..6).map(|c| jc[(r, c)] * lambda[c]).sum();
            s += col[r] * f_r;
        }
        *t = g[nb + k] - s;
    }
    Ok(())
}

/// Gravity forces `g(q)`, MIXED, into `data.tau`.
pub fn gravity_forces(model: &Model, data: &mut Data, st: &State) -> Result<(), DynamicsError> {
    check_positions(model, st)?;
    fk_positions(model, data, st);
    gravity_on_kinematics(model, data, st);
    Ok(())
}

/// [`gravity_forces`] on the placements already in `data`.
pub(crate) fn gravity_on_kinematics(model: &Model, data: &mut Data, st: &State) {
    let g_body = st.base.rot.transpose() * model.gravity;
    data.a[0] = Motion::new(-g_body, V3::zeros());
    data.f[0] = model.bodies[0].inertia.mul(&data.a[0]);
    for i in 1..model.bodies.len() {
        let p = model.bodies[i].parent.unwrap();
        data.a[i] = data.limi[i].inv_act_motion(&data.a[p]);
        data.f[i] = model.bodies[i].inertia.mul(&data.a[i]);
    }
    backward_tau(model, data, st);
}

pub(crate) fn rnea_inner(
    model: &Model,
    data: &mut Data,
    st: &State,
    nu_dot: Option<&DVector<f64>>,
    f_ext: Option<&[Force]>,
    gravity: bool,
) {
    fk_positions(model, data, st);
    rnea_on_kinematics(model, data, st, nu_dot, f_ext, gravity);
}

/// [`rnea_inner`] on the placements already in `data`.
pub(crate) fn rnea_on_kinematics(
    model: &Model,
    data: &mut Data,
    st: &State,
    nu_dot: Option<&DVector<f64>>,
    f_ext: Option<&[Force]>,
    gravity: bool,
) {
    motion_sweep(model, data, st, nu_dot, f_ext, gravity, true);
    backward_tau(model, data, st);
}

/// RNEA's forward pass: body poses, twists, accelerations and each body's own wrench
/// `I a + v ×* I v − f_ext` (not yet accumulated towards the root).
pub(crate) fn rnea_forward(
    model: &Model,
    data: &mut Data,
    st: &State,
    nu_dot: Option<&DVector<f64>>,
    f_ext: Option<&[Force]>,
    gravity: bool,
) {
    motion_forward(model, data, st, nu_dot, f_ext, gravity, true);
}

/// The forward pass of body poses, twists and accelerations into `data` (`v`, `a`, the
/// placements), and with `wrenches` each body's own wrench into `data.f`; without, `data.f`
/// and `data.tau` are left alone.
fn motion_forward(
    model: &Model,
    data: &mut Data,
    st: &State,
    nu_dot: Option<&DVector<f64>>,
    f_ext: Option<&[Force]>,
    gravity: bool,
    wrenches: bool,
) {
    fk_positions(model, data, st);
    motion_sweep(model, data, st, nu_dot, f_ext, gravity, wrenches);
}

/// [`motion_forward`] on the placements already in `data`.
pub(crate) fn motion_sweep(
    model: &Model,
    data: &mut Data,
    st: &State,
    nu_dot: Option<&DVector<f64>>,
    f_ext: Option<&[Force]>,
    gravity: bool,
    wrenches: bool,
) {
    let r = st.base.rot;
    let rt = r.transpose();
    let v0 = base_twist(model, st);
    // Base spatial acceleration in body coordinates: S ν̇ + Ṡ ν, where the Ṡν term of the
    // MIXED → body-fixed change is (−ω_B × v_B, 0).
    let mut a0 = Motion::new(-v0.ang.cross(&v0.lin), V3::zeros());
    if let (true, Some(nd)) = (model.floating, nu_dot) {
        a0.lin += rt * V3::new(nd[0], nd[1], nd[2]);
        a0.ang += rt * V3::new(nd[3], nd[4], nd[5]);
    }
    if gravity {
        a0.lin -= rt * model.gravity;
    }
    data.v[0] = v0;
    data.a[0] = a0;
    if wrenches {
        let i0 = &model.bodies[0].inertia;
        data.f[0] = i0.mul(&a0).add(&v0.cross_force(&i0.mul(&v0)));
        if let Some(fe) = f_ext {
            data.f[0] = data.f[0].sub(&fe[0]);
        }
    }
    for i in 1..model.bodies.len() {
        let b = &model.bodies[i];
        let p = b.parent.unwrap();
        let qd = qdot(model, st, i);
        let s = data.s[i];
        let vj = s.scale(qd);
        let v = data.limi[i].inv_act_motion(&data.v[p]).add(&vj);
        let mut a = data.limi[i].inv_act_motion(&data.a[p]).add(&v.cross(&vj));
        if let (Some(nd), Some(vi)) = (nu_dot, b.v_index) {
            a = a.add(&s.scale(nd[vi]));
        }
        data.v[i] = v;
        data.a[i] = a;
        if !wrenches {
            continue;
        }
        let inertia = &b.inertia;
        let mut f = inertia.mul(&a).add(&v.cross_force(&inertia.mul(&v)));
        if let Some(fe) = f_ext {
            f = f.sub(&fe[i]);
        }
        data.f[i] = f;
    }
}

/// Accumulates body wrenches towards the root and projects them on the joints and the base.
fn backward_tau(model: &Model, data: &mut Data, st: &State) {
    for i in (1..model.bodies.len()).rev() {
        let b = &model.bodies[i];
        if let Some(vi) = b.v_index {
            data.tau[vi] = data.s[i].dot(&data.f[i]);
        }
        let p = b.parent.unwrap();
        let fp = data.limi[i].act_force(&data.f[i]);
        data.f[p] = data.f[p].add(&fp);
    }
    if model.floating {
        // MIXED base wrench: force and torque about the base origin, world axes.
        let fl = st.base.rot * data.f[0].lin;
        let fa = st.base.rot * data.f[0].ang;
        for k in 0..3 {
            data.tau[k] = fl[k];
            data.tau[3 + k] = fa[k];
        }
    }
}

/// Composite inertias of all subtrees and the joint motion subspaces, in the base-centred
/// world-aligned frame, from the body placements of the last kinematics. With `full = false`
/// only masses and first moments (what the centre of mass needs).
pub(crate) fn centred_composites(model: &Model, data: &mut Data, st: &State, full: bool) {
    let pb = st.base.pos;
    for i in 0..model.bodies.len() {
        let o = &data.omi[i];
        let centred = Se3::new(o.rot, o.pos - pb);
        let inertia = &model.bodies[i].inertia;
        data.yc[i] = if full {
            OriginInertia::from_inertia(inertia, &centred)
        } else {
            OriginInertia { mass: inertia.mass, h: centred.apply(&inertia.com) * inertia.mass, rot: M3::zeros() }
        };
        if let Some(k) = model.bodies[i].joint {
            let j = &model.joints[k];
            let a = o.rot * j.axis;
            data.js[i] = match j.kind {
                JointKind::Revolute => Motion::new(centred.pos.cross(&a), a),
                JointKind::Prismatic => Motion::new(a, V3::zeros()),
            };
        }
    }
    for i in (1..model.bodies.len()).rev() {
        let p = model.bodies[i].parent.unwrap();
        let c = data.yc[i];
        data.yc[p].add_assign(&c);
    }
}

/// Composite rigid-body algorithm: the mass matrix `M(q)`, MIXED, into `data.mass_matrix`.
/// Runs in the base-centred world-aligned frame: each subtree's momentum for its joint's
/// unit velocity is one product, and every entry above it one dot product.
pub fn crba(model: &Model, data: &mut Data, st: &State) -> Result<(), DynamicsError> {
    check_positions(model, st)?;
    fk_positions(model, data, st);
    centred_composites(model, data, st, true);
    crba_from_composites(model, data);
    Ok(())
}

/// [`crba`] from the composites of [`centred_composites`] (`full`) already in `data`.
pub(crate) fn crba_from_composites(model: &Model, data: &mut Data) {
    let m = &mut data.mass_matrix;
    for i in 1..model.bodies.len() {
        let Some(vi) = model.bodies[i].v_index else {
            continue;
        };
        let f = data.yc[i].mul(&data.js[i]);
        m[(vi, vi)] = data.js[i].dot(&f);
        let mut j = model.bodies[i].parent.unwrap();
        while let Some(p) = model.bodies[j].parent {
            if let Some(vj) = model.bodies[j].v_index {
                let x = data.js[j].dot(&f);
                m[(vj, vi)] = x;
                m[(vi, vj)] = x;
            }
            j = p;
        }
        if model.floating {
            // MIXED base rows: the subtree's momentum, about the base origin, world axes.
            for k in 0..3 {
                m[(k, vi)] = f.lin[k];
                m[(vi, k)] = f.lin[k];
                m[(3 + k, vi)] = f.ang[k];
                m[(vi, 3 + k)] = f.ang[k];
            }
        }
    }
    if model.floating {
        // The base block: the whole robot's inertia about the base origin, world axes.
        let m6 = data.yc[0].matrix();
        for a in 0..6 {
            for b in 0..6 {
                m[(a, b)] = m6[(a, b)];
            }
        }
    }
}

/// Centre of mass (world) and its MIXED Jacobian, into `data.com` and `data.com_jacobian`.
pub fn com_and_jacobian(model: &Model, data: &mut Data, st: &State) -> Result<(), DynamicsError> {
    check_positions(model, st)?;
    fk_positions(model, data, st);
    centred_composites(model, data, st, false);
    com_from_composites(model, data, st);
    Ok(())
}

/// [`com_and_jacobian`] from the composites of [`centred_composites`] already in `data`.
pub(crate) fn com_from_composites(model: &Model, data: &mut Data, st: &State) {
    let total = data.yc[0].mass;
    let g = data.yc[0].com();
    data.com = st.base.pos + g;
    let j = &mut data.com_jacobian;
    if model.floating {
        let d = skew(&g);
        for r in 0..3 {
            for c in 0..3 {
                j[(r, c)] = if r == c { 1.0 } else { 0.0 };
                j[(r, 3 + c)] = -d[(r, c)];
            }
        }
    }
    for i in 1..model.bodies.len() {
        let Some(vi) = model.bodies[i].v_index else {
            continue;
        };
        // The subtree's linear momentum for a unit joint velocity, over the total mass.
        let s = &data.js[i];
        let y = &data.yc[i];
        let col = (s.lin * y.mass - y.h.cross(&s.ang)) / total;
        for r in 0..3 {
            j[(r, vi)] = col[r];
        }
    }
}

/// World pose of a frame (after any position-updating call, e.g. [`forward_kinematics`]).
pub fn frame_pose(model: &Model, data: &Data, frame: usize) -> Result<Se3, DynamicsError> {
    let f = model.frames.get(frame).ok_or(DynamicsError::NoFrame(frame))?;
    Ok(data.omi[f.body].compose(&f.placement))
}

/// World placements of every frame into `data.omf`, from the body placements of the last
/// kinematics (e.g. [`forward_kinematics`]).
pub fn frame_placements(model: &Model, data: &mut Data) {
    let id = M3::identity();
    for (f, out) in model.frames.iter().zip(data.omf.iter_mut()) {
        let o = &data.omi[f.body];
        // A link fixed without rotation (many are) is a translation: skip the 3×3 product.
        *out = if f.placement.rot == id { Se3::new(o.rot, o.apply(&f.placement.pos)) } else { o.compose(&f.placement) };
    }
}

/// The MIXED Jacobian of a frame (linear velocity of its origin and angular velocity, both in
/// world coordinates), into `data.jacobian`. Needs body positions (call
/// [`forward_kinematics`] first).
pub fn frame_jacobian(model: &Model, data: &mut Data, st: &State, frame: usize) -> Result<(), DynamicsError> {
    let f = model.frames.get(frame).ok_or(DynamicsError::NoFrame(frame))?;
    let of = data.omi[f.body].compose(&f.placement);
    let jac = &mut data.jacobian;
    jac.as_mut_slice().fill(0.0);
    if model.floating {
        let d = skew(&(of.pos - st.base.pos));
        for r in 0..3 {
            jac[(r, r)] = 1.0;
            jac[(3 + r, 3 + r)] = 1.0;
            for c in 0..3 {
                jac[(r, 3 + c)] = -d[(r, c)];
            }
        }
    }
    let mut b = f.body;
    while let Some(p) = model.bodies[b].parent {
        let vi = model.bodies[b].v_index.unwrap();
        let k = model.bodies[b].joint.unwrap();
        let o = &data.omi[b];
        let axis = o.rot * model.joints[k].axis;
        match model.joints[k].kind {
            JointKind::Revolute => {
                let lin = axis.cross(&(of.pos - o.pos));
                for r in 0..3 {
                    jac[(r, vi)] = lin[r];
                    jac[(3 + r, vi)] = axis[r];
                }
            }
            JointKind::Prismatic => {
                for r in 0..3 {
                    jac[(r, vi)] = axis[r];
                }
            }
        }
        b = p;
    }
    Ok(())
}

/// [`frame_jacobian`] with its own kinematics, of the frame's chain only (the bodies from the
/// base to the frame's): what Pinocchio's `computeFrameJacobian` does. The placements of the
/// other bodies in `data` are left as they were.
pub fn frame_jacobian_with_kinematics(
    model: &Model,
    data: &mut Data,
    st: &State,
    frame: usize,
) -> Result<(), DynamicsError> {
    check_positions(model, st)?;
    let f = model.frames.get(frame).ok_or(DynamicsError::NoFrame(frame))?;
    // Parents come before children, so a chain has fewer bodies than the model.
    let mut len = 0;
    let mut b = f.body;
    while let Some(p) = model.bodies[b].parent {
        data.chain[len] = b;
        len += 1;
        b = p;
    }
    data.omi[0] = st.base;
    for c in (0..len).rev() {
        let i = data.chain[c];
        fk_body(model, data, st, i);
    }
    frame_jacobian(model, data, st, frame)
}

/// `J̇ ν` of a frame, MIXED: the frame's origin acceleration and angular acceleration (world)
/// when ν̇ = 0. Runs its own velocity sweep (twists and accelerations only: `data.f` and
/// `data.tau` keep what an earlier RNEA left there).
pub fn frame_bias_acceleration(
    model: &Model,
    data: &mut Data,
    st: &State,
    frame: usize,
) -> Result<Motion, DynamicsError> {
    check(model, st)?;
    let f = model.frames.get(frame).ok_or(DynamicsError::NoFrame(frame))?;
    let (body, xf) = (f.body, f.placement);
    // Twists and accelerations only: the wrenches and torques of `data` are left alone.
    motion_forward(model, data, st, None, None, false, false);
    Ok(frame_bias_from_sweep(data, body, &xf))
}

/// `J̇ ν` of the frame at `xf` on `body`, from twists and accelerations of a sweep with ν̇ = 0
/// and no gravity in `data`.
pub(crate) fn frame_bias_from_sweep(data: &Data, body: usize, xf: &Se3) -> Motion {
    let vf = xf.inv_act_motion(&data.v[body]);
    let af = xf.inv_act_motion(&data.a[body]);
    let of = data.omi[body].compose(xf);
    let lin = of.rot * (af.lin + vf.ang.cross(&vf.lin));
    Motion::new(lin, of.rot * af.ang)
}

/// Centroidal momentum matrix (momentum about the CoM, world axes, linear first), MIXED, into
/// `data.cmm`; also updates `data.com`.
pub fn centroidal_momentum_matrix(model: &Model, data: &mut Data, st: &State) -> Result<(), DynamicsError> {
    check_positions(model, st)?;
    fk_positions(model, data, st);
    centred_composites(model, data, st, true);
    cmm_from_composites(model, data, st);
    Ok(())
}

/// [`centroidal_momentum_matrix`] from the composites of [`centred_composites`] (`full`)
/// already in `data`.
pub(crate) fn cmm_from_composites(model: &Model, data: &mut Data, st: &State) {
    let g = data.yc[0].com();
    data.com = st.base.pos + g;
    // Momentum about the base origin, moved to the CoM: the torque part loses g × f.
    let put = |cmm: &mut DMatrix<f64>, c: usize, f: &Force| {
        let ang = f.ang - g.cross(&f.lin);
        for r in 0..3 {
            cmm[(r, c)] = f.lin[r];
            cmm[(3 + r, c)] = ang[r];
        }
    };
    for i in 1..model.bodies.len() {
        let Some(vi) = model.bodies[i].v_index else {
            continue;
        };
        let f = data.yc[i].mul(&data.js[i]);
        put(&mut data.cmm, vi, &f);
    }
    if model.floating {
        for c in 0..6 {
            let mut u = V3::zeros();
            u[c % 3] = 1.0;
            let twist = if c < 3 { Motion::new(u, V3::zeros()) } else { Motion::new(V3::zeros(), u) };
            let f = data.yc[0].mul(&twist);
            put(&mut data.cmm, c, &f);
        }
    }
}

fn m6(m: &Motion) -> Vector6<f64> {
    Vector6::new(m.lin.x, m.lin.y, m.lin.z, m.ang.x, m.ang.y, m.ang.z)
}

fn f6(f: &Force) -> Vector6<f64> {
    Vector6::new(f.lin.x, f.lin.y, f.lin.z, f.ang.x, f.ang.y, f.ang.z)
}

fn to_motion(v: &Vector6<f64>) -> Motion {
    Motion::new(V3::new(v[0], v[1], v[2]), V3::new(v[3], v[4], v[5]))
}

/// Articulated-body algorithm: the generalized acceleration ν̇ (MIXED) produced by the
/// generalized forces `tau` (MIXED: base wrench, world-aligned at the base origin, then joint
/// torques), into `data.nu_dot`. For a floating base with a zero base wrench this is the
/// free-floating forward dynamics. A model with nothing to accelerate (a singular
/// articulated inertia at the base, or at a joint) is [`DynamicsError::Singular`].
pub fn aba(model: &Model, data: &mut Data, st: &State, tau: &DVector<f64>) -> Result<(), DynamicsError> {
    check(model, st)?;
    check_len("tau", tau.len(), model.nv())?;
    check_finite("tau", tau.as_slice())?;
    fk_positions(model, data, st);
    let r = st.base.rot;
    let rt = r.transpose();
    let v0 = base_twist(model, st);
    data.v[0] = v0;
    let nbodies = model.bodies.len();
    // Pass 1: velocities, velocity-product terms, rigid-body inertias and bias forces
    // (gravity enters as the external wrench I (Rᵀg, 0) on each body).
    for i in 0..nbodies {
        let b = &model.bodies[i];
        let inertia = &b.inertia;
        if i > 0 {
            let p = b.parent.unwrap();
            let vj = data.s[i].scale(qdot(model, st, i));
            let v = data.limi[i].inv_act_motion(&data.v[p]).add(&vj);
            data.v[i] = v;
            data.c[i] = v.cross(&vj);
        } else {
            data.c[0] = Motion::ZERO;
        }
        let v = data.v[i];
        let g_body = data.omi[i].rot.transpose() * model.gravity;
        let fg = inertia.mul(&Motion::new(g_body, V3::zeros()));
        data.ia[i] = inertia.matrix();
        data.pa[i] = f6(&v.cross_force(&inertia.mul(&v)).sub(&fg));
    }
    // Pass 2: articulated inertias, leaves to root.
    for i in (1..nbodies).rev() {
        let b = &model.bodies[i];
        let s = m6(&data.s[i]);
        let u = data.ia[i] * s;
        let d = s.dot(&u);
        if !(d > 0.0 && d.is_finite()) {
            // A joint moving nothing with inertia (a massless subtree, no rotor).
            return Err(DynamicsError::Singular("a joint's articulated inertia"));
        }
        let tau_i = b.v_index.map(|vi| tau[vi]).unwrap_or(0.0);
        let uu = tau_i - s.dot(&data.pa[i]);
        data.u[i] = u;
        data.d[i] = d;
        data.uu[i] = uu;
        let ia = data.ia[i] - u * u.transpose() / d;
        let pa = data.pa[i] + ia * m6(&data.c[i]) + u * (uu / d);
        let x = data.limi[i].inv_motion_matrix(); // parent → child on motions
        let p = b.parent.unwrap();
        data.ia[p] += x.transpose() * ia * x;
        data.pa[p] += x.transpose() * pa;
    }
    // Pass 3: accelerations, root to leaves.
    let a0 = if model.floating {
        // The MIXED base wrench, in base coordinates.
        let fl = rt * V3::new(tau[0], tau[1], tau[2]);
        let fa = rt * V3::new(tau[3], tau[4], tau[5]);
        let fb = Vector6::new(fl.x, fl.y, fl.z, fa.x, fa.y, fa.z);
        let rhs = fb - data.pa[0];
        // The articulated inertia of the whole robot at its base is symmetric positive
        // definite for any physical model; a degenerate one (a massless model) is an error,
        // not an acceleration of zero.
        let a = data.ia[0]
            .cholesky()
            .map(|c| c.solve(&rhs))
            .ok_or(DynamicsError::Singular("the articulated inertia at the base"))?;
        if a.iter().any(|x| !x.is_finite()) {
            return Err(DynamicsError::Singular("the articulated inertia at the base"));
        }
        to_motion(&a)
    } else {
        Motion::ZERO
    };
    data.a[0] = a0;
    for i in 1..nbodies {
        let b = &model.bodies[i];
        let p = b.parent.unwrap();
        let a = data.limi[i].inv_act_motion(&data.a[p]).add(&data.c[i]);
        let qdd = (data.uu[i] - data.u[i].dot(&m6(&a))) / data.d[i];
        data.a[i] = a.add(&data.s[i].scale(qdd));
        if let Some(vi) = b.v_index {
            data.nu_dot[vi] = qdd;
        }
    }
    if model.floating {
        // a0 = S ν̇ + Ṡν, with Ṡν = (−ω_B × v_B, 0).
        let lin = r * (a0.lin + v0.ang.cross(&v0.lin));
        let ang = r * a0.ang;
        for k in 0..3 {
            data.nu_dot[k] = lin[k];
            data.nu_dot[3 + k] = ang[k];
        }
    }
    Ok(())
}

/// The change of variables T(q) of Lemma 7.1 (7.9), into `data.transform`: with
/// ν̄ = T ν the mass matrix T⁻ᵀ M T⁻¹ is block diagonal and ν̄ starts with the CoM velocity
/// and the average angular velocity. Runs [`crba`] and the CoM computation itself (their
/// results stay in `data`).
pub fn change_of_variables(model: &Model, data: &mut Data, st: &State) -> Result<(), DynamicsError> {
    crba(model, data, st)?;
    com_and_jacobian(model, data, st)?;
    let nv = model.nv();
    data.transform.as_mut_slice().fill(0.0);
    for k in 0..nv {
        data.transform[(k, k)] = 1.0;
    }
    if !model.floating {
        return Ok(());
    }
    // cXb = [I, -S(p_G - p_B); 0, I]
    let d = skew(&(data.com - st.base.pos));
    let mut cxb = Matrix6::<f64>::identity();
    cxb.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-d));
    let mb = data.mass_matrix.fixed_view::<6, 6>(0, 0).into_owned();
    let chol = mb.cholesky().ok_or(DynamicsError::Singular("base block of the mass matrix"))?;
    for c in 6..nv {
        let col = Vector6::from_fn(|r, _| data.mass_matrix[(r, c)]);
        let ts = cxb * chol.solve(&col);
        for r in 0..6 {
            data.transform[(r, c)] = ts[r];
        }
    }
    for r in 0..6 {
        for c in 0..6 {
            data.transform[(r, c)] = cxb[(r, c)];
        }
    }
    Ok(())
}
