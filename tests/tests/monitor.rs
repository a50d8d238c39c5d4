//! The host's own streams for viewers, read back through [`RobotMonitor`]: the status
//! (`/icubSim/status:o`) follows the ticks stepped and lists the clients connected to the
//! control ports, the wrench server publishes what it applies (and nothing for a request it
//! refuses), and a watchdog trip arrives as a safety event.

use std::time::{Duration, Instant};

use devices::interfaces::ControlMode;
use devices::nwc::{RemoteControlBoard, RemoteParams, RemoteWrench, RobotMonitor};
use devices::nws::{ClockMode, Host, HostConfig, SafetyConfig};
use devices::Device;
use sim_device::{SimConfig, SimRobot};
use yarp_lite::name::NameServer;
use yarp_lite::Network;

/// Polls until `done` holds of what has arrived, or fails after 5 s saying `what`.
fn wait_for(m: &mut RobotMonitor, what: &str, mut done: impl FnMut(&devices::nwc::Monitored) -> bool) {
    let t0 = Instant::now();
    loop {
        if done(m.poll()) {
            return;
        }
        assert!(t0.elapsed() < Duration::from_secs(5), "{what}: {:?}", m.poll());
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
#[ignore = "needs icub-models"]
fn status_applied_wrenches_and_safety_events_reach_a_monitor() {
    test_support::refs::require_icub_model();
    let ns = yarp_lite::runtime::handle().block_on(NameServer::start("127.0.0.1:0".parse().unwrap(), None)).unwrap();
    let net = Network::with_name_server(ns.addr());
    let sim = SimRobot::new(SimConfig::default()).unwrap();
    let cfg = HostConfig {
        realtime: devices::realtime::RealtimeOptions::none(),
        robot: "icubSim".into(),
        parts: vec![devices::nws::PartSpec { name: "torso".into(), axes: vec!["torso_pitch".into()] }],
        clock: ClockMode::Lockstep,
        clock_port: "/clock".into(),
        period: 0.001,
        republish: 0.005,
        safety: SafetyConfig::default(),
        sensors: vec![],
    };
    let h = Host::start(&net, Box::new(sim), cfg).unwrap();
    let mut m = RobotMonitor::connect(&net, "/icubSim", "/mon").unwrap();
    assert!(m.missing().is_empty(), "{:?}", m.missing());
    h.step_and_wait(250);
    wait_for(&mut m, "the status after 250 ticks", |s| {
        s.status.as_ref().is_some_and(|(s, _)| s.ticks == 250 && (s.time - 0.25).abs() < 1e-9 && !s.running)
    });
    assert!(m.poll().status.as_ref().unwrap().0.clients.is_empty(), "no client yet (a monitor reads outputs only)");
    // A controller's ports, one per part, are one client.
    let mut board =
        RemoteControlBoard::connect(&net, RemoteParams::new("/icubSim/torso", "/probe/torso")).expect("the torso");
    wait_for(&mut m, "the client listed", |s| s.status.as_ref().is_some_and(|(s, _)| s.clients == ["/probe"]));

    // A push: published with the time it starts at; a refused one is not.
    let mut w = RemoteWrench::connect(&net, "/icubSim", "/pusher/rpc").unwrap();
    w.apply("chest", [20.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0.1).unwrap();
    wait_for(&mut m, "the applied wrench", |s| s.push.is_some());
    let p = m.poll().push.clone().unwrap();
    assert_eq!((p.link.as_str(), p.wrench[0], p.duration), ("chest", 20.0, 0.1));
    assert!((p.start - 0.25).abs() < 1e-9, "it starts at the robot's time: {}", p.start);
    assert!(p.acts_at(0.3) && !p.acts_at(0.36));
    assert!(w.apply("no_such_link", [1.0; 6], 0.1).is_err());
    std::thread::sleep(Duration::from_millis(200));
    assert_eq!(m.poll().push.as_ref().unwrap().link, "chest", "a refused push is not published");

    // A watchdog trip: one streamed torque, then silence past the timeout.
    assert_eq!(m.poll().events, 0);
    board.request_watchdog(true).unwrap();
    board.control_modes().unwrap().set_control_mode(0, ControlMode::Torque).unwrap();
    board.torque_control().unwrap().set_ref_torque(0, 0.5).unwrap();
    board.flush(Duration::from_secs(1)).unwrap();
    h.step_and_wait(200);
    wait_for(&mut m, "the watchdog's event", |s| s.events >= 1);
    let e = m.poll().last_event.clone().unwrap();
    assert!(e.contains("watchdog"), "{e}");
    assert_eq!(m.poll().bad_messages, 0);
}
