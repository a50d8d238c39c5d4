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
}

#[test]
fn an_unknown_run_is_a_clear_error() {
    let out = std::env::temp_dir();
    let err = run_named("fig9.9", &out, None).expect_err("refused").to_string();
    assert!(err.contains("no run \"fig9.9\"") && err.contains("sec4.3.2"), "{err}");
}
