//! §8.1's custom set-up: the iCub with its left foot bolted to the ground
//! ([`sim_device::bolted::BoltedFoot`], the constrained dynamics integrated exactly in
//! minimum coordinates), the balancer on top through the WBI at its own rate, and the zero
//! dynamics of the closed loop linearized at the equilibrium (8.2).
//!
//! Three gain sets, equal in everything else (the CoM and angular-momentum gains K_i, K_p,
//! K_ω, the contact wrench of the one foot, (6.17)'s pseudo-inverse unless said):
//! - **plain**: (8.1) with K_i^h = 0 and a diagonal K_p: the diagonal of the lemma's
//!   K̄_p N_τ M̄_j at the initial posture (K_d likewise), so that the two postural tasks are
//!   equally stiff joint by joint and differ in their structure;
//! - **lemma, N_τ**: Lemma 8.1 as printed, K_i^h > 0 and K_p = K̄_p N_τ M̄_j with the
//!   least-norm (orthogonal) projector N_τ, the one its proof (App. A.5) needs;
//! - **lemma, N_Λ** (ours): the same with the inertia-weighted pseudo-inverse and its
//!   oblique projector N_Λ (our default on the contact simulator), which the proof does not
//!   cover. This one differs from the previous in the pseudo-inverse too: a projector onto
//!   the constraint's null space is `1 − Λ†Λ` for some right inverse Λ†, so choosing N_Λ is
//!   choosing Λ†.

use anyhow::{bail, Context, Result};
use controllers::balancing::{AngularIntegral, BalancingConfig, MomentumBalancing, Postural, Projector};
use controllers::{Controller, Timing};
use nalgebra::{DMatrix, DVector};
use sim_device::bolted::{BoltedFoot, BoltedFootConfig};
use wbi::{Model, RobotModel, Time, WholeBodyModel, WholeBodyRobot};

use crate::report::metrics::slope;
use crate::report::Report;

/// A growth rate of `‖q_j − q_j^d‖` over the last half above this (rad/s) is "keeps growing";
/// below it in magnitude, bounded. At 1 kHz over 20 s the lemma with N_τ grows at 1.3e-2 and
/// the other two sets stay within 5.3e-3 (plain, shrinking) and 2e-4.
pub const GROWTH: f64 = 5e-3;

/// The momentum error "goes to zero" when its RMS over the last 2 s halves with the control
/// period (measured ratio 0.49-0.50 for all three sets): what is left is the discretization's,
/// zero in the continuous limit the thesis integrates. A model error leaves an error that
/// does not (a 3 kg payload on the chest: 1.00).
pub const MOMENTUM_PERIOD_RATIO: f64 = 0.6;

/// The equilibrium is asymptotically stable when every eigenvalue's real part is below
/// −this (1/s): slower modes than a 1000 s time constant, and the zero eigenvalues the
/// finite differences resolve to 2e-8, count as not.
pub const STABILITY_MARGIN: f64 = 1e-3;

/// The three gain sets.
pub const GAIN_SETS: [&str; 3] = ["plain", "lemma_least_norm", "lemma_inertia"];

/// What the bolted-foot runs need: the controllers' model and the URDF's text.
pub struct Setup {
    /// The floating-base model (the thesis's 23 joints).
    pub model: Model,
    /// The URDF, for the plant rooted at the foot.
    pub urdf: String,
    /// The plant's settings (its tick is the controller's time base).
    pub plant: BoltedFootConfig,
    /// Robot ticks per control step (1 ms ticks: 10 is 100 Hz).
    pub control_ticks: u32,
}

impl Setup {
    /// The official iCub (icub-models), the controller at 1 kHz (the thesis's is continuous:
    /// at 100 Hz the plain gains' diagonal damping goes unstable in discrete time within a
    /// second) over 1 ms ticks of four RK4 steps.
    pub fn icub() -> Result<Setup> {
        let path = wbi::icub::find_model(None, "iCubGazeboV2_5")?;
        let model = wbi::icub::load_model(Some(&path.display().to_string()), None, false)?;
        let urdf = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
        Ok(Setup { model, urdf, plant: BoltedFootConfig::default(), control_ticks: 1 })
    }

