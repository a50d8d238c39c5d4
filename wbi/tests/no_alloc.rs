//! No algorithm call allocates: every buffer lives in `Data`. A counting allocator counts
//! the allocations of this test's thread between the calls' start and end.

use nalgebra::{DVector, Vector3};
use wbi::dynamics::{self, Data, State};
use wbi::spatial::{axis_angle, Se3};
use wbi::{Model, ModelOptions};

use test_support::alloc::count;

#[global_allocator]
static ALLOC: test_support::alloc::Counting = test_support::alloc::Counting;

#[test]
fn algorithms_do_not_allocate() {
    let model = Model::from_urdf_str(include_str!("data/small.urdf"), &ModelOptions::default()).unwrap();
    let mut d = Data::new(&model);
    let st = State {
        base: Se3::new(axis_angle(&Vector3::new(0.3, 0.5, 0.8).normalize(), 0.7), Vector3::new(0.1, -0.2, 0.6)),
        joint_pos: DVector::from_fn(model.n_joints(), |i, _| 0.3 * i as f64 - 0.5),
        nu: DVector::from_fn(model.nv(), |i, _| 0.2 * i as f64 - 0.5),
    };
    let acc = DVector::from_fn(model.nv(), |i, _| 0.1 * i as f64);
    let tau = DVector::from_fn(model.nv(), |i, _| 0.4 - 0.1 * i as f64);
    let frame = model.frame("sole").unwrap();
    let calls: Vec<(&str, u64)> = vec![
        ("forward_kinematics", count(|| dynamics::forward_kinematics(&model, &mut d, &st).unwrap()).1),
        ("frame_pose", count(|| dynamics::frame_pose(&model, &d, frame).unwrap()).1),
        ("frame_jacobian", count(|| dynamics::frame_jacobian(&model, &mut d, &st, frame).unwrap()).1),
        ("frame_placements", count(|| dynamics::frame_placements(&model, &mut d)).1),
        (
            "frame_jacobian_with_kinematics",
            count(|| dynamics::frame_jacobian_with_kinematics(&model, &mut d, &st, frame).unwrap()).1,
        ),
        ("frame_bias_acceleration", count(|| dynamics::frame_bias_acceleration(&model, &mut d, &st, frame).unwrap()).1),
        ("rnea", count(|| dynamics::rnea(&model, &mut d, &st, &acc, None).unwrap()).1),
        ("bias_forces", count(|| dynamics::bias_forces(&model, &mut d, &st).unwrap()).1),
        ("gravity_forces", count(|| dynamics::gravity_forces(&model, &mut d, &st).unwrap()).1),
        ("crba", count(|| dynamics::crba(&model, &mut d, &st).unwrap()).1),
        ("com_and_jacobian", count(|| dynamics::com_and_jacobian(&model, &mut d, &st).unwrap()).1),
        ("centroidal_momentum_matrix", count(|| dynamics::centroidal_momentum_matrix(&model, &mut d, &st).unwrap()).1),
        ("aba", count(|| dynamics::aba(&model, &mut d, &st, &tau).unwrap()).1),
        ("change_of_variables", count(|| dynamics::change_of_variables(&model, &mut d, &st).unwrap()).1),
    ];
    let allocating: Vec<_> = calls.iter().filter(|(_, n)| *n > 0).collect();
    assert!(allocating.is_empty(), "allocations per call: {allocating:?}");
}

#[test]
fn the_model_interface_does_not_allocate_in_any_representation() {
    use nalgebra::DMatrix;
    use wbi::interface::{RobotModel, VelocityRepresentation, WholeBodyModel};
    let model = Model::from_urdf_str(include_str!("data/small.urdf"), &ModelOptions::default()).unwrap();
    let nv = model.nv();
    let frame = model.frame("sole").unwrap();
    let mut rm = RobotModel::new(model);
    let st = State {
        base: Se3::new(axis_angle(&Vector3::new(0.3, 0.5, 0.8).normalize(), 0.7), Vector3::new(0.1, -0.2, 0.6)),
        joint_pos: DVector::from_fn(nv - 6, |i, _| 0.3 * i as f64 - 0.5),
        nu: DVector::from_fn(nv, |i, _| 0.2 * i as f64 - 0.5),
    };
    let acc = DVector::from_fn(nv, |i, _| 0.1 * i as f64);
    let wrenches = [(frame, nalgebra::Vector6::new(1.0, 2.0, 3.0, 0.1, 0.2, 0.3))];
    let (mut j, mut m, mut v, mut jc, mut cmm) = (
        DMatrix::zeros(6, nv),
        DMatrix::zeros(nv, nv),
        DVector::zeros(nv),
        DMatrix::zeros(3, nv),
        DMatrix::zeros(6, nv),
    );
    for rep in [VelocityRepresentation::Mixed, VelocityRepresentation::BodyFixed, VelocityRepresentation::Inertial] {
        rm.set_velocity_representation(rep);
        // Twice per state: the first call computes, the second answers from what is kept.
        let mut calls: Vec<(&str, u64)> = vec![("set_state", count(|| rm.set_state(&st).unwrap()).1)];
        for _ in 0..2 {
            calls.extend([
                ("frame_pose", count(|| rm.frame_pose(frame).unwrap()).1),
                ("frame_jacobian", count(|| rm.frame_jacobian(frame, &mut j).unwrap()).1),
                ("frame_bias_acceleration", count(|| rm.frame_bias_acceleration(frame).unwrap()).1),
                ("mass_matrix", count(|| rm.mass_matrix(&mut m).unwrap()).1),
                ("bias_forces", count(|| rm.bias_forces(&mut v).unwrap()).1),
                ("gravity_forces", count(|| rm.gravity_forces(&mut v).unwrap()).1),
                ("inverse_dynamics", count(|| rm.inverse_dynamics(&acc, &wrenches, &mut v).unwrap()).1),
                ("com", count(|| rm.com().unwrap()).1),
                ("com_jacobian", count(|| rm.com_jacobian(&mut jc).unwrap()).1),
                ("centroidal_momentum_matrix", count(|| rm.centroidal_momentum_matrix(&mut cmm).unwrap()).1),
                ("centroidal_momentum", count(|| rm.centroidal_momentum().unwrap()).1),
            ]);
        }
        let allocating: Vec<_> = calls.iter().filter(|(_, n)| *n > 0).collect();
        assert!(allocating.is_empty(), "{rep:?}: allocations per call: {allocating:?}");
    }
}
