//! Fault injection on the served simulated iCub: a joint whose torque measurement stops
//! arriving is faulted by its firmware as iCub's boards do (`hwfa`, motor off), which a
//! client sees over RPC and `stateExt`, and which only idle (or force idle) clears, once the
//! measurement is back, before a mode can be set again.

use devices::nws::{ClockMode, Host, HostConfig, PartSpec, SafetyConfig};
use devices::proto::safety::SafetyEvent;
use sim_device::{FaultSpec, SimConfig, SimRobot};
use yarp_lite::name::NameServer;
use yarp_lite::{Bottle, Network, RpcClient, Value, Vocab};

fn served(cfg: SimConfig) -> (NameServer, Network, Host) {
    let ns = yarp_lite::runtime::handle().block_on(NameServer::start("127.0.0.1:0".parse().unwrap(), None)).unwrap();
    let net = Network::with_name_server(ns.addr());
    let sim = SimRobot::new(SimConfig { start_mode: sim_device::config::StartMode::Position, ..cfg }).unwrap();
    let host = HostConfig {
        realtime: devices::realtime::RealtimeOptions::none(),
        robot: "icubSim".into(),
        parts: vec![PartSpec {
            name: "left_leg".into(),
            axes: ["l_hip_pitch", "l_hip_roll", "l_hip_yaw", "l_knee", "l_ankle_pitch", "l_ankle_roll"]
                .iter()
                .map(|s| s.to_string())
                .collect(),
        }],
        clock: ClockMode::Lockstep,
        clock_port: "/clock".into(),
        period: 0.001,
        republish: 0.01,
        safety: SafetyConfig::default(),
        sensors: vec![],
    };
    let h = Host::start(&net, Box::new(sim), host).unwrap();
    (ns, net, h)
}

fn call(c: &mut RpcClient, text: &str) -> String {
    c.call(&Bottle::from_text(text).unwrap()).unwrap().to_text()
}

fn mode(c: &mut RpcClient, j: usize) -> Vocab {
    let b = c.call(&Bottle::from_text(&format!("get icmd cmod {j}")).unwrap()).unwrap();
    b.get(2).and_then(Value::as_vocab).unwrap_or_else(|| panic!("{b}"))
}

#[test]
#[ignore = "needs icub-models"]
fn a_missing_torque_measurement_faults_the_joint_until_idle_clears_it() {
    test_support::refs::require_icub_model();
    let (_ns, net, h) = served(SimConfig::default());
    let mut leg = RpcClient::connect(&net, "/icubSim/left_leg/rpc:i").unwrap();
    let mut faults = RpcClient::connect(&net, "/icubSim/faults/rpc:i").unwrap();
    let events = devices::nwc::SafetyEvents::connect(&net, "/icubSim", "/observer/safety:i").unwrap();
    assert_eq!(call(&mut leg, "set icmd cmod 3 torq"), "[ok]");
    h.step_and_wait(20);
    assert_eq!(mode(&mut leg, 3), Vocab::new("torq"));
    // The knee's torque measurement stops; within the firmware's timeout (10 ms) it holds...
    assert_eq!(call(&mut faults, "stale_torque l_knee on"), "[ok]");
    h.step_and_wait(10);
    assert_eq!(mode(&mut leg, 3), Vocab::new("torq"));
    // ...then the joint is faulted, its motor off, and the other joints go on.
    h.step_and_wait(2);
    assert_eq!(mode(&mut leg, 3), Vocab::new("hwfa"));
    assert_eq!(mode(&mut leg, 0), Vocab::new("pos"));
    // No mode but idle is taken while faulted; idle is refused while the measurement is missing.
    let r = call(&mut leg, "set icmd cmod 3 torq");
    assert!(r.starts_with("[fail]") && r.contains("hardware fault") && r.contains("[idl]"), "{r}");
    let r = call(&mut leg, "set icmd cmod 3 idl");
    assert!(r.starts_with("[fail]") && r.contains("still missing"), "{r}");
    // The measurement back, force idle clears it, and a mode can be set again.
    assert_eq!(call(&mut faults, "stale_torque l_knee off"), "[ok]");
    h.step_and_wait(5);
    assert_eq!(mode(&mut leg, 3), Vocab::new("hwfa"), "a fault stays until it is cleared");
    assert_eq!(call(&mut leg, "set icmd cmod 3 fidl"), "[ok]");
    assert_eq!(mode(&mut leg, 3), Vocab::new("idl"));
    assert_eq!(call(&mut leg, "set icmd cmod 3 pos"), "[ok]");
    h.step_and_wait(20);
    assert_eq!(mode(&mut leg, 3), Vocab::new("pos"), "no new fault with the measurement arriving");
    // The status port said when the fault started and ended.
    let mut seen = Vec::new();
    while let Some(e) = events.next(std::time::Duration::from_millis(300)).unwrap() {
        if let SafetyEvent::Fault { part, axis, on, time } = e {
            seen.push((part, axis, on, time));
        }
    }
    assert_eq!(seen.len(), 2, "{seen:?}");
    assert_eq!((seen[0].0.as_str(), seen[0].1.as_str(), seen[0].2), ("left_leg", "l_knee", true));
    assert!((seen[0].3 - 0.032).abs() < 1.5e-3, "11 ms after the measurement stopped at 0.02 s: {seen:?}");
    assert_eq!((seen[1].1.as_str(), seen[1].2), ("l_knee", false));
    // Bad requests to the fault port say what they should be.
    assert!(call(&mut faults, "stale_torque nope on").contains("no axis named"));
    assert!(call(&mut faults, "frob l_knee on").contains("stale_torque <axis name> on|off"));
}

#[test]
#[ignore = "needs icub-models"]
fn a_configured_fault_strikes_at_its_time() {
    test_support::refs::require_icub_model();
    let cfg = SimConfig {
        faults: vec![FaultSpec { joint: "l_ankle_roll".into(), stale_torque_from: 0.05, until: Some(0.08) }],
        ..SimConfig::default()
    };
    let (_ns, net, h) = served(cfg);
    let mut leg = RpcClient::connect(&net, "/icubSim/left_leg/rpc:i").unwrap();
    h.step_and_wait(55);
    assert_eq!(mode(&mut leg, 5), Vocab::new("pos"));
    h.step_and_wait(10);
    assert_eq!(mode(&mut leg, 5), Vocab::new("hwfa"), "10 ms after 0.05 s");
    h.step_and_wait(40);
    assert_eq!(mode(&mut leg, 5), Vocab::new("hwfa"), "the fault outlives its cause");
    assert_eq!(call(&mut leg, "set icmd cmod 5 idl"), "[ok]");
    // A bad fault is a configuration error.
    let bad = SimConfig {
        faults: vec![FaultSpec { joint: "nose".into(), stale_torque_from: 0.0, until: None }],
        ..SimConfig::default()
    };
    let e = SimRobot::new(bad).err().expect("refused").to_string();
    assert!(e.contains("nose"), "{e}");
}
