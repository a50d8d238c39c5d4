//! The balancing controller's equations, one function each, in the order a configure and a
//! step run them (`super::MomentumBalancing`).

use nalgebra::{DMatrix, DVector, Vector3, Vector6};
use wbi::{Model, Time, WholeBodyModel};

use super::config::{AngularIntegral, BalancingConfig, ForceChoice, LoadTransfer, Postural, Projector};
use super::work::{
    comp, mbar_times, posture_for, project_nullspace, ramp, under_key, BalancingStatus, ContactSet, Move, Work,
};
use crate::contact::ContactPatch;
use crate::linalg::{chol_solve, cholesky};
use crate::runner::ControlError;
use crate::wrench_qp::{ContactPose, Objective, WrenchStatus};

// ---- configure ----

/// Every gain and weight finite, and each in its range (a bad one is named).
pub(super) fn check_gains(c: &BalancingConfig) -> Result<(), ControlError> {
    c.friction.validate().map_err(|e| ControlError::Config(format!("friction: {e}")))?;
    for (what, v) in [
        ("k_com_position", c.k_com_position),
        ("k_com_velocity", c.k_com_velocity),
        ("k_angular", c.k_angular),
        ("kp_legs", c.kp_legs),
        ("kp_arms", c.kp_arms),
        ("kd_over_kp", c.kd_over_kp),
        ("com_frequency", c.com_frequency),
        ("k_angular_integral", c.k_angular_integral),
        ("kbar_p", c.kbar_p),
        ("kbar_d", c.kbar_d),
        ("cop_margin", c.cop_margin),
        ("com_ramp", c.com_ramp),
        ("com_start", c.com_start),
        ("torque_norm_regularization", c.torque_norm_regularization),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(ControlError::Config(format!("{what} = {v} must be finite and >= 0")));
        }
    }
    for (what, v) in [
        ("force_weight", c.force_weight),
        ("normal_force_weight", c.normal_force_weight),
        ("torque_weight", c.torque_weight),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(ControlError::Config(format!("{what} = {v} must be finite and > 0")));
        }
    }
    if c.com_amplitude.iter().any(|a| !a.is_finite()) {
        return Err(ControlError::Config("com_amplitude must be finite".into()));
    }
    if let Some((j, v)) = c.kp_joints.iter().find(|(_, v)| !(v.is_finite() && **v >= 0.0)) {
        return Err(ControlError::Config(format!("kp_joints.{j} = {v} must be finite and >= 0")));
    }
    Ok(())
}

/// The index of `foot` among the configured feet (`what` names the setting, for the error).
fn foot_index(c: &BalancingConfig, what: &str, foot: &str) -> Result<usize, ControlError> {
    c.feet
        .iter()
        .position(|f| f == foot)
        .ok_or_else(|| ControlError::Config(format!("{what}.foot = {foot} is not one of feet {:?}", c.feet)))
}

/// The contact sets (§2.4's patches, shrunk by the CoP margin): every foot, and, with a foot
/// lift (ch. 9), every foot but the lifted one; the lifted foot's index and its transfer's
/// progress.
#[allow(clippy::type_complexity)]
pub(super) fn contact_sets(
    c: &BalancingConfig,
    model: &Model,
) -> Result<(Vec<ContactSet>, Option<(usize, f64)>), ControlError> {
    if model.base_dofs() != 6 {
        return Err(ControlError::Config("momentum-based balancing needs a floating base".into()));
    }
    if c.feet.is_empty() {
        return Err(ControlError::Config("feet: no foot in contact".into()));
    }
    let patches = c
        .feet
        .iter()
        .map(|f| ContactPatch::from_sole_box(model, f).and_then(|p| p.shrunk(c.cop_margin)))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| ControlError::Config(format!("feet / cop_margin: {e}")))?;
    let (n, nv) = (model.n_joints(), model.nv());
    let mut sets = vec![ContactSet::new((0..patches.len()).collect(), &patches, c, nv, n)?];
    let mut lift = None;
    if let Some(fl) = &c.foot_lift {
        let k = foot_index(c, "foot_lift", &fl.foot)?;
        if patches.len() < 2 {
            return Err(ControlError::Config("foot_lift: the only foot in contact cannot leave it".into()));
        }
        for (what, v) in [("foot_lift.start", fl.start), ("foot_lift.transfer", fl.transfer)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ControlError::Config(format!("{what} = {v} must be finite and >= 0")));
            }
        }
        sets.push(ContactSet::new((0..patches.len()).filter(|&j| j != k).collect(), &patches, c, nv, n)?);
        lift = Some((k, 0.0));
    }
    Ok((sets, lift))
}

