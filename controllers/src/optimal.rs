//! Prioritized optimal control (thesis ch. 5): a cascade of optimal control problems (5.3)
//! over a discrete dynamics `x_{i+1} = f(x_i, u_i)`, each task minimized without changing
//! the optimum of the tasks above it. Two solvers:
//! - [`poc`]: constraint elimination (§5.2, Alg. 1-2), the whole control trajectory at once
//!   through the map `ΔX = Γ ΔU`, with the penalty-weight tuning of §5.2.3;
//! - [`hddp`]: hierarchical differential dynamic programming (§5.3, Alg. 3-4), a backward
//!   pass over the horizon per iteration, with the regularization of §5.3.4 and the
//!   lexicographic line search of §5.3.5.
//!
//! Both stop by §5.2.4's criteria (every task below an absolute cost or improving by less
//! than a relative amount). A task is a final residual `r(x_N)` with cost `‖r(x_N)‖²`
//! (a reaching task: `r = h(x_N) − h̄`) plus an effort `½ w Σ_i ‖u_i‖²`; (5.2)'s running
//! state costs are not needed by §5.5 and not built. The cost Hessians are Gauss-Newton's
//! (`2 Jᵀ J`): (5.7)'s `c_kᵀ c_k''` term and (5.15)'s second derivatives of `f` are left
//! out, as iLQR does.
//!
//! The dynamics come in through [`Dynamics`]; [`RobotDynamics`] is a fixed-base `wbi` model
//! integrated by explicit Euler, with its derivatives from the model (∂q̈/∂τ = M⁻¹ by CRBA,
//! the RNEA's partials by one-sided differences). [`finite_differences`] gives
//! any dynamics' derivatives.

use nalgebra::{DMatrix, DVector};
use thiserror::Error;

/// Why a solve could not be done.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum OcError {
    /// A vector or matrix of the wrong size.
    #[error("{what} has {got} entries, {want} expected")]
    Dimension {
        /// Which input.
        what: &'static str,
        /// Its size.
        got: usize,
        /// The size wanted.
        want: usize,
    },
    /// A configuration value out of range.
    #[error("{0}")]
    Config(String),
    /// A non-finite input.
    #[error("{0} is not finite")]
    NotFinite(&'static str),
    /// The dynamics or a task failed.
    #[error("the model: {0}")]
    Model(String),
    /// The initial trajectory is not finite (the dynamics diverge under the initial guess).
    #[error("the initial guess's trajectory is not finite at step {step}")]
    Diverged {
        /// The first step whose state is not finite.
        step: usize,
    },
}

/// A discrete-time dynamics `x' = f(x, u)`.
pub trait Dynamics {
    /// State dimension n.
    fn nx(&self) -> usize;
    /// Control dimension m.
    fn nu(&self) -> usize;
    /// `next = f(x, u)`.
    fn step(&mut self, x: &[f64], u: &[f64], next: &mut [f64]) -> Result<(), OcError>;
    /// `fx = ∂f/∂x` (n × n) and `fu = ∂f/∂u` (n × m) at `(x, u)`; by default
    /// [`finite_differences`].
    fn derivatives(
        &mut self,
        x: &[f64],
        u: &[f64],
        fx: &mut DMatrix<f64>,
        fu: &mut DMatrix<f64>,
    ) -> Result<(), OcError> {
        finite_differences(self, x, u, fx, fu)
    }
}

/// Central differences of `f` (step `1e-6 (1 + |x_j|)`): 2 (n + m) evaluations.
pub fn finite_differences<D: Dynamics + ?Sized>(
    d: &mut D,
    x: &[f64],
    u: &[f64],
    fx: &mut DMatrix<f64>,
    fu: &mut DMatrix<f64>,
) -> Result<(), OcError> {
    let (n, m) = (d.nx(), d.nu());
    let (mut xp, mut up) = (x.to_vec(), u.to_vec());
    let (mut a, mut b) = (vec![0.0; n], vec![0.0; n]);
    for j in 0..n {
        let h = 1e-6 * (1.0 + x[j].abs());
        xp[j] = x[j] + h;
        d.step(&xp, u, &mut a)?;
        xp[j] = x[j] - h;
        d.step(&xp, u, &mut b)?;
        xp[j] = x[j];
        for r in 0..n {
            fx[(r, j)] = (a[r] - b[r]) / (2.0 * h);
        }
    }
    for j in 0..m {
        let h = 1e-6 * (1.0 + u[j].abs());
        up[j] = u[j] + h;
        d.step(x, &up, &mut a)?;
        up[j] = u[j] - h;
        d.step(x, &up, &mut b)?;
        up[j] = u[j];
        for r in 0..n {
            fu[(r, j)] = (a[r] - b[r]) / (2.0 * h);
        }
    }
    Ok(())
}

/// A task's final residual `r(x_N)`: its cost is `‖r‖²`.
pub trait Residual {
    /// Its dimension p.
    fn dim(&self) -> usize;
    /// `r(x)` into `r` (p) and `∂r/∂x` into `jac` (p × n).
    fn eval(&mut self, x: &[f64], r: &mut [f64], jac: &mut DMatrix<f64>) -> Result<(), OcError>;
}

/// One level of the hierarchy: `G = ‖r(x_N)‖² + ½ effort Σ_i ‖u_i‖²`.
pub struct Task {
    /// Its name (reports).
    pub name: String,
    /// The final residual, if any.
    pub residual: Option<Box<dyn Residual>>,
    /// The effort weight w (0: none).
    pub effort: f64,
    /// A final-cost task meets §5.2.4's absolute criterion below `abs_tol`; an effort-only
    /// task only by the relative one (its cost has other units).
    pub is_effort_only: bool,
}

impl Task {
    /// A reaching task: `‖r(x_N)‖²`.
    pub fn reach(name: &str, residual: Box<dyn Residual>) -> Task {
        Task { name: name.into(), residual: Some(residual), effort: 0.0, is_effort_only: false }
    }
    /// An effort task: `½ w Σ ‖u_i‖²`.
    pub fn effort(name: &str, w: f64) -> Task {
        Task { name: name.into(), residual: None, effort: w, is_effort_only: true }
    }
}

/// Stacks weighted residuals and an effort into one task (the classical weighted optimal
/// control of (5.21): `Σ_k w_k ‖r_k‖² + ½ w_e Σ ‖u‖²`).
pub struct Weighted {
    parts: Vec<(f64, Box<dyn Residual>)>,
    scratch_r: Vec<f64>,
    scratch_j: DMatrix<f64>,
}

impl Weighted {
    /// `parts`: (weight, residual), each weight > 0; `nx` the state dimension.
    pub fn new(parts: Vec<(f64, Box<dyn Residual>)>, nx: usize) -> Weighted {
        let p = parts.iter().map(|(_, r)| r.dim()).max().unwrap_or(0);
        Weighted { parts, scratch_r: vec![0.0; p], scratch_j: DMatrix::zeros(p, nx) }
    }
}

impl Residual for Weighted {
    fn dim(&self) -> usize {
        self.parts.iter().map(|(_, r)| r.dim()).sum()
    }
    fn eval(&mut self, x: &[f64], r: &mut [f64], jac: &mut DMatrix<f64>) -> Result<(), OcError> {
        let mut row = 0;
        for (w, part) in self.parts.iter_mut() {
            let p = part.dim();
            let s = w.sqrt();
            let mut j = self.scratch_j.rows_mut(0, p).into_owned();
            part.eval(x, &mut self.scratch_r[..p], &mut j)?;
            for a in 0..p {
                r[row + a] = s * self.scratch_r[a];
                for c in 0..jac.ncols() {
                    jac[(row + a, c)] = s * j[(a, c)];
                }
            }
            row += p;
        }
        Ok(())
    }
}

/// §5.2.4's stop criteria and the iteration cap.
#[derive(Clone, Debug, PartialEq)]
pub struct StopCriteria {
    /// A task whose cost is under this has converged (m² for reaching tasks).
    pub abs_tol: f64,
    /// A task whose cost improved by less than this fraction has converged.
    pub rel_tol: f64,
    /// Iterations at most.
    pub max_iterations: usize,
}

impl StopCriteria {
    /// Table 5.1: 1e-6 and 1e-2.
    pub fn coarse() -> StopCriteria {
        StopCriteria { abs_tol: 1e-6, rel_tol: 1e-2, max_iterations: 500 }
    }
    /// §5.5.5 (Table 5.3): 1e-8 m² and 1e-4.
    pub fn fine() -> StopCriteria {
        StopCriteria { abs_tol: 1e-8, rel_tol: 1e-4, max_iterations: 2000 }
    }
}

