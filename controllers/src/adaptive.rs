//! Adaptive control of mechanical systems whose dynamics are linear in base parameters
//! (thesis ch. 4): Slotine and Li's controller as revisited by Lemma 4.1, for fully actuated
//! systems, and its collocated extension to underactuated ones (Theorem 4.1, (4.10)-(4.11)),
//! with the desingularized adaptation of Proposition 4.1 ((4.17)-(4.19)).
//!
//! A system enters through [`Regressor`]: `Y(q, q̇, ξ, ξ̇) π = M(q, π) ξ̇ + C(q, q̇, π) ξ + g(q, π)`
//! (plus any term linear in π and ξ, e.g. viscous friction `F ξ`), Property 4.1. The
//! controller keeps `ξ` and `π̂` and integrates their laws with explicit Euler at the step it
//! is called with; every buffer is allocated at construction (a step allocates nothing with
//! up to three passive joints, where nalgebra inverts M̂_n in closed form).

use nalgebra::{DMatrix, DVector};
use thiserror::Error;

/// Why an adaptive step could not be taken.
#[derive(Debug, Error, PartialEq)]
pub enum AdaptiveError {
    /// A vector of the wrong length.
    #[error("{what} has {got} entries, the system {want}")]
    Dimension {
        /// Which input.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The length wanted.
        want: usize,
    },
    /// A configuration value out of range.
    #[error("{0}")]
    Config(String),
    /// `M̂_n`, the estimated non-collocated inertia, is singular or not positive definite,
    /// so (4.10b) is undefined (the desingularized adaptation keeps it away from this).
    #[error("the estimated non-collocated inertia M̂_n is not positive definite (det {det:.3e})")]
    SingularInertia {
        /// Its determinant.
        det: f64,
    },
    /// A non-finite input or result.
    #[error("{0} is not finite")]
    NotFinite(&'static str),
}

/// A mechanical system linear in its base parameters (Property 4.1).
pub trait Regressor {
    /// Degrees of freedom `n`.
    fn dofs(&self) -> usize;
    /// Base parameters `p`.
    fn params(&self) -> usize;
    /// `Y(q, q̇, ξ, ξ̇)` (n × p) into `out`: `Y π = M(q, π) ξ̇ + C(q, q̇, π) ξ + g(q, π)` (and
    /// friction-like terms linear in ξ). Must not allocate.
    fn regressor(&self, q: &[f64], qd: &[f64], xi: &[f64], xid: &[f64], out: &mut DMatrix<f64>);
}

/// `M̂_n = S_k M(q, π) S_kᵀ` from the regressor ((A.5): `M e_i = [Y(q,0,0,e_i) − Y(q,0,0,0)] π`)
/// into `mn`, and, if given, the column maps `Y_Mn(q, e_i)` (k × p each) into `ymn`. `y`,
/// `y0` (n × p), `unit` and `zeros` (n) are scratch.
#[allow(clippy::too_many_arguments)]
fn mn_from_regressor<R: Regressor>(
    sys: &R,
    q: &[f64],
    pi: &DVector<f64>,
    y: &mut DMatrix<f64>,
    y0: &mut DMatrix<f64>,
    unit: &mut DVector<f64>,
    zeros: &DVector<f64>,
    mn: &mut DMatrix<f64>,
    mut ymn: Option<&mut [DMatrix<f64>]>,
) {
    let k = mn.nrows();
    let z = zeros.as_slice();
    sys.regressor(q, z, z, z, y0);
    for i in 0..k {
        unit.fill(0.0);
        unit[i] = 1.0;
        sys.regressor(q, z, z, unit.as_slice(), y);
        for r in 0..k {
            let mut v = 0.0;
            for c in 0..pi.len() {
                let d = y[(r, c)] - y0[(r, c)];
                v += d * pi[c];
                if let Some(ymn) = ymn.as_deref_mut() {
                    ymn[i][(r, c)] = d;
                }
            }
            mn[(r, i)] = v;
        }
    }
}

/// The planar two-link arm of thesis §4.3 (Fig. 4.1, iCub's hip and knee), its analytic
/// regressor y11..y28 with viscous friction: joint 1 (the hip) first. Gravity `g` acts
/// against the angles' sines: link i's centre of mass is `a_i + (l_i − a_i)` along it, so that
/// the potential is `g (π₁ a₁ + π₂) sin q₁ + g (π₄ a₁ sin q₁ + (π₄ a₂ + π₅) sin(q₁ + q₂))`.
#[derive(Clone, Debug, PartialEq)]
pub struct TwoLink {
    /// The links' lengths a₁, a₂ (m, known).
    pub a: [f64; 2],
    /// Gravity (m/s²).
    pub g: f64,
}

impl TwoLink {
    /// Table 4.1's lengths, a₁ = a₂ = 1.5 m, and g = 9.81.
    pub fn thesis() -> TwoLink {
        TwoLink { a: [1.5, 1.5], g: 9.81 }
    }

