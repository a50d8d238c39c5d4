//! `wbc`: parses the command line (`wbc::cli`) and calls the library.

use anyhow::{bail, Context, Result};
use clap::Parser;
use controllers::balancing::BalancingConfig;
use controllers::Timing;
use devices::realtime::RealtimeOptions;
use devices::Network;
use wbc::cli::{Args, Cmd, Gains, SimDrive};
use wbc::experiments::{adaptive, poc, scenarios};
use wbc::{bench, demo, gravity, robots, sim};

fn main() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).init();
    if let Err(e) = run(Args::parse().cmd) {
        eprintln!("wbc: {e:#}");
        std::process::exit(1);
    }
}

fn run(cmd: Cmd) -> Result<()> {
    let exe = || std::env::current_exe().context("finding this executable");
    match cmd {
        Cmd::Demo { duration, json, no_baseline, barrier, gains, config, out, view } => {
            let config = match config {
                Some(path) => demo::load_balancing_config(&path)?,
                None => scenarios::sinusoid(match gains {
                    Gains::IntegralProjected => BalancingConfig::integral_projected(),
                    Gains::IntegralDiagonal => BalancingConfig::integral_diagonal(),
                    Gains::Plain => BalancingConfig::plain(),
                }),
            };
            let spec = demo::DemoSpec { config, duration, barrier, baseline: !no_baseline, out, progress: !json, view };
            let (r, watched) = demo::run_demo(&exe()?, &spec)?;
            demo::print_report(&r, json);
            if let Some(w) = watched {
                println!("wbc view: {} goes on showing the robot; Ctrl-C ends it", w.view.url());
                robot_interface::catch_signals();
                while !robot_interface::stop_requested() {
                    std::thread::sleep(std::time::Duration::from_millis(50));
                }
            }
            if !r.upright() {
                bail!("the robot did not stand through the run");
            }
            Ok(())
        }
        Cmd::Scenario { name, variant, json, out, config, seed, remote, robot, quick, view } => {
            let base = config.as_deref().map(demo::load_balancing_config).transpose()?;
            // Watched runs go over TCP: to the given robot, or to one served for them.
            let served = match (remote, view) {
                (false, Some(_)) => {
                    eprintln!(
                        "wbc: --view: the runs go over TCP to a simulated iCub served for them (the server's \
                         simulator: the variants' model error, noise and --seed are not ours to set)"
                    );
                    Some(wbc::robots::ServedRobot::start(&exe()?, |t| t, std::process::Stdio::null())?)
                }
                _ => None,
            };
            let remote = if remote || served.is_some() {
                let net = match &served {
                    Some(s) => s.net.clone(),
                    None => Network::default_network().context("finding the name server (yarp.conf)")?,
                };
                let telemetry = match view {
                    Some(_) => Some(devices::telemetry::TelemetryWriter::open(&net, devices::telemetry::DEFAULT_PORT)?),
                    None => None,
                };
                Some(scenarios::Remote {
                    net,
                    robot,
                    local: "/wbc".into(),
                    runs: Default::default(),
                    telemetry,
                    pace: view.is_some(),
                })
            } else {
                None
            };
            let shown = match (&remote, view) {
                (Some(r), Some(bind)) => {
                    let cfg = wbc::view::ViewConfig { bind, robot: r.robot.clone(), ..Default::default() };
                    let v = wbc::view::start(&r.net, &cfg)?;
                    println!("wbc view: {} (the runs start when a page connects, in a minute at most)", v.url());
                    let t = std::time::Instant::now();
                    while v.pages() == 0 && t.elapsed() < std::time::Duration::from_secs(60) {
                        std::thread::sleep(std::time::Duration::from_millis(50));
                    }
                    Some(v)
                }
                _ => None,
            };
            let ctx = scenarios::Ctx { variant, out: &out, base: base.as_ref(), seed, remote: remote.as_ref(), quick };
            let result = scenarios::run_named(&name, &ctx, |r| scenarios::print_report(r, json), json);
            if let Some(v) = &shown {
                println!("wbc view: {} goes on showing the robot; Ctrl-C ends it", v.url());
                robot_interface::catch_signals();
                while !robot_interface::stop_requested() {
                    std::thread::sleep(std::time::Duration::from_millis(50));
                }
            }
            drop(shown);
            drop(served);
            result
        }
        Cmd::Adaptive { name, json, out, duration } => {
            for r in adaptive::run_named(&name, &out, duration)? {
                adaptive::print_report(&r, json)?;
            }
            Ok(())
        }
        Cmd::Poc { json, trials, seed, tables, horizons, poc_iterations } => {
            let opts = poc::PocRun { trials, seed, horizons, poc_iterations };
            for section in poc::run_tables(&tables, &opts)? {
                poc::print_section(&section, json)?;
            }
            Ok(())
        }
        Cmd::Sim {
            duration,
            controller,
            realtime,
            rt_priority,
            cpu,
            no_mlock,
            no_poll_idle,
            spin_us,
            config,
            urdf,
            json,
        } => {
            let mut cfg = match &config {
                Some(p) => sim_device::SimConfig::from_json(
                    &std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?,
                )?,
                None => sim_device::SimConfig::default(),
            };
            if urdf.is_some() {
                cfg.urdf = urdf;
            }
            let rt = RealtimeOptions {
                lock_memory: !no_mlock,
                fifo_priority: rt_priority,
                cpu,
                poll_idle: !no_poll_idle,
                spin_us,
            };
            let drive = match controller {
                SimDrive::Idle => sim::Drive::Idle,
                SimDrive::GravityComp => sim::Drive::GravityComp,
            };
            let r = sim::run_sim(&sim::SimRun { config: cfg, drive, duration, realtime: realtime.then_some(rt) })?;
            let text = if json { serde_json::to_string(&r)? } else { serde_json::to_string_pretty(&r)? };
            println!("{text}");
            Ok(())
        }
        Cmd::GravityComp { robot, local, duration, realtime, barrier, json } => {
            let net = Network::default_network().context("finding the name server (yarp.conf)")?;
            let mut wb = robots::remote_icub(&net, &robot, &local)?;
            let timing = match realtime {
                Some(period) => Timing::Realtime { period },
                None => {
                    wb.use_remote_clock_with(&net, "/clock/rpc", &format!("{local}/clock:o"), barrier)?;
                    Timing::Lockstep
                }
            };
            let (stats, m) = gravity::hold_up(&mut wb, timing, duration)?;
            gravity::print_hold_up("remote", &stats, &m, json);
            Ok(())
        }
        Cmd::Serve { config } => {
            let cfg = robot_interface::InterfaceConfig::load(&config)?;
            robot_interface::catch_signals();
            for (name, status) in robot_interface::serve(&cfg, |_| {}, robot_interface::stop_requested)? {
                println!("{}", serde_json::json!({ "device": name, "status": status }));
            }
            Ok(())
        }
        Cmd::View { robot, local, bind, rate, telemetry, urdf, replay } => {
            let cfg = wbc::view::ViewConfig { bind, robot, local, rate_hz: rate, urdf, telemetry };
            let view = match replay {
                Some(file) => wbc::view::start_replay(&file, &cfg)?,
                None => {
                    let net = Network::default_network().context("finding the name server (yarp.conf)")?;
                    wbc::view::start(&net, &cfg)?
                }
            };
            println!("wbc view: {}", view.url());
            robot_interface::catch_signals();
            while !robot_interface::stop_requested() {
                std::thread::sleep(std::time::Duration::from_millis(50));
            }
            Ok(())
        }
        Cmd::NameServer { listen } => {
            let ns = yarp_lite::name::NameServer::start_blocking(listen, None)?;
            eprintln!("wbc: name server at {}", ns.addr());
            robot_interface::catch_signals();
            while !robot_interface::stop_requested() {
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
            Ok(())
        }
        Cmd::BenchRealtime { duration, json, server_only } => {
            bench::bench_realtime(&exe()?, duration, json, server_only)
        }
        Cmd::BenchLockstep { rounds, ticks, json } => {
            bench::print_lockstep(&bench::bench_lockstep(&exe()?, rounds, ticks)?, json);
            Ok(())
        }
        Cmd::BenchStack { ticks, barrier } => bench::bench_stack(ticks, barrier),
    }
}
