//! Collocated adaptive control (thesis ch. 4) on the 2R arm of §4.3, against an independent
//! Lagrangian model of the same arm (built from the physical parameters, Coriolis from the
//! Christoffel symbols of a finite-differenced mass matrix, gravity from the potential's
//! finite-differenced gradient), integrated with RK4 at 1 ms.

use controllers::adaptive::{
    AccelerationFeedback, AdaptiveError, AdaptiveGains, CollocatedAdaptive, DerivativeFilter, Regressor, TwoLink,
};
use nalgebra::{DMatrix, Matrix2, Vector2};

/// Table 4.1.
struct Arm {
    m: [f64; 2],
    l: [f64; 2],
    i: [f64; 2],
    a: [f64; 2],
    fv: [f64; 2],
    g: f64,
}

const TABLE_4_1: Arm =
    Arm { m: [2.0, 2.0], l: [0.75, 0.75], i: [0.2528, 0.2528], a: [1.5, 1.5], fv: [1.0, 1.0], g: 9.81 };

impl Arm {
    fn mass(&self, q: &Vector2<f64>) -> Matrix2<f64> {
        let [m1, m2] = self.m;
        let [l1, l2] = self.l;
        let [i1, i2] = self.i;
        let a1 = self.a[0];
        let c2 = q[1].cos();
        let m22 = i2 + m2 * l2 * l2;
        let m12 = m22 + m2 * a1 * l2 * c2;
        let m11 = i1 + m1 * l1 * l1 + i2 + m2 * (a1 * a1 + l2 * l2 + 2.0 * a1 * l2 * c2);
        Matrix2::new(m11, m12, m12, m22)
    }
    fn potential(&self, q: &Vector2<f64>) -> f64 {
        let [m1, m2] = self.m;
        let [l1, l2] = self.l;
        self.g * (m1 * l1 * q[0].sin() + m2 * (self.a[0] * q[0].sin() + l2 * (q[0] + q[1]).sin()))
    }
    fn gravity(&self, q: &Vector2<f64>) -> Vector2<f64> {
        let h = 1e-6;
        Vector2::from_fn(|i, _| {
            let mut p = *q;
            p[i] += h;
            let mut n = *q;
            n[i] -= h;
            (self.potential(&p) - self.potential(&n)) / (2.0 * h)
        })
    }
    /// C(q, q̇) from the Christoffel symbols: C_ij = Σ_k ½ (∂_k M_ij + ∂_j M_ik − ∂_i M_jk) q̇_k.
    fn coriolis(&self, q: &Vector2<f64>, qd: &Vector2<f64>) -> Matrix2<f64> {
        let h = 1e-6;
        let dm: Vec<Matrix2<f64>> = (0..2)
            .map(|k| {
                let mut p = *q;
                p[k] += h;
                let mut n = *q;
                n[k] -= h;
                (self.mass(&p) - self.mass(&n)) / (2.0 * h)
            })
            .collect();
        Matrix2::from_fn(|i, j| {
            (0..2).map(|k| 0.5 * (dm[k][(i, j)] + dm[j][(i, k)] - dm[i][(j, k)]) * qd[k]).sum::<f64>()
        })
    }
    /// `M ξ̇ + C(q, q̇) ξ + g + F ξ`.
    fn inverse(&self, q: &Vector2<f64>, qd: &Vector2<f64>, xi: &Vector2<f64>, xid: &Vector2<f64>) -> Vector2<f64> {
        self.mass(q) * xid
            + self.coriolis(q, qd) * xi
            + self.gravity(q)
            + Vector2::new(self.fv[0] * xi[0], self.fv[1] * xi[1])
    }
    fn forward(&self, q: &Vector2<f64>, qd: &Vector2<f64>, tau: &Vector2<f64>) -> Vector2<f64> {
        let rhs = tau - self.inverse(q, qd, qd, &Vector2::zeros());
        self.mass(q).try_inverse().unwrap() * rhs
    }
    /// One RK4 step of length `dt` with the torques held.
    fn rk4(&self, q: &mut Vector2<f64>, qd: &mut Vector2<f64>, tau: &Vector2<f64>, dt: f64) {
        let f = |q: &Vector2<f64>, v: &Vector2<f64>| (*v, self.forward(q, v, tau));
        let (k1q, k1v) = f(q, qd);
        let (k2q, k2v) = f(&(*q + k1q * (dt / 2.0)), &(*qd + k1v * (dt / 2.0)));
        let (k3q, k3v) = f(&(*q + k2q * (dt / 2.0)), &(*qd + k2v * (dt / 2.0)));
        let (k4q, k4v) = f(&(*q + k3q * dt), &(*qd + k3v * dt));
        *q += (k1q + k2q * 2.0 + k3q * 2.0 + k4q) * (dt / 6.0);
        *qd += (k1v + k2v * 2.0 + k3v * 2.0 + k4v) * (dt / 6.0);
    }
    fn base_parameters(&self) -> [f64; 8] {
        TwoLink { a: self.a, g: self.g }.base_parameters(self.m, self.l, self.i, self.fv)
    }
}

