//! `robot-interface --config FILE`: starts the devices a TOML file (or a yarprobotinterface
//! XML robot file) names and serves them.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Parser;
use robot_interface::{catch_signals, registry, serve, stop_requested, InterfaceConfig, ICUB_SIM_TOML};

/// Starts the devices named in a TOML file, in its order, and serves them on the network as
/// YARP 3.5 does: control boards (controlBoard_nws_yarp's ports, vocabs and units), sensor
/// servers (multipleanalogsensorsserver, analogServer, inertial) and, for simulations,
/// gazebo-yarp-plugins' clock. Real YARP tools and our clients connect alike.
#[derive(Parser, Debug)]
#[command(
    version,
    about,
    after_help = "Examples:
  yarp-lite server &                                   # a name server (writes yarp.conf)
  robot-interface --print-config > icub-sim.toml       # the simulated iCub's file
  robot-interface --config icub-sim.toml               # serve /icubSim/... until Ctrl-C
  robot-interface --config icub-sim.xml                # the same, from yarprobotinterface XML
  yarp rpc /icubSim/left_leg/rpc:i                     # then: [get] [encs]
  yarp rpc /clock/rpc                                  # then: stepSimulationAndWait 10

The simulation starts paused (clock = \"lockstep\"): it advances only when a client steps
/clock/rpc. Set clock = \"realtime\" in [device.serve] to run it at 1 kHz against the wall clock.
SIGINT and SIGTERM stop it cleanly: every port is unregistered."
)]
struct Args {
    /// The configuration: a TOML file (see --print-config for a complete one) or a
    /// yarprobotinterface XML robot file (`.xml`; icub-sim.xml beside icub-sim.toml serves
    /// the same robot).
    #[arg(long, required_unless_present_any = ["print_config", "list_drivers", "probe_stalls"])]
    config: Option<PathBuf>,
    /// Print the ready configuration of the simulated iCub (icub-sim.toml) and exit.
    #[arg(long)]
    print_config: bool,
    /// List the drivers this binary can start, and the YARP names it understands, and exit.
    #[arg(long)]
    list_drivers: bool,
    /// Stop after this many seconds of wall time (default: until SIGINT or SIGTERM).
    #[arg(long)]
    duration: Option<f64>,
    /// Print the served ports as one JSON object on stdout, once started.
    #[arg(long)]
    json: bool,
    /// Instead of serving, spin for this many seconds reading the clock, under the default
    /// real-time measures (memory lock, idle polling), and report how often the machine took
    /// the CPU away for over 0.5 and 1 ms: the late ticks no real-time loop can avoid here.
    #[arg(long, value_name = "SECONDS", conflicts_with = "config")]
    probe_stalls: Option<f64>,
}

fn main() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    if let Err(e) = run() {
        eprintln!("robot-interface: {e:#}");
        std::process::exit(1);
    }
}

fn run() -> Result<()> {
    let args = Args::parse();
    if args.print_config {
        print!("{ICUB_SIM_TOML}");
        return Ok(());
    }
    if let Some(secs) = args.probe_stalls {
        if !(secs.is_finite() && secs > 0.0) {
            anyhow::bail!("--probe-stalls must be a positive number of seconds");
        }
        let opts = devices::realtime::RealtimeOptions::default();
        let (p, setup) = devices::realtime::probe_stalls(Duration::from_secs_f64(secs), Some(&opts));
        let json = serde_json::json!({
            "probe_s": p.duration,
            "stalls_over_500us": p.over_500us,
            "stalls_over_1ms": p.over_1ms,
            "stalls_over_1ms_per_minute": p.over_1ms as f64 * 60.0 / p.duration,
            "longest_stall_us": p.longest * 1e6,
            "realtime_applied": setup.applied,
            "realtime_refused": setup.refused,
        });
        println!("{}", if args.json { json.to_string() } else { serde_json::to_string_pretty(&json)? });
        return Ok(());
    }
    if args.list_drivers {
        for d in registry().drivers() {
            println!("{d}");
        }
        for (yarp, ours) in robot_interface::DRIVER_ALIASES {
            println!("{yarp} (YARP) = {ours}");
        }
        return Ok(());
    }
    let path = args.config.expect("required by clap");
    let cfg = InterfaceConfig::load(&path)?;
    catch_signals();
    let t0 = Instant::now();
    let json = args.json;
    let started = |running: &robot_interface::Running| {
        let ports = running.ports();
        if json {
            let obj: serde_json::Map<String, serde_json::Value> =
                ports.iter().map(|(d, p)| (d.clone(), serde_json::json!(p))).collect();
            println!("{}", serde_json::Value::Object(obj));
        } else {
            for (dev, names) in &ports {
                eprintln!("robot-interface: {dev} serves {} ports:", names.len());
                for n in names {
                    eprintln!("  {n}");
                }
            }
        }
        eprintln!("robot-interface: running; Ctrl-C to stop");
    };
    let stop = || stop_requested() || args.duration.is_some_and(|d| t0.elapsed().as_secs_f64() >= d);
    serve(&cfg, started, stop).with_context(|| format!("serving {}", path.display()))?;
    eprintln!("robot-interface: stopped");
    Ok(())
}
