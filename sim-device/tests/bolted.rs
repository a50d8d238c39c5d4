//! The bolted-foot robot (thesis §8.1.1.1's set-up) against physics and against the
//! floating-base model it stands for: its accelerations are those of the floating-base
//! dynamics under the foot's rigid constraint (solved on the original tree, an independent
//! computation), energy is conserved without torques, the foot stays where it is bolted, and
//! the ground's wrench at rest carries the weight (plus a payload the controller's model does
//! not know).

use nalgebra::{DMatrix, DVector};
use sim_device::bolted::{BoltedFoot, BoltedFootConfig};
use wbi::{
    ControlMode, JointSelector, Model, RobotModel, WholeBodyActuators, WholeBodyModel, WholeBodyRobot, WholeBodyStates,
};

fn icub(cfg: BoltedFootConfig) -> (BoltedFoot, Model) {
    let path = test_support::refs::require_icub_model();
    let model = wbi::icub::load_model(Some(path.to_str().unwrap()), None, false).unwrap();
    let urdf = std::fs::read_to_string(&path).unwrap();
    (BoltedFoot::at_home(model.clone(), &urdf, cfg).unwrap(), model)
}

/// A deterministic pseudo-random sequence in [-1, 1].
fn wiggle(k: usize, seed: f64) -> f64 {
    ((k as f64 + 1.0) * 12.9898 + seed * 78.233).sin()
}

/// ν̇ and the foot's wrench of the floating model under the foot's rigid constraint:
/// `[M −Jᵀ; J 0] [ν̇; f] = [Bτ − h; −J̇ν]`.
fn constrained(rm: &mut RobotModel, foot: usize, tau: &DVector<f64>) -> (DVector<f64>, DVector<f64>) {
    let nv = rm.nv();
    let n = nv - 6;
    let (mut m, mut h, mut j) = (DMatrix::zeros(nv, nv), DVector::zeros(nv), DMatrix::zeros(6, nv));
    rm.mass_matrix(&mut m).unwrap();
    rm.bias_forces(&mut h).unwrap();
    rm.frame_jacobian(foot, &mut j).unwrap();
    let jdnu = rm.frame_bias_acceleration(foot).unwrap();
    let mut kkt = DMatrix::zeros(nv + 6, nv + 6);
    kkt.view_mut((0, 0), (nv, nv)).copy_from(&m);
    kkt.view_mut((0, nv), (nv, 6)).copy_from(&(-j.transpose()));
    kkt.view_mut((nv, 0), (6, nv)).copy_from(&j);
    let mut rhs = DVector::zeros(nv + 6);
    rhs.rows_mut(6, n).copy_from(tau);
    rhs.rows_mut(0, nv).axpy(-1.0, &h, 1.0);
    rhs.rows_mut(nv, 6).copy_from(&(-jdnu));
    let x = kkt.lu().solve(&rhs).unwrap();
    (x.rows(0, nv).into_owned(), x.rows(nv, 6).into_owned())
}

#[test]
#[ignore = "needs icub-models"]
fn the_accelerations_are_the_constrained_floating_base_dynamics() {
    let (mut robot, model) = icub(BoltedFootConfig::default());
    let foot = model.frame("l_sole").unwrap();
    let n = model.n_joints();
    let mut rm = RobotModel::new(model.clone());
    let mut worst: f64 = 0.0;
    for seed in 0..5 {
        let q0 = robot.floating_state().joint_pos.clone();
        let q = DVector::from_fn(n, |k, _| q0[k] + 0.2 * wiggle(k, seed as f64));
        let qd = DVector::from_fn(n, |k, _| 0.8 * wiggle(k + n, seed as f64));
        let tau = DVector::from_fn(n, |k, _| 5.0 * wiggle(k + 2 * n, seed as f64));
        robot.set_joint_state(&q, &qd).unwrap();
        robot.set_references(JointSelector::All, tau.as_slice()).unwrap();
        let qdd = robot.joint_accelerations_now().unwrap().clone();
        rm.set_state(robot.floating_state()).unwrap();
        let (nu_dot, f) = constrained(&mut rm, foot, &tau);
        let err = (&qdd - nu_dot.rows(6, n)).amax() / nu_dot.amax();
        worst = worst.max(err);
        // The ground's wrench on the foot, from the plant's side.
        let w = robot.foot_wrench().unwrap();
        eprintln!("seed {seed}: q̈ {err:.1e}, wrench {:.1e}", (w - &f).amax() / f.amax());
        // Measured up to 1.1e-14 relative.
        assert!((w - &f).amax() < 3e-14 * f.amax(), "foot wrench {w} against {f}");
        // The foot does not move: J ν = 0 at the state the robot reports.
        let mut j = DMatrix::zeros(6, n + 6);
        rm.frame_jacobian(foot, &mut j).unwrap();
        let v = &j * &robot.floating_state().nu;
        eprintln!("foot velocity {:.1e}, pose {:.1e}", v.amax(), rm.frame_pose(foot).unwrap().pos.norm());
        // Measured up to 2.2e-16 m/s and 1.8e-16 m.
        assert!(v.amax() < 5e-16, "the foot moves at {v}");
        let x = rm.frame_pose(foot).unwrap();
        assert!(x.pos.norm() < 5e-16 && (x.rot - nalgebra::Matrix3::identity()).amax() < 1e-15, "{x:?}");
    }
    // Measured up to 7.7e-15.
    assert!(worst < 2e-14, "q̈ differs from the constrained dynamics by {worst:e} (relative)");
}