/// A deterministic sequence in [−1, 1) (no RNG dependency).
fn wave(k: usize) -> f64 {
    ((k as f64 * 12.9898).sin() * 43758.5453).fract()
}

#[test]
fn the_regressor_is_the_lagrangian_dynamics_linear_in_the_base_parameters() {
    let arm = TABLE_4_1;
    let sys = TwoLink { a: arm.a, g: arm.g };
    let pi = nalgebra::DVector::from_column_slice(&arm.base_parameters());
    // (4.20)'s values as printed for Table 4.1.
    let printed = [2.0, -1.5, 1.3778, 2.0, -1.5, 1.3778, 1.0, 1.0];
    for (a, b) in pi.iter().zip(printed) {
        assert!((a - b).abs() < 1e-12, "{pi}");
    }
    let mut y = DMatrix::zeros(2, 8);
    let mut worst = 0.0f64;
    for t in 0..200 {
        let v: Vec<f64> = (0..8).map(|i| 3.0 * wave(8 * t + i)).collect();
        let (q, qd, xi, xid) =
            (Vector2::new(v[0], v[1]), Vector2::new(v[2], v[3]), Vector2::new(v[4], v[5]), Vector2::new(v[6], v[7]));
        sys.regressor(q.as_slice(), qd.as_slice(), xi.as_slice(), xid.as_slice(), &mut y);
        let ours = &y * &pi;
        let lagrange = arm.inverse(&q, &qd, &xi, &xid);
        worst = worst.max((ours[0] - lagrange[0]).abs()).max((ours[1] - lagrange[1]).abs());
    }
    eprintln!("|Y π − (M ξ̇ + C ξ + g + F ξ)| up to {worst:.2e} N m");
    // Measured 1.05e-8: the finite differences' error in the independent model.
    assert!(worst < 2.1e-8, "{worst}");
}

/// A closed-loop run: the arm from rest at q = 0, the controller at 10 kHz, torques
/// saturated at `saturation`; returns each tick's (t, e, V, det M̂_n, η).
fn closed_loop(
    passive: usize,
    gains: AdaptiveGains,
    pi0: [f64; 8],
    saturation: f64,
    seconds: f64,
) -> Vec<(f64, Vec<f64>, f64, f64, f64)> {
    closed_loop_with(passive, gains, pi0, saturation, seconds, true)
}

