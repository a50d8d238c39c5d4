//! `wbc adaptive`: the simulations of thesis §4.3 with the laws of ch. 4 as written.
//!
//! The plants are rigid-body models built from URDF by `wbi` and integrated by RK4 with the
//! articulated-body algorithm, with the URDF's viscous damping: the 2R arm of Table 4.1
//! (a URDF generated from the table) and the iCub's left leg (hip pitch passive, knee active,
//! the rest of the robot fixed) from the official model. Neither shares code with the
//! analytic regressor the controllers use, so a wrong regressor shows as a fit residual.
//!
//! The runs:
//! - `fig4.2`: (4.10)-(4.17) on Table 4.1's arm, saturated at 73 N m, and its variants
//!   (unsaturated, a hanging start, the laws integrated at 1 kHz);
//! - `fig4.3-pid`: the same without feedforward; `fig4.3-law4.7-printed` and
//!   `fig4.3-law4.7-cutoff`: the law (4.7) with `q̈_n` from `s/(T s + 1)`, T = 2π f (as
//!   printed) and T = 1/(2π f) (a 10 Hz cut-off);
//! - `sec4.3.2`: the iCub-leg experiment in simulation, reference (4.21).

mod plant;

use std::io::Write;
use std::path::Path;

use anyhow::{bail, Context, Result};
use controllers::adaptive::{
    AccelerationFeedback, AdaptiveGains, CollocatedAdaptive, DerivativeFilter, Regressor, TwoLink,
};
use nalgebra::{DMatrix, DVector};

pub use plant::{arm_urdf, ArmParams, Pair, Plant, TABLE_4_1};

use crate::report::{CheckedAgainst, Claim};

const PI: f64 = std::f64::consts::PI;

/// Which law a run applies.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Law {
    /// (4.10)-(4.11), desingularized by (4.17)-(4.19) when the gains give ε.
    Collocated,
    /// The same without feedforward (Fig. 4.3's PID).
    Pid,
    /// The law (4.7) with `q̈_n` from the derivative filter of this time constant (s).
    AccelerationFeedback(f64),
}

/// The collocated reference.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Reference {
    /// §4.3.1: `r = π/2 (1 + sin πt)`.
    ArmSinusoid,
    /// (4.21): `r = π/4 sin(2π f_r(t) t) − π/3`, `f_r` piecewise (0, 0.1, 0.2, 0.3 Hz).
    LegFrequencySteps,
}

impl Reference {
    /// r, ṙ, r̈ at `t` (the joint convention of the plant's knee).
    pub fn at(&self, t: f64) -> (f64, f64, f64) {
        match self {
            Reference::ArmSinusoid => {
                (PI / 2.0 * (1.0 + (PI * t).sin()), PI * PI / 2.0 * (PI * t).cos(), -PI.powi(3) / 2.0 * (PI * t).sin())
            }
            Reference::LegFrequencySteps => {
                let f = Reference::frequency(t);
                let w = 2.0 * PI * f;
                (PI / 4.0 * (w * t).sin() - PI / 3.0, PI / 4.0 * w * (w * t).cos(), -PI / 4.0 * w * w * (w * t).sin())
            }
        }
    }

    /// (4.21)'s f_r(t) (Hz).
    pub fn frequency(t: f64) -> f64 {
        if t < 20.0 {
            0.0
        } else if t < 40.0 {
            0.1
        } else if t < 58.0 {
            0.2
        } else {
            0.3
        }
    }
}

/// One simulation's set-up.
#[derive(Clone, Debug)]
pub struct RunSpec {
    /// Its name (the files').
    pub name: String,
    /// The law.
    pub law: Law,
    /// The gains (K_n and ε used by the collocated laws only).
    pub gains: AdaptiveGains,
    /// π̂(0).
    pub pi0: [f64; 8],
    /// The torque saturation (N m), if any.
    pub saturation: Option<f64>,
    /// The reference.
    pub reference: Reference,
    /// Simulated seconds.
    pub duration: f64,
    /// The control period (s): the laws' Euler step.
    pub control_dt: f64,
    /// Plant RK4 steps per control period.
    pub substeps: usize,
    /// q(0) in the plant's joint convention.
    pub q0: [f64; 2],
}

