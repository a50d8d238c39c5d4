//! The thesis's balancing scenarios (`wbc scenario NAME`), each printing the thesis's claim
//! beside our number. Each runs in-process in lockstep on the simulated iCub (deterministic:
//! CI checks the metrics against stored values), and in three variants: `model-error` (the
//! default: the simulated robot is its URDF with seeded 5 % errors, so the controller's model
//! is wrong), `noise` (the same with ten times the F/T sensors' and the IMU's noise) and
//! `delay` (the same with the torques reaching the robot one robot tick, 1 ms, late).

use anyhow::{bail, Result};
use controllers::balancing::{BalancingConfig, ForceChoice};
use devices::nwc::{Network, RemoteClock, RemoteWrench};
use devices::whole_body::{WholeBody, WholeBodyConfig};
use sim_device::{SimConfig, SimRobot};
use wbi::WholeBodyRobot;

use super::balance::{self, Push, RunController, RunSpec};
use crate::report::files::write_outputs;
use crate::report::metrics::{edge_distance, real_patches, slope};
use crate::report::{metrics, FootSample, Log, Metrics, Report};

/// The scenarios, by name.
pub const NAMES: [&str; 9] = [
    "two-feet-sinusoid",
    "zero-dynamics-bolted",
    "zero-dynamics-unstable",
    "zero-dynamics-stable",
    "force-choice",
    "one-foot",
    "push-recovery",
    "hand-reach",
    "four-bar",
];

/// When the gains under test take over on one foot in the zero-dynamics probes (s).
const ONE_FOOT_HANDOVER: f64 = 7.0;

/// A scenario's variant.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// The simulated robot 5 % off the controller's model (seeded): the default.
    ModelError,
    /// `model-error` with ten times the sensors' noise.
    Noise,
    /// `model-error` with the torques arriving one robot tick (1 ms) late.
    Delay,
}

/// What every scenario run shares: the variant, where outputs go, the controller
/// configuration replacing the default, and the seeds.
pub struct Ctx<'a> {
    /// The variant.
    pub variant: Variant,
    /// The output directory.
    pub out: &'a std::path::Path,
    /// Replaces the default controller configuration (two-feet-sinusoid, push-recovery).
    pub base: Option<&'a BalancingConfig>,
    /// Replaces the model error's and the noise's seeds.
    pub seed: Option<u64>,
    /// Run against this robot-interface instead of in-process.
    pub remote: Option<&'a Remote>,
    /// The reduced push-recovery of CI: two feet, forward, to 20 N.
    pub quick: bool,
}

/// A robot-interface already running (e.g. `robot-interface --config icub-sim.toml`), found
/// through a name server: each run resets its simulation (`/clock/rpc resetSimulation`),
/// connects with fresh port names, balances in lockstep over `/clock/rpc` and pushes through
/// `ROBOT/applyExternalWrench/rpc:i`. The simulator is the server's as configured there: the
/// variants' model error and noise, the idealized profile and `--seed` are not ours to set
/// (the `delay` variant's late torques are), and there is no ground truth (slip, lift and the
/// true CoPs are not measured).
pub struct Remote {
    /// The network (its name server).
    pub net: Network,
    /// The robot's port prefix (`/icubSim`).
    pub robot: String,
    /// Our ports' prefix (`/wbc`); each run adds `/runN`.
    pub local: String,
    /// Runs so far (for fresh port names).
    pub runs: std::cell::Cell<usize>,
}

impl Remote {
    /// Resets the served simulation and connects a whole-body client to it in lockstep.
    pub fn connect(&self) -> Result<(WholeBody, String)> {
        let k = self.runs.get();
        self.runs.set(k + 1);
        let local = format!("{}/run{k}", self.local);
        RemoteClock::connect(&self.net, "/clock/rpc", &format!("{local}/reset"))?.reset()?;
        let mut wb = crate::robots::remote_icub(&self.net, &self.robot, &local)?;
        wb.use_remote_clock_with(
            &self.net,
            "/clock/rpc",
            &format!("{local}/clock:o"),
            devices::whole_body::Barrier::Exchange,
        )?;
        Ok((wb, local))
    }
}

impl Ctx<'_> {
    fn sim(&self, idealized: bool) -> SimConfig {
        let mut c = sim_config(self.variant, idealized);
        if let Some(s) = self.seed {
            c.seed = s;
            c.estimator.model_error.seed = s;
        }
        c
    }
}

/// The simulator for a variant (`idealized`: the simulator's idealized profile, for the zero-dynamics
/// probes, where friction would mask the effect).
pub fn sim_config(variant: Variant, idealized: bool) -> SimConfig {
    let mut c = SimConfig::default();
    if idealized {
        c.profile = sim_device::Profile::Idealized;
    }
    if variant == Variant::Noise {
        c.ft.force_noise *= 10.0;
        c.ft.torque_noise *= 10.0;
        c.imu.gyro_noise *= 10.0;
        c.imu.accel_noise *= 10.0;
    }
    c
}

/// The friction the simulator's floor and the QP share (one value: the controller's μ).
pub fn with_friction(mut sim: SimConfig, cfg: &BalancingConfig) -> SimConfig {
    sim.floor_friction = cfg.friction.mu;
    sim
}

/// One in-process run: the robot, the controller, the log and its metrics.
pub struct Outcome {
    /// Its metrics.
    pub metrics: Metrics,
    /// Its log.
    pub log: Log,
    /// The model (for the outputs).
    pub model: wbi::Model,
    /// The robot as the run left it.
    pub robot: WholeBody,
}

/// Runs `cfg` on a fresh robot: in-process on `sim`, or against `ctx.remote` after a reset.
pub fn run(
    ctx: &Ctx,
    name: &str,
    cfg: BalancingConfig,
    sim: SimConfig,
    duration: f64,
    pushes: &[Push],
) -> Result<Outcome> {
    run_full(ctx, name, cfg, None, sim, duration, pushes)
}

