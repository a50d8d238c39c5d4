//! The contact wrenches of momentum-based balancing (thesis §6.1.2): the wrenches `f_k` the
//! contacts must exert so that the robot's centroidal momentum changes at the desired rate,
//! `Σ_k X_k f_k = Ḣ^d − m g`, inside their friction cones and feet (`contact`), with the least
//! weighted norm (the minimum wrench norm of (6.16) with the inequalities enforced, as §6.1.2
//! does for (6.7)).
//!
//! Each `f_k` is in its contact frame (force first, torque about the contact's origin), so the
//! inequalities never change. Only the equality's matrix and right-hand side change with the
//! robot's pose. The clarabel solver is built once and updated in place each tick, with no new
//! set-up: clarabel has no warm start, but its data update skips the set-up's symbolic work.
//!
//! **The objective** is the least weighted wrench norm by default; [`Objective::Quadratic`]
//! replaces it by any convex quadratic of the wrenches, e.g. the least joint-torque norm of
//! ch. 7 when the torques are affine in the wrenches. **Without the inequalities**
//! ([`WrenchQp::solve_with`]), the equality-constrained problem is solved in closed form (the
//! analytic solutions (6.16) and (6.24) of the thesis), with no solver.
//!
//! **An infeasible demand** (e.g. a CoM reference beyond the support polygon) cannot be met with
//! physical wrenches. The QP then answers a second, always feasible problem, solved by a
//! second persistent solver: the physical wrenches nearest the demand,
//! `min ρ ‖X f − b‖² + ‖f‖²_W` under the same inequalities. It reports
//! [`WrenchStatus::Relaxed`] with the momentum-rate error left. It never returns NaN: a
//! numerical failure of both solvers is an error, and the caller keeps its last safe output.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::{DMatrix, DVector, Matrix3, Vector3, Vector6};
use wbi::spatial::skew;

use crate::contact::{constraint_rows, ContactPatch, Friction, ROWS_PER_CONTACT};
use crate::linalg::{chol_solve, cholesky};

/// What a solve minimizes, besides meeting the momentum rate.
#[derive(Clone, Copy, Debug)]
pub enum Objective<'a> {
    /// `½ fᵀ W f`, W the weights given at construction: the least weighted wrench norm.
    MinWrenchNorm,
    /// `½ fᵀ Q f + cᵀ f + ½ ε fᵀ W f`, `Q` symmetric positive semi-definite (6n × 6n) and
    /// `ε ≥ 0`. For torques affine in the wrenches, `τ = A f + b`, `Q = AᵀA` and `c = Aᵀb`
    /// give the least joint-torque norm (thesis ch. 7); `ε = 0` is that objective exactly
    /// ((6.24)), and needs `Q` positive definite (the closed form reports it singular
    /// otherwise); `ε > 0` keeps the problem strictly convex whatever `Q`, at the price of
    /// moving the optimum.
    Quadratic {
        /// `Q`.
        hessian: &'a DMatrix<f64>,
        /// `c`.
        linear: &'a DVector<f64>,
        /// `ε`.
        regularization: f64,
    },
}

/// How the last solve went.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum WrenchStatus {
    /// The demand is met exactly, inside every constraint.
    Solved,
    /// The demand cannot be met inside the constraints: these are the physical wrenches nearest
    /// to it, leaving this much of the momentum rate unmet (the norm of `X f − b`).
    Relaxed {
        /// `‖X f − b‖` (N and N m together).
        residual: f64,
    },
}

/// Errors of the QP.
#[derive(Debug, thiserror::Error)]
pub enum WrenchQpError {
    /// A bad set-up (no contacts, bad weights).
    #[error("wrench QP set-up: {0}")]
    Setup(String),
    /// Both the QP and its relaxation failed numerically: nothing was written.
    #[error("the wrench QP failed ({0:?}) and so did its relaxation ({1:?})")]
    Failed(SolverStatus, SolverStatus),
    /// A non-finite input.
    #[error("non-finite {0}")]
    NotFinite(&'static str),
}

/// Where each contact is this tick: its contact frame's world rotation and origin.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactPose {
    /// World rotation of the contact frame.
    pub rot: Matrix3<f64>,
    /// World position of its origin.
    pub pos: Vector3<f64>,
}

