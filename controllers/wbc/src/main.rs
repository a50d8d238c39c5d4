//! `wbc`: runs whole-body controllers on a robot through the Whole-Body Interface, in-process
//! or over the network, and the end-to-end demo.
//!
//! `wbc demo` starts a name server, the simulated iCub's `robot-interface` as a child
//! process (this same executable, `wbc serve`, so that one `cargo run` builds and runs both)
//! and balances the robot from this process over TCP as any remote controller would:
//! momentum-based balancing at 100 Hz over the 1 kHz firmware, in lockstep, on the two-feet
//! CoM sinusoid of thesis §8.1.2. It prints metrics while it runs and at the end, writes the
//! log and the plots, then runs the same controller in-process (where the simulator's ground
//! truth is at hand: the feet's slip, the true CoPs) as the baseline.
//!
//! `wbc scenario NAME` runs one of the thesis's scenarios (`scenarios`).

mod adaptive;
mod balance;
mod four_bar;
mod poc;
mod scenarios;

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use controllers::balancing::BalancingConfig;
use controllers::gravity_comp::{GravityCompConfig, GravityCompensation};
use controllers::{run, RunStats, Timing};
use devices::nwc::{RemoteControlBoard, RemoteParams};
use devices::wholebody::{Barrier, WholeBody, WholeBodyConfig};
use nalgebra::DVector;
use sim_device::{SimConfig, SimRobot};
use wbi::{WholeBodyRobot, WholeBodyStates};
use yarp_lite::name::NameServer;
use yarp_lite::Network;