/// [`run`] with a second controller taking over at a time ([`RunSpec::handover`]).
pub fn run_full(
    ctx: &Ctx,
    name: &str,
    cfg: BalancingConfig,
    handover: Option<(f64, BalancingConfig)>,
    sim: SimConfig,
    duration: f64,
    pushes: &[Push],
) -> Result<Outcome> {
    run_driving(ctx, name, (cfg, RunController::Balancer), handover, sim, duration, pushes)
}

/// [`run_full`] driving `controller` (the balancer of `cfg`, or a baseline on `cfg`'s feet).
pub fn run_driving(
    ctx: &Ctx,
    name: &str,
    (cfg, controller): (BalancingConfig, RunController),
    handover: Option<(f64, BalancingConfig)>,
    sim: SimConfig,
    duration: f64,
    pushes: &[Push],
) -> Result<Outcome> {
    let variant = ctx.variant;
    // The robot, how the run is named and recorded, where pushes go, and whether the
    // simulator's ground truth is at hand.
    let (mut wb, name, meta, pusher, truth) = match ctx.remote {
        Some(remote) => {
            let (wb, local) = remote.connect()?;
            let pusher = if pushes.is_empty() {
                None
            } else {
                let client = RemoteWrench::connect(&remote.net, &remote.robot, &format!("{local}/push"))?;
                Some(std::cell::RefCell::new(client))
            };
            let meta = serde_json::json!({ "remote": remote.robot, "variant": variant, "pushes": pushes, "handover": handover });
            (wb, format!("{name} (remote {})", remote.robot), meta, pusher, false)
        }
        None => {
            let sim = with_friction(sim, &cfg);
            let seed = sim.estimator.model_error.seed;
            let robot = SimRobot::new(sim.clone())?;
            // The WBI's world is the left sole's frame at the start (x forward, y to the
            // robot's left, z up), as for a remote client: the same run in-process and over TCP.
            let wb = sim_device::whole_body::whole_body_with(robot, WholeBodyConfig::default())?;
            let meta = serde_json::json!({ "seed": seed, "variant": variant, "sim": sim, "pushes": pushes, "handover": handover });
            (wb, format!("{name} ({})", variant_name(variant)), meta, None, true)
        }
    };
    let delay = if variant == Variant::Delay { 1 } else { 0 };
    let spec = RunSpec {
        name,
        config: cfg.clone(),
        controller: controller.clone(),
        duration,
        // 100 Hz; gravity compensation as fast as the delay allows (1 kHz, 500 Hz with it),
        // where it stands: at 100 Hz its damping does not hold the robot 3 s even unpushed.
        ticks: if controller == RunController::Balancer { 10 } else { 1 + delay },
        delay,
        pushes,
        push_via: pusher.as_ref(),
        handover,
        meta,
        progress: false,
    };
    let (stats, log, err) = balance::run_balancing(&mut wb, &spec, truth)?;
    let model = wb.model().clone();
    let patches = real_patches(&model, &cfg.feet)?;
    // Over the network a run can also end early without an error of ours (the server's).
    let completed = err.is_none() && (truth || stats.robot_time + 0.05 >= duration);
    let mut m = metrics(&log, &patches, completed);
    if let Some(e) = err {
        m.upright = false;
        eprintln!("wbc: {} stopped: {e}", spec.name);
    }
    Ok(Outcome { metrics: m, log, model, robot: wb })
}

/// Runs `name` (or every scenario, for `all`), handing each report to `each` as it
/// comes; unless `quiet`, then says which scenarios did not reproduce the thesis's claims.
pub fn run_named(name: &str, ctx: &Ctx, mut each: impl FnMut(&Report), quiet: bool) -> Result<()> {
    crate::robots::ensure_model()?;
    if ctx.remote.is_some() && !quiet && (ctx.variant != Variant::Delay || ctx.seed.is_some()) {
        eprintln!("wbc: remote: the server's simulator runs as configured there (its model error, noise, seed)");
    }
    let names: Vec<&str> = if name == "all" { NAMES.to_vec() } else { vec![name] };
    let mut failed = Vec::new();
    for n in names {
        let r = run_scenario(n, ctx)?;
        each(&r);
        if r.claims.iter().any(|c| !c.holds) {
            failed.push(n.to_string());
        }
    }
    if !failed.is_empty() && !quiet {
        println!("claims not reproduced in: {}", failed.join(", "));
    }
    Ok(())
}

/// Prints a scenario's report: one JSON object, or its claims and files.
pub fn print_report(r: &Report, json: bool) {
    if json {
        println!("{}", serde_json::to_string(r).unwrap_or_default());
        return;
    }
    println!("== {} ({}), commit {}", r.scenario, r.variant, r.commit);
    crate::report::claim::print_claims(&r.claims);
    crate::report::claim::print_info(&r.info);
    for o in &r.outputs {
        println!("  wrote {o}");
    }
}

/// The variant's name.
pub fn variant_name(v: Variant) -> &'static str {
    match v {
        Variant::ModelError => "model-error",
        Variant::Noise => "noise",
        Variant::Delay => "delay",
    }
}

/// The two-feet CoM sinusoid of §8.1.2: y, 0.05 m, 0.3 Hz.
pub fn sinusoid(cfg: BalancingConfig) -> BalancingConfig {
    BalancingConfig { com_amplitude: [0.0, 0.05, 0.0], com_frequency: 0.3, ..cfg }
}

/// Writes a run's outputs and lists them in the report.
fn write(r: &mut Report, out: &std::path::Path, o: &Outcome) -> Result<()> {
    for p in write_outputs(out, &o.log, &o.metrics, &o.model)? {
        r.outputs.push(p.display().to_string());
    }
    Ok(())
}

fn mm(v: f64) -> String {
    format!("{:.2} mm", v * 1e3)
}