fn closed_loop_with(
    passive: usize,
    gains: AdaptiveGains,
    pi0: [f64; 8],
    saturation: f64,
    seconds: f64,
    feedforward: bool,
) -> Vec<(f64, Vec<f64>, f64, f64, f64)> {
    let arm = TABLE_4_1;
    let sys = TwoLink { a: arm.a, g: arm.g };
    let pi = nalgebra::DVector::from_column_slice(&arm.base_parameters());
    let gamma_inv = gains.gamma.clone().try_inverse().unwrap();
    let (l1, l2, kk) = (gains.lambda1.clone(), gains.lambda2.clone(), gains.k.clone());
    let mut c = CollocatedAdaptive::new(sys, passive, gains, &pi0, &[0.0, 0.0]).unwrap();
    if !feedforward {
        c = c.without_feedforward();
    }
    let (mut q, mut qd) = (Vector2::zeros(), Vector2::zeros());
    // 10 kHz. At 1 kHz the laws' explicit Euler goes unstable for Γ = 1₈ on this arm: Lemma
    // 4.1's V rose from 55 to 105 between 1.2 and 1.4 s and the run diverged (measured).
    let dt: f64 = 1e-4;
    let m = 2 - passive;
    let mut out = Vec::new();
    for k in 0..(seconds / dt) as usize {
        let t = k as f64 * dt;
        let w = std::f64::consts::PI;
        // r(t) = π/2 (1 + sin πt) on each collocated joint.
        let (r, rd, rdd) =
            (w / 2.0 * (1.0 + (w * t).sin()), w * w / 2.0 * (w * t).cos(), -w * w * w / 2.0 * (w * t).sin());
        // The Lyapunov function (A.1) before the step: ξ̃_c = ξ_c − ṙ.
        let e: Vec<f64> = (0..m).map(|j| q[passive + j] - r).collect();
        let s = qd - Vector2::from_column_slice(c.xi().as_slice());
        let pt = c.parameters() - &pi;
        let mut v = 0.5 * (s.transpose() * arm.mass(&q) * s)[0] + 0.5 * pt.dot(&(&gamma_inv * &pt));
        for j in 0..m {
            let xt = c.xi()[passive + j] - rd + l1[j] * e[j];
            v += kk[j] * l1[j] * e[j] * e[j] + l1[j] * kk[j] / l2[j] * xt * xt;
        }
        let tau = match c.step(q.as_slice(), qd.as_slice(), &vec![r; m], &vec![rd; m], &vec![rdd; m], dt) {
            Ok(t) => t.clone(),
            Err(e) => {
                eprintln!("stopped at {t:.3} s: {e}");
                break;
            }
        };
        let st = c.status().clone();
        out.push((t, e, v, st.det_mn, st.eta));
        let mut full = Vector2::zeros();
        for j in 0..m {
            full[passive + j] = tau[j].clamp(-saturation, saturation);
        }
        arm.rk4(&mut q, &mut qd, &full, dt);
    }
    out
}

/// §4.3.1's gains: Λ₁ = Λ₂ = K = 1₂ "as printed", read as identities of the sizes the laws
/// need (m for Λ₁, Λ₂, K; k for K_n, not printed there, 1 as in §4.3.2), Γ = 1₈.
fn gains(m: usize, k: usize, eps: Option<f64>) -> AdaptiveGains {
    AdaptiveGains {
        lambda1: vec![1.0; m],
        lambda2: vec![1.0; m],
        k: vec![1.0; m],
        k_n: vec![1.0; k],
        gamma: DMatrix::identity(8, 8),
        epsilon: eps,
    }
}

/// §4.3.1's π̂(0).
const PI0: [f64; 8] = [1.8, -1.0, 0.8, 2.6, -2.0, 1.7, 0.9, 1.1];

#[test]
fn slotine_li_tracks_with_a_non_increasing_lyapunov_function() {
    // Lemma 4.1: both joints actuated, no saturation.
    let run = closed_loop(0, gains(2, 0, None), PI0, f64::INFINITY, 30.0);
    let rise = run.windows(2).map(|w| w[1].2 - w[0].2).fold(f64::NEG_INFINITY, f64::max);
    let v0 = run[0].2;
    let late: f64 = run.iter().filter(|x| x.0 > 25.0).map(|x| x.1.iter().map(|e| e * e).sum::<f64>()).sum::<f64>();
    let n = run.iter().filter(|x| x.0 > 25.0).count() as f64;
    let rms = (late / n).sqrt();
    eprintln!(
        "V(0) {v0:.3}, V(30) {:.3e}, largest rise per tick {rise:.2e}, e RMS over 25-30 s {rms:.2e}",
        run.last().unwrap().2
    );
    // Measured: the largest rise 5.4e-7 (the integration's, V(0) = 90), e RMS 3.7e-4 rad.
    assert!(rise < 1.1e-6, "{rise}");
    assert!(rms < 7.4e-4, "{rms}");
}

