//! `wbc adaptive --json` (thesis §4.3's simulations) against its stored metrics and claims:
//! the runs are deterministic, so a change in the laws, the plants or the integration shows
//! as a number off its stored value or a claim that changed whether it holds. After a
//! deliberate change, regenerate `adaptive_metrics.json` and say why in the commit.
//!
//! Each entry: `value`, and the tolerance `max(rel × |value|, abs)`. Runs that diverge
//! (the saturated §4.3.1 ones) store only their claims: their numbers are chaotic.

use std::process::Command;

#[path = "../../../tests/support/icub.rs"]
mod icub;
#[path = "../../../tests/support/skip.rs"]
mod skip;

const STORED: &str = include_str!("adaptive_metrics.json");

#[test]
fn the_adaptive_runs_reproduce_their_stored_metrics() {
    // sec4.3.2 runs on the official iCub leg.
    if !icub::have_model() {
        return;
    }
    let stored: serde_json::Value = serde_json::from_str(STORED).expect("the stored metrics parse");
    let out = std::env::temp_dir().join(format!("wbc-adaptive-{}", std::process::id()));
    let res = Command::new(env!("CARGO_BIN_EXE_wbc"))
        .args(["adaptive", "all", "--json", "--out"])
        .arg(&out)
        .output()
        .expect("wbc runs");
    assert!(res.status.success(), "{}", String::from_utf8_lossy(&res.stderr));
    let text = String::from_utf8_lossy(&res.stdout);
    let reports: Vec<serde_json::Value> =
        text.lines().map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}"))).collect();
    let runs = stored.as_object().expect("an object");
    assert_eq!(reports.len(), runs.len(), "one report per stored run");
    let mut failures = Vec::new();
    for report in &reports {
        let run = report["run"].as_str().expect("a run name");
        let Some(entry) = runs.get(run) else {
            failures.push(format!("{run}: not stored"));
            continue;
        };
        for (key, want) in entry["metrics"].as_object().expect("metrics") {
            let v = want["value"].as_f64().expect("value");
            let tol = (want["rel"].as_f64().unwrap() * v.abs()).max(want["abs"].as_f64().unwrap());
            match report["numbers"][key].as_f64() {
                Some(got) if (got - v).abs() <= tol => {}
                got => failures.push(format!("{run} {key}: {got:?}, stored {v} ± {tol:.3e}")),
            }
        }
        let holds: Vec<bool> = report["claims"].as_array().unwrap().iter().map(|c| c["holds"] == true).collect();
        let want: Vec<bool> = entry["claims_holding"].as_array().unwrap().iter().map(|b| b == true).collect();
        if holds != want {
            failures.push(format!("{run}: claims holding {holds:?}, stored {want:?}"));
        }
        eprintln!("{run}: {}", report["claims"]);
    }
    // Each run's CSV, SVG (Figs. 4.4-4.5's six panels) and JSON.
    for ext in ["csv", "svg", "json"] {
        let n = std::fs::read_dir(&out)
            .unwrap()
            .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == ext))
            .count();
        assert_eq!(n, runs.len(), "{ext} files");
    }
    let _ = std::fs::remove_dir_all(&out);
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn an_unknown_run_is_a_clear_error() {
    let res = Command::new(env!("CARGO_BIN_EXE_wbc")).args(["adaptive", "fig9.9"]).output().expect("wbc runs");
    assert!(!res.status.success());
    let err = String::from_utf8_lossy(&res.stderr);
    assert!(err.contains("no run \"fig9.9\"") && err.contains("sec4.3.2"), "{err}");
}
