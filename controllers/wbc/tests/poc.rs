//! Thesis §5.5 on the iCub's upper body: what must hold whatever the thesis's numbers. One
//! trial of Table 5.3 and the horizons 25 and 50 of the cost table keep it to a few minutes;
//! `wbc poc` (10 trials, N up to 200) is the full run. How an iteration's time grows with N
//! is a speed figure: `cargo bench -p controllers --bench hddp` measures it.

use wbc::experiments::poc::{run_tables, PocRun, Table};

#[test]
#[ignore = "needs icub-models"]
fn the_prioritized_solvers_keep_their_priorities_on_the_icub() {
    test_support::refs::require_icub_model();
    let opts = PocRun { trials: 1, seed: 1, horizons: vec![25, 50], poc_iterations: 150 };
    let tables = run_tables(&["5.2".into(), "5.3".into(), "cost".into()], &opts).unwrap();
    let [Table::Weighted(weighted), Table::Solvers(solvers), Table::Cost(cost)] = &tables[..] else {
        panic!("three tables in order: {tables:?}");
    };
    for c in weighted.claims.iter().chain(&solvers.claims).chain(&cost.claims) {
        eprintln!("{c:?}");
    }
    // Table 5.2: the weighted solves trade task 1 for the others as w grows; the
    // prioritized one meets task 1 to within POC's ε (1e-6 m²: 1 mm).
    let e1: Vec<f64> = weighted.rows.iter().map(|r| r.task_errors_m[0]).collect();
    assert!(e1[0] > e1[1] && e1[1] > e1[2], "{e1:?}");
    assert!(e1[3] < 1.0e-3, "{e1:?}");
    // Table 5.3, for both solvers and every test: task 1 met (HDDP to its absolute
    // tolerance, POC to its ε); in the conflicting tests task 2 left with centimetres;
    // in Test 3 HDDP meets both.
    for r in &solvers.rows {
        let (test, method, c) = (r.test.as_str(), r.method.as_str(), &r.mean_costs);
        let tol = if method == "HDDP" { 1e-8 } else { 1e-6 };
        assert!(c[0] < tol, "{test} {method}: {c:?}");
        if test != "Test3" {
            assert!(c[1] > 1e-4, "{test} {method}: the conflict is real: {c:?}");
        } else if method == "HDDP" {
            assert!(c[1] < 1e-8, "{test} {method}: {c:?}");
        }
        if method == "HDDP" {
            assert_eq!(r.converged, 1, "{r:?}");
        }
    }
    // The cost table ran at both horizons.
    assert_eq!(cost.rows.iter().map(|r| r.n).collect::<Vec<_>>(), [25, 50]);
    assert!(cost.rows.iter().all(|r| r.hddp_iterations >= 1 && r.poc_iterations >= 1), "{:?}", cost.rows);
}

#[test]
fn bad_tables_and_counts_are_clear_errors() {
    let opts = PocRun { trials: 1, seed: 1, horizons: vec![25], poc_iterations: 1 };
    let e = run_tables(&["5.9".into()], &opts).unwrap_err().to_string();
    assert!(e.contains("no table \"5.9\""), "{e}");
    let e = run_tables(&["cost".into()], &PocRun { horizons: vec![0], ..opts }).unwrap_err().to_string();
    assert!(e.contains("horizon"), "{e}");
}