/// How a solve ended and what it reached.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct SolveReport {
    /// Iterations taken (accepted or not).
    pub iterations: usize,
    /// Each task's final cost.
    pub costs: Vec<f64>,
    /// The initial guess's costs.
    pub initial_costs: Vec<f64>,
    /// Whether §5.2.4's criteria were met (else the iteration cap or a stall ended it).
    pub converged: bool,
    /// Whether the solver stopped because no step improved any task at the largest
    /// regularization or penalty (a local minimum, or a failure of the local model).
    pub stalled: bool,
    /// Rollouts of the dynamics (forward passes and line-search trials).
    pub rollouts: usize,
    /// Wall time (s).
    pub seconds: f64,
    /// The time spent in the dynamics' derivatives (s).
    pub time_derivatives: f64,
    /// HDDP: the backward passes (s; the derivatives and the line search apart). POC: the
    /// solver steps, i.e. Γ, the cascade of solves and their trial rollouts (derivatives
    /// included).
    pub time_backward: f64,
}

/// Simulates `u` from `x0` into `xs` (N + 1 states).
pub fn rollout<D: Dynamics + ?Sized>(
    d: &mut D,
    x0: &DVector<f64>,
    us: &[DVector<f64>],
    xs: &mut [DVector<f64>],
) -> Result<(), OcError> {
    xs[0].copy_from(x0);
    for i in 0..us.len() {
        let (a, b) = xs.split_at_mut(i + 1);
        d.step(a[i].as_slice(), us[i].as_slice(), b[0].as_mut_slice())?;
    }
    Ok(())
}

/// Each task's cost on the trajectory `(xs, us)` into `out` (`+∞` if the final state is not
/// finite).
pub fn task_costs(
    tasks: &mut [Task],
    xs: &[DVector<f64>],
    us: &[DVector<f64>],
    scratch: &mut (Vec<f64>, DMatrix<f64>),
    out: &mut [f64],
) -> Result<(), OcError> {
    let xn = xs.last().expect("a trajectory");
    let finite = xs.iter().all(|x| x.iter().all(|v| v.is_finite()));
    for (k, t) in tasks.iter_mut().enumerate() {
        if !finite {
            out[k] = f64::INFINITY;
            continue;
        }
        let mut g = 0.0;
        if let Some(r) = t.residual.as_mut() {
            let p = r.dim();
            r.eval(xn.as_slice(), &mut scratch.0[..p], &mut scratch.1)?;
            g += scratch.0[..p].iter().map(|v| v * v).sum::<f64>();
        }
        if t.effort != 0.0 {
            g += 0.5 * t.effort * us.iter().map(|u| u.norm_squared()).sum::<f64>();
        }
        out[k] = g;
    }
    Ok(())
}

fn check_problem<D: Dynamics + ?Sized>(
    d: &D,
    x0: &DVector<f64>,
    u0: &[DVector<f64>],
    tasks: &[Task],
    stop: &StopCriteria,
) -> Result<(), OcError> {
    if x0.len() != d.nx() {
        return Err(OcError::Dimension { what: "x0", got: x0.len(), want: d.nx() });
    }
    if x0.iter().any(|v| !v.is_finite()) {
        return Err(OcError::NotFinite("x0"));
    }
    if u0.is_empty() {
        return Err(OcError::Config("the horizon N must be at least 1".into()));
    }
    for u in u0 {
        if u.len() != d.nu() {
            return Err(OcError::Dimension { what: "u0", got: u.len(), want: d.nu() });
        }
        if u.iter().any(|v| !v.is_finite()) {
            return Err(OcError::NotFinite("u0"));
        }
    }
    if tasks.is_empty() {
        return Err(OcError::Config("no tasks".into()));
    }
    for t in tasks {
        if !(t.effort.is_finite() && t.effort >= 0.0) {
            return Err(OcError::Config(format!("task {}: effort weight {} must be finite and ≥ 0", t.name, t.effort)));
        }
        if t.residual.is_none() && t.effort == 0.0 {
            return Err(OcError::Config(format!("task {}: neither a residual nor an effort", t.name)));
        }
    }
    if !(stop.abs_tol.is_finite() && stop.abs_tol >= 0.0 && stop.rel_tol.is_finite() && stop.rel_tol >= 0.0) {
        return Err(OcError::Config("the stop tolerances must be finite and ≥ 0".into()));
    }
    Ok(())
}

/// What both solvers start from: the initial guess's trajectory and costs, the residuals'
/// scratch.
struct Start {
    pmax: usize,
    scratch: (Vec<f64>, DMatrix<f64>),
    us: Vec<DVector<f64>>,
    xs: Vec<DVector<f64>>,
    g: Vec<f64>,
    report: SolveReport,
}

/// Rolls the initial guess out (a trajectory that is not finite is [`OcError::Diverged`])
/// and costs it.
fn start<D: Dynamics + ?Sized>(
    d: &mut D,
    x0: &DVector<f64>,
    u0: &[DVector<f64>],
    tasks: &mut [Task],
) -> Result<Start, OcError> {
    let n = d.nx();
    let pmax = tasks.iter().filter_map(|t| t.residual.as_ref().map(|r| r.dim())).max().unwrap_or(0);
    let mut scratch = (vec![0.0; pmax], DMatrix::zeros(pmax, n));
    let us: Vec<DVector<f64>> = u0.to_vec();
    let mut xs: Vec<DVector<f64>> = vec![DVector::zeros(n); u0.len() + 1];
    rollout(d, x0, &us, &mut xs)?;
    if let Some(step) = xs.iter().position(|x| x.iter().any(|v| !v.is_finite())) {
        return Err(OcError::Diverged { step });
    }
    let mut g = vec![0.0; tasks.len()];
    task_costs(tasks, &xs, &us, &mut scratch, &mut g)?;
    let report = SolveReport { initial_costs: g.clone(), rollouts: 1, ..Default::default() };
    Ok(Start { pmax, scratch, us, xs, g, report })
}

/// HDDP's parameters (§5.3.4-5.3.5; the thesis does not give their values: ours).
#[derive(Clone, Debug, PartialEq)]
pub struct HddpOptions {
    /// The stop criteria.
    pub stop: StopCriteria,
    /// λ₀: the state-deviation regularization of (5.15)'s Q_uu and Q_xu.
    pub lambda0: f64,
    /// μ₀: the damping of the pseudo-inverses.
    pub mu0: f64,
    /// The factor a task's λ and μ are divided by after an iteration that improved it, and
    /// multiplied by after one that did not.
    pub reg_factor: f64,
    /// λ's ceiling: above it the solve ends as stalled.
    pub lambda_max: f64,
    /// The pseudo-inverse tolerance: singular values under `pinv_tol × σ_max` are zero
    /// (Table 5.1: 1e-5).
    pub pinv_tol: f64,
    /// The line search's step ratio (ν ← ν · ratio).
    pub line_search_ratio: f64,
    /// Trials per task in the line search before its ν is set to 0.
    pub line_search_trials: usize,
    /// A task's line search starts at `min(1, warm × its last accepted ν)` (1: every
    /// search from ν = 1, as §5.3.5 describes; after a failed search it starts at 1).
    pub line_search_warm: f64,
    /// The relative slack of "not increased" for the tasks above the one being stepped:
    /// `G_new ≤ max(G (1 + slack), ½ abs_tol)`.
    pub priority_slack: f64,
}

impl Default for HddpOptions {
    fn default() -> Self {
        HddpOptions {
            stop: StopCriteria::fine(),
            lambda0: 1e-6,
            mu0: 1e-9,
            reg_factor: 10.0,
            lambda_max: 1e8,
            pinv_tol: 1e-5,
            line_search_ratio: 0.5,
            line_search_trials: 8,
            line_search_warm: 4.0,
            priority_slack: 1e-6,
        }
    }
}

/// A solved trajectory: the controls, the states, the feedback gains of the last backward
/// pass (HDDP) and the report.
#[derive(Clone, Debug)]
pub struct Solution {
    /// u_0 .. u_{N−1}.
    pub controls: Vec<DVector<f64>>,
    /// x_0 .. x_N.
    pub states: Vec<DVector<f64>>,
    /// HDDP's feedback gains K_i (m × n) about `states`; empty for POC.
    pub gains: Vec<DMatrix<f64>>,
    /// How it ended.
    pub report: SolveReport,
}

