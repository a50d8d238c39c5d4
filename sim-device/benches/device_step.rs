//! Steps per second of the simulated iCub standing, the device alone: firmware, physics, F/T
//! sensors, torque estimation and IMU every step, against the plain rapier step of the same
//! world in the same run. No controller runs: the firmware holds the posture by itself, in
//! its joint-impedance mode (position-direct references at the initial posture, compliant
//! interaction, and as the torque offset the static gravity torques `g_j − J_jᵀ f` of that
//! posture from `wbi`), so every
//! step runs the torque loop on the F/T-estimated torques as under a torque controller. The
//! same robot under a controller through the WBI is `wbc`'s `closed_loop_step` bench.
//! A plain harness (not criterion): a step is ~0.2 ms and the interesting figure is the
//! sustained rate over seconds.
//!
//! `cargo bench -p sim-device --bench device_step` (add `-- --json` for one JSON line).

use devices::interfaces::{
    ControlModes, Encoders, Impedance, ImpedanceParams, InteractionMode, InteractionModes, PositionDirect, Simulation,
};
use devices::ControlMode;
use nalgebra::DMatrix;
use sim_device::{SimConfig, SimRobot};
use test_support::rates::{calls_per_second, print_rates, RateRow};

/// The joints' impedance stiffness (N m/rad; the damping is a 40th of it, in s). The
/// offset is constant, so the stiffness alone must hold the robot up against the gravity
/// torque a tilt adds (about m g h ≈ 160 N m/rad at the ankles): 300 on legs and torso,
/// where gravity compensation, whose gravity term follows the posture, needs 60; 10 on the
/// arms, as there.
fn stiffness(joint: &str) -> f64 {
    if ["shoulder", "elbow", "wrist"].iter().any(|p| joint.contains(p)) {
        10.0
    } else {
        300.0
    }
}

/// The robot holding its initial posture through its firmware's joint impedance.
fn standing(config: SimConfig) -> SimRobot {
    let mut robot = SimRobot::new(config).expect("the iCub model (pip install icub-models)");
    let model = robot.model().clone();
    let n = model.n_joints();
    let feet: Vec<usize> = ["l_sole", "r_sole"].iter().map(|f| model.frame(f).expect("a sole frame")).collect();
    let mut data = wbi::Data::new(&model);
    let mut jc = DMatrix::zeros(6 * feet.len(), model.nv());
    let mut tau = vec![0.0; n];
    let mut st = robot.state().clone();
    st.nu.fill(0.0);
    wbi::dynamics::contact_gravity_torques(&model, &mut data, &st, &feet, &mut jc, &mut tau).unwrap();
    let mut q0 = vec![0.0; n];
    Encoders::encoders(&robot, &mut q0).unwrap();
    // The neck and wrists, where simulated, stay as their firmware starts them: holding their
    // position, stiffly (they are position-only joints).
    let torque_controlled = |name: &str| !wbi::icub::NECK_AND_WRISTS.contains(&name);
    for (k, joint) in model.joints.iter().enumerate().filter(|(_, j)| torque_controlled(&j.name)) {
        let k_p = stiffness(&joint.name);
        let z = ImpedanceParams { stiffness: k_p, damping: k_p / 40.0, offset: tau[k] };
        Impedance::set_impedance(&mut robot, k, z).unwrap();
        robot.set_interaction_mode(k, InteractionMode::Compliant).unwrap();
        robot.set_control_mode(k, ControlMode::PositionDirect).unwrap();
        robot.set_position(k, q0[k]).unwrap();
    }
    robot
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
    let all: Vec<String> =
        wbi::icub::THESIS_JOINTS.iter().chain(wbi::icub::NECK_AND_WRISTS.iter()).map(|s| s.to_string()).collect();
    let cases = [
        ("floor contacts of the soles only", false, None),
        ("sole boxes + link hulls (default)", true, None),
        ("the same with the neck and wrists (32 joints)", true, Some(all)),
    ];
    for (name, mesh, joints) in cases {
        let mut config = SimConfig { mesh_collisions: mesh, ..Default::default() };
        if let Some(j) = joints {
            config.joints = j;
        }
        let mut robot = standing(config);
        let z0 = robot.state().base.pos.z;
        for _ in 0..500 {
            Simulation::step(&mut robot).unwrap();
        }
        let rate = calls_per_second(rounds, steps, || Simulation::step(&mut robot).unwrap());
        let z = robot.state().base.pos.z;
        // Standing moves the base by a fraction of a millimetre; a fall, by tens of centimetres.
        assert!((z - z0).abs() < 0.02, "the robot did not stand through the bench: base from {z0:.3} to {z:.3} m");
        // The same world stepped by rapier alone (torques left as they were), after the
        // device rounds so that they measure the standing robot.
        let baseline = calls_per_second(rounds, steps / 5, || robot.world_mut().step());
        rows.push(RateRow { case: name.into(), rate, baseline });
    }
    print_rates("the device alone", "plain rapier step", "device", &rows, json);
    // What the neck and wrists cost, against the default in the same run.
    let cost = 1.0 - rows[2].rate / rows[1].rate;
    println!("the neck and wrists cost {:.1} % of the device's steps per second", 100.0 * cost);
}