/// The moves of the postural reference, resolved to their joints.
pub(super) fn posture_moves(c: &BalancingConfig, model: &Model) -> Result<Vec<Move>, ControlError> {
    let mut moves = Vec::with_capacity(c.posture_moves.len());
    for (i, mv) in c.posture_moves.iter().enumerate() {
        let joint =
            model.joints.iter().position(|j| j.name == mv.joint).ok_or_else(|| {
                ControlError::Config(format!("posture_moves[{i}].joint = {} is not a joint", mv.joint))
            })?;
        for (what, v) in [
            ("start", mv.start),
            ("duration", mv.duration),
            ("offset", mv.offset),
            ("amplitude", mv.amplitude),
            ("frequency", mv.frequency),
        ] {
            if !v.is_finite() || (what != "offset" && what != "amplitude" && v < 0.0) {
                return Err(ControlError::Config(format!("posture_moves[{i}].{what} = {v} must be finite (and >= 0)")));
            }
        }
        moves.push(Move { joint, cfg: mv.clone() });
    }
    Ok(moves)
}

/// (6.12)'s diagonal postural gains: K_p of the arms (`*shoulder*`, `*elbow*`, `*wrist*`)
/// and of the rest, K_d = K_p × `kd_over_kp`.
pub(super) fn diagonal_gains(c: &BalancingConfig, model: &Model) -> (DVector<f64>, DVector<f64>) {
    let kp = DVector::from_fn(model.n_joints(), |k, _| {
        let name = &model.joints[k].name;
        if let Some(&v) = c.kp_joints.get(name) {
            v
        } else if name.contains("shoulder") || name.contains("elbow") || name.contains("wrist") {
            c.kp_arms
        } else {
            c.kp_legs
        }
    });
    let kd = &kp * c.kd_over_kp;
    (kp, kd)
}

/// The CoM shift towards a foot: a fraction of the way from the CoM to the centre of the
/// foot's rectangle, horizontally, and (`with_posture`) the posture change that carries the
/// CoM there with both feet kept, by inverse kinematics.
pub(super) fn com_shift(w: &mut Work, c: &BalancingConfig) -> Result<(), ControlError> {
    let Some(sh) = &c.com_shift else { return Ok(()) };
    let k = foot_index(c, "com_shift", &sh.foot)?;
    if !(sh.start.is_finite() && sh.start >= 0.0 && sh.duration.is_finite() && sh.fraction.is_finite()) {
        return Err(ControlError::Config("com_shift: start, duration and fraction must be finite".into()));
    }
    let p = &w.sets[0].patches[k];
    let x = w.rm.frame_pose(p.frame)?;
    let cp = p.world_pose(&x);
    // The rectangle's centre in the contact frame, then in the world.
    let centre = cp.pos + cp.rot * Vector3::new((p.x.1 - p.x.0) / 2.0, (p.y.1 - p.y.0) / 2.0, 0.0);
    let d = (centre - w.com0) * sh.fraction;
    w.com_shift = Vector3::new(d.x, d.y, 0.0);
    if sh.with_posture {
        let target = w.com0 + w.com_shift;
        let from = w.st.clone();
        let q = posture_for(w, &target, &from, &[]).map_err(|e| under_key("com_shift", e))?.joint_pos;
        w.shift_posture = q - &w.q0;
    }
    Ok(())
}