    /// The base parameters (4.20) of links with masses `m`, centres of mass at `l` (m from
    /// each joint), inertias `i` about them and viscous frictions `fv`.
    pub fn base_parameters(&self, m: [f64; 2], l: [f64; 2], i: [f64; 2], fv: [f64; 2]) -> [f64; 8] {
        let d = [l[0] - self.a[0], l[1] - self.a[1]];
        [m[0], m[0] * d[0], i[0] + m[0] * d[0] * d[0], m[1], m[1] * d[1], i[1] + m[1] * d[1] * d[1], fv[0], fv[1]]
    }
}

impl Regressor for TwoLink {
    fn dofs(&self) -> usize {
        2
    }
    fn params(&self) -> usize {
        8
    }
    fn regressor(&self, q: &[f64], qd: &[f64], xi: &[f64], xid: &[f64], y: &mut DMatrix<f64>) {
        let [a1, a2] = self.a;
        let g = self.g;
        let (c1, c2, s2, c12) = (q[0].cos(), q[1].cos(), q[1].sin(), (q[0] + q[1]).cos());
        let (dq1, dq2) = (qd[0], qd[1]);
        let (x1, x2, dx1, dx2) = (xi[0], xi[1], xid[0], xid[1]);
        y.fill(0.0);
        y[(0, 0)] = a1 * a1 * dx1 + a1 * g * c1;
        y[(0, 1)] = 2.0 * a1 * dx1 + g * c1;
        y[(0, 2)] = dx1;
        y[(0, 3)] = (a1 * a1 + 2.0 * a1 * a2 * c2 + a2 * a2) * dx1 + (a1 * a2 * c2 + a2 * a2) * dx2
            - a2 * a1 * s2 * dq2 * x1
            - a1 * a2 * s2 * (dq1 + dq2) * x2
            + a1 * g * c1
            + a2 * g * c12;
        y[(0, 4)] =
            2.0 * (a1 * c2 + a2) * dx1 + (a1 * c2 + 2.0 * a2) * dx2 - a1 * s2 * dq2 * x1 - a1 * s2 * (dq1 + dq2) * x2
                + g * c12;
        y[(0, 5)] = dx1 + dx2;
        y[(0, 6)] = x1;
        y[(1, 3)] = (a1 * a2 * c2 + a2 * a2) * dx1 + a2 * a2 * dx2 + a1 * a2 * s2 * dq1 * x1 + a2 * g * c12;
        y[(1, 4)] = (a1 * c2 + 2.0 * a2) * dx1 + 2.0 * a2 * dx2 + a1 * s2 * dq1 * x1 + g * c12;
        y[(1, 5)] = dx1 + dx2;
        y[(1, 7)] = x2;
    }
}

/// The gains of [`CollocatedAdaptive`] (and of [`SlotineLi`], which has no `k_n`).
#[derive(Clone, Debug, PartialEq)]
pub struct AdaptiveGains {
    /// Λ₁, Λ₂ (diagonal, m): `ξ̇_c = r̈ − Λ₁ ė − Λ₂ e`.
    pub lambda1: Vec<f64>,
    /// See `lambda1`.
    pub lambda2: Vec<f64>,
    /// K (diagonal, m): `τ̄ = Y_c π̂ − K s_c`.
    pub k: Vec<f64>,
    /// K_n (diagonal, k): (4.10b).
    pub k_n: Vec<f64>,
    /// Γ (p × p, positive definite): the adaptation gain.
    pub gamma: DMatrix<f64>,
    /// ε of (4.18a): the floor of det(M̂_n); `None`: the plain law (4.11).
    pub epsilon: Option<f64>,
}

/// What one step computed.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct AdaptiveStatus {
    /// The collocated tracking error `e = q_c − r`.
    pub error: DVector<f64>,
    /// The sliding variable `s = q̇ − ξ`.
    pub sliding: DVector<f64>,
    /// det(M̂_n) at this step (1 for a fully actuated system).
    pub det_mn: f64,
    /// The desingularizing multiplier η of (4.18a) (0 when inactive).
    pub eta: f64,
}

