//! The closed loop's benchmarks against same-run baselines: the lockstep loop over TCP
//! against the in-process one (`wbc bench-lockstep`), real time over TCP against the server
//! alone (`wbc bench-realtime`), and the loop of `benches/yarp_stack.sh` on our stack
//! (`wbc bench-stack`).

use std::io::Read;
use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use controllers::gravity_comp::{GravityCompConfig, GravityCompensation};
use controllers::{run, RunStats, Timing};
use devices::interfaces::{AxisInfo, ControlModes, Encoders, PositionDirect};
use devices::nwc::{Network, RemoteClock, RemoteControlBoard, RemoteParams};
use devices::proto::lockstep::{self, ReplySpans};
use devices::whole_body::Barrier;
use devices::{ControlMode, Stamp};
use wbi::WholeBodyRobot;

use crate::gravity::{hold_up, print_hold_up, HoldUp};
use crate::robots::{ensure_model, local_icub, remote_icub, ServedRobot};

/// The median (NaN for none).
pub fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// `wbc bench-lockstep`'s figures: per robot, per round, ticks per second and the loop's
/// median; the ratios to the in-process loop of the same round.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct LockstepBench {
    /// Rounds (after one of warm-up).
    pub rounds: usize,
    /// Ticks per robot per round.
    pub ticks: u64,
    /// Ticks per second: the exchange barrier, the streams barrier, in process.
    pub ticks_per_second: [Vec<f64>; 3],
    /// The loop's median (µs), likewise.
    pub loop_p50_us: [Vec<f64>; 3],
    /// Exchange / in-process, per round.
    pub ratio_exchange: Vec<f64>,
    /// Streams / in-process, per round.
    pub ratio_streams: Vec<f64>,
}

/// Gravity compensation on two served robots (one stepped with the `stepWithCommands`
/// exchange, one with YARP's standard streams barrier) and on the simulator in this process,
/// `ticks` ticks on each in turn, `rounds` times after one round of warm-up; `exe` serves.
pub fn bench_lockstep(exe: &Path, rounds: usize, ticks: u64) -> Result<LockstepBench> {
    ensure_model()?;
    if rounds == 0 || ticks == 0 {
        bail!("rounds and ticks must be positive");
    }
    let (a, b) = (ServedRobot::start(exe, |t| t, Stdio::null())?, ServedRobot::start(exe, |t| t, Stdio::null())?);
    let mut exchange = remote_icub(&a.net, "/icubSim", "/wbc")?;
    exchange.use_remote_clock_with(&a.net, "/clock/rpc", "/wbc/clock:o", Barrier::Exchange)?;
    if exchange.barrier() != Barrier::Exchange {
        bail!("the server did not take stepWithCommands");
    }
    let mut streams = remote_icub(&b.net, "/icubSim", "/wbc")?;
    streams.use_remote_clock_with(&b.net, "/clock/rpc", "/wbc/clock:o", Barrier::Streams)?;
    let mut local = local_icub(sim_device::SimConfig::default())?;
    let dt = local.step_size().context("the simulator's step")?;
    let mut ctrl = GravityCompensation::new(GravityCompConfig::default());
    let mut out = LockstepBench { rounds, ticks, ..Default::default() };
    for r in 0..=rounds {
        for (k, robot) in [&mut exchange, &mut streams, &mut local].into_iter().enumerate() {
            let s = run(&mut ctrl, robot, Timing::Lockstep, ticks as f64 * dt)?;
            // Round 0 warms up (caches, connections, the controller's first solve).
            if r > 0 {
                out.ticks_per_second[k].push(s.ticks_per_second);
                out.loop_p50_us[k].push(s.loop_p50_us);
            }
        }
    }
    let ratio = |k: usize| -> Vec<f64> {
        out.ticks_per_second[k].iter().zip(&out.ticks_per_second[2]).map(|(a, b)| a / b).collect()
    };
    (out.ratio_exchange, out.ratio_streams) = (ratio(0), ratio(1));
    Ok(out)
}

