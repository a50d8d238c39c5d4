//! Prioritized optimal control by constraint elimination (thesis §5.2, Alg. 1-2): the whole
//! control trajectory at once through `ΔX = Γ ΔU`, with the penalty tuning of §5.2.3.

use nalgebra::{DMatrix, DVector};

use super::problem::*;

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
        report.history.push(g.clone());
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