/// The persistent QP for `n` contacts (see the module).
pub struct WrenchQp {
    n: usize,
    weights: Vec<f64>,
    /// Weight ρ of the momentum-rate error in the relaxed problem.
    rho: f64,
    /// The QP with a diagonal P (the least weighted wrench norm), and, when built for one
    /// ([`WrenchQp::with_quadratic_objective`]), the same with a dense P.
    hard: DefaultSolver<f64>,
    hard_dense: Option<DefaultSolver<f64>>,
    soft: DefaultSolver<f64>,
    /// The diagonal problem's P.
    p_diag: Vec<f64>,
    /// The constraint matrix and cones, kept to build the dense solver.
    a_matrix: CscMatrix<f64>,
    m_ineq: usize,
    /// The hard problem's P (upper triangle, column order) and q.
    p_hard: Vec<f64>,
    q_hard: Vec<f64>,
    /// Closed-form buffers: P (6n × 6n) and its factor, P⁻¹ Xᵀ (6n × 6), X P⁻¹ Xᵀ (6 × 6),
    /// and vectors.
    p_dense: DMatrix<f64>,
    p_inv_xt: DMatrix<f64>,
    s6: DMatrix<f64>,
    v: Vec<f64>,
    lam: Vec<f64>,
    /// The constraint matrices' values in clarabel's column order, and where each contact's
    /// X_k entries sit in them (the rest, the inequalities, never change).
    a_values: Vec<f64>,
    eq_index: Vec<usize>,
    b: Vec<f64>,
    /// The relaxed problem's right-hand side (the inequalities' `h`).
    h_soft: Vec<f64>,
    /// The relaxed problem's P = W + ρ XᵀX (upper triangle, column order) and q = −ρ Xᵀ b.
    p_soft: Vec<f64>,
    q_soft: Vec<f64>,
    /// X = [X_1 … X_n] (6 × 6n), row-major.
    x: Vec<f64>,
    out: Vec<Vector6<f64>>,
}

fn settings() -> DefaultSettings<f64> {
    DefaultSettings {
        verbose: false,
        // Data updates need the problem's structure untouched.
        presolve_enable: false,
        input_sparse_dropzeros: false,
        max_iter: 100,
        // 1e-7 rather than 1e-8: wrenches to about a micronewton per newton, and one or two
        // interior-point iterations fewer.
        tol_gap_abs: 1e-7,
        tol_gap_rel: 1e-7,
        tol_feas: 1e-7,
        ..Default::default()
    }
}

/// The inequality rows of all contacts: `G` (11n × 6n, block diagonal) and `h`.
fn inequalities(patches: &[ContactPatch], friction: &Friction) -> (Vec<[f64; 6]>, Vec<f64>) {
    let mut g = Vec::with_capacity(ROWS_PER_CONTACT * patches.len());
    let mut h = Vec::with_capacity(ROWS_PER_CONTACT * patches.len());
    for p in patches {
        let (mut gk, mut hk) = ([[0.0; 6]; ROWS_PER_CONTACT], [0.0; ROWS_PER_CONTACT]);
        constraint_rows(p, friction, &mut gk, &mut hk);
        g.extend_from_slice(&gk);
        h.extend_from_slice(&hk);
    }
    (g, h)
}