/// The collocated adaptive controller of Theorem 4.1 on a system whose first `k` joints are
/// passive and last `m = n − k` actuated; with `k = 0` it is Lemma 4.1's revisited
/// Slotine-Li controller ([`SlotineLi`]).
pub struct CollocatedAdaptive<R: Regressor> {
    sys: R,
    k: usize,
    gains: AdaptiveGains,
    xi: DVector<f64>,
    pi_hat: DVector<f64>,
    // Work buffers.
    xid: DVector<f64>,
    y: DMatrix<f64>,
    y0: DMatrix<f64>,
    mn: DMatrix<f64>,
    mn_inv: DMatrix<f64>,
    mn_h: DMatrix<f64>,
    dmn: DMatrix<f64>,
    ymn: Vec<DMatrix<f64>>,
    zeros: DVector<f64>,
    unit: DVector<f64>,
    qh: DVector<f64>,
    ys: DVector<f64>,
    gys: DVector<f64>,
    delta: DVector<f64>,
    gdelta: DVector<f64>,
    tau: DVector<f64>,
    status: AdaptiveStatus,
    feedforward: bool,
}

/// Lemma 4.1: [`CollocatedAdaptive`] with every joint actuated.
pub type SlotineLi<R> = CollocatedAdaptive<R>;

impl<R: Regressor> CollocatedAdaptive<R> {
    /// A controller on `sys` with its first `passive` joints unactuated, the gains, and the
    /// initial estimate `pi_hat`; `ξ(0) = xi0` (the thesis: zero).
    pub fn new(
        sys: R,
        passive: usize,
        gains: AdaptiveGains,
        pi_hat: &[f64],
        xi0: &[f64],
    ) -> Result<Self, AdaptiveError> {
        let (n, p) = (sys.dofs(), sys.params());
        if passive >= n {
            return Err(AdaptiveError::Config(format!("{passive} passive joints of {n}: none left to actuate")));
        }
        let m = n - passive;
        for (what, v, want) in [
            ("lambda1", &gains.lambda1, m),
            ("lambda2", &gains.lambda2, m),
            ("k", &gains.k, m),
            ("k_n", &gains.k_n, passive),
        ] {
            if v.len() != want {
                return Err(AdaptiveError::Dimension { what, got: v.len(), want });
            }
            if v.iter().any(|x| !(x.is_finite() && *x > 0.0)) {
                return Err(AdaptiveError::Config(format!("{what} must be finite and > 0")));
            }
        }
        if gains.gamma.shape() != (p, p) || gains.gamma.iter().any(|x| !x.is_finite()) {
            return Err(AdaptiveError::Config(format!("gamma must be a finite {p} × {p} matrix")));
        }
        if gains.gamma.clone().cholesky().is_none() {
            return Err(AdaptiveError::Config("gamma must be positive definite".into()));
        }
        if let Some(eps) = gains.epsilon {
            if !(eps.is_finite() && eps > 0.0) {
                return Err(AdaptiveError::Config(format!("epsilon = {eps} must be finite and > 0")));
            }
        }
        if pi_hat.len() != p {
            return Err(AdaptiveError::Dimension { what: "pi_hat", got: pi_hat.len(), want: p });
        }
        if xi0.len() != n {
            return Err(AdaptiveError::Dimension { what: "xi0", got: xi0.len(), want: n });
        }
        Ok(CollocatedAdaptive {
            k: passive,
            gains,
            xi: DVector::from_column_slice(xi0),
            pi_hat: DVector::from_column_slice(pi_hat),
            xid: DVector::zeros(n),
            y: DMatrix::zeros(n, p),
            y0: DMatrix::zeros(n, p),
            mn: DMatrix::zeros(passive, passive),
            mn_inv: DMatrix::zeros(passive, passive),
            mn_h: DMatrix::zeros(passive, passive),
            dmn: DMatrix::zeros(passive, passive),
            ymn: (0..passive).map(|_| DMatrix::zeros(passive, p)).collect(),
            zeros: DVector::zeros(n),
            unit: DVector::zeros(n),
            qh: DVector::zeros(n),
            ys: DVector::zeros(p),
            gys: DVector::zeros(p),
            delta: DVector::zeros(p),
            gdelta: DVector::zeros(p),
            tau: DVector::zeros(m),
            feedforward: true,
            status: AdaptiveStatus { error: DVector::zeros(m), sliding: DVector::zeros(n), det_mn: 1.0, eta: 0.0 },
            sys,
        })
    }

