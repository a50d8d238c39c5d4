//! The run loop on a robot of the test's own (a one-joint arm whose clock the test owns):
//! what each timing does to the robot's clock and to the controller, the pacing of
//! `Timing::Paced` against the wall clock, the lifecycle on errors, and bad timings refused.

use controllers::{run, run_with, ControlError, Controller, Timing};
use nalgebra::{DVector, Vector6};
use wbi::spatial::Se3;
use wbi::{
    ControlMode, Estimate, JointSelector, Model, ModelOptions, Stamped, Time, WbiError, WholeBodyActuators,
    WholeBodyRobot, WholeBodyStates,
};

const ARM: &str = r#"<robot name="arm"><link name="base"/><link name="l1"><inertial><mass value="1"/><inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link><joint name="j" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="10"/></joint></robot>"#;

/// A robot that counts: its ticks (1 ms each), updates, commits, steps and references.
struct Counter {
    model: Model,
    ticks: u64,
    updates: u64,
    commits: u64,
    /// The `ticks` argument of each `step_clock`/`commit_and_step`, in order.
    steps: Vec<u32>,
    refs: u64,
    fail_update_at: Option<u64>,
}

impl Counter {
    fn new() -> Counter {
        let model = Model::from_urdf_str(ARM, &ModelOptions { fixed_base: true, ..Default::default() }).unwrap();
        Counter { model, ticks: 0, updates: 0, commits: 0, steps: Vec::new(), refs: 0, fail_update_at: None }
    }
}

impl WholeBodyStates for Counter {
    fn available(&self) -> Vec<Estimate> {
        Vec::new()
    }
    fn joint_positions(&mut self, out: &mut DVector<f64>) -> Result<Option<Time>, WbiError> {
        out.fill(0.0);
        Ok(None)
    }
    fn joint_velocities(&mut self, out: &mut DVector<f64>) -> Result<Option<Time>, WbiError> {
        out.fill(0.0);
        Ok(None)
    }
    fn joint_torques(&mut self, out: &mut DVector<f64>) -> Result<Option<Time>, WbiError> {
        out.fill(0.0);
        Ok(None)
    }
    fn base_pose(&mut self) -> Result<Stamped<Se3>, WbiError> {
        Ok(Stamped { value: Se3::IDENTITY, time: None })
    }
    fn base_velocity(&mut self) -> Result<Stamped<Vector6<f64>>, WbiError> {
        Ok(Stamped { value: Vector6::zeros(), time: None })
    }
    fn force_torque(&mut self, _sensor: usize) -> Result<Stamped<Vector6<f64>>, WbiError> {
        Err(WbiError::NotImplemented("F/T"))
    }
}

impl WholeBodyActuators for Counter {
    fn set_control_mode(&mut self, _joints: JointSelector, _mode: ControlMode) -> Result<(), WbiError> {
        Ok(())
    }
    fn control_mode(&mut self, _joint: usize) -> Result<ControlMode, WbiError> {
        Ok(ControlMode::Torque)
    }
    fn set_references(&mut self, _joints: JointSelector, _refs: &[f64]) -> Result<(), WbiError> {
        self.refs += 1;
        Ok(())
    }
}

impl WholeBodyRobot for Counter {
    fn model(&self) -> &Model {
        &self.model
    }
    fn update(&mut self) -> Result<Option<Time>, WbiError> {
        self.updates += 1;
        if self.fail_update_at == Some(self.updates) {
            return Err(WbiError::Communication("the robot is gone".into()));
        }
        Ok(Some(Time(self.ticks as f64 * 1e-3)))
    }
    fn commit(&mut self) -> Result<(), WbiError> {
        self.commits += 1;
        Ok(())
    }
    fn step_clock(&mut self, ticks: u32) -> Result<(), WbiError> {
        self.steps.push(ticks);
        self.ticks += ticks as u64;
        Ok(())
    }
    fn step_size(&self) -> Option<f64> {
        Some(1e-3)
    }
}

/// Sends a zero torque each step and records the lifecycle.
#[derive(Default)]
struct Zero {
    configured: u32,
    started: u32,
    steps: u32,
    stopped: u32,
    times: Vec<f64>,
}

impl Controller for Zero {
    fn configure(&mut self, _robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        self.configured += 1;
        Ok(())
    }
    fn start(&mut self, _robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        self.started += 1;
        Ok(())
    }
    fn step(&mut self, t: Time, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        self.steps += 1;
        self.times.push(t.0);
        Ok(robot.set_references(JointSelector::All, &[0.0])?)
    }
    fn stop(&mut self, _robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        self.stopped += 1;
        Ok(())
    }
}

