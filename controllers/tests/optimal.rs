//! Prioritized optimal control (thesis ch. 5): the robot dynamics' derivatives against
//! finite differences of the whole step, both solvers against the closed-form lexicographic
//! optimum of linear hierarchies (several horizons, time steps and dimensions, and a first
//! level only the last step can meet), and bad input.

use controllers::optimal::{
    finite_differences, hddp, poc, Dynamics, HddpOptions, OcError, PocOptions, Residual, RobotDynamics, StopCriteria,
    Task, UpperBodyProblem, UPPER_BODY,
};
use nalgebra::{DMatrix, DVector};

/// A deterministic sequence in [−1, 1).
fn wave(k: usize) -> f64 {
    ((k as f64 * 12.9898).sin() * 43758.5453).fract()
}

#[test]
#[ignore = "needs icub-models"]
fn the_robot_derivatives_agree_with_finite_differences_of_the_step() {
    test_support::refs::require_icub_model();
    let model = wbi::icub::load_model(None, Some(&UPPER_BODY.join(",")), true).unwrap();
    let mut d = RobotDynamics::new(model, 0.02).unwrap();
    let (mut fx, mut fu) = (DMatrix::zeros(22, 22), DMatrix::zeros(22, 11));
    let (mut gx, mut gu) = (DMatrix::zeros(22, 22), DMatrix::zeros(22, 11));
    let mut worst = (0.0f64, 0.0f64);
    for t in 0..20 {
        let x: Vec<f64> = (0..22).map(|i| 0.8 * wave(40 * t + i)).collect();
        let u: Vec<f64> = (0..11).map(|i| 3.0 * wave(40 * t + 30 + i)).collect();
        d.derivatives(&x, &u, &mut fx, &mut fu).unwrap();
        finite_differences(&mut d, &x, &u, &mut gx, &mut gu).unwrap();
        let rel = |a: &DMatrix<f64>, b: &DMatrix<f64>| (a - b).norm() / b.norm();
        worst = (worst.0.max(rel(&fx, &gx)), worst.1.max(rel(&fu, &gu)));
    }
    eprintln!("‖model − central differences‖ / ‖·‖: fx {:.2e}, fu {:.2e}", worst.0, worst.1);
    // Measured 1.5e-7 and 4.4e-10: the one-sided differences of the RNEA in fx; fu = dt M⁻¹.
    assert!(worst.0 < 3e-7 && worst.1 < 9e-10, "{worst:?}");
}

/// A point mass in `dim` dimensions: x = (p, v) (and, with `keep_last`, the last control
/// applied), u = acceleration, explicit Euler; its derivatives by the default finite
/// differences.
struct PointMass {
    dt: f64,
    dim: usize,
    keep_last: bool,
}

impl PointMass {
    /// The planar point mass.
    fn planar(dt: f64) -> PointMass {
        PointMass { dt, dim: 2, keep_last: false }
    }
}

impl Dynamics for PointMass {
    fn nx(&self) -> usize {
        self.dim * if self.keep_last { 3 } else { 2 }
    }
    fn nu(&self) -> usize {
        self.dim
    }
    fn step(&mut self, x: &[f64], u: &[f64], next: &mut [f64]) -> Result<(), OcError> {
        let d = self.dim;
        for a in 0..d {
            next[a] = x[a] + self.dt * x[d + a];
            next[d + a] = x[d + a] + self.dt * u[a];
            if self.keep_last {
                next[2 * d + a] = u[a];
            }
        }
        Ok(())
    }
}

/// `S x_N − t`, S a selection of the final state's coordinates.
struct Position {
    rows: Vec<usize>,
    target: Vec<f64>,
}

impl Residual for Position {
    fn dim(&self) -> usize {
        self.rows.len()
    }
    fn eval(&mut self, x: &[f64], r: &mut [f64], jac: &mut DMatrix<f64>) -> Result<(), OcError> {
        jac.fill(0.0);
        for (k, &i) in self.rows.iter().enumerate() {
            r[k] = x[i] - self.target[k];
            jac[(k, i)] = 1.0;
        }
        Ok(())
    }
}