/// Hierarchical DDP (Alg. 4) of `tasks` (highest priority first) from `x0` and the initial
/// controls `u0` (N of them).
pub fn hddp<D: Dynamics + ?Sized>(
    d: &mut D,
    x0: &DVector<f64>,
    u0: &[DVector<f64>],
    tasks: &mut [Task],
    opts: &HddpOptions,
) -> Result<Solution, OcError> {
    check_problem(d, x0, u0, tasks, &opts.stop)?;
    let in_range = |v: f64, lo: f64, hi: f64| v.is_finite() && v > lo && v < hi;
    if !(in_range(opts.lambda0, 0.0, f64::MAX)
        && in_range(opts.mu0, 0.0, f64::MAX)
        && in_range(opts.reg_factor, 1.0, f64::MAX)
        && in_range(opts.lambda_max, opts.lambda0, f64::INFINITY)
        && in_range(opts.pinv_tol, 0.0, 1.0)
        && in_range(opts.line_search_ratio, 0.0, 1.0)
        && opts.line_search_warm.is_finite()
        && opts.line_search_warm >= 1.0
        && opts.line_search_trials > 0
        && opts.priority_slack.is_finite()
        && opts.priority_slack >= 0.0)
    {
        return Err(OcError::Config(format!("HDDP options out of range: {opts:?}")));
    }
    let (n, m, nn, kk) = (d.nx(), d.nu(), u0.len(), tasks.len());
    let t_start = std::time::Instant::now();
    let Start { pmax, mut scratch, mut us, mut xs, mut g, mut report } = start(d, x0, u0, tasks)?;
    let mut lambda = vec![opts.lambda0; kk];
    let mut mu = vec![opts.mu0; kk];
    // Work buffers.
    let mut fx = vec![DMatrix::zeros(n, n); nn];
    let mut fu = vec![DMatrix::zeros(n, m); nn];
    let mut ff = vec![vec![DVector::zeros(m); nn]; kk];
    let mut gains = vec![DMatrix::zeros(m, n); nn];
    let mut w = BackwardWork::new(n, m, kk, pmax);
    let mut xs_try = xs.clone();
    let mut us_try = us.clone();
    let mut g_try = vec![0.0; kk];
    let mut fresh_derivatives = true;
    let mut nu_start = vec![1.0; kk];
    while report.iterations < opts.stop.max_iterations {
        report.iterations += 1;
        let t0 = std::time::Instant::now();
        if fresh_derivatives {
            for i in 0..nn {
                d.derivatives(xs[i].as_slice(), us[i].as_slice(), &mut fx[i], &mut fu[i])?;
            }
        }
        let t1 = std::time::Instant::now();
        backward(tasks, &xs, &us, &fx, &fu, &lambda, &mu, opts.pinv_tol, &mut ff, &mut gains, &mut w)?;
        report.time_derivatives += (t1 - t0).as_secs_f64();
        report.time_backward += t1.elapsed().as_secs_f64();
        // The lexicographic line search (§5.3.5): task by task, ν_k from its start (1, or
        // `line_search_warm` × its last accepted ν) down until task k improves and no task
        // above it rises. A task that meets the absolute criterion may rise while it stays
        // under half of it.
        let mut nu = vec![0.0; kk];
        let mut g_ref = g.clone();
        let mut improved = vec![false; kk];
        for k in 0..kk {
            let mut step = nu_start[k];
            for _ in 0..opts.line_search_trials {
                nu[k] = step;
                forward(d, x0, &xs, &us, &ff, &gains, &nu, &mut xs_try, &mut us_try)?;
                report.rollouts += 1;
                task_costs(tasks, &xs_try, &us_try, &mut scratch, &mut g_try)?;
                let better = g_try[k] < g_ref[k];
                let kept =
                    (0..k).all(|j| g_try[j] <= (g_ref[j] * (1.0 + opts.priority_slack)).max(0.5 * opts.stop.abs_tol));
                if better && kept {
                    improved[k] = true;
                    g_ref.copy_from_slice(&g_try);
                    break;
                }
                step *= opts.line_search_ratio;
            }
            if improved[k] {
                nu_start[k] = (nu[k] * opts.line_search_warm).min(1.0);
            } else {
                nu[k] = 0.0;
                nu_start[k] = 1.0;
            }
        }
        // §5.3.6: the regularization of a task that improved goes down, of one that did not
        // up; a task whose λ passes λ_max has stalled (nothing this local model offers helps it).
        for k in 0..kk {
            if improved[k] {
                lambda[k] = (lambda[k] / opts.reg_factor).max(opts.lambda0 * 1e-6);
                mu[k] = (mu[k] / opts.reg_factor).max(opts.mu0 * 1e-6);
            } else if lambda[k] <= opts.lambda_max {
                lambda[k] *= opts.reg_factor;
                mu[k] *= opts.reg_factor;
            }
        }
        let stalled: Vec<bool> = lambda.iter().map(|&l| l > opts.lambda_max).collect();
        if !improved.iter().any(|&b| b) {
            // Nothing improved: the same derivatives, more regularization.
            fresh_derivatives = false;
            if stalled.iter().all(|&s| s) {
                report.stalled = true;
                break;
            }
            continue;
        }
        // The accepted trajectory: the rollout of the chosen ν.
        forward(d, x0, &xs, &us, &ff, &gains, &nu, &mut xs_try, &mut us_try)?;
        report.rollouts += 1;
        std::mem::swap(&mut xs, &mut xs_try);
        std::mem::swap(&mut us, &mut us_try);
        let old = g.clone();
        task_costs(tasks, &xs, &us, &mut scratch, &mut g)?;
        fresh_derivatives = true;
        // §5.2.4 per task: under the absolute tolerance; or improved by less than the
        // relative one (a task that did not step this iteration has not converged by that);
        // or stalled.
        let done = (0..kk).all(|k| {
            (!tasks[k].is_effort_only && g[k] < opts.stop.abs_tol)
                || stalled[k]
                || (improved[k] && (old[k] - g[k]).abs() <= opts.stop.rel_tol * old[k].abs())
        });
        if done {
            report.converged = true;
            break;
        }
    }
    report.costs = g;
    report.seconds = t_start.elapsed().as_secs_f64();
    Ok(Solution { controls: us, states: xs, gains, report })
}

/// `u_i = ū_i + Σ_k ν_k δû_i^(k) − K_i (x_i − x̄_i)` simulated from `x0`.
#[allow(clippy::too_many_arguments)]
fn forward<D: Dynamics + ?Sized>(
    d: &mut D,
    x0: &DVector<f64>,
    xs: &[DVector<f64>],
    us: &[DVector<f64>],
    ff: &[Vec<DVector<f64>>],
    gains: &[DMatrix<f64>],
    nu: &[f64],
    xs_out: &mut [DVector<f64>],
    us_out: &mut [DVector<f64>],
) -> Result<(), OcError> {
    xs_out[0].copy_from(x0);
    for i in 0..us.len() {
        us_out[i].copy_from(&us[i]);
        for (k, f) in ff.iter().enumerate() {
            if nu[k] != 0.0 {
                us_out[i].axpy(nu[k], &f[i], 1.0);
            }
        }
        // dx = x_i − x̄_i, through the last state slot as scratch-free arithmetic.
        let (done, rest) = xs_out.split_at_mut(i + 1);
        let xi = &done[i];
        for r in 0..us_out[i].len() {
            let mut v = 0.0;
            for c in 0..xi.len() {
                v += gains[i][(r, c)] * (xi[c] - xs[i][c]);
            }
            us_out[i][r] -= v;
        }
        if us_out[i].iter().any(|v| !v.is_finite()) || xi.iter().any(|v| !v.is_finite()) {
            // A diverging trial: the rest of the trajectory is not finite (its costs are +∞).
            for x in rest.iter_mut() {
                x.fill(f64::NAN);
            }
            return Ok(());
        }
        d.step(xi.as_slice(), us_out[i].as_slice(), rest[0].as_mut_slice())?;
    }
    Ok(())
}

/// A task's quadratic model at a step: (Q_x, Q_u, Q_xx, Q_uu, Q_ux).
type QModel = (DVector<f64>, DVector<f64>, DMatrix<f64>, DMatrix<f64>, DMatrix<f64>);

