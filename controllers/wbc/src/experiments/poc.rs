//! `wbc poc`: thesis §5.5 on the iCub's upper body (torso 3 + arms 4 + 4, fixed base, from
//! the official URDF): Table 5.2 (classical weighted optimal control against prioritized),
//! Table 5.3 (POC against HDDP on Tests 1-3 over random target perturbations) and the cost of
//! one iteration against the horizon N. The thesis ran CoMan's upper body with targets it
//! did not publish; ours are chosen to conflict as §5.5.2 describes, so the comparison with
//! its numbers is qualitative.

use anyhow::{Context, Result};
use controllers::optimal::{
    hddp, poc, HddpOptions, PocOptions, SolveReport, StopCriteria, Task, UpperBodyProblem, UpperBodyTest, UPPER_BODY,
};

use crate::report::{CheckedAgainst, Claim};

/// §5.5.2: explicit Euler at 20 ms over N = 50 steps.
pub const DT: f64 = 0.02;
/// The horizon of §5.5.2.
pub const N: usize = 50;
/// The effort task's weight.
pub const EFFORT: f64 = UpperBodyProblem::EFFORT;

/// One report section: a table, its rows, the thesis's numbers and the claims.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Section<R> {
    /// Which table.
    pub table: String,
    /// Our rows.
    pub rows: Vec<R>,
    /// The thesis's rows.
    pub thesis: serde_json::Value,
    /// The claims, the thesis's beside ours.
    pub claims: Vec<Claim>,
    /// How the thesis's set-up was read.
    pub notes: Vec<String>,
}

/// A row of Table 5.2: one method's final errors.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct WeightedRow {
    /// `weighted w = ...` or `prioritized (POC)`.
    pub method: String,
    /// Each reaching task's distance to its target at the horizon's end (m).
    pub task_errors_m: Vec<f64>,
    /// Iterations taken.
    pub iterations: usize,
    /// The prioritized solve: iterations until every task but the effort met §5.2.4's
    /// criteria (the weighted ones are a single task).
    pub iterations_tasks_settled: Option<usize>,
    /// Wall time (s).
    pub seconds: f64,
    /// Whether the stop criteria were met.
    pub converged: bool,
}

/// A row of Table 5.3: one solver on one test, averaged over the trials.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SolverRow {
    /// `Test1`, `Test2`, `Test3`.
    pub test: String,
    /// `POC` or `HDDP`.
    pub method: String,
    /// Each task's final cost, averaged (m² for the reaching tasks).
    pub mean_costs: Vec<f64>,
    /// Iterations, averaged.
    pub mean_iterations: f64,
    /// Iterations until every task but the effort met the solver's own stop criteria (§5.2.4,
    /// with POC's ε slack): where the solve would have stopped without the effort level;
    /// averaged over the solves where they did, NaN if none did.
    pub mean_iterations_tasks_settled: f64,
    /// Wall time (s), averaged.
    pub mean_seconds: f64,
    /// Solves that met the stop criteria.
    pub converged: usize,
    /// Trials.
    pub trials: usize,
}

/// A row of the cost table: one horizon.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct CostRow {
    /// The horizon.
    pub n: usize,
    /// HDDP's time per iteration (ms).
    pub hddp_ms_per_iteration: f64,
    /// HDDP's iterations.
    pub hddp_iterations: usize,
    /// POC's time per iteration (ms).
    pub poc_ms_per_iteration: f64,
    /// POC's time per penalty trial (ms).
    pub poc_ms_per_trial: f64,
    /// POC's iterations.
    pub poc_iterations: usize,
    /// POC's penalty trials.
    pub poc_trials: usize,
}

/// The tables `wbc poc` makes.
#[derive(Clone, Debug, serde::Serialize)]
#[serde(untagged)]
pub enum Table {
    /// Table 5.2.
    Weighted(Section<WeightedRow>),
    /// Table 5.3.
    Solvers(Section<SolverRow>),
    /// The cost of an iteration against N.
    Cost(Section<CostRow>),
}