    /// Fig. 4.3's PID-like law: (4.10a) without its feedforward, `τ̄ = −K s_c` (`Y_c π̂ ≡ 0`);
    /// ξ and π̂ evolve as before.
    pub fn without_feedforward(mut self) -> Self {
        self.feedforward = false;
        self
    }

    /// The system.
    pub fn system(&self) -> &R {
        &self.sys
    }

    /// The estimated base parameters π̂.
    pub fn parameters(&self) -> &DVector<f64> {
        &self.pi_hat
    }

    /// The auxiliary state ξ.
    pub fn xi(&self) -> &DVector<f64> {
        &self.xi
    }

    /// What the last step computed.
    pub fn status(&self) -> &AdaptiveStatus {
        &self.status
    }

    /// One control step at `q`, `q̇` against the collocated reference `r, ṙ, r̈`, then the
    /// laws integrated over `dt`. Returns the actuated joints' torques τ̄ (m).
    pub fn step(
        &mut self,
        q: &[f64],
        qd: &[f64],
        r: &[f64],
        rd: &[f64],
        rdd: &[f64],
        dt: f64,
    ) -> Result<&DVector<f64>, AdaptiveError> {
        let n = self.sys.dofs();
        let (k, m) = (self.k, n - self.k);
        for (what, v, want) in [("q", q, n), ("qd", qd, n), ("r", r, m), ("rd", rd, m), ("rdd", rdd, m)] {
            if v.len() != want {
                return Err(AdaptiveError::Dimension { what, got: v.len(), want });
            }
            if v.iter().any(|x| !x.is_finite()) {
                return Err(AdaptiveError::NotFinite(what));
            }
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(AdaptiveError::Config(format!("dt = {dt} must be finite and > 0")));
        }
        // The collocated part of ξ̇ (4.3b) / (4.10b).
        for j in 0..m {
            let e = q[k + j] - r[j];
            let de = qd[k + j] - rd[j];
            self.status.error[j] = e;
            self.xid[k + j] = rdd[j] - self.gains.lambda1[j] * de - self.gains.lambda2[j] * e;
        }
        for ((s, &v), &x) in self.status.sliding.iter_mut().zip(qd).zip(self.xi.iter()) {
            *s = v - x;
        }
        // The non-collocated part (4.10b): M̂_n⁻¹ [K_n s_n − Y_n(q, q̇, ξ, (0, ξ̇_c)) π̂].
        self.status.det_mn = 1.0;
        if k > 0 {
            mn_from_regressor(
                &self.sys,
                q,
                &self.pi_hat,
                &mut self.y,
                &mut self.y0,
                &mut self.unit,
                &self.zeros,
                &mut self.mn,
                Some(&mut self.ymn),
            );
            self.mn_inv.copy_from(&self.mn);
            if !self.mn_inv.try_inverse_mut() {
                return Err(AdaptiveError::SingularInertia { det: self.mn.determinant() });
            }
            self.status.det_mn = self.mn.determinant();
            if self.status.det_mn.is_nan() || self.status.det_mn <= 0.0 {
                return Err(AdaptiveError::SingularInertia { det: self.status.det_mn });
            }
            for i in 0..k {
                self.xid[i] = 0.0;
            }
            self.sys.regressor(q, qd, self.xi.as_slice(), self.xid.as_slice(), &mut self.y);
            for i in 0..k {
                let yn_pi: f64 = (0..self.pi_hat.len()).map(|c| self.y[(i, c)] * self.pi_hat[c]).sum();
                self.unit[i] = self.gains.k_n[i] * self.status.sliding[i] - yn_pi;
            }
            for i in 0..k {
                self.xid[i] = (0..k).map(|j| self.mn_inv[(i, j)] * self.unit[j]).sum();
            }
        }
        // The full regressor at (ξ, ξ̇), the torques (4.10a) and Yᵀ s.
        self.sys.regressor(q, qd, self.xi.as_slice(), self.xid.as_slice(), &mut self.y);
        for j in 0..m {
            let yc_pi: f64 = if self.feedforward {
                (0..self.pi_hat.len()).map(|c| self.y[(k + j, c)] * self.pi_hat[c]).sum()
            } else {
                0.0
            };
            self.tau[j] = yc_pi - self.gains.k[j] * self.status.sliding[k + j];
        }
        self.ys.gemv_tr(1.0, &self.y, &self.status.sliding, 0.0);
        self.gys.gemv(1.0, &self.gains.gamma, &self.ys, 0.0);
        // The adaptation (4.11), desingularized by (4.17)-(4.19) when det(M̂_n) is at ε and
        // would fall under the plain law.
        self.status.eta = 0.0;
        if let (Some(eps), true) = (self.gains.epsilon, k > 0) {
            // (4.18a)'s switch, looked at one step ahead: at or under ε, or about to cross it
            // within this step (to first order), the log-determinant's rate is held at zero.
            let trace = self.log_det_rate(q, qd);
            if trace < 0.0 && self.status.det_mn * (1.0 + trace * dt) <= eps {
                // δ (4.18b) = Σ_i Y_Mn(e_i)ᵀ M̂_n⁻¹ e_i, the gradient of log det(M̂_n) in π.
                self.delta.fill(0.0);
                for i in 0..k {
                    for c in 0..self.delta.len() {
                        self.delta[c] += (0..k).map(|r| self.ymn[i][(r, c)] * self.mn_inv[(r, i)]).sum::<f64>();
                    }
                }
                self.gdelta.gemv(1.0, &self.gains.gamma, &self.delta, 0.0);
                let dgd = self.delta.dot(&self.gdelta);
                if dgd > 0.0 && dgd.is_finite() {
                    self.status.eta = -trace / dgd;
                }
            }
        }
        // Nothing is integrated from a non-finite law: the state stays as it was.
        if self.tau.iter().chain(self.xid.iter()).chain(self.gys.iter()).any(|v| !v.is_finite())
            || !self.status.eta.is_finite()
        {
            return Err(AdaptiveError::NotFinite("the control law's output"));
        }
        // π̂˙ = −Γ [Yᵀ s − η δ]; ξ and π̂ by explicit Euler.
        let eta = self.status.eta;
        for c in 0..self.pi_hat.len() {
            self.pi_hat[c] += dt * (-self.gys[c] + if eta != 0.0 { eta * self.gdelta[c] } else { 0.0 });
        }
        self.xi.axpy(dt, &self.xid, 1.0);
        Ok(&self.tau)
    }

