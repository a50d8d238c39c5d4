//! `icub-sim`: runs the simulated iCub standing on both feet, idle or under PD + gravity
//! compensation, and reports how well it stands and how fast it runs. The controller is
//! `controllers::gravity_comp::GravityCompensation`, driven through the Whole-Body Interface
//! over the simulator (`sim_device::whole_body`), as it drives a robot over the network.

use anyhow::{bail, Context, Result};
use clap::{Parser, ValueEnum};
use sim_device::clock::{self, ClockMode, RealtimeOptions};
use sim_device::whole_body::{control, gravity_compensated, sim_of, whole_body};
use sim_device::{Foot, SimConfig, SimRobot};
use std::time::Duration;
use wbi::{ControlMode, JointSelector, WholeBodyActuators};

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Controller {
    /// Every joint idle: the robot falls like a rag doll.
    Idle,
    /// PD + gravity and contact-force compensation through the torque interface (§6.1.2.2).
    GravityComp,
}

/// Simulated torque-controlled iCub (rapier3d, 1 kHz firmware emulation, F/T sensors and
/// torque estimation). Prints a summary, or one JSON object with --json.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Args {
    /// Simulated seconds to run.
    #[arg(long, default_value_t = 10.0)]
    duration: f64,
    /// What drives the joints.
    #[arg(long, value_enum, default_value_t = Controller::GravityComp)]
    controller: Controller,
    /// Advance as fast as possible, deterministically (the default).
    #[arg(long, conflicts_with = "realtime")]
    lockstep: bool,
    /// Advance at 1 kHz against the wall clock, counting overruns.
    #[arg(long)]
    realtime: bool,
    /// Real time: SCHED_FIFO priority of the stepping thread (1-99; 0 leaves the scheduler alone).
    #[arg(long, default_value_t = 80, value_parser = clap::value_parser!(i32).range(0..=99))]
    rt_priority: i32,
    /// Real time: pin the stepping thread to this CPU.
    #[arg(long)]
    cpu: Option<usize>,
    /// Real time: do not lock memory (mlockall).
    #[arg(long)]
    no_mlock: bool,
    /// Real time: let idle CPUs halt (no /dev/cpu_dma_latency request); wake-ups get slower.
    #[arg(long)]
    no_poll_idle: bool,
    /// Real time: busy-wait this many microseconds before each deadline instead of sleeping.
    #[arg(long, default_value_t = 200)]
    spin_us: u64,
    /// Simulator configuration (JSON; see sim_device::SimConfig). Default: built-in iCub.
    #[arg(long)]
    config: Option<String>,
    /// The URDF (default: $ICUB_URDF, then the icub-models Python package).
    #[arg(long)]
    urdf: Option<String>,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
    /// Instead of simulating, spin for this many seconds reading the clock and report how
    /// often the machine took the CPU away for over 0.5 and 1 ms: the overruns no real-time
    /// loop can avoid here.
    #[arg(long, value_name = "SECONDS")]
    probe_stalls: Option<f64>,
}

fn main() {
    if let Err(e) = run() {
        eprintln!("icub-sim: {e:#}");
        std::process::exit(1);
    }
}

