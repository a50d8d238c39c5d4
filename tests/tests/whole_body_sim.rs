//! The Whole-Body Interface over the simulated iCub in-process (release build): the gravity
//! compensation controller of `controllers`, which sees only the WBI traits, holds the robot
//! up through `devices::whole_body::WholeBody`, and the one base estimator (leg kinematics
//! with the contact foot chosen from the F/T sensors) and the contact wrenches from the foot
//! F/T sensors agree with the simulator's ground truth.

use controllers::gravity_comp::{GravityCompConfig, GravityCompensation};
use controllers::{run, run_with, Timing};
use devices::whole_body::{WholeBody, WholeBodyConfig};
use nalgebra::UnitQuaternion;
use sim_device::{Foot, SimConfig, SimRobot};
use wbi::WholeBodyRobot;

/// The WBI over a fresh simulator, anchored where the simulator put the left sole.
pub fn local_icub() -> WholeBody {
    let sim = SimRobot::new(SimConfig::default()).unwrap();
    let sole = sim.frame_pose("l_sole").unwrap();
    let q = UnitQuaternion::from_matrix(&sole.rot);
    let cfg = WholeBodyConfig {
        world_sole: Some([sole.pos.x, sole.pos.y, sole.pos.z, q.w, q.i, q.j, q.k]),
        ..Default::default()
    };
    let model = sim.model().clone();
    WholeBody::new(model, vec![Box::new(sim)], vec![], cfg).unwrap()
}

fn sim(wb: &mut WholeBody) -> &mut SimRobot {
    wb.boards_mut()[0].as_any_mut().downcast_mut::<SimRobot>().unwrap()
}

#[test]
#[ignore = "needs icub-models"]
fn gravity_compensation_through_the_wbi_holds_the_simulated_icub_and_the_estimates_match_the_truth() {
    test_support::refs::require_icub_model();
    let (mut pos_err, mut rot_err, mut vel_err, mut wrench_err, mut drift) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let mut base0 = None;
    let mut wb = local_icub();
    let mut c = GravityCompensation::new(GravityCompConfig::default());
    WholeBodyRobot::update(&mut wb).unwrap();
    controllers::Controller::configure(&mut c, &mut wb).unwrap();
    controllers::Controller::start(&mut c, &mut wb).unwrap();
    for k in 0..3000 {
        let t = WholeBodyRobot::update(&mut wb).unwrap().unwrap();
        controllers::Controller::step(&mut c, t, &mut wb).unwrap();
        WholeBodyRobot::commit(&mut wb).unwrap();
        WholeBodyRobot::step_clock(&mut wb, 1).unwrap();
        if k < 500 {
            continue;
        }
        // After the step the snapshot is one tick old; compare at the same instant.
        WholeBodyRobot::update(&mut wb).unwrap();
        let est = wb.snapshot().state.clone();
        let (lw, rw) = {
            let (w, _) = wb.contact_wrenches();
            (w[0], w[1])
        };
        let s = sim(&mut wb);
        let truth = s.state().clone();
        let b0 = *base0.get_or_insert(truth.base.pos);
        drift = drift.max((truth.base.pos - b0).norm());
        pos_err = pos_err.max((est.base.pos - truth.base.pos).norm());
        rot_err = rot_err.max((est.base.rot - truth.base.rot).amax());
        vel_err = vel_err.max((est.nu.rows(0, 6) - truth.nu.rows(0, 6)).amax());
        for (w, foot) in [(lw, Foot::Left), (rw, Foot::Right)] {
            let gt = s.foot_wrench(foot);
            for i in 0..3 {
                wrench_err = wrench_err.max((w[i] - gt[i]).abs());
            }
        }
    }
    eprintln!("base: position error {pos_err:e} m, rotation {rot_err:e}, velocity {vel_err:e}; contact force error {wrench_err} N; drift {drift:e} m");
    // Measured with the simulator's default, sensed estimator (12-bit joint encoders, filtered
    // motor-encoder velocities, a robot 5 % off its URDF; 2026-12-15): drift 3.0 mm, base
    // 1.15 mm, 2.4e-3, 3.1e-2 m/s, contact force 0.69 N. With the exact one they were
    // 0.33 mm, 4.0e-4, 2.0e-4 and 0.24 N. Bounds at about 2×.
    assert!(drift < 6e-3, "the robot moved {drift} m");
    assert!(pos_err < 2.3e-3, "estimated base position off by {pos_err} m");
    assert!(rot_err < 4.8e-3, "estimated base rotation off by {rot_err}");
    assert!(vel_err < 6.2e-2, "estimated base velocity off by {vel_err}");
    assert!(wrench_err < 1.4, "contact force from the foot F/T off by {wrench_err} N");
    assert!(wb.estimator().unwrap().contacts().iter().all(|&c| c), "both feet in contact");
}

