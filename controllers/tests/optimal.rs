//! Prioritized optimal control (thesis ch. 5): the robot dynamics' derivatives against
//! finite differences of the whole step, both solvers against the closed-form solution of a
//! linear hierarchy, and bad input.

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

/// A planar point mass: x = (p, v) ∈ R⁴, u = acceleration ∈ R², explicit Euler; its
/// derivatives by the default finite differences.
struct PointMass {
    dt: f64,
}

impl Dynamics for PointMass {
    fn nx(&self) -> usize {
        4
    }
    fn nu(&self) -> usize {
        2
    }
    fn step(&mut self, x: &[f64], u: &[f64], next: &mut [f64]) -> Result<(), OcError> {
        for a in 0..2 {
            next[a] = x[a] + self.dt * x[2 + a];
            next[2 + a] = x[2 + a] + self.dt * u[a];
        }
        Ok(())
    }
}

/// `S p_N − t`, S a selection of the position's coordinates.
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

/// The lexicographic optimum in closed form: p(N) = (1, 2), task 2's cost (1 − (−1))² = 4,
/// and the least control energy that reaches p(N) from rest, `½ bᵀ (G Gᵀ)⁻¹ b`, G the map
/// from the controls to p(N).
fn closed_form(n: usize, dt: f64) -> f64 {
    // p_N = Σ_i dt² (N − 1 − i) u_i under explicit Euler from rest.
    let mut g = DMatrix::zeros(2, 2 * n);
    for i in 0..n {
        for a in 0..2 {
            g[(a, 2 * i + a)] = dt * dt * (n - 1 - i) as f64;
        }
    }
    let b = DVector::from_vec(vec![1.0, 2.0]);
    let gram = &g * g.transpose();
    0.5 * b.dot(&(gram.try_inverse().unwrap() * &b))
}

#[test]
fn both_solvers_reach_the_closed_form_lexicographic_optimum_of_a_linear_hierarchy() {
    let (n, dt) = (20, 0.1);
    let want_effort = closed_form(n, dt);
    let x0 = DVector::zeros(4);
    let u0 = vec![DVector::zeros(2); n];
    let stop = StopCriteria { abs_tol: 1e-12, rel_tol: 1e-9, max_iterations: 200 };
    let mut tasks = linear_hierarchy();
    let h =
        hddp(&mut PointMass { dt }, &x0, &u0, &mut tasks, &HddpOptions { stop: stop.clone(), ..Default::default() })
            .unwrap();
    let mut tasks = linear_hierarchy();
    let p = poc(&mut PointMass { dt }, &x0, &u0, &mut tasks, &PocOptions { stop, ..Default::default() }).unwrap();
    for (name, r) in [("HDDP", &h.report), ("POC", &p.report)] {
        eprintln!("{name}: costs {:?} (closed form [0, 4, {want_effort:.6}]), {} iterations", r.costs, r.iterations);
        // Task 1 met, task 2 at its constrained optimum; the effort at its closed form.
        assert!(r.costs[0] < 1e-12, "{name} {:?}", r.costs);
        assert!((r.costs[1] - 4.0).abs() < 1e-6, "{name} {:?}", r.costs);
        assert!(r.costs.iter().all(|c| c.is_finite()));
    }
    // POC's cascade works on the whole trajectory: its effort is the lexicographic optimum
    // (measured: to 1e-12 relative).
    let rel = |c: f64| (c - want_effort).abs() / want_effort;
    assert!(rel(p.report.costs[2]) < 1e-9, "{}", rel(p.report.costs[2]));
    // HDDP's null spaces are per time step: a reaching task's value function vanishes once a
    // step can meet it, so the first task takes u_x at step N − 2 (the last that moves
    // p(N) under explicit Euler), the second u_y there, and nothing is left at that step for
    // the effort to share out. The result is the one-impulse solution, u_{N−2} = (1, 2)/dt²,
    // effort ½ · 5 / dt⁴ = 25000 (measured 24952: the other steps' small share), where (5.3)'s
    // optimum is 10.12.
    let deadbeat = 0.5 * 5.0 / dt.powi(4);
    assert!((h.report.costs[2] - deadbeat).abs() < 0.01 * deadbeat, "{}", h.report.costs[2]);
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
    let d = || PointMass { dt: 0.1 };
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
    // finish with finite costs and task 1 improved, but neither meets it. HDDP's one-impulse
    // step (|u| = 100, above) diverges at every scale it tries, so it stalls (measured
    // 1 → 0.41); POC's penalties rise until its steps stay under the limit, and its relative
    // criterion stops it (measured 1 → 0.134 in 21 iterations).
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
