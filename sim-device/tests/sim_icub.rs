//! The simulated iCub alone, driven through its device interfaces (release build: `cargo
//! test --release`): the rag-doll fall, a torque step through the firmware, F/T offsets,
//! end stops, the robot as its URDF with seeded errors, and bad configurations and
//! references. Standing under a controller (gravity compensation through the WBI) is the
//! integration tests' `sim_standing.rs`: this crate runs no controller.

use devices::interfaces::{ControlModes, TorqueControl};
use devices::{ControlMode, DeviceConfig, DeviceError, Registry};
use sim_device::{EstimatorConfig, EstimatorSource, JointConfig, ModelErrorConfig, SimConfig, SimError, SimRobot};

#[test]
#[ignore = "needs icub-models"]
fn idle_joints_fall_like_a_rag_doll_without_blowing_up() {
    test_support::refs::require_icub_model();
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
#[ignore = "needs icub-models"]
fn a_torque_step_reaches_the_joint_through_the_pi_firmware() {
    test_support::refs::require_icub_model();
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
    elbow.torque_pid.kff = k_ff;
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
#[ignore = "needs icub-models"]
fn the_thesis_s_law_without_feedforward_lags_the_reference() {
    test_support::refs::require_icub_model();
    // §3.2.2 as printed: PI on the error alone, the reference reached as the integral winds up.
    let (with, without) = (elbow_rise_time(1.0), elbow_rise_time(0.0));
    eprintln!("rise time with feedforward {:.1} ms, without {:.1} ms", with * 1e3, without * 1e3);
    assert!(with <= 0.002 + 1e-9, "{with}");
    assert!(without > 0.004 && without < 0.016, "{without}");
}

#[test]
#[ignore = "needs icub-models"]
fn switching_a_loaded_joint_into_torque_mode_keeps_its_torque() {
    test_support::refs::require_icub_model();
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
#[ignore = "needs icub-models"]
fn rotor_inertia_takes_its_share_and_the_ft_estimate_sees_the_link_torque() {
    test_support::refs::require_icub_model();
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
#[ignore = "needs icub-models"]
fn ft_offsets_are_calibrated_on_the_pole_and_refused_on_the_floor() {
    test_support::refs::require_icub_model();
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
#[ignore = "needs icub-models"]
fn end_stops_are_part_of_the_ground_truth_torque() {
    test_support::refs::require_icub_model();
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
#[ignore = "needs icub-models"]
fn bad_configurations_and_references_are_clear_errors() {
    test_support::refs::require_icub_model();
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
#[ignore = "needs icub-models"]
fn the_registry_creates_the_simulator_from_json() {
    test_support::refs::require_icub_model();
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
#[ignore = "needs icub-models"]
fn the_simulated_robot_is_its_urdf_with_seeded_errors() {
    test_support::refs::require_icub_model();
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
#[ignore = "needs icub-models"]
fn bad_estimator_configurations_are_clear_errors() {
    test_support::refs::require_icub_model();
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

#[test]
#[ignore = "needs icub-models"]
fn the_neck_and_wrists_are_position_only_joints_that_start_holding() {
    test_support::refs::require_icub_model();
    use devices::interfaces::{AxisInfo, InteractionMode, InteractionModes};
    let config = SimConfig { joints: sim_device::config::all_icub_joints(), fixed_base: true, ..Default::default() };
    let mut robot = SimRobot::new(config.clone()).unwrap();
    assert_eq!(AxisInfo::axes(&robot), 32);
    let wrist = robot.model().joint("l_wrist_pitch").unwrap();
    let knee = robot.model().joint("l_knee").unwrap();
    // The default start mode is idle, but a position-only joint starts holding.
    assert_eq!(robot.control_mode(wrist).unwrap(), ControlMode::Position);
    assert_eq!(robot.control_mode(knee).unwrap(), ControlMode::Idle);
    let e = robot.set_control_mode(wrist, ControlMode::Torque).unwrap_err();
    assert!(matches!(&e, DeviceError::Refused(r) if r.contains("position-controlled only")), "{e}");
    assert!(robot.set_interaction_mode(wrist, InteractionMode::Compliant).is_err());
    robot.set_control_mode(wrist, ControlMode::Velocity).unwrap();
    robot.set_control_mode(knee, ControlMode::Torque).unwrap();
    // Held for a second on the pole, the wrist stays put (its PD against the hand's weight).
    robot.set_control_mode(wrist, ControlMode::Position).unwrap();
    let q0 = robot.state().joint_pos[wrist];
    for _ in 0..1000 {
        robot.step().unwrap();
    }
    assert!((robot.state().joint_pos[wrist] - q0).abs() < 0.02, "{} from {q0}", robot.state().joint_pos[wrist]);
    // The opposite case: with no position-only joints the same wrist takes torque mode.
    let mut free = SimRobot::new(SimConfig { position_only: vec![], ..config }).unwrap();
    assert_eq!(free.control_mode(wrist).unwrap(), ControlMode::Idle);
    free.set_control_mode(wrist, ControlMode::Torque).unwrap();
}