    fn robot(&self) -> Result<BoltedFoot> {
        Ok(BoltedFoot::at_home(self.model.clone(), &self.urdf, self.plant.clone())?)
    }
}

/// The controller's configuration for a gain set on the bolted left foot: the closed-form
/// wrench of (8.1) (one contact: no inequalities, no choice).
pub fn gains(setup: &Setup, set: &str) -> Result<BalancingConfig> {
    let lemma = BalancingConfig {
        feet: vec!["l_sole".into()],
        inequalities: false,
        postural: Postural::Projected,
        projector: Projector::MinimumNorm,
        ..Default::default()
    };
    Ok(match set {
        "lemma_least_norm" => lemma,
        "lemma_inertia" => BalancingConfig { projector: Projector::Inertia, ..lemma },
        "plain" => {
            let robot = setup.robot()?;
            let diag = lemma_diagonal(&setup.model, robot.floating_state(), "l_sole")?;
            let kp_joints = setup
                .model
                .joints
                .iter()
                .zip(diag.iter())
                .map(|(j, &d)| (j.name.clone(), lemma.kbar_p * d.max(0.0)))
                .collect();
            BalancingConfig {
                k_angular_integral: 0.0,
                postural: Postural::Diagonal,
                kp_joints,
                kd_over_kp: lemma.kbar_d / lemma.kbar_p,
                ..lemma
            }
        }
        other => bail!("no gain set {other}; the sets: {}", GAIN_SETS.join(", ")),
    })
}

/// The diagonal of `N_τ M̄_j` at a state: `M̄_j = M_jj − M_jb M_b⁻¹ M_bj` (Lemma 7.1) and
/// `N_τ = 1 − Λᵀ (Λ Λᵀ)⁻¹ Λ`, `Λ = J M⁻¹ B` of the foot.
pub fn lemma_diagonal(model: &Model, st: &wbi::State, foot: &str) -> Result<DVector<f64>> {
    let mut rm = RobotModel::new(model.clone());
    rm.set_state(st)?;
    let (nv, n) = (model.nv(), model.n_joints());
    let (mut m, mut j) = (DMatrix::zeros(nv, nv), DMatrix::zeros(6, nv));
    rm.mass_matrix(&mut m)?;
    rm.frame_jacobian(rm.frame_index(foot)?, &mut j)?;
    let mb = m.view((0, 0), (6, 6)).into_owned();
    let mbj = m.view((0, 6), (6, n)).into_owned();
    let mbar = m.view((6, 6), (n, n)) - mbj.transpose() * mb.clone().lu().solve(&mbj).context("M_b singular")?;
    let lam = (m.lu().solve(&j.transpose()).context("M singular")?).rows(6, n).transpose();
    let s = &lam * lam.transpose();
    let proj = DMatrix::identity(n, n) - lam.transpose() * s.lu().solve(&lam).context("Λ Λᵀ singular")?;
    Ok((proj * mbar).diagonal())
}

/// One bolted-foot run's series and figures.
#[derive(Clone, Debug, serde::Serialize)]
pub struct BoltedRun {
    /// The gain set.
    pub set: String,
    /// Control-step times (s).
    pub t: Vec<f64>,
    /// `‖H − H_d‖` at each step, `H_d = (m ẋ_r, 0)`.
    pub momentum_error: Vec<f64>,
    /// `‖q_j − q_j^d‖` at each step (rad).
    pub posture_error: Vec<f64>,
    /// The largest momentum error.
    pub momentum_error_peak: f64,
    /// The momentum error's RMS over the last 2 s.
    pub momentum_error_final: f64,
    /// The posture error's regression slope over the last half (rad/s).
    pub posture_growth_last_half: f64,
    /// Its regression slope over the first half (rad/s).
    pub posture_growth_first_half: f64,
    /// The largest posture error (rad).
    pub posture_worst: f64,
    /// Whether it ran to the end (the integration may diverge).
    pub completed: bool,
}

