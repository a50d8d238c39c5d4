//! Balancing runs of `wbc` (the demo and the scenarios): momentum-based balancing on a
//! Whole-Body Interface, a log of every control tick, the run's metrics, a CSV and an SVG of
//! what the thesis's figures show. Every output carries its commit, seed and configuration.

use std::cell::RefCell;
use std::io::Write;
use std::path::Path;
use std::rc::Rc;

use anyhow::{Context, Result};
use controllers::balancing::{BalancingConfig, MomentumBalancing};
use controllers::contact::{centre_of_pressure, ContactPatch};
use controllers::wrench_qp::ContactPose;
use controllers::{run, ControlError, Controller, RunStats, Timing};
use devices::wholebody::WholeBody;
use nalgebra::{Vector3, Vector6};
use wbi::spatial::Se3;
use wbi::{Time, WholeBodyRobot};

/// The commit this binary was built from (`git describe` at build time).
pub const COMMIT: &str = env!("WBC_COMMIT");

/// One foot at one control tick.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct FootSample {
    /// The controller's wrench: normal force (N) and CoP (m, in the foot's contact frame).
    pub fz: f64,
    /// Its CoP.
    pub cop: Option<(f64, f64)>,
    /// What the robot's sensors say (the WBI's F/T-based contact wrench): normal force.
    pub fz_measured: f64,
    /// Its CoP.
    pub cop_measured: Option<(f64, f64)>,
    /// The simulator's truth (in-process runs only): normal force, CoP.
    pub fz_true: Option<f64>,
    /// The true CoP.
    pub cop_true: Option<(f64, f64)>,
    /// How far the sole has slid horizontally from where it started (m; truth).
    pub slip: Option<f64>,
    /// How far the sole frame's origin has risen from where it started (m; truth).
    pub lift: Option<f64>,
}

/// One control tick.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Sample {
    /// Robot time (s).
    pub t: f64,
    /// CoM and its reference (m, world).
    pub com: [f64; 3],
    /// The reference.
    pub com_ref: [f64; 3],
    /// `‖H − H_r‖`, `H_r = (m ẋ_r, 0)`: the momentum error (kg m/s and kg m²/s together).
    pub momentum_error: f64,
    /// `‖q − q_r‖` (rad).
    pub posture_error: f64,
    /// `‖τ‖` and `max |τ_i|` (N m).
    pub torque_norm: f64,
    /// The largest.
    pub torque_max: f64,
    /// Whether the QP was relaxed (the demand not met).
    pub relaxed: bool,
    /// The feet, in the controller's order.
    pub feet: Vec<FootSample>,
    /// The true base height (in-process runs only, m).
    pub base_z: Option<f64>,
}

/// What a run records, and what it was.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Log {
    /// The run's name (scenario and variant).
    pub name: String,
    /// The commit, the seed, the configurations.
    pub meta: serde_json::Value,
    /// The feet's names.
    pub feet: Vec<String>,
    /// The ticks.
    pub samples: Vec<Sample>,
}

/// The real (unshrunk) patch of each foot, for the CoP margins.
fn real_patches(model: &wbi::Model, feet: &[String]) -> Result<Vec<ContactPatch>> {
    feet.iter().map(|f| ContactPatch::from_sole_box(model, f).with_context(|| format!("the patch of {f}"))).collect()
}

/// The CoP, in a patch's contact frame, of a wrench given world-aligned about the sole
/// frame's origin (force first), the contact frame at `pose`.
pub fn cop_of_sole_wrench(patch: &ContactPatch, pose: &ContactPose, w: &Vector6<f64>) -> Option<(f64, f64)> {
    let (f, m) = (w.fixed_rows::<3>(0).into_owned(), w.fixed_rows::<3>(3).into_owned());
    // The sole's origin in world: the contact origin minus the patch's offset.
    let sole = pose.pos - pose.rot * patch.placement.pos;
    let m_c = m - (pose.pos - sole).cross(&f);
    let (fc, mc) = (pose.rot.transpose() * f, pose.rot.transpose() * m_c);
    centre_of_pressure(&Vector6::new(fc.x, fc.y, fc.z, mc.x, mc.y, mc.z))
}

