//! The Whole-Body Interface in the three velocity representations: kinetic energy and frame
//! velocities do not depend on the representation, the energy balance νᵀṀν = 2νᵀ(h − g)
//! holds in each (which checks the Ḃν terms of the bias), and J̇ν equals finite differences.

use nalgebra::{DMatrix, DVector, Matrix6, Vector3, Vector6};
use wbi::dynamics::State;
use wbi::spatial::{axis_angle, skew, Se3};
use wbi::{Model, ModelOptions, RobotModel, VelocityRepresentation, WholeBodyModel};

const SMALL: &str = include_str!("data/small.urdf");

fn state() -> State {
    State {
        base: Se3::new(axis_angle(&Vector3::new(0.2, -0.7, 0.4).normalize(), 1.1), Vector3::new(0.3, -0.4, 0.8)),
        joint_pos: DVector::from_vec(vec![0.4, -0.05, 1.2]),
        nu: DVector::from_vec(vec![0.3, -0.2, 0.5, 0.7, -0.4, 0.9, 1.1, -0.3, 0.6]),
    }
}

/// B with ν_mixed = B ν_rep (base block).
fn b_of(rep: VelocityRepresentation, st: &State) -> Matrix6<f64> {
    let mut b = Matrix6::identity();
    match rep {
        VelocityRepresentation::Mixed => {}
        VelocityRepresentation::BodyFixed => {
            b.fixed_view_mut::<3, 3>(0, 0).copy_from(&st.base.rot);
            b.fixed_view_mut::<3, 3>(3, 3).copy_from(&st.base.rot);
        }
        VelocityRepresentation::Inertial => {
            b.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-skew(&st.base.pos)));
        }
    }
    b
}

/// The same motion with its base velocity expressed in `rep`.
fn in_rep(rep: VelocityRepresentation, mixed: &State) -> State {
    let mut s = mixed.clone();
    let binv = b_of(rep, mixed).try_inverse().unwrap();
    let nb = binv * mixed.nu.fixed_rows::<6>(0);
    s.nu.fixed_rows_mut::<6>(0).copy_from(&nb);
    s
}

/// Moves for time `h` with the representation-`rep` velocity held constant.
fn advance(rep: VelocityRepresentation, st: &State, h: f64) -> State {
    let mixed = b_of(rep, st) * st.nu.fixed_rows::<6>(0);
    let w = Vector3::new(mixed[3], mixed[4], mixed[5]);
    let mut s = st.clone();
    s.base = Se3::new(
        axis_angle(&w.normalize(), w.norm() * h) * st.base.rot,
        st.base.pos + Vector3::new(mixed[0], mixed[1], mixed[2]) * h,
    );
    for k in 0..3 {
        s.joint_pos[k] += st.nu[6 + k] * h;
    }
    s
}

#[test]
fn energy_and_frame_velocity_do_not_depend_on_the_representation() {
    let mut rm = RobotModel::new(Model::from_urdf_str(SMALL, &ModelOptions::default()).unwrap());
    let mixed = state();
    let nv = rm.nv();
    let frame = rm.frame_index("sole").unwrap();
    let mut m = DMatrix::zeros(nv, nv);
    let mut j = DMatrix::zeros(6, nv);
    rm.set_state(&mixed).unwrap();
    rm.mass_matrix(&mut m).unwrap();
    let ke = 0.5 * mixed.nu.dot(&(&m * &mixed.nu));
    rm.frame_jacobian(frame, &mut j).unwrap();
    let vf = &j * &mixed.nu;
    for rep in [VelocityRepresentation::BodyFixed, VelocityRepresentation::Inertial] {
        rm.set_velocity_representation(rep);
        let st = in_rep(rep, &mixed);
        rm.set_state(&st).unwrap();
        rm.mass_matrix(&mut m).unwrap();
        let ke_r = 0.5 * st.nu.dot(&(&m * &st.nu));
        assert!((ke - ke_r).abs() < 1e-12 * ke, "{rep:?}: kinetic energy {ke_r} vs {ke}");
        rm.frame_jacobian(frame, &mut j).unwrap();
        assert!((&j * &st.nu - &vf).amax() < 1e-12, "{rep:?}: frame velocity");
        let mut a = DMatrix::zeros(6, nv);
        rm.centroidal_momentum_matrix(&mut a).unwrap();
        let h = rm.centroidal_momentum().unwrap();
        assert!(((&a * &st.nu).fixed_rows::<6>(0) - h).amax() < 1e-12, "{rep:?}: A_G ν is the momentum");
    }
}

