//! Momentum-based balancing on the simulated iCub, in-process, in lockstep: the two-feet CoM
//! sinusoid (y, 0.05 m, 0.3 Hz by default). Prints the CoM tracking error and how the robot
//! stood. A diagnostic bench for tuning the balancer:
//!
//! `cargo run --release -p wbc --example balance -- [--seconds S] [--amplitude A]
//! [--period-ms P] [--diagonal] [--min-norm] [--kbar K] [--kbar-d K] [--min-torque] [--no-ineq] [--approx]
//! [--cop-margin M] [--torque-weight W] [--ki-angular K] [--idealized] [--exact]
//! [--exact-source] [--no-model-error] [--truth] [--sticky] [--settle S] [--debug] [--feet]
//! [--joints] [--kp-arms K] [--kp-legs K] [--k-angular K] [--imu GAIN]`
//!
//! `wbc scenario` and `wbc demo` are the supported runs; this is the tuning bench. It runs
//! through `controllers::run` (`Timing::LockstepEvery`); its figures are per control tick.
//! - `--period-ms P`: the controller every P simulator steps (10: 100 Hz);
//! - the default gains are Lemma 8.1's (`--kbar`, `--kbar-d`: K̄_p, K̄_d); `--diagonal`: the
//!   diagonal postural gains instead; `--min-norm`: the least-norm projector;
//! - `--min-torque`, `--no-ineq`, `--approx`: the least torque norm, no inequalities, (8.5);
//! - `--exact-source`, `--no-model-error`: the exact torque estimator, or the robot exactly
//!   its URDF, each alone;
//! - `--idealized`: the simulator's idealized profile; `--exact`: its exact estimator;
//! - `--truth`: the simulator's base instead of the base estimator's; `--sticky`: the base
//!   estimator never lets a foot leave contact;
//! - `--imu GAIN`: the base estimator corrects its tilt with the IMU at this gain;
//! - `--settle S`: gravity compensation for S seconds first;
//! - `--debug`: the base estimate's errors; `--feet`: the true sole speeds.
use std::cell::RefCell;
use std::rc::Rc;

use controllers::balancing::{BalancingConfig, BalancingStatus, MomentumBalancing};
use controllers::{run_with, ControlError, Controller, Timing};
use sim_device::whole_body::{sim_of, whole_body};
use sim_device::{SimConfig, SimRobot};
use wbi::WholeBodyRobot;

fn arg(name: &str) -> Option<f64> {
    std::env::args().skip_while(|a| a != name).nth(1).and_then(|s| s.parse().ok())
}

