//! The contact-wrench QP: the minimum-norm wrenches of a momentum rate, inside the friction
//! pyramids and the feet; persistent updates answer as fresh solvers; an infeasible demand is
//! relaxed to the nearest physical wrenches, never NaN.

use controllers::contact::{constraint_rows, ContactPatch, Friction, ROWS_PER_CONTACT};
use controllers::wrench_qp::{ContactPose, Objective, WrenchQp, WrenchStatus};
use nalgebra::{DMatrix, DVector, Matrix3, Vector3, Vector6};
use wbi::spatial::{axis_angle, skew, Se3};

const FRICTION: Friction = Friction { mu: 0.6, torsional: 0.01, min_normal: 0.0 };
const WEIGHTS: [f64; 6] = [1.0, 1.0, 1.0, 100.0, 100.0, 100.0];
const MG: f64 = 33.0 * 9.81;

/// Two iCub-like feet, 14 cm apart, their patches asymmetric about the sole frames.
fn feet() -> Vec<ContactPatch> {
    vec![
        ContactPatch::new(0, Se3::IDENTITY, (0.0535, 0.1065), (0.031, 0.041)).unwrap(),
        ContactPatch::new(1, Se3::IDENTITY, (0.0535, 0.1065), (0.041, 0.031)).unwrap(),
    ]
}

fn poses(rot: Matrix3<f64>) -> Vec<ContactPose> {
    vec![
        ContactPose { rot, pos: Vector3::new(0.0, 0.07, 0.0) },
        ContactPose { rot, pos: Vector3::new(0.0, -0.07, 0.0) },
    ]
}

/// X = [X_1 X_2] and the largest violation of every inequality.
fn check(qp: &WrenchQp, poses: &[ContactPose], com: &Vector3<f64>) -> (DMatrix<f64>, f64) {
    let n = poses.len();
    let mut x = DMatrix::zeros(6, 6 * n);
    let mut worst: f64 = f64::NEG_INFINITY;
    for (k, p) in poses.iter().enumerate() {
        x.view_mut((0, 6 * k), (3, 3)).copy_from(&p.rot);
        x.view_mut((3, 6 * k + 3), (3, 3)).copy_from(&p.rot);
        x.view_mut((3, 6 * k), (3, 3)).copy_from(&(skew(&(p.pos - com)) * p.rot));
        let (mut g, mut h) = ([[0.0; 6]; ROWS_PER_CONTACT], [0.0; ROWS_PER_CONTACT]);
        constraint_rows(&feet()[k], &FRICTION, &mut g, &mut h);
        let f = qp.wrenches()[k];
        for r in 0..ROWS_PER_CONTACT {
            worst = worst.max((0..6).map(|c| g[r][c] * f[c]).sum::<f64>() - h[r]);
        }
    }
    (x, worst)
}

fn stacked(qp: &WrenchQp) -> DVector<f64> {
    DVector::from_iterator(12, qp.wrenches().iter().flat_map(|f| f.iter().copied()))
}

#[test]
fn standing_still_each_foot_carries_half_the_weight() {
    let mut qp = WrenchQp::new(&feet(), &FRICTION, WEIGHTS, 1e4).unwrap();
    let com = Vector3::new(0.0, 0.0, 0.5);
    let rate = Vector6::new(0.0, 0.0, MG, 0.0, 0.0, 0.0);
    let p = poses(Matrix3::identity());
    assert_eq!(qp.solve(&p, &com, &rate).unwrap(), WrenchStatus::Solved);
    for f in qp.wrenches() {
        assert!((f[2] - MG / 2.0).abs() < 1e-5 * MG, "{f}");
        assert!(f.fixed_rows::<2>(0).norm() < 1e-5 * MG && f.fixed_rows::<3>(3).norm() < 1e-5 * MG, "{f}");
    }
}