/// Task 1: p_x(N) = 1. Task 2: p(N) = (−1, 2), in conflict on x. Then the effort.
fn linear_hierarchy() -> Vec<Task> {
    vec![
        Task::reach("x", Box::new(Position { rows: vec![0], target: vec![1.0] })),
        Task::reach("xy", Box::new(Position { rows: vec![0, 1], target: vec![-1.0, 2.0] })),
        Task::effort("effort", 1.0),
    ]
}

/// A hierarchy of final-state selections (rows, targets), then an effort of weight `w`.
struct Hierarchy {
    name: &'static str,
    dim: usize,
    keep_last: bool,
    levels: Vec<(Vec<usize>, Vec<f64>)>,
    w: f64,
}

impl Hierarchy {
    fn tasks(&self) -> Vec<Task> {
        let mut t: Vec<Task> = self
            .levels
            .iter()
            .enumerate()
            .map(|(k, (rows, target))| {
                Task::reach(
                    &format!("level {}", k + 1),
                    Box::new(Position { rows: rows.clone(), target: target.clone() }),
                )
            })
            .collect();
        t.push(Task::effort("effort", self.w));
        t
    }

    /// The lexicographic optimum of (5.3) in closed form, for the dynamics from rest: x_N =
    /// Φ U is linear in the stacked controls U, so each level is a least-squares problem
    /// over the affine set the levels above leave, `U = U* + P y` (P the projector onto
    /// their common null space), and the effort is the least-norm point of the last set.
    /// Returns each level's cost ‖S_k x_N − t_k‖² and the effort's ½ w ‖U‖².
    fn closed_form(&self, n: usize, dt: f64) -> Vec<f64> {
        let mut d = PointMass { dt, dim: self.dim, keep_last: self.keep_last };
        let (nx, nu) = (d.nx(), d.nu());
        // Φ's columns: the final state from a unit control at one step, from rest.
        let mut phi = DMatrix::zeros(nx, n * nu);
        for c in 0..n * nu {
            let mut x = vec![0.0; nx];
            let mut next = vec![0.0; nx];
            for i in 0..n {
                let u: Vec<f64> = (0..nu).map(|a| if i * nu + a == c { 1.0 } else { 0.0 }).collect();
                d.step(&x, &u, &mut next).unwrap();
                std::mem::swap(&mut x, &mut next);
            }
            phi.set_column(c, &DVector::from_vec(x));
        }
        let pinv = |m: &DMatrix<f64>| {
            let svd = m.clone().svd(true, true);
            let top = svd.singular_values.max();
            svd.pseudo_inverse(1e-12 * top.max(f64::MIN_POSITIVE)).unwrap()
        };
        let mut u = DVector::zeros(n * nu);
        let mut free = DMatrix::identity(n * nu, n * nu);
        let selection = |(rows, target): &(Vec<usize>, Vec<f64>)| {
            let a = DMatrix::from_fn(rows.len(), n * nu, |r, c| phi[(rows[r], c)]);
            (a, DVector::from_column_slice(target))
        };
        for level in &self.levels {
            let (a, b) = selection(level);
            let ap = &a * &free;
            let step = pinv(&ap);
            u += &free * (&step * (&b - &a * &u));
            free -= &step * &ap;
        }
        u -= &free * &u;
        let mut costs: Vec<f64> = self
            .levels
            .iter()
            .map(|l| {
                let (a, b) = selection(l);
                (&a * &u - b).norm_squared()
            })
            .collect();
        costs.push(0.5 * self.w * u.norm_squared());
        costs
    }
}