#[test]
fn energy_balance_and_jdot_nu_hold_in_every_representation() {
    let mut rm = RobotModel::new(Model::from_urdf_str(SMALL, &ModelOptions::default()).unwrap());
    let nv = rm.nv();
    let frame = rm.frame_index("l2").unwrap();
    for rep in [VelocityRepresentation::Mixed, VelocityRepresentation::BodyFixed, VelocityRepresentation::Inertial] {
        rm.set_velocity_representation(rep);
        let st = in_rep(rep, &state());
        let h = 1e-6;
        let (mut mp, mut mm) = (DMatrix::zeros(nv, nv), DMatrix::zeros(nv, nv));
        rm.set_state(&advance(rep, &st, h)).unwrap();
        rm.mass_matrix(&mut mp).unwrap();
        rm.set_state(&advance(rep, &st, -h)).unwrap();
        rm.mass_matrix(&mut mm).unwrap();
        let mdot = (mp - mm) / (2.0 * h);
        let (mut hb, mut g) = (DVector::zeros(nv), DVector::zeros(nv));
        rm.set_state(&st).unwrap();
        rm.bias_forces(&mut hb).unwrap();
        rm.gravity_forces(&mut g).unwrap();
        let lhs = st.nu.dot(&(&mdot * &st.nu));
        let rhs = 2.0 * st.nu.dot(&(hb - g));
        assert!((lhs - rhs).abs() < 1e-6 * (1.0 + lhs.abs()), "{rep:?}: ν'Ṁν = {lhs}, 2ν'Cν = {rhs}");
        let mut j = DMatrix::zeros(6, nv);
        let mut jnu = |s: &State| {
            rm.set_state(s).unwrap();
            rm.frame_jacobian(frame, &mut j).unwrap();
            &j * &st.nu
        };
        let fd = (jnu(&advance(rep, &st, h)) - jnu(&advance(rep, &st, -h))) / (2.0 * h);
        rm.set_state(&st).unwrap();
        let jd: Vector6<f64> = rm.frame_bias_acceleration(frame).unwrap();
        assert!((fd.fixed_rows::<6>(0) - jd).amax() < 1e-5 * (1.0 + jd.amax()), "{rep:?}: J̇ν {jd} vs {fd}");
    }
}

#[test]
fn inverse_dynamics_with_a_contact_wrench_balances_gravity_at_rest() {
    // A robot at rest with a frame pushing up with m·g at the CoM's vertical: the base wrench
    // vanishes only if the wrench carries the weight, which checks the wrench's frame mapping.
    let mut rm = RobotModel::new(Model::from_urdf_str(SMALL, &ModelOptions::default()).unwrap());
    let nv = rm.nv();
    let mut st = state();
    st.nu.fill(0.0);
    rm.set_state(&st).unwrap();
    let com = rm.com().unwrap();
    let frame = rm.frame_index("base").unwrap();
    let pf = rm.frame_pose(frame).unwrap().pos;
    let mg = rm.total_mass() * 9.81;
    // force up, and the torque that moves it from the CoM line to the frame origin
    let f = Vector3::new(0.0, 0.0, mg);
    let tq = (com - pf).cross(&f);
    let w = Vector6::new(f.x, f.y, f.z, tq.x, tq.y, tq.z);
    let mut tau = DVector::zeros(nv);
    rm.inverse_dynamics(&DVector::zeros(nv), &[(frame, w)], &mut tau).unwrap();
    assert!(tau.fixed_rows::<6>(0).amax() < 1e-9 * mg, "base wrench left: {}", tau.fixed_rows::<6>(0));
}