/// Runs one scenario; outputs go to `out`. `base` replaces the default controller
/// configuration of the scenarios that use it (two-feet-sinusoid, push-recovery); its CoM
/// reference is kept if it sets one.
pub fn run_scenario(name: &str, ctx: &Ctx) -> Result<Report> {
    let (variant, out) = (ctx.variant, ctx.out);
    let mut r = Report::new(name, variant_name(variant));
    let default = ctx.base.cloned().unwrap_or_default();
    match name {
        "two-feet-sinusoid" => {
            let cfg = if default.com_frequency > 0.0 { default.clone() } else { sinusoid(default.clone()) };
            let o = run(ctx, name, cfg, ctx.sim(false), 10.0, &[])?;
            let m = &o.metrics;
            r.num("com_rms", m.com_rms);
            r.num("com_worst", m.com_worst);
            r.num("cop_margin_true", m.cop_margin_true.unwrap_or(f64::NAN));
            r.num("momentum_error_worst", m.momentum_error_worst);
            r.num("foot_slip", m.foot_slip.unwrap_or(f64::NAN));
            r.num("foot_lift", m.foot_lift.unwrap_or(f64::NAN));
            r.num("posture_worst", m.posture_worst);
            r.claim(
                "the CoM tracks the sinusoid (Fig. 8.5's run: no divergence)",
                format!("CoM RMS error {}, worst {}", mm(m.com_rms), mm(m.com_worst)),
                m.upright && m.com_rms < 0.005,
            );
            r.claim(
                "the CoPs stay inside the feet",
                format!(
                    "closest {} CoP {} from an edge (desired {})",
                    if m.cop_margin_true.is_some() { "true" } else { "measured" },
                    mm(m.cop_margin_true.unwrap_or(m.cop_margin_measured)),
                    mm(m.cop_margin_desired)
                ),
                m.cop_margin_true.unwrap_or(m.cop_margin_measured) > 0.0,
            );
            r.num("momentum_error_growth", m.momentum_error_growth);
            r.claim(
                "the momentum error stays bounded",
                format!(
                    "worst ‖H − H_r‖ {:.3}, last second RMS {:.3}; RMS over the last quarter {:.2} × the second quarter's (bounded: ≤ {})",
                    m.momentum_error_worst,
                    m.momentum_error_final,
                    m.momentum_error_growth,
                    crate::report::metrics::MOMENTUM_BOUNDED_RATIO
                ),
                m.momentum_error_growth <= crate::report::metrics::MOMENTUM_BOUNDED_RATIO,
            );
            // Slip and lift need the simulator's ground truth: not over the network.
            if m.foot_slip.is_some() {
                r.claim(
                    "no foot slips or lifts",
                    format!(
                        "soles slid {} and rose {} at most",
                        mm(m.foot_slip.unwrap_or(f64::NAN)),
                        mm(m.foot_lift.unwrap_or(f64::NAN))
                    ),
                    m.foot_slip.unwrap_or(1.0) < 0.002 && m.foot_lift.unwrap_or(1.0) < 0.002,
                );
            }
            write(&mut r, out, &o)?;
        }
        "zero-dynamics-unstable" | "zero-dynamics-stable" => {
            // The idealized simulator, 20 s of the y sinusoid at 0.3 Hz: on two feet (0.05 m,
            // from the start), and on the left foot (0.015 m, from 7 s, after the right foot
            // has lifted: a single foot's CoP cannot carry 0.05 m). The presets differ only
            // in the gains under test: plain against the angular integral in K_i^h, that
            // against Lemma 8.1's in the postural gains (K_ω, the projector, the CoM gains
            // equal).
            let runs: Vec<(&str, BalancingConfig)> = if name == "zero-dynamics-unstable" {
                vec![("plain", BalancingConfig::plain())]
            } else {
                vec![
                    ("integral_projected", BalancingConfig::integral_projected()),
                    ("integral_diagonal", BalancingConfig::integral_diagonal()),
                ]
            };
            r.info(
                "what the runs differ in",
                "plain: K_i^h = 0 and the diagonal postural gains (6.12); integral_diagonal: K_i^h = 20, diagonal; integral_projected (Lemma 8.1): K_i^h = 20, K̄_p N_Λ M̄_j. All: K_ω = 9, the inertia-weighted projector, K_i = 50, K_p = 7",
            );
            for (support, prefix) in [("two feet", ""), ("one foot", "one_foot_")] {
                for (label, cfg) in &runs {
                    let title = format!("{name} {support} {label}");
                    let (o, from) = if prefix.is_empty() {
                        (run(ctx, &title, sinusoid(cfg.clone()), ctx.sim(true), 20.0, &[])?, 0.0)
                    } else {
                        // Onto the left foot under Lemma 8.1's gains (the one-foot scenario's
                        // shift and lift, arms still); at 7 s the gains under test take over
                        // on one foot, their references where the robot is, and run the
                        // sinusoid (0.015 m: a single foot's CoP cannot carry 0.05 m).
                        let mut onto = one_foot_config(BalancingConfig::integral_projected());
                        onto.posture_moves.retain(|m| !m.joint.contains("shoulder") && !m.joint.contains("elbow"));
                        let on_one = BalancingConfig {
                            foot_lift: Some(controllers::balancing::FootLift {
                                foot: "r_sole".into(),
                                start: 0.0,
                                transfer: 0.0,
                            }),
                            com_amplitude: [0.0, 0.015, 0.0],
                            com_frequency: 0.3,
                            ..cfg.clone()
                        };
                        let handover = Some((ONE_FOOT_HANDOVER, on_one));
                        (run_full(ctx, &title, onto, handover, ctx.sim(true), 20.0, &[])?, ONE_FOOT_HANDOVER)
                    };
                    let m = &o.metrics;
                    // The growth under the gains under test, over the last half of the time
                    // they ran standing.
                    let mid = from + (m.upright_time - from) / 2.0;
                    let (t, p): (Vec<f64>, Vec<f64>) = o
                        .log
                        .samples
                        .iter()
                        .filter(|x| x.t >= mid && x.t <= m.upright_time)
                        .map(|x| (x.t, x.posture_error))
                        .unzip();
                    let growth = slope(&t, &p);
                    let worst =
                        o.log.samples.iter().filter(|x| x.t >= from).map(|x| x.posture_error).fold(0.0, f64::max);
                    let key = |k: &str| format!("{prefix}{label}_{k}");
                    r.num(&key("posture_growth_last_half"), growth);
                    r.num(&key("posture_worst"), worst);
                    r.num(&key("momentum_error_final"), m.momentum_error_final);
                    r.num(&key("upright_time"), m.upright_time);
                    r.num(&key("upright"), m.upright as u8 as f64);
                    let ours = format!(
                        "‖q − q_r‖ grows at {:.2e} rad/s over {:.1}-{:.1} s (worst {:.3} rad from {from:.0} s); momentum error RMS over the last standing second {:.3}; {}",
                        growth,
                        mid,
                        m.upright_time,
                        worst,
                        m.momentum_error_final,
                        if m.upright { "stood 20 s".to_string() } else { format!("fell at {:.2} s", m.upright_time + 0.5) }
                    );
                    // Two feet is Figs. 8.3 and 8.5 (Gazebo); on one foot the thesis's own
                    // evidence is the bolted set-up (zero-dynamics-bolted).
                    let figure = |two: &str| {
                        if prefix.is_empty() {
                            two.to_string()
                        } else {
                            "as Figs. 8.2/8.4 on the bolted foot".into()
                        }
                    };
                    match *label {
                        "plain" => r.claim(
                            format!(
                                "{support}, plain gains: the joint-error norm keeps growing ({})",
                                figure("Fig. 8.3")
                            ),
                            format!("{ours} (growing: above {:.0e})", super::bolted::GROWTH),
                            growth > super::bolted::GROWTH,
                        ),
                        "integral_projected" => r.claim(
                            format!(
                                "{support}, Lemma 8.1's gains: the joint-error norm stays bounded ({})",
                                figure("Fig. 8.5")
                            ),
                            format!("{ours} (bounded: within ±{:.0e}, standing)", super::bolted::GROWTH),
                            m.upright && growth.abs() <= super::bolted::GROWTH,
                        ),
                        _ => r.info(
                            format!("{support}, {label} (ours: half the lemma, not a claim of the thesis)"),
                            ours,
                        ),
                    }
                    write(&mut r, out, &o)?;
                }
            }
        }
        "zero-dynamics-bolted" => {
            // The thesis's exact set-up: no model error, noise or delay to vary.
            r.variant = "exact (the variants do not apply)".into();
            zero_dynamics_bolted(&mut r, 20.0)?
        }
        "force-choice" => force_choice(&mut r, ctx)?,
        "push-recovery" => push_recovery(&mut r, ctx, &default)?,
        "four-bar" => super::four_bar::report(&mut r.numbers, &mut r.claims),
        "one-foot" => one_foot(&mut r, ctx, &default)?,
        "hand-reach" => hand_reach(&mut r, ctx, &default)?,
        other => bail!("no scenario {other}; the scenarios: {}", NAMES.join(", ")),
    }
    Ok(r)
}