/// §6.1.2.3's hand tasks through inverse kinematics feeding the postural reference: in order
/// of start, each solved from the posture the earlier ones reach, holding their targets, so
/// that the posture changes add up exactly.
pub(super) fn hand_task_postures(w: &mut Work, c: &BalancingConfig) -> Result<(), ControlError> {
    let mut order: Vec<usize> = (0..c.hand_tasks.len()).collect();
    order.sort_by(|&a, &b| c.hand_tasks[a].start.total_cmp(&c.hand_tasks[b].start));
    let mut held: Vec<(usize, Vector3<f64>)> = Vec::new();
    let mut from = w.st.clone();
    for i in order {
        let task = &c.hand_tasks[i];
        let what = format!("hand_tasks[{i}]");
        let frame =
            w.rm.model()
                .frame(&task.frame)
                .ok_or_else(|| ControlError::Config(format!("{what}.frame = {} is not a frame", task.frame)))?;
        if !(task.start.is_finite()
            && task.start >= 0.0
            && task.duration.is_finite()
            && task.duration > 0.0
            && task.offset.iter().all(|v| v.is_finite()))
        {
            return Err(ControlError::Config(format!(
                "{what}: start must be finite and >= 0, duration > 0, offset finite"
            )));
        }
        let target = w.rm.frame_pose(frame)?.pos + Vector3::from(task.offset);
        held.retain(|(f, _)| *f != frame);
        held.push((frame, target));
        let com = w.com0;
        let next = posture_for(w, &com, &from, &held).map_err(|e| under_key(&what, e))?;
        w.hands.push((task.start, task.duration, &next.joint_pos - &from.joint_pos));
        from = next;
    }
    Ok(())
}

// ---- step ----

/// Ch. 9's contact schedule at `s`: over the transfer the leaving foot's floor on its normal
/// force ramps to zero, then the other contact set takes over.
pub(super) fn contact_schedule(w: &mut Work, c: &BalancingConfig, s: f64) -> Result<(), ControlError> {
    if let (Some(fl), Some((k, progress))) = (&c.foot_lift, w.lift.as_mut()) {
        if s >= fl.start + fl.transfer {
            if w.active == 0 {
                w.switched_at = Some(s);
            }
            w.active = 1;
            w.smoothing = None;
        } else if s >= fl.start {
            let (e, _, _) = ramp(s - fl.start, fl.transfer);
            *progress = e;
            w.sets[0].qp.set_min_normal(*k, c.friction.min_normal * (1.0 - e)).map_err(comp)?;
            w.smoothing = match fl.load_transfer {
                LoadTransfer::Weighted => None,
                LoadTransfer::JacobianSmoothing => Some((1.0 - e, true)),
                LoadTransfer::JacobianSmoothingCommandOnly => Some((1.0 - e, false)),
            };
        }
    }
    Ok(())
}

/// The postural reference `q_r` and its rate at `s`: the start posture, the joint moves,
/// and the hand tasks' posture changes, each ramped in.
pub(super) fn postural_reference(w: &mut Work, s: f64) {
    w.q_ref.copy_from(&w.q0);
    w.qd_ref.fill(0.0);
    for mv in &w.moves {
        let u = s - mv.cfg.start;
        if u > 0.0 {
            let (e, de, _) = ramp(u, mv.cfg.duration);
            let om = std::f64::consts::TAU * mv.cfg.frequency;
            let (wave, dwave) = ((om * u).sin(), om * (om * u).cos());
            w.q_ref[mv.joint] += e * (mv.cfg.offset + mv.cfg.amplitude * wave);
            w.qd_ref[mv.joint] += de * (mv.cfg.offset + mv.cfg.amplitude * wave) + e * mv.cfg.amplitude * dwave;
        }
    }
    for (start, duration, dq) in &w.hands {
        if s > *start {
            let (e, de, _) = ramp(s - start, *duration);
            w.q_ref.axpy(e, dq, 1.0);
            w.qd_ref.axpy(de, dq, 1.0);
        }
    }
}