/// Distance of a CoP inside a patch's rectangle to its nearest edge (m; negative outside).
pub fn edge_distance(patch: &ContactPatch, cop: (f64, f64)) -> f64 {
    let (x, y) = cop;
    (x + patch.x.0).min(patch.x.1 - x).min(y + patch.y.0).min(patch.y.1 - y)
}

/// The balancing controller, logging each step into a shared [`Log`]; `measured` holds the
/// robot's contact wrenches of the update the step ran on (filled by the run's tick hook).
pub struct Logged {
    /// The controller.
    pub inner: MomentumBalancing,
    log: Rc<RefCell<Log>>,
    measured: Rc<RefCell<Vec<Vector6<f64>>>>,
    /// At this time (s), a new controller with this configuration takes over, configured
    /// on the robot as it is then (its references start there).
    handover: Option<(f64, BalancingConfig)>,
}

impl Logged {
    /// Wraps a controller.
    pub fn new(inner: MomentumBalancing, log: Rc<RefCell<Log>>, measured: Rc<RefCell<Vec<Vector6<f64>>>>) -> Logged {
        Logged { inner, log, measured, handover: None }
    }

    /// From `at` (s, the run's time), `cfg` takes over (see [`RunSpec::handover`]).
    pub fn with_handover(mut self, handover: Option<(f64, BalancingConfig)>) -> Logged {
        self.handover = handover;
        self
    }
}

impl Controller for Logged {
    fn configure(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        self.inner.configure(robot)
    }
    fn start(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        self.inner.start(robot)
    }
    fn step(&mut self, t: Time, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        if self.handover.as_ref().is_some_and(|(at, _)| t.0 + 1e-9 >= *at) {
            if let Some((_, cfg)) = self.handover.take() {
                self.inner = MomentumBalancing::new(cfg);
                self.inner.configure(robot)?;
                self.inner.start(robot)?;
            }
        }
        self.inner.step(t, robot)?;
        let s = self.inner.status();
        let mass = robot.model().total_mass();
        let mut h_err = s.momentum;
        for r in 0..3 {
            h_err[r] -= mass * s.com_ref_velocity[r];
        }
        let tau = self.inner.torques();
        let measured = self.measured.borrow();
        // One entry per configured foot; those out of contact stay empty.
        let mut feet = vec![FootSample::default(); self.inner.config().feet.len()];
        for (((&k, p), f), pose) in self
            .inner
            .contact_feet()
            .iter()
            .zip(self.inner.patches())
            .zip(self.inner.wrenches())
            .zip(self.inner.contact_poses())
        {
            let (fz_measured, cop_measured) = match measured.get(k) {
                Some(w) => ((pose.rot.transpose() * w.fixed_rows::<3>(0)).z, cop_of_sole_wrench(p, pose, w)),
                None => (0.0, None),
            };
            feet[k] =
                FootSample { fz: f[2], cop: centre_of_pressure(f), fz_measured, cop_measured, ..Default::default() };
        }
        self.log.borrow_mut().samples.push(Sample {
            t: t.0,
            com: s.com.into(),
            com_ref: s.com_ref.into(),
            momentum_error: h_err.norm(),
            posture_error: s.posture_error,
            torque_norm: tau.iter().map(|v| v * v).sum::<f64>().sqrt(),
            torque_max: tau.iter().fold(0.0f64, |m, v| m.max(v.abs())),
            relaxed: s.relaxed.is_some(),
            feet,
            base_z: None,
        });
        Ok(())
    }
    fn stop(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        self.inner.stop(robot)
    }
}