/// The backward pass's buffers.
struct BackwardWork {
    vx: Vec<DVector<f64>>,
    vxx: Vec<DMatrix<f64>>,
    qx: DVector<f64>,
    qu: DVector<f64>,
    qxx: DMatrix<f64>,
    quu: DMatrix<f64>,
    qux: DMatrix<f64>,
    quu_reg: DMatrix<f64>,
    qux_reg: DMatrix<f64>,
    tmp_nn: DMatrix<f64>,
    a: DVector<f64>,
    kbar: DMatrix<f64>,
    nbar: DMatrix<f64>,
    r: Vec<f64>,
    jac: DMatrix<f64>,
    vec_m: DVector<f64>,
    fx_t: DMatrix<f64>,
    fu_t: DMatrix<f64>,
    fu_fu: DMatrix<f64>,
    fu_fx: DMatrix<f64>,
    fut_v: DMatrix<f64>,
    kbar_t: DMatrix<f64>,
    qux_t: DMatrix<f64>,
    qbar_u: DVector<f64>,
    mat_mn: DMatrix<f64>,
    qbar_ux: DMatrix<f64>,
    mat_mm: DMatrix<f64>,
    plain: DMatrix<f64>,
    chol: DMatrix<f64>,
    basis: DMatrix<f64>,
    diag: DVector<f64>,
    // Per task at this step: Q's kept for the value update.
    q_keep: Vec<QModel>,
}

impl BackwardWork {
    fn new(n: usize, m: usize, kk: usize, pmax: usize) -> BackwardWork {
        BackwardWork {
            vx: vec![DVector::zeros(n); kk],
            vxx: vec![DMatrix::zeros(n, n); kk],
            qx: DVector::zeros(n),
            qu: DVector::zeros(m),
            qxx: DMatrix::zeros(n, n),
            quu: DMatrix::zeros(m, m),
            qux: DMatrix::zeros(m, n),
            quu_reg: DMatrix::zeros(m, m),
            qux_reg: DMatrix::zeros(m, n),
            tmp_nn: DMatrix::zeros(n, n),
            a: DVector::zeros(m),
            kbar: DMatrix::zeros(m, n),
            nbar: DMatrix::zeros(m, m),
            r: vec![0.0; pmax],
            jac: DMatrix::zeros(pmax, n),
            vec_m: DVector::zeros(m),
            fx_t: DMatrix::zeros(n, n),
            fu_t: DMatrix::zeros(m, n),
            fu_fu: DMatrix::zeros(m, m),
            fu_fx: DMatrix::zeros(m, n),
            fut_v: DMatrix::zeros(m, n),
            kbar_t: DMatrix::zeros(n, m),
            qux_t: DMatrix::zeros(n, m),
            qbar_u: DVector::zeros(m),
            mat_mn: DMatrix::zeros(m, n),
            qbar_ux: DMatrix::zeros(m, n),
            mat_mm: DMatrix::zeros(m, m),
            plain: DMatrix::zeros(m, m),
            chol: DMatrix::zeros(m, m),
            basis: DMatrix::zeros(m, m),
            diag: DVector::zeros(m),
            q_keep: (0..kk)
                .map(|_| {
                    (
                        DVector::zeros(n),
                        DVector::zeros(m),
                        DMatrix::zeros(n, n),
                        DMatrix::zeros(m, m),
                        DMatrix::zeros(m, n),
                    )
                })
                .collect(),
        }
    }
}

/// Alg. 3: the hierarchical backward pass. For each step, from the last: each task's
/// quadratic model (5.15) from its value function, restricted by the tasks above it (5.20),
/// its feed-forward, gain and the projector onto what it leaves free; then every task's
/// value function under the combined policy (5.17)-(5.18).
#[allow(clippy::too_many_arguments)]
fn backward(
    tasks: &mut [Task],
    xs: &[DVector<f64>],
    us: &[DVector<f64>],
    fx: &[DMatrix<f64>],
    fu: &[DMatrix<f64>],
    lambda: &[f64],
    mu: &[f64],
    pinv_tol: f64,
    ff: &mut [Vec<DVector<f64>>],
    gains: &mut [DMatrix<f64>],
    w: &mut BackwardWork,
) -> Result<(), OcError> {
    let nn = us.len();
    let m = us[0].len();
    // V_N: the final costs' Gauss-Newton models.
    for (k, t) in tasks.iter_mut().enumerate() {
        w.vx[k].fill(0.0);
        w.vxx[k].fill(0.0);
        if let Some(res) = t.residual.as_mut() {
            let p = res.dim();
            let mut jac = w.jac.rows_mut(0, p).into_owned();
            res.eval(xs[nn].as_slice(), &mut w.r[..p], &mut jac)?;
            let rv = DVector::from_column_slice(&w.r[..p]);
            w.vx[k].gemv_tr(2.0, &jac, &rv, 0.0);
            w.vxx[k].gemm(2.0, &jac.transpose(), &jac, 0.0);
        }
    }
    for i in (0..nn).rev() {
        w.a.fill(0.0);
        w.kbar.fill(0.0);
        w.nbar.fill_with_identity();
        // nalgebra's gemm_tr is dot products; gemm on explicit transposes is blocked.
        fx[i].transpose_to(&mut w.fx_t);
        fu[i].transpose_to(&mut w.fu_t);
        w.fu_fu.gemm(1.0, &w.fu_t, &fu[i], 0.0);
        w.fu_fx.gemm(1.0, &w.fu_t, &fx[i], 0.0);
        for (k, t) in tasks.iter().enumerate() {
            // (5.15), with the effort's running cost ½ w ‖u‖².
            w.qx.gemv(1.0, &w.fx_t, &w.vx[k], 0.0);
            w.qu.gemv(1.0, &w.fu_t, &w.vx[k], 0.0);
            w.qu.axpy(t.effort, &us[i], 1.0);
            w.tmp_nn.gemm(1.0, &w.vxx[k], &fx[i], 0.0);
            w.qxx.gemm(1.0, &w.fx_t, &w.tmp_nn, 0.0);
            w.fut_v.gemm(1.0, &w.fu_t, &w.vxx[k], 0.0);
            w.quu.gemm(1.0, &w.fut_v, &fu[i], 0.0);
            w.qux.gemm(1.0, &w.fut_v, &fx[i], 0.0);
            for j in 0..m {
                w.quu[(j, j)] += t.effort;
            }
            // §5.3.4: λ on the state deviations, fuᵀ(V_xx + λ I)fu and fuᵀ(V_xx + λ I)fx.
            w.quu_reg.copy_from(&w.quu);
            let l = lambda[k];
            w.quu_reg.zip_apply(&w.fu_fu, |a, b| *a += l * b);
            w.qux_reg.copy_from(&w.qux);
            w.qux_reg.zip_apply(&w.fu_fx, |a, b| *a += l * b);
            // (5.20) in the free directions N̄: Q̄_u = N̄ (Q_u + Q_uu a), Q̄_uu = N̄ Q_uu N̄,
            // Q̄_ux = N̄ (Q_ux − Q_uu K̄).
            w.vec_m.copy_from(&w.qu);
            w.vec_m.gemv(1.0, &w.quu_reg, &w.a, 1.0);
            w.qbar_u.gemv(1.0, &w.nbar, &w.vec_m, 0.0);
            w.mat_mn.copy_from(&w.qux_reg);
            w.mat_mn.gemm(-1.0, &w.quu_reg, &w.kbar, 1.0);
            w.qbar_ux.gemm(1.0, &w.nbar, &w.mat_mn, 0.0);
            // The task's directions: the range of the plain N̄ Q_uu N̄ (pinv_tol).
            w.mat_mm.gemm(1.0, &w.quu, &w.nbar, 0.0);
            w.plain.gemm(1.0, &w.nbar, &w.mat_mm, 0.0);
            let rank = range_basis(&w.plain, pinv_tol, &mut w.chol, &mut w.basis, &mut w.diag);
            if rank > 0 {
                let basis = w.basis.columns(0, rank);
                // The regularized model restricted to those directions, its damped inverse.
                let reduced = basis.transpose() * &w.quu_reg * basis;
                let inv = damped_inverse(&reduced, mu[k]);
                let proj = basis * inv * basis.transpose();
                let du = -(&proj * &w.qbar_u);
                w.a += &du;
                w.kbar.gemm(1.0, &proj, &w.qbar_ux, 1.0);
                w.nbar.gemm(-1.0, &basis, &basis.transpose(), 1.0);
                ff[k][i].copy_from(&du);
            } else {
                ff[k][i].fill(0.0);
            }
            let keep = &mut w.q_keep[k];
            keep.0.copy_from(&w.qx);
            keep.1.copy_from(&w.qu);
            keep.2.copy_from(&w.qxx);
            keep.3.copy_from(&w.quu);
            keep.4.copy_from(&w.qux);
        }
        gains[i].copy_from(&w.kbar);
        // Every task's value function under the combined policy δu = a − K̄ δx.
        w.kbar.transpose_to(&mut w.kbar_t);
        for k in 0..tasks.len() {
            let (qx, qu, qxx, quu, qux) = &w.q_keep[k];
            // V_x = Q_x − K̄ᵀ (Q_u + Q_uu a) + Q_xu a.
            w.vec_m.copy_from(qu);
            w.vec_m.gemv(1.0, quu, &w.a, 1.0);
            w.vx[k].copy_from(qx);
            w.vx[k].gemv(-1.0, &w.kbar_t, &w.vec_m, 1.0);
            qux.transpose_to(&mut w.qux_t);
            w.vx[k].gemv(1.0, &w.qux_t, &w.a, 1.0);
            // V_xx = Q_xx + K̄ᵀ Q_uu K̄ − Q_xu K̄ − K̄ᵀ Q_ux, symmetrized against round-off.
            w.mat_mn.gemm(1.0, quu, &w.kbar, 0.0);
            w.mat_mn.zip_apply(qux, |a, b| *a -= 2.0 * b);
            // K̄ᵀ (Q_uu K̄ − 2 Q_ux) is V_xx − Q_xx up to the transposed cross term's symmetry.
            w.tmp_nn.gemm(1.0, &w.kbar_t, &w.mat_mn, 0.0);
            let vxx = &mut w.vxx[k];
            for r in 0..vxx.nrows() {
                for c in 0..vxx.ncols() {
                    vxx[(r, c)] = qxx[(r, c)] + 0.5 * (w.tmp_nn[(r, c)] + w.tmp_nn[(c, r)]);
                }
            }
        }
    }
    Ok(())
}

