//! The safety layer as iCub's firmware behaves towards one-off commands, in lockstep on the
//! fake device: a torque or position-direct reference sent once stays; a velocity sent once
//! stops the joint after the velocity timeout and keeps the mode; the watchdog arms only for a
//! client that streams (by rate, by the exchange, or on request); references outside the
//! limits saturate on every path, counted and reported; bare words are vocabs.

use std::time::Duration;

use devices::fake::{FakeMotionControl, FakeParams};
use devices::interfaces::*;
use devices::nwc::{RemoteControlBoard, RemoteParams, SafetyEvents};
use devices::nws::{ClockMode, Host, HostConfig, PartSpec, SafetyConfig};
use devices::proto::safety::SafetyEvent;
use yarp_lite::name::NameServer;
use yarp_lite::{Bottle, Network, RpcClient, Value, Vocab};

fn name_server() -> (NameServer, Network) {
    let ns = yarp_lite::runtime::handle().block_on(NameServer::start("127.0.0.1:0".parse().unwrap(), None)).unwrap();
    let net = Network::with_name_server(ns.addr());
    (ns, net)
}

/// Axes a, b, c (limits ±1 rad, torques ±10 N m) as the part `arm`, in lockstep at 1 ms.
fn host(net: &Network, safety: SafetyConfig) -> Host {
    let dev = FakeMotionControl::new(FakeParams {
        axes: ["a", "b", "c"].iter().map(|s| s.to_string()).collect(),
        limits: Some(vec![(-1.0, 1.0); 3]),
        max_torque: Some(10.0),
        ..Default::default()
    })
    .unwrap();
    let cfg = HostConfig {
        realtime: devices::realtime::RealtimeOptions::none(),
        robot: "robot".into(),
        parts: vec![PartSpec { name: "arm".into(), axes: vec!["a".into(), "b".into(), "c".into()] }],
        clock: ClockMode::Lockstep,
        clock_port: "/clock".into(),
        period: 0.001,
        republish: 0.01,
        safety,
        sensors: vec![],
    };
    Host::start(net, Box::new(dev), cfg).unwrap()
}

/// The board's modes as of the host's last tick.
fn modes_now(arm: &RemoteControlBoard, h: &Host) -> [ControlMode; 3] {
    arm.wait_for_stamp(h.status().ticks as i32, Duration::from_secs(2)).unwrap();
    let mut modes = [ControlMode::Idle; 3];
    arm.control_modes(&mut modes).unwrap();
    modes
}

fn rpc(c: &mut RpcClient, text: &str) -> String {
    c.call(&Bottle::from_text(text).unwrap()).unwrap().to_text()
}

/// A getter's single value.
fn value(c: &mut RpcClient, text: &str) -> f64 {
    let b = c.call(&Bottle::from_text(text).unwrap()).unwrap();
    b.get(2).and_then(Value::as_f64).unwrap_or_else(|| panic!("{text}: {b}"))
}

fn mode(c: &mut RpcClient, j: usize) -> Vocab {
    let b = c.call(&Bottle::from_text(&format!("get icmd cmod {j}")).unwrap()).unwrap();
    b.get(2).and_then(Value::as_vocab).unwrap_or_else(|| panic!("{b}"))
}

#[test]
fn a_torque_set_once_by_rpc_or_by_one_command_stays_set() {
    let (_ns, net) = name_server();
    let h = host(&net, SafetyConfig::default());
    let mut c = RpcClient::connect(&net, "/robot/arm/rpc:i").unwrap();
    // As typed at `yarp rpc`, bare words and brackets alike.
    assert_eq!(rpc(&mut c, "set icmd cmod 0 torq"), "[ok]");
    assert_eq!(rpc(&mut c, "[set] [torq] [ref] 0 2.5"), "[ok]");
    // One command:i message, as YARP 3.5's remote_controlboard sends a GUI's single torque.
    let mut arm = RemoteControlBoard::connect(&net, RemoteParams::new("/robot/arm", "/gui/arm")).unwrap();
    arm.set_control_mode(1, ControlMode::Torque).unwrap();
    arm.set_ref_torque(1, -1.5).unwrap();
    arm.flush(Duration::from_secs(1)).unwrap();
    // Half a second, ten times the watchdog's timeout.
    h.step_and_wait(500);
    assert_eq!((mode(&mut c, 0), mode(&mut c, 1)), (Vocab::new("torq"), Vocab::new("torq")));
    assert_eq!(value(&mut c, "get torq ref 0"), 2.5);
    assert_eq!(value(&mut c, "get torq ref 1"), -1.5);
    assert_eq!(h.status().parts[0].1.trips, 0);
    // Neither client streams.
    assert!(!arm.watched_as_streaming().unwrap());
}