/// A horizontal push through the simulator's external-wrench port.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Push {
    /// Start (s of robot time).
    pub at: f64,
    /// Force (N, world).
    pub force: [f64; 3],
    /// Duration (s).
    pub duration: f64,
}

/// What a balancing run is asked to do.
pub struct RunSpec<'a> {
    /// Its name.
    pub name: String,
    /// The controller's configuration.
    pub config: BalancingConfig,
    /// Simulated seconds.
    pub duration: f64,
    /// Robot steps per control step (10: 100 Hz over the 1 kHz firmware).
    pub ticks: u32,
    /// Robot steps the references arrive late (0: none).
    pub delay: u32,
    /// Pushes on the chest (in-process only).
    pub pushes: &'a [Push],
    /// Where the pushes go when the simulator is not in this process: its
    /// `applyExternalWrench` RPC port.
    pub push_via: Option<&'a std::cell::RefCell<yarp_lite::RpcClient>>,
    /// A second controller taking over at a time (s), configured on the robot as it is then
    /// (e.g. the plain gains once on one foot).
    pub handover: Option<(f64, BalancingConfig)>,
    /// What else to record in the outputs (seed, simulator configuration...).
    pub meta: serde_json::Value,
    /// Print a line of metrics each simulated second.
    pub progress: bool,
}

/// One progress line.
fn print_progress(x: &Sample) {
    let e = (Vector3::from(x.com) - Vector3::from(x.com_ref)).norm();
    let cops: Vec<String> = x
        .feet
        .iter()
        .map(|f| match f.cop {
            Some((a, b)) => format!("({:+.1}, {:+.1}) mm at {:.0} N", a * 1e3, b * 1e3, f.fz),
            None => "none".into(),
        })
        .collect();
    println!(
        "  t = {:5.2} s  CoM error {:6.2} mm  ‖H − H_r‖ {:.3}  ‖q − q_r‖ {:.3} rad  max |τ| {:5.1} N m  CoPs {}{}",
        x.t,
        e * 1e3,
        x.momentum_error,
        x.posture_error,
        x.torque_max,
        cops.join(", "),
        if x.relaxed { "  (QP relaxed)" } else { "" }
    );
}

