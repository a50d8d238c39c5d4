//! `wbc demo`: the simulated iCub served by a `robot-interface` child process (as iCub users
//! know it, `/icubSim/...`, on a private name server), balanced from this process over TCP as
//! any remote controller would, then the same controller on the simulator in this process,
//! where the ground truth shows whether the feet slid.

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Instant;

use anyhow::{Context, Result};
use controllers::balancing::BalancingConfig;
use controllers::RunStats;
use devices::whole_body::Barrier;
use wbi::WholeBodyRobot;

use crate::experiments::balance::{run_balancing, RunSpec};
use crate::experiments::scenarios::with_friction;
use crate::report::files::write_outputs;
use crate::report::metrics::real_patches;
use crate::report::Log;
use crate::report::{metrics, Metrics, COMMIT};
use crate::robots::{remote_icub, ServedRobot};

/// What the demo runs.
#[derive(Clone, Debug)]
pub struct DemoSpec {
    /// The controller (e.g. the §8.1.2 sinusoid of `experiments::scenarios::sinusoid`).
    pub config: BalancingConfig,
    /// Simulated seconds.
    pub duration: f64,
    /// The lockstep barrier over TCP.
    pub barrier: Barrier,
    /// Run the in-process baseline too.
    pub baseline: bool,
    /// Where the logs, plots and metrics go.
    pub out: PathBuf,
    /// Print a line of metrics each simulated second, and what starts.
    pub progress: bool,
    /// Show the run over TCP in `wbc view` at this address: the run waits (a minute at most)
    /// for a page, goes at the wall clock's pace, and the robot stays served (and shown) after
    /// it until SIGINT/SIGTERM.
    pub view: Option<std::net::SocketAddr>,
}

/// One of the demo's runs.
#[derive(Clone, Debug, serde::Serialize)]
pub struct DemoRun {
    /// Which.
    pub run: String,
    /// The loop's figures.
    pub stats: RunStats,
    /// The run's metrics.
    pub metrics: Metrics,
    /// The files written.
    pub outputs: Vec<PathBuf>,
    /// What stopped the run early, if anything.
    pub error: Option<String>,
}

/// What `--view` keeps after the runs: the view and the served robot it shows, until dropped.
pub struct Watched {
    /// The view.
    pub view: crate::view::View,
    _served: ServedRobot,
}

/// Both runs.
#[derive(Clone, Debug, serde::Serialize)]
pub struct DemoReport {
    /// Over TCP, from another process.
    pub over_tcp: DemoRun,
    /// In this process, with the simulator's ground truth.
    pub in_process: Option<DemoRun>,
    /// Whether the two runs' logs are bit-identical in everything the controller read and
    /// computed ([`same_controller_bits`]): every reading a tick's state gives over TCP comes
    /// from that tick, as in-process.
    pub identical: Option<bool>,
    /// Where they differ: the first control tick (sample) that does.
    pub first_difference: Option<usize>,
    /// The commit.
    pub commit: &'static str,
}

impl DemoReport {
    /// Whether the robot stood through every run.
    pub fn upright(&self) -> bool {
        self.over_tcp.metrics.upright && self.in_process.as_ref().is_none_or(|r| r.metrics.upright)
    }
}

/// Whether two runs' logs agree to the bit, sample by sample, in everything the controller
/// read and computed: time, CoM and its reference, momentum and posture errors, torques,
/// QP relaxation, and per foot the planned and measured forces and CoPs. The simulator's
/// ground truth (true forces, slip, lift, base height), which only an in-process run logs,
/// is left out.
pub fn same_controller_bits(a: &Log, b: &Log) -> bool {
    first_difference(a, b).is_none()
}