/// What `wbc poc` runs.
#[derive(Clone, Debug)]
pub struct PocRun {
    /// Table 5.3's trials per test.
    pub trials: usize,
    /// The seed of Table 5.3's target perturbations.
    pub seed: u64,
    /// The horizons of the cost table.
    pub horizons: Vec<usize>,
    /// Table 5.3's POC solves stop after this many iterations.
    pub poc_iterations: usize,
}

/// Makes `tables` (any of `5.2`, `5.3`, `cost`) on the official model's upper body.
pub fn run_tables(tables: &[String], opts: &PocRun) -> Result<Vec<Table>> {
    let wanted: Vec<&str> = tables.iter().map(|t| t.trim()).filter(|t| !t.is_empty()).collect();
    if let Some(bad) = wanted.iter().find(|t| !["5.2", "5.3", "cost"].contains(t)) {
        anyhow::bail!("no table {bad:?}: use 5.2, 5.3 or cost");
    }
    if opts.trials == 0 || opts.poc_iterations == 0 || opts.horizons.is_empty() || opts.horizons.contains(&0) {
        anyhow::bail!("--trials, --poc-iterations and every horizon must be at least 1");
    }
    crate::robots::ensure_model()?;
    let prob = problem(&wbi::icub::find_model(None, "iCubGazeboV2_5")?)?;
    wanted
        .into_iter()
        .map(|t| {
            Ok(match t {
                "5.2" => Table::Weighted(table_5_2(&prob)?),
                "5.3" => Table::Solvers(table_5_3(&prob, opts.trials, opts.seed, opts.poc_iterations)?),
                _ => Table::Cost(cost_vs_n(&prob, &opts.horizons)?),
            })
        })
        .collect()
}

/// Prints a table: one JSON object, or its notes, rows, the thesis's numbers and the claims.
pub fn print_section(t: &Table, json: bool) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string(t)?);
        return Ok(());
    }
    let (table, notes, rows, thesis, claims) = match t {
        Table::Weighted(s) => (&s.table, &s.notes, rows_json(&s.rows)?, &s.thesis, &s.claims),
        Table::Solvers(s) => (&s.table, &s.notes, rows_json(&s.rows)?, &s.thesis, &s.claims),
        Table::Cost(s) => (&s.table, &s.notes, rows_json(&s.rows)?, &s.thesis, &s.claims),
    };
    println!("== Table {table}");
    for n in notes {
        println!("  ({n})");
    }
    for r in rows {
        println!("  ours:   {r}");
    }
    println!("  thesis: {thesis}");
    crate::report::claim::print_claims(claims);
    Ok(())
}

fn rows_json<R: serde::Serialize>(rows: &[R]) -> Result<Vec<String>> {
    rows.iter().map(|r| Ok(serde_json::to_string(r)?)).collect()
}

/// A deterministic generator (xorshift64*): the trials' target perturbations.
struct Rng(u64);

impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// The upper-body problem from the official model.
pub fn problem(urdf: &std::path::Path) -> Result<UpperBodyProblem> {
    let model = wbi::Model::from_urdf_file(
        urdf,
        &wbi::ModelOptions { joints: Some(UPPER_BODY), fixed_base: true, ..Default::default() },
    )?;
    UpperBodyProblem::new(model).context("the upper-body problem")
}

fn solve(
    prob: &UpperBodyProblem,
    tasks: &mut [Task],
    use_poc: bool,
    stop: &StopCriteria,
    n: usize,
) -> Result<SolveReport> {
    let mut d = prob.dynamics(DT)?;
    let (x0, u0) = prob.initial_guess(&mut d, n)?;
    let sol = if use_poc {
        poc(&mut d, &x0, &u0, tasks, &PocOptions { stop: stop.clone(), ..Default::default() })?
    } else {
        hddp(&mut d, &x0, &u0, tasks, &HddpOptions { stop: stop.clone(), ..Default::default() })?
    };
    Ok(sol.report)
}