/// Runs the balancing controller in lockstep on `wb` and logs it; with the simulator
/// in-process (`truth`), also its ground truth. Returns the loop's stats, the log, and the
/// error that stopped the run early, if any (a fall is not an error: the metrics show it).
pub fn run_balancing(wb: &mut WholeBody, spec: &RunSpec, truth: bool) -> Result<(RunStats, Log, Option<String>)> {
    let feet = spec.config.feet.clone();
    let log = Rc::new(RefCell::new(Log {
        name: spec.name.clone(),
        meta: serde_json::json!({
            "commit": COMMIT,
            "controller": spec.config,
            "control_rate_hz": 1.0 / (spec.ticks as f64 * wb.step_size().unwrap_or(0.001)),
            "command_delay_ticks": spec.delay,
            "run": spec.meta,
        }),
        feet: feet.clone(),
        samples: Vec::with_capacity((spec.duration * 1000.0 / spec.ticks as f64) as usize + 2),
    }));
    let measured = Rc::new(RefCell::new(Vec::new()));
    let mut c = Logged::new(MomentumBalancing::new(spec.config.clone()), log.clone(), measured.clone())
        .with_handover(spec.handover.clone());
    let patches = real_patches(wb.model(), &feet)?;
    let mut start: Vec<Option<Se3>> = vec![None; feet.len()];
    let mut fallen = None;
    let mut pushed = vec![false; spec.pushes.len()];
    let stats = run(
        &mut c,
        wb,
        Timing::LockstepEvery { ticks: spec.ticks, delay: spec.delay },
        spec.duration,
        |_, t, robot| {
            if spec.progress {
                let l = log.borrow();
                if let Some(x) = l.samples.last() {
                    let n = l.samples.len();
                    if n == 1 || (x.t + 1e-9).floor() > (l.samples[n - 2].t + 1e-9).floor() {
                        print_progress(x);
                    }
                }
            }
            // The wrenches the next step logs as measured: this update's.
            {
                let (w, _) = robot.contact_wrenches();
                let mut m = measured.borrow_mut();
                m.clear();
                m.extend_from_slice(w);
            }
            if !truth {
                if let Some(port) = spec.push_via {
                    for (k, p) in spec.pushes.iter().enumerate() {
                        if !pushed[k] && t.0 + 1e-9 >= p.at {
                            pushed[k] = true;
                            // At the chest link's origin, world axes: link fx fy fz tx ty tz duration.
                            let mut b = yarp_lite::Bottle::new();
                            b.push(yarp_lite::Value::String("chest".into()));
                            for v in [p.force[0], p.force[1], p.force[2], 0.0, 0.0, 0.0, p.duration] {
                                b.push(yarp_lite::Value::Float64(v));
                            }
                            let reply =
                                port.borrow_mut().call(&b).map_err(|e| ControlError::Computation(e.to_string()))?;
                            if reply.get(0).and_then(yarp_lite::Value::as_vocab) != Some(devices::proto::vocab::OK) {
                                return Err(ControlError::Computation(format!("applyExternalWrench answered {reply}")));
                            }
                        }
                    }
                }
                return Ok(());
            }
            let sim = sim_device::whole_body::sim_of(robot).map_err(|e| ControlError::Computation(e.to_string()))?;
            for (k, p) in spec.pushes.iter().enumerate() {
                if !pushed[k] && t.0 + 1e-9 >= p.at {
                    pushed[k] = true;
                    use devices::interfaces::Simulation;
                    sim.apply_external_wrench("chest", [p.force[0], p.force[1], p.force[2], 0.0, 0.0, 0.0], p.duration)
                        .map_err(|e| ControlError::Computation(e.to_string()))?;
                }
            }
            let base_z = sim.state().base.pos.z;
            if base_z < 0.45 && fallen.is_none() {
                fallen = Some(t.0);
            }
            let mut l = log.borrow_mut();
            let Some(last) = l.samples.last_mut() else { return Ok(()) };
            last.base_z = Some(base_z);
            for (k, name) in feet.iter().enumerate() {
                let Some(x) = sim.frame_pose(name) else { continue };
                let x0 = *start[k].get_or_insert(x);
                let foot = if name.starts_with('l') { sim_device::Foot::Left } else { sim_device::Foot::Right };
                let w = Vector6::from(sim.foot_wrench(foot));
                let cp = patches[k].world_pose(&x);
                let pose = ContactPose { rot: cp.rot, pos: cp.pos };
                if let Some(fs) = last.feet.get_mut(k) {
                    fs.fz_true = Some((pose.rot.transpose() * w.fixed_rows::<3>(0)).z);
                    fs.cop_true = cop_of_sole_wrench(&patches[k], &pose, &w);
                    fs.slip = Some(((x.pos - x0.pos).xy()).norm());
                    fs.lift = Some(x.pos.z - x0.pos.z);
                }
            }
            Ok(())
        },
    );
    let (stats, err) = match stats {
        Ok(s) => (s, None),
        Err(e) => (RunStats::default(), Some(e.to_string())),
    };
    drop(c);
    let mut log = Rc::try_unwrap(log).map_err(|_| anyhow::anyhow!("log still shared"))?.into_inner();
    if !truth {
        // Without the simulator's base: fallen when the CoM (as the controller estimates it)
        // has dropped 0.1 m below where it started.
        let z0 = log.samples.first().map(|x| x.com[2]);
        fallen = z0.and_then(|z0| log.samples.iter().find(|x| x.com[2] < z0 - 0.1).map(|x| x.t));
    }
    if let Some(t) = fallen {
        log.meta["fell_at"] = serde_json::json!(t);
    }
    Ok((stats, log, err))
}