/// An orthonormal basis of the range of the symmetric positive semi-definite `a` into the
/// first columns of `basis`; returns its dimension. Cholesky with diagonal pivoting stops at
/// the first pivot under `tol ×` the largest diagonal entry (rank-revealing for these
/// matrices, and far cheaper than an eigen-decomposition); the factor's columns, which span
/// the range, are then orthonormalized (modified Gram-Schmidt, twice).
fn range_basis(
    a: &DMatrix<f64>,
    tol: f64,
    l: &mut DMatrix<f64>,
    basis: &mut DMatrix<f64>,
    diag: &mut DVector<f64>,
) -> usize {
    let m = a.nrows();
    for j in 0..m {
        diag[j] = a[(j, j)];
    }
    let top = diag.iter().copied().fold(0.0f64, f64::max);
    if !(top > 0.0 && top.is_finite()) {
        return 0;
    }
    // A pivot taken is marked by a −∞ diagonal: no flags to allocate.
    let mut rank = 0;
    for k in 0..m {
        let (mut p, mut best) = (usize::MAX, 0.0);
        for j in 0..m {
            if diag[j] > best {
                best = diag[j];
                p = j;
            }
        }
        if p == usize::MAX || best <= tol * top {
            break;
        }
        diag[p] = f64::NEG_INFINITY;
        let s = best.sqrt();
        for i in 0..m {
            let mut v = a[(i, p)];
            for t in 0..k {
                v -= l[(i, t)] * l[(p, t)];
            }
            l[(i, k)] = v / s;
        }
        for i in 0..m {
            if diag[i].is_finite() {
                diag[i] -= l[(i, k)] * l[(i, k)];
            }
        }
        rank = k + 1;
    }
    for k in 0..rank {
        for i in 0..m {
            basis[(i, k)] = l[(i, k)];
        }
        for _pass in 0..2 {
            for t in 0..k {
                let dot: f64 = (0..m).map(|i| basis[(i, t)] * basis[(i, k)]).sum();
                for i in 0..m {
                    basis[(i, k)] -= dot * basis[(i, t)];
                }
            }
        }
        let norm = (0..m).map(|i| basis[(i, k)] * basis[(i, k)]).sum::<f64>().sqrt();
        if norm.is_nan() || norm <= 0.0 {
            return k;
        }
        for i in 0..m {
            basis[(i, k)] /= norm;
        }
    }
    rank
}

/// The damped inverse `(H² + μ² I)⁻¹ H` of a symmetric positive definite `H` ([57]'s damped
/// least squares, `Σ σ/(σ² + μ²) v vᵀ`), by Cholesky; an eigen-decomposition if that fails.
fn damped_inverse(h: &DMatrix<f64>, mu: f64) -> DMatrix<f64> {
    let n = h.nrows();
    let mut h2 = h * h;
    for j in 0..n {
        h2[(j, j)] += mu * mu;
    }
    if let Some(c) = h2.cholesky() {
        return c.solve(h);
    }
    let eig = nalgebra::SymmetricEigen::new((h + h.transpose()) * 0.5);
    let mut out = DMatrix::zeros(n, n);
    for j in 0..n {
        let s = eig.eigenvalues[j];
        if s > 0.0 {
            let v = eig.eigenvectors.column(j);
            out.ger(s / (s * s + mu * mu), &v, &v, 1.0);
        }
    }
    out
}

/// POC's parameters (Table 5.1).
#[derive(Clone, Debug, PartialEq)]
pub struct PocOptions {
    /// The stop criteria.
    pub stop: StopCriteria,
    /// Initial s_k (the state-deviation penalty of (5.6)).
    pub s0: f64,
    /// Initial r_k (the control-deviation penalty).
    pub r0: f64,
    /// μ: the penalties' factor (§5.2.3).
    pub factor: f64,
    /// ε: how much a task's cost may rise over its nominal value.
    pub epsilon: f64,
    /// The pseudo-inverse tolerance (relative singular values).
    pub pinv_tol: f64,
    /// Penalty trials per task and iteration at most (each a solve and a rollout).
    pub max_trials: usize,
}

impl Default for PocOptions {
    fn default() -> Self {
        PocOptions {
            stop: StopCriteria::coarse(),
            s0: 1.0,
            r0: 1e-2,
            factor: 1.5,
            epsilon: 1e-6,
            pinv_tol: 1e-5,
            max_trials: 40,
        }
    }
}