/// The distance errors (m) of each reaching task of Test 2's targets at a solution's end,
/// from its final state.
fn errors_of(prob: &UpperBodyProblem, final_q: &[f64]) -> Result<Vec<f64>> {
    let mut out = Vec::new();
    for (k, frame) in controllers::optimal::UPPER_BODY_FRAMES.iter().enumerate() {
        let mut reach = controllers::optimal::FrameReach::new(&prob.model, frame, prob.targets[k])?;
        let p = reach.position(final_q)?;
        out.push(
            ((p[0] - prob.targets[k][0]).powi(2)
                + (p[1] - prob.targets[k][1]).powi(2)
                + (p[2] - prob.targets[k][2]).powi(2))
            .sqrt(),
        );
    }
    Ok(out)
}

/// Table 5.2: (5.21) with w = 1e2, 1e3, 1e4 against the prioritized hierarchy, on Test 2's
/// targets, solved by POC with Table 5.1's parameters (as the thesis did).
pub fn table_5_2(prob: &UpperBodyProblem) -> Result<Section<WeightedRow>> {
    let stop = StopCriteria::coarse();
    let mut rows = Vec::new();
    for w in [1e2, 1e3, 1e4] {
        let mut tasks = vec![prob.weighted_task(w, EFFORT)?];
        let (report, q) = solve_final(prob, &mut tasks, true, &stop)?;
        let e = errors_of(prob, &q)?;
        rows.push(WeightedRow {
            method: format!("weighted w = {w:e}"),
            task_errors_m: e.clone(),
            iterations: report.iterations,
            iterations_tasks_settled: None,
            seconds: report.seconds,
            converged: report.converged,
        });
    }
    let mut tasks = prob.tasks(UpperBodyTest::Test2, &[], EFFORT)?;
    let (report, q) = solve_final(prob, &mut tasks, true, &stop)?;
    let effort: Vec<bool> = tasks.iter().map(|t| t.is_effort_only).collect();
    rows.push(WeightedRow {
        method: "prioritized (POC)".into(),
        task_errors_m: errors_of(prob, &q)?,
        iterations: report.iterations,
        iterations_tasks_settled: tasks_settled(&report, &effort, &stop, PocOptions::default().epsilon),
        seconds: report.seconds,
        converged: report.converged,
    });
    let thesis = serde_json::json!([
        {"method": "weighted w = 1e2", "task_errors_m": [530e-6, 0.142, 0.359], "iterations": 22},
        {"method": "weighted w = 1e3", "task_errors_m": [54e-6, 0.307, 0.426], "iterations": 54},
        {"method": "weighted w = 1e4", "task_errors_m": [27e-6, 0.290, 0.425], "iterations": 75},
        {"method": "prioritized", "task_errors_m": [507e-6, 0.107, 0.305], "iterations": 18},
    ]);
    let claims = table_5_2_claims(&rows);
    Ok(Section {
        table: "5.2".into(),
        rows,
        thesis,
        claims,
        notes: vec![
            "Test 2's targets (left hand, right hand, top of the torso), the effort last; (5.21) as one task w² g₁ + w g₂ + g₃ plus the same effort".into(),
            "both solved by POC with Table 5.1's parameters and stop criteria (absolute 1e-6, relative 1e-2)".into(),
            "errors are distances (m) at the horizon's end, as the thesis's table gives them".into(),
        ],
    })
}