/// A logged sample (every 10 ms).
#[derive(Clone, Debug, serde::Serialize)]
pub struct Sample {
    /// Time (s).
    pub t: f64,
    /// e = q_c − r (rad, the plant's joint convention).
    pub e: f64,
    /// r (rad).
    pub r: f64,
    /// q (rad, joint convention).
    pub q: [f64; 2],
    /// q̇ (rad/s).
    pub qd: [f64; 2],
    /// π̂.
    pub pi_hat: Vec<f64>,
    /// det(M̂_n) at π̂ (computed for every law).
    pub det_mn: f64,
    /// The collocated sliding variable s_c.
    pub s_c: f64,
    /// The knee's torque τ̄ after saturation (N m, joint convention).
    pub tau: f64,
    /// The desingularizing multiplier η (0 when inactive).
    pub eta: f64,
}

/// What a run gave.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RunResult {
    /// The run's name.
    pub name: String,
    /// Samples every 10 ms.
    pub samples: Vec<Sample>,
    /// Where the run stopped early, and why (a non-finite law, a singular M̂_n, |e| > 100 rad).
    pub stopped: Option<(f64, String)>,
    /// The largest |e| (rad), over every control step.
    pub e_max: f64,
    /// det(M̂_n)'s minimum after it first reached ε (every control step), if ε is set and
    /// it was reached.
    pub det_min_after_eps: Option<f64>,
    /// det(M̂_n)'s minimum over the run.
    pub det_min: f64,
    /// The fraction of control steps with the torque saturated.
    pub saturated_fraction: f64,
    /// The largest |τ̄| before saturation (N m).
    pub tau_max: f64,
}

/// det(M̂_n) = M̂₁₁ at π̂ from the regressor ((A.5)).
fn det_mn(sys: &TwoLink, q: &Pair, pi: &DVector<f64>, y: &mut DMatrix<f64>, y0: &mut DMatrix<f64>) -> f64 {
    sys.regressor(q, &[0.0; 2], &[0.0; 2], &[0.0; 2], y0);
    sys.regressor(q, &[0.0; 2], &[0.0; 2], &[1.0, 0.0], y);
    (0..8).map(|c| (y[(0, c)] - y0[(0, c)]) * pi[c]).sum()
}

