//! Per-call speed of the algorithms on the 23-DoF floating-base iCub (iCubGazeboV2_5):
//! `cargo bench -p wbi --bench dynamics`. Needs the model (`pip install icub-models`, or
//! `ICUB_URDF=...`); prints why and does nothing otherwise.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use nalgebra::{DVector, Vector3};
use wbi::dynamics::{self, Data, State};
use wbi::spatial::{axis_angle, Se3};
use wbi::{Model, ModelOptions};

fn bench(c: &mut Criterion) {
    let path = match wbi::icub::find_model(None, "iCubGazeboV2_5") {
        Ok(p) => p,
        Err(e) => {
            eprintln!("skipping wbi benchmarks: {e}");
            return;
        }
    };
    let model =
        Model::from_urdf_file(&path, &ModelOptions { joints: Some(&wbi::icub::THESIS_JOINTS), ..Default::default() })
            .unwrap();
    let mut d = Data::new(&model);
    let st = State {
        base: Se3::new(axis_angle(&Vector3::new(0.3, 0.5, 0.8).normalize(), 0.7), Vector3::new(0.1, -0.2, 0.6)),
        joint_pos: DVector::from_fn(model.n_joints(), |i, _| 0.1 * i as f64 - 1.0),
        nu: DVector::from_fn(model.nv(), |i, _| 0.05 * i as f64 - 0.5),
    };
    let acc = DVector::from_fn(model.nv(), |i, _| 0.03 * i as f64);
    let sole = model.frame("l_sole").unwrap();
    c.bench_function("rnea", |b| b.iter(|| dynamics::rnea(&model, &mut d, black_box(&st), &acc, None).unwrap()));
    c.bench_function("crba", |b| b.iter(|| dynamics::crba(&model, &mut d, black_box(&st)).unwrap()));
    c.bench_function("fk_all", |b| {
        b.iter(|| {
            dynamics::forward_kinematics(&model, &mut d, black_box(&st)).unwrap();
            dynamics::frame_placements(&model, &mut d);
            black_box(&d.omf);
        })
    });
    c.bench_function("jacobian_with_fk", |b| {
        b.iter(|| dynamics::frame_jacobian_with_kinematics(&model, &mut d, black_box(&st), sole).unwrap())
    });
    dynamics::forward_kinematics(&model, &mut d, &st).unwrap();
    c.bench_function("jacobian", |b| {
        b.iter(|| dynamics::frame_jacobian(&model, &mut d, black_box(&st), sole).unwrap())
    });
    c.bench_function("com_jacobian", |b| {
        b.iter(|| dynamics::com_and_jacobian(&model, &mut d, black_box(&st)).unwrap())
    });
    c.bench_function("cmm", |b| {
        b.iter(|| dynamics::centroidal_momentum_matrix(&model, &mut d, black_box(&st)).unwrap())
    });
    dynamics::rnea(&model, &mut d, &st, &acc, None).unwrap();
    let tau = d.tau.clone();
    c.bench_function("aba", |b| b.iter(|| dynamics::aba(&model, &mut d, black_box(&st), &tau).unwrap()));
}

criterion_group!(benches, bench);
criterion_main!(benches);
