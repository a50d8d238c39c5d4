//! The thesis's balancing scenarios (`wbc scenario NAME`), each printing the thesis's claim
//! beside our number. Each runs in-process in lockstep on the simulated iCub (deterministic:
//! CI checks the metrics against stored values), and in three variants: `model-error` (the
//! default: the simulated robot is its URDF with seeded 5 % errors, so the controller's model
//! is wrong), `noise` (the same with ten times the F/T sensors' and the IMU's noise) and
//! `delay` (the same with the torques reaching the robot one robot tick, 1 ms, late).

use anyhow::{bail, Result};
use controllers::balancing::{BalancingConfig, ForceChoice, LoadTransfer};
use devices::whole_body::{WholeBody, WholeBodyConfig};
use sim_device::SimRobot;
use wbi::WholeBodyRobot;

pub use super::runs::{
    one_foot_config, run, run_driving, run_full, sim_config, variant_name, with_friction, write, Ctx, Outcome, Remote,
    Variant, ONE_FOOT_HANDOVER,
};
use crate::report::metrics::{edge_distance, real_patches, slope};
use crate::report::{FootSample, Metrics, Report};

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

/// The two-feet CoM sinusoid of §8.1.2: y, 0.05 m, 0.3 Hz.
pub fn sinusoid(cfg: BalancingConfig) -> BalancingConfig {
    BalancingConfig { com_amplitude: [0.0, 0.05, 0.0], com_frequency: 0.3, ..cfg }
}

/// The two-feet sinusoid's verdicts from a run's metrics (`controllers/wbc/tests/claims.rs`
/// decides each on a run where it holds and one where it does not).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TwoFeetVerdicts {
    /// Standing, the CoM's RMS tracking error under 5 mm (measured 1.3 mm).
    pub com_tracks: bool,
    /// Every CoP (true in-process, measured over the network) inside its foot.
    pub cops_inside: bool,
    /// The momentum error's late RMS at most [`crate::report::metrics::MOMENTUM_BOUNDED_RATIO`]
    /// times its early one.
    pub momentum_bounded: bool,
    /// The soles slid and rose less than 2 mm (measured 0.38 mm); `None` without ground truth.
    pub feet_still: Option<bool>,
}