enum Controller<'a> {
    Collocated(Box<CollocatedAdaptive<&'a TwoLink>>),
    Accel(Box<(AccelerationFeedback<&'a TwoLink>, DerivativeFilter)>),
}

/// Runs `spec` on `plant`.
pub fn simulate(plant: &mut Plant, spec: &RunSpec) -> Result<RunResult> {
    let sys = plant.regressor.clone();
    let (s0, s1) = (plant.sigma[0], plant.sigma[1]);
    let mut ctl = match spec.law {
        Law::Collocated | Law::Pid => {
            let c = CollocatedAdaptive::new(&sys, 1, spec.gains.clone(), &spec.pi0, &[0.0, 0.0])?;
            Controller::Collocated(Box::new(if spec.law == Law::Pid { c.without_feedforward() } else { c }))
        }
        Law::AccelerationFeedback(tc) => Controller::Accel(Box::new((
            AccelerationFeedback::new(&sys, 1, spec.gains.clone(), &spec.pi0, &[0.0])?,
            DerivativeFilter::new(1, tc)?,
        ))),
    };
    let (mut q, mut v) = (spec.q0, [0.0; 2]);
    let steps = (spec.duration / spec.control_dt).round() as usize;
    let log_every = ((0.01 / spec.control_dt).round() as usize).max(1);
    let (mut y, mut y0) = (DMatrix::zeros(2, 8), DMatrix::zeros(2, 8));
    let mut out = RunResult {
        name: spec.name.clone(),
        samples: Vec::with_capacity(steps / log_every + 1),
        stopped: None,
        e_max: 0.0,
        det_min_after_eps: None,
        det_min: f64::INFINITY,
        saturated_fraction: 0.0,
        tau_max: 0.0,
    };
    let eps = spec.gains.epsilon;
    let mut above = false;
    let mut saturated = 0usize;
    for k in 0..steps {
        let t = k as f64 * spec.control_dt;
        let (r, rd, rdd) = spec.reference.at(t);
        // The controller's coordinates.
        let qr = plant.to_reg(&q);
        let vr = [s0 * v[0], s1 * v[1]];
        let (rr, rdr, rddr) = (s1 * r + plant.phi[1], s1 * rd, s1 * rdd);
        let e = q[1] - r;
        // det(M̂_n) at this step's q and π̂ (before the step updates π̂).
        let det = {
            let pi_hat = match &ctl {
                Controller::Collocated(c) => c.parameters(),
                Controller::Accel(b) => b.0.parameters(),
            };
            det_mn(&sys, &qr, pi_hat, &mut y, &mut y0)
        };
        let stepped = match &mut ctl {
            Controller::Collocated(c) => {
                let tau = c.step(&qr, &vr, &[rr], &[rdr], &[rddr], spec.control_dt).map(|t| t[0]);
                tau.map(|t| (t, c.status().eta))
            }
            Controller::Accel(b) => {
                let (c, filter) = &mut **b;
                let qdd_n = filter.update(&vr[..1], spec.control_dt)[0];
                c.step(&qr, &vr, &[qdd_n], &[rr], &[rdr], &[rddr], spec.control_dt).map(|t| (t[0], 0.0))
            }
        };
        let (tau_reg, eta) = match stepped {
            Ok(x) => x,
            Err(err) => {
                out.stopped = Some((t, err.to_string()));
                break;
            }
        };
        let pi_hat = match &ctl {
            Controller::Collocated(c) => c.parameters().clone(),
            Controller::Accel(b) => b.0.parameters().clone(),
        };
        out.det_min = out.det_min.min(det);
        if let Some(eps) = eps {
            above |= det >= eps;
            if above {
                out.det_min_after_eps = Some(out.det_min_after_eps.map_or(det, |d: f64| d.min(det)));
            }
        }
        out.tau_max = out.tau_max.max(tau_reg.abs());
        let tau_j = match spec.saturation {
            Some(s) if tau_reg.abs() > s => {
                saturated += 1;
                s1 * tau_reg.signum() * s
            }
            _ => s1 * tau_reg,
        };
        out.e_max = out.e_max.max(e.abs());
        if k % log_every == 0 {
            let s_c = match &ctl {
                Controller::Collocated(c) => c.status().sliding[1],
                Controller::Accel(b) => b.0.sliding()[0],
            };
            out.samples.push(Sample {
                t,
                e,
                r,
                q,
                qd: v,
                pi_hat: pi_hat.iter().copied().collect(),
                det_mn: det,
                s_c: s1 * s_c,
                tau: tau_j,
                eta,
            });
        }
        if e.abs() > 100.0 {
            out.stopped = Some((t, format!("|e| = {:.0} rad: diverged", e.abs())));
            break;
        }
        let h = spec.control_dt / spec.substeps as f64;
        for _ in 0..spec.substeps {
            plant.rk4(&mut q, &mut v, &[0.0, tau_j], h)?;
        }
        if !(q.iter().chain(v.iter()).all(|x| x.is_finite())) {
            out.stopped = Some((t, "the plant's state is not finite".into()));
            break;
        }
    }
    out.saturated_fraction = saturated as f64 / steps as f64;
    Ok(out)
}

/// §4.3.1's gains: Λ₁ = Λ₂ = K = 1₂ as printed, read as identities of the sizes the laws
/// need (1 × 1 here: one collocated joint); K_n (not printed there) 1 as in §4.3.2; Γ = 1₈.
pub fn arm_gains(epsilon: Option<f64>) -> AdaptiveGains {
    AdaptiveGains {
        lambda1: vec![1.0],
        lambda2: vec![1.0],
        k: vec![1.0],
        k_n: vec![1.0],
        gamma: DMatrix::identity(8, 8),
        epsilon,
    }
}

/// §4.3.2's gains as printed.
pub fn leg_gains() -> AdaptiveGains {
    AdaptiveGains {
        lambda1: vec![6.0],
        lambda2: vec![15.0],
        k: vec![1.0],
        k_n: vec![1.0],
        gamma: DMatrix::identity(8, 8) * 0.2,
        epsilon: Some(0.5),
    }
}

/// §4.3.1's π̂(0).
pub const ARM_INITIAL_ESTIMATE: [f64; 8] = [1.8, -1.0, 0.8, 2.6, -2.0, 1.7, 0.9, 1.1];
/// §4.3.2's π̂(0).
pub const LEG_INITIAL_ESTIMATE: [f64; 8] = [1.5, -0.1, 0.01, 2.0, -0.24, 0.08, 0.05, 0.05];
/// The cut-off of Fig. 4.3's filter (Hz).
pub const FILTER_HZ: f64 = 10.0;

/// The names `wbc adaptive` runs, in order.
pub const RUNS: [&str; 11] = [
    "fig4.2",
    "fig4.2-unsaturated",
    "fig4.2-hanging",
    "fig4.2-1khz",
    "fig4.3-pid",
    "fig4.3-pid-unsaturated",
    "fig4.3-law4.7-printed",
    "fig4.3-law4.7-printed-unsaturated",
    "fig4.3-law4.7-cutoff",
    "fig4.3-law4.7-cutoff-unsaturated",
    "sec4.3.2",
];

/// The spec of a §4.3.1 run (`name` of [`RUNS`] but sec4.3.2).
pub fn arm_run(name: &str, duration: f64) -> Result<RunSpec> {
    let mut s = RunSpec {
        name: name.into(),
        law: Law::Collocated,
        gains: arm_gains(Some(1.5)),
        pi0: ARM_INITIAL_ESTIMATE,
        saturation: Some(73.0),
        reference: Reference::ArmSinusoid,
        duration,
        // 10 kHz: the laws' explicit Euler at 1 kHz is the `fig4.2-1khz` variant.
        control_dt: 1e-4,
        substeps: 1,
        q0: [0.0, 0.0],
    };
    // Any run "-unsaturated": the same without the 73 N m saturation.
    let base = match name.strip_suffix("-unsaturated") {
        Some(b) => {
            s.saturation = None;
            b
        }
        None => name,
    };
    match base {
        "fig4.2" => {}
        // Zero initial conditions read as the arm hanging at rest: q₁ = −π/2 from horizontal.
        "fig4.2-hanging" => s.q0 = [-PI / 2.0, 0.0],
        "fig4.2-1khz" => {
            s.control_dt = 1e-3;
            s.substeps = 10;
        }
        "fig4.3-pid" => s.law = Law::Pid,
        "fig4.3-law4.7-printed" => s.law = Law::AccelerationFeedback(2.0 * PI * FILTER_HZ),
        "fig4.3-law4.7-cutoff" => s.law = Law::AccelerationFeedback(1.0 / (2.0 * PI * FILTER_HZ)),
        _ => bail!("no §4.3.1 run {name:?}"),
    }
    Ok(s)
}

/// The §4.3.2 experiment's spec on `leg`: e(0) = 40° on the knee, the hip at rest where
/// gravity holds it, the knee saturated at its URDF effort limit; the laws at 1 kHz, the
/// plant at 10 kHz.
pub fn leg_run(leg: &mut Plant, duration: f64) -> Result<RunSpec> {
    let knee0 = Reference::LegFrequencySteps.at(0.0).0 + 40f64.to_radians();
    let hip0 = leg.hip_equilibrium(knee0)?;
    Ok(RunSpec {
        name: "sec4.3.2".into(),
        law: Law::Collocated,
        gains: leg_gains(),
        pi0: LEG_INITIAL_ESTIMATE,
        saturation: Some(leg.effort_limit),
        reference: Reference::LegFrequencySteps,
        duration,
        control_dt: 1e-3,
        substeps: 10,
        q0: [hip0, knee0],
    })
}

/// Summary numbers of a run (degrees where angles).
fn numbers(r: &RunResult, window: (f64, f64)) -> serde_json::Map<String, serde_json::Value> {
    let mut m = serde_json::Map::new();
    let deg = 180.0 / PI;
    let rms = |a: f64, b: f64| {
        let v: Vec<f64> = r.samples.iter().filter(|s| s.t >= a && s.t < b).map(|s| s.e * s.e).collect();
        if v.is_empty() {
            f64::NAN
        } else {
            (v.iter().sum::<f64>() / v.len() as f64).sqrt() * deg
        }
    };
    m.insert("e_max_deg".into(), (r.e_max * deg).into());
    m.insert("e_rms_window_deg".into(), rms(window.0, window.1).into());
    m.insert("stopped_at_s".into(), r.stopped.as_ref().map(|s| s.0).into());
    m.insert("det_min".into(), r.det_min.into());
    m.insert("det_min_after_eps".into(), r.det_min_after_eps.into());
    m.insert("tau_max".into(), r.tau_max.into());
    m.insert("saturated_fraction".into(), r.saturated_fraction.into());
    let last = r.samples.last();
    m.insert("pi_hat_final".into(), last.map(|s| s.pi_hat.clone()).into());
    m.insert("hip_speed_max_deg_s".into(), r.samples.iter().map(|s| s.qd[0].abs() * deg).fold(0.0, f64::max).into());
    // The overshoot: the largest |e| after e first changes sign.
    let first = r.samples.first().map_or(0.0, |s| s.e.signum());
    let overshoot = r.samples.iter().skip_while(|s| s.e.signum() == first).map(|s| s.e.abs()).fold(0.0, f64::max);
    m.insert("overshoot_deg".into(), (overshoot * deg).into());
    m
}

fn num(m: &serde_json::Map<String, serde_json::Value>, k: &str) -> f64 {
    m.get(k).and_then(|v| v.as_f64()).unwrap_or(f64::NAN)
}

/// A run's report: its numbers, the thesis's claims beside ours, the files written.
#[derive(Clone, Debug, serde::Serialize)]
pub struct AdaptiveReport {
    /// The run.
    pub run: String,
    /// What the run is, and how the thesis's text was read.
    pub reading: String,
    /// Named numbers.
    pub numbers: serde_json::Map<String, serde_json::Value>,
    /// The claims.
    pub claims: Vec<Claim>,
    /// Files written.
    pub outputs: Vec<String>,
}

/// Runs `name` (one of [`RUNS`], or `all`), writing each run's files into `out`; finds (or
/// installs) the iCub model when the leg's run is among them.
pub fn run_named(name: &str, out: &Path, duration: Option<f64>) -> Result<Vec<AdaptiveReport>> {
    let names: Vec<&str> = if name == "all" { RUNS.to_vec() } else { vec![name] };
    if let Some(bad) = names.iter().find(|n| !RUNS.contains(n)) {
        bail!("no run {bad:?}: use one of {} or all", RUNS.join(", "));
    }
    let urdf = if names.contains(&"sec4.3.2") {
        crate::robots::ensure_model()?;
        Some(wbi::icub::find_model(None, "iCubGazeboV2_5")?)
    } else {
        None
    };
    run_all(&names, out, duration, urdf.as_deref())
}

/// Prints a run's report: one JSON object, or its reading, claims and files.
pub fn print_report(r: &AdaptiveReport, json: bool) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string(r)?);
        return Ok(());
    }
    println!("== {}: {}", r.run, r.reading);
    crate::report::claim::print_claims(&r.claims);
    for o in &r.outputs {
        println!("  wrote {o}");
    }
    Ok(())
}