/// The balancer stepping, recording the errors after each step.
struct Recorded {
    inner: MomentumBalancing,
    rows: Vec<(f64, f64, f64)>,
}

impl Controller for Recorded {
    fn configure(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), controllers::ControlError> {
        self.inner.configure(robot)
    }
    fn start(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), controllers::ControlError> {
        self.inner.start(robot)
    }
    fn step(&mut self, t: Time, robot: &mut dyn WholeBodyRobot) -> Result<(), controllers::ControlError> {
        self.inner.step(t, robot)?;
        let s = self.inner.status();
        let mut e = s.momentum;
        for r in 0..3 {
            e[r] -= robot.model().total_mass() * s.com_ref_velocity[r];
        }
        self.rows.push((t.0, e.norm(), s.posture_error));
        Ok(())
    }
    fn stop(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), controllers::ControlError> {
        self.inner.stop(robot)
    }
}

/// Runs `cfg` on the bolted robot for `duration` s with §8.1.2's CoM sinusoid (y, 0.05 m,
/// 0.3 Hz: the foot is bolted, so no CoP limits it).
pub fn run(setup: &Setup, set: &str, cfg: BalancingConfig, duration: f64) -> Result<BoltedRun> {
    let cfg = BalancingConfig { com_amplitude: [0.0, 0.05, 0.0], com_frequency: 0.3, ..cfg };
    let mut robot = setup.robot()?;
    let mut ctrl = Recorded { inner: MomentumBalancing::new(cfg), rows: Vec::new() };
    let timing = Timing::LockstepEvery { ticks: setup.control_ticks, delay: 0 };
    let completed = match controllers::run(&mut ctrl, &mut robot, timing, duration) {
        Ok(_) => true,
        Err(e) => {
            eprintln!("wbc: bolted {set} stopped at {:.2} s: {e}", robot.time());
            false
        }
    };
    let (t, me, pe): (Vec<f64>, Vec<f64>, Vec<f64>) =
        ctrl.rows.iter().fold((vec![], vec![], vec![]), |(mut a, mut b, mut c), &(t, m, p)| {
            a.push(t);
            b.push(m);
            c.push(p);
            (a, b, c)
        });
    let within = |lo: f64, hi: f64| -> (Vec<f64>, Vec<f64>) {
        t.iter().zip(&pe).filter(|(x, _)| **x >= lo && **x <= hi).map(|(x, y)| (*x, *y)).unzip()
    };
    let (t1, p1) = within(0.0, duration / 2.0);
    let (t2, p2) = within(duration / 2.0, duration);
    let tail: Vec<f64> = t.iter().zip(&me).filter(|(x, _)| **x >= duration - 2.0).map(|(_, y)| *y).collect();
    let rms = (tail.iter().map(|v| v * v).sum::<f64>() / tail.len().max(1) as f64).sqrt();
    Ok(BoltedRun {
        set: set.into(),
        momentum_error_peak: me.iter().copied().fold(0.0, f64::max),
        momentum_error_final: if completed { rms } else { f64::NAN },
        posture_growth_last_half: if completed { slope(&t2, &p2) } else { f64::NAN },
        posture_growth_first_half: slope(&t1, &p1),
        posture_worst: pe.iter().copied().fold(0.0, f64::max),
        completed,
        t,
        momentum_error: me,
        posture_error: pe,
    })
}

/// Whether the posture error keeps growing (its last-half rate above [`GROWTH`]).
pub fn keeps_growing(run: &BoltedRun) -> bool {
    run.completed && run.posture_growth_last_half > GROWTH
}

/// Whether the posture error stays bounded (completed, last-half rate within ±[`GROWTH`]).
pub fn stays_bounded(run: &BoltedRun) -> bool {
    run.completed && run.posture_growth_last_half.abs() <= GROWTH
}