#[test]
fn the_collocated_law_keeps_its_lyapunov_function_non_increasing() {
    // Theorem 4.1: the hip passive, no saturation, the plain adaptation (4.11).
    let run = closed_loop(1, gains(1, 1, None), PI0, f64::INFINITY, 30.0);
    assert!(run.len() >= 299_999, "stopped at {:.3} s", run.last().unwrap().0);
    let rise = run.windows(2).map(|w| w[1].2 - w[0].2).fold(f64::NEG_INFINITY, f64::max);
    let late: Vec<f64> = run.iter().filter(|x| x.0 > 25.0).map(|x| x.1[0] * x.1[0]).collect();
    let rms = (late.iter().sum::<f64>() / late.len() as f64).sqrt();
    eprintln!(
        "V(0) {:.3}, V(30) {:.3e}, largest rise per tick {rise:.2e}, e RMS over 25-30 s {rms:.2e}",
        run[0].2,
        run.last().unwrap().2
    );
    // Measured: the largest rise 9.6e-8 (V(0) = 45), e RMS 1.2e-3 rad.
    assert!(rise < 2e-7, "{rise}");
    assert!(rms < 2.4e-3, "{rms}");
}

/// |e| statistics of a run: RMS over 25-30 s and the largest after 2 s.
fn error_stats(run: &[(f64, Vec<f64>, f64, f64, f64)]) -> (f64, f64) {
    let late: Vec<f64> = run.iter().filter(|x| x.0 > 25.0).map(|x| x.1[0] * x.1[0]).collect();
    let rms = (late.iter().sum::<f64>() / late.len().max(1) as f64).sqrt();
    let peak = run.iter().filter(|x| x.0 > 2.0).map(|x| x.1[0].abs()).fold(0.0, f64::max);
    (rms, peak)
}

#[test]
fn without_its_feedforward_the_law_tracks_worse() {
    // Fig. 4.3's first comparison, unsaturated: the PID-like law (Y_c π̂ ≡ 0) against
    // (4.10)-(4.17), both desingularized as printed (ε = 1.5).
    let runs: Vec<_> = [true, false]
        .iter()
        .map(|&ff| closed_loop_with(1, gains(1, 1, Some(1.5)), PI0, f64::INFINITY, 30.0, ff))
        .collect();
    for r in &runs {
        assert!(r.len() >= 299_999, "stopped at {:.3} s", r.last().unwrap().0);
    }
    let (with, without) = (error_stats(&runs[0]), error_stats(&runs[1]));
    eprintln!(
        "e RMS over 25-30 s / largest |e| after 2 s: with the feedforward {:.3e} / {:.3}, without {:.3e} / {:.3}",
        with.0, with.1, without.0, without.1
    );
    // Measured: RMS 1.2e-3 against 0.82 rad, peaks 2.3 against 3.1 rad.
    assert!(without.0 > 300.0 * with.0 && without.1 > 1.2 * with.1, "{with:?} {without:?}");
}

#[test]
fn the_desingularized_adaptation_keeps_det_mn_above_epsilon() {
    // §4.3.1 as printed: ε = 1.5, the input saturated at 73 N m.
    let eps = 1.5;
    let run = closed_loop(1, gains(1, 1, Some(eps)), PI0, 73.0, 30.0);
    assert!(run.len() >= 299_999, "stopped at {:.3} s", run.last().unwrap().0);
    let lowest = run.iter().map(|x| x.3).fold(f64::INFINITY, f64::min);
    let active = run.iter().filter(|x| x.4 != 0.0).count();
    let late: Vec<f64> = run.iter().filter(|x| x.0 > 25.0).map(|x| x.1[0].abs()).collect();
    eprintln!(
        "det M̂_n ≥ {lowest:.4} (ε {eps}), η active on {active} ticks, |e| over 25-30 s up to {:.3e}",
        late.iter().copied().fold(0.0, f64::max)
    );
    // Measured 1.5001: the switch looked at one step ahead holds the floor.
    assert!(lowest >= eps * (1.0 - 1e-4), "{lowest}");
}