/// Table 5.2's claims, decided from its rows: the weighted solves in increasing w, then the
/// prioritized one. A pure function, so a test can hand it the opposite case (the weights in
/// decreasing order, or a weighted row in the prioritized place) and see each verdict flip.
pub fn table_5_2_claims(rows: &[WeightedRow]) -> Vec<Claim> {
    let Some((prioritized, weighted)) = rows.split_last() else {
        return Vec::new();
    };
    let fmt = |e: &[f64]| {
        let at = |k: usize| e.get(k).copied().unwrap_or(f64::NAN);
        format!("{:.3e} m, {:.1} mm, {:.1} mm", at(0), at(1) * 1e3, at(2) * 1e3)
    };
    let err = |r: &WeightedRow, k: usize| r.task_errors_m.get(k).copied().unwrap_or(f64::NAN);
    let t1: Vec<f64> = weighted.iter().map(|r| err(r, 0)).collect();
    let decreasing = t1.len() >= 2 && t1.windows(2).all(|w| w[0] > w[1]);
    let e = &prioritized.task_errors_m;
    let lower_rest = !weighted.is_empty()
        && weighted.iter().all(|r| err(prioritized, 1) <= err(r, 1) && err(prioritized, 2) <= err(r, 2));
    let fewer = !weighted.is_empty() && weighted.iter().all(|r| prioritized.iterations <= r.iterations);
    vec![
        Claim {
            thesis: "By increasing w, the error of the primary task got lower".into(),
            ours: format!(
                "task 1 errors {} m for {}",
                t1.iter().map(|v| format!("{v:.3e}")).collect::<Vec<_>>().join(", "),
                weighted.iter().map(|r| r.method.as_str()).collect::<Vec<_>>().join(", ")
            ),
            holds: decreasing,
            against: CheckedAgainst::ThesisResult,
        },
        Claim {
            thesis: "Prioritized: an acceptable error on task 1 (0.5 mm) with smaller errors on tasks 2 and 3 than every weighted choice".into(),
            ours: format!(
                "{} {}; weighted: {}",
                prioritized.method,
                fmt(e),
                weighted.iter().map(|r| fmt(&r.task_errors_m)).collect::<Vec<_>>().join(" / ")
            ),
            holds: err(prioritized, 0) < 1e-3 && lower_rest,
            against: CheckedAgainst::ThesisResult,
        },
        Claim {
            thesis: "The prioritized solve needs fewer iterations than the weighted ones (18 against 22-75)".into(),
            ours: format!(
                "{} against {}",
                prioritized.iterations,
                weighted.iter().map(|r| r.iterations.to_string()).collect::<Vec<_>>().join(", ")
            ),
            holds: fewer,
            against: CheckedAgainst::ThesisResult,
        },
    ]
}

/// The first iteration at which every task but the effort met §5.2.4's criteria (under the
/// absolute tolerance, or changed by less than the relative one, or by no more than `slack`:
/// POC's own test adds its ε): where the solve would have stopped had the effort level not
/// been there.
pub fn tasks_settled(r: &SolveReport, effort: &[bool], stop: &StopCriteria, slack: f64) -> Option<usize> {
    let mut prev = &r.initial_costs;
    for (i, g) in r.history.iter().enumerate() {
        let met = (0..g.len()).filter(|&k| !effort.get(k).copied().unwrap_or(false)).all(|k| {
            let change = (prev[k] - g[k]).abs();
            g[k] < stop.abs_tol || change <= stop.rel_tol * prev[k].abs() || change <= slack
        });
        if met {
            return Some(i + 1);
        }
        prev = g;
    }
    None
}

fn solve_final(
    prob: &UpperBodyProblem,
    tasks: &mut [Task],
    use_poc: bool,
    stop: &StopCriteria,
) -> Result<(SolveReport, Vec<f64>)> {
    let mut d = prob.dynamics(DT)?;
    let (x0, u0) = prob.initial_guess(&mut d, N)?;
    let sol = if use_poc {
        poc(&mut d, &x0, &u0, tasks, &PocOptions { stop: stop.clone(), ..Default::default() })?
    } else {
        hddp(&mut d, &x0, &u0, tasks, &HddpOptions { stop: stop.clone(), ..Default::default() })?
    };
    let q = sol.states.last().map(|x| x.rows(0, 11).iter().copied().collect()).unwrap_or_default();
    Ok((sol.report, q))
}