/// The model's quantities of (2.14) at this state: M, h, g; the active contact set's sole
/// Jacobians, `J̇ν` and contact poses.
pub(super) fn model_quantities(w: &mut Work) -> Result<(), ControlError> {
    let nv = w.m.nrows();
    w.rm.mass_matrix(&mut w.m)?;
    w.rm.bias_forces(&mut w.h)?;
    w.rm.gravity_forces(&mut w.g)?;
    let set = &mut w.sets[w.active];
    for (k, &sole) in set.sole_frames.iter().enumerate() {
        w.rm.frame_jacobian(sole, &mut w.jk)?;
        set.jc.view_mut((6 * k, 0), (6, nv)).copy_from(&w.jk);
        let jd = w.rm.frame_bias_acceleration(sole)?;
        set.jdnu.rows_mut(6 * k, 6).copy_from(&jd);
        let x = w.rm.frame_pose(sole)?;
        let cp = set.patches[k].world_pose(&x);
        set.poses[k] = ContactPose { rot: cp.rot, pos: cp.pos };
    }
    Ok(())
}

/// The CoM reference at `s` (position, velocity, acceleration): the sinusoid about the
/// start, plus the shift towards a foot, whose posture joins `q_r`; and the bumpless switch:
/// the offset `q − q_r` at the contact switch (the leaving leg, with model error not where
/// `q_r` says) fades out of `q_r` over a second instead of jumping in with the new postural
/// stiffness.
pub(super) fn com_reference(w: &mut Work, c: &BalancingConfig, s: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
    let om = std::f64::consts::TAU * c.com_frequency;
    let amp = Vector3::from(c.com_amplitude);
    let u = s - c.com_start;
    let (mut x_r, mut xd_r, mut xdd_r) = if om > 0.0 && u > 0.0 {
        // e(u) A sin(ω u), e the ramp's envelope, u the time since the sinusoid's start.
        let (e, de, dde) = ramp(u, c.com_ramp);
        let (sn, cs) = (om * u).sin_cos();
        let (y, dy, ddy) = (sn, om * cs, -om * om * sn);
        (w.com0 + amp * (e * y), amp * (de * y + e * dy), amp * (dde * y + 2.0 * de * dy + e * ddy))
    } else {
        (w.com0, Vector3::zeros(), Vector3::zeros())
    };
    if let Some(sh) = &c.com_shift {
        if s > sh.start {
            let (e, de, dde) = ramp(s - sh.start, sh.duration);
            w.q_ref.axpy(e, &w.shift_posture, 1.0);
            w.qd_ref.axpy(de, &w.shift_posture, 1.0);
            x_r += w.com_shift * e;
            xd_r += w.com_shift * de;
            xdd_r += w.com_shift * dde;
        }
    }
    if let Some(t_switch) = w.switched_at {
        if t_switch == s {
            w.switch_offset.copy_from(&w.q);
            w.switch_offset -= &w.q_ref;
        }
        let (e, de, _) = ramp(s - t_switch, 1.0);
        w.q_ref.axpy(1.0 - e, &w.switch_offset, 1.0);
        w.qd_ref.axpy(-de, &w.switch_offset, 1.0);
    }
    (x_r, xd_r, xdd_r)
}

/// The momentum rate the contacts must produce, `Ḣ^d − m g`: (6.5) with (6.6)'s linear
/// part, `m ẍ_r − K_i m (x_G − x_r) − K_p m (ẋ_G − ẋ_r)`, and the angular part
/// `−K_ω L_G − K_i^h ∫L_G` ((8.2a); `∫L_G` integrated, or (8.5)'s `J̄_G (q − q_r)`).
pub(super) fn momentum_rate(
    w: &mut Work,
    c: &BalancingConfig,
    t: Time,
    (com, hmom): (&Vector3<f64>, &Vector6<f64>),
    (x_r, xd_r, xdd_r): (Vector3<f64>, Vector3<f64>, Vector3<f64>),
) -> Vector6<f64> {
    let n = w.q.len();
    let m = w.mass;
    let v_g = hmom.fixed_rows::<3>(0) / m;
    let lin = (xdd_r - (com - x_r) * c.k_com_position - (v_g - xd_r) * c.k_com_velocity) * m;
    let dt = w.last_t.map(|l| (t.0 - l).max(0.0)).unwrap_or(0.0);
    w.last_t = Some(t.0);
    let l_g = hmom.fixed_rows::<3>(3).into_owned();
    match c.angular_integral {
        AngularIntegral::Integrated => w.angular_integral += l_g * dt,
        AngularIntegral::Approximated => {
            for r in 0..3 {
                w.angular_integral[r] = (0..n).map(|k| w.jg_bar[(r, k)] * (w.q[k] - w.q_ref[k])).sum();
            }
        }
    }
    let ang = -l_g * c.k_angular - w.angular_integral * c.k_angular_integral;
    let g = w.rm.model().gravity;
    Vector6::new(lin.x - m * g.x, lin.y - m * g.y, lin.z - m * g.z, ang.x, ang.y, ang.z)
}