#[test]
#[ignore = "needs icub-models"]
fn without_torques_energy_is_conserved_and_a_coarse_step_shows_the_check_can_fail() {
    // Idle joints: the robot folds over its bolted foot under gravity.
    let drift = |substeps: u32, tick: f64| {
        let (mut robot, _) = icub(BoltedFootConfig { substeps, tick, ..Default::default() });
        robot.set_control_mode(JointSelector::All, ControlMode::Idle).unwrap();
        let (k0, p0) = robot.energy().unwrap();
        let (mut worst, mut swing, mut kinetic): (f64, f64, f64) = (0.0, 0.0, 0.0);
        let ticks = (0.3 / tick).round() as u32;
        for _ in 0..ticks {
            robot.step_clock(1).unwrap();
            let mut qd = DVector::zeros(robot.model().n_joints());
            robot.joint_velocities(&mut qd).unwrap();
            let (k, p) = robot.energy().unwrap();
            worst = worst.max((k + p - k0 - p0).abs());
            swing = swing.max(qd.amax());
            kinetic = kinetic.max(k);
        }
        eprintln!(
            "{substeps} × {tick}: drift {worst:e} J, kinetic energy up to {kinetic} J, joints up to {swing} rad/s"
        );
        (worst / kinetic, swing)
    };
    let (fine, swing) = drift(4, 1e-3);
    assert!(swing > 1.0, "the robot fell: joints reached {swing} rad/s");
    // Measured: 1.9e-7 J against 124 J of kinetic energy (1.5e-9) at 0.25 ms steps; 7.4e-2 J
    // (6e-4) at 10 ms.
    assert!(fine < 3e-9, "energy drifted by {fine:e} of the kinetic energy");
    let (coarse, _) = drift(1, 1e-2);
    assert!(coarse > 1e4 * fine, "a 10 ms step drifts {coarse:e}, the 0.25 ms one {fine:e}");
}

#[test]
#[ignore = "needs icub-models"]
fn at_rest_the_ground_carries_the_weight_and_the_payload() {
    for payload in [0.0, 3.0] {
        let cfg = BoltedFootConfig { payload: Some(("chest".into(), payload)), ..Default::default() };
        let (mut robot, model) = icub(cfg);
        // Position mode holds the posture on the plant's own gravity torques: at rest, q̈ = 0.
        robot.set_control_mode(JointSelector::All, ControlMode::Position).unwrap();
        let qdd = robot.joint_accelerations_now().unwrap().amax();
        assert!(qdd < 1e-9, "not at rest: q̈ {qdd}");
        let w = robot.foot_wrench().unwrap();
        let weight = (model.total_mass() + payload) * 9.81;
        eprintln!(
            "payload {payload}: f_z error {:.1e}, horizontal {:.1e} of the weight",
            (w[2] - weight).abs() / weight,
            (w[0].abs() + w[1].abs()) / weight
        );
        // Measured 1.8e-16 and 6.2e-17 of the weight.
        assert!((w[2] - weight).abs() < 5e-16 * weight, "f_z {} against the weight {weight}", w[2]);
        assert!(w[0].abs() + w[1].abs() < 2e-16 * weight, "horizontal force {w}");
    }
}

#[test]
#[ignore = "needs icub-models"]
fn bad_input_is_refused() {
    let path = test_support::refs::require_icub_model();
    let model = wbi::icub::load_model(Some(path.to_str().unwrap()), None, false).unwrap();
    let urdf = std::fs::read_to_string(&path).unwrap();
    let n = model.n_joints();
    let q = DVector::zeros(n);
    for cfg in [
        BoltedFootConfig { tick: 0.0, ..Default::default() },
        BoltedFootConfig { substeps: 0, ..Default::default() },
        BoltedFootConfig { foot: "no_such_frame".into(), ..Default::default() },
        BoltedFootConfig { payload: Some(("chest".into(), f64::NAN)), ..Default::default() },
    ] {
        assert!(BoltedFoot::new(model.clone(), &urdf, &q, cfg).is_err());
    }
    assert!(BoltedFoot::new(model.clone(), &urdf, &DVector::zeros(n - 1), BoltedFootConfig::default()).is_err());
    let mut robot = BoltedFoot::new(model, &urdf, &q, BoltedFootConfig::default()).unwrap();
    assert!(robot.set_references(JointSelector::All, &vec![f64::NAN; n]).is_err());
    assert!(robot.set_references(JointSelector::All, &vec![0.0; n + 1]).is_err());
    assert!(robot.set_references(JointSelector::One(n), &[0.0]).is_err());
    assert!(robot.set_control_mode(JointSelector::All, ControlMode::Velocity).is_err());
    assert!(robot.set_joint_state(&DVector::from_element(n, f64::INFINITY), &DVector::zeros(n)).is_err());
}