/// Runs `names` (of [`RUNS`]) and writes each run's CSV, SVG and JSON into `out`; `duration`
/// replaces the thesis's (20 s for §4.3.1, 80 s for §4.3.2).
pub fn run_all(
    names: &[&str],
    out: &Path,
    duration: Option<f64>,
    icub_urdf: Option<&Path>,
) -> Result<Vec<AdaptiveReport>> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut arm = Plant::arm(&TABLE_4_1)?;
    let (fit, res) = arm.fit()?;
    // (4.20)'s π as printed for Table 4.1 (to four digits).
    let printed_residual = arm.residual(&[2.0, -1.5, 1.3778, 2.0, -1.5, 1.3778, 1.0, 1.0])?;
    let mut reports = Vec::new();
    let mut results: std::collections::HashMap<String, serde_json::Map<String, serde_json::Value>> = Default::default();
    for &name in names {
        let (spec, plant_fit, plant) = if name == "sec4.3.2" {
            let urdf = icub_urdf.context("sec4.3.2 needs the iCub model")?;
            let mut leg = Plant::icub_leg(urdf)?;
            let fitted = leg.fit()?;
            let spec = leg_run(&mut leg, duration.unwrap_or(80.0))?;
            (spec, fitted, Some(leg))
        } else {
            (arm_run(name, duration.unwrap_or(20.0))?, (fit.clone(), res), None)
        };
        let mut plant = match plant {
            Some(p) => p,
            None => Plant::arm(&TABLE_4_1)?,
        };
        let r = simulate(&mut plant, &spec)?;
        let end = spec.duration;
        let window = if name == "sec4.3.2" { (15.0, 20.0) } else { (end - 5.0, end) };
        let mut nums = numbers(&r, window);
        nums.insert("regressor_fit_residual_nm".into(), plant_fit.1.into());
        if name == "sec4.3.2" {
            let deg = 180.0 / PI;
            for (a, b, key) in [(0.0, 20.0, "0hz"), (20.0, 40.0, "0.1hz"), (40.0, 58.0, "0.2hz"), (58.0, 80.0, "0.3hz")]
            {
                let v: Vec<f64> = r.samples.iter().filter(|s| s.t >= a && s.t < b).map(|s| s.e * s.e).collect();
                let rms = if v.is_empty() { f64::NAN } else { (v.iter().sum::<f64>() / v.len() as f64).sqrt() * deg };
                nums.insert(format!("e_rms_{key}_deg"), rms.into());
            }
            nums.insert("fit_pi".into(), plant_fit.0.clone().into());
            nums.insert("a1_a2".into(), plant.regressor.a.to_vec().into());
            nums.insert("hip0_deg".into(), (spec.q0[0] * deg).into());
        } else {
            nums.insert("printed_pi_residual_nm".into(), printed_residual.into());
        }
        let filter = match spec.law {
            Law::AccelerationFeedback(t) => t,
            _ => f64::NAN,
        };
        let claims = claims_for(name, &nums, &results, filter);
        results.insert(name.to_string(), nums.clone());
        let outputs = write_outputs(out, &r, &spec, &nums)?;
        reports.push(AdaptiveReport {
            run: name.into(),
            reading: reading(name, &spec, &plant),
            numbers: nums,
            claims,
            outputs,
        });
    }
    Ok(reports)
}