/// (6.17) as an affine map of the contact wrenches, `τ = A f + b`:
/// `τ = Λ† [J M⁻¹ (h − Jᵀ f) − J̇ν] + N_Λ (ĝ_j − Ĵ_jᵀ f + postural)`, `Λ = J M⁻¹ B`, with the
/// chosen pseudo-inverse ([`Projector`]) and the postural task of (6.12) or (8.2b)-(8.2c);
/// `A` for wrenches in the patches' frames (what the QP solves for).
pub(super) fn torque_map(w: &mut Work, c: &BalancingConfig) -> Result<(), ControlError> {
    let nv = w.m.nrows();
    let n = w.q.len();
    let set = &mut w.sets[w.active];
    let nc = set.jc.nrows();
    // M = L Lᵀ; Y = M⁻¹ Jᵀ; Λ = J M⁻¹ B = (Y's joint rows)ᵀ; S = Λ Λᵀ.
    w.l.copy_from(&w.m);
    cholesky(&mut w.l, nv).map_err(comp)?;
    for i in 0..nc {
        for r in 0..nv {
            w.scratch[r] = set.jc[(i, r)];
        }
        chol_solve(&w.l, nv, &mut w.scratch.as_mut_slice()[..nv]);
        for r in 0..nv {
            set.y[(r, i)] = w.scratch[r];
        }
    }
    set.lam.tr_copy_from(&set.y.rows(6, n));
    // M_b⁻¹ [M_bj  J_bᵀ]: the decoupling of Lemma 7.1, for ĝ_j, Ĵ_j and M̄_j.
    let mb = w.m.fixed_view::<6, 6>(0, 0).into_owned();
    let mb_chol = mb.cholesky().ok_or_else(|| comp("the base block of M is not positive definite"))?;
    for k in 0..n + nc {
        let col = if k < n {
            w.m.fixed_view::<6, 1>(0, 6 + k).into_owned()
        } else {
            set.jc.fixed_view::<1, 6>(k - n, 0).transpose()
        };
        set.mb_inv.fixed_view_mut::<6, 1>(0, k).copy_from(&mb_chol.solve(&col));
    }
    // Ĵ_jᵀ = J_jᵀ − M_jb M_b⁻¹ J_bᵀ.
    set.jhat_t.tr_copy_from(&set.jc.columns(6, n));
    set.jhat_t.gemm_tr(-1.0, &w.m.view((0, 6), (6, n)), &set.mb_inv.columns(n, nc), 1.0);
    // The pseudo-inverse Λ† = Lᵀ S⁻¹ with S = Λ Lᵀ: the least-norm one (L = Λ), or the
    // least M̄_j⁻¹-weighted one (L = Λ M̄_j = Ĵ_j, S = Ĵ_j M̄_j⁻¹ Ĵ_jᵀ).
    match c.projector {
        Projector::MinimumNorm => {
            set.lt.copy_from(&set.lam);
            set.s.gemm_tr(1.0, &set.y.rows(6, n), &set.y.rows(6, n), 0.0);
        }
        Projector::Inertia => {
            set.lt.tr_copy_from(&set.jhat_t);
            set.s.gemm_tr(1.0, &set.y.rows(6, n), &set.jhat_t, 0.0);
        }
    }
    cholesky(&mut set.s, nc).map_err(comp)?;
    // b: (6.17) at f = 0. Λ† [J M⁻¹ h − J̇ν] = Lᵀ S⁻¹ [Yᵀ h − J̇ν].
    set.rhs.copy_from(&set.jdnu);
    set.rhs.gemv_tr(1.0, &set.y, &w.h, -1.0);
    chol_solve(&set.s, nc, set.rhs.as_mut_slice());
    w.b.gemv_tr(1.0, &set.lt, &set.rhs, 0.0);
    // φ(0) = ĝ_j − postural feedback, ĝ_j = g_j − M_jb M_b⁻¹ g_b (zero up to round-off:
    // gravity acts on the CoM only, (7.11c), but the model's g is used as it is).
    let gb = mb_chol.solve(&w.g.fixed_rows::<6>(0).into_owned());
    for k in 0..n {
        let mbj_t: f64 = (0..6).map(|r| w.m[(r, 6 + k)] * gb[r]).sum();
        w.phi[k] = w.g[6 + k] - mbj_t;
    }
    match c.postural {
        Postural::Diagonal => {
            for k in 0..n {
                w.phi[k] -= w.kd[k] * (w.qd[k] - w.qd_ref[k]) + w.kp[k] * (w.q[k] - w.q_ref[k]);
            }
        }
        Postural::Projected => {
            // φ −= N_Λ v, v = K̄_p N_Λ M̄_j (q − q_r) + K̄_d N_Λ M̄_j (q̇ − q̇_r).
            // M̄_j x = M_jj x − M_jbᵀ (M_b⁻¹ M_bj x), with M_b⁻¹ M_bj already in mb_inv.
            for k in 0..n {
                w.scratch[k] = w.q[k] - w.q_ref[k];
            }
            mbar_times(&w.m, &set.mb_inv, &w.scratch.rows(0, n), &mut w.post);
            project_nullspace(set, &mut w.post);
            for k in 0..n {
                w.scratch[k] = w.qd[k] - w.qd_ref[k];
            }
            mbar_times(&w.m, &set.mb_inv, &w.scratch.rows(0, n), &mut w.post_d);
            project_nullspace(set, &mut w.post_d);
            for k in 0..n {
                w.post[k] = c.kbar_p * w.post[k] + c.kbar_d * w.post_d[k];
            }
            project_nullspace(set, &mut w.post);
            w.phi -= &w.post;
        }
    }
    // b += N_Λ φ(0) = φ − Lᵀ S⁻¹ Λ φ.
    set.rhs.gemv(1.0, &set.lam, &w.phi, 0.0);
    chol_solve(&set.s, nc, set.rhs.as_mut_slice());
    w.b += &w.phi;
    w.b.gemv_tr(-1.0, &set.lt, &set.rhs, 1.0);
    // A = −Λ† (J M⁻¹ Jᵀ) − N_Λ Ĵ_jᵀ with N_Λ = 1 − Lᵀ S⁻¹ Λ,
    // i.e. A = Lᵀ S⁻¹ (Λ Ĵ_jᵀ − J M⁻¹ Jᵀ) − Ĵ_jᵀ.
    // (gemm_tr, not gemm: nalgebra's gemm packs through a heap buffer at these sizes.)
    set.w_nc.gemm_tr(1.0, &set.y.rows(6, n), &set.jhat_t, 0.0);
    set.jc_t.tr_copy_from(&set.jc);
    set.w_nc.gemm_tr(-1.0, &set.jc_t, &set.y, 1.0);
    for col in 0..nc {
        chol_solve(&set.s, nc, set.w_nc.column_mut(col).as_mut_slice());
    }
    set.a.copy_from(&set.jhat_t);
    set.a.gemm_tr(1.0, &set.lt, &set.w_nc, -1.0);
    // The wrenches the QP solves for are in the patches' frames: f_sole = T f_contact with
    // T = [R 0; S(p_c − p_sole) R  R] per contact.
    for k in 0..set.sole_frames.len() {
        let p = set.poses[k];
        let x = w.rm.frame_pose(set.sole_frames[k])?;
        let sr = wbi::spatial::skew(&(p.pos - x.pos)) * p.rot;
        for row in 0..n {
            for j in 0..3 {
                let (mut force, mut torque) = (0.0, 0.0);
                for i in 0..3 {
                    force += set.a[(row, 6 * k + i)] * p.rot[(i, j)] + set.a[(row, 6 * k + 3 + i)] * sr[(i, j)];
                    torque += set.a[(row, 6 * k + 3 + i)] * p.rot[(i, j)];
                }
                set.a_contact[(row, 6 * k + j)] = force;
                set.a_contact[(row, 6 * k + 3 + j)] = torque;
            }
        }
    }
    // The thesis's smoothing coefficient on the leaving foot's Jacobian rows: with Λ's rows
    // scaled by C, Λ_C† C = Λ† and N_Λ is unchanged, so (6.17) is (6.17) with that foot's
    // wrench times c.
    if let (Some((cf, true)), Some((k, _)), 0) = (w.smoothing, w.lift, w.active) {
        set.a_contact.columns_mut(6 * k, 6).scale_mut(cf);
    }
    Ok(())
}