/// The hierarchies both solvers are held to: the planar conflict (p_x(N) = 1 above
/// p(N) = (−1, 2)), a compatible line (position, then velocity), a conflict in space
/// (x and y above a target in x, y and z at rest), and a first level only the last step's
/// control can meet (the last control applied, a state of its own, above a position).
fn hierarchies() -> Vec<Hierarchy> {
    vec![
        Hierarchy {
            name: "planar conflict",
            dim: 2,
            keep_last: false,
            levels: vec![(vec![0], vec![1.0]), (vec![0, 1], vec![-1.0, 2.0])],
            w: 1.0,
        },
        Hierarchy {
            name: "line, position then velocity",
            dim: 1,
            keep_last: false,
            levels: vec![(vec![0], vec![1.0]), (vec![1], vec![-0.5])],
            w: 0.1,
        },
        Hierarchy {
            name: "space, conflict at rest",
            dim: 3,
            keep_last: false,
            levels: vec![(vec![0, 1], vec![1.0, -1.0]), (vec![0, 1, 2, 3, 4, 5], vec![0.0, 0.0, 2.0, 0.0, 0.0, 0.0])],
            w: 2.0,
        },
        Hierarchy {
            name: "level 1 met only at the last step",
            dim: 2,
            keep_last: true,
            levels: vec![(vec![4, 5], vec![0.5, -0.3]), (vec![0, 1], vec![1.0, 1.0])],
            w: 1.0,
        },
    ]
}

#[test]
fn both_solvers_reach_the_closed_form_lexicographic_optimum_of_linear_hierarchies() {
    let stop = StopCriteria { abs_tol: 1e-14, rel_tol: 1e-12, max_iterations: 500 };
    let close = |got: f64, want: f64| (got - want).abs() <= 1e-6 * want.abs().max(1e-6);
    let mut cases = 0;
    for h in hierarchies() {
        let grid: &[(usize, f64)] = if h.name == "planar conflict" {
            &[(5, 0.1), (20, 0.05), (20, 0.1), (20, 0.2), (40, 0.1)]
        } else {
            &[(10, 0.1), (25, 0.05)]
        };
        for &(n, dt) in grid {
            let want = h.closed_form(n, dt);
            let x0 = DVector::zeros(if h.keep_last { 3 * h.dim } else { 2 * h.dim });
            let u0 = vec![DVector::zeros(h.dim); n];
            let mut d = PointMass { dt, dim: h.dim, keep_last: h.keep_last };
            let hd = hddp(&mut d, &x0, &u0, &mut h.tasks(), &HddpOptions { stop: stop.clone(), ..Default::default() })
                .unwrap()
                .report;
            let po = poc(&mut d, &x0, &u0, &mut h.tasks(), &PocOptions { stop: stop.clone(), ..Default::default() })
                .unwrap()
                .report;
            for (solver, r) in [("HDDP", &hd), ("POC", &po)] {
                eprintln!(
                    "{} N = {n} dt = {dt} {solver}: costs {:?}, closed form {:?}, {} iterations",
                    h.name, r.costs, want, r.iterations
                );
                let ok = r.costs.iter().zip(&want).all(|(&g, &w)| close(g, w));
                assert!(ok, "{} N = {n} dt = {dt} {solver}: {:?} against the closed form {want:?}", h.name, r.costs);
            }
            cases += 1;
        }
    }
    assert_eq!(cases, 11);
}

#[test]
fn without_the_range_floor_hddp_misses_the_optimum() {
    // The opposite case: the relative range test alone (`range_floor = 0`) takes a reaching
    // task's round-off value function for a direction at every step before the one that
    // meets it, so the task claims those steps from the effort, which is then left to one
    // impulse. The closed-form check above fails on it by orders of magnitude.
    let (n, dt) = (20, 0.1);
    let h = &hierarchies()[0];
    let want = h.closed_form(n, dt)[2];
    let stop = StopCriteria { abs_tol: 1e-14, rel_tol: 1e-12, max_iterations: 500 };
    let effort = |range_floor: f64| {
        let opts = HddpOptions { stop: stop.clone(), range_floor, ..Default::default() };
        let r =
            hddp(&mut PointMass::planar(dt), &DVector::zeros(4), &vec![DVector::zeros(2); n], &mut h.tasks(), &opts);
        r.unwrap().report.costs[2]
    };
    let (floored, relative_only) = (effort(HddpOptions::default().range_floor), effort(0.0));
    eprintln!("effort: {floored} with the floor, {relative_only} without; closed form {want}");
    assert!((floored - want).abs() < 1e-6 * want, "{floored}");
    assert!(relative_only > 100.0 * want, "{relative_only}");
}