/// Whole-body controllers on the iCub, local or remote.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// The simulated iCub in a robot-interface process, balanced from this process over TCP
    /// in lockstep (momentum-based balancing at 100 Hz, the two-feet CoM sinusoid); prints its
    /// metrics, writes the log and plots (--json: one object per run).
    Demo {
        /// Simulated seconds.
        #[arg(long, default_value_t = 10.0)]
        duration: f64,
        /// Print one JSON object per run.
        #[arg(long)]
        json: bool,
        /// Skip the in-process baseline run.
        #[arg(long)]
        no_baseline: bool,
        /// The lockstep barrier: `exchange` (one stepWithCommands round trip per tick) or
        /// `streams` (YARP's standard ports: stream, flush, stepSimulationAndWait, read).
        #[arg(long, default_value = "exchange", value_parser = parse_barrier)]
        barrier: Barrier,
        /// The balancing gains: `lemma81` (Lemma 8.1's: the angular integral and the projected
        /// postural gains, the default), `integral` (the angular integral with diagonal
        /// postural gains) or `plain` (neither: the §8.1.2 divergence probe).
        #[arg(long, value_enum, default_value_t = Gains::Lemma81)]
        gains: Gains,
        /// A TOML file of `controllers::balancing::BalancingConfig`, run as it is: its gains,
        /// CoM reference, contact switch and moves (replaces --gains and the sinusoid; e.g.
        /// `controllers/wbc/configs/one-foot.toml` with `--duration 12`).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Where the log (CSV), the plots (SVG) and the metrics (JSON) go.
        #[arg(long, default_value = "wbc-out/demo")]
        out: PathBuf,
        /// Gravity compensation instead (the M4 demo).
        #[arg(long)]
        gravity_comp: bool,
    },
    /// One of the thesis's scenarios, in-process in lockstep: two-feet-sinusoid,
    /// zero-dynamics-unstable, zero-dynamics-stable, force-choice, one-foot, push-recovery,
    /// four-bar (or `all`). Prints the thesis's claims beside our numbers.
    Scenario {
        /// The scenario.
        name: String,
        /// The variant.
        #[arg(long, value_enum, default_value_t = scenarios::Variant::ModelError)]
        variant: scenarios::Variant,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
        /// Where the logs, plots and metrics go.
        #[arg(long, default_value = "wbc-out")]
        out: PathBuf,
        /// A TOML file of `controllers::balancing::BalancingConfig` replacing the default
        /// controller of two-feet-sinusoid and push-recovery.
        #[arg(long)]
        config: Option<PathBuf>,
        /// The seed of the simulated robot's model error and of its sensor noise (default:
        /// the simulator's, 7 and 1).
        #[arg(long)]
        seed: Option<u64>,
        /// Against a robot-interface already running (found through the name server of
        /// yarp.conf), resetting its simulation before each run, instead of in-process.
        #[arg(long)]
        remote: bool,
        /// The remote robot's port prefix.
        #[arg(long, default_value = "/icubSim")]
        robot: String,
    },
    /// Thesis §4.3's simulations of collocated adaptive control, with the laws as written:
    /// fig4.2 (and its variants: -unsaturated, -hanging, -1khz), fig4.3-pid,
    /// fig4.3-law4.7-printed, fig4.3-law4.7-cutoff, sec4.3.2 (the iCub leg), or `all` (the
    /// default). Prints the thesis's claims beside our numbers; writes CSV, SVG and JSON.
    Adaptive {
        /// The run, or `all`.
        #[arg(default_value = "all")]
        name: String,
        /// Print one JSON object per run.
        #[arg(long)]
        json: bool,
        /// Where the logs, plots and metrics go.
        #[arg(long, default_value = "wbc-out/adaptive")]
        out: PathBuf,
        /// Simulated seconds instead of the thesis's (20 s for §4.3.1, 80 s for §4.3.2).
        #[arg(long)]
        duration: Option<f64>,
    },
    /// Thesis §5.5 on the iCub's upper body (torso 3 + arms 4 + 4, fixed base): Table 5.2
    /// (weighted against prioritized optimal control), Table 5.3 (POC against HDDP on Tests
    /// 1-3) and the cost of an iteration against N, the thesis's numbers beside ours.
    Poc {
        /// Print one JSON object per table.
        #[arg(long)]
        json: bool,
        /// Table 5.3's trials per test (the thesis: 100; POC takes up to a minute a solve).
        #[arg(long, default_value_t = 10)]
        trials: usize,
        /// The seed of Table 5.3's target perturbations.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Which tables: any of 5.2, 5.3, cost, comma-separated.
        #[arg(long, default_value = "5.2,5.3,cost")]
        tables: String,
        /// The horizons of the cost table.
        #[arg(long, default_value = "25,50,100,200", value_delimiter = ',')]
        horizons: Vec<usize>,
        /// Table 5.3's POC solves stop after this many iterations.
        #[arg(long, default_value_t = 200)]
        poc_iterations: usize,
    },
    /// Gravity compensation on a robot already served (e.g. by `robot-interface --config
    /// icub-sim.toml`), found through the name server of yarp.conf.
    GravityComp {
        /// The robot's port prefix.
        #[arg(long, default_value = "/icubSim")]
        robot: String,
        /// Our ports' prefix.
        #[arg(long, default_value = "/wbc")]
        local: String,
        /// Seconds to run (robot time).
        #[arg(long, default_value_t = 10.0)]
        duration: f64,
        /// Tick against the wall clock at this period (s) instead of stepping the robot's
        /// clock (lockstep, the default).
        #[arg(long)]
        realtime: Option<f64>,
        /// The lockstep barrier: `exchange` (falls back to `streams` on a server without
        /// stepWithCommands) or `streams`.
        #[arg(long, default_value = "exchange", value_parser = parse_barrier)]
        barrier: Barrier,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Serves devices from a TOML file (what `robot-interface --config FILE` does); at the
    /// end prints each host's status (ticks, late ticks, command lateness) as one JSON line.
    Serve {
        /// The file.
        #[arg(long)]
        config: PathBuf,
    },
    /// Real time over TCP: the simulated iCub at 1 kHz against the wall clock in a
    /// robot-interface process, gravity compensation here following its ticks; reports the
    /// server's late ticks and how many ticks late the commands were applied.
    BenchRealtime {
        /// Seconds.
        #[arg(long, default_value_t = 60.0)]
        duration: f64,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
        /// Serve the simulator in real time with no controller connected (the server's own
        /// late ticks, for comparison).
        #[arg(long)]
        server_only: bool,
    },
    /// The lockstep loop over TCP against the in-process one, interleaved: gravity
    /// compensation on two robot-interface processes (one stepped with the stepWithCommands
    /// exchange, one with YARP's standard streams barrier) and on the simulator in this
    /// process, `ticks` ticks on each in turn, `rounds` times; prints ticks per second and
    /// each round's ratios to the in-process loop, then their medians.
    BenchLockstep {
        /// Rounds.
        #[arg(long, default_value_t = 10)]
        rounds: usize,
        /// Ticks per robot per round.
        #[arg(long, default_value_t = 500)]
        ticks: u64,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// The lockstep loop of `benches/yarp_stack.sh` on our stack, against a server already
    /// running (found through yarp.conf): each tick read the `all_joints` encoders of the
    /// tick stepped to, stream position-direct references holding the initial posture, step
    /// one tick; the same work as the real-YARP client of that script. Prints one JSON line.
    BenchStack {
        /// Ticks.
        #[arg(long, default_value_t = 1000)]
        ticks: u64,
        /// `exchange` (stepWithCommands) or `streams` (stream, flush, stepSimulationAndWait,
        /// wait for the tick's state).
        #[arg(long, default_value = "streams", value_parser = parse_barrier)]
        barrier: Barrier,
    },
    /// Runs a YARP name server (what `yarp-lite server --read` does) until SIGINT/SIGTERM.
    NameServer {
        /// Address to listen on and to register as /root.
        #[arg(long, default_value = "127.0.0.1:10000")]
        listen: std::net::SocketAddr,
    },
}

/// The demo's gain presets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum Gains {
    /// Lemma 8.1's gains (`BalancingConfig::lemma81()`, the default).
    Lemma81,
    /// The angular integral with diagonal postural gains (`BalancingConfig::integral()`).
    Integral,
    /// The plain gains (`BalancingConfig::plain()`).
    Plain,
}

fn parse_barrier(s: &str) -> Result<Barrier, String> {
    match s {
        "exchange" => Ok(Barrier::Exchange),
        "streams" => Ok(Barrier::Streams),
        _ => Err(format!("{s:?}: use exchange or streams")),
    }
}