impl WrenchQp {
    /// The QP for these contact patches and friction, with per-variable weights (6 per contact:
    /// force, then torque; e.g. `1` on forces and `1 / (0.1 m)²` on torques to compare a
    /// torque with the force it equals at 10 cm). `rho` weights the momentum-rate error of the
    /// relaxed problem (e.g. 1e4).
    pub fn new(
        patches: &[ContactPatch],
        friction: &Friction,
        weights: [f64; 6],
        rho: f64,
    ) -> Result<WrenchQp, WrenchQpError> {
        let n = patches.len();
        if n == 0 {
            return Err(WrenchQpError::Setup("no contacts".into()));
        }
        friction.validate().map_err(|e| WrenchQpError::Setup(e.to_string()))?;
        if weights.iter().any(|w| !(w.is_finite() && *w > 0.0)) || !(rho.is_finite() && rho > 0.0) {
            return Err(WrenchQpError::Setup(format!("weights {weights:?} and rho {rho} must be finite and > 0")));
        }
        let nv = 6 * n;
        let weights: Vec<f64> = (0..nv).map(|i| weights[i % 6]).collect();
        let (g, h) = inequalities(patches, friction);
        let m_ineq = g.len();
        // A = [X; G] (hard: X as equality rows), column by column; X's 6 entries per column are
        // always stored (zeros included) so that its values can be updated in place.
        let (mut colptr, mut rowval, mut a_values, mut eq_index) = (vec![0], Vec::new(), Vec::new(), Vec::new());
        let (mut soft_colptr, mut soft_rowval, mut soft_a) = (vec![0], Vec::new(), Vec::new());
        for c in 0..nv {
            let k = c / 6;
            for r in 0..6 {
                eq_index.push(a_values.len());
                rowval.push(r);
                a_values.push(if r == c % 6 { 1.0 } else { 0.0 });
            }
            for (i, row) in g.iter().enumerate().skip(ROWS_PER_CONTACT * k).take(ROWS_PER_CONTACT) {
                if row[c % 6] != 0.0 {
                    rowval.push(6 + i);
                    a_values.push(row[c % 6]);
                    soft_rowval.push(i);
                    soft_a.push(row[c % 6]);
                }
            }
            colptr.push(a_values.len());
            soft_colptr.push(soft_a.len());
        }
        let a = CscMatrix::new(6 + m_ineq, nv, colptr, rowval, a_values.clone());
        let soft_matrix = CscMatrix::new(m_ineq, nv, soft_colptr, soft_rowval, soft_a);
        let mut b = vec![0.0; 6 + m_ineq];
        b[6..].copy_from_slice(&h);
        // P = W to start with, a dense upper triangle for both (a quadratic objective fills it;
        // the soft one adds ρ XᵀX).
        let (mut pc, mut pr, mut p_soft) = (vec![0], Vec::new(), Vec::new());
        for (c, w) in weights.iter().enumerate() {
            for r in 0..=c {
                pr.push(r);
                p_soft.push(if r == c { *w } else { 0.0 });
            }
            pc.push(p_soft.len());
        }
        let p_soft_matrix = CscMatrix::new(nv, nv, pc, pr, p_soft.clone());
        let p_hard = CscMatrix::new(nv, nv, (0..=nv).collect(), (0..nv).collect(), weights.clone());
        let q = vec![0.0; nv];
        let setup = |e: clarabel::solver::SolverError| WrenchQpError::Setup(e.to_string());
        let hard = DefaultSolver::new(
            &p_hard,
            &q,
            &a,
            &b,
            &[SupportedConeT::ZeroConeT(6), SupportedConeT::NonnegativeConeT(m_ineq)],
            settings(),
        )
        .map_err(setup)?;
        let soft = DefaultSolver::new(
            &p_soft_matrix,
            &q,
            &soft_matrix,
            &h,
            &[SupportedConeT::NonnegativeConeT(m_ineq)],
            settings(),
        )
        .map_err(setup)?;
        Ok(WrenchQp {
            n,
            rho,
            hard,
            hard_dense: None,
            soft,
            p_diag: weights.clone(),
            a_matrix: a,
            m_ineq,
            p_hard: p_soft.clone(),
            q_hard: q.clone(),
            p_dense: DMatrix::zeros(nv, nv),
            p_inv_xt: DMatrix::zeros(nv, 6),
            s6: DMatrix::zeros(6, 6),
            v: vec![0.0; nv],
            lam: vec![0.0; 6],
            weights,
            a_values,
            eq_index,
            b,
            h_soft: h.clone(),
            p_soft,
            q_soft: q,
            x: vec![0.0; 6 * nv],
            out: vec![Vector6::zeros(); n],
        })
    }

