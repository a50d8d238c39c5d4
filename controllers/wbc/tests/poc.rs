//! Thesis §5.5 on the iCub's upper body: what must hold whatever the thesis's numbers. One
//! trial of Table 5.3 and the horizons 25 and 50 of the cost table keep it to a few minutes;
//! `wbc poc` (10 trials, N up to 200) is the full run. How an iteration's time grows with N
//! is a speed figure: `cargo bench -p controllers --bench hddp` measures it.

use wbc::experiments::poc::{
    cost_claims, run_tables, table_5_2_claims, table_5_3_claims, CostRow, PocRun, SolverRow, Table, WeightedRow,
};
use wbc::report::Claim;

fn verdicts(claims: &[Claim]) -> Vec<bool> {
    claims.iter().map(|c| c.holds).collect()
}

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

    // Every verdict is the pure function of the rows printed beside it, and each flips on the
    // opposite case built from those rows.
    assert_eq!(verdicts(&weighted.claims), verdicts(&table_5_2_claims(&weighted.rows)));
    assert_eq!(verdicts(&solvers.claims), verdicts(&table_5_3_claims(&solvers.rows)));
    assert_eq!(verdicts(&cost.claims), verdicts(&cost_claims(&cost.rows)));
    table_5_2_verdicts_flip(&weighted.rows);
    table_5_3_verdicts_flip(&solvers.rows);
}

/// Table 5.2's claims against their opposites: the weights in decreasing order (task 1's error
/// then grows with the row order); for the errors, a weighted solve in the prioritized place if
/// the claim holds, or the prioritized errors on tasks 2 and 3 under every weighted one's if it
/// does not; for the iterations, the weighted solve with the fewest in the prioritized place.
fn table_5_2_verdicts_flip(rows: &[WeightedRow]) {
    let measured = verdicts(&table_5_2_claims(rows));
    let (prioritized, weighted) = rows.split_last().unwrap();
    let mut reversed: Vec<WeightedRow> = weighted.iter().rev().cloned().collect();
    reversed.push(prioritized.clone());
    let swapped = |k: usize| {
        let mut r = rows.to_vec();
        let last = r.len() - 1;
        r.swap(k, last);
        r
    };
    let fewest = (0..weighted.len()).min_by_key(|&k| weighted[k].iterations).unwrap();
    let lowest_rest = (0..weighted.len())
        .min_by(|&a, &b| weighted[a].task_errors_m[1].total_cmp(&weighted[b].task_errors_m[1]))
        .unwrap();
    let opposite = [
        table_5_2_claims(&reversed)[0].holds,
        if measured[1] {
            table_5_2_claims(&swapped(lowest_rest))[1].holds
        } else {
            // Measured as failing: the prioritized solve's task 1 as it came out, tasks 2 and 3
            // 10 % under the best weighted choice's.
            let mut r = rows.to_vec();
            let best = |k: usize| weighted.iter().map(|w| w.task_errors_m[k]).fold(f64::INFINITY, f64::min);
            let last = r.len() - 1;
            r[last].task_errors_m = vec![prioritized.task_errors_m[0], 0.9 * best(1), 0.9 * best(2)];
            table_5_2_claims(&r)[1].holds
        },
        table_5_2_claims(&swapped(fewest))[2].holds,
    ];
    eprintln!("Table 5.2 verdicts {measured:?}, on the opposite cases {opposite:?}");
    for k in 0..3 {
        assert_ne!(measured[k], opposite[k], "Table 5.2 claim {k}: {rows:?}");
    }
}

/// Table 5.3's claims against their opposites: the solvers' rows swapped (speed, Test 3), and
/// for the final costs HDDP's set to POC's halved (better everywhere) against doubled.
fn table_5_3_verdicts_flip(rows: &[SolverRow]) {
    let measured = verdicts(&table_5_3_claims(rows));
    let swapped: Vec<SolverRow> = rows
        .iter()
        .map(|r| SolverRow { method: if r.method == "POC" { "HDDP".into() } else { "POC".into() }, ..r.clone() })
        .collect();
    let hddp_scaled = |factor: f64| -> Vec<SolverRow> {
        rows.iter()
            .map(|r| {
                if r.method != "HDDP" {
                    return r.clone();
                }
                let poc = rows.iter().find(|p| p.test == r.test && p.method == "POC").unwrap();
                SolverRow { mean_costs: poc.mean_costs.iter().map(|c| c * factor).collect(), ..r.clone() }
            })
            .collect()
    };
    assert!(table_5_3_claims(&hddp_scaled(0.5))[0].holds);
    assert!(!table_5_3_claims(&hddp_scaled(2.0))[0].holds);
    let opposite = [
        table_5_3_claims(&hddp_scaled(if measured[0] { 2.0 } else { 0.5 }))[0].holds,
        table_5_3_claims(&swapped)[1].holds,
        table_5_3_claims(&swapped)[2].holds,
    ];
    eprintln!("Table 5.3 verdicts {measured:?}, on the opposite cases {opposite:?}");
    for k in 0..3 {
        assert_ne!(measured[k], opposite[k], "Table 5.3 claim {k}: {rows:?}");
    }
}

/// §5.4's growth claims flip when one solver's times stand in the other's place: the figures
/// are `wbc poc --tables cost`'s at N = 25, 50, 100 (docs/thesis-results.md), so the test
/// needs no model; a missing horizon's slope is not a verdict either way.
#[test]
fn the_growth_in_n_verdicts_flip_when_the_solvers_swap() {
    let row = |n: usize, hddp_ms: f64, poc_trial_ms: f64| CostRow {
        n,
        hddp_ms_per_iteration: hddp_ms,
        hddp_iterations: 40,
        poc_ms_per_iteration: poc_trial_ms * 20.0,
        poc_ms_per_trial: poc_trial_ms,
        poc_iterations: 2,
        poc_trials: 20,
    };
    let measured = [row(25, 2.3, 1.07), row(50, 4.4, 7.5), row(100, 9.0, 79.0)];
    assert_eq!(verdicts(&cost_claims(&measured)), [true, true]);
    let swapped: Vec<CostRow> = measured
        .iter()
        .map(|r| CostRow {
            hddp_ms_per_iteration: r.poc_ms_per_trial,
            poc_ms_per_trial: r.hddp_ms_per_iteration,
            ..r.clone()
        })
        .collect();
    assert_eq!(verdicts(&cost_claims(&swapped)), [false, false]);
    // One horizon, or POC's trials too few to fit: no slope, and no claim holds.
    assert_eq!(verdicts(&cost_claims(&measured[..1])), [false, false]);
    let few: Vec<CostRow> = measured.iter().map(|r| CostRow { poc_trials: 3, ..r.clone() }).collect();
    assert_eq!(verdicts(&cost_claims(&few)), [true, false]);
}

#[test]
fn bad_tables_and_counts_are_clear_errors() {
    let opts = PocRun { trials: 1, seed: 1, horizons: vec![25], poc_iterations: 1 };
    let e = run_tables(&["5.9".into()], &opts).unwrap_err().to_string();
    assert!(e.contains("no table \"5.9\""), "{e}");
    let e = run_tables(&["cost".into()], &PocRun { horizons: vec![0], ..opts }).unwrap_err().to_string();
    assert!(e.contains("horizon"), "{e}");
}
