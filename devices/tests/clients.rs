//! The clients of `devices::nwc` for what a host serves besides its boards and sensors: the
//! clock (`RemoteClock`, against the host's `ClockServer`), external wrenches
//! (`RemoteWrench`) and the safety events (`SafetyEvents`), each checked against what the
//! host then reports of itself.

use std::time::Duration;

use devices::fake::{FakeMotionControl, FakeParams};
use devices::interfaces::*;
use devices::nwc::{RemoteClock, RemoteControlBoard, RemoteParams, RemoteWrench, SafetyEvents};
use devices::nws::{ClockMode, Host, HostConfig, PartSpec, SafetyConfig};
use devices::proto::lockstep::ReplySpans;
use devices::proto::safety::SafetyEvent;
use devices::realtime::RealtimeOptions;
use devices::{ControlMode, Network};
use yarp_lite::name::NameServer;

fn name_server() -> (NameServer, Network) {
    let ns = NameServer::start_blocking("127.0.0.1:0".parse().unwrap(), None).unwrap();
    let net = Network::with_name_server(ns.addr());
    (ns, net)
}

fn host(net: &Network) -> Host {
    let axes: Vec<String> = ["a", "b"].iter().map(|s| s.to_string()).collect();
    let dev = FakeMotionControl::new(FakeParams { axes: axes.clone(), max_torque: Some(10.0), ..Default::default() })
        .unwrap();
    let cfg = HostConfig {
        robot: "robot".into(),
        parts: vec![PartSpec { name: "arm".into(), axes }],
        clock: ClockMode::Lockstep,
        clock_port: "/clock".into(),
        period: 0.001,
        republish: 0.01,
        safety: SafetyConfig { watchdog_timeout: 0.02, ..Default::default() },
        sensors: vec![],
        realtime: RealtimeOptions::none(),
    };
    Host::start(net, Box::new(dev), cfg).unwrap()
}

#[test]
fn the_clock_client_steps_pauses_resets_and_exchanges() {
    let (_ns, net) = name_server();
    let h = host(&net);
    let mut clock = RemoteClock::connect(&net, "/clock/rpc", "/test/clock").unwrap();
    assert_eq!(clock.step_size(), 0.001);
    clock.step_and_wait(7).unwrap();
    assert_eq!(h.status().ticks, 7);
    assert!((clock.time().unwrap() - 0.007).abs() < 1e-9);
    // A step without waiting happens soon after.
    clock.step(3).unwrap();
    let t0 = std::time::Instant::now();
    while h.status().ticks < 10 {
        assert!(t0.elapsed() < Duration::from_secs(5), "the steps never ran");
        std::thread::sleep(Duration::from_millis(2));
    }
    // Running freely, then paused again.
    clock.resume().unwrap();
    std::thread::sleep(Duration::from_millis(30));
    assert!(h.status().running);
    clock.pause().unwrap();
    assert!(!h.status().running);
    clock.reset_time().unwrap();
    assert!(clock.time().unwrap() < 1e-9);
    clock.reset().unwrap();
    // Our clock has the exchange: no ticks, the current state of the part's stateExt:o.
    let (mut req, mut reply, mut spans) = (Vec::new(), Vec::new(), ReplySpans::default());
    let has = clock.has_exchange(["/robot/arm/stateExt:o"].into_iter(), &mut req, &mut reply, &mut spans).unwrap();
    assert!(has && spans.states.len() == 1 && !spans.states[0].is_empty());
    // An unknown port is refused with its name.
    devices::proto::lockstep::encode_request(&mut req, 1, std::iter::empty(), ["/robot/nope:o"].into_iter());
    let e = clock.exchange(&req, &mut reply, &mut spans).unwrap_err().to_string();
    assert!(e.contains("/robot/nope:o"), "{e}");
    // No server there: a clear error.
    assert!(RemoteClock::connect(&net, "/nowhere/rpc", "/test/clock2").is_err());
}

#[test]
fn external_wrenches_reach_the_device_and_bad_ones_are_refused_here() {
    let (_ns, net) = name_server();
    let _h = host(&net);
    let mut w = RemoteWrench::connect(&net, "/robot", "/test/push").unwrap();
    // The fake device has no links: its refusal comes back with the reason.
    let e = w.apply("chest", [1.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0.1).unwrap_err().to_string();
    assert!(e.contains("no links"), "{e}");
    // Non-finite or timeless wrenches never leave the client.
    let e = w.apply("chest", [f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0], 0.1).unwrap_err().to_string();
    assert!(e.contains("finite"), "{e}");
    assert!(w.apply("chest", [1.0; 6], 0.0).is_err());
}

#[test]
fn a_client_that_stops_streaming_trips_the_watchdog_and_the_event_says_so() {
    let (_ns, net) = name_server();
    let h = host(&net);
    let events = SafetyEvents::connect(&net, "/robot", "/observer/safety:i").unwrap();
    let mut arm = RemoteControlBoard::connect(&net, RemoteParams::new("/robot/arm", "/ctrl/arm")).unwrap();
    arm.set_control_modes(&[ControlMode::Torque; 2]).unwrap();
    let mut clock = RemoteClock::connect(&net, "/clock/rpc", "/observer/clock").unwrap();
    // A stream: one reference a tick, for more ticks than make a client streaming (10).
    for _ in 0..12 {
        arm.set_ref_torques(&[0.5, -0.5]).unwrap();
        arm.flush(Duration::from_secs(2)).unwrap();
        clock.step_and_wait(1).unwrap();
    }
    // 20 ms of robot time without a reference, then a few ticks more.
    clock.step_and_wait(25).unwrap();
    let want = |e: &SafetyEvent| matches!(e, SafetyEvent::Watchdog { .. });
    let ev = events.wait_for(Duration::from_secs(5), want).unwrap().expect("a watchdog event");
    let SafetyEvent::Watchdog { part, client, time, axes, last } = ev else { unreachable!() };
    assert_eq!((part.as_str(), client.as_str(), axes), ("arm", "/ctrl/arm", vec![0, 1]));
    assert!(time - last > 0.02 && time - last < 0.0215, "{time} {last}");
    assert!((last - 0.011).abs() < 1e-9, "the last reference was applied at the 12th tick: {last}");
    assert_eq!(h.status().parts[0].1.trips, 1);
    // Nothing more to say.
    assert!(events.next(Duration::from_millis(50)).unwrap().is_none());
}