#[test]
#[ignore = "needs icub-models"]
fn the_runner_runs_the_controller_in_lockstep_and_stops_it_safe() {
    test_support::refs::require_icub_model();
    let mut wb = local_icub();
    let z0 = sim(&mut wb).state().base.pos;
    let mut c = GravityCompensation::new(GravityCompConfig::default());
    let mut ticks = 0;
    let stats = run_with(&mut c, &mut wb, Timing::Lockstep, 2.0, |_, _, _| {
        ticks += 1;
        Ok(())
    })
    .unwrap();
    assert_eq!((stats.ticks, ticks), (2000, 2000));
    assert!((stats.robot_time - 2.0).abs() < 1e-9, "{stats:?}");
    let s = sim(&mut wb);
    let moved = (s.state().base.pos - z0).norm();
    eprintln!("base moved {moved:e} m in 2 s");
    // Measured 2.8 mm with the default, sensed estimator (0.49 mm with the exact one;
    // 2026-12-15).
    assert!(moved < 5.7e-3, "it stood: moved {moved} m");
    // Stopped in position hold.
    use devices::interfaces::ControlModes;
    assert_eq!(s.control_mode(0).unwrap(), devices::ControlMode::Position);
}

/// The angle between the world's vertical seen in the estimated and in the true base axes.
fn tilt_error(est: &nalgebra::Matrix3<f64>, truth: &nalgebra::Matrix3<f64>) -> f64 {
    let z = nalgebra::Vector3::z();
    (est.transpose() * z).angle(&(truth.transpose() * z))
}

#[test]
#[ignore = "needs icub-models"]
fn the_imu_corrects_the_tilt_of_a_wrong_anchor_and_kinematics_alone_does_not() {
    test_support::refs::require_icub_model();
    let tilt_run = |imu: bool| -> (f64, f64) {
        let robot = SimRobot::new(SimConfig::default()).unwrap();
        let sole = robot.frame_pose("l_sole").unwrap();
        // The estimator is told the left sole is rolled by 0.05 rad: a foot on a wedge it
        // does not know about, or a wrong start pose.
        let wrong = sole.rot * nalgebra::Rotation3::from_euler_angles(0.05, 0.0, 0.0).into_inner();
        let q = UnitQuaternion::from_matrix(&wrong);
        let mut est = wbi::estimation::BaseEstimatorConfig::default();
        if imu {
            est.imu =
                Some(wbi::estimation::ImuFusion { sensor: "head_imu".into(), frame: "imu_frame".into(), gain: 0.005 });
        }
        let cfg = WholeBodyConfig {
            base: devices::whole_body::BaseSource::Estimated(est),
            world_sole: Some([sole.pos.x, sole.pos.y, sole.pos.z, q.w, q.i, q.j, q.k]),
            ..Default::default()
        };
        let model = robot.model().clone();
        let mut wb = WholeBody::new(model, vec![Box::new(robot)], vec![], cfg).unwrap();
        // The robot is held still (position mode); only the estimate moves.
        wbi::WholeBodyActuators::set_control_mode(&mut wb, wbi::JointSelector::All, wbi::ControlMode::Position)
            .unwrap();
        let mut first = 0.0;
        for k in 0..1500 {
            WholeBodyRobot::update(&mut wb).unwrap();
            let est = wb.snapshot().state.base.rot;
            let truth = sim(&mut wb).state().base.rot;
            if k == 0 {
                first = tilt_error(&est, &truth);
            }
            WholeBodyRobot::step_clock(&mut wb, 1).unwrap();
        }
        WholeBodyRobot::update(&mut wb).unwrap();
        let est = wb.snapshot().state.base.rot;
        let truth = sim(&mut wb).state().base.rot;
        (first, tilt_error(&est, &truth))
    };
    let (k0, k1) = tilt_run(false);
    let (i0, i1) = tilt_run(true);
    eprintln!("tilt error: kinematics {k0:.4} -> {k1:.4} rad; with the IMU {i0:.4} -> {i1:.4} rad");
    assert!((k0 - 0.05).abs() < 0.01 && (k1 - 0.05).abs() < 0.01, "kinematics alone keeps the error");
    // Measured 1.1e-3 rad after 1.5 s at gain 0.005, what the 12-bit joint encoders' 1.5 mrad
    // allow the kinematics (1e-4 with exact encoders; 2026-12-15).
    assert!(i1 < 2.2e-3, "the IMU removes it: {i1}");
}