/// The first sample at which two runs' logs differ in what [`same_controller_bits`]
/// compares (a missing sample is a difference), or `None`.
pub fn first_difference(a: &Log, b: &Log) -> Option<usize> {
    let bits = |x: f64| x.to_bits();
    let cop = |c: Option<(f64, f64)>| c.map(|(x, y)| (bits(x), bits(y)));
    let same = |x: &crate::report::Sample, y: &crate::report::Sample| {
        bits(x.t) == bits(y.t)
            && x.com.map(bits) == y.com.map(bits)
            && x.com_ref.map(bits) == y.com_ref.map(bits)
            && bits(x.momentum_error) == bits(y.momentum_error)
            && bits(x.posture_error) == bits(y.posture_error)
            && bits(x.torque_norm) == bits(y.torque_norm)
            && bits(x.torque_max) == bits(y.torque_max)
            && x.relaxed == y.relaxed
            && x.feet.len() == y.feet.len()
            && x.feet.iter().zip(&y.feet).all(|(f, g)| {
                bits(f.fz) == bits(g.fz)
                    && cop(f.cop) == cop(g.cop)
                    && bits(f.fz_measured) == bits(g.fz_measured)
                    && cop(f.cop_measured) == cop(g.cop_measured)
            })
    };
    match a.samples.iter().zip(&b.samples).position(|(x, y)| !same(x, y)) {
        Some(k) => Some(k),
        None if a.samples.len() != b.samples.len() => Some(a.samples.len().min(b.samples.len())),
        None => None,
    }
}

/// Runs the demo; `exe` is the `wbc` executable (it serves the robot with `wbc serve`).
pub fn run_demo(exe: &Path, spec: &DemoSpec) -> Result<(DemoReport, Option<Watched>)> {
    crate::robots::ensure_model()?;
    let cfg = &spec.config;
    let sim = with_friction(sim_device::SimConfig::default(), cfg);
    let run_spec = |name: &str, progress: bool| RunSpec {
        pace: false,
        telemetry: None,
        name: name.into(),
        config: cfg.clone(),
        controller: Default::default(),
        duration: spec.duration,
        ticks: 10,
        delay: 0,
        pushes: &[],
        push_via: None,
        handover: None,
        meta: serde_json::json!({ "seed": sim.estimator.model_error.seed, "sim": sim }),
        progress,
    };
    let t0 = Instant::now();
    let served = ServedRobot::start(exe, |t| t, Stdio::null())?;
    if spec.progress {
        println!(
            "robot-interface (pid {}) serves the simulated iCub on /icubSim/... (up in {:.2} s); connecting over TCP",
            served.process.0.id(),
            t0.elapsed().as_secs_f64()
        );
    }
    // The run's CoM, reference and errors, live, for the view (and `yarp read`).
    let telemetry = devices::telemetry::TelemetryWriter::open(&served.net, devices::telemetry::DEFAULT_PORT)?;
    let view = match spec.view {
        Some(bind) => {
            let v = crate::view::start(&served.net, &crate::view::ViewConfig { bind, ..Default::default() })?;
            println!("wbc view: {} (the run starts when a page connects, in a minute at most)", v.url());
            let t = Instant::now();
            while v.pages() == 0 && t.elapsed() < std::time::Duration::from_secs(60) {
                std::thread::sleep(std::time::Duration::from_millis(50));
            }
            Some(v)
        }
        None => None,
    };
    let mut wb = remote_icub(&served.net, "/icubSim", "/wbc")?;
    wb.use_remote_clock_with(&served.net, "/clock/rpc", "/wbc/clock:o", spec.barrier)?;
    if spec.progress {
        let what = if cfg.foot_lift.is_some() || cfg.com_shift.is_some() || !cfg.hand_tasks.is_empty() {
            "the configured shift, contact switch and moves".to_string()
        } else {
            format!(
                "{} CoM sinusoid (y, {:.2} m, {} Hz)",
                if cfg.feet.len() > 1 { "two-feet" } else { "one-foot" },
                cfg.com_amplitude[1],
                cfg.com_frequency
            )
        };
        println!("balancing at 100 Hz over the 1 kHz firmware, {what}, {} s in lockstep:", spec.duration);
    }
    let tcp = RunSpec { pace: view.is_some(), telemetry: Some(&telemetry), ..run_spec("demo-over-tcp", spec.progress) };
    let (stats, log, err) = run_balancing(&mut wb, &tcp, false)?;
    let model = wb.model().clone();
    drop(wb);
    // Watched: the robot stays served where the run left it.
    let kept = view.map(|v| (v, served));
    let patches = real_patches(&model, &cfg.feet)?;
    let m = metrics(&log, &patches, err.is_none() && stats.robot_time + 0.05 >= spec.duration);
    let outputs = write_outputs(&spec.out, &log, &m, &model)?;
    let over_tcp = DemoRun { run: "over TCP, another process".into(), stats, metrics: m, outputs, error: err };
    let (in_process, identical) = if spec.baseline {
        // Read as the run over TCP reads (the wire's rounding of stamps and degrees), so that
        // the two can agree to the bit.
        let wire = devices::whole_body::WholeBodyConfig { wire_rounding: true, ..Default::default() };
        let mut local = sim_device::whole_body::whole_body_with(sim_device::SimRobot::new(sim.clone())?, wire)?;
        let (bstats, blog, berr) = run_balancing(&mut local, &run_spec("demo-in-process", false), true)?;
        let bm = metrics(&blog, &patches, berr.is_none());
        let boutputs = write_outputs(&spec.out, &blog, &bm, &model)?;
        let first = first_difference(&log, &blog);
        let run = DemoRun {
            run: "in-process baseline (with the simulator's ground truth)".into(),
            stats: bstats,
            metrics: bm,
            outputs: boutputs,
            error: berr,
        };
        (Some(run), Some(first))
    } else {
        (None, None)
    };
    let report = DemoReport {
        over_tcp,
        in_process,
        identical: identical.map(|f| f.is_none()),
        first_difference: identical.flatten(),
        commit: COMMIT,
    };
    Ok((report, kept.map(|(view, served)| Watched { view, _served: served })))
}