/// Table 5.3: POC against HDDP on Tests 1-3, `trials` runs each with every target moved by
/// a uniform [0, 5] cm per coordinate (seeded), §5.5.5's tolerances.
pub fn table_5_3(
    prob: &UpperBodyProblem,
    trials: usize,
    seed: u64,
    poc_iterations: usize,
) -> Result<Section<SolverRow>> {
    let stop = StopCriteria::fine();
    let poc_stop = StopCriteria { max_iterations: poc_iterations, ..StopCriteria::fine() };
    let mut rng = Rng(seed.max(1));
    let mut rows = Vec::new();
    for test in [UpperBodyTest::Test1, UpperBodyTest::Test2, UpperBodyTest::Test3] {
        let mut acc: [(Vec<f64>, f64, f64, usize); 2] = Default::default();
        let mut settled: [Vec<usize>; 2] = Default::default();
        for _ in 0..trials {
            let offsets: Vec<[f64; 3]> =
                (0..3).map(|_| [0.05 * rng.uniform(), 0.05 * rng.uniform(), 0.05 * rng.uniform()]).collect();
            for (slot, use_poc) in [(0, true), (1, false)] {
                let mut tasks = prob.tasks(test, &offsets, EFFORT)?;
                let r = solve(prob, &mut tasks, use_poc, if use_poc { &poc_stop } else { &stop }, N)?;
                let effort: Vec<bool> = tasks.iter().map(|t| t.is_effort_only).collect();
                let slack = if use_poc { PocOptions::default().epsilon } else { 0.0 };
                if let Some(k) = tasks_settled(&r, &effort, &stop, slack) {
                    settled[slot].push(k);
                }
                let a = &mut acc[slot];
                if a.0.is_empty() {
                    a.0 = vec![0.0; r.costs.len()];
                }
                for (s, c) in a.0.iter_mut().zip(&r.costs) {
                    *s += c / trials as f64;
                }
                a.1 += r.iterations as f64 / trials as f64;
                a.2 += r.seconds / trials as f64;
                a.3 += r.converged as usize;
            }
        }
        for (slot, name) in [(0, "POC"), (1, "HDDP")] {
            let a = &acc[slot];
            rows.push(SolverRow {
                test: format!("{test:?}"),
                method: name.into(),
                mean_costs: a.0.clone(),
                mean_iterations: a.1,
                mean_iterations_tasks_settled: if settled[slot].is_empty() {
                    f64::NAN
                } else {
                    settled[slot].iter().sum::<usize>() as f64 / settled[slot].len() as f64
                },
                mean_seconds: a.2,
                converged: a.3,
                trials,
            });
        }
    }
    let thesis = serde_json::json!([
        {"test": "Test1", "method": "POC", "mean_costs": [4.07e-7, 1.59e-2], "mean_iterations": 13, "mean_seconds": 139.0},
        {"test": "Test1", "method": "HDDP", "mean_costs": [1.87e-8, 1.22e-2], "mean_iterations": 411, "mean_seconds": 107.0},
        {"test": "Test2", "method": "POC", "mean_costs": [5.03e-7, 1.39e-2, 2.87e-2], "mean_iterations": 28, "mean_seconds": 511.0},
        {"test": "Test2", "method": "HDDP", "mean_costs": [1.42e-8, 1.24e-2, 2.24e-2], "mean_iterations": 382, "mean_seconds": 136.0},
        {"test": "Test3", "method": "POC", "mean_costs": [6.73e-7, 1.44e-5], "mean_iterations": 21, "mean_seconds": 206.0},
        {"test": "Test3", "method": "HDDP", "mean_costs": [4.75e-9, 3.98e-9], "mean_iterations": 281, "mean_seconds": 187.0},
    ]);
    let claims = table_5_3_claims(&rows);
    Ok(Section {
        table: "5.3".into(),
        rows,
        thesis,
        claims,
        notes: vec![
            format!("{trials} trials per test, targets moved by uniform [0, 5] cm per coordinate (seed {seed}); the thesis: 100"),
            format!("POC capped at {poc_iterations} iterations (its effort level converges slowly under its penalties: a solve that meets the cap is not counted as converged); HDDP at 2000"),
            "absolute 1e-8 m², relative 1e-4 (§5.5.5); HDDP's λ₀ = 1e-6, μ₀ = 1e-9, factor 10, line search ν ← ν/2 over 8 trials starting at 4× the task's last step (our choices: the thesis gives none)".into(),
            "the thesis's CPU times are MATLAB 2012b's on a 3.2 GHz Xeon; ours one core of this machine".into(),
        ],
    })
}