#[test]
fn with_the_constraints_inactive_it_is_the_weighted_minimum_norm_solution() {
    let mut qp = WrenchQp::new(&feet(), &FRICTION, WEIGHTS, 1e4).unwrap();
    let com = Vector3::new(0.01, -0.02, 0.5);
    let rate = Vector6::new(5.0, -3.0, MG + 20.0, 1.0, 0.5, -0.2);
    let p = poses(axis_angle(&Vector3::z(), 0.3));
    assert_eq!(qp.solve(&p, &com, &rate).unwrap(), WrenchStatus::Solved);
    let (x, worst) = check(&qp, &p, &com);
    assert!(worst < 0.0, "every constraint inactive: {worst}");
    // f = W⁻¹ Xᵀ (X W⁻¹ Xᵀ)⁻¹ b
    let winv = DMatrix::from_diagonal(&DVector::from_fn(12, |i, _| 1.0 / WEIGHTS[i % 6]));
    let b = DVector::from_column_slice(rate.as_slice());
    let f = &winv * x.transpose() * (&x * &winv * x.transpose()).try_inverse().unwrap() * b;
    let got = stacked(&qp);
    eprintln!("against the closed form: {:e} N", (&got - &f).amax());
    assert!((&got - &f).amax() < 1e-6 * MG, "{got} vs {f}");
}

#[test]
fn a_demand_beyond_the_closed_form_s_reach_is_met_on_the_constraints() {
    // A roll rate, which minimum norm (torques weighted heavily) meets by unloading the right
    // foot to about 76 N. With a margin of 100 N on each foot's normal force (feasible up to
    // ~159 N, with the CoPs at the feet's outer edges), the QP meets the demand with the right
    // foot at its margin.
    let weights = [1.0, 1.0, 1.0, 1e4, 1e4, 1e4];
    let com = Vector3::new(0.0, 0.0, 0.5);
    let rate = Vector6::new(0.0, 0.0, MG, 12.0, 0.0, 0.0);
    let p = poses(Matrix3::identity());
    let mut free = WrenchQp::new(&feet(), &FRICTION, weights, 1e4).unwrap();
    assert_eq!(free.solve(&p, &com, &rate).unwrap(), WrenchStatus::Solved);
    let unloaded = free.wrenches()[1][2];
    assert!(unloaded < 90.0, "minimum norm unloads the right foot: {unloaded} N");
    let friction = Friction { min_normal: 100.0, ..FRICTION };
    let mut qp = WrenchQp::new(&feet(), &friction, weights, 1e4).unwrap();
    assert_eq!(qp.solve(&p, &com, &rate).unwrap(), WrenchStatus::Solved);
    let right = qp.wrenches()[1];
    assert!((right[2] - 100.0).abs() < 1e-4, "the right foot at its margin: {right}");
    let (x, _) = check(&qp, &p, &com);
    let err = (&x * stacked(&qp) - DVector::from_column_slice(rate.as_slice())).amax();
    assert!(err < 1e-6 * MG, "the demand is met: {err}");
    assert!(qp.wrenches().iter().all(|f| f[2] >= 100.0 - 1e-6));
}

#[test]
fn an_infeasible_demand_gives_the_nearest_physical_wrenches() {
    // Tipping faster than the feet can resist (the CoP would have to leave both feet).
    let mut qp = WrenchQp::new(&feet(), &FRICTION, WEIGHTS, 1e4).unwrap();
    let com = Vector3::new(0.0, 0.0, 0.5);
    let rate = Vector6::new(0.0, 0.0, MG, 0.0, -200.0, 0.0);
    let p = poses(Matrix3::identity());
    let status = qp.solve(&p, &com, &rate).unwrap();
    let WrenchStatus::Relaxed { residual } = status else { panic!("{status:?}") };
    let (_, worst) = check(&qp, &p, &com);
    eprintln!("relaxed: {residual:.2} of the rate unmet; constraints within {worst:e}");
    assert!(qp.wrenches().iter().all(|f| f.iter().all(|v| v.is_finite())));
    assert!(worst < 1e-6 * MG, "the wrenches stay physical: {worst}");
    // The front edges carry it all: each CoP at the toes (x = 0.1065).
    for f in qp.wrenches() {
        let cop = controllers::contact::centre_of_pressure(f).unwrap();
        assert!((cop.0 - 0.1065).abs() < 1e-4, "{cop:?}");
    }
    assert!(residual > 100.0 && residual < 200.0, "{residual}");
    // And the next feasible tick is solved again.
    let ok = Vector6::new(0.0, 0.0, MG, 0.0, 0.0, 0.0);
    assert_eq!(qp.solve(&p, &com, &ok).unwrap(), WrenchStatus::Solved);
}