/// §8.1.1.1's custom set-up, the left foot bolted: the three gain sets of
/// [`super::bolted`] run `duration` s of the CoM sinusoid at the controller's period and at
/// twice it, and their closed loops are linearized at the equilibrium (8.2).
fn zero_dynamics_bolted(r: &mut Report, duration: f64) -> Result<()> {
    use super::bolted::{self, Setup, GAIN_SETS};
    let setup = Setup::icub()?;
    let coarse_setup = Setup { control_ticks: 2 * setup.control_ticks, ..Setup::icub()? };
    let period = |s: &Setup| s.control_ticks as f64 * s.plant.tick * 1e3;
    for set in GAIN_SETS {
        let cfg = bolted::gains(&setup, set)?;
        let run = bolted::run(&setup, set, cfg.clone(), duration)?;
        let coarse = bolted::run(&coarse_setup, set, cfg.clone(), duration)?;
        let lin = bolted::linearize(&setup, set, cfg)?;
        let key = |k: &str| format!("{set}_{k}");
        r.num(&key("momentum_error_final"), run.momentum_error_final);
        r.num(&key("momentum_error_final_coarse"), coarse.momentum_error_final);
        r.num(&key("posture_growth_last_half"), run.posture_growth_last_half);
        r.num(&key("posture_worst"), run.posture_worst);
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
                run.momentum_error_final,
                period(&setup),
                coarse.momentum_error_final,
                period(&coarse_setup),
                run.momentum_error_final / coarse.momentum_error_final,
                bolted::MOMENTUM_PERIOD_RATIO
            ),
            bolted::momentum_vanishes(&run, &coarse),
        );
        let growth = format!(
            "‖q_j − q_j^d‖ grows at {:.2e} rad/s over the last half ({:.2e} over the first), worst {:.3} rad, over {duration:.0} s",
            run.posture_growth_last_half, run.posture_growth_first_half, run.posture_worst
        );
        if set == "plain" {
            r.claim(
                format!("bolted foot, {who}: ‖q_j − q_j^d‖ keeps growing (Fig. 8.2)"),
                format!("{growth} (growing: above {:.0e})", bolted::GROWTH),
                bolted::keeps_growing(&run),
            );
        } else {
            r.claim(
                format!("bolted foot, {who}: ‖q_j − q_j^d‖ stays bounded (Fig. 8.4)"),
                format!("{growth} (bounded: within ±{:.0e})", bolted::GROWTH),
                bolted::stays_bounded(&run),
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
                format!("{eig} (stable: all below −{:.0e})", bolted::STABILITY_MARGIN),
                !bolted::asymptotically_stable(&lin),
            );
        } else {
            r.claim(
                format!("bolted foot, {who}: the equilibrium (8.2) is asymptotically stable (Lemma 8.1, App. A.5)"),
                format!("{eig} (stable: all below −{:.0e})", bolted::STABILITY_MARGIN),
                bolted::asymptotically_stable(&lin),
            );
        }
    }
    Ok(())
}