fn reading(name: &str, spec: &RunSpec, plant: &Plant) -> String {
    let law = match spec.law {
        Law::Collocated => "(4.10)-(4.17)".to_string(),
        Law::Pid => "(4.10)-(4.17) without feedforward (PID-like)".to_string(),
        Law::AccelerationFeedback(t) => format!("(4.7), q̈_n from s/({t:.4} s + 1)"),
    };
    let sat = spec.saturation.map_or("unsaturated".to_string(), |s| format!("saturated at {s:.0} N m"));
    let base = format!(
        "{law}, {sat}, laws at {:.0} Hz (explicit Euler), plant RK4 at {:.0} Hz",
        1.0 / spec.control_dt,
        spec.substeps as f64 / spec.control_dt
    );
    match name {
        "sec4.3.2" => format!(
            "{base}; the iCub's left leg (official URDF, hip pitch passive, damping {:?} N m s/rad), \
             regressor angles q_reg = σ q + φ with σ = {:?}, φ = {:.3?} rad; r(t) in the iCub's knee \
             convention, e(0) = 40°, the hip starting at rest where gravity holds it",
            plant.damping(),
            plant.sigma,
            plant.phi
        ),
        "fig4.2-hanging" => {
            format!("{base}; zero initial conditions read as the arm hanging at rest (q₁ = −90° from horizontal)")
        }
        _ => format!("{base}; Table 4.1's arm, q = 0 horizontal (the regressor's convention), ξ(0) = q(0) = q̇(0) = 0"),
    }
}