#[test]
fn bad_input_is_a_typed_error() {
    let sys = TwoLink::thesis();
    let g = gains(1, 1, Some(1.5));
    assert!(matches!(
        CollocatedAdaptive::new(sys.clone(), 2, g.clone(), &PI0, &[0.0, 0.0]),
        Err(AdaptiveError::Config(_))
    ));
    assert!(matches!(
        CollocatedAdaptive::new(sys.clone(), 1, g.clone(), &PI0[..7], &[0.0, 0.0]),
        Err(AdaptiveError::Dimension { what: "pi_hat", .. })
    ));
    let mut bad_gamma = g.clone();
    bad_gamma.gamma[(0, 0)] = -1.0;
    assert!(matches!(
        CollocatedAdaptive::new(sys.clone(), 1, bad_gamma, &PI0, &[0.0, 0.0]),
        Err(AdaptiveError::Config(_))
    ));
    // π̂ = 0: M̂_n = 0, (4.10b) undefined.
    let mut c = CollocatedAdaptive::new(sys.clone(), 1, g.clone(), &[0.0; 8], &[0.0, 0.0]).unwrap();
    assert!(matches!(
        c.step(&[0.0, 0.0], &[0.0, 0.0], &[0.0], &[0.0], &[0.0], 1e-3),
        Err(AdaptiveError::SingularInertia { .. })
    ));
    let mut c = CollocatedAdaptive::new(sys, 1, g, &PI0, &[0.0, 0.0]).unwrap();
    assert!(matches!(
        c.step(&[f64::NAN, 0.0], &[0.0, 0.0], &[0.0], &[0.0], &[0.0], 1e-3),
        Err(AdaptiveError::NotFinite("q"))
    ));
    assert!(matches!(c.step(&[0.0], &[0.0, 0.0], &[0.0], &[0.0], &[0.0], 1e-3), Err(AdaptiveError::Dimension { .. })));
    assert!(matches!(c.step(&[0.0, 0.0], &[0.0, 0.0], &[0.0], &[0.0], &[0.0], 0.0), Err(AdaptiveError::Config(_))));
}

/// The law (4.7) on the unsaturated arm with `q̈_n` from the hip's velocity: measured (the
/// plant's acceleration over the previous tick, what a causal controller can have) or
/// estimated by the derivative filter. Returns (e RMS over 25-30 s, max |e|) in rad, or the
/// tick at which the law's output stopped being finite.
fn acceleration_feedback_run(time_constant: Option<f64>) -> Result<(f64, f64), usize> {
    let arm = TABLE_4_1;
    let sys = TwoLink { a: arm.a, g: arm.g };
    let mut c = AccelerationFeedback::new(sys, 1, gains(1, 1, None), &PI0, &[0.0]).unwrap();
    let mut filter = time_constant.map(|t| DerivativeFilter::new(1, t).unwrap());
    let (mut q, mut qd) = (Vector2::zeros(), Vector2::<f64>::zeros());
    let dt: f64 = 1e-4;
    let w = std::f64::consts::PI;
    let (mut last_acc, mut sum, mut n, mut peak) = (0.0, 0.0, 0, 0.0f64);
    for k in 0..300_000 {
        let t = k as f64 * dt;
        let (r, rd, rdd) =
            (w / 2.0 * (1.0 + (w * t).sin()), w * w / 2.0 * (w * t).cos(), -w * w * w / 2.0 * (w * t).sin());
        let qdd_n = match filter.as_mut() {
            Some(f) => f.update(&[qd[0]], dt)[0],
            None => last_acc,
        };
        let tau = match c.step(q.as_slice(), qd.as_slice(), &[qdd_n], &[r], &[rd], &[rdd], dt) {
            Ok(t) => t[0],
            Err(_) => return Err(k),
        };
        let e = q[1] - r;
        peak = peak.max(e.abs());
        if t > 25.0 {
            sum += e * e;
            n += 1;
        }
        let before = qd[0];
        arm.rk4(&mut q, &mut qd, &Vector2::new(0.0, tau), dt);
        last_acc = (qd[0] - before) / dt;
    }
    Ok(((sum / n as f64).sqrt(), peak))
}

