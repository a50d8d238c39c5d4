//! The simulated iCub standing under a controller: `controllers`' gravity compensation
//! through the Whole-Body Interface over the simulator in this process (release build):
//! how well it stands (base drift, the contact forces against m·g, the F/T sensors and the
//! torque estimates against the truth), determinism, the idealized profile, pushes, and the
//! paced real-time loop.

use controllers::gravity_comp::{GravityCompConfig, GravityCompensation};
use controllers::Controller;
use devices::interfaces::SixAxisForceTorqueSensors;
use devices::whole_body::WholeBody;
use sim_device::whole_body::{sim_of, whole_body};
use sim_device::{EstimatorConfig, SimConfig, SimRobot};
use wbi::WholeBodyRobot;

/// The simulator behind the WBI, held by `controllers`' gravity compensation (configured on
/// the current posture and started).
fn gravity_comp(robot: SimRobot) -> (WholeBody, GravityCompensation) {
    let mut wb = whole_body(robot).unwrap();
    let mut c = GravityCompensation::new(GravityCompConfig::default());
    WholeBodyRobot::update(&mut wb).unwrap();
    c.configure(&mut wb).unwrap();
    c.start(&mut wb).unwrap();
    (wb, c)
}

/// One lockstep tick: read, control, send, step.
fn tick(wb: &mut WholeBody, c: &mut GravityCompensation) {
    let t = WholeBodyRobot::update(wb).unwrap().unwrap_or_default();
    c.step(t, wb).unwrap();
    wb.commit_and_step(1).unwrap();
}

/// What standing 10 s under gravity compensation measured (after the first second).
struct Standing {
    /// The feet sensors' vertical force (world axes, time-averaged) against the weight above
    /// them (relative): a static balance independent of the sensors' model.
    ft_balance: f64,
    drift: f64,
    /// Vertical contact force against the true m·g: averaged over time, and the worst tick.
    fz_mean_err: f64,
    fz_worst_err: f64,
    ft_err: f64,
    tau_rms: f64,
    tau_worst: f64,
    feet: (f64, f64, f64),
}

fn stand_ten_seconds(config: SimConfig) -> Standing {
    let (mut wb, mut c) = gravity_comp(SimRobot::new(config).unwrap());
    // The robot's true weight (the URDF's differs by the model error).
    let mg = sim_of(&mut wb).unwrap().true_model().total_mass() * 9.81;
    let (mut drift, mut fz_sum, mut fz_worst, mut ft_err) = (0.0f64, 0.0, 0.0f64, 0.0f64);
    let (mut tau2, mut tau_worst, mut n) = (0.0, 0.0f64, 0usize);
    let mut base0 = None;
    let (mut lsum, mut rsum, mut nfeet) = (0.0, 0.0, 0usize);
    // The feet's sensors carry everything above them: the robot's weight less the feet beyond
    // the sensors (masses of the simulated robot, not the model the estimator uses).
    let (feet_ft, above) = {
        let robot = sim_of(&mut wb).unwrap();
        let m = robot.true_model();
        let idx: Vec<usize> = ["l_foot_ft", "r_foot_ft"]
            .iter()
            .map(|n| m.ft_sensors.iter().position(|s| &s.name == n).unwrap())
            .collect();
        let beyond: f64 = idx.iter().map(|&k| m.ft_sensors[k].split.downstream_inertia.mass).sum();
        assert!(idx.iter().all(|&k| m.ft_sensors[k].split.downstream_bodies.is_empty()));
        (idx, (m.total_mass() - beyond) * 9.81)
    };
    let mut ft_vertical = 0.0;
    for _ in 0..10_000 {
        tick(&mut wb, &mut c);
        let robot = sim_of(&mut wb).unwrap();
        if robot.time() < 1.0 {
            continue;
        }
        if robot.time() >= 9.0 {
            lsum += robot.foot_wrench(sim_device::Foot::Left)[2];
            rsum += robot.foot_wrench(sim_device::Foot::Right)[2];
            nfeet += 1;
        }
        let st = robot.state();
        let b0 = *base0.get_or_insert(st.base.pos);
        drift = drift.max((st.base.pos - b0).norm());
        let fz = robot.total_contact_force_z() / mg - 1.0;
        fz_sum += fz;
        fz_worst = fz_worst.max(fz.abs());
        let e = robot.estimated_joint_torques() - robot.true_joint_torques();
        tau2 += e.norm_squared() / e.len() as f64;
        tau_worst = tau_worst.max(e.amax());
        ft_err = ft_err.max(robot.static_ft_force_error().unwrap());
        for &k in &feet_ft {
            let mut w = [0.0; 6];
            robot.ft_measure(k, &mut w).unwrap();
            let frame = robot.ft_sensor_frame(k).unwrap().to_string();
            let r = robot.frame_pose(&frame).unwrap().rot;
            ft_vertical += (r * nalgebra::Vector3::new(w[0], w[1], w[2])).z;
        }
        n += 1;
    }
    // Each foot's vertical force, averaged over the last second.
    let (l, r) = (lsum / nfeet as f64, rsum / nfeet as f64);
    let ft_balance = ((ft_vertical / n as f64).abs() - above).abs() / above;
    let s = Standing {
        ft_balance,
        drift,
        fz_mean_err: (fz_sum / n as f64).abs(),
        fz_worst_err: fz_worst,
        ft_err,
        tau_rms: (tau2 / n as f64).sqrt(),
        tau_worst,
        feet: (l, r, mg),
    };
    eprintln!(
        "drift {:.2e} m, contact force error mean {:.2e} worst {:.2e}, F/T error {:.3} N, feet F/T against the weight above {:.2e}, torque error rms {:.4} worst {:.4} N m, feet {l:.1} + {r:.1} N of {mg:.1}",
        s.drift, s.fz_mean_err, s.fz_worst_err, s.ft_err, s.ft_balance, s.tau_rms, s.tau_worst
    );
    s
}

