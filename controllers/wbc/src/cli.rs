//! `wbc`'s command line: the subcommands and their arguments (the binary dispatches them to
//! the library).

use std::path::PathBuf;

use clap::{Parser, Subcommand};
use devices::whole_body::Barrier;

use crate::experiments::scenarios;

/// Whole-body controllers on the iCub, local or remote.
#[derive(Parser, Debug)]
#[command(version, about)]
pub struct Args {
    /// What to do.
    #[command(subcommand)]
    pub cmd: Cmd,
}

#[derive(Subcommand, Debug)]
/// The subcommands.
pub enum Cmd {
    /// The simulated iCub served by a robot-interface process, balanced from this process over
    /// TCP in lockstep (100 Hz, the §8.1.2 CoM sinusoid), then in-process; prints its metrics,
    /// writes the logs and plots.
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
        /// The lockstep barrier: `exchange` (one stepWithCommands round trip a tick) or
        /// `streams` (YARP's standard ports: stream, flush, stepSimulationAndWait, read).
        #[arg(long, default_value = "exchange", value_parser = parse_barrier)]
        barrier: Barrier,
        /// The gains on the sinusoid: `integral-projected` (Lemma 8.1's, the default),
        /// `integral-diagonal` (the angular integral, diagonal postural gains) or `plain` (the
        /// thesis's (6.6), the §8.1.2 divergence probe).
        #[arg(long, value_enum, default_value_t = Gains::IntegralProjected)]
        gains: Gains,
        /// A TOML `controllers::balancing::BalancingConfig` run as it is instead (e.g.
        /// `controllers/wbc/configs/one-foot.toml` with `--duration 12`).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Where the logs (CSV), plots (SVG) and metrics (JSON) go.
        #[arg(long, default_value = "wbc-out/demo")]
        out: PathBuf,
        /// Show the run over TCP in the browser (`wbc view` at this address, e.g.
        /// 127.0.0.1:8080): it waits for a page (a minute at most), runs at the wall clock's
        /// pace, and keeps the robot shown until Ctrl-C.
        #[arg(long)]
        view: Option<std::net::SocketAddr>,
    },
    /// A thesis scenario (or `all`), the thesis's claims beside our numbers.
    Scenario {
        /// One of `wbc::experiments::scenarios::NAMES`, or `all`.
        name: String,
        /// The variant.
        #[arg(long, value_enum, default_value_t = scenarios::Variant::ModelError)]
        variant: scenarios::Variant,
        /// Print one JSON object per scenario.
        #[arg(long)]
        json: bool,
        /// Where the logs, plots and metrics go.
        #[arg(long, default_value = "wbc-out")]
        out: PathBuf,
        /// A TOML BalancingConfig replacing the default controller.
        #[arg(long)]
        config: Option<PathBuf>,
        /// The seed of the simulated robot's model error and sensor noise.
        #[arg(long)]
        seed: Option<u64>,
        /// Against a robot-interface already running (yarp.conf's name server), reset before
        /// each run.
        #[arg(long)]
        remote: bool,
        /// The remote robot's port prefix.
        #[arg(long, default_value = "/icubSim")]
        robot: String,
        /// push-recovery reduced as CI runs it: two feet, forward, to 20 N.
        #[arg(long)]
        quick: bool,
        /// Show the runs in the browser (`wbc view` at this address, e.g. 127.0.0.1:8080):
        /// they go over TCP (to the `--remote` robot, or else to a simulated iCub served for
        /// them), wait for a page (a minute at most), run at the wall clock's pace, and the
        /// robot stays shown until Ctrl-C.
        #[arg(long)]
        view: Option<std::net::SocketAddr>,
    },
    /// Thesis §4.3's simulations of collocated adaptive control (a run of
    /// `wbc::experiments::adaptive::RUNS`, or `all`).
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
        /// Simulated seconds instead of the thesis's.
        #[arg(long)]
        duration: Option<f64>,
    },
    /// Thesis §5.5 on the iCub's upper body: Tables 5.2 and 5.3 and an iteration's cost.
    Poc {
        /// Print one JSON object per table.
        #[arg(long)]
        json: bool,
        /// Table 5.3's trials per test (the thesis: 100).
        #[arg(long, default_value_t = 10)]
        trials: usize,
        /// The seed of Table 5.3's target perturbations.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Which tables: any of 5.2, 5.3, cost.
        #[arg(long, default_value = "5.2,5.3,cost", value_delimiter = ',')]
        tables: Vec<String>,
        /// The horizons of the cost table.
        #[arg(long, default_value = "25,50,100,200", value_delimiter = ',')]
        horizons: Vec<usize>,
        /// Table 5.3's POC solves stop after this many iterations.
        #[arg(long, default_value_t = 200)]
        poc_iterations: usize,
    },
    /// The simulated iCub in this process, with its ground truth: standing under gravity
    /// compensation, or falling idle; in lockstep, or at 1 kHz against the wall clock.
    Sim {
        /// Simulated seconds.
        #[arg(long, default_value_t = 10.0)]
        duration: f64,
        /// What drives the joints.
        #[arg(long, value_enum, default_value_t = SimDrive::GravityComp)]
        controller: SimDrive,
        /// 1 kHz against the wall clock (late ticks counted) instead of lockstep.
        #[arg(long)]
        realtime: bool,
        /// Real time: SCHED_FIFO priority (1-99; 0 leaves the scheduler alone).
        #[arg(long, default_value_t = 80, value_parser = clap::value_parser!(i32).range(0..=99))]
        rt_priority: i32,
        /// Real time: pin the loop's thread to this CPU.
        #[arg(long)]
        cpu: Option<usize>,
        /// Real time: do not lock memory.
        #[arg(long)]
        no_mlock: bool,
        /// Real time: let idle CPUs halt (no /dev/cpu_dma_latency request).
        #[arg(long)]
        no_poll_idle: bool,
        /// Real time: busy-wait this many microseconds before each deadline instead of sleeping.
        #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(0..=1_000_000))]
        spin_us: u64,
        /// A `sim_device::SimConfig` as JSON (default: the built-in iCub).
        #[arg(long)]
        config: Option<PathBuf>,
        /// The URDF (default: $ICUB_URDF, then icub-models).
        #[arg(long)]
        urdf: Option<String>,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Gravity compensation on a robot already served, found through yarp.conf.
    GravityComp {
        /// The robot's port prefix.
        #[arg(long, default_value = "/icubSim")]
        robot: String,
        /// Our ports' prefix.
        #[arg(long, default_value = "/wbc")]
        local: String,
        /// Seconds of robot time.
        #[arg(long, default_value_t = 10.0)]
        duration: f64,
        /// Tick against the wall clock at this period (s) instead of stepping the robot's clock.
        #[arg(long)]
        realtime: Option<f64>,
        /// The lockstep barrier (`exchange` falls back to `streams` on other servers).
        #[arg(long, default_value = "exchange", value_parser = parse_barrier)]
        barrier: Barrier,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Serves devices from a TOML file (robot-interface's); at the end prints each host's
    /// status as one JSON line.
    Serve {
        /// The file.
        #[arg(long)]
        config: PathBuf,
    },
    /// Shows a served robot in the browser (3D, overlays, plots, from its ports) until
    /// SIGINT/SIGTERM, or replays a stored run's log; prints the page's address. The robot is
    /// found through yarp.conf.
    View {
        /// The robot's port prefix.
        #[arg(long, default_value = "/icubSim")]
        robot: String,
        /// Our ports' prefix.
        #[arg(long, default_value = "/wbcview")]
        local: String,
        /// The web server's address (127.0.0.1 by default: `--bind 0.0.0.0:8080` exposes it).
        #[arg(long, default_value = "127.0.0.1:8080")]
        bind: std::net::SocketAddr,
        /// Frames a second sent to each page (at most 60).
        #[arg(long, default_value_t = 60.0)]
        rate: f64,
        /// A run's telemetry port, plotted when a run publishes it.
        #[arg(long, default_value = devices::telemetry::DEFAULT_PORT)]
        telemetry: String,
        /// The URDF drawn (default: the iCub model of `icub-models`).
        #[arg(long)]
        urdf: Option<PathBuf>,
        /// Replay a stored run's CSV log (a `wbc demo` or `wbc scenario` output) instead of
        /// showing a served robot: play, pause, speed and a time slider on the page.
        #[arg(long)]
        replay: Option<PathBuf>,
    },
    /// Runs a YARP name server until SIGINT/SIGTERM.
    NameServer {
        /// Address to listen on and to register as /root.
        #[arg(long, default_value = "127.0.0.1:10000")]
        listen: std::net::SocketAddr,
    },
    /// Real time over TCP: the simulated iCub at 1 kHz in a served process, gravity
    /// compensation here following its ticks; the server's late ticks and command lateness.
    BenchRealtime {
        /// Seconds.
        #[arg(long, default_value_t = 60.0)]
        duration: f64,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
        /// The server alone, with no controller connected.
        #[arg(long)]
        server_only: bool,
    },
    /// The lockstep loop over TCP (both barriers) against the in-process one, interleaved.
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
    /// `benches/yarp_stack.sh`'s loop on our stack, against a server already running.
    BenchStack {
        /// Ticks.
        #[arg(long, default_value_t = 1000)]
        ticks: u64,
        /// `exchange` or `streams`.
        #[arg(long, default_value = "streams", value_parser = parse_barrier)]
        barrier: Barrier,
    },
}

/// The demo's gain presets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Gains {
    /// `BalancingConfig::integral_projected()`.
    IntegralProjected,
    /// `BalancingConfig::integral_diagonal()`.
    IntegralDiagonal,
    /// `BalancingConfig::plain()`.
    Plain,
}

/// `wbc sim`'s drives.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SimDrive {
    /// Every joint idle: a rag doll.
    Idle,
    /// PD + gravity and contact-force compensation.
    GravityComp,
}

/// `exchange` or `streams`.
pub fn parse_barrier(s: &str) -> Result<Barrier, String> {
    match s {
        "exchange" => Ok(Barrier::Exchange),
        "streams" => Ok(Barrier::Streams),
        _ => Err(format!("{s:?}: use exchange or streams")),
    }
}