/// Ch. 7's weights of the wrench QP: each contact's torques weighted by its load (a lightly
/// loaded foot keeps its CoP near the centre), and a foot being unloaded made expensive.
pub(super) fn wrench_weights(w: &mut Work, c: &BalancingConfig) -> Result<(), ControlError> {
    let set = &mut w.sets[w.active];
    let transfer = match w.lift {
        Some((k, e)) if w.active == 0 && e > 0.0 && w.smoothing.is_none() => {
            Some((k, 1.0 / (1.0 - e).max(1e-3).powi(2)))
        }
        _ => None,
    };
    if !(c.cop_weighting || transfer.is_some()) {
        return Ok(());
    }
    let g = w.rm.model().gravity;
    let nominal = w.mass * g.norm() / set.patches.len() as f64;
    for k in 0..set.patches.len() {
        let cop = if c.cop_weighting {
            // At most 16 times: the weights follow the last solution, and a foot
            // near zero load would otherwise flip them from tick to tick.
            // Low-passed (a fifth of the way per tick): the weights do not follow a
            // single tick's solution.
            let last = set.qp.wrenches()[k][2];
            let fz_f = &mut set.fz_filtered[k];
            *fz_f = if fz_f.is_nan() { last } else { *fz_f + 0.2 * (last - *fz_f) };
            let fz = fz_f.max(0.25 * nominal);
            (nominal / fz).powi(2)
        } else {
            1.0
        };
        let leaving = match transfer {
            Some((j, scale)) if j == k => scale,
            _ => 1.0,
        };
        let (fw, fn_, tw) =
            (c.force_weight * leaving, c.normal_force_weight * leaving, c.torque_weight * cop * leaving);
        set.qp.set_weights(k, [fw, fw, fn_, tw, tw, tw]).map_err(comp)?;
    }
    Ok(())
}

