//! The problem both solvers solve and what they share: the dynamics ([`Dynamics`]) and
//! the tasks' residuals ([`Residual`], [`Task`]), the stop criteria, the report, rollouts and
//! costs, and the checks of a problem.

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
    /// Each task's cost after each accepted iteration (a row per iteration): what shows
    /// which level the iterations are spent on.
    pub history: Vec<Vec<f64>>,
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

pub(super) fn check_problem<D: Dynamics + ?Sized>(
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
pub(super) struct Start {
    pub(super) pmax: usize,
    pub(super) scratch: (Vec<f64>, DMatrix<f64>),
    pub(super) us: Vec<DVector<f64>>,
    pub(super) xs: Vec<DVector<f64>>,
    pub(super) g: Vec<f64>,
    pub(super) report: SolveReport,
}

/// Rolls the initial guess out (a trajectory that is not finite is [`OcError::Diverged`])
/// and costs it.
pub(super) fn start<D: Dynamics + ?Sized>(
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
