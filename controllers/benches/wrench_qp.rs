//! The contact-wrench QP of two feet (12 variables, 6 equalities, 22 inequalities) solved by
//! the persistent clarabel solver, its data updated in place each call, against a fresh
//! set-up and solve of the same problem (what a solver without data updates pays):
//! `cargo bench -p controllers --bench wrench_qp`.

use controllers::contact::{ContactPatch, Friction};
use controllers::wrench_qp::{ContactPose, Objective, WrenchQp};
use criterion::{black_box, criterion_group, criterion_main, Criterion};
use nalgebra::{DMatrix, DVector, Matrix3, Vector3, Vector6};
use wbi::spatial::Se3;

fn bench(c: &mut Criterion) {
    let feet = vec![
        ContactPatch::new(0, Se3::IDENTITY, (0.0535, 0.1065), (0.031, 0.041)).unwrap(),
        ContactPatch::new(1, Se3::IDENTITY, (0.0535, 0.1065), (0.041, 0.031)).unwrap(),
    ];
    let friction = Friction { mu: 0.6, torsional: 0.01, min_normal: 0.0 };
    let weights = [1.0, 1.0, 1.0, 100.0, 100.0, 100.0];
    let poses = [
        ContactPose { rot: Matrix3::identity(), pos: Vector3::new(0.0, 0.07, 0.0) },
        ContactPose { rot: Matrix3::identity(), pos: Vector3::new(0.0, -0.07, 0.0) },
    ];
    let mg = 33.0 * 9.81;
    let mut k = 0u32;
    let mut qp = WrenchQp::new(&feet, &friction, weights, 1e4).unwrap();
    c.bench_function("wrench_qp_persistent_solve", |b| {
        b.iter(|| {
            // A CoM that moves from call to call, as on a balancing robot.
            k = k.wrapping_add(1);
            let y = 0.03 * ((k % 100) as f64 / 50.0 - 1.0);
            let rate = Vector6::new(0.0, 2.0 * y, mg, 5.0 * y, 1.0, 0.0);
            qp.solve(&poses, &Vector3::new(0.0, y, 0.5), black_box(&rate)).unwrap()
        })
    });
    // The least torque norm's objective (Q = AᵀA, c = Aᵀb for a 23 × 12 map A), through the
    // dense-P solver: what `force_choice = "min_torque_norm"` pays.
    let a = DMatrix::from_fn(23, 12, |i, j| 0.3 * (((i * 12 + j) as f64 * 0.7).sin()));
    let bv = DVector::from_fn(23, |i, _| 5.0 * ((i as f64) * 1.3).cos());
    let (hess, lin) = (a.transpose() * &a, a.transpose() * &bv);
    let mut dense = WrenchQp::new(&feet, &friction, weights, 1e4).unwrap().with_quadratic_objective().unwrap();
    c.bench_function("wrench_qp_persistent_solve_quadratic", |b| {
        b.iter(|| {
            k = k.wrapping_add(1);
            let y = 0.03 * ((k % 100) as f64 / 50.0 - 1.0);
            let rate = Vector6::new(0.0, 2.0 * y, mg, 5.0 * y, 1.0, 0.0);
            let objective = Objective::Quadratic { hessian: &hess, linear: &lin, regularization: 1e-3 };
            dense.solve_with(&poses, &Vector3::new(0.0, y, 0.5), black_box(&rate), &objective, true).unwrap()
        })
    });
    c.bench_function("wrench_qp_setup_and_solve", |b| {
        b.iter(|| {
            let mut fresh = WrenchQp::new(&feet, &friction, weights, 1e4).unwrap();
            let rate = Vector6::new(0.0, 0.0, mg, 1.0, 1.0, 0.0);
            fresh.solve(&poses, &Vector3::new(0.0, 0.01, 0.5), black_box(&rate)).unwrap()
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