/// The contact wrenches: among those that meet `rate` (inside the friction pyramids and the
/// feet, with `inequalities`), the least weighted norm (6.16) or the least torque norm of the
/// map `τ = A f + b` ((6.24)).
pub(super) fn contact_wrenches(
    w: &mut Work,
    c: &BalancingConfig,
    com: &Vector3<f64>,
    rate: &Vector6<f64>,
) -> Result<WrenchStatus, ControlError> {
    let set = &mut w.sets[w.active];
    let objective = match c.force_choice {
        ForceChoice::MinWrenchNorm => Objective::MinWrenchNorm,
        ForceChoice::MinTorqueNorm => {
            set.hessian.gemm_tr(1.0, &set.a_contact, &set.a_contact, 0.0);
            set.linear.gemv_tr(1.0, &set.a_contact, &w.b, 0.0);
            Objective::Quadratic {
                hessian: &set.hessian,
                linear: &set.linear,
                regularization: c.torque_norm_regularization,
            }
        }
    };
    let mut status = set.qp.solve_with(&set.poses, com, rate, &objective, c.inequalities).map_err(comp)?;
    let n_active = set.patches.len();
    w.wrenches[..n_active].copy_from_slice(set.qp.wrenches());
    // The transfer's blend c f_all + (1 − c) f_rest (LoadTransfer::JacobianSmoothing).
    if let (Some((cf, _)), Some((leaving, _)), 0) = (w.smoothing, w.lift, w.active) {
        let (all, rest) = w.sets.split_at_mut(1);
        let rest = &mut rest[0];
        for (j, &m) in rest.members.iter().enumerate() {
            rest.poses[j] = all[0].poses[m];
        }
        let r = rest.qp.solve_with(&rest.poses, com, rate, &Objective::MinWrenchNorm, c.inequalities).map_err(comp)?;
        if let WrenchStatus::Relaxed { residual } = r {
            let before = if let WrenchStatus::Relaxed { residual } = status { residual } else { 0.0 };
            status = WrenchStatus::Relaxed { residual: before.max(residual) };
        }
        w.wrenches[leaving] *= cf;
        for (j, &m) in rest.members.iter().enumerate() {
            w.wrenches[m] = w.wrenches[m] * cf + rest.qp.wrenches()[j] * (1.0 - cf);
        }
    }
    Ok(status)
}