#[test]
fn lockstep_steps_the_robot_once_per_tick_and_the_controller_sees_its_time() {
    let (mut r, mut c) = (Counter::new(), Zero::default());
    let s = run(&mut c, &mut r, Timing::Lockstep, 0.05).unwrap();
    assert_eq!(s.ticks, 50);
    assert_eq!(r.steps, vec![1; 50]);
    assert_eq!((c.configured, c.started, c.steps, c.stopped), (1, 1, 50, 1));
    assert_eq!(r.refs, 50);
    // The controller's k-th step sees the robot at k ms.
    assert!(c.times.iter().enumerate().all(|(k, t)| (t - k as f64 * 1e-3).abs() < 1e-12), "{:?}", c.times);
    assert!((s.robot_time - 0.05).abs() < 1e-12 && s.deadline_misses == 0);
}

#[test]
fn lockstep_every_n_ticks_holds_the_references_and_a_delay_runs_first_on_the_old_ones() {
    let (mut r, mut c) = (Counter::new(), Zero::default());
    let s = run(&mut c, &mut r, Timing::LockstepEvery { ticks: 10, delay: 3 }, 0.1).unwrap();
    assert_eq!(s.ticks, 10, "100 Hz over a 1 kHz robot for 0.1 s");
    // Each control tick: 3 steps on the previous references, then the new ones for 7.
    assert_eq!(r.steps, [3, 7].repeat(10));
    assert_eq!(r.ticks, 100);
    // Without a delay, one step of 10 per control tick.
    let (mut r, mut c) = (Counter::new(), Zero::default());
    run(&mut c, &mut r, Timing::LockstepEvery { ticks: 10, delay: 0 }, 0.1).unwrap();
    assert_eq!(r.steps, vec![10; 10]);
}

#[test]
fn paced_runs_at_the_robots_step_of_wall_time_and_never_ahead_of_it() {
    let (mut r, mut c) = (Counter::new(), Zero::default());
    let s = run(&mut c, &mut r, Timing::Paced { ticks: 2, spin: controllers::SPIN }, 0.06).unwrap();
    assert_eq!((s.ticks, r.ticks), (30, 60));
    // 30 ticks start at absolute deadlines 2 ms apart: they cannot take less than 29 periods.
    assert!(s.wall_time >= 0.058, "ran ahead of the wall clock: {} s", s.wall_time);
    assert!(s.deadline_stalls <= s.deadline_misses);
    assert!(s.loop_p50_us <= s.loop_p99_us && s.loop_p99_us <= s.loop_p999_us && s.loop_p999_us <= s.loop_max_us);
}

#[test]
fn a_failed_update_or_hook_ends_the_run_with_its_error_after_stopping_the_controller() {
    let (mut r, mut c) = (Counter::new(), Zero::default());
    // The configure's update is the first; the 6th update is the 5th tick's.
    r.fail_update_at = Some(6);
    let e = run(&mut c, &mut r, Timing::Lockstep, 1.0).unwrap_err();
    assert!(e.to_string().contains("the robot is gone"), "{e}");
    assert_eq!((c.steps, c.stopped), (4, 1));
    let (mut r, mut c) = (Counter::new(), Zero::default());
    let e = run_with(&mut c, &mut r, Timing::Lockstep, 1.0, |k, _, _| {
        if k == 2 {
            Err(ControlError::Computation("enough".into()))
        } else {
            Ok(())
        }
    })
    .unwrap_err();
    assert_eq!(e.to_string(), "enough");
    assert_eq!((c.steps, c.stopped), (3, 1));
}

#[test]
fn bad_timings_and_durations_are_refused_before_anything_runs() {
    for (timing, what) in [
        (Timing::LockstepEvery { ticks: 0, delay: 0 }, "ticks"),
        (Timing::LockstepEvery { ticks: 5, delay: 5 }, "delay"),
        (Timing::Paced { ticks: 0, spin: controllers::SPIN }, "paced"),
        (Timing::Realtime { period: 0.0 }, "period"),
        (Timing::Follow { period: f64::NAN }, "period"),
    ] {
        let (mut r, mut c) = (Counter::new(), Zero::default());
        let e = run(&mut c, &mut r, timing, 0.1).unwrap_err().to_string();
        assert!(e.contains(what), "{timing:?}: {e}");
        assert_eq!((c.configured, r.updates), (0, 0), "{timing:?}");
    }
    let (mut r, mut c) = (Counter::new(), Zero::default());
    assert!(run(&mut c, &mut r, Timing::Lockstep, f64::INFINITY).is_err());
}