/// The metrics of a run.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Metrics {
    /// Ticks logged and simulated seconds.
    pub ticks: usize,
    /// Simulated time reached (s).
    pub time: f64,
    /// The CoM's tracking error: RMS and worst (m).
    pub com_rms: f64,
    /// Worst.
    pub com_worst: f64,
    /// The smallest distance of a CoP to its foot's real edge (m), as the controller asked
    /// it, as the F/T sensors measured it, and as it truly was (in-process).
    pub cop_margin_desired: f64,
    /// Measured.
    pub cop_margin_measured: f64,
    /// True (in-process).
    pub cop_margin_true: Option<f64>,
    /// The momentum error: worst, and RMS over the last second.
    pub momentum_error_worst: f64,
    /// RMS over the last second.
    pub momentum_error_final: f64,
    /// The posture error: worst, and the slope of its linear fit over the run (rad/s).
    pub posture_worst: f64,
    /// Slope.
    pub posture_growth: f64,
    /// The largest torque (N m).
    pub torque_max: f64,
    /// Ticks where the QP was relaxed.
    pub relaxed_ticks: usize,
    /// The largest slide and lift of a sole in the contact set from where it started (m;
    /// in-process).
    pub foot_slip: Option<f64>,
    /// Lift.
    pub foot_lift: Option<f64>,
    /// Whether the robot stayed up (in-process: the base above 0.45 m; else: the run ended).
    pub upright: bool,
    /// Until when the trends (posture growth, final momentum error) are taken: the run's end,
    /// or half a second before a fall.
    pub upright_time: f64,
}

/// Least-squares slope of `y` against `x`.
pub fn slope(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len() as f64;
    if x.len() < 2 {
        return 0.0;
    }
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let sxx: f64 = x.iter().map(|a| (a - mx) * (a - mx)).sum();
    if sxx > 0.0 {
        sxy / sxx
    } else {
        0.0
    }
}