/// Prioritized optimal control by constraint elimination (Alg. 2, with Alg. 1 as its
/// solver step) of `tasks` from `x0` and the initial controls `u0`.
///
/// Each level minimizes (5.11)'s quadratic over `ΔU = ΔU_prev + Z y`, `Z` an orthonormal
/// basis of what the levels above leave free: `y = (Zᵀ S Z)⁻¹ Zᵀ (d − S ΔU_prev)`, the
/// exact minimizer (Alg. 1's `(S P)⁺ (d − S ΔU)` is a least-squares solution of a different
/// system). `Z` then loses the directions of `T_k Z`'s range (`P ← P − (T P)⁺ T P`).
pub fn poc<D: Dynamics + ?Sized>(
    d: &mut D,
    x0: &DVector<f64>,
    u0: &[DVector<f64>],
    tasks: &mut [Task],
    opts: &PocOptions,
) -> Result<Solution, OcError> {
    check_problem(d, x0, u0, tasks, &opts.stop)?;
    let ok = opts.factor.is_finite()
        && opts.factor > 1.0
        && opts.s0.is_finite()
        && opts.s0 > 0.0
        && opts.r0.is_finite()
        && opts.r0 > 0.0
        && opts.epsilon.is_finite()
        && opts.epsilon >= 0.0
        && opts.pinv_tol > 0.0
        && opts.pinv_tol < 1.0
        && opts.max_trials > 0;
    if !ok {
        return Err(OcError::Config(format!("POC options out of range: {opts:?}")));
    }
    let (n, m, nn, kk) = (d.nx(), d.nu(), u0.len(), tasks.len());
    let mn = m * nn;
    let t_start = std::time::Instant::now();
    let Start { pmax: _, mut scratch, mut us, mut xs, mut g, mut report } = start(d, x0, u0, tasks)?;
    let mut s_pen = vec![opts.s0; kk];
    let mut r_pen = vec![opts.r0; kk];
    let mut fx = DMatrix::zeros(n, n);
    let mut fu = DMatrix::zeros(n, m);
    let mut gamma = DMatrix::<f64>::zeros(n * nn, mn);
    let mut xs_try = xs.clone();
    let mut us_try = us.clone();
    let mut g_try = vec![0.0; kk];
    while report.iterations < opts.stop.max_iterations {
        report.iterations += 1;
        // Γ: row block i (x_{i+1}) = A_i (row block i − 1) + B_i in column block i.
        let t_lin = std::time::Instant::now();
        gamma.fill(0.0);
        for i in 0..nn {
            let t0 = std::time::Instant::now();
            d.derivatives(xs[i].as_slice(), us[i].as_slice(), &mut fx, &mut fu)?;
            report.time_derivatives += t0.elapsed().as_secs_f64();
            if i > 0 {
                let prev = gamma.rows(n * (i - 1), n).columns(0, m * i).into_owned();
                let mut blk = gamma.view_mut((n * i, 0), (n, m * i));
                blk.gemm(1.0, &fx, &prev, 0.0);
            }
            gamma.view_mut((n * i, m * i), (n, m)).copy_from(&fu);
        }
        let gamma_n = gamma.rows(n * (nn - 1), n).into_owned();
        let ubar = DVector::from_iterator(mn, us.iter().flat_map(|u| u.iter().copied()));
        // Each task's G_k = c'_k Γ (c = √2 r: G = ½‖c‖²) and d_k = −G_kᵀ c − E_k Ū.
        let mut gk: Vec<DMatrix<f64>> = Vec::with_capacity(kk);
        let mut dk: Vec<DVector<f64>> = Vec::with_capacity(kk);
        for t in tasks.iter_mut() {
            let (gmat, c) = match t.residual.as_mut() {
                Some(res) => {
                    let p = res.dim();
                    let mut jac = DMatrix::zeros(p, n);
                    let mut r = vec![0.0; p];
                    res.eval(xs[nn].as_slice(), &mut r, &mut jac)?;
                    let s2 = std::f64::consts::SQRT_2;
                    (&jac * &gamma_n * s2, DVector::from_vec(r) * s2)
                }
                None => (DMatrix::zeros(0, mn), DVector::zeros(0)),
            };
            let dv = -(gmat.transpose() * &c) - &ubar * t.effort;
            gk.push(gmat);
            dk.push(dv);
        }
        // ΓᵀΓ, for every level's s ‖ΔX‖².
        let gtg = gamma.transpose() * &gamma;
        // The directions the levels above fix, orthonormal (mN × c): each level keeps
        // Vᵀ ΔU = Vᵀ ΔU_prev, i.e. moves in their null space only.
        let mut v = DMatrix::<f64>::zeros(mn, 0);
        let mut du = DVector::<f64>::zeros(mn);
        let mut improved_any = false;
        // Each task's cost after the levels solved so far (the nominal's to start).
        let mut g_level = g.clone();
        for k in 0..kk {
            if v.ncols() >= mn {
                break;
            }
            let effort = tasks[k].effort;
            let vt_du = v.transpose() * &du;
            // (5.11) by its KKT conditions: min ½ ΔUᵀ S ΔU − d_kᵀ ΔU s.t. Vᵀ ΔU = Vᵀ ΔU_prev,
            // S = G_kᵀ G_k + E_k + s ΓᵀΓ + r I: ΔU = S⁻¹ (d_k − V λ) with
            // (Vᵀ S⁻¹ V) λ = Vᵀ S⁻¹ d_k − Vᵀ ΔU_prev.
            let trial = |s: f64, r: f64| -> Option<DVector<f64>> {
                let mut sm = gk[k].transpose() * &gk[k];
                sm.zip_apply(&gtg, |a, b| *a += s * b);
                for j in 0..mn {
                    sm[(j, j)] += r + effort;
                }
                let chol = sm.cholesky()?;
                let sd = chol.solve(&dk[k]);
                if v.ncols() == 0 {
                    return Some(sd);
                }
                let sv = chol.solve(&v);
                let schur = v.transpose() * &sv;
                let lam = schur.cholesky()?.solve(&(v.transpose() * &sd - &vt_du));
                Some(sd - sv * lam)
            };
            // §5.2.3: raise the penalties until the costs do not rise (above ε) and task k
            // improves; then lower them while task k keeps improving.
            let mut best: Option<(DVector<f64>, f64, Vec<f64>)> = None;
            let mut trials = 0;
            let mut going_down = false;
            while trials < opts.max_trials {
                trials += 1;
                let Some(cand) = trial(s_pen[k], r_pen[k]) else {
                    s_pen[k] *= opts.factor;
                    r_pen[k] *= opts.factor;
                    continue;
                };
                for i in 0..nn {
                    us_try[i].copy_from(&(&us[i] + cand.rows(m * i, m)));
                }
                rollout(d, x0, &us_try, &mut xs_try)?;
                report.rollouts += 1;
                task_costs(tasks, &xs_try, &us_try, &mut scratch, &mut g_try)?;
                // Task k against its cost after the levels above (whose steps may have raised
                // it); those levels against what they reached, within ε.
                let ok = g_try[k] < g_level[k] && (0..k).all(|j| g_try[j] - g_level[j] <= opts.epsilon);
                let better_than_best = best.as_ref().is_none_or(|b| g_try[k] < b.1);
                if ok && better_than_best {
                    best = Some((cand, g_try[k], g_try.clone()));
                    going_down = true;
                    s_pen[k] /= opts.factor;
                    r_pen[k] /= opts.factor;
                } else if going_down {
                    // The last decrease went too far: back to the best one's penalties.
                    s_pen[k] *= opts.factor;
                    r_pen[k] *= opts.factor;
                    break;
                } else {
                    s_pen[k] *= opts.factor;
                    r_pen[k] *= opts.factor;
                }
            }
            if let Some((cand, _, costs)) = best {
                du = cand;
                g_level = costs;
                improved_any = true;
            }
            // Penalties that ran away (a level that could not improve) start over.
            if !(s_pen[k] <= opts.s0 * 1e12 && s_pen[k] >= opts.s0 * 1e-12) {
                s_pen[k] = opts.s0;
                r_pen[k] = opts.r0;
            }
            // P ← P − (T P)⁺ T P: the directions of T_k's range join V (its rows [G_k; √E_k]):
            // an effort fixes everything left.
            if effort > 0.0 {
                break;
            }
            v = extend_basis(&v, &gk[k], opts.pinv_tol);
        }
        report.time_backward += t_lin.elapsed().as_secs_f64();
        if !improved_any {
            report.stalled = true;
            break;
        }
        for (i, u) in us.iter_mut().enumerate() {
            *u += du.rows(m * i, m);
        }
        rollout(d, x0, &us, &mut xs)?;
        report.rollouts += 1;
        let old = g.clone();
        task_costs(tasks, &xs, &us, &mut scratch, &mut g)?;
        // §5.2.4, and: a task whose cost moved by no more than ε has converged too. The
        // levels below may raise it by up to ε each iteration, so one held in that band would
        // otherwise meet neither criterion.
        let within_slack = (0..kk).all(|k| {
            (old[k] - g[k]).abs() <= opts.epsilon
                || (!tasks[k].is_effort_only && g[k] < opts.stop.abs_tol)
                || (old[k] - g[k]).abs() <= opts.stop.rel_tol * old[k].abs()
        });
        if within_slack {
            report.converged = true;
            break;
        }
    }
    report.costs = g;
    report.seconds = t_start.elapsed().as_secs_f64();
    Ok(Solution { controls: us, states: xs, gains: Vec::new(), report })
}

/// `v` (n × c, orthonormal columns) extended by the directions of `rows`' rows (p × n) it
/// does not already hold: modified Gram-Schmidt, twice, a direction kept when what is left
/// of it is above `tol ×` the largest row norm.
fn extend_basis(v: &DMatrix<f64>, rows: &DMatrix<f64>, tol: f64) -> DMatrix<f64> {
    let n = v.nrows();
    let top = (0..rows.nrows()).map(|r| rows.row(r).norm()).fold(0.0f64, f64::max);
    let mut cols: Vec<DVector<f64>> = (0..v.ncols()).map(|c| v.column(c).into_owned()).collect();
    let fixed = cols.len();
    for r in 0..rows.nrows() {
        let mut w: DVector<f64> = rows.row(r).transpose();
        for _pass in 0..2 {
            for c in &cols {
                let dot = c.dot(&w);
                w.axpy(-dot, c, 1.0);
            }
        }
        let norm = w.norm();
        if top > 0.0 && norm > tol * top {
            cols.push(w / norm);
        }
    }
    if cols.len() == fixed {
        return v.clone();
    }
    DMatrix::from_fn(n, cols.len(), |i, c| cols[c][i])
}

