//! Verdicts of `wbc scenario` decided on a case where they hold and on one where they do not
//! (the two-feet sinusoid's four: CoM tracking, CoPs inside, momentum bounded, feet still)
//! (the others are in `bolted.rs` and, for the zero dynamics on the contact simulator, beside
//! the stored metrics in `scenarios.rs`).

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