fn run() -> Result<()> {
    let args = Args::parse();
    let rt = RealtimeOptions {
        lock_memory: !args.no_mlock,
        fifo_priority: (args.rt_priority > 0).then_some(args.rt_priority),
        cpu: args.cpu,
        poll_idle: !args.no_poll_idle,
        spin: Duration::from_micros(args.spin_us),
    };
    if let Some(secs) = args.probe_stalls {
        if !(secs.is_finite() && secs > 0.0) {
            bail!("--probe-stalls must be a positive number of seconds");
        }
        let (p, setup) = clock::probe_stalls(Duration::from_secs_f64(secs), Some(&rt));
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
    if !(args.duration.is_finite() && args.duration > 0.0) {
        bail!("--duration must be a positive number of seconds");
    }
    let mut config = match &args.config {
        Some(p) => SimConfig::from_json(&std::fs::read_to_string(p).with_context(|| format!("reading {p}"))?)?,
        None => SimConfig::default(),
    };
    if args.urdf.is_some() {
        config.urdf = args.urdf.clone();
    }
    let robot = SimRobot::new(config).context("building the simulator")?;
    let mode = if args.realtime { ClockMode::Realtime(rt) } else { ClockMode::Lockstep };
    let model = robot.model().clone();
    let mg = model.total_mass() * model.gravity.norm();
    let mut base0 = robot.state().base.pos;
    let start_height = base0.z;
    let settle = 1.0_f64.min(args.duration / 2.0);
    let (mut wb, mut controller) = match args.controller {
        Controller::Idle => {
            let mut wb = whole_body(robot)?;
            wb.set_control_mode(JointSelector::All, ControlMode::Idle)?;
            (wb, None)
        }
        Controller::GravityComp => {
            let (wb, c) = gravity_compensated(robot)?;
            (wb, Some(c))
        }
    };

    // What the run measures after settling.
    let mut max_ft_err: f64 = 0.0;
    let mut max_tau_err: f64 = 0.0;
    let mut fz_sum = 0.0;
    let mut fz_n = 0u64;
    let mut max_fz_err: f64 = 0.0;
    let mut max_drift: f64 = 0.0;
    let mut lowest_base: f64 = f64::INFINITY;
    let stats = clock::run(&mut wb, mode, args.duration, |wb| {
        if let Some(c) = controller.as_mut() {
            control(wb, c)?;
        }
        let r = sim_of(wb)?;
        if r.time() >= settle {
            let st = r.state();
            if fz_n == 0 {
                // Drift is measured from where the robot stands once its feet have settled.
                base0 = st.base.pos;
            }
            max_drift = max_drift.max((st.base.pos - base0).norm());
            lowest_base = lowest_base.min(st.base.pos.z);
            let fz = r.total_contact_force_z();
            fz_sum += fz;
            fz_n += 1;
            max_fz_err = max_fz_err.max((fz / mg - 1.0).abs());
            let est = r.estimated_joint_torques();
            let truth = r.true_joint_torques();
            max_tau_err = max_tau_err.max((est - truth).amax());
            max_ft_err = max_ft_err.max(r.static_ft_force_error()?);
        }
        Ok(())
    })?;
    let robot = sim_of(&mut wb)?;
    let fz_ratio = if fz_n > 0 { fz_sum / fz_n as f64 / mg } else { 0.0 };
    let base = robot.state().base.pos;
    let lf = robot.foot_wrench(Foot::Left);
    let rf = robot.foot_wrench(Foot::Right);
    let json = serde_json::json!({
        "controller": format!("{:?}", args.controller).to_lowercase(),
        "mode": if args.realtime { "realtime" } else { "lockstep" },
        "steps": stats.steps,
        "sim_time_s": stats.sim_time,
        "wall_time_s": stats.wall_time,
        "real_time_factor": stats.real_time_factor(),
        "firmware_overruns": stats.overruns,
        "overrun_stalls": stats.stalls,
        "overrun_compute": stats.compute_overruns(),
        "max_lateness_us": stats.max_lateness * 1e6,
        "p50_step_us": stats.p50_step * 1e6,
        "p99_step_us": stats.p99_step * 1e6,
        "p999_step_us": stats.p999_step * 1e6,
        "max_step_us": stats.max_step * 1e6,
        "realtime_applied": stats.setup.applied,
        "realtime_refused": stats.setup.refused,
        "base_drift_m": max_drift,
        "base_height_m": base.z,
        "final_base_drift_m": (base - base0).norm(),
        "settling_sink_m": start_height - base0.z,
        "contact_force_z_over_mg": fz_ratio,
        "max_contact_force_z_error": max_fz_err,
        "left_foot_fz_n": lf[2],
        "right_foot_fz_n": rf[2],
        "max_ft_error_n": max_ft_err,
        "max_torque_estimate_error_nm": max_tau_err,
        "settle_s": settle,
    });
    if args.json {
        println!("{json}");
    } else {
        println!("{}", serde_json::to_string_pretty(&json)?);
    }
    Ok(())
}
