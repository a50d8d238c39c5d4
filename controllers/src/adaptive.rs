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

/// A step's inputs: each (name, values, length wanted) of the right length and finite, and
/// `dt` finite and > 0.
fn check_inputs(inputs: &[(&'static str, &[f64], usize)], dt: f64) -> Result<(), AdaptiveError> {
    for &(what, v, want) in inputs {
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
    Ok(())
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
    ymn_next: Vec<DMatrix<f64>>,
    mn_a: DMatrix<f64>,
    mn_b: DMatrix<f64>,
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
    reached_eps: bool,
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
            ymn_next: (0..passive).map(|_| DMatrix::zeros(passive, p)).collect(),
            mn_a: DMatrix::zeros(passive, passive),
            mn_b: DMatrix::zeros(passive, passive),
            zeros: DVector::zeros(n),
            unit: DVector::zeros(n),
            qh: DVector::zeros(n),
            ys: DVector::zeros(p),
            gys: DVector::zeros(p),
            delta: DVector::zeros(p),
            gdelta: DVector::zeros(p),
            tau: DVector::zeros(m),
            feedforward: true,
            reached_eps: false,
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
        check_inputs(&[("q", q, n), ("qd", qd, n), ("r", r, m), ("rd", rd, m), ("rdd", rdd, m)], dt)?;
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
        // The adaptation (4.11), desingularized by (4.17)-(4.19). (4.18a) holds det(M̂_n)'s
        // rate at zero when it is at ε and falling; in discrete time that is a condition on
        // the next step: the step is predicted (q' = q + dt q̇, π' the plain law's update) and,
        // where det M̂_n(q', π') would fall under min(ε, det now), η is the multiplier of δ
        // that puts it there (exact for one passive joint, where M̂_n is linear in π;
        // Newton's method on η otherwise).
        self.status.eta = 0.0;
        if let (Some(eps), true) = (self.gains.epsilon, k > 0) {
            self.status.eta = self.desingularize(q, qd, eps, dt);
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

    /// η of (4.18a) for this step (0 when inactive): see `step`. Uses `ymn` (the column maps
    /// at q) and `mn_inv` from the step; `gys` holds `Γ Yᵀ s`.
    fn desingularize(&mut self, q: &[f64], qd: &[f64], eps: f64, dt: f64) -> f64 {
        let k = self.k;
        let p = self.pi_hat.len();
        // δ (4.18b) = Σ_i Y_Mn(e_i)ᵀ M̂_n⁻¹ e_i, the gradient of log det(M̂_n) in π, at (q, π̂).
        self.delta.fill(0.0);
        for i in 0..k {
            for c in 0..p {
                self.delta[c] += (0..k).map(|r| self.ymn[i][(r, c)] * self.mn_inv[(r, i)]).sum::<f64>();
            }
        }
        self.gdelta.gemv(1.0, &self.gains.gamma, &self.delta, 0.0);
        let dgd = self.delta.dot(&self.gdelta);
        if !(dgd > 0.0 && dgd.is_finite()) {
            return 0.0;
        }
        // The next step's configuration and the plain law's π̂ (in `ys`, free after `gys`).
        for i in 0..q.len() {
            self.qh[i] = q[i] + dt * qd[i];
        }
        for c in 0..p {
            self.ys[c] = self.pi_hat[c] - dt * self.gys[c];
        }
        mn_from_regressor(
            &self.sys,
            self.qh.as_slice(),
            &self.pi_hat,
            &mut self.y,
            &mut self.y0,
            &mut self.unit,
            &self.zeros,
            &mut self.dmn,
            Some(&mut self.ymn_next),
        );
        // M̂_n(q', π' + dt η Γδ) = A + η B: M̂_n is linear in π, through the column maps at q'.
        for i in 0..k {
            for r in 0..k {
                let (mut a, mut b) = (0.0, 0.0);
                for c in 0..p {
                    a += self.ymn_next[i][(r, c)] * self.ys[c];
                    b += self.ymn_next[i][(r, c)] * dt * self.gdelta[c];
                }
                self.mn_a[(r, i)] = a;
                self.mn_b[(r, i)] = b;
            }
        }
        // Once det(M̂_n) has reached ε the floor is ε itself, so that the prediction's O(dt²)
        // misses do not accumulate; before, det(M̂_n) is only kept from falling.
        self.reached_eps |= self.status.det_mn >= eps;
        let target = if self.reached_eps { eps } else { eps.min(self.status.det_mn) };
        let plain = self.mn_a.determinant();
        if plain >= target {
            return 0.0;
        }
        // det(A + η B) is a polynomial of degree k in η; Newton from η = 0 with its derivative
        // det(A + η B) tr((A + η B)⁻¹ B) (one step when k = 1, where it is linear).
        let mut eta = 0.0f64;
        let mut value = plain;
        for _ in 0..30 {
            self.mn_h.zip_zip_apply(&self.mn_a, &self.mn_b, |h, a, b| *h = a + eta * b);
            if !self.mn_h.try_inverse_mut() {
                break;
            }
            let trace: f64 = (0..k).map(|i| (0..k).map(|r| self.mn_h[(i, r)] * self.mn_b[(r, i)]).sum::<f64>()).sum();
            let slope = value * trace;
            if !(slope > 0.0 && slope.is_finite()) {
                break;
            }
            eta += (target - value) / slope;
            self.mn_h.zip_zip_apply(&self.mn_a, &self.mn_b, |h, a, b| *h = a + eta * b);
            value = self.mn_h.determinant();
            if (value - target).abs() <= 1e-12 * target.abs().max(1.0) {
                break;
            }
        }
        if eta.is_finite() && eta > 0.0 {
            eta
        } else {
            0.0
        }
    }
}

/// The law (4.7), "basically that of [29]": Lemma 4.1 applied to the collocated joints alone,
/// with the non-collocated acceleration `q̈_n` fed back (measured or estimated, e.g. by a
/// [`DerivativeFilter`] on `q̇_n`). `ξ = (q̇_n, ξ_c)`, `ξ̇ = (q̈_n, ξ̇_c)` with `ξ̇_c` of (4.3b),
/// `τ̄ = Y_c π̂ − K s_c` and `π̂˙ = −Γ Y_cᵀ s_c`. The thesis's causality caveat holds: `q̈_n`
/// depends on τ̄, so an estimate from past samples is all a controller can use.
pub struct AccelerationFeedback<R: Regressor> {
    sys: R,
    k: usize,
    gains: AdaptiveGains,
    xi_c: DVector<f64>,
    pi_hat: DVector<f64>,
    xi: DVector<f64>,
    xid: DVector<f64>,
    y: DMatrix<f64>,
    s_c: DVector<f64>,
    ys: DVector<f64>,
    gys: DVector<f64>,
    tau: DVector<f64>,
}

impl<R: Regressor> AccelerationFeedback<R> {
    /// The law on `sys` with its first `passive` joints unactuated (`k_n` and `epsilon` of
    /// `gains` are not used); `ξ_c(0) = xi_c0`.
    pub fn new(
        sys: R,
        passive: usize,
        gains: AdaptiveGains,
        pi_hat: &[f64],
        xi_c0: &[f64],
    ) -> Result<Self, AdaptiveError> {
        let (n, p) = (sys.dofs(), sys.params());
        // The same checks as the collocated law's (with a placeholder K_n: unused here).
        let check = AdaptiveGains { k_n: vec![1.0; passive.min(n)], epsilon: None, ..gains.clone() };
        let xi0 = vec![0.0; n];
        CollocatedAdaptive::new(&sys, passive, check, pi_hat, &xi0)?;
        let m = n - passive;
        if xi_c0.len() != m {
            return Err(AdaptiveError::Dimension { what: "xi_c0", got: xi_c0.len(), want: m });
        }
        Ok(AccelerationFeedback {
            k: passive,
            gains,
            xi_c: DVector::from_column_slice(xi_c0),
            pi_hat: DVector::from_column_slice(pi_hat),
            xi: DVector::zeros(n),
            xid: DVector::zeros(n),
            y: DMatrix::zeros(n, p),
            s_c: DVector::zeros(m),
            ys: DVector::zeros(p),
            gys: DVector::zeros(p),
            tau: DVector::zeros(m),
            sys,
        })
    }

    /// The estimated base parameters π̂.
    pub fn parameters(&self) -> &DVector<f64> {
        &self.pi_hat
    }

    /// The collocated sliding variable `s_c = q̇_c − ξ_c` of the last step.
    pub fn sliding(&self) -> &DVector<f64> {
        &self.s_c
    }

    /// One step at `q, q̇` with the non-collocated acceleration `qdd_n` (k), against `r, ṙ, r̈`
    /// (m), then `ξ_c` and π̂ integrated over `dt` (explicit Euler). Returns τ̄ (m).
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        q: &[f64],
        qd: &[f64],
        qdd_n: &[f64],
        r: &[f64],
        rd: &[f64],
        rdd: &[f64],
        dt: f64,
    ) -> Result<&DVector<f64>, AdaptiveError> {
        let n = self.sys.dofs();
        let (k, m) = (self.k, n - self.k);
        check_inputs(
            &[("q", q, n), ("qd", qd, n), ("qdd_n", qdd_n, k), ("r", r, m), ("rd", rd, m), ("rdd", rdd, m)],
            dt,
        )?;
        for i in 0..k {
            self.xi[i] = qd[i];
            self.xid[i] = qdd_n[i];
        }
        for j in 0..m {
            let e = q[k + j] - r[j];
            let de = qd[k + j] - rd[j];
            self.xi[k + j] = self.xi_c[j];
            self.xid[k + j] = rdd[j] - self.gains.lambda1[j] * de - self.gains.lambda2[j] * e;
            self.s_c[j] = qd[k + j] - self.xi_c[j];
        }
        self.sys.regressor(q, qd, self.xi.as_slice(), self.xid.as_slice(), &mut self.y);
        let p = self.pi_hat.len();
        self.ys.fill(0.0);
        for j in 0..m {
            let yc_pi: f64 = (0..p).map(|c| self.y[(k + j, c)] * self.pi_hat[c]).sum();
            self.tau[j] = yc_pi - self.gains.k[j] * self.s_c[j];
            for c in 0..p {
                self.ys[c] += self.y[(k + j, c)] * self.s_c[j];
            }
        }
        self.gys.gemv(1.0, &self.gains.gamma, &self.ys, 0.0);
        if self.tau.iter().chain(self.gys.iter()).any(|v| !v.is_finite()) {
            return Err(AdaptiveError::NotFinite("the control law's output"));
        }
        self.pi_hat.axpy(-dt, &self.gys, 1.0);
        for j in 0..m {
            self.xi_c[j] += dt * self.xid[k + j];
        }
        Ok(&self.tau)
    }
}

/// The derivative filter `s / (T s + 1)`: a first-order low-pass of time constant `T` on the
/// derivative (cut-off `1 / (2π T)` Hz), discretized exactly for a signal held over each
/// sample. Fig. 4.3 prints `T = 2π f` with `f = 10 Hz` (a 62.8 s constant); a 10 Hz cut-off
/// is `T = 1 / (2π f)` (15.9 ms).
#[derive(Clone, Debug)]
pub struct DerivativeFilter {
    time_constant: f64,
    state: Vec<f64>,
    out: Vec<f64>,
    started: bool,
}

impl DerivativeFilter {
    /// A filter of `n` channels with time constant `time_constant` (s, finite, > 0).
    pub fn new(n: usize, time_constant: f64) -> Result<DerivativeFilter, AdaptiveError> {
        if !(time_constant.is_finite() && time_constant > 0.0) {
            return Err(AdaptiveError::Config(format!("time constant {time_constant} must be finite and > 0")));
        }
        Ok(DerivativeFilter { time_constant, state: vec![0.0; n], out: vec![0.0; n], started: false })
    }

    /// The filter's time constant T.
    pub fn time_constant(&self) -> f64 {
        self.time_constant
    }

    /// Feeds the sample `x` taken `dt` after the previous one; returns the derivative's
    /// estimate `(x − z̄) / T`, `z` the low-passed signal and `z̄` its mean over the step
    /// (which centres the held sample: the plain `z` lags by half a step). `z` starts at the
    /// first sample, so a constant signal has a zero derivative from the start.
    pub fn update(&mut self, x: &[f64], dt: f64) -> &[f64] {
        if !self.started {
            self.state.copy_from_slice(x);
            self.started = true;
        }
        let a = 1.0 - (-dt / self.time_constant).exp();
        for ((z, o), &v) in self.state.iter_mut().zip(self.out.iter_mut()).zip(x) {
            let before = *z;
            *z += a * (v - *z);
            *o = (v - 0.5 * (before + *z)) / self.time_constant;
        }
        &self.out
    }
}

impl<R: Regressor> Regressor for &R {
    fn dofs(&self) -> usize {
        (**self).dofs()
    }
    fn params(&self) -> usize {
        (**self).params()
    }
    fn regressor(&self, q: &[f64], qd: &[f64], xi: &[f64], xid: &[f64], out: &mut DMatrix<f64>) {
        (**self).regressor(q, qd, xi, xid, out)
    }
}