    /// tr(M̂_n⁻¹ γ) of (4.18a): d/dt log det(M̂_n) under the plain adaptation, with
    /// `∂_q(Y_Mn π̂) q̇` by a central difference along q̇ (relative step 1e-6).
    fn log_det_rate(&mut self, q: &[f64], qd: &[f64]) -> f64 {
        let k = self.k;
        let mut trace = 0.0;
        // The adaptation's part: Y_Mn(e_i) (−Γ Yᵀ s), column i of γ.
        for i in 0..k {
            for r in 0..k {
                let v: f64 = (0..self.gys.len()).map(|c| self.ymn[i][(r, c)] * -self.gys[c]).sum();
                trace += self.mn_inv[(i, r)] * v;
            }
        }
        let speed = qd.iter().map(|v| v * v).sum::<f64>().sqrt();
        if speed > 0.0 {
            let h = 1e-6 / speed;
            self.dmn.fill(0.0);
            for sign in [1.0, -1.0] {
                for i in 0..q.len() {
                    self.qh[i] = q[i] + sign * h * qd[i];
                }
                mn_from_regressor(
                    &self.sys,
                    self.qh.as_slice(),
                    &self.pi_hat,
                    &mut self.y,
                    &mut self.y0,
                    &mut self.unit,
                    &self.zeros,
                    &mut self.mn_h,
                    None,
                );
                for (d, v) in self.dmn.iter_mut().zip(self.mn_h.iter()) {
                    *d += sign / (2.0 * h) * v;
                }
            }
            for i in 0..k {
                for r in 0..k {
                    trace += self.mn_inv[(i, r)] * self.dmn[(r, i)];
                }
            }
        }
        trace
    }
}
