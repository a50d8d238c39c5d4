//! The `four-bar` scenario: an analytic check of thesis §7.3 on our own model of the planar
//! four-bar linkage (Fig. 7.2), independent of the thesis's closed forms.
//!
//! The model: a floating upper rod of length `d` (its centre the base, orientation θ), two
//! legs of length `l` hinged at its ends (hips), each ending in a massless foot on an ankle
//! hinge; point masses at the link centres, legs of mass `m_l`, the rod `m_l / 2`; the feet
//! flat on the ground `d` apart, so the constrained linkage keeps one degree of freedom ξ,
//! the legs' angle to the ground (7.14). At a static configuration the joint torques that
//! hold it with contact wrenches `f` are `τ = G_j − J_jᵀ f`, and the base rows require
//! `G_b = J_bᵀ f` (the Newton-Euler equilibrium (7.15)). `G` and the feet's Jacobians come
//! from central differences of the potential energy and of the feet's poses.
//!
//! The two choices of §7.3.2: the least wrench norm `f = J_b^{ᵀ†} G_b`, and the least torque
//! norm over the 3-dimensional redundancy. Each foot's CoP is `σ = τ_z / f_y` along the
//! ground; its sensitivity `∂σ_R / ∂ξ` is differenced at ξ = π/2.

use nalgebra::{DMatrix, DVector, Vector2};

use crate::report::{CheckedAgainst, Claim};

/// The thesis's closed forms' lengths (implied by its figures: `docs/thesis-results.md`).
const L: f64 = 1.0;
const D: f64 = 0.2;
const G: f64 = 9.81;

/// A four-bar linkage: leg length `l`, hip distance `d`, the legs' masses (left, right) and
/// the rod's (kg).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Linkage {
    /// Leg length (m).
    pub l: f64,
    /// The rod's length, the feet's distance (m).
    pub d: f64,
    /// The legs' masses, left and right (kg).
    pub m_legs: [f64; 2],
    /// The rod's mass (kg).
    pub m_rod: f64,
}

impl Linkage {
    /// The linkage the thesis's figures imply: l = 1, d = 0.2, legs of 1 kg, the rod half.
    pub const THESIS: Linkage = Linkage { l: L, d: D, m_legs: [1.0, 1.0], m_rod: 0.5 };

    fn weight(&self) -> f64 {
        G * (self.m_legs[0] + self.m_legs[1] + self.m_rod)
    }
}

/// q = (x_b, y_b, θ, hip_L, ankle_L, hip_R, ankle_R).
fn rot(t: f64, v: Vector2<f64>) -> Vector2<f64> {
    let (s, c) = t.sin_cos();
    Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y)
}

/// The leg centres and the feet's poses (x, y, ψ).
fn kinematics(k4: &Linkage, q: &[f64; 7]) -> ([Vector2<f64>; 2], [[f64; 3]; 2]) {
    let pb = Vector2::new(q[0], q[1]);
    let mut centres = [Vector2::zeros(); 2];
    let mut feet = [[0.0; 3]; 2];
    for (k, side) in [-1.0f64, 1.0].into_iter().enumerate() {
        let hip = pb + rot(q[2], Vector2::new(side * k4.d / 2.0, 0.0));
        let phi = q[2] + q[3 + 2 * k];
        let dir = Vector2::new(phi.cos(), phi.sin());
        centres[k] = hip - dir * (k4.l / 2.0);
        let foot = hip - dir * k4.l;
        feet[k] = [foot.x, foot.y, phi + q[4 + 2 * k]];
    }
    (centres, feet)
}

fn potential(k4: &Linkage, q: &[f64; 7]) -> f64 {
    let (c, _) = kinematics(k4, q);
    G * (k4.m_legs[0] * c[0].y + k4.m_legs[1] * c[1].y + k4.m_rod * q[1])
}

/// The configuration of (7.14) at ξ: θ = 0, legs at ξ to the ground, feet flat at x = 0, d.
fn configuration(k4: &Linkage, xi: f64) -> [f64; 7] {
    [k4.d / 2.0 + k4.l * xi.cos(), k4.l * xi.sin(), 0.0, xi, -xi, xi, -xi]
}

