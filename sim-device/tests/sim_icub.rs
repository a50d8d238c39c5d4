//! The simulated iCub end to end (release build: `cargo test --release`): standing under PD +
//! gravity compensation, determinism, the rag-doll fall, a torque step through the firmware,
//! and bad configurations and references.

use controllers::gravity_comp::GravityCompensation;
use devices::interfaces::{ControlModes, SixAxisForceTorqueSensors, TorqueControl};
use devices::wholebody::WholeBody;
use devices::{ControlMode, DeviceConfig, DeviceError, Registry};
use sim_device::whole_body::{self, gravity_compensated, sim_of};
use sim_device::{EstimatorConfig, EstimatorSource, JointConfig, ModelErrorConfig, SimConfig, SimError, SimRobot};

#[path = "../../tests/support/icub.rs"]
mod icub;
#[path = "../../tests/support/skip.rs"]
mod skip;
use icub::have_model;

/// The simulator behind the WBI, held by `controllers`' gravity compensation.
fn gravity_comp(robot: SimRobot) -> (WholeBody, GravityCompensation) {
    gravity_compensated(robot).unwrap()
}

/// One tick: read, control, send, step.
fn tick(wb: &mut WholeBody, c: &mut GravityCompensation) {
    whole_body::tick(wb, c).unwrap();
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
fn stands_ten_seconds_with_the_exact_estimator() {
    if !have_model() {
        return;
    }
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
fn stands_ten_seconds_with_the_sensed_estimator_and_a_5_percent_model_error() {
    if !have_model() {
        return;
    }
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
fn lockstep_runs_are_bit_identical() {
    if !have_model() {
        return;
    }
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
        let mut m = [0.0; 6];
        robot.ft_measure(0, &mut m).unwrap();
        bits.extend(m.iter().map(|v| v.to_bits()));
        bits
    };
    assert_eq!(run(), run());
}

#[test]
fn idle_joints_fall_like_a_rag_doll_without_blowing_up() {
    if !have_model() {
        return;
    }
    let mut robot = SimRobot::new(SimConfig::default()).unwrap();
    let n = devices::interfaces::AxisInfo::axes(&robot);
    robot.set_control_modes(&vec![ControlMode::Idle; n]).unwrap();
    let z0 = robot.state().base.pos.z;
    for _ in 0..3000 {
        robot.step().expect("no divergence");
    }
    let st = robot.state();
    assert!(st.base.pos.z < z0 - 0.3, "fell: base from {z0} to {}", st.base.pos.z);
    assert!(st.base.pos.z > 0.0, "landed on the floor, not through it: {}", st.base.pos.z);
    assert!(st.nu.amax() < 5.0, "at rest-ish after the fall: {}", st.nu.amax());
}

/// The robot on the pole (fixed base) with every joint holding its posture in position mode
/// except the left elbow, handed to the torque loop with the torque it was getting and let
/// settle. Returns the robot and the elbow's axis.
fn elbow_in_torque_mode(elbow: JointConfig) -> (SimRobot, usize) {
    elbow_in_torque_mode_with(elbow, EstimatorConfig::default())
}

/// The robot on the pole with every joint holding its posture in position mode for 300 ms:
/// the robot, the left elbow's axis and the torque it carries.
fn elbow_held_in_position(elbow: JointConfig, estimator: EstimatorConfig) -> (SimRobot, usize, f64) {
    let mut config = SimConfig { fixed_base: true, estimator, ..Default::default() };
    config.joint_params.insert("l_elbow".into(), elbow);
    let mut robot = SimRobot::new(config).unwrap();
    let n = devices::interfaces::AxisInfo::axes(&robot);
    let e = robot.model().joint("l_elbow").unwrap();
    robot.set_control_modes(&vec![ControlMode::Position; n]).unwrap();
    for _ in 0..300 {
        robot.step().unwrap();
    }
    let hold = robot.true_joint_torques()[e];
    (robot, e, hold)
}

/// [`elbow_in_torque_mode`] with an estimator of one's choice.
fn elbow_in_torque_mode_with(elbow: JointConfig, estimator: EstimatorConfig) -> (SimRobot, usize) {
    let (mut robot, e, hold) = elbow_held_in_position(elbow, estimator);
    robot.set_control_mode(e, ControlMode::Torque).unwrap();
    for _ in 0..300 {
        robot.set_ref_torque(e, hold).unwrap();
        robot.step().unwrap();
    }
    (robot, e)
}

/// A +0.5 N m step of the settled elbow's reference, the firmware's friction constants 30 %
/// off (only the PI removes the error): the 90 % rise time (s) and the error after 100 ms.
fn elbow_step(estimator: EstimatorConfig) -> (f64, f64) {
    let mut elbow = JointConfig::default_for("l_elbow");
    elbow.identified = Some(devices::interfaces::MotorParams {
        k_c: elbow.motor.k_c * 0.7,
        k_v: elbow.motor.k_v * 1.3,
        ..elbow.motor
    });
    let (mut robot, e) = elbow_in_torque_mode_with(elbow, estimator);
    let before = robot.true_joint_torques()[e];
    let target = before + 0.5;
    robot.set_ref_torque(e, target).unwrap();
    let (mut rise, mut t) = (None, 0.0);
    let mut trace = Vec::new();
    for _ in 0..100 {
        robot.step().unwrap();
        t += robot.dt();
        let tau = robot.true_joint_torques()[e];
        trace.push(tau);
        if rise.is_none() && tau >= before + 0.9 * 0.5 {
            rise = Some(t);
        }
    }
    let rise = rise.unwrap_or_else(|| panic!("never reached 90 %: {trace:?}"));
    let last = *trace.last().unwrap();
    (rise, last - target)
}

#[test]
fn a_torque_step_reaches_the_joint_through_the_pi_firmware() {
    if !have_model() {
        return;
    }
    for (name, est, tol) in [
        // The oracle: the loop's own precision.
        ("exact", EstimatorConfig::exact(), 0.002),
        // The default: the forearm's motion from the motor encoders through their filters,
        // the URDF's model of a robot 5 % off. Measured 2026-12-15: −0.0024 N m.
        ("sensed, 5 % model error", EstimatorConfig::default(), 0.005),
    ] {
        let (rise, err) = elbow_step(est);
        eprintln!("{name}: rise time (to 90 %) {:.1} ms, error after 100 ms {err:.4} N m", rise * 1e3);
        // With the feedforward (iCub's firmware, the default) the step is through in a tick.
        assert!(rise <= 0.002 + 1e-9, "{name}: rise time {rise} s");
        assert!(err.abs() < tol, "{name}: steady-state error {err} N m");
    }
}

/// The elbow's 90 % rise time (s) for a +0.5 N m step with torque feedforward `k_ff`.
fn elbow_rise_time(k_ff: f64) -> f64 {
    let mut elbow = JointConfig::default_for("l_elbow");
    elbow.torque_feedforward = k_ff;
    let (mut robot, e) = elbow_in_torque_mode(elbow);
    let before = robot.true_joint_torques()[e];
    robot.set_ref_torque(e, before + 0.5).unwrap();
    for k in 1..=100 {
        robot.step().unwrap();
        if robot.true_joint_torques()[e] >= before + 0.45 {
            return k as f64 * robot.dt();
        }
    }
    f64::INFINITY
}

#[test]
fn the_thesis_s_law_without_feedforward_lags_the_reference() {
    if !have_model() {
        return;
    }
    // §3.2.2 as printed: PI on the error alone, the reference reached as the integral winds up.
    let (with, without) = (elbow_rise_time(1.0), elbow_rise_time(0.0));
    eprintln!("rise time with feedforward {:.1} ms, without {:.1} ms", with * 1e3, without * 1e3);
    assert!(with <= 0.002 + 1e-9, "{with}");
    assert!(without > 0.004 && without < 0.016, "{without}");
}

#[test]
fn switching_a_loaded_joint_into_torque_mode_keeps_its_torque() {
    if !have_model() {
        return;
    }
    // The elbow held in position under its arm's weight, then switched to torque mode with
    // no new reference: the firmware starts the torque loop where the joint is.
    let (mut robot, e, hold) = elbow_held_in_position(JointConfig::default_for("l_elbow"), EstimatorConfig::default());
    assert!(hold.abs() > 0.3, "the elbow carries a load: {hold} N m");
    robot.set_control_mode(e, ControlMode::Torque).unwrap();
    let mut worst: f64 = 0.0;
    for _ in 0..50 {
        robot.step().unwrap();
        worst = worst.max((robot.true_joint_torques()[e] - hold).abs());
    }
    eprintln!("hold {hold:.3} N m; largest change over 50 ms after the switch {worst:.4} N m");
    assert!(worst < 0.02 * hold.abs(), "the torque jumped by {worst} N m");
}

#[test]
fn rotor_inertia_takes_its_share_and_the_ft_estimate_sees_the_link_torque() {
    if !have_model() {
        return;
    }
    // The same elbow torque step with and without 0.05 kg m² of reflected rotor inertia. The
    // elbow's estimate is the Newton-Euler balance of the forearm from its measured motion
    // (no sensor lies beyond it), so it is the torque that reached the link; the ground truth
    // must be that torque (motor minus friction minus armature·θ̈), or the two would differ
    // by armature·θ̈ while the joint accelerates. The torque loop, closed on the link torque,
    // makes the motor supply the rotor's share on top.
    // The oracle estimator: the check is of the ground truth's definition, to round-off.
    let run = |armature: f64| {
        let mut elbow = JointConfig::default_for("l_elbow");
        elbow.armature = armature;
        let (mut robot, e) = elbow_in_torque_mode_with(elbow, EstimatorConfig::exact());
        let nb = robot.model().base_dofs();
        let target = robot.true_joint_torques()[e] + 1.0;
        robot.set_ref_torque(e, target).unwrap();
        let (mut worst_est, mut peak_rotor, mut peak_motor_excess) = (0.0f64, 0.0f64, 0.0f64);
        // 150 ms: the arm swings freely, well before its joint limit.
        let mut tail = Vec::new();
        for k in 0..150 {
            let qd0 = robot.state().nu[nb + e];
            robot.step().unwrap();
            let qdd = (robot.state().nu[nb + e] - qd0) / robot.dt();
            peak_rotor = peak_rotor.max((armature * qdd).abs());
            let truth = robot.true_joint_torques()[e];
            worst_est = worst_est.max((robot.estimated_joint_torques()[e] - truth).abs());
            peak_motor_excess = peak_motor_excess.max(robot.firmware()[e].motor_torque() - truth);
            if k >= 120 {
                tail.push(truth - target);
            }
        }
        // Worst error over the last 30 ms.
        let err = tail.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        (worst_est, peak_rotor, peak_motor_excess, err)
    };
    let (est0, _, excess0, err0) = run(0.0);
    let (est1, rotor1, excess1, err1) = run(0.05);
    eprintln!("no armature: estimate − truth {est0:.2e} N m, motor − link {excess0:.3} N m, error over the last 30 ms {err0:.4}");
    eprintln!(
        "armature 0.05: estimate − truth {est1:.2e} N m, rotor torque up to {rotor1:.3} N m, \
         motor − link {excess1:.3} N m, error over the last 30 ms {err1:.4}"
    );
    assert!(rotor1 > 0.1, "the rotor takes a visible share of the motor torque: {rotor1} N m");
    assert!(excess1 > excess0 + 0.5 * rotor1, "the motor supplies the rotor's share: {excess1} vs {excess0}");
    assert!(est0 < 1e-3 && est1 < 1e-3, "ground truth is the torque that reached the link: {est0}, {est1} N m");
    assert!(
        err0 < 0.01 && err1 < 0.1,
        "the torque loop still reaches its reference (slower with a rotor): {err0}, {err1}"
    );
}

#[test]
fn ft_offsets_are_calibrated_on_the_pole_and_refused_on_the_floor() {
    if !have_model() {
        return;
    }
    let offset = [1.5, -0.8, 2.0, 0.05, -0.03, 0.02];
    // The oracle estimator: what is checked is the calibration, to the sensors' noise.
    let mut config = SimConfig { fixed_base: true, estimator: EstimatorConfig::exact(), ..Default::default() };
    config.ft.offset = offset;
    let mut robot = SimRobot::new(config.clone()).unwrap();
    let n = devices::interfaces::AxisInfo::axes(&robot);
    robot.set_control_modes(&vec![ControlMode::Position; n]).unwrap();
    for _ in 0..300 {
        robot.step().unwrap();
    }
    let before = (robot.estimated_joint_torques() - robot.true_joint_torques()).amax();
    assert!(before > 0.1, "uncalibrated offsets bias the estimate: {before} N m");
    let found = robot.calibrate_ft_offsets(1000).unwrap();
    assert_eq!(found.len(), 6);
    for (s, o) in found.iter().enumerate() {
        for a in 0..6 {
            // Noise 0.05 N / 0.002 N m per sample, averaged over 1000: ~1.6e-3 / 6e-5.
            let tol = if a < 3 { 0.01 } else { 5e-4 };
            assert!((o[a] - offset[a]).abs() < tol, "sensor {s}, axis {a}: {} vs {}", o[a], offset[a]);
        }
    }
    // The estimator now works on corrected readings: its torques match the ground truth again.
    robot.step().unwrap();
    let err = (robot.estimated_joint_torques() - robot.true_joint_torques()).amax();
    assert!(err < 0.05, "estimate after calibration: {err} N m (before: {before})");

    // Standing, the feet touch the floor: the model cannot predict the foot sensors.
    config.fixed_base = false;
    let mut standing = SimRobot::new(config).unwrap();
    let e = standing.calibrate_ft_offsets(10).unwrap_err();
    assert!(matches!(e, SimError::Config(ref m) if m.contains("off the ground")), "{e}");
    assert!(standing.calibrate_ft_offsets(0).is_err());
}

#[test]
fn end_stops_are_part_of_the_ground_truth_torque() {
    if !have_model() {
        return;
    }
    // Hanging on the pole with every joint idle, limbs swing down onto their end stops and
    // rest there (5 s to settle). An idle joint's motor gives nothing, so what holds a resting limb up is its
    // stop: averaged over the last second (rapier's limit constraint chatters from step to
    // step), the ground-truth torque of a joint on its stop must be the static gravity torque
    // of its posture (computed apart, from the simulated robot's masses at the mean posture),
    // and so must the F/T estimate's.
    let mut robot = SimRobot::new(SimConfig { fixed_base: true, ..Default::default() }).unwrap();
    let n = devices::interfaces::AxisInfo::axes(&robot);
    robot.set_control_modes(&vec![ControlMode::Idle; n]).unwrap();
    let (mut truth, mut est, mut stop, mut q) =
        (vec![0.0; n], vec![0.0; n], vec![0.0f64; n], nalgebra::DVector::zeros(n));
    let mut samples = 0.0;
    for k in 0..6000 {
        robot.step().unwrap();
        if k >= 5000 {
            for j in 0..n {
                truth[j] += robot.true_joint_torques()[j];
                est[j] += robot.estimated_joint_torques()[j];
                stop[j] = stop[j].max(robot.end_stop_torques()[j].abs());
            }
            q += &robot.state().joint_pos;
            samples += 1.0;
        }
    }
    let m = robot.true_model().clone();
    let mut st = wbi::dynamics::State::zeros(&m);
    st.base = robot.state().base;
    st.joint_pos = q / samples;
    let mut d = wbi::dynamics::Data::new(&m);
    wbi::dynamics::gravity_forces(&m, &mut d, &st).unwrap();
    let (mut worst_truth, mut worst_est, mut on_stops) = (0.0f64, 0.0f64, 0);
    for j in 0..n {
        if stop[j] < 0.1 {
            continue;
        }
        on_stops += 1;
        let g = d.tau[m.base_dofs() + j];
        worst_truth = worst_truth.max((truth[j] / samples - g).abs());
        worst_est = worst_est.max((est[j] / samples - g).abs());
    }
    eprintln!(
        "{on_stops} joints on their stops: mean truth − static gravity torque {worst_truth:.4} N m, mean estimate − it {worst_est:.4} N m"
    );
    // Within 2× of what was measured (2026-12-15, 8 joints): 0.0014 N m, and 0.48 N m for the
    // estimate (its model is 5 % off; torso roll's is the worst).
    assert!(on_stops >= 4, "limbs rest on their stops: {on_stops} joints");
    assert!(worst_truth < 0.003, "the ground truth carries the stops' push: {worst_truth} N m");
    assert!(worst_est < 1.0, "the estimate sees the stops' push: {worst_est} N m");
}

#[test]
fn bad_configurations_and_references_are_clear_errors() {
    if !have_model() {
        return;
    }
    let err = |c: SimConfig| SimRobot::new(c).err().expect("must fail");
    let e = err(SimConfig { joints: vec!["no_such_joint".into()], ..Default::default() });
    assert!(e.to_string().contains("no_such_joint"), "{e}");
    let e = err(SimConfig { urdf: Some("/nonexistent/model.urdf".into()), ..Default::default() });
    assert!(matches!(e, SimError::Model(_)), "{e}");
    let mut bad = JointConfig::default_for("l_knee");
    bad.position_pid.kp = -1.0;
    let mut c = SimConfig::default();
    c.joint_params.insert("l_knee".into(), bad);
    assert!(err(c).to_string().contains("kp"));
    let e = err(SimConfig { dt: f64::NAN, ..Default::default() });
    assert!(matches!(e, SimError::Config(_)));
    let e = err(SimConfig { contact_prediction_distance: -0.001, ..Default::default() });
    assert!(e.to_string().contains("contact_prediction_distance"), "{e}");
    let mut bad = JointConfig::default_for("l_elbow");
    bad.armature = -0.01;
    let mut c = SimConfig::default();
    c.joint_params.insert("l_elbow".into(), bad);
    assert!(err(c).to_string().contains("armature"));
    assert!(SimConfig::from_json(r#"{"dtt": 0.001}"#).is_err(), "unknown fields are refused");

    let mut robot = SimRobot::new(SimConfig::default()).unwrap();
    let n = devices::interfaces::AxisInfo::axes(&robot);
    assert!(matches!(robot.set_ref_torque(0, 1.0), Err(DeviceError::WrongMode { .. })));
    robot.set_control_modes(&vec![ControlMode::Torque; n]).unwrap();
    let mut refs = vec![0.0; n];
    robot.set_ref_torques(&refs).unwrap();
    refs[3] = f64::NAN;
    assert!(matches!(robot.set_ref_torques(&refs), Err(DeviceError::NotFinite { .. })));
    assert!(matches!(robot.set_ref_torque(2, f64::INFINITY), Err(DeviceError::NotFinite { .. })));
    let mut out = vec![0.0; n];
    robot.ref_torques(&mut out).unwrap();
    assert!(out.iter().all(|v| *v == 0.0), "a refused reference is not applied: {out:?}");
    robot.step().unwrap();
    assert!(robot.state().nu.iter().all(|v| v.is_finite()));
}

#[test]
fn the_registry_creates_the_simulator_from_json() {
    if !have_model() {
        return;
    }
    let mut reg = Registry::new();
    sim_device::register(&mut reg);
    let cfg: DeviceConfig =
        serde_json::from_value(serde_json::json!({"name": "icub", "driver": "sim_icub", "params": {"seed": 3}}))
            .unwrap();
    let mut dev = reg.create(&cfg).unwrap();
    assert_eq!(dev.driver(), "sim_icub");
    assert_eq!(dev.axis_info().unwrap().axes(), 23);
    assert_eq!(dev.ft_sensors().unwrap().ft_sensor_count(), 6);
    assert!(dev.torque_control().is_some());
    let bad: DeviceConfig = serde_json::from_value(
        serde_json::json!({"name": "icub", "driver": "sim_icub", "params": {"floor_friction": -1.0}}),
    )
    .unwrap();
    assert!(reg.create(&bad).is_err());
}

#[test]
fn real_time_never_runs_ahead_of_the_wall_clock_and_restores_the_thread() {
    if !have_model() {
        return;
    }
    use sim_device::clock::{run, ClockMode, RealtimeOptions};
    let mut robot = SimRobot::new(SimConfig::default()).unwrap();
    let policy_before = sched_policy();
    let mut ticks = 0u64;
    let stats = run(&mut robot, ClockMode::Realtime(RealtimeOptions::default()), 0.3, |_| {
        ticks += 1;
        Ok(())
    })
    .unwrap();
    assert_eq!(stats.steps, 300);
    assert_eq!(ticks, 300, "the callback runs once per tick");
    assert!((robot.time() - 0.3).abs() < 1e-9, "simulated clock: {}", robot.time());
    // Ticks start at absolute deadlines, so 300 of them cannot take less than 299 periods.
    assert!(stats.wall_time >= 0.299, "ran ahead of the wall clock: {} s", stats.wall_time);
    assert!(stats.stalls <= stats.overruns);
    assert!(stats.p50_step <= stats.p99_step && stats.p99_step <= stats.p999_step);
    assert!(stats.p50_step > 0.0 && stats.max_step > 0.0);
    let measures = stats.setup.applied.len() + stats.setup.refused.len();
    assert_eq!(measures, 3, "mlockall, SCHED_FIFO and poll idle each applied or refused: {:?}", stats.setup);
    assert_eq!(sched_policy(), policy_before, "the scheduler is restored after the run");

    // Lockstep takes no OS measures and counts no overruns.
    let stats = run(&mut robot, ClockMode::Lockstep, 0.05, |_| Ok(())).unwrap();
    assert_eq!((stats.steps, stats.overruns), (50, 0));
    assert!(stats.setup.applied.is_empty() && stats.setup.refused.is_empty());
}

/// The calling thread's scheduling policy.
fn sched_policy() -> i32 {
    // SAFETY: a query of the calling thread.
    unsafe { libc::sched_getscheduler(0) }
}

#[test]
fn the_simulated_robot_is_its_urdf_with_seeded_errors() {
    if !have_model() {
        return;
    }
    let a = SimRobot::new(SimConfig::default()).unwrap();
    let (nominal, truth) = (a.model(), a.true_model());
    let bound = ModelErrorConfig::default();
    let (mut worst_mass, mut worst_com, mut changed) = (0.0f64, 0.0f64, 0);
    for (n, t) in nominal.bodies.iter().zip(&truth.bodies) {
        let dm = (t.inertia.mass / n.inertia.mass - 1.0).abs();
        worst_mass = worst_mass.max(dm);
        worst_com = worst_com.max((t.inertia.com - n.inertia.com).amax());
        changed += (dm > 1e-3) as usize;
    }
    eprintln!(
        "{changed} of {} bodies' masses off by more than 0.1 %; worst {worst_mass:.4}, CoM {worst_com:.4} m; total {:.3} kg against {:.3}",
        nominal.bodies.len(),
        truth.total_mass(),
        nominal.total_mass()
    );
    assert!(worst_mass <= bound.mass && worst_com <= bound.com);
    assert!(changed > nominal.bodies.len() / 2, "most bodies are off");
    // Seeded: the same robot again; another seed, another robot; none, the URDF.
    let b = SimRobot::new(SimConfig::default()).unwrap();
    assert_eq!(b.true_model().bodies, truth.bodies);
    let mut other = SimConfig::default();
    other.estimator.model_error.seed = 8;
    assert_ne!(SimRobot::new(other).unwrap().true_model().bodies, truth.bodies);
    let mut none = SimConfig::default();
    none.estimator.model_error = ModelErrorConfig::NONE;
    let c = SimRobot::new(none).unwrap();
    assert_eq!(c.true_model().bodies, c.model().bodies);
}

#[test]
fn the_idealized_profile_is_frictionless_noiseless_and_exact() {
    if !have_model() {
        return;
    }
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

#[test]
fn bad_estimator_configurations_are_clear_errors() {
    if !have_model() {
        return;
    }
    let err = |f: &dyn Fn(&mut SimConfig)| {
        let mut c = SimConfig::default();
        f(&mut c);
        SimRobot::new(c).err().expect("must fail").to_string()
    };
    let e = err(&|c| c.estimator.contact_frames = vec!["chest".into(), "root_link".into()]);
    assert!(e.contains("same subtree"), "{e}");
    let e = err(&|c| c.estimator.contact_frames = vec!["no_such_frame".into()]);
    assert!(e.contains("no_such_frame"), "{e}");
    let e = err(&|c| c.estimator.velocity_cutoff_hz = 0.0);
    assert!(e.contains("velocity_cutoff_hz"), "{e}");
    let e = err(&|c| c.estimator.model_error.mass = 0.9);
    assert!(e.contains("model_error.mass"), "{e}");
    let e = err(&|c| c.estimator.encoder_counts_per_rev = f64::NAN);
    assert!(e.contains("encoder_counts_per_rev"), "{e}");
    // Unknown fields in JSON are refused.
    assert!(SimConfig::from_json(r#"{"estimator": {"sorce": "exact"}}"#).is_err());
    let c = SimConfig::from_json(r#"{"estimator": {"source": "exact"}, "profile": "idealized"}"#).unwrap();
    assert_eq!((c.estimator.source, c.profile), (EstimatorSource::Exact, sim_device::Profile::Idealized));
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
fn pushes_on_the_chest_and_a_thigh_leave_the_torque_estimates_as_accurate_as_standing() {
    if !have_model() {
        return;
    }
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