fn both_feet_carry_half(s: &Standing) {
    let (l, r, mg) = s.feet;
    assert!((l + r - mg).abs() < 0.005 * mg && l > 0.3 * mg && r > 0.3 * mg, "feet {l} N, {r} N");
}

#[test]
#[ignore = "needs icub-models"]
fn stands_ten_seconds_with_the_exact_estimator() {
    test_support::refs::require_icub_model();
    // The oracle: the firmware closes its loop on the true motion's torques (the physics'
    // precision, apart from the estimator).
    let s = stand_ten_seconds(SimConfig { estimator: EstimatorConfig::exact(), ..Default::default() });
    // Within 2× of what was measured (2026-12-15): 0.25 mm, 0.13 % worst, 9.4e-7 mean,
    // 0.26 N, 0.051 N m.
    assert!(s.drift < 5e-4, "base drift {} m", s.drift);
    assert!(s.fz_mean_err < 1.9e-6, "mean vertical contact force off by {}", s.fz_mean_err);
    assert!(s.fz_worst_err < 2.6e-3, "vertical contact force off by {}", s.fz_worst_err);
    assert!(s.ft_err < 0.5, "F/T force error {} N", s.ft_err);
    assert!(s.ft_balance < 4.4e-6, "the feet sensors carry {} off the weight above them", s.ft_balance);
    assert!(s.tau_worst < 0.1, "torque estimate error {} N m", s.tau_worst);
    both_feet_carry_half(&s);
}

#[test]
#[ignore = "needs icub-models"]
fn stands_ten_seconds_with_the_sensed_estimator_and_a_5_percent_model_error() {
    test_support::refs::require_icub_model();
    // The default: encoders, IMU and F/T sensors, the URDF's model for a robot 5 % off.
    let s = stand_ten_seconds(SimConfig::default());
    // Within 2× of what was measured (2026-12-15).
    assert!(s.drift < MEASURED_SENSED.0 * 2.0, "base drift {} m", s.drift);
    assert!(s.fz_mean_err < MEASURED_SENSED.1 * 2.0, "mean vertical contact force off by {}", s.fz_mean_err);
    assert!(s.ft_err < MEASURED_SENSED.2 * 2.0, "F/T force error {} N", s.ft_err);
    assert!(s.ft_balance < 4.9e-6, "the feet sensors carry {} off the weight above them", s.ft_balance);
    assert!(s.tau_rms < MEASURED_SENSED.3 * 2.0, "torque estimate error rms {} N m", s.tau_rms);
    assert!(s.tau_worst < MEASURED_SENSED.4 * 2.0, "torque estimate error worst {} N m", s.tau_worst);
    both_feet_carry_half(&s);
}