/// A balancing configuration from TOML; an unknown or ill-typed key is an error naming it.
pub fn load_balancing_config(path: &Path) -> Result<BalancingConfig> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    toml::from_str(&text).with_context(|| format!("{}", path.display()))
}

/// Prints one run: a JSON object, or its lines of figures.
pub fn print_run(r: &DemoRun, json: bool) {
    if json {
        println!(
            "{}",
            serde_json::json!({ "run": r.run, "stats": r.stats, "metrics": r.metrics, "outputs": r.outputs, "error": r.error, "commit": COMMIT })
        );
        return;
    }
    let (s, m) = (&r.stats, &r.metrics);
    println!(
        "{}: {} control ticks ({:.2} s simulated) in {:.2} s wall; loop p50 {:.0} µs, p99 {:.0} µs",
        r.run, s.ticks, s.robot_time, s.wall_time, s.loop_p50_us, s.loop_p99_us
    );
    println!(
        "  CoM tracking RMS {:.2} mm (worst {:.2}); closest desired CoP {:.1} mm from an edge (measured {:.1}{}); \
         worst ‖H − H_r‖ {:.3}; ‖q − q_r‖ up to {:.3} rad (trend {:+.4} rad/s); max |τ| {:.1} N m; QP relaxed on {} ticks; {}",
        m.com_rms * 1e3,
        m.com_worst * 1e3,
        m.cop_margin_desired * 1e3,
        m.cop_margin_measured * 1e3,
        m.cop_margin_true.map(|v| format!(", true {:.1}", v * 1e3)).unwrap_or_default(),
        m.momentum_error_worst,
        m.posture_worst,
        m.posture_growth,
        m.torque_max,
        m.relaxed_ticks,
        if m.upright { "stood" } else { "did NOT stand" }
    );
    if let (Some(s), Some(l)) = (m.foot_slip, m.foot_lift) {
        println!("  ground truth: the soles slid {:.2} mm and rose {:.2} mm at most", s * 1e3, l * 1e3);
    }
    if let Some(e) = &r.error {
        println!("  the run stopped: {e}");
    }
}

/// Prints both runs and how they compare.
pub fn print_report(r: &DemoReport, json: bool) {
    print_run(&r.over_tcp, json);
    if let Some(b) = &r.in_process {
        print_run(b, json);
        if !json {
            println!(
                "over TCP / in-process: {:.2} of the control ticks per second; the two runs' logs are {}",
                r.over_tcp.stats.ticks_per_second / b.stats.ticks_per_second.max(1e-9),
                match (r.identical, r.first_difference) {
                    (Some(true), _) => "bit-identical".to_string(),
                    (_, Some(k)) => format!("different from control tick {k} on"),
                    _ => "different".to_string(),
                }
            );
        }
    }
    if !json {
        for f in &r.over_tcp.outputs {
            println!("wrote {}", f.display());
        }
    }
}