fn main() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    if let Err(e) = run_cmd(Args::parse().cmd) {
        eprintln!("wbc: {e:#}");
        std::process::exit(1);
    }
}

fn run_cmd(cmd: Cmd) -> Result<()> {
    match cmd {
        Cmd::Serve { config } => serve(&config),
        Cmd::BenchRealtime { duration, json, server_only } => bench_realtime(duration, json, server_only),
        Cmd::BenchLockstep { rounds, ticks, json } => bench_lockstep(rounds, ticks, json),
        Cmd::BenchStack { ticks, barrier } => bench_stack(ticks, barrier),
        Cmd::NameServer { listen } => {
            let ns = yarp_lite::runtime::handle().block_on(NameServer::start(listen, None))?;
            eprintln!("wbc: name server at {}", ns.addr());
            robot_interface::catch_signals();
            while !robot_interface::stop_requested() {
                std::thread::sleep(Duration::from_millis(20));
            }
            Ok(())
        }
        Cmd::Demo { duration, json, no_baseline, barrier, gravity_comp, gains, config, out } => {
            if gravity_comp {
                demo(duration, json, no_baseline, barrier)
            } else {
                // A config file runs as it is (its CoM reference and moves too); a preset on
                // the §8.1.2 sinusoid.
                let cfg = match config {
                    Some(path) => load_balancing_config(&path)?,
                    None => scenarios::sinusoid(match gains {
                        Gains::Integral => BalancingConfig::integral(),
                        Gains::Lemma81 => BalancingConfig::lemma81(),
                        Gains::Plain => BalancingConfig::plain(),
                    }),
                };
                balance_demo(duration, json, no_baseline, barrier, cfg, &out)
            }
        }
        Cmd::Scenario { name, variant, json, out, config, seed, remote, robot } => {
            let base = config.as_deref().map(load_balancing_config).transpose()?;
            ensure_model()?;
            let remote = if remote {
                let net = Network::default_network().context("finding the name server (yarp.conf)")?;
                if variant != scenarios::Variant::Delay || seed.is_some() {
                    eprintln!(
                        "wbc: remote: the server's simulator runs as configured there (its model error, noise, seed)"
                    );
                }
                Some(scenarios::Remote { net, robot, local: "/wbc".into(), runs: Default::default() })
            } else {
                None
            };
            let names: Vec<&str> = if name == "all" { scenarios::NAMES.to_vec() } else { vec![name.as_str()] };
            let mut failed = Vec::new();
            for n in names {
                let ctx = scenarios::Ctx { variant, out: &out, base: base.as_ref(), seed, remote: remote.as_ref() };
                let r = scenarios::run_scenario(n, &ctx)?;
                print_report(&r, json);
                if r.claims.iter().any(|c| !c.holds) {
                    failed.push(n.to_string());
                }
            }
            if !failed.is_empty() && !json {
                println!("claims not reproduced in: {}", failed.join(", "));
            }
            Ok(())
        }
        Cmd::Adaptive { name, json, out, duration } => {
            let names: Vec<&str> = if name == "all" { adaptive::RUNS.to_vec() } else { vec![name.as_str()] };
            if let Some(bad) = names.iter().find(|n| !adaptive::RUNS.contains(n)) {
                bail!("no run {bad:?}: use one of {} or all", adaptive::RUNS.join(", "));
            }
            let urdf = if names.contains(&"sec4.3.2") {
                ensure_model()?;
                Some(wbi::icub::find_model(None, "iCubGazeboV2_5")?)
            } else {
                None
            };
            for r in adaptive::run_all(&names, &out, duration, urdf.as_deref())? {
                if json {
                    println!("{}", serde_json::to_string(&r)?);
                    continue;
                }
                println!("== {}: {}", r.run, r.reading);
                for c in &r.claims {
                    println!("  [{}] thesis: {}", if c.holds { "agrees" } else { "DIFFERS" }, c.thesis);
                    println!("           ours:   {}", c.ours);
                }
                for o in &r.outputs {
                    println!("  wrote {o}");
                }
            }
            Ok(())
        }
        Cmd::Poc { json, trials, seed, tables, horizons, poc_iterations } => {
            ensure_model()?;
            let urdf = wbi::icub::find_model(None, "iCubGazeboV2_5")?;
            let prob = poc::problem(&urdf)?;
            let wanted: Vec<&str> = tables.split(',').map(str::trim).filter(|t| !t.is_empty()).collect();
            if let Some(bad) = wanted.iter().find(|t| !["5.2", "5.3", "cost"].contains(t)) {
                bail!("no table {bad:?}: use 5.2, 5.3 or cost");
            }
            if trials == 0 || poc_iterations == 0 || horizons.is_empty() || horizons.contains(&0) {
                bail!("--trials, --poc-iterations and every horizon must be at least 1");
            }
            for t in wanted {
                let section = match t {
                    "5.2" => poc::table_5_2(&prob)?,
                    "5.3" => poc::table_5_3(&prob, trials, seed, poc_iterations)?,
                    _ => poc::cost_vs_n(&prob, &horizons)?,
                };
                if json {
                    println!("{}", serde_json::to_string(&section)?);
                    continue;
                }
                println!("== Table {}", section.table);
                for n in &section.notes {
                    println!("  ({n})");
                }
                for r in &section.rows {
                    println!("  ours:   {r}");
                }
                println!("  thesis: {}", section.thesis);
                for c in &section.claims {
                    println!("  [{}] thesis: {}", if c.holds { "agrees" } else { "DIFFERS" }, c.thesis);
                    println!("           ours:   {}", c.ours);
                }
            }
            Ok(())
        }
        Cmd::GravityComp { robot, local, duration, realtime, json, barrier } => {
            let net = Network::default_network().context("finding the name server (yarp.conf)")?;
            let mut wb = remote_icub(&net, &robot, &local)?;
            let timing = match realtime {
                Some(period) => Timing::Realtime { period },
                None => {
                    wb.use_remote_clock_with(&net, "/clock/rpc", &format!("{local}/clock:o"), barrier)?;
                    Timing::Lockstep
                }
            };
            let (stats, m) = hold_up(&mut wb, timing, duration)?;
            report("remote", &stats, &m, json);
            Ok(())
        }
    }
}