/// §7.4: a quasi-static CoM shift to the left foot under the three force choices.
fn force_choice(r: &mut Report, ctx: &Ctx) -> Result<()> {
    let out = ctx.out;
    // The WBI's world is the left sole's frame, the CoM starts 0.07 m to its right: shift the
    // CoM 0.05 m towards the left foot (+y), a quarter period of a 0.05 Hz sinusoid (5 s).
    // The thesis's choices as printed: (i) the least wrench norm, γ = 0 in (7.16), with unit
    // weights, no CoP weighting and no inequalities; (ii) and (iii) the least torque norm
    // without and with them.
    let shift = |fc: ForceChoice, ineq: bool| BalancingConfig {
        force_choice: fc,
        inequalities: ineq,
        cop_weighting: false,
        torque_weight: 1.0,
        // (6.24) exactly: the least joint torques, no wrench-norm term.
        torque_norm_regularization: 0.0,
        com_amplitude: [0.0, 0.05, 0.0],
        com_frequency: 0.05,
        com_ramp: 0.0,
        ..Default::default()
    };
    let mut sens = Vec::new();
    // Per choice, the right foot's measured CoP (F/T, y in its contact frame) against the CoM's
    // y, by tick time, where that foot carries more than 20 N.
    let mut measured: Vec<std::collections::BTreeMap<u64, (f64, f64)>> = Vec::new();
    for (label, cfg) in [
        ("min-wrench", shift(ForceChoice::MinWrenchNorm, false)),
        ("min-torque-unconstrained", shift(ForceChoice::MinTorqueNorm, false)),
        ("min-torque-qp", shift(ForceChoice::MinTorqueNorm, true)),
    ] {
        let cfg_margin = cfg.cop_margin;
        let o = run(ctx, &format!("force-choice {label}"), cfg, ctx.sim(false), 5.0, &[])?;
        // The right foot's CoP (y, contact frame) against the CoM's y: the regression slope,
        // over the ticks where the CoP is off its bounds (on a bound the QP, not the choice,
        // sets it).
        let patch = o.log.feet.get(1).and_then(|_| real_patches(&o.model, &o.log.feet).ok()).map(|p| p[1].clone());
        let bound = |c: (f64, f64)| match &patch {
            Some(p) => {
                let m = cfg_margin;
                (c.1 - (-p.y.0 + m)).abs() < 5e-4 || (c.1 - (p.y.1 - m)).abs() < 5e-4
            }
            None => false,
        };
        let (mut x, mut y, mut fl, mut fr, mut saturated) = (Vec::new(), Vec::new(), Vec::new(), Vec::new(), 0usize);
        for s in &o.log.samples {
            if let (Some(fs), Some(fl0)) = (s.feet.get(1), s.feet.first()) {
                if let Some(c) = fs.cop {
                    if bound(c) {
                        saturated += 1;
                    } else {
                        x.push(s.com[1]);
                        y.push(c.1);
                    }
                }
                fl.push(fl0.fz);
                fr.push(fs.fz);
            }
        }
        let slope = slope(&x, &y);
        measured.push(
            o.log
                .samples
                .iter()
                .filter(|s| s.t <= o.metrics.upright_time)
                .filter_map(|s| {
                    let f = s.feet.get(1)?;
                    let c = f.cop_measured.filter(|_| f.fz_measured > 20.0)?;
                    Some(((s.t * 1e3).round() as u64, (s.com[1], c.1)))
                })
                .collect(),
        );
        r.num(&format!("{label}_cop_saturated_ticks"), saturated as f64);
        let m = &o.metrics;
        r.num(&format!("{label}_cop_sensitivity"), slope);
        r.num(&format!("{label}_fz_left_end"), *fl.last().unwrap_or(&f64::NAN));
        r.num(&format!("{label}_fz_right_end"), *fr.last().unwrap_or(&f64::NAN));
        r.num(&format!("{label}_cop_margin_desired"), m.cop_margin_desired);
        r.num(&format!("{label}_upright"), m.upright as u8 as f64);
        r.info(
            format!("{label}: per-foot vertical forces and CoPs"),
            format!(
                "at the end f_z left {:.1} N, right {:.1} N; right CoP moves {:.3} m per m of CoM (on {} ticks off its bounds, {} on them); closest desired CoP {} from an edge; {}",
                fl.last().unwrap_or(&f64::NAN),
                fr.last().unwrap_or(&f64::NAN),
                slope,
                x.len(),
                saturated,
                if m.cop_margin_desired < -0.1 { "beyond the foot".to_string() } else { mm(m.cop_margin_desired) },
                if m.upright { "stood".to_string() } else { format!("fell at {:.2} s", m.upright_time + 0.5) }
            ),
        );
        sens.push((slope, m.cop_margin_desired));
        write(r, out, &o)?;
    }
    // §7.4's regression: the measured CoP against the CoM, over the ticks both (i) and (iii)
    // have it (the same ticks for both).
    let common: Vec<u64> = measured[0].keys().filter(|k| measured[2].contains_key(k)).copied().collect();
    let regress = |m: &std::collections::BTreeMap<u64, (f64, f64)>| {
        let (x, y): (Vec<f64>, Vec<f64>) = common.iter().map(|k| m[k]).unzip();
        slope(&x, &y)
    };
    let (meas_i, meas_iii) = (regress(&measured[0]), regress(&measured[2]));
    r.num("min-wrench_measured_cop_sensitivity", meas_i);
    r.num("min-torque-qp_measured_cop_sensitivity", meas_iii);
    r.num("measured_cop_common_ticks", common.len() as f64);
    r.claim(
        "§7.4, Fig. 7.11: (i) the least wrench norm has the greater CoP sensitivity than the least torque norm (the measured CoP regressed on the CoM)",
        format!(
            "the right foot's measured CoP moves {meas_i:.3} m per m of CoM under (i) and {meas_iii:.3} under (iii), over the same {} ticks (those where both measure it under more than 20 N)",
            common.len()
        ),
        common.len() >= 50 && meas_i.abs() > meas_iii.abs(),
    );
    r.info(
        "the planned CoP's sensitivity, off its bounds (each choice over its own ticks)",
        format!("|sensitivity| (i) {:.3} vs (iii) {:.3}", sens[0].0.abs(), sens[2].0.abs()),
    );
    r.claim(
        "(ii) minimum torque norm without constraints reaches the foot's edge; (iii) does not",
        format!(
            "closest desired CoP to an edge: (ii) {}, (iii) {}",
            if sens[1].1 < -0.1 { "beyond the foot".to_string() } else { mm(sens[1].1) },
            mm(sens[2].1)
        ),
        sens[1].1 <= 0.0 && sens[2].1 > 0.0,
    );
    Ok(())
}