    /// Builds the solver [`Objective::Quadratic`] needs (a dense P: slower than the least
    /// wrench norm's diagonal one, so built only on request).
    pub fn with_quadratic_objective(mut self) -> Result<WrenchQp, WrenchQpError> {
        let nv = 6 * self.n;
        let (mut pc, mut pr) = (vec![0], Vec::new());
        for c in 0..nv {
            for r in 0..=c {
                pr.push(r);
            }
            pc.push(pr.len());
        }
        let p = CscMatrix::new(nv, nv, pc, pr, self.p_hard.clone());
        let cones = [SupportedConeT::ZeroConeT(6), SupportedConeT::NonnegativeConeT(self.m_ineq)];
        let solver = DefaultSolver::new(&p, &self.q_hard, &self.a_matrix, &self.b, &cones, settings())
            .map_err(|e| WrenchQpError::Setup(e.to_string()))?;
        self.hard_dense = Some(solver);
        Ok(self)
    }

    /// Number of contacts.
    pub fn contacts(&self) -> usize {
        self.n
    }

    /// Sets contact `k`'s smallest normal force (N, finite, ≥ 0) for the next solves (the
    /// default: the friction's `min_normal`): lowered to zero, with the contact's weights
    /// raised, as a foot's load is transferred away before it leaves contact.
    pub fn set_min_normal(&mut self, k: usize, min: f64) -> Result<(), WrenchQpError> {
        if k >= self.n {
            return Err(WrenchQpError::Setup(format!("contact {k} of {}", self.n)));
        }
        if !(min.is_finite() && min >= 0.0) {
            return Err(WrenchQpError::Setup(format!("minimum normal force {min}")));
        }
        let row = ROWS_PER_CONTACT * k + 10;
        self.h_soft[row] = -min;
        self.b[6 + row] = -min;
        Ok(())
    }

    /// Replaces contact `k`'s six weights (force, then torque; each finite and > 0) for the
    /// next solves.
    pub fn set_weights(&mut self, k: usize, weights: [f64; 6]) -> Result<(), WrenchQpError> {
        if k >= self.n {
            return Err(WrenchQpError::Setup(format!("contact {k} of {}", self.n)));
        }
        if weights.iter().any(|w| !(w.is_finite() && *w > 0.0)) {
            return Err(WrenchQpError::Setup(format!("weights {weights:?} must be finite and > 0")));
        }
        self.weights[6 * k..6 * k + 6].copy_from_slice(&weights);
        Ok(())
    }

    /// Solves for the contacts at `poses` (one per patch, in order), the CoM at `com` (world),
    /// and the demand `rate` = `Ḣ^d − m g`: the momentum rate the contacts must produce (linear
    /// then angular about the CoM, world axes). The wrenches are then in
    /// [`WrenchQp::wrenches`].
    pub fn solve(
        &mut self,
        poses: &[ContactPose],
        com: &Vector3<f64>,
        rate: &Vector6<f64>,
    ) -> Result<WrenchStatus, WrenchQpError> {
        self.solve_with(poses, com, rate, &Objective::MinWrenchNorm, true)
    }