fn claim(thesis: &str, ours: String, holds: bool) -> Claim {
    Claim::new(thesis, ours, holds, CheckedAgainst::ThesisResult)
}

/// The claims of run `name` decided on the numbers `n` (its own; or, in the tests that show
/// each criterion failing on the opposite case, another run's), against the runs `done`
/// before it (the baselines some claims compare with), `filter` the law (4.7)'s filter time
/// constant (s) for its claims' text.
pub fn claims_for(
    name: &str,
    n: &serde_json::Map<String, serde_json::Value>,
    done: &std::collections::HashMap<String, serde_json::Map<String, serde_json::Value>>,
    filter: f64,
) -> Vec<Claim> {
    let stopped = n.get("stopped_at_s").and_then(|v| v.as_f64());
    let stop_text = stopped.map_or(String::new(), |t| format!(", stopped at {t:.2} s"));
    let conv = num(n, "e_rms_window_deg");
    let converged = stopped.is_none() && conv < 1.0;
    let mut c = Vec::new();
    match name {
        "fig4.2" | "fig4.2-unsaturated" | "fig4.2-hanging" | "fig4.2-1khz" => {
            c.push(claim(
                "Fig. 4.2: convergence of the tracking error is achieved, with an overshoot of 25°",
                format!(
                    "e RMS over the last 5 s {conv:.3}°, max |e| {:.1}°, overshoot {:.1}°{stop_text}",
                    num(n, "e_max_deg"),
                    num(n, "overshoot_deg")
                ),
                converged,
            ));
            if let Some(d) = n.get("det_min_after_eps").and_then(|v| v.as_f64()) {
                c.push(claim(
                    "Proposition 4.1: once above ε, det(M̂_n) stays ≥ ε",
                    format!("min det(M̂_n) after reaching ε = {:.4} (ε = 1.5)", d),
                    // The discrete-time floor misses by O(dt²) a step: 2e-5 relative at 10 kHz.
                    d >= 1.5 * (1.0 - 1e-4),
                ));
            }
        }
        "fig4.3-pid" | "fig4.3-pid-unsaturated" => {
            let against = if name.ends_with("-unsaturated") { "fig4.2-unsaturated" } else { "fig4.2" };
            let base = done.get(against);
            let (b_conv, b_max) =
                base.map_or((f64::NAN, f64::NAN), |b| (num(b, "e_rms_window_deg"), num(b, "e_max_deg")));
            c.push(claim(
                "Fig. 4.3: without the feedforward, both the steady state and the transient are worse",
                format!(
                    "e RMS over the last 5 s {conv:.2}° against {b_conv:.2}° with it ({against}); max |e| {:.1}° against {b_max:.1}°",
                    num(n, "e_max_deg")
                ),
                conv > b_conv && num(n, "e_max_deg") > b_max,
            ));
        }
        "fig4.3-law4.7-printed-unsaturated" | "fig4.3-law4.7-cutoff-unsaturated" => {
            c.push(claim(
                "§4.3.1: increasing the torque saturation would solve the instability of the law (4.7)",
                format!(
                    "unsaturated: e RMS over the last 5 s {conv:.3}°, max |e| {:.1}°, max |τ̄| {:.0} N m{stop_text}",
                    num(n, "e_max_deg"),
                    num(n, "tau_max")
                ),
                converged,
            ));
        }
        "fig4.3-law4.7-printed" | "fig4.3-law4.7-cutoff" => {
            // Unstable read as not tracking: e RMS over the last 5 s above 10° (or stopped).
            let unstable = stopped.is_some() || conv.is_nan() || conv > 10.0;
            c.push(claim(
                "Fig. 4.3: the law (4.7) with the estimated q̈_n renders q_c unstable (saturation and the filter)",
                format!(
                    "filter time constant {:.4} s: max |e| {:.1}°, e RMS over the last 5 s {conv:.2}°{stop_text}",
                    filter,
                    num(n, "e_max_deg")
                ),
                unstable,
            ));
        }
        "sec4.3.2" => {
            c.push(claim(
                "Fig. 4.4a: the tracking error converges to zero for a constant reference (t < 20 s)",
                format!("e RMS over 15-20 s {conv:.3}°{stop_text}"),
                converged,
            ));
            let d = n.get("det_min_after_eps").and_then(|v| v.as_f64());
            c.push(claim(
                "Fig. 4.4c: once above ε = 0.5, det(M̂_n) never goes below it",
                format!("min det(M̂_n) after reaching ε: {}", d.map_or("never reached".into(), |d| format!("{d:.4}"))),
                d.is_some_and(|d| d >= 0.5 * (1.0 - 1e-3)),
            ));
            c.push(claim(
                "Fig. 4.4a: as f_r rises to 0.3 Hz the tracking error stays relatively small",
                format!(
                    "e RMS per segment: {:.2}°, {:.2}°, {:.2}°, {:.2}° (0, 0.1, 0.2, 0.3 Hz)",
                    num(n, "e_rms_0hz_deg"),
                    num(n, "e_rms_0.1hz_deg"),
                    num(n, "e_rms_0.2hz_deg"),
                    num(n, "e_rms_0.3hz_deg")
                ),
                stopped.is_none() && num(n, "e_rms_0.3hz_deg") < 10.0,
            ));
            c.push(claim(
                "Fig. 4.5c: the hip's peak velocity is about 40°/s",
                format!("peak hip velocity {:.1}°/s", num(n, "hip_speed_max_deg_s")),
                (20.0..=80.0).contains(&num(n, "hip_speed_max_deg_s")),
            ));
        }
        _ => {}
    }
    c
}

