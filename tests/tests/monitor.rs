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

/// A private name server and the simulated iCub's torso pitch served in lockstep as
/// `/icubSim/torso`.
fn torso_host() -> (NameServer, Network, Host) {
    let ns = yarp_lite::runtime::handle().block_on(NameServer::start("127.0.0.1:0".parse().unwrap(), None)).unwrap();
    let net = Network::with_name_server(ns.addr());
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
    let h = Host::start(&net, Box::new(SimRobot::new(SimConfig::default()).unwrap()), cfg).unwrap();
    (ns, net, h)
}

#[test]
#[ignore = "needs icub-models"]
fn status_applied_wrenches_and_safety_events_reach_a_monitor() {
    test_support::refs::require_icub_model();
    let (_ns, net, h) = torso_host();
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

#[test]
#[ignore = "needs icub-models"]
fn a_stream_s_monitor_twin_carries_its_messages_at_most_every_10_ms() {
    test_support::refs::require_icub_model();
    let (_ns, net, h) = torso_host();
    let twin = devices::proto::status::monitor_port("/icubSim", "/icubSim/torso/stateExt:o");
    assert_eq!(twin, "/icubSim/monitor/torso/stateExt:o");
    assert!(h.port_names().contains(&twin));
    let open = |name: &str, from: &str| {
        let p = yarp_lite::Port::builder(name)
            .network(&net)
            .input(yarp_lite::InputPolicy::Fifo(100_000))
            .open_blocking()
            .unwrap();
        yarp_lite::runtime::block_on(yarp_lite::port::connect(&net, from, name, Some(yarp_lite::Carrier::FastTcp)))
            .unwrap()
            .unwrap();
        p
    };
    let every = open("/test/every:i", "/icubSim/torso/stateExt:o");
    let few = open("/test/few:i", &twin);
    std::thread::sleep(Duration::from_millis(100));
    let drain = |p: &yarp_lite::Port| {
        let mut last = None;
        let mut n = 0;
        while let Some(m) = p.try_read() {
            n += 1;
            last = Some(m);
        }
        (n, last)
    };
    drain(&every);
    drain(&few);
    // 2000 ticks as fast as the host steps them, then the paused republications settle.
    let t0 = Instant::now();
    h.step_and_wait(2000);
    let wall = t0.elapsed();
    std::thread::sleep(Duration::from_millis(50));
    let (n_every, last_every) = drain(&every);
    let (n_few, last_few) = drain(&few);
    let bound = (wall + Duration::from_millis(50)).as_secs_f64() / 0.010 + 2.0;
    eprintln!("2000 ticks in {wall:?}: the stream carried {n_every} messages, its twin {n_few} (bound {bound:.0})");
    assert!(n_every >= 2000, "every tick on the stream: {n_every}");
    assert!(n_few >= 1 && (n_few as f64) <= bound, "the twin at most every 10 ms: {n_few}");
    // The newest message is the same on both: the paused state, tick 2000.
    let (a, b) = (last_every.unwrap(), last_few.unwrap());
    assert_eq!((a.stamp().count, a.data()), (b.stamp().count, b.data()));
    assert_eq!(a.stamp().count, 2000);
}