/// Whether the momentum error goes to zero: the same run at a control period `fine` and at
/// twice it, the final error falling by [`MOMENTUM_PERIOD_RATIO`] at least.
pub fn momentum_vanishes(fine: &BoltedRun, coarse: &BoltedRun) -> bool {
    fine.completed
        && coarse.completed
        && fine.momentum_error_final <= MOMENTUM_PERIOD_RATIO * coarse.momentum_error_final
}

/// Whether the linearization is asymptotically stable (every real part below
/// −[`STABILITY_MARGIN`], with the finite differences' accuracy well inside it).
pub fn asymptotically_stable(lin: &Linearization) -> bool {
    lin.max_real < -STABILITY_MARGIN && lin.accuracy < 0.1 * STABILITY_MARGIN
}

/// The closed loop linearized at the equilibrium (8.2).
#[derive(Clone, Debug, serde::Serialize)]
pub struct Linearization {
    /// The gain set.
    pub set: String,
    /// The eigenvalues of largest real part (re, im), largest first.
    pub leading: Vec<(f64, f64)>,
    /// The largest real part.
    pub max_real: f64,
    /// How much it moves between finite-difference steps of 1e-6 and 1e-5: its accuracy.
    pub accuracy: f64,
    /// `‖q̈‖` at the equilibrium (it must be one).
    pub residual: f64,
}

/// Linearizes (8.3), `q̈ = f(q, q̇)`, of the bolted robot under `cfg` at its initial posture,
/// with (8.5) for the momentum integral and no CoM motion (H^r = 0), by central differences;
/// returns the eigenvalues of `[0 I; ∂f/∂q ∂f/∂q̇]`.
pub fn linearize(setup: &Setup, set: &str, cfg: BalancingConfig) -> Result<Linearization> {
    let cfg = BalancingConfig {
        angular_integral: AngularIntegral::Approximated,
        com_amplitude: [0.0; 3],
        com_frequency: 0.0,
        ..cfg
    };
    let mut robot = setup.robot()?;
    let mut ctrl = MomentumBalancing::new(cfg);
    robot.update()?;
    ctrl.configure(&mut robot)?;
    ctrl.start(&mut robot)?;
    let n = setup.model.n_joints();
    let q0 = robot.floating_state().joint_pos.clone();
    let mut f = |q: &DVector<f64>, qd: &DVector<f64>| -> Result<DVector<f64>> {
        robot.set_joint_state(q, qd)?;
        ctrl.step(Time(0.0), &mut robot)?;
        Ok(robot.joint_accelerations_now()?.clone())
    };
    let zero = DVector::zeros(n);
    let at_rest = f(&q0, &zero)?;
    if f(&q0, &zero)? != at_rest {
        bail!("the controller is not a function of the state alone (two calls differ)");
    }
    let mut jacobian = |h: f64| -> Result<DMatrix<f64>> {
        let mut a = DMatrix::zeros(2 * n, 2 * n);
        for k in 0..n {
            a[(k, n + k)] = 1.0;
        }
        for c in 0..2 * n {
            let (mut qp, mut qm, mut vp, mut vm) = (q0.clone(), q0.clone(), zero.clone(), zero.clone());
            if c < n {
                qp[c] += h;
                qm[c] -= h;
            } else {
                vp[c - n] += h;
                vm[c - n] -= h;
            }
            let d = (f(&qp, &vp)? - f(&qm, &vm)?) / (2.0 * h);
            a.view_mut((n, c), (n, 1)).copy_from(&d);
        }
        Ok(a)
    };
    let leading = |a: DMatrix<f64>| {
        let mut e: Vec<(f64, f64)> = a.complex_eigenvalues().iter().map(|z| (z.re, z.im)).collect();
        e.sort_by(|x, y| y.0.total_cmp(&x.0));
        e
    };
    let fine = leading(jacobian(1e-6)?);
    let coarse = leading(jacobian(1e-5)?);
    Ok(Linearization {
        set: set.into(),
        max_real: fine[0].0,
        accuracy: (fine[0].0 - coarse[0].0).abs(),
        leading: fine.into_iter().take(6).collect(),
        residual: at_rest.amax(),
    })
}