#[test]
fn the_closed_form_is_the_lexicographic_optimum_and_not_the_weighted_one() {
    // The reference itself, checked: on the planar conflict from rest, p(N) = (1, 2) exactly
    // (level 1 met, level 2 at (1 − (−1))² = 4), and the effort is the least control energy
    // that reaches it, ½ bᵀ (G Gᵀ)⁻¹ b with G the map from the controls to p(N).
    let (n, dt) = (20, 0.1);
    let h = &hierarchies()[0];
    let c = h.closed_form(n, dt);
    let mut g = DMatrix::zeros(2, 2 * n);
    for i in 0..n {
        for a in 0..2 {
            // p_N = Σ_i dt² (N − 1 − i) u_i under explicit Euler from rest.
            g[(a, 2 * i + a)] = dt * dt * (n - 1 - i) as f64;
        }
    }
    let b = DVector::from_vec(vec![1.0, 2.0]);
    let energy = 0.5 * b.dot(&((&g * g.transpose()).try_inverse().unwrap() * &b));
    assert!(c[0] < 1e-20 && (c[1] - 4.0).abs() < 1e-12, "{c:?}");
    assert!((c[2] - energy).abs() < 1e-9 * energy, "{} against {energy}", c[2]);
    // What a solver that took the impulse at the last step that moves p(N) (u_{N−2}) would
    // pay, ½ · 5 / dt⁴: far from the optimum, so the test above tells the two apart.
    assert!(0.5 * 5.0 / dt.powi(4) > 1000.0 * c[2]);
}

/// A point mass whose step is not finite once |u| exceeds `limit`: a diverging trial.
struct Fragile {
    inner: PointMass,
    limit: f64,
}

impl Dynamics for Fragile {
    fn nx(&self) -> usize {
        4
    }
    fn nu(&self) -> usize {
        2
    }
    fn step(&mut self, x: &[f64], u: &[f64], next: &mut [f64]) -> Result<(), OcError> {
        self.inner.step(x, u, next)?;
        if u.iter().any(|v| v.abs() > self.limit) {
            next.fill(f64::NAN);
        }
        Ok(())
    }
}

