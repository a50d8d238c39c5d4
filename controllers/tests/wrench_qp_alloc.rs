//! Allocations per solve of the persistent wrench QP, counted. The hot-path rule is none; our
//! updates allocate nothing, and clarabel 0.11's solve makes one allocation per call of its
//! own (its timing bookkeeping, measured 2026-12-15). The bound keeps it at that.

use controllers::contact::{ContactPatch, Friction};
use controllers::wrench_qp::{ContactPose, WrenchQp};
use nalgebra::{Matrix3, Vector3, Vector6};
use wbi::spatial::Se3;

#[global_allocator]
static ALLOC: test_support::alloc::Counting = test_support::alloc::Counting;

#[test]
fn allocations_per_solve() {
    let feet = vec![
        ContactPatch::new(0, Se3::IDENTITY, (0.0535, 0.1065), (0.031, 0.041)).unwrap(),
        ContactPatch::new(1, Se3::IDENTITY, (0.0535, 0.1065), (0.041, 0.031)).unwrap(),
    ];
    let friction = Friction { mu: 0.6, torsional: 0.01, min_normal: 0.0 };
    let mut qp = WrenchQp::new(&feet, &friction, [1.0, 1.0, 1.0, 100.0, 100.0, 100.0], 1e4).unwrap();
    let poses = [
        ContactPose { rot: Matrix3::identity(), pos: Vector3::new(0.0, 0.07, 0.0) },
        ContactPose { rot: Matrix3::identity(), pos: Vector3::new(0.0, -0.07, 0.0) },
    ];
    let rate = Vector6::new(0.0, 0.0, 320.0, 1.0, 0.0, 0.0);
    qp.solve(&poses, &Vector3::new(0.0, 0.0, 0.5), &rate).unwrap();
    let (r, n) = test_support::alloc::count(|| qp.solve(&poses, &Vector3::new(0.0, 0.01, 0.5), &rate));
    r.unwrap();
    eprintln!("allocations in one persistent solve: {n}");
    assert!(n <= 1, "{n} allocations per solve");
}