#[test]
fn a_velocity_sent_once_stops_the_joint_after_the_timeout_and_keeps_the_mode() {
    let (_ns, net) = name_server();
    let h = host(&net, SafetyConfig::default());
    let mut c = RpcClient::connect(&net, "/robot/arm/rpc:i").unwrap();
    assert_eq!(rpc(&mut c, "set icmd cmod 2 vel"), "[ok]");
    assert_eq!(rpc(&mut c, "set vmo 2 5.0"), "[ok]");
    // The fake device applies a velocity reference as it is: still 5 deg/s at 100 ms...
    h.step_and_wait(100);
    assert!((value(&mut c, "get vmo 2") - 5.0).abs() < 1e-9);
    // ...zero one tick past the timeout, in velocity mode still.
    h.step_and_wait(2);
    assert_eq!(value(&mut c, "get vmo 2"), 0.0);
    assert_eq!(mode(&mut c, 2), Vocab::new("vel"));
    assert_eq!(h.status().parts[0].1.trips, 0);
    // A velocity renewed within the timeout is kept.
    for _ in 0..5 {
        assert_eq!(rpc(&mut c, "set vmo 2 3.0"), "[ok]");
        h.step_and_wait(80);
    }
    assert!((value(&mut c, "get vmo 2") - 3.0).abs() < 1e-9);
}

#[test]
fn only_a_streaming_client_trips_the_watchdog() {
    let (_ns, net) = name_server();
    let h = host(&net, SafetyConfig::default());
    let mut arm = RemoteControlBoard::connect(&net, RemoteParams::new("/robot/arm", "/ctrl/arm")).unwrap();
    arm.set_control_modes(&[ControlMode::Torque; 3]).unwrap();
    let stream = |arm: &mut RemoteControlBoard, n: usize, every: u64| {
        for _ in 0..n {
            arm.set_ref_torques(&[1.0, 1.0, 1.0]).unwrap();
            arm.flush(Duration::from_secs(1)).unwrap();
            h.step_and_wait(every);
        }
    };
    // Nine references a tick apart are one short of a stream (count 10): no trip.
    stream(&mut arm, 9, 1);
    assert!(!arm.watched_as_streaming().unwrap());
    h.step_and_wait(100);
    assert_eq!(modes_now(&arm, &h), [ControlMode::Torque; 3]);
    // Fifteen at 10 Hz are slower than a stream (20 Hz): no trip either.
    stream(&mut arm, 15, 100);
    assert!(!arm.watched_as_streaming().unwrap());
    assert_eq!(modes_now(&arm, &h), [ControlMode::Torque; 3]);
    // Ten a tick apart stream. The last was applied at the tick that began at T (the stream
    // then stepped once); the ticks that begin at T + 1..=50 ms find it silent for the
    // timeout (50 ms) at most...
    stream(&mut arm, 10, 1);
    assert!(arm.watched_as_streaming().unwrap());
    h.step_and_wait(50);
    assert_eq!(modes_now(&arm, &h), [ControlMode::Torque; 3]);
    // ...and the one at T + 51 ms puts the axes in position hold.
    h.step_and_wait(1);
    assert_eq!(modes_now(&arm, &h), [ControlMode::Position; 3]);
    assert_eq!(h.status().parts[0].1.trips, 1);
}