#[test]
fn bad_input_is_a_typed_error_or_a_safe_fallback() {
    let d = || PointMass::planar(0.1);
    let x0 = DVector::zeros(4);
    let u0 = vec![DVector::zeros(2); 10];
    let opts = HddpOptions::default();
    let mut t = linear_hierarchy();
    let mut bad_x = x0.clone();
    bad_x[1] = f64::NAN;
    assert!(matches!(hddp(&mut d(), &bad_x, &u0, &mut t, &opts), Err(OcError::NotFinite("x0"))));
    assert!(matches!(
        hddp(&mut d(), &DVector::zeros(3), &u0, &mut t, &opts),
        Err(OcError::Dimension { what: "x0", .. })
    ));
    assert!(matches!(hddp(&mut d(), &x0, &[], &mut t, &opts), Err(OcError::Config(_))));
    assert!(matches!(hddp(&mut d(), &x0, &u0, &mut [], &opts), Err(OcError::Config(_))));
    let mut none = vec![Task { name: "nothing".into(), residual: None, effort: 0.0, is_effort_only: true }];
    assert!(matches!(poc(&mut d(), &x0, &u0, &mut none, &PocOptions::default()), Err(OcError::Config(_))));
    assert!(matches!(
        poc(&mut d(), &x0, &u0, &mut t, &PocOptions { factor: 1.0, ..Default::default() }),
        Err(OcError::Config(_))
    ));
    for bad in [
        HddpOptions { reg_factor: 1.0, ..Default::default() },
        HddpOptions { lambda0: f64::NAN, ..Default::default() },
        HddpOptions { line_search_ratio: 1.0, ..Default::default() },
        HddpOptions { line_search_trials: 0, ..Default::default() },
    ] {
        assert!(matches!(hddp(&mut d(), &x0, &u0, &mut t, &bad), Err(OcError::Config(_))), "{bad:?}");
    }
    assert!(matches!(
        poc(&mut d(), &x0, &u0, &mut t, &PocOptions { epsilon: f64::NAN, ..Default::default() }),
        Err(OcError::Config(_))
    ));
    // An initial guess whose trajectory is not finite.
    let mut fragile = Fragile { inner: d(), limit: 1.0 };
    let big = vec![DVector::from_vec(vec![5.0, 0.0]); 10];
    assert!(matches!(hddp(&mut fragile, &x0, &big, &mut t, &opts), Err(OcError::Diverged { step: 1 })));
    // Trials that diverge are rejected by the line search and the penalties: both solvers
    // finish with finite costs and task 1 improved.
    let mut t = linear_hierarchy();
    let h = hddp(&mut Fragile { inner: d(), limit: 2.0 }, &x0, &u0, &mut t, &opts).unwrap();
    assert!(h.report.costs.iter().all(|c| c.is_finite()) && h.report.costs[0] < 0.5, "{:?}", h.report);
    assert!(h.report.stalled || h.report.converged, "{:?}", h.report);
    let mut t = linear_hierarchy();
    let strict = PocOptions { stop: StopCriteria::fine(), ..Default::default() };
    let p = poc(&mut Fragile { inner: d(), limit: 2.0 }, &x0, &u0, &mut t, &strict).unwrap();
    eprintln!("POC on the fragile point mass: {:?}", p.report);
    assert!(p.report.costs.iter().all(|c| c.is_finite()) && p.report.costs[0] < 0.27, "{:?}", p.report);
    // An infeasible level: a residual no control can change (a zero Jacobian). Its level
    // takes no step, and the levels below it still solve.
    struct Dead;
    impl Residual for Dead {
        fn dim(&self) -> usize {
            1
        }
        fn eval(&mut self, _x: &[f64], r: &mut [f64], jac: &mut DMatrix<f64>) -> Result<(), OcError> {
            r[0] = 1.0;
            jac.fill(0.0);
            Ok(())
        }
    }
    for use_poc in [false, true] {
        let mut t = vec![
            Task::reach("dead", Box::new(Dead)),
            Task::reach("x", Box::new(Position { rows: vec![0], target: vec![1.0] })),
            Task::effort("effort", 1.0),
        ];
        let r = if use_poc {
            poc(&mut d(), &x0, &u0, &mut t, &PocOptions::default()).unwrap().report
        } else {
            hddp(&mut d(), &x0, &u0, &mut t, &opts).unwrap().report
        };
        assert_eq!(r.costs[0], 1.0, "{r:?}");
        assert!(r.costs[1] < 1e-6 && r.costs.iter().all(|c| c.is_finite()), "{r:?}");
    }
}

#[test]
#[ignore = "needs icub-models"]
fn the_upper_body_targets_are_each_reachable_and_jointly_not() {
    test_support::refs::require_icub_model();
    let model = wbi::icub::load_model(None, Some(&UPPER_BODY.join(",")), true).unwrap();
    let prob = UpperBodyProblem::new(model).unwrap();
    // Each target is the frame's position in a configuration of its own (so each task alone
    // is feasible); the two hands' targets are farther apart than the hands are with both
    // arms stretched out sideways and the torso upright.
    let d = (0..3).map(|a| (prob.targets[0][a] - prob.targets[1][a]).powi(2)).sum::<f64>().sqrt();
    let upright = [0.0, 0.0, 0.0, 0.0, 1.57, 0.0, 0.27, 0.0, 1.57, 0.0, 0.27];
    let mut l = controllers::optimal::FrameReach::new(&prob.model, "l_hand", [0.0; 3]).unwrap();
    let mut r = controllers::optimal::FrameReach::new(&prob.model, "r_hand", [0.0; 3]).unwrap();
    let (pl, pr) = (l.position(&upright).unwrap(), r.position(&upright).unwrap());
    let span = (0..3).map(|a| (pl[a] - pr[a]).powi(2)).sum::<f64>().sqrt();
    eprintln!("targets {d:.3} m apart; the hands' span with both arms out sideways {span:.3} m");
    assert!(d > span, "{d} {span}");
}