fn serve(config: &std::path::Path) -> Result<()> {
    let cfg = robot_interface::InterfaceConfig::load(config)?;
    robot_interface::catch_signals();
    let running = robot_interface::start(&cfg)?;
    while !robot_interface::stop_requested() {
        std::thread::sleep(Duration::from_millis(20));
    }
    for (name, h) in running.hosts() {
        println!("{}", serde_json::json!({ "device": name, "status": h.status() }));
    }
    running.stop()?;
    Ok(())
}

/// The iCub model the simulator and the controllers share: found, or installed with pip.
fn ensure_model() -> Result<()> {
    if wbi::icub::find_model(None, "iCubGazeboV2_5").map(|p| p.is_file()).unwrap_or(false) {
        return Ok(());
    }
    eprintln!("wbc: the iCub model was not found; installing it with `python3 -m pip install icub-models`");
    let st = Command::new("python3").args(["-m", "pip", "install", "-q", "icub-models"]).status();
    match st {
        Ok(s) if s.success() => {}
        _ => bail!("could not install icub-models: install it (`pip install icub-models`) or set ICUB_URDF"),
    }
    if !wbi::icub::find_model(None, "iCubGazeboV2_5").map(|p| p.is_file()).unwrap_or(false) {
        bail!("icub-models is installed but its iCubGazeboV2_5 URDF was not found; set ICUB_URDF");
    }
    Ok(())
}

/// The WBI over the simulated iCub's boards and F/T servers, as a remote client sees them
/// (`WBC_PARTS` set: the five parts even where `all_joints` is served).
fn remote_icub(net: &Network, robot: &str, local: &str) -> Result<WholeBody> {
    let model = wbi::icub::load_model(None, None, false).context("loading the iCub model")?;
    let parts = std::env::var_os("WBC_PARTS").map(|_| &devices::wholebody::ICUB_PARTS[..]);
    Ok(devices::wholebody::remote_icub(net, model, robot, local, parts, WholeBodyConfig::default())?)
}

/// The WBI over the simulator in this process (the baseline).
fn local_icub() -> Result<WholeBody> {
    let sim = sim_device::SimRobot::new(sim_device::SimConfig::default())?;
    let model = sim.model().clone();
    Ok(WholeBody::new(model, vec![Box::new(sim)], vec![], WholeBodyConfig::default())?)
}

/// How well the robot was held up.
#[derive(Debug, Default, serde::Serialize)]
struct Metrics {
    /// Largest distance of the estimated base from where it started (m).
    base_drift_m: f64,
    /// Largest |Σ f_z / (m g) − 1| of the estimated contact forces.
    contact_force_error: f64,
    /// Largest joint deviation from the held posture (rad).
    posture_error_rad: f64,
    /// Both feet in contact at the end.
    both_feet: bool,
}

fn hold_up(wb: &mut WholeBody, timing: Timing, duration: f64) -> Result<(RunStats, Metrics)> {
    let mg = wb.model().total_mass() * 9.81;
    let mut c = GravityCompensation::new(GravityCompConfig::default());
    let mut m = Metrics::default();
    let mut base0 = None;
    let mut q = DVector::zeros(wb.model().n_joints());
    let stats = run(&mut c, wb, timing, duration, |k, t, robot| {
        if t.0 < 0.5 || k % 10 != 0 {
            return Ok(());
        }
        let b = robot.base_pose()?.value.pos;
        let b0 = *base0.get_or_insert(b);
        m.base_drift_m = m.base_drift_m.max((b - b0).norm());
        robot.joint_positions(&mut q)?;
        let (w, contacts) = robot.contact_wrenches();
        let fz: f64 = w.iter().map(|w| w[2]).sum();
        m.contact_force_error = m.contact_force_error.max((fz / mg - 1.0).abs());
        m.both_feet = contacts.iter().all(|&c| c);
        Ok(())
    })?;
    m.posture_error_rad = (&q - c.posture()).amax();
    Ok((stats, m))
}