/// Table 5.3's claims, decided from its rows (a POC and an HDDP row per test). A pure
/// function, so a test can swap the solvers' rows and see each verdict flip.
pub fn table_5_3_claims(rows: &[SolverRow]) -> Vec<Claim> {
    let mut tests: Vec<&str> = Vec::new();
    for r in rows {
        if !tests.contains(&r.test.as_str()) {
            tests.push(&r.test);
        }
    }
    let find = |t: &str, m: &str| rows.iter().find(|r| r.test == t && r.method == m);
    let pairs: Vec<(&str, &SolverRow, &SolverRow)> =
        tests.iter().filter_map(|t| Some((*t, find(t, "POC")?, find(t, "HDDP")?))).collect();
    let complete = !pairs.is_empty() && pairs.len() == tests.len();
    let reach = |r: &SolverRow, k: usize| r.mean_costs.get(k).copied().unwrap_or(f64::NAN);
    // The reaching tasks: every cost but the effort's, which is last.
    let levels = |r: &SolverRow| r.mean_costs.len().saturating_sub(1);
    let better: Vec<String> = pairs
        .iter()
        .map(|(t, p, h)| {
            let list =
                |r: &SolverRow| (0..levels(r)).map(|k| format!("{:.2e}", reach(r, k))).collect::<Vec<_>>().join(", ");
            format!("{t}: POC [{}] HDDP [{}]", list(p), list(h))
        })
        .collect();
    let hddp_better =
        complete && pairs.iter().all(|(_, p, h)| (0..levels(h)).all(|k| reach(h, k) <= reach(p, k) * 1.1));
    let faster = complete && pairs.iter().all(|(_, p, h)| h.mean_seconds < p.mean_seconds);
    let test3 = pairs.iter().find(|(t, _, _)| *t == "Test3");
    let (t3_poc, t3_hddp) = test3.map_or((f64::NAN, f64::NAN), |(_, p, h)| (reach(p, 1), reach(h, 1)));
    vec![
        Claim {
            thesis: "HDDP reaches slightly better final errors than POC in all three tests".into(),
            ours: format!("mean final costs (m²), within 10 %: {}", better.join("; ")),
            holds: hddp_better,
            against: CheckedAgainst::ThesisResult,
        },
        Claim {
            thesis: "HDDP is faster than POC in every test".into(),
            ours: pairs
                .iter()
                .map(|(t, p, h)| {
                    format!(
                        "{t}: HDDP {:.3} s ({:.0} it.) against POC {:.2} s ({:.0} it.)",
                        h.mean_seconds, h.mean_iterations, p.mean_seconds, p.mean_iterations
                    )
                })
                .collect::<Vec<_>>()
                .join("; "),
            holds: faster,
            against: CheckedAgainst::ThesisResult,
        },
        Claim {
            thesis:
                "Test 3 (compatible tasks): POC leaves some error, especially on the secondary task; HDDP almost none"
                    .into(),
            ours: format!("task 2: POC {t3_poc:.2e} m², HDDP {t3_hddp:.2e} m²"),
            holds: t3_poc > 10.0 * t3_hddp && t3_hddp < 1e-6,
            against: CheckedAgainst::ThesisResult,
        },
    ]
}