#[test]
fn a_part_s_watchdog_can_be_turned_off() {
    let (_ns, net) = name_server();
    let mut safety = SafetyConfig::default();
    safety.part_watchdog_timeouts.insert("arm".into(), f64::INFINITY);
    let h = host(&net, safety);
    let mut arm = RemoteControlBoard::connect(&net, RemoteParams::new("/robot/arm", "/ctrl/arm")).unwrap();
    arm.request_watchdog(true).unwrap();
    arm.set_control_modes(&[ControlMode::Torque; 3]).unwrap();
    arm.set_ref_torques(&[1.0, 1.0, 1.0]).unwrap();
    arm.flush(Duration::from_secs(1)).unwrap();
    h.step_and_wait(1000);
    let mut modes = [ControlMode::Idle; 3];
    arm.control_modes(&mut modes).unwrap();
    assert_eq!(modes, [ControlMode::Torque; 3]);
    // A part the host does not serve is a configuration error.
    let (_ns2, net2) = name_server();
    let mut bad = SafetyConfig::default();
    bad.part_watchdog_timeouts.insert("leg".into(), 0.1);
    let dev = FakeMotionControl::new(FakeParams { axes: vec!["a".into()], ..Default::default() }).unwrap();
    let cfg = HostConfig {
        realtime: devices::realtime::RealtimeOptions::none(),
        robot: "robot".into(),
        parts: vec![PartSpec { name: "arm".into(), axes: vec!["a".into()] }],
        clock: ClockMode::Lockstep,
        clock_port: "/clock".into(),
        period: 0.001,
        republish: 0.01,
        safety: bad,
        sensors: vec![],
    };
    let e = Host::start(&net2, Box::new(dev), cfg).err().expect("refused").to_string();
    assert!(e.contains("\"leg\""), "{e}");
}

#[test]
fn references_outside_the_limits_saturate_on_every_path_and_are_reported() {
    let (_ns, net) = name_server();
    let h = host(&net, SafetyConfig::default());
    let events = SafetyEvents::connect(&net, "/robot", "/observer/safety:i").unwrap();
    let mut c = RpcClient::connect_as(&net, "/robot/arm/rpc:i", "/gui/rpc:o").unwrap();
    let deg = 180.0 / std::f64::consts::PI;
    // RPC: a position target past the limit (1 rad) goes to the limit, not refused.
    assert_eq!(rpc(&mut c, "set pos 0 170.0"), "[ok]");
    assert!((value(&mut c, "get pos 0") - deg).abs() < 1e-9);
    // RPC torques past ±10 N m: single and all-joint forms.
    assert_eq!(rpc(&mut c, "set icmd cmds (torq torq torq)"), "[ok]");
    assert_eq!(rpc(&mut c, "set torq ref 1 -50.0"), "[ok]");
    assert_eq!(value(&mut c, "get torq ref 1"), -10.0);
    assert_eq!(rpc(&mut c, "set torq refs (20.0 1.0 -3.0)"), "[ok]");
    assert_eq!(value(&mut c, "get torq ref 0"), 10.0);
    assert_eq!(value(&mut c, "get torq ref 2"), -3.0);
    // NaN stays refused.
    let f = rpc(&mut c, "set torq ref 1 nan");
    assert!(f.starts_with("[fail]") && f.contains("finite"), "{f}");
    // Streamed: saturated too.
    let mut arm = RemoteControlBoard::connect(&net, RemoteParams::new("/robot/arm", "/ctrl/arm")).unwrap();
    arm.set_ref_torques(&[0.0, 11.0, 0.0]).unwrap();
    arm.flush(Duration::from_secs(1)).unwrap();
    h.step_and_wait(1);
    assert_eq!(value(&mut c, "get torq ref 1"), 10.0);
    // 1 position + 1 + 1 torques by RPC, 1 streamed; each RPC reports its own, the stream
    // its running count.
    assert_eq!(h.status().parts[0].1.clamped, 4);
    let mut seen = Vec::new();
    while let Some(e) = events.next(Duration::from_millis(500)).unwrap() {
        if let SafetyEvent::Saturated { client, count, .. } = e {
            seen.push((client, count));
        }
    }
    assert_eq!(
        seen,
        [("/gui".to_string(), 1), ("/gui".to_string(), 1), ("/gui".to_string(), 1), ("/ctrl/arm".to_string(), 1)]
    );
}

/// The fake device without its simulation: a hardware device, as a real robot's board.
struct Hardware(FakeMotionControl);

impl devices::Device for Hardware {
    fn driver(&self) -> &str {
        "hardware"
    }
    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
    fn as_any_mut(&mut self) -> &mut dyn std::any::Any {
        self
    }
    fn axis_info(&self) -> Option<&dyn AxisInfo> {
        Some(&self.0)
    }
    fn encoders(&self) -> Option<&dyn Encoders> {
        Some(&self.0)
    }
    fn control_modes(&mut self) -> Option<&mut dyn ControlModes> {
        Some(&mut self.0)
    }
}