/// Balancing on the left foot (ch. 9): the CoM shifts above the left sole (0.5-5 s); from
/// 3.5 s, with the CoM most of the way, the right foot's remaining load goes to the left
/// (its normal force's bounds fall to zero by 5 s) and the right foot leaves the contact
/// set; the right leg bends to lift it (5.2-6.2 s), then the arms swing (from 7 s).
pub fn one_foot_config(base: BalancingConfig) -> BalancingConfig {
    use controllers::balancing::{ComShift, FootLift, JointMove};
    let mv = |joint: &str, start: f64, offset: f64, amplitude: f64, frequency: f64| JointMove {
        joint: joint.into(),
        start,
        duration: 1.0,
        offset,
        amplitude,
        frequency,
    };
    BalancingConfig {
        com_shift: Some(ComShift {
            foot: "l_sole".into(),
            start: 0.5,
            duration: 4.5,
            fraction: 1.0,
            with_posture: true,
        }),
        foot_lift: Some(FootLift { foot: "r_sole".into(), start: 3.5, transfer: 1.5 }),
        posture_moves: vec![
            // Hip forward, knee bent, ankle keeping the sole level: the foot rises.
            mv("r_hip_pitch", 5.2, 0.4, 0.0, 0.0),
            mv("r_knee", 5.2, -0.8, 0.0, 0.0),
            mv("r_ankle_pitch", 5.2, -0.4, 0.0, 0.0),
            mv("l_shoulder_pitch", 7.0, 0.0, 0.35, 0.4),
            mv("r_shoulder_pitch", 7.0, 0.0, -0.35, 0.4),
            mv("l_elbow", 7.0, 0.0, 0.3, 0.4),
            mv("r_elbow", 7.0, 0.0, 0.3, 0.4),
        ],
        com_amplitude: [0.0; 3],
        com_frequency: 0.0,
        ..base
    }
}

fn one_foot(r: &mut Report, ctx: &Ctx, base: &BalancingConfig) -> Result<()> {
    let cfg = one_foot_config(base.clone());
    let o = run(ctx, "one-foot", cfg, ctx.sim(false), 12.0, &[])?;
    let m = &o.metrics;
    let s = &o.log.samples;
    // The stance (left) foot over the run; the right foot's rise at the end; the left
    // foot's desired normal force across the switch (the largest tick-to-tick jump).
    let stance =
        // NaN where nothing was measured (no ground truth over the network).
        |f: fn(&FootSample) -> Option<f64>| {
            s.iter().filter_map(|x| f(x.feet.first()?)).fold(None, |a: Option<f64>, v| Some(a.map_or(v, |a| a.max(v))))
        };
    let slip = stance(|f| f.slip).unwrap_or(f64::NAN);
    let lift = stance(|f| f.lift).unwrap_or(f64::NAN);
    let rise = s.last().and_then(|x| x.feet.get(1)?.lift).unwrap_or(f64::NAN);
    let jump = s
        .windows(2)
        .filter(|p| p[0].t > 3.4 && p[1].t < 5.3)
        .filter_map(|p| Some((p[1].feet.first()?.fz - p[0].feet.first()?.fz).abs()))
        .fold(0.0f64, f64::max);
    let right_at_switch = s.iter().rev().find(|x| x.t < 5.0).and_then(|x| Some(x.feet.get(1)?.fz)).unwrap_or(f64::NAN);
    let patches = real_patches(&o.model, &o.log.feet)?;
    let margin = s
        .iter()
        .filter(|x| x.t > 5.0)
        .filter_map(|x| {
            let f = x.feet.first()?;
            f.cop_true.filter(|_| f.fz_true.unwrap_or(0.0) > 20.0).map(|c| edge_distance(&patches[0], c))
        })
        .fold(f64::INFINITY, f64::min);
    r.num("com_rms", m.com_rms);
    r.num("stance_slip", slip);
    r.num("stance_lift", lift);
    r.num("swing_rise", rise);
    r.num("switch_force_jump", jump);
    r.num("right_fz_at_switch", right_at_switch);
    r.num("stance_cop_margin_true", margin);
    r.num("upright", m.upright as u8 as f64);
    r.claim(
        "ch. 9: the weight shifts to one foot and the contact switches with a smooth load transfer",
        format!(
            "the right foot's planned load was {right_at_switch:.2} N when it left the contact set; the left foot's planned load jumped by at most {jump:.1} N per tick across the switch"
        ),
        right_at_switch < 6.0 && jump < 20.0,
    );
    r.claim(
        "ch. 9: the robot balances on one foot while the arms move",
        {
            let stood =
                if m.upright { "stood 12 s".to_string() } else { format!("fell at {:.2} s", m.upright_time + 0.5) };
            if ctx.remote.is_some() {
                format!("CoM RMS error {}; {stood} (over the network: no ground truth for the soles)", mm(m.com_rms))
            } else {
                format!(
                    "the right sole rose {} by the end; the left sole slid {} and rose {}; its true CoP stayed {} from an edge; CoM RMS error {}; {stood}",
                    mm(rise),
                    mm(slip),
                    mm(lift),
                    mm(margin),
                    mm(m.com_rms),
                )
            }
        },
        m.upright && (ctx.remote.is_some() || (rise > 0.01 && slip < 0.005 && lift < 0.005)),
    );
    write(r, ctx.out, &o)?;
    Ok(())
}