#[test]
fn the_law_4_7_needs_its_acceleration_filtered() {
    // The thesis's causality caveat, in discrete time: fed the previous tick's q̈_n, (4.7)
    // closes the loop τ̄ → q̈_n → τ̄ with the gain g = −M_nc² / (M_n M_c − M_nc²) (the
    // feedforward's M̂_cn q̈_n through the plant's (M⁻¹)_nc, π̂ ≈ π). On Table 4.1's arm at
    // q₂ = 0, |g| > 1: the loop diverges within ticks, whatever the step.
    let m = TABLE_4_1.mass(&Vector2::zeros());
    let g = -m[(0, 1)].powi(2) / (m[(0, 0)] * m[(1, 1)] - m[(0, 1)].powi(2));
    assert!(g < -1.0, "{g}");
    let measured = acceleration_feedback_run(None);
    // Through s/(T s + 1) the loop is T ẏ = (g − 1) y: stable, and the law tracks.
    let cutoff = acceleration_feedback_run(Some(1.0 / (2.0 * std::f64::consts::PI * 10.0)));
    eprintln!(
        "(4.7) unsaturated: loop gain {g:.2}; the previous tick's q̈_n: {measured:?}; the 10 Hz filter: {cutoff:?}"
    );
    // Measured: non-finite at tick 9.
    assert!(matches!(measured, Err(k) if k < 20), "{measured:?}");
    // Measured: e RMS 1.08e-3 rad over 25-30 s, peak 3.67 rad (the first second's).
    let (rms, peak) = cutoff.expect("the filtered law runs");
    assert!(rms < 2.2e-3 && peak < 4.0, "{rms} {peak}");
}

#[test]
fn the_derivative_filter_has_the_first_order_frequency_response() {
    // x = sin ωt through s/(T s + 1): in steady state ẋ's estimate has the gain
    // 1/√(1 + (ωT)²) and the lag atan(ωT) against ω cos ωt.
    let (w, t_c, dt) = (2.0 * std::f64::consts::PI * 3.0, 1.0 / (2.0 * std::f64::consts::PI * 10.0), 1e-5);
    let mut f = DerivativeFilter::new(1, t_c).unwrap();
    let (gain, lag) = (1.0 / (1.0 + (w * t_c).powi(2)).sqrt(), (w * t_c).atan());
    let mut worst = 0.0f64;
    for k in 0..200_000 {
        let t = k as f64 * dt;
        let y = f.update(&[(w * t).sin()], dt)[0];
        if t > 1.0 {
            let want = gain * w * (w * t - lag).cos();
            worst = worst.max((y - want).abs() / w);
        }
    }
    eprintln!("|estimate − first-order response| / ω up to {worst:.2e}");
    // Measured 3.3e-8 (3.0e-4 without the step's mean of z, which lags by half a step).
    assert!(worst < 6.6e-8, "{worst}");
    // A constant signal has a zero derivative from its first sample on.
    let mut f = DerivativeFilter::new(2, 62.8).unwrap();
    assert_eq!(f.update(&[1.0, -2.0], 1e-3), &[0.0, 0.0]);
    assert_eq!(f.update(&[1.0, -2.0], 1e-3), &[0.0, 0.0]);
}

#[test]
fn bad_input_to_the_law_4_7_and_the_filter_is_a_typed_error() {
    let sys = TwoLink::thesis();
    assert!(matches!(DerivativeFilter::new(1, 0.0), Err(AdaptiveError::Config(_))));
    assert!(matches!(DerivativeFilter::new(1, f64::NAN), Err(AdaptiveError::Config(_))));
    assert!(matches!(
        AccelerationFeedback::new(sys.clone(), 1, gains(1, 1, None), &PI0, &[0.0, 0.0]),
        Err(AdaptiveError::Dimension { what: "xi_c0", .. })
    ));
    let mut bad = gains(1, 1, None);
    bad.k[0] = -1.0;
    assert!(matches!(AccelerationFeedback::new(sys.clone(), 1, bad, &PI0, &[0.0]), Err(AdaptiveError::Config(_))));
    let mut c = AccelerationFeedback::new(sys, 1, gains(1, 1, None), &PI0, &[0.0]).unwrap();
    assert!(matches!(
        c.step(&[0.0, 0.0], &[0.0, 0.0], &[f64::INFINITY], &[0.0], &[0.0], &[0.0], 1e-3),
        Err(AdaptiveError::NotFinite("qdd_n"))
    ));
    assert!(matches!(
        c.step(&[0.0, 0.0], &[0.0, 0.0], &[], &[0.0], &[0.0], &[0.0], 1e-3),
        Err(AdaptiveError::Dimension { what: "qdd_n", .. })
    ));
    // A rejected step leaves π̂ as it was.
    assert_eq!(c.parameters().as_slice(), &PI0);
}