/// The metrics of a log; `patches` are the feet's real patches.
pub fn metrics(log: &Log, patches: &[ContactPatch], completed: bool) -> Metrics {
    let s = &log.samples;
    let mut m = Metrics { ticks: s.len(), time: s.last().map_or(0.0, |x| x.t), ..Default::default() };
    if s.is_empty() {
        return m;
    }
    let e: Vec<f64> = s.iter().map(|x| (Vector3::from(x.com) - Vector3::from(x.com_ref)).norm()).collect();
    m.com_rms = (e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt();
    m.com_worst = e.iter().cloned().fold(0.0, f64::max);
    let (mut dd, mut dm, mut dt) = (f64::INFINITY, f64::INFINITY, None::<f64>);
    let (mut slip, mut lift) = (None::<f64>, None::<f64>);
    for x in s {
        for (k, f) in x.feet.iter().enumerate() {
            let Some(p) = patches.get(k) else { continue };
            // A foot out of the contact set (lifted) is not judged.
            if f.cop.is_none() && f.fz == 0.0 {
                continue;
            }
            if let Some(c) = f.cop {
                dd = dd.min(edge_distance(p, c));
            }
            if let Some(c) = f.cop_measured.filter(|_| f.fz_measured > 20.0) {
                dm = dm.min(edge_distance(p, c));
            }
            if let Some(c) = f.cop_true.filter(|_| f.fz_true.unwrap_or(0.0) > 20.0) {
                let d = edge_distance(p, c);
                dt = Some(dt.map_or(d, |v: f64| v.min(d)));
            }
            if let Some(v) = f.slip {
                slip = Some(slip.map_or(v, |a: f64| a.max(v)));
            }
            if let Some(v) = f.lift {
                lift = Some(lift.map_or(v, |a: f64| a.max(v)));
            }
        }
    }
    m.cop_margin_desired = dd;
    m.cop_margin_measured = dm;
    m.cop_margin_true = dt;
    m.foot_slip = slip;
    m.foot_lift = lift;
    m.momentum_error_worst = s.iter().map(|x| x.momentum_error).fold(0.0, f64::max);
    m.upright = completed && log.meta.get("fell_at").is_none();
    // The trends are over the time the robot stood: up to half a second before a fall (or
    // before the run stopped).
    let t_end = match log.meta.get("fell_at").and_then(|v| v.as_f64()) {
        Some(t) => t - 0.5,
        None if !completed => m.time - 0.5,
        None => m.time,
    };
    m.upright_time = t_end.max(0.0);
    let last: Vec<f64> = s.iter().filter(|x| x.t >= t_end - 1.0 && x.t <= t_end).map(|x| x.momentum_error).collect();
    m.momentum_error_final = (last.iter().map(|v| v * v).sum::<f64>() / last.len().max(1) as f64).sqrt();
    m.posture_worst = s.iter().map(|x| x.posture_error).fold(0.0, f64::max);
    let t: Vec<f64> = s.iter().filter(|x| x.t <= t_end).map(|x| x.t).collect();
    let p: Vec<f64> = s.iter().filter(|x| x.t <= t_end).map(|x| x.posture_error).collect();
    m.posture_growth = slope(&t, &p);
    m.torque_max = s.iter().map(|x| x.torque_max).fold(0.0, f64::max);
    m.relaxed_ticks = s.iter().filter(|x| x.relaxed).count();
    m
}

/// The log as CSV, with the run's metadata as `#` comment lines first.
pub fn write_csv(path: &Path, log: &Log) -> Result<()> {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).with_context(|| format!("{}", path.display()))?);
    writeln!(f, "# {}", log.name)?;
    writeln!(f, "# {}", serde_json::to_string(&log.meta)?)?;
    write!(f, "t,com_x,com_y,com_z,com_ref_x,com_ref_y,com_ref_z,momentum_error,posture_error,torque_norm,torque_max,relaxed,base_z")?;
    for name in &log.feet {
        for col in [
            "fz",
            "cop_x",
            "cop_y",
            "fz_measured",
            "cop_x_measured",
            "cop_y_measured",
            "fz_true",
            "cop_x_true",
            "cop_y_true",
            "slip",
            "lift",
        ] {
            write!(f, ",{name}_{col}")?;
        }
    }
    writeln!(f)?;
    let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.6e}"));
    for x in &log.samples {
        write!(
            f,
            "{:.4},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{},{}",
            x.t,
            x.com[0],
            x.com[1],
            x.com[2],
            x.com_ref[0],
            x.com_ref[1],
            x.com_ref[2],
            x.momentum_error,
            x.posture_error,
            x.torque_norm,
            x.torque_max,
            x.relaxed as u8,
            opt(x.base_z)
        )?;
        for fs in &x.feet {
            write!(
                f,
                ",{:.6e},{},{},{:.6e},{},{},{},{},{},{},{}",
                fs.fz,
                opt(fs.cop.map(|c| c.0)),
                opt(fs.cop.map(|c| c.1)),
                fs.fz_measured,
                opt(fs.cop_measured.map(|c| c.0)),
                opt(fs.cop_measured.map(|c| c.1)),
                opt(fs.fz_true),
                opt(fs.cop_true.map(|c| c.0)),
                opt(fs.cop_true.map(|c| c.1)),
                opt(fs.slip),
                opt(fs.lift)
            )?;
        }
        writeln!(f)?;
    }
    Ok(())
}