    /// [`WrenchQp::solve`] with another objective, and with or without the inequalities
    /// (friction, CoP, normal force). Without them the problem always has a solution, found
    /// in closed form.
    pub fn solve_with(
        &mut self,
        poses: &[ContactPose],
        com: &Vector3<f64>,
        rate: &Vector6<f64>,
        objective: &Objective,
        inequalities: bool,
    ) -> Result<WrenchStatus, WrenchQpError> {
        if poses.len() != self.n {
            return Err(WrenchQpError::Setup(format!("{} contact poses for {} contacts", poses.len(), self.n)));
        }
        if rate.iter().any(|v| !v.is_finite()) {
            return Err(WrenchQpError::NotFinite("momentum rate"));
        }
        if com.iter().any(|v| !v.is_finite())
            || poses.iter().any(|p| p.rot.iter().chain(p.pos.iter()).any(|v| !v.is_finite()))
        {
            return Err(WrenchQpError::NotFinite("contact pose or CoM"));
        }
        let nv = 6 * self.n;
        // X_k = [R 0; S(p_k − p_G) R  R]: a contact-frame wrench as a centroidal one.
        for (k, p) in poses.iter().enumerate() {
            let sr = skew(&(p.pos - com)) * p.rot;
            for r in 0..3 {
                for c in 0..3 {
                    self.x[r * nv + 6 * k + c] = p.rot[(r, c)];
                    self.x[r * nv + 6 * k + 3 + c] = 0.0;
                    self.x[(3 + r) * nv + 6 * k + c] = sr[(r, c)];
                    self.x[(3 + r) * nv + 6 * k + 3 + c] = p.rot[(r, c)];
                }
            }
        }
        // The objective's P (upper triangle, column order) and q.
        let scale = match *objective {
            Objective::MinWrenchNorm => 1.0,
            Objective::Quadratic { hessian, linear, regularization } => {
                if hessian.shape() != (nv, nv) || linear.len() != nv {
                    return Err(WrenchQpError::Setup(format!("the objective must be {nv} × {nv} and {nv}")));
                }
                if !(regularization.is_finite() && regularization >= 0.0) {
                    return Err(WrenchQpError::Setup(format!("regularization {regularization} must be finite, ≥ 0")));
                }
                if hessian.iter().chain(linear.iter()).any(|v| !v.is_finite()) {
                    return Err(WrenchQpError::NotFinite("objective"));
                }
                regularization
            }
        };
        let mut idx = 0;
        for c in 0..nv {
            for r in 0..=c {
                let q = match objective {
                    Objective::Quadratic { hessian, .. } => 0.5 * (hessian[(r, c)] + hessian[(c, r)]),
                    Objective::MinWrenchNorm => 0.0,
                };
                self.p_hard[idx] = q + if r == c { scale * self.weights[c] } else { 0.0 };
                idx += 1;
            }
            self.q_hard[c] = match objective {
                Objective::Quadratic { linear, .. } => linear[c],
                Objective::MinWrenchNorm => 0.0,
            };
        }
        if !inequalities {
            return self.solve_closed_form(rate);
        }
        for c in 0..nv {
            for r in 0..6 {
                self.a_values[self.eq_index[6 * c + r]] = self.x[r * nv + c];
            }
        }
        self.b[..6].copy_from_slice(rate.as_slice());
        let fail = |_| WrenchQpError::Setup("clarabel refused a data update".into());
        let hard = match objective {
            Objective::MinWrenchNorm => {
                // Only when the weights changed: a data update costs the solver a new
                // equilibration of the problem.
                if self.p_diag != self.weights {
                    self.p_diag.copy_from_slice(&self.weights);
                    self.hard.update_P(&self.p_diag).map_err(fail)?;
                }
                &mut self.hard
            }
            Objective::Quadratic { .. } => {
                let Some(h) = self.hard_dense.as_mut() else {
                    return Err(WrenchQpError::Setup(
                        "a quadratic objective needs WrenchQp::with_quadratic_objective".into(),
                    ));
                };
                h.update_P(&self.p_hard).map_err(fail)?;
                h.update_q(&self.q_hard).map_err(fail)?;
                h
            }
        };
        hard.update_A(&self.a_values).map_err(fail)?;
        hard.update_b(&self.b).map_err(fail)?;
        hard.solve();
        let hard_status = hard.solution.status;
        if matches!(hard_status, SolverStatus::Solved | SolverStatus::AlmostSolved) {
            for k in 0..self.n {
                self.out[k] = Vector6::from_column_slice(&hard.solution.x[6 * k..6 * k + 6]);
            }
            if self.out.iter().all(|f| f.iter().all(|v| v.is_finite())) {
                return Ok(WrenchStatus::Solved);
            }
        }
        // The relaxation: P + ρ XᵀX, q − ρ Xᵀ b.
        let mut idx = 0;
        for c in 0..nv {
            for r in 0..=c {
                let xtx: f64 = (0..6).map(|i| self.x[i * nv + r] * self.x[i * nv + c]).sum();
                self.p_soft[idx] = self.rho * xtx + self.p_hard[idx];
                idx += 1;
            }
            self.q_soft[c] = self.q_hard[c] - self.rho * (0..6).map(|i| self.x[i * nv + c] * rate[i]).sum::<f64>();
        }
        self.soft.update_P(&self.p_soft).map_err(fail)?;
        self.soft.update_q(&self.q_soft).map_err(fail)?;
        self.soft.update_b(&self.h_soft).map_err(fail)?;
        self.soft.solve();
        let soft_status = self.soft.solution.status;
        if !matches!(soft_status, SolverStatus::Solved | SolverStatus::AlmostSolved)
            || self.soft.solution.x.iter().any(|v| !v.is_finite())
        {
            return Err(WrenchQpError::Failed(hard_status, soft_status));
        }
        for k in 0..self.n {
            self.out[k] = Vector6::from_column_slice(&self.soft.solution.x[6 * k..6 * k + 6]);
        }
        let mut residual = 0.0;
        for r in 0..6 {
            let xf: f64 = (0..nv).map(|c| self.x[r * nv + c] * self.soft.solution.x[c]).sum();
            residual += (xf - rate[r]).powi(2);
        }
        Ok(WrenchStatus::Relaxed { residual: residual.sqrt() })
    }

