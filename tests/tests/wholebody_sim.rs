//! The Whole-Body Interface over the simulated iCub in-process (release build): the gravity
//! compensation controller of `controllers`, which sees only the WBI traits, holds the robot
//! up through `devices::wholebody::WholeBody`, and the one base estimator (leg kinematics
//! with the contact foot chosen from the F/T sensors) and the contact wrenches from the foot
//! F/T sensors agree with the simulator's ground truth.

use controllers::gravity_comp::{GravityCompConfig, GravityCompensation};
use controllers::{run, Timing};
use devices::wholebody::{WholeBody, WholeBodyConfig};
use nalgebra::UnitQuaternion;
use sim_device::{Foot, SimConfig, SimRobot};
use wbi::WholeBodyRobot;

#[path = "../support/skip.rs"]
mod skip;
use skip::skip;

fn have_model() -> bool {
    if wbi::icub::find_model(None, "iCubGazeboV2_5").map(|p| p.is_file()).unwrap_or(false) {
        true
    } else {
        skip("iCub model not found (pip install icub-models)");
        false
    }
}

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
fn gravity_compensation_through_the_wbi_holds_the_simulated_icub_and_the_estimates_match_the_truth() {
    if !have_model() {
        return;
    }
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
    assert!(drift < 1e-3, "the robot moved {drift} m");
    // Measured: 0.33 mm, 4.0e-4, 2.0e-4 and 0.24 N (2026-12-15); bounds at about 2×.
    assert!(pos_err < 7e-4, "estimated base position off by {pos_err} m");
    assert!(rot_err < 1e-3, "estimated base rotation off by {rot_err}");
    assert!(vel_err < 5e-4, "estimated base velocity off by {vel_err}");
    assert!(wrench_err < 0.5, "contact force from the foot F/T off by {wrench_err} N");
    assert!(wb.estimator().unwrap().contacts().iter().all(|&c| c), "both feet in contact");
}

#[test]
fn the_runner_runs_the_controller_in_lockstep_and_stops_it_safe() {
    if !have_model() {
        return;
    }
    let mut wb = local_icub();
    let z0 = sim(&mut wb).state().base.pos;
    let mut c = GravityCompensation::new(GravityCompConfig::default());
    let mut ticks = 0;
    let stats = run(&mut c, &mut wb, Timing::Lockstep, 2.0, |_, _, _| {
        ticks += 1;
        Ok(())
    })
    .unwrap();
    assert_eq!((stats.ticks, ticks), (2000, 2000));
    assert!((stats.robot_time - 2.0).abs() < 1e-9, "{stats:?}");
    let s = sim(&mut wb);
    assert!((s.state().base.pos - z0).norm() < 5e-3, "it stood");
    // Stopped in position hold.
    use devices::interfaces::ControlModes;
    assert_eq!(s.control_mode(0).unwrap(), devices::ControlMode::Position);
}