fn epoch() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_secs_f64()
}

/// The time of a getter's reply stamp (`[is] x v [tsta] count time [ok]`).
fn reply_time(c: &mut RpcClient, text: &str) -> f64 {
    let b = c.call(&Bottle::from_text(text).unwrap()).unwrap();
    b.get(5).and_then(Value::as_f64).unwrap_or_else(|| panic!("{b}"))
}

#[test]
fn stamps_carry_the_epoch_on_hardware_and_simulated_time_in_a_simulation() {
    let (_ns, net) = name_server();
    // A simulation: stream and RPC stamps carry its time (as gazebo's do).
    let h = host(&net, SafetyConfig::default());
    h.step_and_wait(250);
    let arm = RemoteControlBoard::connect(&net, RemoteParams::new("/robot/arm", "/obs/arm")).unwrap();
    let s = arm.wait_for_stamp(250, Duration::from_secs(2)).unwrap();
    assert!((s.time - 0.25).abs() < 1e-9, "{s:?}");
    let mut c = RpcClient::connect(&net, "/robot/arm/rpc:i").unwrap();
    assert!((reply_time(&mut c, "get encs") - 0.25).abs() < 1e-9);
    drop((arm, c, h));
    // Hardware: both carry the epoch (as YARP's do on a real robot's clock).
    let (_ns2, net2) = name_server();
    let dev = FakeMotionControl::new(FakeParams { axes: vec!["a".into()], ..Default::default() }).unwrap();
    let cfg = HostConfig {
        realtime: devices::realtime::RealtimeOptions::none(),
        robot: "hw".into(),
        parts: vec![PartSpec { name: "arm".into(), axes: vec!["a".into()] }],
        clock: ClockMode::Realtime,
        clock_port: "/clock".into(),
        period: 0.01,
        republish: 0.01,
        safety: SafetyConfig::default(),
        sensors: vec![],
    };
    let _h = Host::start(&net2, Box::new(Hardware(dev)), cfg).unwrap();
    let arm = RemoteControlBoard::connect(&net2, RemoteParams::new("/hw/arm", "/obs/arm")).unwrap();
    let s = arm.wait_for_stamp(3, Duration::from_secs(5)).unwrap();
    assert!((s.time - epoch()).abs() < 5.0, "{s:?} against {}", epoch());
    let mut c = RpcClient::connect(&net2, "/hw/arm/rpc:i").unwrap();
    assert!((reply_time(&mut c, "get encs") - epoch()).abs() < 5.0);
}

#[test]
fn streamed_current_and_pwm_commands_are_refused_with_the_reason() {
    // As YARP 3.5's remote_controlboard streams them: `([icur] [ref] j) (value)` and
    // `([ipwm] [ref] j) (value)`. A part reports its first refusal (then every 1000th), so
    // each runs on a host of its own.
    for (command, head, why) in
        [("([icur] [ref] 0) (0.5)", "[icur]", "no current loop"), ("([ipwm] [ref] 0) (10.0)", "[ipwm]", "no PWM stage")]
    {
        let (_ns, net) = name_server();
        let h = host(&net, SafetyConfig::default());
        let events = SafetyEvents::connect(&net, "/robot", "/observer/safety:i").unwrap();
        let raw = yarp_lite::Port::builder("/gui/command:o").network(&net).open_blocking().unwrap();
        raw.connect_to_blocking("/robot/arm/command:i", yarp_lite::Carrier::Tcp).unwrap();
        raw.write(&Bottle::from_text(command).unwrap()).unwrap();
        raw.flush_blocking(Duration::from_secs(1)).unwrap();
        h.step_and_wait(1);
        let e = events.wait_for(Duration::from_secs(5), |e| matches!(e, SafetyEvent::Refused { .. })).unwrap();
        let Some(SafetyEvent::Refused { reason, .. }) = e else { panic!("no refusal reported for {command}") };
        assert!(reason.contains(head) && reason.contains(why), "{reason}");
        assert_eq!(h.status().parts[0].1.refused, 1);
    }
}
