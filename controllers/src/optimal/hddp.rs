//! Hierarchical differential dynamic programming (thesis §5.3, Alg. 3-4): a backward pass
//! over the horizon per iteration, the regularization of §5.3.4 and the lexicographic line
//! search of §5.3.5.

use nalgebra::{DMatrix, DVector};

use super::problem::*;

/// A task's quadratic model at a step: (Q_x, Q_u, Q_xx, Q_uu, Q_ux).
type QModel = (DVector<f64>, DVector<f64>, DMatrix<f64>, DMatrix<f64>, DMatrix<f64>);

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
    /// The scale-aware floor of a task's range at a step: a direction is the task's only if
    /// its curvature is also above `range_floor ×` the task's largest curvature at any step
    /// of the pass so far (the largest diagonal entry of its own, unrestricted Q_uu). A
    /// reaching task that a later step meets has a value function that vanishes before that
    /// step, up to round-off (1e-14 of its scale and less); the relative test alone would
    /// take that round-off for a direction, and the task would claim every early step from
    /// the levels below it (§5.3's null spaces N_i are those of Q_uu, (5.16)).
    pub range_floor: f64,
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
            range_floor: 1e-10,
            line_search_ratio: 0.5,
            line_search_trials: 8,
            line_search_warm: 4.0,
            priority_slack: 1e-6,
        }
    }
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
        && opts.range_floor.is_finite()
        && (0.0..1.0).contains(&opts.range_floor)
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
        let tolerances = RangeTolerances { relative: opts.pinv_tol, floor: opts.range_floor };
        backward(tasks, &xs, &us, &fx, &fu, &lambda, &mu, tolerances, &mut ff, &mut gains, &mut w)?;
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
        report.history.push(g.clone());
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
    /// Per task: its largest curvature (diagonal entry of Q_uu) over the pass's steps so far.
    scale: Vec<f64>,
    // Per task at this step: Q's kept for the value update.
    q_keep: Vec<QModel>,
}

/// How a task's range at a step is decided (see [`HddpOptions::range_floor`]).
#[derive(Clone, Copy, Debug)]
struct RangeTolerances {
    /// Against the restricted model's own largest diagonal entry.
    relative: f64,
    /// Against the task's largest curvature over the pass.
    floor: f64,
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
            scale: vec![0.0; kk],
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
    tol: RangeTolerances,
    ff: &mut [Vec<DVector<f64>>],
    gains: &mut [DMatrix<f64>],
    w: &mut BackwardWork,
) -> Result<(), OcError> {
    let nn = us.len();
    let m = us[0].len();
    w.scale.fill(0.0);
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
            // The task's directions: the range of the plain N̄ Q_uu N̄, above both the relative
            // tolerance and the floor tied to the task's own scale.
            let curvature = (0..m).map(|j| w.quu[(j, j)]).fold(0.0f64, f64::max);
            w.scale[k] = w.scale[k].max(curvature);
            w.mat_mm.gemm(1.0, &w.quu, &w.nbar, 0.0);
            w.plain.gemm(1.0, &w.nbar, &w.mat_mm, 0.0);
            let floor = tol.floor * w.scale[k];
            let rank = range_basis(&w.plain, tol.relative, floor, &mut w.chol, &mut w.basis, &mut w.diag);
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
/// the first pivot under `tol ×` the largest diagonal entry or under `floor` (rank-revealing
/// for these matrices, and far cheaper than an eigen-decomposition); the factor's columns,
/// which span the range, are then orthonormalized (modified Gram-Schmidt, twice).
fn range_basis(
    a: &DMatrix<f64>,
    tol: f64,
    floor: f64,
    l: &mut DMatrix<f64>,
    basis: &mut DMatrix<f64>,
    diag: &mut DVector<f64>,
) -> usize {
    let m = a.nrows();
    for j in 0..m {
        diag[j] = a[(j, j)];
    }
    let top = diag.iter().copied().fold(0.0f64, f64::max);
    if !(top > 0.0 && top.is_finite() && top > floor) {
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
        if p == usize::MAX || best <= tol * top || best <= floor {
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