/// [`TwoFeetVerdicts`] of `m`.
pub fn two_feet_verdicts(m: &Metrics) -> TwoFeetVerdicts {
    TwoFeetVerdicts {
        com_tracks: m.upright && m.com_rms < 0.005,
        cops_inside: m.cop_margin_true.unwrap_or(m.cop_margin_measured) > 0.0,
        momentum_bounded: m.momentum_error_growth <= crate::report::metrics::MOMENTUM_BOUNDED_RATIO,
        feet_still: m.foot_slip.map(|slip| slip < 0.002 && m.foot_lift.unwrap_or(1.0) < 0.002),
    }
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
                two_feet_verdicts(m).com_tracks,
            );
            r.claim(
                "the CoPs stay inside the feet",
                format!(
                    "closest {} CoP {} from an edge (desired {})",
                    if m.cop_margin_true.is_some() { "true" } else { "measured" },
                    mm(m.cop_margin_true.unwrap_or(m.cop_margin_measured)),
                    mm(m.cop_margin_desired)
                ),
                two_feet_verdicts(m).cops_inside,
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
                two_feet_verdicts(m).momentum_bounded,
            );
            // Slip and lift need the simulator's ground truth: not over the network.
            if let Some(still) = two_feet_verdicts(m).feet_still {
                r.claim(
                    "no foot slips or lifts",
                    format!(
                        "soles slid {} and rose {} at most",
                        mm(m.foot_slip.unwrap_or(f64::NAN)),
                        mm(m.foot_lift.unwrap_or(f64::NAN))
                    ),
                    still,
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
                                load_transfer: Default::default(),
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
            super::bolted::report(&mut r, 20.0)?
        }
        "force-choice" => force_choice(&mut r, ctx)?,
        "push-recovery" => super::pushes::push_recovery(&mut r, ctx, &default)?,
        "four-bar" => super::four_bar::report(&mut r.numbers, &mut r.claims),
        "one-foot" => one_foot(&mut r, ctx, &default)?,
        "hand-reach" => hand_reach(&mut r, ctx, &default)?,
        other => bail!("no scenario {other}; the scenarios: {}", NAMES.join(", ")),
    }
    Ok(r)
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
    // The weight shift's path under (iii) and a robot to configure controllers on, for the
    // static sensitivity below.
    let mut path: Option<(Vec<(f64, wbi::dynamics::State)>, WholeBody)> = None;
    let mut choices = Vec::new();
    // Per choice, the right foot's measured CoP (F/T, y in its contact frame) against the CoM's
    // y, by tick time, where that foot carries more than 20 N.
    let mut measured: Vec<std::collections::BTreeMap<u64, (f64, f64)>> = Vec::new();
    for (label, cfg) in [
        ("min-wrench", shift(ForceChoice::MinWrenchNorm, false)),
        ("min-torque-unconstrained", shift(ForceChoice::MinTorqueNorm, false)),
        ("min-torque-qp", shift(ForceChoice::MinTorqueNorm, true)),
    ] {
        let cfg_margin = cfg.cop_margin;
        choices.push(cfg.clone());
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
        if label == "min-torque-qp" {
            let upright = o.metrics.upright_time;
            let states = o.log.configurations.iter().filter(|(t, _)| *t <= upright).cloned().collect();
            path = Some((states, o.robot));
        }
    }
    if let Some((states, mut robot)) = path {
        static_sensitivity(r, &mut robot, &states, [&choices[0], &choices[2]])?;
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

/// Ch. 9's contact switch by the thesis's method, as we read it: the exact (6.24) (the least
/// joint torques, no regularization, no CoP weighting) and a smoothing coefficient in the
/// contact Jacobians (`transfer`: [`LoadTransfer::JacobianSmoothing`] or its command-only
/// variant); the rest as `base`.
pub fn one_foot_thesis(base: BalancingConfig, transfer: LoadTransfer) -> BalancingConfig {
    let mut cfg = one_foot_config(base);
    cfg.force_choice = ForceChoice::MinTorqueNorm;
    cfg.torque_norm_regularization = 0.0;
    cfg.cop_weighting = false;
    if let Some(fl) = cfg.foot_lift.as_mut() {
        fl.load_transfer = transfer;
    }
    cfg
}

/// What one contact-switch run measured.
struct SwitchRun {
    /// The right foot's planned normal force on the last tick before it left the set (N).
    right_at_switch: f64,
    /// The left foot's largest tick-to-tick change of planned normal force, 3.4-5.3 s (N).
    jump: f64,
    /// The closest planned CoP to an edge over the transfer (m).
    transfer_cop_margin: f64,
    /// RMS of ‖τ‖ over the transfer and on one foot (N m).
    torque_rms: (f64, f64),
    /// When it fell (s), if it did.
    fell: Option<f64>,
}

/// Our addition to §7.4: the static CoP sensitivity of (7.5)-(7.7) on the model, along the
/// constrained motion the weight shift took under (iii): at each configuration, at rest with
/// every task met, the static wrenches each choice gives (`MomentumBalancing::static_wrenches`);
/// the right foot's static CoP (7.6) regressed on the CoM's y (ξ of (7.7) taken along the path,
/// measured by the CoM's y), over the configurations where both choices load it with more
/// than 20 N.
fn static_sensitivity(
    r: &mut Report,
    robot: &mut WholeBody,
    states: &[(f64, wbi::dynamics::State)],
    [wrench, torque]: [&BalancingConfig; 2],
) -> Result<()> {
    use controllers::balancing::MomentumBalancing;
    use controllers::contact::centre_of_pressure;
    use controllers::Controller;
    use wbi::WholeBodyModel;
    let mut rm = wbi::RobotModel::new(robot.model().clone());
    let mut ctl = [MomentumBalancing::new(wrench.clone()), MomentumBalancing::new(torque.clone())];
    for c in &mut ctl {
        c.configure(robot)?;
    }
    let (mut com_y, mut cop) = (Vec::new(), [Vec::new(), Vec::new()]);
    let mut newton = 0.0f64;
    let weight = rm.model().total_mass() * rm.model().gravity.norm();
    for (_, st) in states {
        rm.set_state(st)?;
        let mut y = [f64::NAN; 2];
        for (k, c) in ctl.iter_mut().enumerate() {
            let f = c.static_wrenches(st)?.to_vec();
            // Newton: the static wrenches carry the weight (world z of the contact forces).
            let fz: f64 = f.iter().zip(c.contact_poses()).map(|(w, p)| (p.rot * w.fixed_rows::<3>(0)).z).sum();
            newton = newton.max((fz - weight).abs() / weight);
            if f[1][2] > 20.0 {
                y[k] = centre_of_pressure(&f[1]).map_or(f64::NAN, |c| c.1);
            }
        }
        if y.iter().all(|v| v.is_finite()) {
            com_y.push(rm.com()?.y);
            cop[0].push(y[0]);
            cop[1].push(y[1]);
        }
    }
    let (eta_i, eta_iii) = (slope(&com_y, &cop[0]), slope(&com_y, &cop[1]));
    r.num("min-wrench_static_cop_sensitivity", eta_i);
    r.num("min-torque-qp_static_cop_sensitivity", eta_iii);
    r.num("static_configurations", com_y.len() as f64);
    r.num("static_weight_residual", newton);
    r.claim(
        "§7.3: (i) the least wrench norm has the greater static CoP sensitivity (7.7) than (iii) the least torque norm (ours: (7.5)-(7.7) on the iCub model along the weight shift; the thesis computes them on the four-bar)",
        format!(
            "the right foot's static CoP (7.6) moves {eta_i:.3} m per m of CoM under (i) and {eta_iii:.3} under (iii), at the {} configurations of (iii)'s run where both load it with more than 20 N (of {}); the static wrenches carry the weight to {newton:.1e} relative",
            com_y.len(),
            states.len()
        ),
        com_y.len() >= 50 && eta_i.abs() > eta_iii.abs(),
    );
    Ok(())
}

fn one_foot(r: &mut Report, ctx: &Ctx, base: &BalancingConfig) -> Result<()> {
    r.info(
        "what the runs differ in",
        "the switch's two strategies, as ch. 9 names them: the force choice and the load transfer. Ours: the CoP-weighted least wrench norm, the leaving foot's weights rising as 1/c² (LoadTransfer::Weighted). The thesis's, as we read it (it gives no formula): the exact (6.24) with a smoothing coefficient c on the leaving foot's contact-Jacobian rows and the blend c f_all + (1 − c) f_rest, the coefficient also in the map (6.24) minimizes (JacobianSmoothing) or in the torques sent only (JacobianSmoothingCommandOnly). All: c falls 1 → 0 along a quintic over 3.5-5 s; the same gains, CoM shift and moves",
    );
    let runs = [
        ("", "ours", one_foot_config(base.clone())),
        (
            "thesis_",
            "the thesis's (6.24) and smoothing",
            one_foot_thesis(base.clone(), LoadTransfer::JacobianSmoothing),
        ),
        (
            "thesis_command_only_",
            "(6.24), smoothing in the torques sent only",
            one_foot_thesis(base.clone(), LoadTransfer::JacobianSmoothingCommandOnly),
        ),
    ];
    let mut rows = Vec::new();
    for (prefix, method, cfg) in runs {
        let x = one_foot_run(r, ctx, prefix, method, cfg)?;
        rows.push(format!(
            "{method}: right foot's planned load at the switch {:.2} N, left foot's largest planned-load step {:.1} N/tick, closest planned CoP to an edge {}, ‖τ‖ RMS {:.1} N m over the transfer and {:.1} on one foot, {}",
            x.right_at_switch,
            x.jump,
            mm(x.transfer_cop_margin),
            x.torque_rms.0,
            x.torque_rms.1,
            x.fell.map(|t| format!("fell at {t:.2} s")).unwrap_or_else(|| "stood".into())
        ));
    }
    r.info("the switch compared, over the transfer (3.5-5 s) and after", rows.join("; "));
    Ok(())
}

/// One run of the one-foot scenario with `cfg`: its numbers under `prefix`, its two claims
/// labelled with `method`.
fn one_foot_run(r: &mut Report, ctx: &Ctx, prefix: &str, method: &str, cfg: BalancingConfig) -> Result<SwitchRun> {
    let title =
        if prefix.is_empty() { "one-foot".to_string() } else { format!("one-foot {}", prefix.trim_end_matches('_')) };
    let o = run(ctx, &title, cfg, ctx.sim(false), 12.0, &[])?;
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
        .filter(|p| p[0].t > 3.4 && p[1].t < 5.3f64.min(m.upright_time))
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
    // The planned CoPs over the transfer, of feet carrying more than 1 N.
    let transfer_cop_margin = s
        .iter()
        .filter(|x| x.t >= 3.5 && x.t < 5.0)
        .flat_map(|x| {
            x.feet.iter().zip(&patches).filter(|(f, _)| f.fz > 1.0).filter_map(|(f, p)| Some(edge_distance(p, f.cop?)))
        })
        .fold(f64::INFINITY, f64::min);
    let rms = |from: f64, to: f64| {
        let v: Vec<f64> =
            s.iter().filter(|x| x.t >= from && x.t < to.min(m.upright_time)).map(|x| x.torque_norm).collect();
        if v.is_empty() {
            return f64::NAN;
        }
        (v.iter().map(|t| t * t).sum::<f64>() / v.len() as f64).sqrt()
    };
    let torque_rms = (rms(3.5, 5.0), rms(5.0, 12.0));
    let key = |k: &str| format!("{prefix}{k}");
    r.num(&key("com_rms"), m.com_rms);
    r.num(&key("stance_slip"), slip);
    r.num(&key("stance_lift"), lift);
    r.num(&key("swing_rise"), rise);
    r.num(&key("switch_force_jump"), jump);
    r.num(&key("right_fz_at_switch"), right_at_switch);
    r.num(&key("stance_cop_margin_true"), margin);
    r.num(&key("transfer_cop_margin_planned"), transfer_cop_margin);
    r.num(&key("transfer_torque_rms"), torque_rms.0);
    r.num(&key("one_foot_torque_rms"), torque_rms.1);
    r.num(&key("upright"), m.upright as u8 as f64);
    r.claim(
        format!("ch. 9: the weight shifts to one foot and the contact switches with a smooth load transfer ({method})"),
        format!(
            "the right foot's planned load was {right_at_switch:.2} N when it left the contact set; the left foot's planned load jumped by at most {jump:.1} N per tick across the switch (smooth: under 6 N and 20 N)"
        ),
        right_at_switch < 6.0 && jump < 20.0,
    );
    r.claim(
        format!("ch. 9: the robot balances on one foot while the arms move ({method})"),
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
    Ok(SwitchRun {
        right_at_switch,
        jump,
        transfer_cop_margin,
        torque_rms,
        fell: (!m.upright).then_some(m.upright_time + 0.5),
    })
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
        let holds = hand_reach_verdict(m.upright, worst, m.foot_slip);
        let ours = format!(
            "at 6 s: {}; CoM RMS error {}; soles slid {}; {}",
            text.join(", "),
            mm(m.com_rms),
            m.foot_slip.map(mm).unwrap_or_else(|| "(not measured over the network)".into()),
            if m.upright { "stood".to_string() } else { format!("fell at {:.2} s", m.upright_time + 0.5) }
        );
        if integral == AngularIntegral::Approximated {
            r.claim(
                "§6.1.2.3: hand tasks through inverse kinematics feeding the postural references, while balancing ((8.5)'s momentum integral)",
                format!("{ours} (reached: within 1 cm, standing, soles slid under 2 mm)"),
                holds,
            );
        } else {
            r.info(
                "(ours) the same with the momentum integral summed",
                format!("{ours}; the claim's criterion here: {}", if holds { "holds" } else { "fails" }),
            );
        }
        write(r, ctx.out, &o)?;
    }
    Ok(())
}

/// Whether the hands reached their targets while balancing: standing, both within 1 cm
/// (measured 0.5 and 0.6 cm), the soles slid under 2 mm (where measured).
pub fn hand_reach_verdict(upright: bool, worst_hand_error: f64, foot_slip: Option<f64>) -> bool {
    upright && worst_hand_error < 0.01 && foot_slip.is_none_or(|v| v < 0.002)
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