/// Standing with the sensed estimator, measured 2026-12-15: drift (m), mean contact force
/// error, F/T error (N), torque error RMS and worst (N m).
const MEASURED_SENSED: (f64, f64, f64, f64, f64) = (2.86e-3, 3.6e-6, 2.76, 0.044, 0.40);

#[test]
#[ignore = "needs icub-models"]
fn lockstep_runs_are_bit_identical() {
    test_support::refs::require_icub_model();
    let run = || {
        let (mut wb, mut c) = gravity_comp(SimRobot::new(SimConfig::default()).unwrap());
        for _ in 0..500 {
            tick(&mut wb, &mut c);
        }
        let robot = sim_of(&mut wb).unwrap();
        let st = robot.state();
        let mut bits: Vec<u64> = st.joint_pos.iter().chain(st.nu.iter()).map(|v| v.to_bits()).collect();
        bits.extend(st.base.pos.iter().map(|v| v.to_bits()));
        bits.extend(robot.estimated_joint_torques().iter().map(|v| v.to_bits()));
        let mut m = [0.0f64; 6];
        robot.ft_measure(0, &mut m).unwrap();
        bits.extend(m.iter().map(|v| v.to_bits()));
        bits
    };
    assert_eq!(run(), run());
}

#[test]
#[ignore = "needs icub-models"]
fn real_time_never_runs_ahead_of_the_wall_clock_and_restores_the_thread() {
    use controllers::{run, run_with, Timing};
    use devices::realtime::{RealtimeOptions, RealtimeScope};
    test_support::refs::require_icub_model();
    let mut wb = whole_body(SimRobot::new(SimConfig::default()).unwrap()).unwrap();
    let policy_before = sched_policy();
    let (scope, setup) = RealtimeScope::apply(&RealtimeOptions::default());
    let mut ticks = 0u64;
    let mut c = GravityCompensation::new(GravityCompConfig::default());
    let stats = run_with(&mut c, &mut wb, Timing::Paced { ticks: 1, spin: controllers::SPIN }, 0.3, |_, _, _| {
        ticks += 1;
        Ok(())
    })
    .unwrap();
    drop(scope);
    assert_eq!(stats.ticks, 300);
    assert_eq!(ticks, 300, "the callback runs once per tick");
    let time = sim_of(&mut wb).unwrap().time();
    assert!((time - 0.3).abs() < 1e-9, "simulated clock: {time}");
    // Ticks start at absolute deadlines, so 300 of them cannot take less than 299 periods.
    assert!(stats.wall_time >= 0.299, "ran ahead of the wall clock: {} s", stats.wall_time);
    assert!(stats.deadline_stalls <= stats.deadline_misses);
    assert!(stats.loop_p50_us <= stats.loop_p99_us && stats.loop_p99_us <= stats.loop_p999_us);
    assert!(stats.loop_max_us > 0.0);
    let measures = setup.applied.len() + setup.refused.len();
    assert_eq!(measures, 3, "mlockall, SCHED_FIFO and poll idle each applied or refused: {setup:?}");
    assert_eq!(sched_policy(), policy_before, "the scheduler is restored after the run");

    // Lockstep counts no misses.
    let stats = run(&mut c, &mut wb, Timing::Lockstep, 0.05).unwrap();
    assert_eq!((stats.ticks, stats.deadline_misses), (50, 0));
}

/// The calling thread's scheduling policy.
fn sched_policy() -> i32 {
    // SAFETY: a query of the calling thread.
    unsafe { libc::sched_getscheduler(0) }
}

