//! §8.1's bolted-foot set-up: each verdict of `wbc scenario zero-dynamics-bolted` decided on
//! a case where it holds and on one where it does not.
//! - the growth criterion: the lemma's gains with N_τ keep growing, with N_Λ they do not;
//! - the linearization: the plain gains are not asymptotically stable, the lemma's are;
//! - "the momentum error goes to zero" (it halves with the control period): it does on the
//!   robot the model describes, and does not with a 3 kg payload on the chest the model
//!   does not know.

use sim_device::bolted::BoltedFootConfig;
use wbc::experiments::bolted::{self, Setup};

fn setup(ticks: u32, payload: f64) -> Setup {
    test_support::refs::require_icub_model();
    let mut s = Setup::icub().unwrap();
    s.control_ticks = ticks;
    if payload > 0.0 {
        s.plant = BoltedFootConfig { payload: Some(("chest".into(), payload)), ..s.plant };
    }
    s
}

#[test]
#[ignore = "needs icub-models"]
fn the_growth_verdict_flips_between_the_two_projectors() {
    let s = setup(1, 0.0);
    let run = |set: &str| bolted::run(&s, set, bolted::gains(&s, set).unwrap(), 20.0).unwrap();
    let (least_norm, inertia) = (run("lemma_least_norm"), run("lemma_inertia"));
    eprintln!("growth: N_τ {:.3e}, N_Λ {:.3e}", least_norm.posture_growth_last_half, inertia.posture_growth_last_half);
    assert!(bolted::keeps_growing(&least_norm) && !bolted::stays_bounded(&least_norm));
    assert!(bolted::stays_bounded(&inertia) && !bolted::keeps_growing(&inertia));
}

#[test]
#[ignore = "needs icub-models"]
fn the_stability_verdict_flips_between_plain_and_lemma_gains() {
    let s = setup(1, 0.0);
    let lin = |set: &str| bolted::linearize(&s, set, bolted::gains(&s, set).unwrap()).unwrap();
    let (plain, lemma) = (lin("plain"), lin("lemma_least_norm"));
    eprintln!("max Re λ: plain {:.3e} ± {:.0e}, lemma {:.3e}", plain.max_real, plain.accuracy, lemma.max_real);
    assert!(plain.residual < 1e-9 && lemma.residual < 1e-9, "(8.2) is an equilibrium");
    assert!(!bolted::asymptotically_stable(&plain));
    assert!(bolted::asymptotically_stable(&lemma));
    // The plain gains leave the angular momentum's integral free: three zero eigenvalues.
    let zeros = plain.leading.iter().filter(|(re, im)| re.abs() < 1e-6 && im.abs() < 1e-6).count();
    assert_eq!(zeros, 3, "{:?}", plain.leading);
}

#[test]
#[ignore = "needs icub-models"]
fn the_momentum_verdict_flips_with_a_payload_the_model_does_not_know() {
    let ratio = |payload: f64| {
        let (fine, coarse) = (setup(1, payload), setup(2, payload));
        let cfg = bolted::gains(&fine, "lemma_inertia").unwrap();
        let a = bolted::run(&fine, "lemma_inertia", cfg.clone(), 6.0).unwrap();
        let b = bolted::run(&coarse, "lemma_inertia", cfg, 6.0).unwrap();
        eprintln!(
            "payload {payload} kg: {:.3e} at 1 ms, {:.3e} at 2 ms",
            a.momentum_error_final, b.momentum_error_final
        );
        bolted::momentum_vanishes(&a, &b)
    };
    assert!(ratio(0.0));
    assert!(!ratio(3.0));
}