/// §6.1.2.3: hand tasks through inverse kinematics feeding the postural reference, on two
/// feet: the right hand 8 cm forward and 8 cm up, the left 5 cm forward and 5 cm up, from 1 s
/// over 2 s; where the hands are at 6 s (the WBI's world and estimated state: what the
/// controller sees, so the model error of the variant is not counted against the hands).
fn hand_reach(r: &mut Report, ctx: &Ctx, base: &BalancingConfig) -> Result<()> {
    use controllers::balancing::{AngularIntegral, HandTask};
    use wbi::WholeBodyModel;
    let tasks = [("r_hand", [0.08, 0.0, 0.08]), ("l_hand", [0.05, 0.0, 0.05])];
    let hands = |wb: &WholeBody| -> Result<Vec<nalgebra::Vector3<f64>>> {
        let mut rm = wbi::RobotModel::new(wb.model().clone());
        rm.set_state(&wb.snapshot().state)?;
        tasks
            .iter()
            .map(|(f, _)| {
                let frame = wb.model().frame(f).ok_or_else(|| anyhow::anyhow!("no frame {f}"))?;
                Ok(rm.frame_pose(frame)?.pos)
            })
            .collect()
    };
    // With the momentum integral summed, the reach's own angular momentum stays in ∫L_G and
    // the controller moves the posture off q_r to cancel it; (8.5)'s approximation measures
    // it from q − q_r instead. Both are reported; the claim is (8.5)'s.
    for (label, integral) in
        [("approximated", AngularIntegral::Approximated), ("integrated", AngularIntegral::Integrated)]
    {
        let cfg = BalancingConfig {
            hand_tasks: tasks
                .iter()
                .map(|(frame, offset)| HandTask {
                    frame: frame.to_string(),
                    start: 1.0,
                    duration: 2.0,
                    offset: *offset,
                })
                .collect(),
            angular_integral: integral,
            com_amplitude: [0.0; 3],
            com_frequency: 0.0,
            ..base.clone()
        };
        // Where the hands start: the same (deterministic) robot before the run.
        let mut fresh: WholeBody = match ctx.remote {
            Some(remote) => remote.connect()?.0,
            None => {
                let sim = with_friction(ctx.sim(false), &cfg);
                sim_device::whole_body::whole_body_with(SimRobot::new(sim)?, WholeBodyConfig::default())?
            }
        };
        WholeBodyRobot::update(&mut fresh)?;
        let start = hands(&fresh)?;
        drop(fresh);
        let o = run(ctx, &format!("hand-reach {label}"), cfg, ctx.sim(false), 6.0, &[])?;
        let end = hands(&o.robot)?;
        let m = &o.metrics;
        let (mut worst, mut text) = (0.0f64, Vec::new());
        for (k, (name, offset)) in tasks.iter().enumerate() {
            let target = start[k] + nalgebra::Vector3::from(*offset);
            let err = (end[k] - target).norm();
            worst = worst.max(err);
            r.num(&format!("{label}_{name}_error"), err);
            r.num(&format!("{label}_{name}_moved"), (end[k] - start[k]).norm());
            text.push(format!(
                "{name} {:.1} cm from its target ({:.1} cm away at the start)",
                err * 100.0,
                (target - start[k]).norm() * 100.0
            ));
        }
        r.num(&format!("{label}_com_rms"), m.com_rms);
        r.num(&format!("{label}_foot_slip"), m.foot_slip.unwrap_or(f64::NAN));
        r.num(&format!("{label}_upright"), m.upright as u8 as f64);
        let thesis = if integral == AngularIntegral::Approximated {
            "§6.1.2.3: hand tasks through inverse kinematics feeding the postural references, while balancing ((8.5)'s momentum integral)"
        } else {
            "(not a claim of the thesis) the same with the momentum integral summed"
        };
        r.claim(
            thesis,
            format!(
                "at 6 s: {}; CoM RMS error {}; soles slid {}; {}",
                text.join(", "),
                mm(m.com_rms),
                m.foot_slip.map(mm).unwrap_or_else(|| "(not measured over the network)".into()),
                if m.upright { "stood".to_string() } else { format!("fell at {:.2} s", m.upright_time + 0.5) }
            ),
            integral == AngularIntegral::Integrated
                || (m.upright && worst < 0.01 && m.foot_slip.is_none_or(|v| v < 0.002)),
        );
        write(r, ctx.out, &o)?;
    }
    Ok(())
}

/// Pushes of 0.1 s at the chest, forward and sideways, of growing size, on two feet: the
/// largest survived upright with the feet unmoved.
/// What one push did: whether the robot stood with its feet in place, and the run.
struct PushTrial {
    survived: bool,
    outcome: Outcome,
}

/// What a push search found: the largest push survived (0 when even the smallest tried is
/// not) and the smallest not survived (None when the cap is survived), with their runs.
struct PushSearch {
    largest: (f64, Option<Outcome>),
    smallest_failed: (Option<f64>, Option<Outcome>),
}

/// The largest push survived, by bisection: doubling from 20 N to the first push not
/// survived (at most `cap`), then halving the bracket down to `resolution`.
fn largest_push(resolution: f64, cap: f64, mut trial: impl FnMut(f64) -> Result<PushTrial>) -> Result<PushSearch> {
    let first = trial(resolution)?;
    if !first.survived {
        return Ok(PushSearch { largest: (0.0, None), smallest_failed: (Some(resolution), Some(first.outcome)) });
    }
    let (mut lo, mut lo_run) = (resolution, Some(first.outcome));
    let (mut hi, mut hi_run) = (None::<f64>, None);
    let mut f = 20.0f64.max(2.0 * resolution);
    while hi.is_none() && lo < cap {
        let t = trial(f.min(cap))?;
        if t.survived {
            (lo, lo_run) = (f.min(cap), Some(t.outcome));
            f *= 2.0;
        } else {
            (hi, hi_run) = (Some(f.min(cap)), Some(t.outcome));
        }
    }
    while let Some(h) = hi {
        if h - lo <= resolution {
            break;
        }
        let mid = ((lo + h) / 2.0 / resolution).round() * resolution;
        let mid = if mid <= lo || mid >= h { (lo + h) / 2.0 } else { mid };
        let t = trial(mid)?;
        if t.survived {
            (lo, lo_run) = (mid, Some(t.outcome));
        } else {
            (hi, hi_run) = (Some(mid), Some(t.outcome));
        }
    }
    Ok(PushSearch { largest: (lo, lo_run), smallest_failed: (hi, hi_run) })
}