/// `G = ∂V/∂q` and the feet's Jacobians `∂(x, y, ψ)/∂q` (3 × 7 each), by central differences.
fn derivatives(k4: &Linkage, q: &[f64; 7]) -> (DVector<f64>, [DMatrix<f64>; 2]) {
    let h = 1e-6;
    let mut g = DVector::zeros(7);
    let mut j = [DMatrix::zeros(3, 7), DMatrix::zeros(3, 7)];
    for i in 0..7 {
        let (mut qp, mut qm) = (*q, *q);
        qp[i] += h;
        qm[i] -= h;
        g[i] = (potential(k4, &qp) - potential(k4, &qm)) / (2.0 * h);
        let (_, fp) = kinematics(k4, &qp);
        let (_, fm) = kinematics(k4, &qm);
        for k in 0..2 {
            for r in 0..3 {
                j[k][(r, i)] = (fp[k][r] - fm[k][r]) / (2.0 * h);
            }
        }
    }
    (g, j)
}

/// The feet's wrenches (f_x, f_y, τ_z each, stacked) and the joint torques at ξ.
pub fn wrenches(k4: &Linkage, xi: f64, min_torque: bool) -> (DVector<f64>, DVector<f64>) {
    let q = configuration(k4, xi);
    let (g, j) = derivatives(k4, &q);
    // Jᵀ split into base rows (3 × 6) and joint rows (4 × 6).
    let mut jt = DMatrix::zeros(7, 6);
    for (k, jk) in j.iter().enumerate() {
        jt.view_mut((0, 3 * k), (7, 3)).copy_from(&jk.transpose());
    }
    let a = jt.rows(0, 3).into_owned();
    let jj = jt.rows(3, 4).into_owned();
    let gb = g.rows(0, 3).into_owned();
    let gj = g.rows(3, 4).into_owned();
    let a_pinv = a.clone().pseudo_inverse(1e-12).expect("SVD");
    let mut f = &a_pinv * &gb;
    if min_torque {
        // f = f₀ + N γ, N = 1 − A⁺A (rank 3); γ = argmin ‖G_j − J_jᵀ (f₀ + N γ)‖.
        let n = DMatrix::identity(6, 6) - &a_pinv * &a;
        let b = &jj * &n;
        let gamma = b.pseudo_inverse(1e-9).expect("SVD") * (&gj - &jj * &f);
        f += &n * gamma;
    }
    let tau = &gj - &jj * &f;
    (f, tau)
}

/// The right foot's CoP (m, along the ground from the foot) at ξ.
pub fn cop_right(k4: &Linkage, xi: f64, min_torque: bool) -> f64 {
    let (f, _) = wrenches(k4, xi, min_torque);
    f[5] / f[4]
}

/// Thesis §7.3.2.1: the right CoP's sensitivity under the least wrench norm.
pub fn thesis_eta_wrench(xi: f64) -> f64 {
    -60.0 * L * xi.sin() * (D * D + 4.0) / (5.0 * D * D - 6.0 * L * D * xi.cos() + 20.0).powi(2)
}

/// Thesis §7.3.2.2: under the least torque norm.
pub fn thesis_eta_torque(xi: f64) -> f64 {
    -15.0 * L * D * D * xi.sin() / (2.0 * (5.0 * D - 3.0 * L * xi.cos()).powi(2))
}

/// The right CoP under the least torque norm, as the thesis gives it.
pub fn thesis_cop_torque(xi: f64) -> f64 {
    3.0 * L * D * xi.cos() / (10.0 * D - 6.0 * L * xi.cos())
}

