//! Thesis §4.3's simulations against their stored metrics and claims (a regression check:
//! the stored numbers are our own earlier runs): the runs are deterministic, so a change in
//! the laws, the plants or the integration shows as a number off its stored value or a claim
//! that changed whether it holds. After a deliberate change, regenerate
//! `adaptive_metrics.json` and say why in the commit.
//!
//! Each entry: `value`, and the tolerance `max(rel × |value|, abs)`. Runs that diverge
//! (the saturated §4.3.1 ones) store only their claims: their numbers are chaotic.

use wbc::experiments::adaptive::run_named;

const STORED: &str = include_str!("adaptive_metrics.json");

#[test]
#[ignore = "needs icub-models"]
fn the_adaptive_runs_reproduce_their_stored_metrics() {
    // sec4.3.2 runs on the official iCub leg.
    test_support::refs::require_icub_model();
    let stored: serde_json::Value = serde_json::from_str(STORED).expect("the stored metrics parse");
    let out = test_support::process::TempDir::new("wbc-adaptive");
    let reports = run_named("all", out.path(), None).unwrap();
    let runs = stored.as_object().expect("an object");
    assert_eq!(reports.len(), runs.len(), "one report per stored run");
    let mut failures = Vec::new();
    for report in &reports {
        let Some(entry) = runs.get(&report.run) else {
            failures.push(format!("{}: not stored", report.run));
            continue;
        };
        for (key, want) in entry["metrics"].as_object().expect("metrics") {
            let v = want["value"].as_f64().expect("value");
            let tol = (want["rel"].as_f64().unwrap() * v.abs()).max(want["abs"].as_f64().unwrap());
            match report.numbers.get(key).and_then(serde_json::Value::as_f64) {
                Some(got) if (got - v).abs() <= tol => {}
                got => failures.push(format!("{} {key}: {got:?}, stored {v} ± {tol:.3e}", report.run)),
            }
        }
        let holds: Vec<bool> = report.claims.iter().map(|c| c.holds).collect();
        let want: Vec<bool> = entry["claims_holding"].as_array().unwrap().iter().map(|b| b == true).collect();
        if holds != want {
            failures.push(format!("{}: claims holding {holds:?}, stored {want:?}", report.run));
        }
        eprintln!("{}: {:?}", report.run, report.claims);
    }
    // Each run's CSV, SVG (Figs. 4.4-4.5's six panels) and JSON.
    for ext in ["csv", "svg", "json"] {
        let n = std::fs::read_dir(out.path())
            .unwrap()
            .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == ext))
            .count();
        assert_eq!(n, runs.len(), "{ext} files");
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    opposite_cases_flip_the_verdicts(&reports);
}

/// Each claim's criterion decided on a run of the opposite outcome (its numbers put in
/// place of the claim's own run's) fails where, on its own run, it holds.
fn opposite_cases_flip_the_verdicts(reports: &[wbc::experiments::adaptive::AdaptiveReport]) {
    use wbc::experiments::adaptive::claims_for;
    let numbers = |run: &str| reports.iter().find(|r| r.run == run).unwrap_or_else(|| panic!("{run}")).numbers.clone();
    let done: std::collections::HashMap<_, _> = reports.iter().map(|r| (r.run.clone(), r.numbers.clone())).collect();
    let holds = |claim_of: &str, numbers_of: &str| -> Vec<bool> {
        claims_for(claim_of, &numbers(numbers_of), &done, f64::NAN).iter().map(|c| c.holds).collect()
    };
    // (claim's run, an opposite run): the claims that hold on their own run fail on the other.
    for (claim_of, opposite) in [
        // Convergence and Proposition 4.1 against the diverging law (4.7) (its det(M̂_n) never
        // stays above ε).
        ("fig4.2-unsaturated", "fig4.3-law4.7-printed"),
        // "Unstable" against the converging run.
        ("fig4.3-law4.7-printed", "fig4.2-unsaturated"),
        ("fig4.3-law4.7-cutoff", "fig4.2-unsaturated"),
        // "Increasing the saturation solves it" against the saturated, diverging run.
        ("fig4.3-law4.7-printed-unsaturated", "fig4.3-law4.7-printed"),
        // The leg's four claims against the arm's diverging run: its convergence and det(M̂_n)
        // on that run's numbers; the per-frequency and hip-speed ones fail there only for want
        // of the numbers (the arm run has no such segments): a weak opposite, the leg has no
        // other run.
        ("sec4.3.2", "fig4.3-law4.7-printed"),
    ] {
        let own = holds(claim_of, claim_of);
        let other = holds(claim_of, opposite);
        assert!(own.iter().any(|&h| h), "{claim_of}: no claim holds on its own run ({own:?})");
        for (k, (a, b)) in own.iter().zip(&other).enumerate() {
            assert!(!(*a && *b), "{claim_of}'s claim {k} holds on {opposite}'s numbers too");
        }
    }
    // Fig. 4.3's "worse without the feedforward, in steady state and transient" fails on the
    // PID's own run (43.7° against 0.14° RMS, but a smaller peak: 179.5° against 211.1°) and
    // holds for a run worse on both: the saturated Fig. 4.2 (170° RMS, 399° peak).
    let worse = |numbers_of: &str| claims_for("fig4.3-pid-unsaturated", &numbers(numbers_of), &done, f64::NAN)[0].holds;
    assert!(!worse("fig4.3-pid-unsaturated"));
    assert!(worse("fig4.2"));
}

#[test]
fn an_unknown_run_is_a_clear_error() {
    let out = std::env::temp_dir();
    let err = run_named("fig9.9", &out, None).expect_err("refused").to_string();
    assert!(err.contains("no run \"fig9.9\"") && err.contains("sec4.3.2"), "{err}");
}