/// Every answer of one model, asked in `order` after one `set_state`, flattened by query.
fn answers(rep: VelocityRepresentation, st: &State, order: &[usize]) -> Vec<Vec<f64>> {
    let mut rm = RobotModel::new(Model::from_urdf_str(SMALL, &ModelOptions::default()).unwrap());
    rm.set_velocity_representation(rep);
    rm.set_state(st).unwrap();
    let nv = rm.nv();
    let frame = rm.frame_index("l2").unwrap();
    let acc = DVector::from_fn(nv, |i, _| 0.2 - 0.05 * i as f64);
    let push = [(rm.frame_index("sole").unwrap(), Vector6::new(3.0, -1.0, 20.0, 0.1, 0.2, -0.3))];
    let mut out = vec![Vec::new(); 9];
    for &q in order {
        let (mut m, mut v, mut j) = (DMatrix::zeros(nv, nv), DVector::zeros(nv), DMatrix::zeros(6, nv));
        out[q] = match q {
            0 => rm.frame_bias_acceleration(frame).unwrap().as_slice().to_vec(),
            1 => {
                rm.bias_forces(&mut v).unwrap();
                v.as_slice().to_vec()
            }
            2 => {
                rm.gravity_forces(&mut v).unwrap();
                v.as_slice().to_vec()
            }
            3 => {
                rm.inverse_dynamics(&acc, &push, &mut v).unwrap();
                v.as_slice().to_vec()
            }
            4 => {
                rm.mass_matrix(&mut m).unwrap();
                m.as_slice().to_vec()
            }
            5 => rm.com().unwrap().as_slice().to_vec(),
            6 => {
                rm.centroidal_momentum_matrix(&mut j).unwrap();
                j.as_slice().to_vec()
            }
            7 => {
                rm.frame_jacobian(frame, &mut j).unwrap();
                j.as_slice().to_vec()
            }
            _ => rm.frame_pose(frame).unwrap().pos.as_slice().to_vec(),
        };
    }
    out
}

#[test]
fn one_state_per_tick_answers_the_same_in_any_order_of_queries() {
    // What one query keeps (kinematics, composites, the mass matrix, the velocity sweep of J̇ν,
    // which RNEA overwrites) must not change another's answer: each order of queries gives the
    // answers of models asked one query each.
    for rep in [VelocityRepresentation::Mixed, VelocityRepresentation::BodyFixed, VelocityRepresentation::Inertial] {
        let st = in_rep(rep, &state());
        let alone: Vec<Vec<f64>> = (0..9).map(|q| answers(rep, &st, &[q]).swap_remove(q)).collect();
        for order in [
            vec![0, 1, 2, 3, 4, 5, 6, 7, 8],
            vec![8, 7, 6, 5, 4, 3, 2, 1, 0],
            vec![3, 0, 1, 0, 2, 0, 4, 3, 5, 6, 5, 1, 7, 8, 0, 2],
        ] {
            let got = answers(rep, &st, &order);
            for q in 0..9 {
                assert_eq!(got[q], alone[q], "{rep:?}: query {q} in order {order:?}");
            }
        }
    }
}

#[test]
fn queries_need_a_state_of_the_current_representation() {
    let mut rm = RobotModel::new(Model::from_urdf_str(SMALL, &ModelOptions::default()).unwrap());
    assert!(matches!(rm.com(), Err(wbi::WbiError::NotReady(_))));
    rm.set_state(&state()).unwrap();
    assert!(rm.com().is_ok());
    // The base velocity was in MIXED: after a change of representation it means nothing.
    rm.set_velocity_representation(VelocityRepresentation::BodyFixed);
    assert!(matches!(rm.com(), Err(wbi::WbiError::NotReady(_))));
    let mut bad = state();
    bad.joint_pos[1] = f64::NAN;
    assert!(rm.set_state(&bad).is_err());
    assert!(matches!(rm.com(), Err(wbi::WbiError::NotReady(_))), "a refused state leaves none");
    bad.joint_pos = DVector::zeros(2);
    assert!(matches!(rm.set_state(&bad), Err(wbi::WbiError::Size { .. })));
}