fn write_outputs(
    dir: &Path,
    r: &RunResult,
    spec: &RunSpec,
    nums: &serde_json::Map<String, serde_json::Value>,
) -> Result<Vec<String>> {
    let stem: String = r.name.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' { c } else { '_' }).collect();
    let (csv, svg, json) =
        (dir.join(format!("{stem}.csv")), dir.join(format!("{stem}.svg")), dir.join(format!("{stem}.json")));
    let mut f = std::io::BufWriter::new(std::fs::File::create(&csv)?);
    writeln!(f, "t,e,r,q_hip,q_knee,qd_hip,qd_knee,det_mn,s_c,tau,eta,pi1,pi2,pi3,pi4,pi5,pi6,pi7,pi8")?;
    for s in &r.samples {
        write!(
            f,
            "{},{},{},{},{},{},{},{},{},{},{}",
            s.t, s.e, s.r, s.q[0], s.q[1], s.qd[0], s.qd[1], s.det_mn, s.s_c, s.tau, s.eta
        )?;
        for p in &s.pi_hat {
            write!(f, ",{p}")?;
        }
        writeln!(f)?;
    }
    drop(f);
    let caption = format!("{} · commit {}", r.name, crate::report::COMMIT);
    plot(&svg, r, spec, &caption)?;
    std::fs::write(
        &json,
        serde_json::to_string_pretty(&serde_json::json!({ "run": r.name, "numbers": nums, "stopped": r.stopped }))?,
    )?;
    Ok([csv, svg, json].iter().map(|p| p.display().to_string()).collect())
}

