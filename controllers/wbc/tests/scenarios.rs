//! The thesis's scenarios (`wbc scenario NAME --json`) against their stored metrics: lockstep
//! runs are deterministic, so a change in control (or in the simulator) shows as a metric off
//! its stored value, and a claim that changes whether it holds fails too. After a deliberate
//! change, regenerate `scenario_metrics.json` from the new runs and say why in the commit.
//!
//! Each entry: `value`, and the tolerance `max(rel × |value|, abs)`.

use std::process::Command;

#[path = "../../../tests/support/icub.rs"]
mod icub;
#[path = "../../../tests/support/skip.rs"]
mod skip;

const STORED: &str = include_str!("scenario_metrics.json");

#[test]
fn the_scenarios_reproduce_their_stored_metrics() {
    if !icub::have_model() {
        return;
    }
    let stored: serde_json::Value = serde_json::from_str(STORED).expect("the stored metrics parse");
    let out = std::env::temp_dir().join(format!("wbc-scenarios-{}", std::process::id()));
    let mut failures = Vec::new();
    for (run, entry) in stored.as_object().expect("an object") {
        let (name, variant) = run.split_once('/').expect("NAME/VARIANT");
        let res = Command::new(env!("CARGO_BIN_EXE_wbc"))
            .args(["scenario", name, "--variant", variant, "--json", "--out"])
            .arg(&out)
            .output()
            .expect("wbc runs");
        assert!(res.status.success(), "{run}: {}", String::from_utf8_lossy(&res.stderr));
        let text = String::from_utf8_lossy(&res.stdout);
        let report: serde_json::Value =
            serde_json::from_str(text.lines().last().unwrap_or("")).unwrap_or_else(|e| panic!("{run}: {e}: {text}"));
        for (key, want) in entry["metrics"].as_object().expect("metrics") {
            let v = want["value"].as_f64().expect("value");
            let tol = (want["rel"].as_f64().unwrap() * v.abs()).max(want["abs"].as_f64().unwrap());
            match report["numbers"][key].as_f64() {
                Some(got) if (got - v).abs() <= tol => {}
                got => failures.push(format!("{run} {key}: {got:?}, stored {v} ± {tol:.3e}")),
            }
        }
        let holds: Vec<bool> =
            report["claims"].as_array().expect("claims").iter().map(|c| c["holds"] == true).collect();
        let want: Vec<bool> = entry["claims_holding"].as_array().unwrap().iter().map(|b| b == true).collect();
        if holds != want {
            failures.push(format!("{run}: claims holding {holds:?}, stored {want:?}"));
        }
        eprintln!("{run}: {}", report["numbers"]);
    }
    // The outputs of every run: a CSV, an SVG and a JSON, each with its commit and seed.
    let svgs = std::fs::read_dir(&out)
        .unwrap()
        .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "svg"))
        .count();
    let _ = std::fs::remove_dir_all(&out);
    assert!(svgs >= 10, "{svgs} plots written");
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Measured 2026-12-15 (`wbc demo --duration 5 --json`, Lemma 8.1's gains): the CoM tracking
/// RMS over TCP and in-process (m), 1.27 and 1.35 mm.
const DEMO_COM_RMS: f64 = 1.4e-3;

#[test]
fn the_demo_balances_over_tcp_and_writes_its_outputs() {
    if !icub::have_model() {
        return;
    }
    let out = std::env::temp_dir().join(format!("wbc-demo-test-{}", std::process::id()));
    let res = Command::new(env!("CARGO_BIN_EXE_wbc"))
        .args(["demo", "--duration", "5", "--json", "--out"])
        .arg(&out)
        .output()
        .expect("wbc runs");
    let text = String::from_utf8_lossy(&res.stdout);
    assert!(res.status.success(), "{text}\n{}", String::from_utf8_lossy(&res.stderr));
    let runs: Vec<serde_json::Value> = text.lines().map(|l| serde_json::from_str(l).expect("JSON lines")).collect();
    assert_eq!(runs.len(), 2, "{text}");
    for r in &runs {
        let m = &r["metrics"];
        eprintln!("{}: {}", r["run"], m);
        assert_eq!(m["upright"], true, "{r}");
        assert_eq!(r["stats"]["ticks"], 500, "{r}");
        assert!(m["com_rms"].as_f64().unwrap() < 2.0 * DEMO_COM_RMS, "{r}");
        assert!(m["cop_margin_desired"].as_f64().unwrap() > 0.0, "{r}");
    }
    // In-process, the simulator's truth: the soles stayed put (measured 0.27 mm over 5 s).
    assert!(runs[1]["metrics"]["foot_slip"].as_f64().unwrap() < 5.4e-4, "{}", runs[1]);
    for f in ["demo-over-tcp.csv", "demo-over-tcp.svg", "demo-over-tcp.json", "demo-in-process.svg"] {
        let p = out.join(f);
        let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        assert!(text.contains("commit") || text.contains("seed"), "{f} records its commit or seed");
    }
    let _ = std::fs::remove_dir_all(&out);
}
