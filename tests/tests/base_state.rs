//! The simulator's true floating-base state on `/icubSim/floating_base/state:o` (as
//! gazebo-yarp-plugins' `gazebo_basestate` publishes it): 18 values a tick. Dropped from half
//! a metre with its joints held, the robot falls freely: the base accelerates at g (the closed
//! form), its positions are the time integral of the velocities it publishes (rapier's
//! semi-implicit step, `p(k+1) = p(k) + dt v(k+1)`, exact without contacts) and its
//! accelerations are the velocities' differences.

use devices::nwc::RemoteBaseState;
use devices::nws::{ClockMode, Host, HostConfig, SafetyConfig, SensorServerKind, SensorServerSpec};
use sim_device::{SimConfig, SimRobot};
use yarp_lite::name::NameServer;
use yarp_lite::Network;

#[test]
#[ignore = "needs icub-models"]
fn the_published_base_state_is_consistent_with_itself_tick_by_tick() {
    test_support::refs::require_icub_model();
    let ns = yarp_lite::runtime::handle().block_on(NameServer::start("127.0.0.1:0".parse().unwrap(), None)).unwrap();
    let net = Network::with_name_server(ns.addr());
    let dropped = || SimConfig {
        start_height: 0.5,
        start_mode: sim_device::config::StartMode::Position,
        level_feet: false,
        ..Default::default()
    };
    let sim = SimRobot::new(dropped()).unwrap();
    let spec = SensorServerSpec {
        kind: SensorServerKind::BaseState,
        name: "/icubSim/floating_base/state:o".into(),
        ft: vec![],
        imu: vec![],
        base_link: Some("root_link".into()),
    };
    let cfg = HostConfig {
        realtime: devices::realtime::RealtimeOptions::none(),
        robot: "icubSim".into(),
        parts: vec![devices::nws::PartSpec { name: "torso".into(), axes: vec!["torso_pitch".into()] }],
        clock: ClockMode::Lockstep,
        clock_port: "/clock".into(),
        period: 0.001,
        republish: 0.005,
        safety: SafetyConfig::default(),
        sensors: vec![spec.clone()],
    };
    let h = Host::start(&net, Box::new(sim), cfg.clone()).unwrap();
    let base = RemoteBaseState::connect(&net, "/icubSim/floating_base/state:o", "/test/base:i").unwrap();
    let read = |after: i32| loop {
        if let Some((s, stamp, _)) = base.latest().unwrap() {
            if stamp.count >= after {
                return (s.values, stamp);
            }
        }
        std::thread::sleep(std::time::Duration::from_millis(1));
    };
    let dt = 0.001;
    h.step_and_wait(1);
    let (mut prev, s0) = read(0);
    assert!(prev[2] > 1.0 && prev[2] < 1.2, "the root link half a metre above its standing height: {}", prev[2]);
    let mut worst_p = 0.0f64;
    let mut worst_a = 0.0f64;
    let mut mean_a = [0.0f64; 3];
    let mut count = s0.count;
    let ticks = 200;
    for _ in 0..ticks {
        h.step_and_wait(1);
        let (v, s) = read(count + 1);
        count = s.count;
        for i in 0..3 {
            worst_p = worst_p.max((v[i] - prev[i] - dt * v[6 + i]).abs());
            worst_a = worst_a.max((v[12 + i] - (v[6 + i] - prev[6 + i]) / dt).abs());
            mean_a[i] += v[12 + i] / ticks as f64;
        }
        prev = v;
    }
    assert!(prev[2] > 0.55, "still in the air after {ticks} ms: {}", prev[2]);
    assert!(
        (mean_a[2] + 9.81).abs() < 0.05 && mean_a[0].abs() < 0.05 && mean_a[1].abs() < 0.05,
        "free fall: {mean_a:?}"
    );
    assert!(worst_p < 1e-9, "positions integrate the velocities: {worst_p} m");
    assert!(worst_a < 1e-6, "accelerations are the velocities' differences: {worst_a} m/s²");
    // A base link that is not the simulation's floating base is refused when the server starts.
    drop(h);
    let wrong = HostConfig { sensors: vec![SensorServerSpec { base_link: Some("l_foot".into()), ..spec }], ..cfg };
    let e = Host::start(&net, Box::new(SimRobot::new(dropped()).unwrap()), wrong).err().expect("refused");
    assert!(e.to_string().contains("root_link"), "{e}");
}