/// The angle below π/2 at which a foot's normal force reaches zero under the least torque
/// norm (bisection on the lighter foot's f_y), in degrees from the vertical.
pub fn zero_force_angle(k4: &Linkage) -> Option<f64> {
    let lighter = |xi: f64| {
        let (f, _) = wrenches(k4, xi, true);
        f[1].min(f[4])
    };
    let (mut hi, mut lo) = (std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2 - 50f64.to_radians());
    if lighter(lo) > 0.0 {
        return None;
    }
    for _ in 0..60 {
        let mid = 0.5 * (hi + lo);
        if lighter(mid) > 0.0 {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Some((std::f64::consts::FRAC_PI_2 - 0.5 * (hi + lo)).to_degrees())
}

/// The four-bar report: numbers and claims, on the thesis's linkage.
pub fn report(numbers: &mut serde_json::Map<String, serde_json::Value>, claims: &mut Vec<Claim>) {
    report_for(&Linkage::THESIS, numbers, claims)
}

/// The four-bar report on the linkage `k4`, against the thesis's closed forms (which are
/// for [`Linkage::THESIS`]: on another linkage the claims fail, as the tests show).
pub fn report_for(k4: &Linkage, numbers: &mut serde_json::Map<String, serde_json::Value>, claims: &mut Vec<Claim>) {
    let xi = std::f64::consts::FRAC_PI_2;
    let h = 1e-4;
    let eta = |mt: bool| (cop_right(k4, xi + h, mt) - cop_right(k4, xi - h, mt)) / (2.0 * h);
    let (ew, et) = (eta(false), eta(true));
    let (tw, tt) = (thesis_eta_wrench(xi), thesis_eta_torque(xi));
    numbers.insert("eta_min_wrench".into(), serde_json::json!(ew));
    numbers.insert("eta_min_torque".into(), serde_json::json!(et));
    numbers.insert("thesis_eta_min_wrench".into(), serde_json::json!(tw));
    numbers.insert("thesis_eta_min_torque".into(), serde_json::json!(tt));
    let zero = zero_force_angle(k4);
    numbers.insert("zero_force_angle_deg".into(), serde_json::json!(zero));
    // Where the thesis's CoP for the least torque norm diverges: 10 d = 6 l cos ξ.
    let thesis_pole = (std::f64::consts::FRAC_PI_2 - (10.0 * D / (6.0 * L)).acos()).to_degrees();
    numbers.insert("thesis_cop_pole_deg".into(), serde_json::json!(thesis_pole));
    // The CoP curves against the thesis's closed form, ξ within ±15° of vertical. Our ξ
    // runs the other way round and our feet are the thesis's mirrored: its σ_R(ξ) is our
    // −σ_R(π − ξ) (point-symmetric about the vertical). As printed the two differ beyond the
    // common slope at π/2.
    let worst_as_printed = (-15..=15)
        .map(|k| {
            let x = xi + (k as f64).to_radians();
            (cop_right(k4, x, true) - thesis_cop_torque(x)).abs()
        })
        .fold(0.0, f64::max);
    let worst_cop_diff = (-15..=15)
        .map(|k| {
            let x = xi + (k as f64).to_radians();
            (cop_right(k4, x, true) + thesis_cop_torque(std::f64::consts::PI - x)).abs()
        })
        .fold(0.0, f64::max);
    numbers.insert("cop_min_torque_vs_thesis_as_printed_max_abs".into(), serde_json::json!(worst_as_printed));
    numbers.insert("cop_min_torque_vs_thesis_max_abs".into(), serde_json::json!(worst_cop_diff));
    let f_eq = wrenches(k4, xi, false).0;
    let mg = k4.weight();
    claims.push(Claim {
        thesis: format!("§7.3.3: η_R(π/2) = {:.4} m/rad under the least wrench norm", tw),
        ours: format!("{ew:.4} m/rad (our model, differenced)"),
        // Measured to 2e-8 relative (the differences' round-off).
        holds: (ew - tw).abs() < 1e-6 * tw.abs(),
        against: CheckedAgainst::ClosedForm,
    });
    claims.push(Claim {
        thesis: format!("§7.3.3: η_R(π/2) = {:.4} m/rad under the least torque norm, about half", tt),
        ours: format!("{et:.4} m/rad; ratio to the least wrench norm's {:.3}", et / ew),
        holds: (et - tt).abs() < 1e-6 * tt.abs(),
        against: CheckedAgainst::ClosedForm,
    });
    claims.push(Claim {
        thesis: format!(
            "§7.3.2.2: one foot's normal force reaches zero near ±18° (the closed form's pole is at {thesis_pole:.1}°)"
        ),
        ours: match zero {
            Some(z) => format!("±{z:.2}° from the vertical"),
            None => "no zero within 50°".into(),
        },
        // The thesis reads ~18° off its plot; the closed form's pole is the exact figure.
        holds: zero.is_some_and(|z| (z - thesis_pole).abs() < 1e-6),
        against: CheckedAgainst::ClosedForm,
    });
    claims.push(Claim {
        thesis: "§7.3.2.1: the least wrench norm keeps each vertical force near m g / 2".into(),
        ours: format!("at π/2: f_y = {:.4} and {:.4} of m g", f_eq[1] / mg, f_eq[4] / mg),
        holds: (f_eq[1] / mg - 0.5).abs() < 1e-9 && (f_eq[4] / mg - 0.5).abs() < 1e-9,
        against: CheckedAgainst::ClosedForm,
    });
    claims.push(Claim {
        thesis: "(7.23) with (7.22): the least-torque CoP curve".into(),
        ours: format!(
            "within ±15° ours is the closed form mirrored (ξ → π − ξ, σ → −σ: the feet's and ξ's conventions \
             differ) to {worst_cop_diff:.1e} m; compared as printed they differ by up to {worst_as_printed:.3} m"
        ),
        // Measured 8e-10 m.
        holds: worst_cop_diff < 2e-9,
        against: CheckedAgainst::ClosedForm,
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_wrenches_hold_the_linkage_in_equilibrium() {
        let k4 = Linkage::THESIS;
        for xi in [1.2, std::f64::consts::FRAC_PI_2, 1.9] {
            for mt in [false, true] {
                let (f, tau) = wrenches(&k4, xi, mt);
                // Total vertical force m g, total horizontal force zero.
                assert!((f[1] + f[4] - k4.weight()).abs() < 1e-6, "{f}");
                assert!((f[0] + f[3]).abs() < 1e-6, "{f}");
                assert!(tau.iter().all(|v| v.is_finite()));
            }
        }
        // Minimizing the torques does lower them.
        let (_, tw) = wrenches(&k4, 1.4, false);
        let (_, tt) = wrenches(&k4, 1.4, true);
        assert!(tt.norm() < tw.norm(), "{} {}", tt.norm(), tw.norm());
    }

    /// Every claim holds on the thesis's linkage and fails on one it does not describe: the
    /// hips 0.25 m apart (the least wrench norm's sensitivity, the zero-force angle, the CoP
    /// curve), the legs 1.2 m long (the least torque norm's sensitivity), or the right leg
    /// 20 % heavier (the equal vertical forces).
    #[test]
    fn the_claims_hold_on_the_thesis_linkage_only() {
        let verdicts = |k4: &Linkage| {
            let (mut numbers, mut claims) = (serde_json::Map::new(), Vec::new());
            report_for(k4, &mut numbers, &mut claims);
            claims.iter().map(|c| c.holds).collect::<Vec<_>>()
        };
        assert_eq!(verdicts(&Linkage::THESIS), [true; 5]);
        // At π/2 the least-torque sensitivity is −0.3 l whatever d: that claim holds on the
        // wider linkage and fails on a longer one.
        let wider = Linkage { d: 0.25, ..Linkage::THESIS };
        assert_eq!(verdicts(&wider), [false, true, false, true, false]);
        let longer = Linkage { l: 1.2, ..Linkage::THESIS };
        assert!(!verdicts(&longer)[1], "{:?}", verdicts(&longer));
        let heavier = Linkage { m_legs: [1.0, 1.2], ..Linkage::THESIS };
        assert!(!verdicts(&heavier)[3], "{:?}", verdicts(&heavier));
    }
}