/// Prints [`LockstepBench`] as a markdown table, or one JSON object.
pub fn print_lockstep(b: &LockstepBench, json: bool) {
    let (tps, p50) = (&b.ticks_per_second, &b.loop_p50_us);
    if json {
        println!(
            "{}",
            serde_json::json!({
                "rounds": b.rounds, "ticks": b.ticks,
                "ticks_per_second": { "exchange": tps[0], "streams": tps[1], "in_process": tps[2] },
                "loop_p50_us": { "exchange": p50[0], "streams": p50[1], "in_process": p50[2] },
                "ratio_exchange": b.ratio_exchange, "ratio_streams": b.ratio_streams,
                "median_ratio_exchange": median(&b.ratio_exchange), "median_ratio_streams": median(&b.ratio_streams),
            })
        );
        return;
    }
    println!("| round | exchange ticks/s (p50 µs) | streams ticks/s (p50 µs) | in-process ticks/s (p50 µs) | exchange / in-process | streams / in-process |");
    println!("|---|---|---|---|---|---|");
    let row = |label: String, v: [f64; 8]| {
        println!(
            "| {label} | {:.0} ({:.0}) | {:.0} ({:.0}) | {:.0} ({:.0}) | {:.2} | {:.2} |",
            v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7]
        )
    };
    for i in 0..b.rounds {
        row(
            (i + 1).to_string(),
            [tps[0][i], p50[0][i], tps[1][i], p50[1][i], tps[2][i], p50[2][i], b.ratio_exchange[i], b.ratio_streams[i]],
        );
    }
    row(
        "median".into(),
        [
            median(&tps[0]),
            median(&p50[0]),
            median(&tps[1]),
            median(&p50[1]),
            median(&tps[2]),
            median(&p50[2]),
            median(&b.ratio_exchange),
            median(&b.ratio_streams),
        ],
    );
}

/// Real time over TCP: the simulated iCub at 1 kHz against the wall clock in a served
/// process, gravity compensation here following its ticks (`server_only`: no controller);
/// prints the client's loop figures and the server's late ticks and command lateness.
pub fn bench_realtime(exe: &Path, duration: f64, json: bool, server_only: bool) -> Result<()> {
    ensure_model()?;
    let mut served =
        ServedRobot::start(exe, |t| t.replacen("clock = \"lockstep\"", "clock = \"realtime\"", 1), Stdio::piped())?;
    let run: Option<(RunStats, HoldUp)> = if server_only {
        std::thread::sleep(Duration::from_secs_f64(duration));
        None
    } else {
        let mut wb = remote_icub(&served.net, "/icubSim", "/wbc")?;
        Some(hold_up(&mut wb, Timing::Follow { period: 0.001 }, duration)?)
    };
    // SIGTERM: the server prints its status and unregisters its ports.
    served.process.terminate();
    let mut out = String::new();
    if let Some(mut o) = served.process.0.stdout.take() {
        o.read_to_string(&mut out)?;
    }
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
        return Ok(());
    }
    if let Some((stats, m)) = &run {
        print_hold_up("real time over TCP (following the server's ticks)", stats, m, false);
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
    Ok(())
}

/// The loop of `benches/yarp_stack.sh` on our stack, against a server already running
/// (found through `yarp.conf`): each tick read the `all_joints` encoders of the tick stepped
/// to, stream position-direct references holding the initial posture, step one tick. Prints
/// one JSON line.
pub fn bench_stack(ticks: u64, barrier: Barrier) -> Result<()> {
    let net = Network::default_network().context("finding the name server (yarp.conf)")?;
    let mut params = RemoteParams::new("/icubSim/all_joints", "/wbcstack/all_joints");
    params.state_carrier = Some("fast_tcp".into());
    let mut b = RemoteControlBoard::connect(&net, params)?;
    let mut clock = RemoteClock::connect(&net, "/clock/rpc", "/wbcstack/clock:o")?;
    let n = b.axes();
    let mut q0 = vec![0.0; n];
    let mut q = vec![0.0; n];
    Encoders::encoders(&b, &mut q0)?;
    b.set_control_modes(&vec![ControlMode::PositionDirect; n])?;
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
                clock.exchange(&req, &mut reply, &mut spans)?;
                b.clear_deferred();
                b.accept_state(&reply[spans.states[0].clone()], Stamp::new(spans.count, spans.time))?;
            }
            Barrier::Streams => {
                b.flush(Duration::from_secs(5))?;
                let last = b.stamp()?;
                clock.step_and_wait(1)?;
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