/// The run's figure (SVG): CoM tracking, the CoPs inside the feet, the momentum error, the
/// joint-error norm, the torques and the contact forces; the caption names the run, its
/// commit and its seed.
pub fn plot_svg(path: &Path, log: &Log, patches: &[ContactPatch], caption: &str) -> Result<()> {
    use plotters::prelude::*;
    let root = SVGBackend::new(path, (1500, 1000)).into_drawing_area();
    root.fill(&WHITE)?;
    let (title, body) = root.split_vertically(40);
    title.draw(&Text::new(caption.to_string(), (10, 12), ("sans-serif", 16).into_font()))?;
    let panels = body.split_evenly((2, 3));
    let s = &log.samples;
    let t_max = s.last().map_or(1.0, |x| x.t).max(1e-3);
    let t0 = s.first().map_or(0.0, |x| x.t);
    let colors = [RED, BLUE, GREEN, MAGENTA, CYAN, BLACK];
    let series = |area: &DrawingArea<SVGBackend, plotters::coord::Shift>,
                  title: &str,
                  ylabel: &str,
                  lines: Vec<(String, Vec<(f64, f64)>)>|
     -> Result<()> { time_series_panel(area, title, ylabel, (t0, t_max), lines, &colors, true) };
    // 1. CoM tracking (the axis that moves most).
    let axis = (0..3)
        .max_by(|&a, &b| {
            let span = |k: usize| {
                s.iter().map(|x| x.com_ref[k]).fold(f64::NEG_INFINITY, f64::max)
                    - s.iter().map(|x| x.com_ref[k]).fold(f64::INFINITY, f64::min)
            };
            span(a).total_cmp(&span(b))
        })
        .unwrap_or(1);
    let name = ["x", "y", "z"][axis];
    series(
        &panels[0],
        &format!("CoM {name}: tracking"),
        "m",
        vec![
            (format!("CoM {name}"), s.iter().map(|x| (x.t, x.com[axis])).collect()),
            (format!("reference {name}"), s.iter().map(|x| (x.t, x.com_ref[axis])).collect()),
        ],
    )?;
    // 2. The CoPs in each foot's contact frame, inside the foot's rectangle.
    {
        let area = &panels[1];
        let (mut x0, mut x1, mut y0, mut y1) = (-0.06, 0.11, -0.045, 0.045);
        for p in patches {
            x0 = f64::min(x0, -p.x.0 - 0.005);
            x1 = f64::max(x1, p.x.1 + 0.005);
            y0 = f64::min(y0, -p.y.0 - 0.005);
            y1 = f64::max(y1, p.y.1 + 0.005);
        }
        let mut chart = ChartBuilder::on(area)
            .caption("CoPs in the feet (contact frames)", ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        chart.configure_mesh().x_desc("x (m)").y_desc("y (m)").draw()?;
        for (k, p) in patches.iter().enumerate() {
            let c = colors[k % colors.len()];
            let rect = vec![(-p.x.0, -p.y.0), (p.x.1, -p.y.0), (p.x.1, p.y.1), (-p.x.0, p.y.1), (-p.x.0, -p.y.0)];
            chart.draw_series(std::iter::once(PathElement::new(rect, BLACK.stroke_width(2))))?;
            let foot = log.feet.get(k).cloned().unwrap_or_default();
            chart
                .draw_series(
                    s.iter().filter_map(|x| x.feet.get(k)?.cop).map(|(a, b)| Circle::new((a, b), 1, c.filled())),
                )?
                .label(format!("{foot} desired"))
                .legend(move |(x, y)| Circle::new((x, y), 3, c.filled()));
            let c2 = colors[(k + 2) % colors.len()];
            chart
                .draw_series(
                    s.iter()
                        .filter_map(|x| {
                            let f = x.feet.get(k)?;
                            f.cop_true.filter(|_| f.fz_true.unwrap_or(0.0) > 20.0)
                        })
                        .map(|(a, b)| Circle::new((a, b), 1, c2.filled())),
                )?
                .label(format!("{foot} true"))
                .legend(move |(x, y)| Circle::new((x, y), 3, c2.filled()));
        }
        chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
    }
    series(
        &panels[2],
        "momentum error ‖H − H_r‖",
        "kg m/s",
        vec![("‖H − H_r‖".into(), s.iter().map(|x| (x.t, x.momentum_error)).collect())],
    )?;
    series(
        &panels[3],
        "joint error ‖q − q_r‖",
        "rad",
        vec![("‖q − q_r‖".into(), s.iter().map(|x| (x.t, x.posture_error)).collect())],
    )?;
    series(
        &panels[4],
        "torques",
        "N m",
        vec![
            ("‖τ‖".into(), s.iter().map(|x| (x.t, x.torque_norm)).collect()),
            ("max |τ_i|".into(), s.iter().map(|x| (x.t, x.torque_max)).collect()),
        ],
    )?;
    let mut forces = Vec::new();
    for (k, foot) in log.feet.iter().enumerate() {
        forces.push((format!("{foot} f_z desired"), s.iter().filter_map(|x| Some((x.t, x.feet.get(k)?.fz))).collect()));
        let truth: Vec<(f64, f64)> = s.iter().filter_map(|x| Some((x.t, x.feet.get(k)?.fz_true?))).collect();
        if truth.is_empty() {
            forces.push((
                format!("{foot} f_z measured"),
                s.iter().filter_map(|x| Some((x.t, x.feet.get(k)?.fz_measured))).collect(),
            ));
        } else {
            forces.push((format!("{foot} f_z true"), truth));
        }
    }
    series(&panels[5], "contact forces (normal)", "N", forces)?;
    root.present()?;
    Ok(())
}

/// One panel of lines against time on `area`, its y range from the finite values (5 %
/// margin), each line in `colors` in turn, with a legend if `legend`.
pub fn time_series_panel(
    area: &plotters::drawing::DrawingArea<plotters::prelude::SVGBackend, plotters::coord::Shift>,
    title: &str,
    ylabel: &str,
    t_range: (f64, f64),
    lines: Vec<(String, Vec<(f64, f64)>)>,
    colors: &[plotters::style::RGBColor],
    legend: bool,
) -> Result<()> {
    use plotters::prelude::*;
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (_, l) in &lines {
        for &(_, y) in l {
            if y.is_finite() {
                lo = lo.min(y);
                hi = hi.max(y);
            }
        }
    }
    if !(lo.is_finite() && hi.is_finite()) {
        (lo, hi) = (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-9);
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(t_range.0..t_range.1, (lo - pad)..(hi + pad))?;
    chart.configure_mesh().x_desc("t (s)").y_desc(ylabel).draw()?;
    for (i, (name, l)) in lines.into_iter().enumerate() {
        let c = colors[i % colors.len()];
        let drawn = chart.draw_series(LineSeries::new(l, c.stroke_width(1)))?;
        if legend {
            drawn.label(name).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], c));
        }
    }
    if legend {
        chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
    }
    Ok(())
}