/// Figs. 4.4-4.5's panels: e, π̂, det(M̂_n) (with ε), s_c, τ̄, q̇_n.
fn plot(path: &Path, r: &RunResult, spec: &RunSpec, caption: &str) -> Result<()> {
    use plotters::prelude::*;
    let root = SVGBackend::new(path, (1500, 1000)).into_drawing_area();
    root.fill(&WHITE)?;
    let (title, body) = root.split_vertically(40);
    title.draw(&Text::new(caption.to_string(), (10, 12), ("sans-serif", 16).into_font()))?;
    let panels = body.split_evenly((2, 3));
    let s = &r.samples;
    let t_max = s.last().map_or(1.0, |x| x.t).max(1e-3);
    let colors = [MAGENTA, GREEN, CYAN, RGBColor(255, 140, 0), RGBColor(200, 200, 0), BLUE, RED, BLACK];
    let deg = 180.0 / PI;
    let series = |area: &DrawingArea<SVGBackend, plotters::coord::Shift>,
                  title: &str,
                  ylabel: &str,
                  lines: Vec<(String, Vec<(f64, f64)>)>|
     -> Result<()> {
        let legend = lines.len() > 1;
        crate::report::plot::time_series_panel(area, title, ylabel, (0.0, t_max), lines, &colors, legend)
    };
    series(&panels[0], "a) tracking error e", "deg", vec![("e".into(), s.iter().map(|x| (x.t, x.e * deg)).collect())])?;
    let pis = (0..8).map(|i| (format!("π̂{}", i + 1), s.iter().map(|x| (x.t, x.pi_hat[i])).collect())).collect();
    series(&panels[1], "b) estimated base parameters π̂", "", pis)?;
    let mut det = vec![("det M̂_n".to_string(), s.iter().map(|x| (x.t, x.det_mn)).collect())];
    if let Some(eps) = spec.gains.epsilon {
        det.push(("ε".into(), vec![(0.0, eps), (t_max, eps)]));
    }
    series(&panels[2], "c) det(M̂_n)", "kg m²", det)?;
    series(
        &panels[3],
        "d) sliding variable s_c",
        "rad/s",
        vec![("s_c".into(), s.iter().map(|x| (x.t, x.s_c)).collect())],
    )?;
    series(&panels[4], "e) torque τ̄", "N m", vec![("τ̄".into(), s.iter().map(|x| (x.t, x.tau)).collect())])?;
    series(
        &panels[5],
        "f) hip velocity q̇_n",
        "deg/s",
        vec![("q̇_n".into(), s.iter().map(|x| (x.t, x.qd[0] * deg)).collect())],
    )?;
    root.present()?;
    Ok(())
}