/// §8.1.1.1's custom set-up, the left foot bolted: the three gain sets of
/// this module run `duration` s of the CoM sinusoid at the controller's period and at
/// twice it, and their closed loops are linearized at the equilibrium (8.2).
pub fn report(r: &mut Report, duration: f64) -> Result<()> {
    let setup = Setup::icub()?;
    let coarse_setup = Setup { control_ticks: 2 * setup.control_ticks, ..Setup::icub()? };
    let period = |s: &Setup| s.control_ticks as f64 * s.plant.tick * 1e3;
    for set in GAIN_SETS {
        let cfg = gains(&setup, set)?;
        let fine = run(&setup, set, cfg.clone(), duration)?;
        let coarse = run(&coarse_setup, set, cfg.clone(), duration)?;
        let lin = linearize(&setup, set, cfg)?;
        let key = |k: &str| format!("{set}_{k}");
        r.num(&key("momentum_error_final"), fine.momentum_error_final);
        r.num(&key("momentum_error_final_coarse"), coarse.momentum_error_final);
        r.num(&key("posture_growth_last_half"), fine.posture_growth_last_half);
        r.num(&key("posture_worst"), fine.posture_worst);
        r.num(&key("max_real_eigenvalue"), lin.max_real);
        let who = match set {
            "plain" => "plain gains (8.1), K_i^h = 0, diagonal K_p = diag(K̄_p N_τ M̄_j)",
            "lemma_least_norm" => "Lemma 8.1 with the least-norm N_τ",
            _ => "(ours, not the thesis's) Lemma 8.1's gains with the inertia-weighted N_Λ",
        };
        let figure = if set == "plain" { "Fig. 8.1" } else { "§8.3" };
        r.claim(
            format!("bolted foot, {who}: the momentum error goes to zero ({figure})"),
            format!(
                "RMS over the last 2 s {:.2e} at {:.0} ms, {:.2e} at {:.0} ms (ratio {:.2}; zero in the continuous limit when ≤ {})",
                fine.momentum_error_final,
                period(&setup),
                coarse.momentum_error_final,
                period(&coarse_setup),
                fine.momentum_error_final / coarse.momentum_error_final,
                MOMENTUM_PERIOD_RATIO
            ),
            momentum_vanishes(&fine, &coarse),
        );
        let growth = format!(
            "‖q_j − q_j^d‖ grows at {:.2e} rad/s over the last half ({:.2e} over the first), worst {:.3} rad, over {duration:.0} s",
            fine.posture_growth_last_half, fine.posture_growth_first_half, fine.posture_worst
        );
        if set == "plain" {
            r.claim(
                format!("bolted foot, {who}: ‖q_j − q_j^d‖ keeps growing (Fig. 8.2)"),
                format!("{growth} (growing: above {:.0e})", GROWTH),
                keeps_growing(&fine),
            );
        } else {
            r.claim(
                format!("bolted foot, {who}: ‖q_j − q_j^d‖ stays bounded (Fig. 8.4)"),
                format!("{growth} (bounded: within ±{:.0e})", GROWTH),
                stays_bounded(&fine),
            );
        }
        let eig = format!(
            "largest real part {:.2e} ± {:.0e} (1/s); leading {}; ‖q̈‖ at the equilibrium {:.0e}",
            lin.max_real,
            lin.accuracy,
            lin.leading.iter().take(4).map(|(re, im)| format!("{re:.3}{im:+.3}i")).collect::<Vec<_>>().join(", "),
            lin.residual
        );
        if set == "plain" {
            r.claim(
                format!("bolted foot, {who}: the equilibrium (8.2) is not asymptotically stable (§8.1)"),
                format!("{eig} (stable: all below −{:.0e})", STABILITY_MARGIN),
                !asymptotically_stable(&lin),
            );
        } else {
            r.claim(
                format!("bolted foot, {who}: the equilibrium (8.2) is asymptotically stable (Lemma 8.1, App. A.5)"),
                format!("{eig} (stable: all below −{:.0e})", STABILITY_MARGIN),
                asymptotically_stable(&lin),
            );
        }
    }
    Ok(())
}