/// Writes a run's CSV, SVG and JSON metrics into `dir` as `NAME.csv`, `NAME.svg`,
/// `NAME.json`; returns the paths written.
pub fn write_outputs(dir: &Path, log: &Log, m: &Metrics, model: &wbi::Model) -> Result<Vec<std::path::PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let stem: String = log.name.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' { c } else { '_' }).collect();
    let patches = real_patches(model, &log.feet)?;
    let (csv, svg, json) =
        (dir.join(format!("{stem}.csv")), dir.join(format!("{stem}.svg")), dir.join(format!("{stem}.json")));
    write_csv(&csv, log)?;
    let seed = log.meta.pointer("/run/seed").map(|v| v.to_string()).unwrap_or_else(|| "-".into());
    let caption = format!("{} · commit {} · seed {}", log.name, COMMIT, seed);
    plot_svg(&svg, log, &patches, &caption)?;
    std::fs::write(
        &json,
        serde_json::to_string_pretty(&serde_json::json!({ "name": log.name, "meta": log.meta, "metrics": m }))?,
    )?;
    Ok(vec![csv, svg, json])
}

/// The feet's real patches, for [`metrics`].
pub fn patches_of(model: &wbi::Model, feet: &[String]) -> Result<Vec<ContactPatch>> {
    real_patches(model, feet)
}
