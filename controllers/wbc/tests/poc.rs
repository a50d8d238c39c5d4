//! `wbc poc --json` (thesis §5.5 on the iCub's upper body): what must hold whatever the
//! thesis's numbers. One trial of Table 5.3 and the horizons 25 and 50 of the cost table
//! keep it to a few minutes; `wbc poc` (10 trials, N up to 200) is the full run.

use std::process::Command;

#[path = "../../../tests/support/icub.rs"]
mod icub;
#[path = "../../../tests/support/skip.rs"]
mod skip;

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

#[test]
fn the_prioritized_solvers_keep_their_priorities_on_the_icub() {
    if !icub::have_model() {
        return;
    }
    let res = Command::new(env!("CARGO_BIN_EXE_wbc"))
        .args(["poc", "--json", "--trials", "1", "--horizons", "25,50", "--poc-iterations", "150"])
        .output()
        .expect("wbc runs");
    assert!(res.status.success(), "{}", String::from_utf8_lossy(&res.stderr));
    let text = String::from_utf8_lossy(&res.stdout);
    let sections: Vec<serde_json::Value> =
        text.lines().map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}"))).collect();
    assert_eq!(sections.len(), 3, "{text}");
    for s in &sections {
        eprintln!("Table {}: {}", s["table"], s["claims"]);
    }
    // Table 5.2: the weighted solves trade task 1 for the others as w grows; the
    // prioritized one meets task 1 to within POC's ε (1e-6 m²: 1 mm).
    let rows = sections[0]["rows"].as_array().unwrap();
    let e1: Vec<f64> = rows.iter().map(|r| f(&r["task_errors_m"][0])).collect();
    assert!(e1[0] > e1[1] && e1[1] > e1[2], "{e1:?}");
    assert!(e1[3] < 1.0e-3, "{e1:?}");
    // Table 5.3, for both solvers and every test: task 1 met (HDDP to its absolute
    // tolerance, POC to its ε); in the conflicting tests task 2 left with centimetres;
    // in Test 3 HDDP meets both.
    let rows = sections[1]["rows"].as_array().unwrap();
    for r in rows {
        let (test, method) = (r["test"].as_str().unwrap(), r["method"].as_str().unwrap());
        let c: Vec<f64> = r["mean_costs"].as_array().unwrap().iter().map(f).collect();
        let tol = if method == "HDDP" { 1e-8 } else { 1e-6 };
        assert!(c[0] < tol, "{test} {method}: {c:?}");
        if test != "Test3" {
            assert!(c[1] > 1e-4, "{test} {method}: the conflict is real: {c:?}");
        } else if method == "HDDP" {
            assert!(c[1] < 1e-8, "{test} {method}: {c:?}");
        }
        if method == "HDDP" {
            assert_eq!(r["converged"], 1, "{r}");
        }
    }
    // The cost of an iteration: HDDP's grows about as N, POC's much faster.
    let rows = sections[2]["rows"].as_array().unwrap();
    let ratio = |k: &str| f(&rows[1][k]) / f(&rows[0][k]);
    eprintln!("N 25 → 50: HDDP ×{:.2}, POC ×{:.2}", ratio("hddp_ms_per_iteration"), ratio("poc_ms_per_iteration"));
    assert!((1.4..3.0).contains(&ratio("hddp_ms_per_iteration")), "{rows:?}");
    assert!(ratio("poc_ms_per_iteration") > 3.0, "{rows:?}");
}