/// A fixed-base `wbi` model as `x = (q, q̇)`, `u = τ`, integrated by explicit Euler:
/// `q' = q + dt q̇`, `q̇' = q̇ + dt q̈(q, q̇, τ)` (ABA). Joint damping is left out (the
/// thesis's model has none, and 1 N m s/rad on the iCub's light links is stiff at 20 ms).
pub struct RobotDynamics {
    model: wbi::Model,
    data: wbi::Data,
    st: wbi::State,
    tau: DVector<f64>,
    qdd: DVector<f64>,
    m_inv: DMatrix<f64>,
    rnea_p: DVector<f64>,
    rnea_m: DVector<f64>,
    qdd_col: DVector<f64>,
    /// The Euler step (s).
    pub dt: f64,
}

impl RobotDynamics {
    /// The dynamics of `model` (fixed base) with step `dt`.
    pub fn new(model: wbi::Model, dt: f64) -> Result<RobotDynamics, OcError> {
        if model.base_dofs() != 0 {
            return Err(OcError::Config("RobotDynamics needs a fixed-base model".into()));
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(OcError::Config(format!("dt = {dt} must be finite and > 0")));
        }
        let n = model.n_joints();
        Ok(RobotDynamics {
            data: wbi::Data::new(&model),
            st: wbi::State::zeros(&model),
            tau: DVector::zeros(n),
            qdd: DVector::zeros(n),
            m_inv: DMatrix::zeros(n, n),
            rnea_p: DVector::zeros(n),
            rnea_m: DVector::zeros(n),
            qdd_col: DVector::zeros(n),
            dt,
            model,
        })
    }

    /// The model.
    pub fn model(&self) -> &wbi::Model {
        &self.model
    }

    fn set(&mut self, x: &[f64]) {
        let n = self.model.n_joints();
        self.st.joint_pos.copy_from_slice(&x[..n]);
        self.st.nu.copy_from_slice(&x[n..]);
    }

    /// The gravity torques at `q` (the initial guess of §5.5.2).
    pub fn gravity(&mut self, q: &[f64]) -> Result<DVector<f64>, OcError> {
        self.st.joint_pos.copy_from_slice(q);
        self.st.nu.fill(0.0);
        wbi::dynamics::gravity_forces(&self.model, &mut self.data, &self.st)
            .map_err(|e| OcError::Model(e.to_string()))?;
        Ok(self.data.tau.clone())
    }

    /// The RNEA's torques at the current state for `qdd` into `out`.
    fn rnea_into(&mut self, which: bool) -> Result<(), OcError> {
        wbi::dynamics::rnea(&self.model, &mut self.data, &self.st, &self.qdd, None)
            .map_err(|e| OcError::Model(e.to_string()))?;
        if which {
            self.rnea_p.copy_from(&self.data.tau);
        } else {
            self.rnea_m.copy_from(&self.data.tau);
        }
        Ok(())
    }
}

impl Dynamics for RobotDynamics {
    fn nx(&self) -> usize {
        2 * self.model.n_joints()
    }
    fn nu(&self) -> usize {
        self.model.n_joints()
    }
    fn step(&mut self, x: &[f64], u: &[f64], next: &mut [f64]) -> Result<(), OcError> {
        let n = self.model.n_joints();
        if x.len() != 2 * n || u.len() != n || next.len() != 2 * n {
            return Err(OcError::Dimension { what: "x, u or next", got: x.len(), want: 2 * n });
        }
        self.set(x);
        self.tau.copy_from_slice(u);
        wbi::dynamics::aba(&self.model, &mut self.data, &self.st, &self.tau)
            .map_err(|e| OcError::Model(e.to_string()))?;
        for j in 0..n {
            next[j] = x[j] + self.dt * x[n + j];
            next[n + j] = x[n + j] + self.dt * self.data.nu_dot[j];
        }
        Ok(())
    }

    /// `fu = [0; dt M⁻¹]` (CRBA); `fx = [[I, dt I], [dt ∂q̈/∂q, I + dt ∂q̈/∂q̇]]` with
    /// `∂q̈/∂(q, q̇) = −M⁻¹ ∂RNEA/∂(q, q̇)` at the current q̈, the RNEA's partials by
    /// one-sided differences.
    fn derivatives(
        &mut self,
        x: &[f64],
        u: &[f64],
        fx: &mut DMatrix<f64>,
        fu: &mut DMatrix<f64>,
    ) -> Result<(), OcError> {
        let n = self.model.n_joints();
        self.set(x);
        self.tau.copy_from_slice(u);
        wbi::dynamics::aba(&self.model, &mut self.data, &self.st, &self.tau)
            .map_err(|e| OcError::Model(e.to_string()))?;
        self.qdd.copy_from(&self.data.nu_dot);
        wbi::dynamics::crba(&self.model, &mut self.data, &self.st).map_err(|e| OcError::Model(e.to_string()))?;
        self.m_inv.copy_from(&self.data.mass_matrix);
        if !self.m_inv.try_inverse_mut() {
            return Err(OcError::Model("M is singular".into()));
        }
        fx.fill(0.0);
        fu.fill(0.0);
        for j in 0..n {
            fx[(j, j)] = 1.0;
            fx[(j, n + j)] = self.dt;
            fx[(n + j, n + j)] = 1.0;
            for r in 0..n {
                fu[(n + r, j)] = self.dt * self.m_inv[(r, j)];
            }
        }
        // The RNEA at the point, then one-sided differences (n + n calls): the RNEA is
        // quadratic in q̇ and smooth in q, and a Gauss-Newton model needs no more.
        self.rnea_into(false)?;
        let mut col = DVector::zeros(n);
        for j in 0..2 * n {
            let base = x[j];
            let h = 1e-7 * (1.0 + base.abs());
            if j < n {
                self.st.joint_pos[j] = base + h;
            } else {
                self.st.nu[j - n] = base + h;
            }
            self.rnea_into(true)?;
            if j < n {
                self.st.joint_pos[j] = base;
            } else {
                self.st.nu[j - n] = base;
            }
            for r in 0..n {
                col[r] = (self.rnea_p[r] - self.rnea_m[r]) / h;
            }
            // ∂q̈/∂x_j = −M⁻¹ ∂RNEA/∂x_j.
            self.qdd_col.gemv(1.0, &self.m_inv, &col, 0.0);
            for r in 0..n {
                fx[(n + r, j)] -= self.dt * self.qdd_col[r];
            }
        }
        Ok(())
    }
}

/// The reaching residual `h(q) − h̄` of a frame's origin (world), on the `q` half of a
/// [`RobotDynamics`] state.
pub struct FrameReach {
    model: wbi::Model,
    data: wbi::Data,
    st: wbi::State,
    frame: usize,
    /// The target h̄ (m, world).
    pub target: [f64; 3],
}

impl FrameReach {
    /// The frame `name` of `model` (fixed base) reaching `target`.
    pub fn new(model: &wbi::Model, name: &str, target: [f64; 3]) -> Result<FrameReach, OcError> {
        let frame = model.frame(name).ok_or_else(|| OcError::Config(format!("no frame {name:?}")))?;
        if target.iter().any(|v| !v.is_finite()) {
            return Err(OcError::NotFinite("the target"));
        }
        Ok(FrameReach {
            data: wbi::Data::new(model),
            st: wbi::State::zeros(model),
            model: model.clone(),
            frame,
            target,
        })
    }

    /// The frame's position at `q`.
    pub fn position(&mut self, q: &[f64]) -> Result<[f64; 3], OcError> {
        self.st.joint_pos.copy_from_slice(q);
        wbi::dynamics::forward_kinematics(&self.model, &mut self.data, &self.st)
            .map_err(|e| OcError::Model(e.to_string()))?;
        let p = wbi::dynamics::frame_pose(&self.model, &self.data, self.frame)
            .map_err(|e| OcError::Model(e.to_string()))?
            .pos;
        Ok([p.x, p.y, p.z])
    }
}