fn report(what: &str, s: &RunStats, m: &Metrics, json: bool) {
    if json {
        println!("{}", serde_json::json!({ "run": what, "stats": s, "metrics": m }));
        return;
    }
    println!(
        "{what}: {} ticks ({:.3} s simulated) in {:.2} s: {:.0} ticks/s; loop p50 {:.0} µs, p99 {:.0} µs; \
         base drift {:.2} mm, contact force {:.2} % off m·g, posture error {:.4} rad, both feet {}",
        s.ticks,
        s.robot_time,
        s.wall_time,
        s.ticks_per_second,
        s.loop_p50_us,
        s.loop_p99_us,
        m.base_drift_m * 1e3,
        m.contact_force_error * 100.0,
        m.posture_error_rad,
        if m.both_feet { "down" } else { "NOT both down" }
    );
}

struct KillOnDrop(Child);
impl Drop for KillOnDrop {
    fn drop(&mut self) {
        // SIGTERM first: the server unregisters its ports.
        // SAFETY: signals a child process we own (its pid is valid until we wait for it).
        unsafe {
            libc::kill(self.0.id() as i32, libc::SIGTERM);
        }
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(3) {
            if let Ok(Some(_)) = self.0.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Starts `wbc serve` on a private name server with icub-sim.toml, `edit` applied to the
/// text; waits until its clock is registered.
fn start_server(edit: impl Fn(String) -> String, stdout: Stdio) -> Result<(NameServer, Network, KillOnDrop, PathBuf)> {
    let ns = yarp_lite::runtime::handle().block_on(NameServer::start("127.0.0.1:0".parse()?, None))?;
    let net = Network::with_name_server(ns.addr());
    let dir = std::env::temp_dir().join(format!("wbc-{}-{}", std::process::id(), ns.addr().port()));
    std::fs::create_dir_all(&dir)?;
    let cfg = dir.join("icub-sim.toml");
    let text =
        robot_interface::ICUB_SIM_TOML.replacen("[network]", &format!("[network]\nname_server = \"{}\"", ns.addr()), 1);
    std::fs::write(&cfg, edit(text))?;
    let child = KillOnDrop(
        Command::new(std::env::current_exe()?)
            .args(["serve", "--config"])
            .arg(&cfg)
            .stdout(stdout)
            .stderr(Stdio::inherit())
            .spawn()
            .context("starting the robot-interface process")?,
    );
    let t0 = Instant::now();
    while net.client().and_then(|c| c.query("/clock/rpc").ok().flatten()).is_none() {
        if t0.elapsed() > Duration::from_secs(60) {
            bail!("the robot-interface process did not come up in 60 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    Ok((ns, net, child, dir))
}

fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

fn bench_stack(ticks: u64, barrier: Barrier) -> Result<()> {
    use devices::interfaces::{AxisInfo, ControlModes, Encoders, PositionDirect};
    use devices::proto::clock::ClockRequest;
    use devices::proto::lockstep::{self, Reply, ReplySpans};
    let net = Network::default_network().context("finding the name server (yarp.conf)")?;
    let mut params = RemoteParams::new("/icubSim/all_joints", "/wbcstack/all_joints");
    params.state_carrier = Some("fast_tcp".into());
    let mut b = RemoteControlBoard::connect(&net, params)?;
    let mut clock = yarp_lite::RpcClient::connect_as(&net, "/clock/rpc", "/wbcstack/clock:o")?;
    clock.set_reply_poll(Duration::from_millis(2));
    let n = b.axes();
    let mut q0 = vec![0.0; n];
    let mut q = vec![0.0; n];
    Encoders::encoders(&b, &mut q0)?;
    b.set_control_modes(&vec![devices::ControlMode::PositionDirect; n])?;
    let (mut req, mut reply, mut spans) = (Vec::new(), Vec::new(), ReplySpans::default());
    let (target, sender, source) =
        (b.command_target().to_string(), b.command_sender().to_string(), b.state_source().to_string());
    if barrier == Barrier::Exchange {
        b.defer_commands(true)?;
        b.detach_state_stream()?;
    }
    let mut step = |b: &mut RemoteControlBoard| -> Result<()> {
        match barrier {
            Barrier::Exchange => {
                lockstep::encode_request(
                    &mut req,
                    1,
                    b.deferred().map(|(d, s)| (target.as_str(), sender.as_str(), s.count, d)),
                    [source.as_str()].into_iter(),
                );
                clock.call_encoded(&req, &mut reply)?;
                match lockstep::decode_reply(&reply, &mut spans)? {
                    Reply::Done => {}
                    Reply::Refused(why) => bail!("stepWithCommands: {why}"),
                }
                b.clear_deferred();
                b.accept_state(&reply[spans.states[0].clone()], yarp_lite::Stamp::new(spans.count, spans.time))?;
            }
            Barrier::Streams => {
                b.flush(Duration::from_secs(5))?;
                let last = b.stamp()?;
                clock.call(&ClockRequest::StepAndWait(1).to_bottle())?;
                b.wait_for_stamp(last.count.wrapping_add(1), Duration::from_secs(5))?;
            }
        }
        Ok(())
    };
    step(&mut b)?;
    let mut loop_us = Vec::with_capacity(ticks as usize);
    let start = Instant::now();
    for _ in 0..ticks {
        let t0 = Instant::now();
        Encoders::encoders(&b, &mut q)?;
        b.set_positions(&q0)?;
        step(&mut b)?;
        loop_us.push(t0.elapsed().as_secs_f64() * 1e6);
    }
    let wall = start.elapsed().as_secs_f64();
    let what = match barrier {
        Barrier::Exchange => "ours (RemoteControlBoard, stepWithCommands)",
        Barrier::Streams => "ours (RemoteControlBoard, standard barrier)",
    };
    println!(
        "{}",
        serde_json::json!({
            "stack": what, "ticks": ticks, "ticks_per_second": ticks as f64 / wall, "loop_p50_us": median(&loop_us),
        })
    );
    b.close()?;
    Ok(())
}

fn bench_lockstep(rounds: usize, ticks: u64, json: bool) -> Result<()> {
    ensure_model()?;
    if rounds == 0 || ticks == 0 {
        bail!("rounds and ticks must be positive");
    }
    let (_ns1, net1, _child1, dir1) = start_server(|t| t, Stdio::null())?;
    let (_ns2, net2, _child2, dir2) = start_server(|t| t, Stdio::null())?;
    let mut exchange = remote_icub(&net1, "/icubSim", "/wbc")?;
    exchange.use_remote_clock_with(&net1, "/clock/rpc", "/wbc/clock:o", Barrier::Exchange)?;
    if exchange.barrier() != Barrier::Exchange {
        bail!("the server did not take stepWithCommands");
    }
    let mut streams = remote_icub(&net2, "/icubSim", "/wbc")?;
    streams.use_remote_clock_with(&net2, "/clock/rpc", "/wbc/clock:o", Barrier::Streams)?;
    let mut local = local_icub()?;
    let dt = local.step_size().context("the simulator's step")?;
    let mut ctrl = GravityCompensation::new(GravityCompConfig::default());
    // [robot][round]: ticks per second, loop p50 (µs).
    let mut tps = [vec![], vec![], vec![]];
    let mut p50 = [vec![], vec![], vec![]];
    for r in 0..=rounds {
        for (k, robot) in [&mut exchange, &mut streams, &mut local].into_iter().enumerate() {
            let s = run(&mut ctrl, robot, Timing::Lockstep, ticks as f64 * dt, |_, _, _| Ok(()))?;
            // Round 0 warms up (caches, connections, the controller's first solve).
            if r > 0 {
                tps[k].push(s.ticks_per_second);
                p50[k].push(s.loop_p50_us);
            }
        }
    }
    let ratio = |k: usize| -> Vec<f64> { tps[k].iter().zip(&tps[2]).map(|(a, b)| a / b).collect() };
    let (rx, rs) = (ratio(0), ratio(1));
    if json {
        println!(
            "{}",
            serde_json::json!({
                "rounds": rounds, "ticks": ticks,
                "ticks_per_second": { "exchange": tps[0], "streams": tps[1], "in_process": tps[2] },
                "loop_p50_us": { "exchange": p50[0], "streams": p50[1], "in_process": p50[2] },
                "ratio_exchange": rx, "ratio_streams": rs,
                "median_ratio_exchange": median(&rx), "median_ratio_streams": median(&rs),
            })
        );
    } else {
        println!("| round | exchange ticks/s (p50 µs) | streams ticks/s (p50 µs) | in-process ticks/s (p50 µs) | exchange / in-process | streams / in-process |");
        println!("|---|---|---|---|---|---|");
        for i in 0..rounds {
            println!(
                "| {} | {:.0} ({:.0}) | {:.0} ({:.0}) | {:.0} ({:.0}) | {:.2} | {:.2} |",
                i + 1,
                tps[0][i],
                p50[0][i],
                tps[1][i],
                p50[1][i],
                tps[2][i],
                p50[2][i],
                rx[i],
                rs[i]
            );
        }
        println!(
            "| median | {:.0} ({:.0}) | {:.0} ({:.0}) | {:.0} ({:.0}) | {:.2} | {:.2} |",
            median(&tps[0]),
            median(&p50[0]),
            median(&tps[1]),
            median(&p50[1]),
            median(&tps[2]),
            median(&p50[2]),
            median(&rx),
            median(&rs)
        );
    }
    drop((exchange, streams));
    for d in [dir1, dir2] {
        let _ = std::fs::remove_dir_all(d);
    }
    Ok(())
}

fn bench_realtime(duration: f64, json: bool, server_only: bool) -> Result<()> {
    ensure_model()?;
    let (_ns, net, mut child, dir) =
        start_server(|t| t.replacen("clock = \"lockstep\"", "clock = \"realtime\"", 1), Stdio::piped())?;
    let run = if server_only {
        std::thread::sleep(Duration::from_secs_f64(duration));
        None
    } else {
        let mut wb = remote_icub(&net, "/icubSim", "/wbc")?;
        Some(hold_up(&mut wb, Timing::Follow { period: 0.001 }, duration)?)
    };
    // SIGTERM: the server prints its status and unregisters its ports.
    // SAFETY: signals a child process we own.
    unsafe {
        libc::kill(child.0.id() as i32, libc::SIGTERM);
    }
    let mut out = String::new();
    use std::io::Read;
    if let Some(mut o) = child.0.stdout.take() {
        o.read_to_string(&mut out)?;
    }
    let _ = child.0.wait();
    let _ = std::fs::remove_dir_all(&dir);
    let status: serde_json::Value = out
        .lines()
        .find_map(|l| serde_json::from_str(l).ok())
        .ok_or_else(|| anyhow::anyhow!("the server printed no status: {out:?}"))?;
    let s = &status["status"];
    let lat: Vec<u64> =
        s["command_lateness"].as_array().map(|a| a.iter().filter_map(|x| x.as_u64()).collect()).unwrap_or_default();
    let total: u64 = lat.iter().sum();
    let quantile = |q: f64| {
        let target = (total as f64 * q).ceil() as u64;
        let mut acc = 0;
        for (k, &n) in lat.iter().enumerate() {
            acc += n;
            if acc >= target.max(1) {
                return k;
            }
        }
        lat.len()
    };
    if json {
        match &run {
            Some((stats, m)) => println!("{}", serde_json::json!({ "client": stats, "metrics": m, "server": s })),
            None => println!("{}", serde_json::json!({ "server": s })),
        }
    } else {
        if let Some((stats, m)) = &run {
            report("real time over TCP (following the server's ticks)", stats, m, false);
        }
        println!(
            "server: {} ticks, {} late ({} of them stalls); its own work per tick outside the physics: mean {:.1} µs, max {:.1} µs",
            s["ticks"],
            s["late_ticks"],
            s["late_stalls"],
            s["overhead_mean_us"].as_f64().unwrap_or(f64::NAN),
            s["overhead_max_us"].as_f64().unwrap_or(f64::NAN)
        );
        if total > 0 {
            println!(
                "commands applied on time {} of {} ({:.2} %); lateness p50 {} p99 {} ticks; histogram {:?}",
                lat.first().copied().unwrap_or(0),
                total,
                100.0 * lat.first().copied().unwrap_or(0) as f64 / total as f64,
                quantile(0.5),
                quantile(0.99),
                lat
            );
        }
    }
    Ok(())
}

/// A balancing configuration from TOML; an unknown or ill-typed key is an error naming it.
fn load_balancing_config(path: &std::path::Path) -> Result<BalancingConfig> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    toml::from_str(&text).with_context(|| format!("{}", path.display()))
}

fn print_report(r: &scenarios::Report, json: bool) {
    if json {
        println!("{}", serde_json::to_string(r).unwrap_or_default());
        return;
    }
    println!("== {} ({}), commit {}", r.scenario, scenarios::variant_name(r.variant), r.commit);
    for c in &r.claims {
        println!("  [{}] thesis: {}", if c.holds { "agrees" } else { "DIFFERS" }, c.thesis);
        println!("           ours:   {}", c.ours);
    }
    for o in &r.outputs {
        println!("  wrote {o}");
    }
}

/// Starts a name server of our own on loopback and the simulated iCub's robot-interface in
/// a child process; returns when its clock is served.
fn start_icub_sim(json: bool) -> Result<(NameServer, Network, KillOnDrop, PathBuf)> {
    let ns = yarp_lite::runtime::handle().block_on(NameServer::start("127.0.0.1:0".parse()?, None))?;
    let net = Network::with_name_server(ns.addr());
    let dir = std::env::temp_dir().join(format!("wbc-demo-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let cfg = dir.join("icub-sim.toml");
    let text =
        robot_interface::ICUB_SIM_TOML.replacen("[network]", &format!("[network]\nname_server = \"{}\"", ns.addr()), 1);
    std::fs::write(&cfg, text)?;
    let exe = std::env::current_exe()?;
    let t0 = Instant::now();
    let child = KillOnDrop(
        Command::new(exe)
            .args(["serve", "--config"])
            .arg(&cfg)
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .context("starting the robot-interface process")?,
    );
    while net.client().and_then(|c| c.query("/clock/rpc").ok().flatten()).is_none() {
        if t0.elapsed() > Duration::from_secs(60) {
            bail!("the robot-interface process did not come up in 60 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    if !json {
        println!(
            "robot-interface (pid {}) serves the simulated iCub on /icubSim/... (up in {:.2} s); connecting over TCP",
            child.0.id(),
            t0.elapsed().as_secs_f64()
        );
    }
    Ok((ns, net, child, dir))
}

fn print_balance(what: &str, s: &RunStats, m: &balance::Metrics, json: bool, extra: serde_json::Value) {
    if json {
        println!("{}", serde_json::json!({ "run": what, "stats": s, "metrics": m, "extra": extra }));
        return;
    }
    println!(
        "{what}: {} control ticks ({:.2} s simulated) in {:.2} s wall; loop p50 {:.0} µs, p99 {:.0} µs",
        s.ticks, s.robot_time, s.wall_time, s.loop_p50_us, s.loop_p99_us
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
}

/// The main demo: momentum-based balancing over TCP, then in-process.
fn balance_demo(
    duration: f64,
    json: bool,
    no_baseline: bool,
    barrier: Barrier,
    cfg: BalancingConfig,
    out: &std::path::Path,
) -> Result<()> {
    ensure_model()?;
    let sim = scenarios::with_friction(SimConfig::default(), &cfg);
    let spec = |name: &str, progress: bool| balance::RunSpec {
        name: name.into(),
        config: cfg.clone(),
        duration,
        ticks: 10,
        delay: 0,
        pushes: &[],
        push_via: None,
        handover: None,
        meta: serde_json::json!({ "seed": sim.estimator.model_error.seed, "sim": sim }),
        progress,
    };
    let (ns, net, child, dir) = start_icub_sim(json)?;
    let mut wb = remote_icub(&net, "/icubSim", "/wbc")?;
    wb.use_remote_clock_with(&net, "/clock/rpc", "/wbc/clock:o", barrier)?;
    if !json {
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
        println!("balancing at 100 Hz over the 1 kHz firmware, {what}, {duration} s in lockstep:");
    }
    let (stats, log, err) = balance::run_balancing(&mut wb, &spec("demo-over-tcp", !json), false)?;
    let model = wb.model().clone();
    drop(wb);
    drop(child);
    drop(ns);
    let _ = std::fs::remove_dir_all(&dir);
    let patches = balance::patches_of(&model, &cfg.feet)?;
    let m = balance::metrics(&log, &patches, err.is_none() && stats.robot_time + 0.05 >= duration);
    let files = balance::write_outputs(out, &log, &m, &model)?;
    print_balance(
        "over TCP, another process",
        &stats,
        &m,
        json,
        serde_json::json!({ "outputs": files, "error": err, "commit": balance::COMMIT }),
    );
    if let Some(e) = &err {
        eprintln!("wbc: the run over TCP stopped: {e}");
    }
    let mut upright = m.upright;
    if !no_baseline {
        let mut local =
            sim_device::whole_body::whole_body_with(SimRobot::new(sim.clone())?, WholeBodyConfig::default())?;
        let (bstats, blog, berr) = balance::run_balancing(&mut local, &spec("demo-in-process", false), true)?;
        let bm = balance::metrics(&blog, &patches, berr.is_none());
        let bfiles = balance::write_outputs(out, &blog, &bm, &model)?;
        // Lockstep runs are deterministic, and both see the robot through the same WBI: the
        // two should agree.
        let same =
            log.samples.len() == blog.samples.len()
                && log.samples.iter().zip(&blog.samples).all(|(a, b)| {
                    a.com == b.com && a.posture_error == b.posture_error && a.torque_norm == b.torque_norm
                });
        print_balance(
            "in-process baseline (with the simulator's ground truth)",
            &bstats,
            &bm,
            json,
            serde_json::json!({ "outputs": bfiles, "identical_to_tcp": same }),
        );
        if !json {
            println!(
                "over TCP / in-process: {:.2} of the control ticks per second; the two runs' logs are {}",
                stats.ticks_per_second / bstats.ticks_per_second.max(1e-9),
                if same { "bit-identical" } else { "different" }
            );
        }
        upright &= bm.upright;
    }
    if !json {
        for f in &files {
            println!("wrote {}", f.display());
        }
    }
    if !upright {
        bail!("the robot did not stand through the run");
    }
    Ok(())
}

fn demo(duration: f64, json: bool, no_baseline: bool, barrier: Barrier) -> Result<()> {
    ensure_model()?;
    let (_ns, net, child, dir) = start_icub_sim(json)?;
    let mut wb = remote_icub(&net, "/icubSim", "/wbc")?;
    wb.use_remote_clock_with(&net, "/clock/rpc", "/wbc/clock:o", barrier)?;
    let what = match wb.barrier() {
        Barrier::Exchange => "over TCP, another process (stepWithCommands barrier)",
        Barrier::Streams => "over TCP, another process (standard streams barrier)",
    };
    let (remote, rm) = hold_up(&mut wb, Timing::Lockstep, duration)?;
    report(what, &remote, &rm, json);
    drop(wb);
    drop(child);
    let _ = std::fs::remove_dir_all(&dir);
    if !no_baseline {
        let mut local = local_icub()?;
        let (base, bm) = hold_up(&mut local, Timing::Lockstep, duration)?;
        report("in-process baseline", &base, &bm, json);
        if !json {
            println!(
                "over TCP / in-process: {:.2} of the ticks per second",
                remote.ticks_per_second / base.ticks_per_second.max(1e-9)
            );
        }
    }
    if rm.base_drift_m > 0.01 || !rm.both_feet {
        bail!("the robot was not held up (base drift {:.1} mm)", rm.base_drift_m * 1e3);
    }
    Ok(())
}
