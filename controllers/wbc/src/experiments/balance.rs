//! Balancing runs (the demo and the scenarios): momentum-based balancing in lockstep on a
//! Whole-Body Interface, in this process or over the network, logging every control tick
//! (`crate::report::log`) with, in this process, the simulator's ground truth; pushes on the
//! chest through the simulator or its external-wrench port.

use std::cell::RefCell;
use std::rc::Rc;

use anyhow::Result;
use controllers::balancing::{BalancingConfig, MomentumBalancing};
use controllers::contact::centre_of_pressure;
use controllers::gravity_comp::{GravityCompConfig, GravityCompensation};
use controllers::wrench_qp::ContactPose;
use controllers::{run_with, ControlError, Controller, RunStats, Timing};
use devices::nwc::RemoteWrench;
use devices::whole_body::WholeBody;
use nalgebra::{Vector3, Vector6};
use wbi::spatial::Se3;
use wbi::{Time, WholeBodyRobot};

use crate::report::metrics::{cop_of_sole_wrench, real_patches};
use crate::report::{FootSample, Log, Sample, COMMIT};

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
        let mut configuration = wbi::dynamics::State::zeros(robot.model());
        robot.joint_positions(&mut configuration.joint_pos)?;
        configuration.base = robot.base_pose()?.value;
        self.log.borrow_mut().configurations.push((t.0, configuration));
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

/// Gravity compensation alone (6.11), logging each step's time and torques (no CoM, momentum
/// or posture figures: NaN): a baseline for the pushes.
struct LoggedGravity {
    inner: GravityCompensation,
    log: Rc<RefCell<Log>>,
    feet: usize,
}

impl Controller for LoggedGravity {
    fn configure(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        self.inner.configure(robot)
    }
    fn start(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        self.inner.start(robot)
    }
    fn step(&mut self, t: Time, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        self.inner.step(t, robot)?;
        let tau = self.inner.torques();
        self.log.borrow_mut().samples.push(Sample {
            t: t.0,
            com: [f64::NAN; 3],
            com_ref: [f64::NAN; 3],
            momentum_error: f64::NAN,
            posture_error: f64::NAN,
            torque_norm: tau.iter().map(|v| v * v).sum::<f64>().sqrt(),
            torque_max: tau.iter().fold(0.0f64, |m, v| m.max(v.abs())),
            relaxed: false,
            feet: vec![FootSample::default(); self.feet],
            base_z: None,
        });
        Ok(())
    }
    fn stop(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        self.inner.stop(robot)
    }
}

/// What a run drives.
#[derive(Clone, Debug, Default, PartialEq)]
pub enum RunController {
    /// The balancer with the run's configuration.
    #[default]
    Balancer,
    /// Gravity compensation alone (a baseline), on the run's configured feet.
    GravityCompensation(GravityCompConfig),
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
    /// The balancer's configuration (its feet are also the logged ones).
    pub config: BalancingConfig,
    /// What runs: the balancer, or a baseline.
    pub controller: RunController,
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
    pub push_via: Option<&'a RefCell<RemoteWrench>>,
    /// A second controller taking over at a time (s), configured on the robot as it is then
    /// (e.g. the plain gains once on one foot).
    pub handover: Option<(f64, BalancingConfig)>,
    /// What else to record in the outputs (seed, simulator configuration...).
    pub meta: serde_json::Value,
    /// Print a line of metrics each simulated second.
    pub progress: bool,
    /// Pace the lockstep run to the wall clock (robot time never ahead of the wall time since
    /// the start): to watch it, e.g. in `wbc view`. Off, it runs as fast as it can.
    pub pace: bool,
    /// Where each control step's CoM, reference and errors are published
    /// ([`devices::telemetry`]), for `wbc view`.
    pub telemetry: Option<&'a devices::telemetry::TelemetryWriter>,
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
        configurations: Vec::new(),
    }));
    let measured = Rc::new(RefCell::new(Vec::new()));
    let mut c: Box<dyn Controller> = match &spec.controller {
        RunController::Balancer => Box::new(
            Logged::new(MomentumBalancing::new(spec.config.clone()), log.clone(), measured.clone())
                .with_handover(spec.handover.clone()),
        ),
        RunController::GravityCompensation(g) => Box::new(LoggedGravity {
            inner: GravityCompensation::new(GravityCompConfig { feet: feet.clone(), ..g.clone() }),
            log: log.clone(),
            feet: feet.len(),
        }),
    };
    let patches = real_patches(wb.model(), &feet)?;
    let mut start: Vec<Option<Se3>> = vec![None; feet.len()];
    let mut fallen = None;
    let mut pushed = vec![false; spec.pushes.len()];
    let wall0 = std::time::Instant::now();
    let mut published = f64::NEG_INFINITY;
    let stats = run_with(
        c.as_mut(),
        wb,
        Timing::LockstepEvery { ticks: spec.ticks, delay: spec.delay },
        spec.duration,
        |_, t, robot| {
            if spec.pace {
                let ahead = t.0 - wall0.elapsed().as_secs_f64();
                if ahead > 0.0 {
                    std::thread::sleep(std::time::Duration::from_secs_f64(ahead));
                }
            }
            if spec.progress {
                let l = log.borrow();
                if let Some(x) = l.samples.last() {
                    let n = l.samples.len();
                    if n == 1 || (x.t + 1e-9).floor() > (l.samples[n - 2].t + 1e-9).floor() {
                        print_progress(x);
                    }
                }
            }
            if let Some(w) = spec.telemetry {
                let l = log.borrow();
                if let Some(x) = l.samples.last().filter(|x| x.t > published) {
                    published = x.t;
                    let [a, b, c] = x.com_ref;
                    let [d, e, f] = x.com;
                    // A viewer's copy of what the log keeps: a closed port does not stop the run.
                    if let Err(err) = w.write(x.t, &[a, b, c, d, e, f, x.momentum_error, x.posture_error]) {
                        tracing::debug!("telemetry: {err}");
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
                            // At the chest link's origin, world axes.
                            let w = [p.force[0], p.force[1], p.force[2], 0.0, 0.0, 0.0];
                            port.borrow_mut()
                                .apply("chest", w, p.duration)
                                .map_err(|e| ControlError::Computation(e.to_string()))?;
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