#[test]
#[ignore = "needs icub-models"]
fn an_external_wrench_on_a_hand_is_seen_beyond_the_arm_ft_sensor() {
    test_support::refs::require_icub_model();
    use devices::interfaces::{ControlModes, Simulation, SixAxisForceTorqueSensors};
    let mut s = SimRobot::new(SimConfig { start_mode: sim_device::StartMode::Position, ..Default::default() }).unwrap();
    // The simulated robot's own masses: what is checked is the sensor and the balance, not the
    // URDF's 5 % model error (which would add ~0.4 N here).
    let model = s.true_model().clone();
    let mut data = wbi::Data::new(&model);
    let k = model.ft_sensors.iter().position(|f| f.name == "l_arm_ft").unwrap();
    let contact = |s: &SimRobot, data: &mut wbi::Data| {
        let mut w = [0.0; 6];
        s.ft_measure(k, &mut w).unwrap();
        let m = wbi::spatial::Force::new(
            nalgebra::Vector3::new(w[0], w[1], w[2]),
            nalgebra::Vector3::new(w[3], w[4], w[5]),
        );
        wbi::dynamics::forward_kinematics(&model, data, s.state()).unwrap();
        wbi::estimation::static_contact_wrench(&model, data, k, &m).unwrap().lin
    };
    assert_eq!(s.control_mode(0).unwrap(), devices::ControlMode::Position);
    for _ in 0..500 {
        s.step().unwrap();
    }
    // Nothing touches the arm: what lies beyond its sensor only weighs (the forearm and the
    // hand, bodies of their own: their weight is part of the balance).
    let idle = contact(&s, &mut data);
    // Pushed down for 2 s; read once the arm has settled against the push (the estimate is
    // quasi-static).
    Simulation::apply_external_wrench(&mut s, "l_hand", [0.0, 0.0, -10.0, 0.0, 0.0, 0.0], 2.0).unwrap();
    for _ in 0..1500 {
        s.step().unwrap();
    }
    let pushed = contact(&s, &mut data);
    eprintln!("contact beyond l_arm_ft: idle {idle:?} N, pushed {pushed:?} N");
    // Measured: 0.25 N idle, 0.09 N off the push (2026-12-15).
    assert!(idle.norm() < 0.5, "{idle:?}");
    assert!((pushed - nalgebra::Vector3::new(0.0, 0.0, -10.0)).norm() < 0.2, "{pushed:?}");
}

#[test]
#[ignore = "needs icub-models"]
fn the_base_estimator_anchors_on_the_loaded_foot() {
    test_support::refs::require_icub_model();
    use controllers::balancing::{BalancingConfig, ComShift, MomentumBalancing};
    use devices::whole_body::BaseSource;
    use wbi::estimation::BaseEstimatorConfig;
    // The balancer moves 60 % of the way over the right foot, which then carries most of the
    // weight: the anchor moves to it, unless switching waits for the left foot to lift.
    for (ratio, anchor) in [(1.5, 1usize), (f64::INFINITY, 0)] {
        let robot = SimRobot::new(SimConfig::default()).unwrap();
        let sole = robot.frame_pose("l_sole").unwrap();
        let q = UnitQuaternion::from_matrix(&sole.rot);
        let cfg = WholeBodyConfig {
            base: BaseSource::Estimated(BaseEstimatorConfig { anchor_switch_ratio: ratio, ..Default::default() }),
            world_sole: Some([sole.pos.x, sole.pos.y, sole.pos.z, q.w, q.i, q.j, q.k]),
            ..Default::default()
        };
        let model = robot.model().clone();
        let mut wb = WholeBody::new(model, vec![Box::new(robot)], vec![], cfg).unwrap();
        let shift = ComShift { foot: "r_sole".into(), start: 0.2, duration: 1.5, fraction: 0.6, with_posture: true };
        let mut c = MomentumBalancing::new(BalancingConfig { com_shift: Some(shift), ..Default::default() });
        run(&mut c, &mut wb, Timing::LockstepEvery { ticks: 10, delay: 0 }, 2.5).unwrap();
        let (got, switches) = wb.estimator().unwrap().anchor();
        WholeBodyRobot::update(&mut wb).unwrap();
        let est = wb.snapshot().state.base.pos;
        let truth = sim(&mut wb).state().base.pos;
        eprintln!("ratio {ratio}: anchor {got} after {switches} switches; base error {:.2e} m", (est - truth).norm());
        assert_eq!(got, anchor, "ratio {ratio}");
        assert!(sim(&mut wb).state().base.pos.z > 0.6, "it stood");
    }
}
