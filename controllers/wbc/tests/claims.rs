//! Verdicts of `wbc scenario` decided on a case where they hold and on one where they do not
//! (the two-feet sinusoid's four: CoM tracking, CoPs inside, momentum bounded, feet still),
//! and the static wrenches the force-choice scenario's static sensitivity is made of. The
//! others: the bolted foot's in `bolted.rs`; the zero dynamics on the contact simulator, the
//! pushes, the hand reach and the one-foot switch beside the stored metrics in
//! `scenarios.rs`; the four-bar's in its module; the adaptive runs' in `adaptive.rs`.

use controllers::balancing::BalancingConfig;
use wbc::experiments::balance::Push;
use wbc::experiments::scenarios::{run, sim_config, sinusoid, two_feet_verdicts, Ctx, Variant};
use wbc::report::metrics::MOMENTUM_BOUNDED_RATIO;

#[test]
#[ignore = "needs icub-models"]
fn the_two_feet_verdicts_hold_while_balancing_and_fail_on_a_fall() {
    test_support::refs::require_icub_model();
    let out = test_support::process::TempDir::new("wbc-claims");
    let ctx = Ctx { variant: Variant::ModelError, out: out.path(), base: None, seed: None, remote: None, quick: false };
    let cfg = sinusoid(BalancingConfig::default());
    let growth = |pushes: &[Push]| {
        let o = run(&ctx, "momentum bound", cfg.clone(), sim_config(Variant::ModelError, false), 6.0, pushes).unwrap();
        let v = two_feet_verdicts(&o.metrics);
        eprintln!(
            "pushes {pushes:?}: ratio {:.2}, upright {}, {v:?}",
            o.metrics.momentum_error_growth, o.metrics.upright
        );
        (o.metrics.momentum_error_growth, o.metrics.upright, v)
    };
    let (calm, up, v) = growth(&[]);
    assert!(up && calm <= MOMENTUM_BOUNDED_RATIO, "balancing: {calm}");
    // The two-feet sinusoid's other verdicts hold on the same run...
    assert!(v.com_tracks && v.cops_inside && v.momentum_bounded && v.feet_still == Some(true), "{v:?}");
    // 300 N forward for 0.1 s at the chest: beyond what the balancer survives (90 N).
    let (fall, up, v) = growth(&[Push { at: 3.0, force: [-300.0, 0.0, 0.0], duration: 0.1 }]);
    assert!(!up && fall > MOMENTUM_BOUNDED_RATIO, "falling: {fall}");
    // ... and each fails on the fall.
    assert!(!v.com_tracks && !v.cops_inside && !v.momentum_bounded && v.feet_still == Some(false), "{v:?}");
}

/// The static wrenches of (7.5) under a force choice, which the force-choice scenario's
/// static CoP sensitivity is made of, against closed forms on the standing iCub: under the
/// least wrench norm without inequalities they are the weighted pseudo-inverse
/// `W⁻¹ Xᵀ (X W⁻¹ Xᵀ)⁻¹ (m g, 0)`; under every choice they carry the weight with no moment
/// about the CoM (Newton and Euler at rest), to round-off.
#[test]
#[ignore = "needs icub-models"]
fn the_static_wrenches_meet_the_closed_forms() {
    use controllers::balancing::{ForceChoice, MomentumBalancing};
    use controllers::Controller;
    use nalgebra::{DMatrix, DVector};
    use wbi::{WholeBodyModel, WholeBodyRobot, WholeBodyStates};
    test_support::refs::require_icub_model();
    let mut wb = sim_device::whole_body::whole_body_with(
        sim_device::SimRobot::new(sim_config(Variant::ModelError, false)).unwrap(),
        devices::whole_body::WholeBodyConfig::default(),
    )
    .unwrap();
    WholeBodyRobot::update(&mut wb).unwrap();
    let mut state = wbi::dynamics::State::zeros(wb.model());
    wb.joint_positions(&mut state.joint_pos).unwrap();
    state.base = wb.base_pose().unwrap().value;
    // Leaning: the left leg's hip rolled 0.05 rad, so the feet carry unequal loads.
    state.joint_pos[wb.model().joint("l_hip_roll").unwrap()] += 0.05;
    let mut rm = wbi::RobotModel::new(wb.model().clone());
    rm.set_state(&state).unwrap();
    let com = rm.com().unwrap();
    let weight = -rm.model().gravity * rm.model().total_mass();
    let plain = |fc: ForceChoice, inequalities: bool| BalancingConfig {
        force_choice: fc,
        inequalities,
        cop_weighting: false,
        torque_norm_regularization: 0.0,
        ..Default::default()
    };
    for (cfg, closed_form) in [
        (plain(ForceChoice::MinWrenchNorm, false), true),
        (plain(ForceChoice::MinTorqueNorm, false), false),
        (plain(ForceChoice::MinTorqueNorm, true), false),
    ] {
        let mut c = MomentumBalancing::new(cfg.clone());
        c.configure(&mut wb).unwrap();
        let f = c.static_wrenches(&state).unwrap().to_vec();
        let poses = c.contact_poses().to_vec();
        // X: each contact-frame wrench as a centroidal one.
        let mut x = DMatrix::zeros(6, 12);
        for (k, p) in poses.iter().enumerate() {
            let sr = wbi::spatial::skew(&(p.pos - com)) * p.rot;
            x.view_mut((0, 6 * k), (3, 3)).copy_from(&p.rot);
            x.view_mut((3, 6 * k), (3, 3)).copy_from(&sr);
            x.view_mut((3, 6 * k + 3), (3, 3)).copy_from(&p.rot);
        }
        let stacked = DVector::from_iterator(12, f.iter().flat_map(|w| w.iter().copied()));
        let rate = DVector::from_column_slice(&[weight.x, weight.y, weight.z, 0.0, 0.0, 0.0]);
        let residual = (&x * &stacked - &rate).norm() / weight.norm();
        eprintln!("{:?} inequalities {}: Newton-Euler residual {residual:.2e}", cfg.force_choice, cfg.inequalities);
        // Measured 7.6e-17 to 1.9e-16: round-off.
        assert!(residual < 4e-16, "{:?}: Newton-Euler residual {residual:e}", cfg.force_choice);
        if closed_form {
            let w: Vec<f64> = [cfg.force_weight, cfg.force_weight, cfg.normal_force_weight]
                .into_iter()
                .chain([cfg.torque_weight; 3])
                .collect();
            let w_inv = DMatrix::from_diagonal(&DVector::from_iterator(12, (0..12).map(|i| 1.0 / w[i % 6])));
            let xwx = &x * &w_inv * x.transpose();
            let want = &w_inv * x.transpose() * xwx.try_inverse().unwrap() * &rate;
            let err = (&stacked - &want).norm() / want.norm();
            eprintln!("the least wrench norm against its closed form: {err:.2e}");
            // Measured 5.3e-16.
            assert!(err < 1e-15, "the least wrench norm off its closed form by {err:e}");
            // The lean loads the feet unequally (the check is not of a symmetric case).
            assert!((f[0][2] - f[1][2]).abs() > 1.0, "{} {}", f[0][2], f[1][2]);
        }
    }
}