    /// `min ½ fᵀ P f + qᵀ f` subject to `X f = rate` only: `f = P⁻¹ (Xᵀ λ − q)` with
    /// `X P⁻¹ Xᵀ λ = rate + X P⁻¹ q` (P from `p_hard`, q from `q_hard`).
    fn solve_closed_form(&mut self, rate: &Vector6<f64>) -> Result<WrenchStatus, WrenchQpError> {
        let nv = 6 * self.n;
        let mut idx = 0;
        for c in 0..nv {
            for r in 0..=c {
                self.p_dense[(r, c)] = self.p_hard[idx];
                self.p_dense[(c, r)] = self.p_hard[idx];
                idx += 1;
            }
        }
        let singular = |_| WrenchQpError::Setup("the objective is not positive definite".into());
        cholesky(&mut self.p_dense, nv).map_err(singular)?;
        for i in 0..6 {
            for c in 0..nv {
                self.v[c] = self.x[i * nv + c];
            }
            chol_solve(&self.p_dense, nv, &mut self.v);
            for c in 0..nv {
                self.p_inv_xt[(c, i)] = self.v[c];
            }
        }
        self.v.copy_from_slice(&self.q_hard);
        chol_solve(&self.p_dense, nv, &mut self.v);
        for i in 0..6 {
            for j in 0..6 {
                self.s6[(i, j)] = (0..nv).map(|c| self.x[i * nv + c] * self.p_inv_xt[(c, j)]).sum();
            }
            self.lam[i] = rate[i] + (0..nv).map(|c| self.x[i * nv + c] * self.v[c]).sum::<f64>();
        }
        cholesky(&mut self.s6, 6)
            .map_err(|_| WrenchQpError::Setup("the contacts cannot produce every momentum rate".into()))?;
        chol_solve(&self.s6, 6, &mut self.lam);
        for k in 0..self.n {
            for r in 0..6 {
                let c = 6 * k + r;
                self.out[k][r] = (0..6).map(|i| self.p_inv_xt[(c, i)] * self.lam[i]).sum::<f64>() - self.v[c];
            }
        }
        if self.out.iter().any(|f| f.iter().any(|v| !v.is_finite())) {
            return Err(WrenchQpError::NotFinite("closed-form wrenches"));
        }
        Ok(WrenchStatus::Solved)
    }

    /// The wrenches of the last solve, one per contact, in the contact frames.
    pub fn wrenches(&self) -> &[Vector6<f64>] {
        &self.out
    }
}
