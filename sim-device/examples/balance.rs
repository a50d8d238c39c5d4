//! Momentum-based balancing on the simulated iCub, in-process, in lockstep: the two-feet CoM
//! sinusoid (y, 0.05 m, 0.3 Hz by default). Prints the CoM tracking error and how the robot
//! stood. A diagnostic bench for M5's tuning:
//!
//! `cargo run --release -p sim-device --example balance -- [--seconds S] [--amplitude A]
//! [--period-ms P] [--diagonal] [--min-norm] [--kbar K] [--kbar-d K] [--min-torque] [--no-ineq] [--approx]
//! [--cop-margin M] [--torque-weight W] [--ki-angular K] [--idealized] [--exact]
//! [--exact-source] [--no-model-error] [--truth] [--sticky] [--settle S] [--debug] [--feet]
//! [--joints] [--kp-arms K] [--kp-legs K] [--k-angular K] [--imu GAIN]`
//!
//! `wbc scenario` and `wbc demo` are the supported runs; this is the tuning bench.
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
use controllers::balancing::{BalancingConfig, MomentumBalancing};
use controllers::Controller;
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
        let cfg = devices::wholebody::WholeBodyConfig {
            base: devices::wholebody::BaseSource::GroundTruth,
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
        let cfg = devices::wholebody::WholeBodyConfig {
            base: devices::wholebody::BaseSource::Estimated(est),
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
        let cfg = devices::wholebody::WholeBodyConfig {
            base: devices::wholebody::BaseSource::Estimated(est),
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
    let mut c = MomentumBalancing::new(cfg);
    let truth = std::env::args().any(|a| a == "--truth");
    let feed = |wb: &mut devices::wholebody::WholeBody| {
        if truth {
            let st = sim_of(wb).unwrap().state().clone();
            wb.set_ground_truth(st.base, nalgebra::Vector6::from_column_slice(&st.nu.as_slice()[..6]));
        }
    };
    if let Some(settle) = arg("--settle") {
        // Gravity compensation first, until the contacts have settled.
        let mut gc = controllers::gravity_comp::GravityCompensation::new(Default::default());
        feed(&mut wb);
        WholeBodyRobot::update(&mut wb).unwrap();
        gc.configure(&mut wb).unwrap();
        gc.start(&mut wb).unwrap();
        for _ in 0..(settle * 1000.0) as usize {
            feed(&mut wb);
            let t = WholeBodyRobot::update(&mut wb).unwrap().unwrap_or_default();
            gc.step(t, &mut wb).unwrap();
            wb.commit().unwrap();
            sim_of(&mut wb).unwrap().step().unwrap();
        }
    }
    feed(&mut wb);
    WholeBodyRobot::update(&mut wb).unwrap();
    c.configure(&mut wb).unwrap();
    c.start(&mut wb).unwrap();
    let (mut sum2, mut worst, mut n, mut relaxed) = (0.0, 0.0f64, 0usize, 0usize);
    let steps = (seconds * 1000.0) as usize;
    let q0 = sim_of(&mut wb).unwrap().state().joint_pos.clone();
    let period = arg("--period-ms").unwrap_or(1.0) as usize;
    for k in 0..steps {
        if k % period == 0 {
            feed(&mut wb);
            let t = WholeBodyRobot::update(&mut wb).unwrap().unwrap_or_default();
            if let Err(e) = c.step(t, &mut wb) {
                println!("step {k}: {e}");
                break;
            }
            wb.commit().unwrap();
        }
        sim_of(&mut wb).unwrap().step().unwrap();
        let s = c.status();
        let e = (s.com - s.com_ref).norm();
        sum2 += e * e;
        worst = worst.max(e);
        n += 1;
        relaxed += s.relaxed.is_some() as usize;
        if std::env::args().any(|a| a == "--debug") && (k % 50 == 0 || k < 10) {
            let est = wb.snapshot().state.clone();
            let tr = sim_of(&mut wb).unwrap().state().clone();
            let anchor = wb.estimator().map(|e| (e.anchor(), e.contacts().to_vec()));
            println!(
                "  t={:.3} base pos err {:.2e} vel err lin {:.2e} ang {:.2e} |v| {:.3} anchor {:?} tau max {:.1}",
                k as f64 / 1000.0,
                (est.base.pos - tr.base.pos).norm(),
                (est.nu.rows(0, 3) - tr.nu.rows(0, 3)).norm(),
                (est.nu.rows(3, 3) - tr.nu.rows(3, 3)).norm(),
                tr.nu.rows(0, 6).norm(),
                anchor,
                c.torques().iter().fold(0.0f64, |m, x| m.max(x.abs()))
            );
        }
        if std::env::args().any(|a| a == "--feet") && (k % 100 == 0 || (1380..1400).contains(&k)) {
            // The true sole velocities: what leg odometry assumes zero.
            let r = sim_of(&mut wb).unwrap();
            let m = r.true_model().clone();
            let st = r.state().clone();
            let mut d = wbi::Data::new(&m);
            wbi::dynamics::forward_kinematics(&m, &mut d, &st).unwrap();
            let mut v = Vec::new();
            for sole in ["l_sole", "r_sole"] {
                wbi::dynamics::frame_jacobian(&m, &mut d, &st, m.frame(sole).unwrap()).unwrap();
                v.push((&d.jacobian * &st.nu).norm());
            }
            let pl = r.frame_pose("l_sole").unwrap();
            let pr = r.frame_pose("r_sole").unwrap();
            println!(
                "  t={:.2} sole speeds {:.3e} {:.3e} l_sole {:.4?} r_sole {:.4?}",
                k as f64 / 1000.0,
                v[0],
                v[1],
                pl.pos.as_slice(),
                pr.pos.as_slice()
            );
            for (i, f) in c.wrenches().iter().enumerate() {
                let cop = controllers::contact::centre_of_pressure(f);
                println!(
                    "     desired {i}: Fz {:.1} |Ft|/Fz {:.2} CoP {:?} tz/Fz {:.4}",
                    f[2],
                    (f[0] * f[0] + f[1] * f[1]).sqrt() / f[2],
                    cop.map(|(x, y)| (format!("{x:.4}"), format!("{y:.4}"))),
                    f[5] / f[2]
                );
            }
            let lw = r.foot_wrench(sim_device::Foot::Left);
            println!("     actual left (world, about the sole): {:.1?}", lw);
        }
        if std::env::args().any(|a| a == "--joints") && k % 250 == 0 {
            let q = sim_of(&mut wb).unwrap().state().joint_pos.clone();
            let names: Vec<String> = sim_of(&mut wb).unwrap().model().joints.iter().map(|j| j.name.clone()).collect();
            let q0 = &q0;
            let big: Vec<String> = (0..q.len())
                .filter(|&i| (q[i] - q0[i]).abs() > 0.05)
                .map(|i| format!("{} {:+.2}", names[i], q[i] - q0[i]))
                .collect();
            println!("  t={:.2} joints off by > 0.05 rad: {}", k as f64 / 1000.0, big.join(", "));
        }
        let r = sim_of(&mut wb).unwrap();
        if k % 1000 == 0 {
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
            println!("fell at {:.3} s", r.time());
            break;
        }
    }
    println!(
        "CoM tracking: rms {:.4} m, worst {:.4} m over {n} ticks; QP relaxed on {relaxed} ticks",
        (sum2 / n as f64).sqrt(),
        worst
    );
}