/// The cost of one iteration against N: HDDP (whole solves, the time per iteration) and
/// POC (one or two iterations: its full solves are kept to N ≤ 100).
pub fn cost_vs_n(prob: &UpperBodyProblem, horizons: &[usize]) -> Result<Section<CostRow>> {
    let mut rows = Vec::new();
    for &n in horizons {
        let capped = StopCriteria { max_iterations: 40, ..StopCriteria::fine() };
        let mut tasks = prob.tasks(UpperBodyTest::Test1, &[], EFFORT)?;
        let h = solve(prob, &mut tasks, false, &capped, n)?;
        let poc_iters = if n <= 100 { 2 } else { 1 };
        let mut tasks = prob.tasks(UpperBodyTest::Test1, &[], EFFORT)?;
        let p = solve(prob, &mut tasks, true, &StopCriteria { max_iterations: poc_iters, ..StopCriteria::fine() }, n)?;
        let h_ms = h.seconds / h.iterations as f64 * 1e3;
        let p_ms = p.seconds / p.iterations as f64 * 1e3;
        // POC's iterations differ in how many penalty trials (a solve and a rollout each)
        // they take; per trial is what scales with the linear algebra. Its rollouts: the
        // initial one, one per trial, one per accepted iteration.
        let trials = p.rollouts.saturating_sub(1 + p.iterations).max(1);
        let p_trial_ms = p.time_backward / trials as f64 * 1e3;
        rows.push(CostRow {
            n,
            hddp_ms_per_iteration: h_ms,
            hddp_iterations: h.iterations,
            poc_ms_per_iteration: p_ms,
            poc_ms_per_trial: p_trial_ms,
            poc_iterations: p.iterations,
            poc_trials: trials,
        });
    }
    let claims = cost_claims(&rows);
    Ok(Section {
        table: "cost-vs-N".into(),
        rows,
        thesis: serde_json::json!({"hddp": "O(N K m³)", "poc": "O(N³ K m³)"}),
        claims,
        notes: vec![
            "Test 1's hierarchy, dt = 20 ms (the horizon grows with N); HDDP capped at 40 iterations, POC at 2 (1 at N = 200)".into(),
            "POC's iterations take different numbers of penalty trials, so its slope is fitted to the time per trial".into(),
        ],
    })
}

/// §5.4's claims on the cost table, decided from its rows: HDDP's time per iteration linear in
/// N, POC's time per penalty trial cubic (log-log slopes). A pure function, so a test can hand
/// it one solver's times in the other's place and see both verdicts flip.
pub fn cost_claims(rows: &[CostRow]) -> Vec<Claim> {
    let slope = |p: &[(f64, f64)]| {
        if p.len() < 2 {
            return f64::NAN;
        }
        let n = p.len() as f64;
        let (mx, my) = (p.iter().map(|v| v.0).sum::<f64>() / n, p.iter().map(|v| v.1).sum::<f64>() / n);
        p.iter().map(|v| (v.0 - mx) * (v.1 - my)).sum::<f64>() / p.iter().map(|v| (v.0 - mx).powi(2)).sum::<f64>()
    };
    let ln = |v: usize| (v as f64).ln();
    let hddp: Vec<(f64, f64)> = rows.iter().map(|r| (ln(r.n), r.hddp_ms_per_iteration.ln())).collect();
    // The per-trial figure needs trials to spread the iteration's fixed part (Γ, ΓᵀΓ) over.
    let poc: Vec<(f64, f64)> =
        rows.iter().filter(|r| r.poc_trials >= 10).map(|r| (ln(r.n), r.poc_ms_per_trial.ln())).collect();
    let (eh, ep) = (slope(&hddp), slope(&poc));
    let all: Vec<usize> = rows.iter().map(|r| r.n).collect();
    let fitted: Vec<usize> = rows.iter().filter(|r| r.poc_trials >= 10).map(|r| r.n).collect();
    vec![
        Claim {
            thesis: "§5.4: HDDP's iteration is linear in N".into(),
            ours: format!("log-log slope {eh:.2} over N = {all:?} (linear: 0.7-1.4)"),
            holds: (0.7..=1.4).contains(&eh),
            against: CheckedAgainst::ThesisResult,
        },
        Claim {
            thesis: "§5.4: POC's iteration is cubic in N".into(),
            ours: format!(
                "log-log slope {ep:.2} of the time per penalty trial (a solve and a rollout; horizons with 10 trials or more) over N = {fitted:?} (cubic: 2.2-3.5)"
            ),
            holds: (2.2..=3.5).contains(&ep),
            against: CheckedAgainst::ThesisResult,
        },
    ]
}
