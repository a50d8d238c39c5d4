//! What every balancing scenario run shares: the variant, the simulator it asks for, where the
//! robot is (in-process or served), and one run of a controller on a fresh robot, logged with
//! its metrics.

use anyhow::Result;
use controllers::balancing::BalancingConfig;
use devices::nwc::{Network, RemoteClock, RemoteWrench};
use devices::whole_body::{WholeBody, WholeBodyConfig};
use sim_device::{SimConfig, SimRobot};
use wbi::WholeBodyRobot;

use super::balance::{self, Push, RunController, RunSpec};
use crate::report::files::write_outputs;
use crate::report::metrics::real_patches;
use crate::report::{metrics, Log, Metrics, Report};

/// When the gains under test take over on one foot in the zero-dynamics probes (s).
pub const ONE_FOOT_HANDOVER: f64 = 7.0;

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
    /// Where each run publishes its telemetry (for `wbc view`).
    pub telemetry: Option<devices::telemetry::TelemetryWriter>,
    /// Pace each run to the wall clock (to be watched).
    pub pace: bool,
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
    /// The simulator of this context's variant and seed (`idealized`: see [`sim_config`]).
    pub fn sim(&self, idealized: bool) -> SimConfig {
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
        pace: ctx.remote.is_some_and(|r| r.pace),
        telemetry: ctx.remote.and_then(|r| r.telemetry.as_ref()),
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

/// The variant's name.
pub fn variant_name(v: Variant) -> &'static str {
    match v {
        Variant::ModelError => "model-error",
        Variant::Noise => "noise",
        Variant::Delay => "delay",
    }
}

/// Writes a run's outputs and lists them in the report.
pub fn write(r: &mut Report, out: &std::path::Path, o: &Outcome) -> Result<()> {
    for p in write_outputs(out, &o.log, &o.metrics, &o.model)? {
        r.outputs.push(p.display().to_string());
    }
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
        foot_lift: Some(FootLift {
            foot: "r_sole".into(),
            start: 3.5,
            transfer: 1.5,
            load_transfer: Default::default(),
        }),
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