#[test]
fn updated_in_place_it_answers_as_a_fresh_solver() {
    let mut persistent = WrenchQp::new(&feet(), &FRICTION, WEIGHTS, 1e4).unwrap();
    let mut s: u64 = 9;
    let mut next = || {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((s >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    };
    let mut worst: f64 = 0.0;
    for _ in 0..30 {
        let com = Vector3::new(0.03 * next(), 0.05 * next(), 0.5 + 0.05 * next());
        let rate = Vector6::new(20.0 * next(), 20.0 * next(), MG + 50.0 * next(), 5.0 * next(), 5.0 * next(), next());
        let p = poses(axis_angle(&Vector3::new(next(), next(), 5.0).normalize(), 0.1 * next()));
        let a = persistent.solve(&p, &com, &rate).unwrap();
        let mut fresh = WrenchQp::new(&feet(), &FRICTION, WEIGHTS, 1e4).unwrap();
        let b = fresh.solve(&p, &com, &rate).unwrap();
        assert_eq!(std::mem::discriminant(&a), std::mem::discriminant(&b));
        worst = worst.max((stacked(&persistent) - stacked(&fresh)).amax());
    }
    eprintln!("persistent against fresh: {worst:e} N");
    assert!(worst < 1e-6 * MG, "{worst}");
}

#[test]
fn bad_input_is_an_error_not_nan() {
    let mut qp = WrenchQp::new(&feet(), &FRICTION, WEIGHTS, 1e4).unwrap();
    let com = Vector3::new(0.0, 0.0, 0.5);
    let p = poses(Matrix3::identity());
    assert!(qp.solve(&p, &com, &Vector6::new(f64::NAN, 0.0, MG, 0.0, 0.0, 0.0)).is_err());
    assert!(qp.solve(&p[..1], &com, &Vector6::zeros()).is_err());
    assert!(qp.solve(&p, &Vector3::new(f64::INFINITY, 0.0, 0.0), &Vector6::zeros()).is_err());
    assert!(WrenchQp::new(&[], &FRICTION, WEIGHTS, 1e4).is_err());
    assert!(WrenchQp::new(&feet(), &FRICTION, [0.0; 6], 1e4).is_err());
    assert!(WrenchQp::new(&feet(), &Friction { mu: -1.0, ..FRICTION }, WEIGHTS, 1e4).is_err());
}

/// A deterministic pseudo-random number in [−1, 1).
fn lcg(s: &mut u64) -> f64 {
    *s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    ((*s >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
}

#[test]
fn a_quadratic_objective_is_optimal_in_closed_form_and_in_the_qp() {
    // ε = 1e-3 (the controller's default) and ε = 0 (the exact least torque norm, (6.24)).
    for eps in [1e-3, 0.0] {
        quadratic_objective_is_optimal(eps);
    }
}

fn quadratic_objective_is_optimal(eps: f64) {
    // τ = A f + b with a random A (23 × 12) and b, as the balancing controller's least
    // torque norm: Q = AᵀA, c = Aᵀb.
    let mut seed = 7u64;
    let a = DMatrix::from_fn(23, 12, |_, _| 0.3 * lcg(&mut seed));
    let b = DVector::from_fn(23, |_, _| 5.0 * lcg(&mut seed));
    let (q, c) = (a.transpose() * &a, a.transpose() * &b);
    let objective = Objective::Quadratic { hessian: &q, linear: &c, regularization: eps };
    let p = poses(Matrix3::identity());
    let com = Vector3::new(0.0, 0.0, 0.5);
    let rate = Vector6::new(2.0, -1.0, MG, 0.5, -0.3, 0.1);
    let mut qp = WrenchQp::new(&feet(), &FRICTION, WEIGHTS, 1e4).unwrap();
    // Without the dense solver a quadratic objective is refused, with the inequalities.
    assert!(qp.solve_with(&p, &com, &rate, &objective, true).is_err());
    let mut qp = qp.with_quadratic_objective().unwrap();
    // Closed form: X f = rate, and the gradient (Q + εW) f + c is in range(Xᵀ).
    assert_eq!(qp.solve_with(&p, &com, &rate, &objective, false).unwrap(), WrenchStatus::Solved);
    let f = stacked(&qp);
    let (x, _) = check(&qp, &p, &com);
    // Measured 1.4e-13 N (rate) and 2.0e-14 (KKT, of a gradient of 137); with ε = 0, 4.7e-14.
    let rate_residual = (&x * &f - DVector::from_column_slice(rate.as_slice())).norm();
    assert!(rate_residual < 3e-13, "{rate_residual}");
    let w = DMatrix::from_diagonal(&DVector::from_fn(12, |i, _| eps * WEIGHTS[i % 6]));
    let grad = (&q + &w) * &f + &c;
    let lam = (&x * x.transpose()).cholesky().unwrap().solve(&(&x * &grad));
    let off = &grad - x.transpose() * lam;
    assert!(off.norm() < 1e-13, "ε = {eps}: KKT residual {}", off.norm());
    // Its cost is below that of the least wrench norm's wrenches, which meet the same rate.
    let cost = |f: &DVector<f64>| 0.5 * f.dot(&((&q + &w) * f)) + c.dot(f);
    let mut plain = WrenchQp::new(&feet(), &FRICTION, WEIGHTS, 1e4).unwrap();
    plain.solve_with(&p, &com, &rate, &Objective::MinWrenchNorm, false).unwrap();
    assert!(cost(&f) < cost(&stacked(&plain)), "{} {}", cost(&f), cost(&stacked(&plain)));
    // The QP with the inequalities: feasible (within the feet), and dearer than the closed
    // form, whose wrenches break some of them here (measured: the worst row at −2.3e-6, the
    // cost 15406 against 14447).
    let status = qp.solve_with(&p, &com, &rate, &objective, true).unwrap();
    assert_eq!(status, WrenchStatus::Solved);
    let fq = stacked(&qp);
    let (_, worst) = check(&qp, &p, &com);
    assert!(worst < 1e-9 * MG, "an inequality violated by {worst}");
    assert!(cost(&fq) > cost(&f), "{} {}", cost(&fq), cost(&f));
}

#[test]
fn per_contact_weights_and_normal_bounds_move_the_load() {
    // The CoM 5 cm towards foot 0 (at y = 0.07): statics loads foot 0 more.
    let p = poses(Matrix3::identity());
    let com = Vector3::new(0.0, 0.05, 0.5);
    let rate = Vector6::new(0.0, 0.0, MG, 0.0, 0.0, 0.0);
    let friction = Friction { min_normal: 20.0, ..FRICTION };
    let mut qp = WrenchQp::new(&feet(), &friction, WEIGHTS, 1e4).unwrap();
    qp.solve(&p, &com, &rate).unwrap();
    let even = qp.wrenches()[1][2];
    // Foot 1 made a hundred times dearer: its load goes to foot 0, down to its minimum.
    qp.set_weights(1, WEIGHTS.map(|w| 100.0 * w)).unwrap();
    qp.solve(&p, &com, &rate).unwrap();
    let dear = qp.wrenches()[1][2];
    eprintln!("foot 1's load: {even:.1} N, dearer {dear:.1} N");
    assert!(dear < 0.5 * even && dear >= 20.0 - 1e-3, "{even} {dear}");
    // The minimum lowered: less still.
    qp.set_min_normal(1, 0.0).unwrap();
    qp.solve(&p, &com, &rate).unwrap();
    assert!(qp.wrenches()[1][2] < dear, "{}", qp.wrenches()[1][2]);
    // Bad values are refused.
    assert!(qp.set_weights(2, WEIGHTS).is_err());
    assert!(qp.set_weights(0, [1.0, 1.0, 0.0, 1.0, 1.0, 1.0]).is_err());
    assert!(qp.set_min_normal(0, f64::NAN).is_err());
}