/// What the step computed, for the status.
pub(super) fn status(
    w: &Work,
    (com, hmom): (Vector3<f64>, Vector6<f64>),
    (x_r, xd_r): (Vector3<f64>, Vector3<f64>),
    wrenches: WrenchStatus,
) -> BalancingStatus {
    BalancingStatus {
        com,
        com_ref: x_r,
        com_ref_velocity: xd_r,
        momentum: hmom,
        posture_error: w.q.iter().zip(w.q_ref.iter()).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt(),
        relaxed: match wrenches {
            WrenchStatus::Solved => None,
            WrenchStatus::Relaxed { residual } => Some(residual),
        },
    }
}

/// The torques `τ = A f + b` of the QP's wrenches, into `tau_out` (an error, and nothing
/// out, if one is not finite).
pub(super) fn torques(w: &mut Work) -> Result<(), ControlError> {
    let set = &mut w.sets[w.active];
    for k in 0..set.sole_frames.len() {
        set.f.rows_mut(6 * k, 6).copy_from(&w.wrenches[k]);
    }
    // The command-only reading: the objective saw the unscaled map, the torques sent see c.
    if let (Some((cf, false)), Some((k, _)), 0) = (w.smoothing, w.lift, w.active) {
        set.f.rows_mut(6 * k, 6).scale_mut(cf);
    }
    w.tau.copy_from(&w.b);
    w.tau.gemv(1.0, &set.a_contact, &set.f, 1.0);
    if w.tau.iter().any(|v| !v.is_finite()) {
        return Err(comp("non-finite torques (nothing sent)"));
    }
    w.tau_out.copy_from_slice(w.tau.as_slice());
    Ok(())
}

/// The workspace of a configured controller (see [`Work`]): sized for `model`, at the posture
/// `q`.
#[allow(clippy::too_many_arguments)]
pub(super) fn work(
    model: Model,
    q: DVector<f64>,
    (kp, kd): (DVector<f64>, DVector<f64>),
    sets: Vec<ContactSet>,
    lift: Option<(usize, f64)>,
    moves: Vec<Move>,
) -> Work {
    let (n, nv) = (model.n_joints(), model.nv());
    let nc_max = sets[0].jc.nrows();
    let mass = model.total_mass();
    Work {
        st: wbi::dynamics::State::zeros(&model),
        rm: wbi::RobotModel::new(model),
        qd: DVector::zeros(n),
        q_ref: q.clone(),
        q0: q.clone(),
        qd_ref: DVector::zeros(n),
        q,
        kp,
        kd,
        m: DMatrix::zeros(nv, nv),
        l: DMatrix::zeros(nv, nv),
        h: DVector::zeros(nv),
        g: DVector::zeros(nv),
        jk: DMatrix::zeros(6, nv),
        scratch: DVector::zeros(nv.max(nc_max)),
        phi: DVector::zeros(n),
        b: DVector::zeros(n),
        tau: DVector::zeros(n),
        tau_out: vec![0.0; n],
        sets,
        active: 0,
        lift,
        smoothing: None,
        wrenches: vec![Vector6::zeros(); nc_max / 6],
        com_shift: Vector3::zeros(),
        shift_posture: DVector::zeros(n),
        moves,
        hands: Vec::new(),
        switched_at: None,
        switch_offset: DVector::zeros(n),
        com0: Vector3::zeros(),
        t0: None,
        last_t: None,
        angular_integral: Vector3::zeros(),
        jg_bar: DMatrix::zeros(3, n),
        post: DVector::zeros(n),
        post_d: DVector::zeros(n),
        mass,
    }
}