impl Residual for FrameReach {
    fn dim(&self) -> usize {
        3
    }
    fn eval(&mut self, x: &[f64], r: &mut [f64], jac: &mut DMatrix<f64>) -> Result<(), OcError> {
        let n = self.model.n_joints();
        let p = self.position(&x[..n])?;
        for a in 0..3 {
            r[a] = p[a] - self.target[a];
        }
        wbi::dynamics::frame_jacobian(&self.model, &mut self.data, &self.st, self.frame)
            .map_err(|e| OcError::Model(e.to_string()))?;
        jac.fill(0.0);
        for a in 0..3 {
            for c in 0..n {
                jac[(a, c)] = self.data.jacobian[(a, c)];
            }
        }
        Ok(())
    }
}

/// The iCub's upper body of §5.5 (torso 3 + arms 4 + 4, fixed base), in this joint order:
/// the first eleven of the thesis's joints.
pub const UPPER_BODY: &[&str] = wbi::icub::THESIS_JOINTS.split_at(11).0;

/// The frames of §5.5.2's tasks, in priority order: the left hand, the right hand, the top
/// of the torso (the neck's base).
pub const UPPER_BODY_FRAMES: [&str; 3] = ["l_hand", "r_hand", "neck_1"];

/// §5.5.5's tests.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum UpperBodyTest {
    /// Two conflicting reaching tasks (left hand, right hand), then the effort.
    Test1,
    /// Three conflicting reaching tasks (left hand, right hand, top of the torso), then the
    /// effort.
    Test2,
    /// Two compatible reaching tasks (left hand, right hand), then the effort.
    Test3,
}

/// §5.5's problem on the iCub: the start, and targets that make the tasks conflict as
/// §5.5.2 describes (each reached by a configuration of its own, none by one configuration)
/// or, for Test 3, agree (both hands' positions in one configuration). The thesis did not
/// publish its CoMan targets.
#[derive(Clone, Debug)]
pub struct UpperBodyProblem {
    /// The fixed-base model of [`UPPER_BODY`].
    pub model: wbi::Model,
    /// The start (at rest): arms forward and bent.
    pub q0: Vec<f64>,
    /// The conflicting targets of [`UPPER_BODY_FRAMES`] (m, world).
    pub targets: [[f64; 3]; 3],
    /// Test 3's compatible hand targets.
    pub compatible: [[f64; 3]; 2],
    /// The configurations the targets were taken from.
    pub target_configurations: Vec<Vec<f64>>,
}

impl UpperBodyProblem {
    /// The configuration the run starts from.
    pub const START: [f64; 11] = [0.0, 0.0, 0.0, -0.5, 0.4, 0.0, 0.8, -0.5, 0.4, 0.0, 0.8];
    /// The left hand's target configuration: the torso rolled to the left hand's side to its
    /// limit, the left arm stretched out sideways (the elbow near its straightest): the left
    /// hand as far out to its side as it goes.
    pub const LEFT: [f64; 11] = [0.0, 0.5, 0.0, 0.0, 2.07, 0.0, 0.27, -0.5, 0.4, 0.0, 0.8];
    /// The right hand's: the mirror image. The two targets are farther apart than the hands
    /// can be in any one configuration.
    pub const RIGHT: [f64; 11] = [0.0, -0.5, 0.0, -0.5, 0.4, 0.0, 0.8, 0.0, 2.07, 0.0, 0.27];
    /// The top of the torso's: pitched far forward.
    pub const TOP: [f64; 11] = [0.9, 0.0, 0.0, -0.5, 0.4, 0.0, 0.8, -0.5, 0.4, 0.0, 0.8];
    /// The effort task's weight, `½ w Σ ‖τ_i‖²` (the thesis gives none).
    pub const EFFORT: f64 = 1e-4;
    /// Test 3's: one configuration for both hands.
    pub const BOTH: [f64; 11] = [0.2, 0.1, 0.1, -0.9, 0.5, 0.2, 0.6, -0.9, 0.5, 0.2, 0.6];

    /// The problem on `model` (the fixed-base upper body, [`UPPER_BODY`] in order).
    pub fn new(model: wbi::Model) -> Result<UpperBodyProblem, OcError> {
        if model.n_joints() != 11 || model.base_dofs() != 0 {
            return Err(OcError::Config("the upper body needs a fixed-base model of UPPER_BODY".into()));
        }
        for (k, name) in UPPER_BODY.iter().enumerate() {
            if model.joints[k].name != *name {
                return Err(OcError::Config(format!("joint {k} is {}, not {name}", model.joints[k].name)));
            }
        }
        let pos = |frame: &str, q: &[f64]| -> Result<[f64; 3], OcError> {
            FrameReach::new(&model, frame, [0.0; 3])?.position(q)
        };
        let targets = [
            pos(UPPER_BODY_FRAMES[0], &Self::LEFT)?,
            pos(UPPER_BODY_FRAMES[1], &Self::RIGHT)?,
            pos(UPPER_BODY_FRAMES[2], &Self::TOP)?,
        ];
        let compatible = [pos(UPPER_BODY_FRAMES[0], &Self::BOTH)?, pos(UPPER_BODY_FRAMES[1], &Self::BOTH)?];
        Ok(UpperBodyProblem {
            q0: Self::START.to_vec(),
            targets,
            compatible,
            target_configurations: vec![
                Self::LEFT.to_vec(),
                Self::RIGHT.to_vec(),
                Self::TOP.to_vec(),
                Self::BOTH.to_vec(),
            ],
            model,
        })
    }

    /// The explicit-Euler dynamics of §5.5.2 with step `dt`.
    pub fn dynamics(&self, dt: f64) -> Result<RobotDynamics, OcError> {
        RobotDynamics::new(self.model.clone(), dt)
    }

    /// The start `x0 = (q0, 0)` and §5.5.2's initial guess: the gravity torques at q0 on
    /// each of the `n` steps (the robot holds still over the horizon).
    pub fn initial_guess(&self, d: &mut RobotDynamics, n: usize) -> Result<(DVector<f64>, Vec<DVector<f64>>), OcError> {
        let g = d.gravity(&self.q0)?;
        let mut x0 = DVector::zeros(22);
        x0.rows_mut(0, 11).copy_from_slice(&self.q0);
        Ok((x0, vec![g; n]))
    }

    /// The targets of a test, each moved by `offsets[k]` (m; missing offsets are zero).
    pub fn test_targets(&self, test: UpperBodyTest, offsets: &[[f64; 3]]) -> Vec<[f64; 3]> {
        let base: Vec<[f64; 3]> = match test {
            UpperBodyTest::Test1 => self.targets[..2].to_vec(),
            UpperBodyTest::Test2 => self.targets.to_vec(),
            UpperBodyTest::Test3 => self.compatible.to_vec(),
        };
        base.iter()
            .enumerate()
            .map(|(k, t)| {
                let o = offsets.get(k).copied().unwrap_or([0.0; 3]);
                [t[0] + o[0], t[1] + o[1], t[2] + o[2]]
            })
            .collect()
    }

    /// A test's hierarchy: its reaching tasks in priority order, then the effort (weight
    /// `effort`), with the targets moved by `offsets`.
    pub fn tasks(&self, test: UpperBodyTest, offsets: &[[f64; 3]], effort: f64) -> Result<Vec<Task>, OcError> {
        let mut tasks = Vec::new();
        for (k, t) in self.test_targets(test, offsets).into_iter().enumerate() {
            let frame = UPPER_BODY_FRAMES[k];
            tasks.push(Task::reach(frame, Box::new(FrameReach::new(&self.model, frame, t)?)));
        }
        tasks.push(Task::effort("effort", effort));
        Ok(tasks)
    }

    /// (5.21)'s classical weighted problem on Test 2's targets: one task,
    /// `w² g₁ + w g₂ + g₃ + ½ effort Σ ‖u‖²`.
    pub fn weighted_task(&self, w: f64, effort: f64) -> Result<Task, OcError> {
        let mut parts: Vec<(f64, Box<dyn Residual>)> = Vec::new();
        for (k, weight) in [w * w, w, 1.0].into_iter().enumerate() {
            let frame = UPPER_BODY_FRAMES[k];
            parts.push((weight, Box::new(FrameReach::new(&self.model, frame, self.targets[k])?)));
        }
        Ok(Task {
            name: format!("weighted w = {w:e}"),
            residual: Some(Box::new(Weighted::new(parts, 22))),
            effort,
            is_effort_only: false,
        })
    }
}