fn main() {
    let seconds = arg("--seconds").unwrap_or(10.0);
    let amp = arg("--amplitude").unwrap_or(0.05);
    let mut sim = SimConfig::default();
    if std::env::args().any(|a| a == "--idealized") {
        sim.profile = sim_device::Profile::Idealized;
    }
    if std::env::args().any(|a| a == "--exact") {
        sim.estimator = sim_device::EstimatorConfig::exact();
    }
    if std::env::args().any(|a| a == "--no-model-error") {
        sim.estimator.model_error = sim_device::ModelErrorConfig::NONE;
    }
    if std::env::args().any(|a| a == "--exact-source") {
        sim.estimator.source = sim_device::EstimatorSource::Exact;
    }
    let mut wb = if std::env::args().any(|a| a == "--truth") {
        // The base from the simulator (fed before each update below).
        let cfg = devices::whole_body::WholeBodyConfig {
            base: devices::whole_body::BaseSource::GroundTruth,
            ..Default::default()
        };
        sim_device::whole_body::whole_body_with(SimRobot::new(sim).unwrap(), cfg).unwrap()
    } else if let Some(gain) = arg("--imu") {
        // The base estimator with the IMU's tilt correction at this gain.
        let robot = SimRobot::new(sim).unwrap();
        let sole = robot.frame_pose("l_sole").unwrap();
        let q = nalgebra::UnitQuaternion::from_matrix(&sole.rot);
        let est = wbi::estimation::BaseEstimatorConfig {
            imu: Some(wbi::estimation::ImuFusion { sensor: "head_imu".into(), frame: "imu_frame".into(), gain }),
            ..Default::default()
        };
        let cfg = devices::whole_body::WholeBodyConfig {
            base: devices::whole_body::BaseSource::Estimated(est),
            world_sole: Some([sole.pos.x, sole.pos.y, sole.pos.z, q.w, q.i, q.j, q.k]),
            ..Default::default()
        };
        sim_device::whole_body::whole_body_with(robot, cfg).unwrap()
    } else if std::env::args().any(|a| a == "--sticky") {
        // Both feet stay in contact for the base estimator (no anchor switches).
        let robot = SimRobot::new(sim).unwrap();
        let sole = robot.frame_pose("l_sole").unwrap();
        let q = nalgebra::UnitQuaternion::from_matrix(&sole.rot);
        let est = wbi::estimation::BaseEstimatorConfig { contact_on: -1e9, contact_off: -1e9, ..Default::default() };
        let cfg = devices::whole_body::WholeBodyConfig {
            base: devices::whole_body::BaseSource::Estimated(est),
            world_sole: Some([sole.pos.x, sole.pos.y, sole.pos.z, q.w, q.i, q.j, q.k]),
            ..Default::default()
        };
        sim_device::whole_body::whole_body_with(robot, cfg).unwrap()
    } else {
        whole_body(SimRobot::new(sim).unwrap()).unwrap()
    };
    let mut cfg = BalancingConfig { com_amplitude: [0.0, amp, 0.0], com_frequency: 0.3, ..Default::default() };
    if let Some(k) = arg("--kp-arms") {
        cfg.kp_arms = k;
    }
    if let Some(k) = arg("--kp-legs") {
        cfg.kp_legs = k;
    }
    if let Some(k) = arg("--torque-weight") {
        cfg.torque_weight = k;
    }
    if let Some(k) = arg("--ki-angular") {
        cfg.k_angular_integral = k;
    }
    if let Some(k) = arg("--k-angular") {
        cfg.k_angular = k;
    }
    if std::env::args().any(|a| a == "--diagonal") {
        cfg.postural = controllers::balancing::Postural::Diagonal;
    }
    if std::env::args().any(|a| a == "--min-norm") {
        cfg.projector = controllers::balancing::Projector::MinimumNorm;
    }
    if std::env::args().any(|a| a == "--min-torque") {
        cfg.force_choice = controllers::balancing::ForceChoice::MinTorqueNorm;
    }
    if std::env::args().any(|a| a == "--approx") {
        cfg.angular_integral = controllers::balancing::AngularIntegral::Approximated;
    }
    if std::env::args().any(|a| a == "--no-ineq") {
        cfg.inequalities = false;
    }
    if let Some(k) = arg("--cop-margin") {
        cfg.cop_margin = k;
    }
    if let Some(k) = arg("--kbar") {
        cfg.kbar_p = k;
        cfg.kbar_d = 2.0 * k.sqrt();
    }
    if let Some(k) = arg("--kbar-d") {
        cfg.kbar_d = k;
    }
    let truth = std::env::args().any(|a| a == "--truth");
    let feed = |wb: &mut devices::whole_body::WholeBody| {
        if truth {
            let st = sim_of(wb).unwrap().state().clone();
            wb.set_ground_truth(st.base, nalgebra::Vector6::from_column_slice(&st.nu.as_slice()[..6]));
        }
    };
    let period = arg("--period-ms").unwrap_or(1.0).max(1.0) as u32;
    if let Some(settle) = arg("--settle") {
        // Gravity compensation first, until the contacts have settled (it ends in position
        // hold; the balancer then takes the joints in torque mode).
        let mut gc = controllers::gravity_comp::GravityCompensation::new(Default::default());
        feed(&mut wb);
        run_with(&mut gc, &mut wb, Timing::Lockstep, settle, |_, _, wb| {
            feed(wb);
            Ok(())
        })
        .unwrap();
    }
    feed(&mut wb);
    let (mut sum2, mut worst, mut n, mut relaxed) = (0.0, 0.0f64, 0usize, 0usize);
    let q0 = sim_of(&mut wb).unwrap().state().joint_pos.clone();
    let debug = std::env::args().any(|a| a == "--debug");
    let feet = std::env::args().any(|a| a == "--feet");
    let joints = std::env::args().any(|a| a == "--joints");
    let last = Rc::new(RefCell::new(None));
    let mut c = Watched { inner: MomentumBalancing::new(cfg), last: last.clone() };
    let sim_err = |e: sim_device::SimError| ControlError::Computation(e.to_string());
    let result = run_with(&mut c, &mut wb, Timing::LockstepEvery { ticks: period, delay: 0 }, seconds, |k, _, wb| {
        feed(wb);
        let Some(s) = last.borrow().clone() else { return Ok(()) };
        let e = (s.com - s.com_ref).norm();
        sum2 += e * e;
        worst = worst.max(e);
        n += 1;
        relaxed += s.relaxed.is_some() as usize;
        let ms = (k + 1) * period as u64;
        if debug && (ms % 50 < period as u64 || k < 10) {
            let est = wb.snapshot().state.clone();
            let tr = sim_of(wb).map_err(sim_err)?.state().clone();
            let anchor = wb.estimator().map(|e| (e.anchor(), e.contacts().to_vec()));
            println!(
                "  t={:.3} base pos err {:.2e} vel err lin {:.2e} ang {:.2e} |v| {:.3} anchor {:?}",
                ms as f64 / 1000.0,
                (est.base.pos - tr.base.pos).norm(),
                (est.nu.rows(0, 3) - tr.nu.rows(0, 3)).norm(),
                (est.nu.rows(3, 3) - tr.nu.rows(3, 3)).norm(),
                tr.nu.rows(0, 6).norm(),
                anchor,
            );
        }
        if feet && ms % 100 < period as u64 {
            // The true sole velocities: what leg odometry assumes zero.
            let r = sim_of(wb).map_err(sim_err)?;
            let m = r.true_model().clone();
            let st = r.state().clone();
            let mut d = wbi::Data::new(&m);
            wbi::dynamics::forward_kinematics(&m, &mut d, &st).unwrap();
            let mut v = Vec::new();
            for sole in ["l_sole", "r_sole"] {
                wbi::dynamics::frame_jacobian(&m, &mut d, &st, m.frame(sole).unwrap()).unwrap();
                v.push((&d.jacobian * &st.nu).norm());
            }
            let (pl, pr) = (r.frame_pose("l_sole").unwrap(), r.frame_pose("r_sole").unwrap());
            println!(
                "  t={:.2} sole speeds {:.3e} {:.3e} l_sole {:.4?} r_sole {:.4?}",
                ms as f64 / 1000.0,
                v[0],
                v[1],
                pl.pos.as_slice(),
                pr.pos.as_slice()
            );
            println!("     actual left (world, about the sole): {:.1?}", r.foot_wrench(sim_device::Foot::Left));
        }
        if joints && ms % 250 < period as u64 {
            let r = sim_of(wb).map_err(sim_err)?;
            let q = r.state().joint_pos.clone();
            let big: Vec<String> = r
                .model()
                .joints
                .iter()
                .enumerate()
                .filter(|&(i, _)| (q[i] - q0[i]).abs() > 0.05)
                .map(|(i, j)| format!("{} {:+.2}", j.name, q[i] - q0[i]))
                .collect();
            println!("  t={:.2} joints off by > 0.05 rad: {}", ms as f64 / 1000.0, big.join(", "));
        }
        let r = sim_of(wb).map_err(sim_err)?;
        if ms % 1000 < period as u64 {
            println!(
                "t={:.1} com err {:.4} m, |q - q_r| {:.4} rad, |H| {:.3}, base z {:.4}",
                r.time(),
                e,
                s.posture_error,
                s.momentum.norm(),
                r.state().base.pos.z
            );
        }
        if r.state().base.pos.z < 0.5 {
            return Err(ControlError::Computation(format!("fell at {:.3} s", r.time())));
        }
        Ok(())
    });
    if let Err(e) = result {
        println!("stopped: {e}");
    }
    println!(
        "CoM tracking: rms {:.4} m, worst {:.4} m over {n} ticks; QP relaxed on {relaxed} ticks",
        (sum2 / n as f64).sqrt(),
        worst
    );
}

/// The balancer, its status kept after each step for the run loop's hook (which cannot
/// borrow the controller the loop is running).
struct Watched {
    inner: MomentumBalancing,
    last: Rc<RefCell<Option<BalancingStatus>>>,
}

impl Controller for Watched {
    fn configure(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        self.inner.configure(robot)
    }
    fn start(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        self.inner.start(robot)
    }
    fn step(&mut self, t: wbi::Time, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        self.inner.step(t, robot)?;
        *self.last.borrow_mut() = Some(self.inner.status().clone());
        Ok(())
    }
    fn stop(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        self.inner.stop(robot)
    }
}