#[test]
#[ignore = "needs icub-models"]
fn the_idealized_profile_is_frictionless_noiseless_and_exact() {
    test_support::refs::require_icub_model();
    // One switch: the thesis's simulation conditions.
    let config = SimConfig { profile: sim_device::Profile::Idealized, ..Default::default() };
    let (mut wb, mut c) = gravity_comp(SimRobot::new(config).unwrap());
    let robot = sim_of(&mut wb).unwrap();
    assert!(robot.estimator().is_none(), "the exact estimator");
    assert_eq!(robot.true_model().bodies, robot.model().bodies, "the exact model");
    let cfg = robot.config().clone();
    assert_eq!(
        (cfg.ft.force_noise, cfg.ft.torque_noise, cfg.imu.gyro_noise, cfg.imu.accel_noise),
        (0.0, 0.0, 0.0, 0.0)
    );
    for j in &cfg.joints {
        let p = cfg.joint_params[j];
        assert_eq!((p.motor.k_c, p.motor.k_v, p.identified()), (0.0, 0.0, p.motor), "{j} has no friction");
        assert!(p.stiction.is_none(), "{j} has no stiction");
    }
    let mut worst: f64 = 0.0;
    for _ in 0..2000 {
        tick(&mut wb, &mut c);
        let r = sim_of(&mut wb).unwrap();
        worst = worst.max((r.estimated_joint_torques() - r.true_joint_torques()).amax());
    }
    eprintln!("idealized: estimate − truth up to {worst:e} N m");
    // No noise, no model error: what is left is the physics' own consistency (the Newton-Euler
    // balance of rapier's step against its joint's account, one solver iteration). Measured
    // 3.8e-3 N m (2026-12-15); with the F/T noise of the default it is 0.05 N m.
    assert!(worst < 7.6e-3, "{worst}");
}

/// RMS estimate errors (N m) of the joints whose names contain `joints`, over [from, to) s,
/// standing under gravity compensation with a push of `push` (link, wrench, at, for).
fn push_rms(config: SimConfig, push: Option<(&str, [f64; 6], f64, f64)>, joints: &str, from: f64, to: f64) -> f64 {
    use devices::interfaces::Simulation;
    let (mut wb, mut c) = gravity_comp(SimRobot::new(config).unwrap());
    let (mut sum2, mut n) = (0.0, 0usize);
    while sim_of(&mut wb).unwrap().time() < to {
        let r = sim_of(&mut wb).unwrap();
        if let Some((link, w, at, dur)) = push {
            if (r.time() - at).abs() < 0.5e-3 {
                r.apply_external_wrench(link, w, dur).unwrap();
            }
        }
        tick(&mut wb, &mut c);
        let r = sim_of(&mut wb).unwrap();
        if r.time() >= from {
            let e = r.estimated_joint_torques() - r.true_joint_torques();
            for (j, x) in r.model().joints.iter().zip(e.iter()) {
                if j.name.contains(joints) {
                    sum2 += x * x;
                    n += 1;
                }
            }
        }
    }
    (sum2 / n as f64).sqrt()
}

#[test]
#[ignore = "needs icub-models"]
fn pushes_on_the_chest_and_a_thigh_leave_the_torque_estimates_as_accurate_as_standing() {
    test_support::refs::require_icub_model();
    // 10 N for 0.3 s, measured from 50 ms in (the sensed estimator, 5 % model error): the
    // unknown wrench of the pushed subtree is found through its F/T sensors, so the joints it
    // acts beyond keep standing's accuracy. Told nothing of the subtrees (contacts at the soles
    // only), the torso is off by several times more.
    let chest = Some(("chest", [10.0, 0.0, 0.0, 0.0, 0.0, 0.0], 1.0, 0.3));
    let thigh = Some(("l_upper_leg", [10.0, 0.0, 0.0, 0.0, 0.0, 0.0], 1.0, 0.3));
    let standing_torso = push_rms(SimConfig::default(), None, "torso", 1.05, 1.3);
    let standing_hip = push_rms(SimConfig::default(), None, "l_hip", 1.05, 1.3);
    let pushed_torso = push_rms(SimConfig::default(), chest, "torso", 1.05, 1.3);
    let pushed_hip = push_rms(SimConfig::default(), thigh, "l_hip", 1.05, 1.3);
    let mut soles = SimConfig::default();
    soles.estimator.contact_frames = vec!["l_sole".into(), "r_sole".into()];
    let blind_torso = push_rms(soles, chest, "torso", 1.05, 1.3);
    eprintln!(
        "torso rms: standing {standing_torso:.4}, chest pushed {pushed_torso:.4}, blind to it {blind_torso:.4}; left hip rms: standing {standing_hip:.4}, thigh pushed {pushed_hip:.4} N m"
    );
    assert!(pushed_torso < 1.5 * standing_torso + 0.01, "chest push: {pushed_torso} against {standing_torso} N m");
    assert!(pushed_hip < 1.5 * standing_hip + 0.01, "thigh push: {pushed_hip} against {standing_hip} N m");
    assert!(blind_torso > 3.0 * pushed_torso, "a blind estimator: {blind_torso} against {pushed_torso} N m");
}
