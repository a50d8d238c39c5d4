//! Steps per second of the closed loop in this process: the simulated iCub standing under
//! PD + gravity compensation through the Whole-Body Interface (each tick: the WBI's update,
//! the controller's step, the commit and one simulator step, as `wbc sim` runs it), against
//! the plain rapier step of the same world in the same run. `sim-device`'s `device_step` is
//! the device alone, with no controller. A plain harness (not criterion): a step is ~0.2 ms
//! and the interesting figure is the sustained rate over seconds.
//!
//! `cargo bench -p wbc --bench closed_loop_step` (add `-- --json` for one JSON line).

use std::time::Instant;

use controllers::gravity_comp::{GravityCompConfig, GravityCompensation};
use controllers::Controller;
use devices::whole_body::WholeBody;
use sim_device::whole_body::{sim_of, whole_body};
use sim_device::{SimConfig, SimRobot};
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
    // Rounds of a few thousand steps, median reported: this VM's speed wanders by ±20 % over
    // seconds, and a single long run averages a slow patch into the figure.
    let (rounds, steps) = (7, 1500);
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let mut rows = Vec::new();
    for (name, mesh) in [("floor contacts of the soles only", false), ("sole boxes + link hulls (default)", true)] {
        let (mut wb, mut c) = standing(SimConfig { mesh_collisions: mesh, ..Default::default() });
        for _ in 0..500 {
            tick(&mut wb, &mut c);
        }
        let mut full = Vec::new();
        for _ in 0..rounds {
            let t = Instant::now();
            for _ in 0..steps {
                tick(&mut wb, &mut c);
            }
            full.push(steps as f64 / t.elapsed().as_secs_f64());
        }
        // The same world stepped by rapier alone (torques left as they were), after the
        // device rounds so that they measure the standing robot.
        let robot = sim_of(&mut wb).unwrap();
        let mut plain = Vec::new();
        for _ in 0..rounds {
            let t = Instant::now();
            for _ in 0..steps / 5 {
                robot.world_mut().step();
            }
            plain.push((steps / 5) as f64 / t.elapsed().as_secs_f64());
        }
        rows.push((name, median(full), median(plain)));
    }
    if json {
        let v: Vec<_> = rows
            .iter()
            .map(|(n, f, p)| serde_json::json!({"case": n, "closed_loop_steps_per_s": f, "rapier_steps_per_s": p, "closed_loop_real_time_factor": f / 1000.0}))
            .collect();
        println!("{}", serde_json::Value::Array(v));
    } else {
        println!("| case | closed loop (steps/s, RTF at 1 kHz) | plain rapier step (steps/s) | device / rapier |");
        println!("|---|---|---|---|");
        for (n, f, p) in rows {
            println!("| {n} | {f:.0} ({:.2}×) | {p:.0} | {:.2} |", f / 1000.0, f / p);
        }
    }
}