/// Pushes of 0.1 s at the chest, forward and sideways, on two feet and on the left foot: the
/// largest survived (upright, the feet in contact unmoved by 5 mm) by the balancer and, in
/// the same run, by the baselines: on two feet gravity compensation alone (6.11) and the
/// balancer with the plain gains (6.6), on one foot the plain gains (which get onto the foot
/// as the balancer does). The claim is the ratio to each baseline. `ctx.quick`: two feet,
/// forward, to 20 N.
fn push_recovery(r: &mut Report, ctx: &Ctx, cfg: &BalancingConfig) -> Result<()> {
    use controllers::gravity_comp::GravityCompConfig;
    let out = ctx.out;
    let resolution = if ctx.quick { 20.0 } else { 5.0 };
    // On two feet, pushed at 1 s of 3; on the left foot (the one-foot scenario's shift and
    // lift, arms still), pushed at 8 s of 10, when the right foot has been up for 1.8 s.
    let onto_one_foot = |c: BalancingConfig| {
        let mut c = one_foot_config(c);
        c.posture_moves.retain(|m| !m.joint.contains("shoulder") && !m.joint.contains("elbow"));
        c
    };
    let plain = BalancingConfig { feet: cfg.feet.clone(), ..BalancingConfig::plain() };
    let two_feet: Vec<(&str, BalancingConfig, RunController)> = vec![
        ("balancer", cfg.clone(), RunController::Balancer),
        ("gravity_compensation", cfg.clone(), RunController::GravityCompensation(GravityCompConfig::default())),
        ("plain_gains", plain.clone(), RunController::Balancer),
    ];
    let one_foot: Vec<(&str, BalancingConfig, RunController)> = vec![
        ("balancer", onto_one_foot(cfg.clone()), RunController::Balancer),
        ("plain_gains", onto_one_foot(plain), RunController::Balancer),
    ];
    let mut supports = vec![("two feet", "", two_feet, 1.0, 3.0), ("one foot", "one_foot_", one_foot, 8.0, 10.0)];
    let mut dirs = vec![("forward", 0usize), ("sideways", 1usize)];
    if ctx.quick {
        supports.truncate(1);
        dirs.truncate(1);
    }
    r.info(
        "how pushes are found",
        format!(
            "0.1 s at the chest; bisection to {resolution:.0} N from doubling steps of 20 N (cap 640 N); survived: upright 0.5 s after the run and the feet in contact slid and rose < 5 mm; the same simulator and seed for every controller"
        ),
    );
    for (support, prefix, controllers, at, duration) in supports {
        for &(dir, axis) in &dirs {
            let mut found = Vec::new();
            for (who, c, driver) in &controllers {
                let trial = |f: f64| -> Result<PushTrial> {
                    let mut force = [0.0; 3];
                    // iCub's root frame has x backwards: forward is −x.
                    force[axis] = if axis == 0 { -f } else { f };
                    let push = [Push { at, force, duration: 0.1 }];
                    let name = format!("push-recovery {support} {dir} {who} {f:.0} N");
                    let o =
                        run_driving(ctx, &name, (c.clone(), driver.clone()), None, ctx.sim(false), duration, &push)?;
                    let unmoved = ctx.remote.is_some()
                        || o.log.samples.iter().all(|x| {
                            let judged = if prefix.is_empty() { &x.feet[..] } else { &x.feet[..1.min(x.feet.len())] };
                            judged.iter().all(|f| f.slip.unwrap_or(1.0) < 0.005 && f.lift.unwrap_or(1.0) < 0.005)
                        });
                    Ok(PushTrial { survived: o.metrics.upright && unmoved, outcome: o })
                };
                let PushSearch { largest: (best, best_run), smallest_failed: (worst, worst_run) } =
                    largest_push(resolution, 640.0, trial)?;
                let key = format!("{prefix}{dir}_{who}_largest_push_n");
                r.num(&key, best);
                if *who == "balancer" {
                    // The CoM and CoPs through the largest push survived and the smallest not.
                    for o in [best_run, worst_run].into_iter().flatten() {
                        write(r, out, &o)?;
                    }
                }
                found.push((*who, best, worst));
            }
            let (_, ours, ours_fail) = found[0];
            let fail = |w: Option<f64>| w.map_or("none up to 640 N".to_string(), |w| format!("{w:.0} N"));
            r.info(
                format!("{dir} pushes, {support}: the largest survived by each controller"),
                found
                    .iter()
                    .map(|(who, b, w)| format!("{who} {b:.0} N ({:.1} N s; first not survived {})", b * 0.1, fail(*w)))
                    .collect::<Vec<_>>()
                    .join("; "),
            );
            for &(who, base, _) in &found[1..] {
                let ours_text = format!(
                    "the balancer {ours:.0} N ({:.1} N s; not {}), {who} {base:.0} N",
                    ours * 0.1,
                    fail(ours_fail)
                );
                let what = format!("{dir} pushes, {support}: the balancer survives larger pushes than {who}");
                if base > 0.0 {
                    r.claim_against(
                        crate::report::CheckedAgainst::Baseline,
                        format!("(ours: the thesis reports no pushes) {what}"),
                        format!(
                            "{ours_text}: ratio {:.2} (more: > 1, beyond the {resolution:.0} N resolution)",
                            ours / base
                        ),
                        ours > base + resolution / 2.0,
                    );
                } else {
                    // No ratio to a baseline that survives no push: the figures, no verdict.
                    r.info(format!("{what} (no ratio)"), format!("{ours_text}: {who} survives no push"));
                }
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The scenarios' controller configurations as TOML files (`controllers/wbc/configs/`),
    /// for `wbc demo --config` and for users: each file equals what its scenario runs.
    #[test]
    fn the_config_files_are_the_scenarios_configurations() {
        let files = [
            (
                "two-feet-sinusoid.toml",
                include_str!("../../configs/two-feet-sinusoid.toml"),
                sinusoid(BalancingConfig::default()),
            ),
            ("one-foot.toml", include_str!("../../configs/one-foot.toml"), one_foot_config(BalancingConfig::default())),
        ];
        for (name, text, want) in files {
            let got: BalancingConfig = toml::from_str(text).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(got, want, "{name}: regenerate it with `toml::to_string` of the scenario's configuration");
        }
    }
}
