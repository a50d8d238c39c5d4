//! Steps per second of the closed loop in this process: the simulated iCub standing under
//! PD + gravity compensation through the Whole-Body Interface (each tick: the WBI's update,
//! the controller's step, the commit and one simulator step, as `wbc sim` runs it), against
//! the plain rapier step of the same world in the same run. `sim-device`'s `device_step` is
//! the device alone, with no controller. A plain harness (not criterion): a step is ~0.2 ms
//! and the interesting figure is the sustained rate over seconds.
//!
//! `cargo bench -p wbc --bench closed_loop_step` (add `-- --json` for one JSON line).

use controllers::gravity_comp::{GravityCompConfig, GravityCompensation};
use controllers::Controller;
use devices::whole_body::WholeBody;
use sim_device::whole_body::{sim_of, whole_body};
use sim_device::{SimConfig, SimRobot};
use test_support::rates::{calls_per_second, print_rates, RateRow};
use wbi::WholeBodyRobot;

/// The WBI over the simulator, held by gravity compensation (configured and started).
fn standing(config: SimConfig) -> (WholeBody, GravityCompensation) {
    let robot = SimRobot::new(config).expect("the iCub model (pip install icub-models)");
    let mut wb = whole_body(robot).unwrap();
    let mut c = GravityCompensation::new(GravityCompConfig::default());
    WholeBodyRobot::update(&mut wb).unwrap();
    c.configure(&mut wb).unwrap();
    c.start(&mut wb).unwrap();
    (wb, c)
}

/// One tick: read, control, send, step.
fn tick(wb: &mut WholeBody, c: &mut GravityCompensation) {
    let t = WholeBodyRobot::update(wb).unwrap().unwrap_or_default();
    c.step(t, wb).unwrap();
    wb.commit_and_step(1).unwrap();
}

fn main() {
    let json = std::env::args().any(|a| a == "--json");
    if wbi::icub::find_model(None, "iCubGazeboV2_5").map(|p| !p.is_file()).unwrap_or(true) {
        eprintln!("SKIP: iCub model not found (pip install icub-models)");
        return;
    }
    // Rounds of a few thousand steps, the median kept (test_support::rates).
    let (rounds, steps) = (7, 1500);
    let mut rows = Vec::new();
    for (name, mesh) in [("floor contacts of the soles only", false), ("sole boxes + link hulls (default)", true)] {
        let (mut wb, mut c) = standing(SimConfig { mesh_collisions: mesh, ..Default::default() });
        let z0 = sim_of(&mut wb).unwrap().state().base.pos.z;
        for _ in 0..500 {
            tick(&mut wb, &mut c);
        }
        let rate = calls_per_second(rounds, steps, || tick(&mut wb, &mut c));
        let robot = sim_of(&mut wb).unwrap();
        let z = robot.state().base.pos.z;
        // Standing moves the base by a fraction of a millimetre; a fall, by tens of centimetres.
        assert!((z - z0).abs() < 0.02, "the robot did not stand through the bench: base from {z0:.3} to {z:.3} m");
        // The same world stepped by rapier alone (torques left as they were), after the
        // closed-loop rounds so that they measure the standing robot.
        let baseline = calls_per_second(rounds, steps / 5, || robot.world_mut().step());
        rows.push(RateRow { case: name.into(), rate, baseline });
    }
    print_rates("closed loop", "plain rapier step", "closed_loop", &rows, json);
}
