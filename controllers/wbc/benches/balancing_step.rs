//! One step of momentum-based balancing on the 23-DoF iCub: the model update, the wrench QP,
//! the torques of (6.17) and the references sent, with the state read through the WBI timed
//! apart. It runs on the simulator in-process in lockstep, on the two-feet CoM sinusoid at
//! 100 Hz (the demo's run; `--min-torque`: the least torque norm); neither the robot's own
//! steps nor the commit are timed. A plain harness: 9 rounds of 500
//! ticks after one of warm-up, the median of the rounds' means, with the allocations per step
//! counted. The target is a median of at most 100 µs with no allocation.
//!
//! `cargo bench -p wbc --bench balancing_step`

use std::time::Instant;

use controllers::balancing::{BalancingConfig, MomentumBalancing};
use controllers::Controller;
use sim_device::whole_body::{sim_of, whole_body};
use sim_device::{SimConfig, SimRobot};
use test_support::rates::median;
use wbi::WholeBodyRobot;

#[global_allocator]
static ALLOC: test_support::alloc::Counting = test_support::alloc::Counting;

fn main() {
    if wbi::icub::find_model(None, "iCubGazeboV2_5").map(|p| !p.is_file()).unwrap_or(true) {
        eprintln!("SKIP: iCub model not found (pip install icub-models)");
        return;
    }
    let mut wb = whole_body(SimRobot::new(SimConfig::default()).unwrap()).unwrap();
    let mut cfg = BalancingConfig { com_amplitude: [0.0, 0.05, 0.0], com_frequency: 0.3, ..Default::default() };
    if std::env::args().any(|a| a == "--min-torque") {
        cfg.force_choice = controllers::balancing::ForceChoice::MinTorqueNorm;
    }
    let mut ctl = MomentumBalancing::new(cfg);
    WholeBodyRobot::update(&mut wb).unwrap();
    ctl.configure(&mut wb).unwrap();
    ctl.start(&mut wb).unwrap();
    // Stepped in lockstep; only the controller's step (and the WBI's read before it, second
    // figure) is timed, call by call.
    let (mut step_us, mut read_us, mut allocs) = (Vec::new(), Vec::new(), Vec::new());
    for round in 0..10 {
        let (mut s_sum, mut r_sum, mut a_sum) = (0.0, 0.0, 0u64);
        for _ in 0..500 {
            let t0 = Instant::now();
            let t = WholeBodyRobot::update(&mut wb).unwrap().unwrap_or_default();
            let t1 = Instant::now();
            let ((), allocations) = test_support::alloc::count(|| ctl.step(t, &mut wb).unwrap());
            a_sum += allocations;
            let t2 = Instant::now();
            wb.commit_and_step(10).unwrap();
            r_sum += (t1 - t0).as_secs_f64() * 1e6;
            s_sum += (t2 - t1).as_secs_f64() * 1e6;
        }
        // The first round warms up.
        if round > 0 {
            step_us.push(s_sum / 500.0);
            read_us.push(r_sum / 500.0);
            allocs.push(a_sum as f64 / 500.0);
        }
    }
    assert!(sim_of(&mut wb).unwrap().state().base.pos.z > 0.6, "the robot fell during the bench");
    println!(
        "controller step: median {:.1} µs (the WBI's read before it {:.1} µs), {:.2} allocations per step; QP relaxed: {}",
        median(step_us),
        median(read_us),
        median(allocs),
        ctl.status().relaxed.is_some()
    );
}
