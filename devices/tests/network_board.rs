//! A device served on the network by [`Host`] and driven through [`RemoteControlBoard`], in
//! lockstep: the vocab RPC, streamed references, units, the stamp, the lockstep barrier,
//! the clock's RPC, and the safety layer (watchdog, lease, non-finite and malformed input).
//! Everything is deterministic: time is the fake device's, advanced only by steps.

use std::time::Duration;

use devices::fake::{FakeMotionControl, FakeParams};
use devices::interfaces::*;
use devices::nwc::{RemoteControlBoard, RemoteParams, RemoteSensorParams, RemoteSensors};
use devices::nws::{ClockMode, Host, HostConfig, PartSpec, SafeMode, SafetyConfig, SensorServerKind, SensorServerSpec};
use devices::proto::clock::ClockRequest;
use devices::proto::controlboard::{CommandKind, StreamCommand};
use devices::DeviceError;
use yarp_lite::name::NameServer;
use yarp_lite::{Bottle, Carrier, Network, Port, RpcClient, Value, Vocab};

const DEG: f64 = 180.0 / std::f64::consts::PI;

fn name_server() -> (NameServer, Network) {
    let ns = yarp_lite::runtime::handle().block_on(NameServer::start("127.0.0.1:0".parse().unwrap(), None)).unwrap();
    let net = Network::with_name_server(ns.addr());
    (ns, net)
}

fn fake(axes: &[&str]) -> Box<FakeMotionControl> {
    Box::new(
        FakeMotionControl::new(FakeParams {
            axes: axes.iter().map(|s| s.to_string()).collect(),
            limits: None,
            max_torque: Some(10.0),
            ..Default::default()
        })
        .unwrap(),
    )
}

fn config(safety: SafetyConfig) -> HostConfig {
    HostConfig {
        realtime: devices::realtime::RealtimeOptions::none(),
        robot: "robot".into(),
        // The part's axis order differs from the device's.
        parts: vec![
            PartSpec { name: "arm".into(), axes: vec!["c".into(), "a".into(), "b".into()] },
            PartSpec { name: "head".into(), axes: vec!["d".into()] },
        ],
        clock: ClockMode::Lockstep,
        clock_port: "/clock".into(),
        period: 0.001,
        republish: 0.01,
        safety,
        sensors: vec![],
    }
}

fn rpc(c: &mut RpcClient, text: &str) -> Bottle {
    c.call(&Bottle::from_text(text).unwrap()).unwrap()
}

fn clock(net: &Network) -> RpcClient {
    RpcClient::connect_as(net, "/clock/rpc", "/test/clock:o").unwrap()
}

fn step(c: &mut RpcClient, n: i32) {
    assert_eq!(c.call(&ClockRequest::StepAndWait(n as u32).to_bottle()).unwrap(), Bottle::new());
}

#[test]
fn a_remote_board_reads_and_commands_a_hosted_device_in_lockstep() {
    let (_ns, net) = name_server();
    let host = Host::start(&net, fake(&["a", "b", "c", "d"]), config(SafetyConfig::default())).unwrap();
    let mut names = host.port_names();
    names.sort();
    assert!(names.contains(&"/robot/arm/stateExt:o".to_string()) && names.contains(&"/clock/rpc".to_string()));

    let mut arm = RemoteControlBoard::connect(&net, RemoteParams::new("/robot/arm", "/ctrl/arm")).unwrap();
    assert_eq!(arm.axes(), 3);
    assert_eq!(arm.axis_name(0).unwrap(), "c");
    assert_eq!(arm.joint_type(1).unwrap(), JointType::Revolute);

    // Position direct on every axis; references in radians, degrees on the wire.
    arm.set_control_modes(&[ControlMode::PositionDirect; 3]).unwrap();
    let mut clk = clock(&net);
    step(&mut clk, 1);
    let s = arm.wait_for_stamp(1, Duration::from_secs(2)).unwrap();
    assert_eq!(s.count, 1);
    let mut modes = [ControlMode::Idle; 3];
    arm.control_modes(&mut modes).unwrap();
    assert_eq!(modes, [ControlMode::PositionDirect; 3]);

    let target = [0.3, -0.2, 0.1];
    arm.set_positions(&target).unwrap();
    arm.flush(Duration::from_secs(1)).unwrap();
    step(&mut clk, 1);
    let s = arm.wait_for_stamp(2, Duration::from_secs(2)).unwrap();
    assert_eq!(s.count, 2);
    assert!((s.time - 0.002).abs() < 1e-12, "{s:?}");
    let mut q = [0.0; 3];
    arm.encoders(&mut q).unwrap();
    for (a, b) in q.iter().zip(target) {
        assert!((a - b).abs() < 1e-12, "{q:?}");
    }
    // The device sees them on its own axes: part axis 0 is device axis "c".
    host.with_device(|d| {
        let mut all = [0.0; 4];
        d.encoders().unwrap().encoders(&mut all).unwrap();
        assert!((all[2] - 0.3).abs() < 1e-12 && (all[0] + 0.2).abs() < 1e-12, "{all:?}");
    });
    // The wire carries degrees.
    let (jd, _) = arm.joint_data().unwrap();
    assert!((jd.floats[0].0[0] - 0.3 * DEG).abs() < 1e-9);
    // RPC getters answer in degrees too, converted back by the client.
    assert!((arm.ref_position(0).unwrap() - 0.3).abs() < 1e-12);
    let (lo, hi) = arm.limits(1).unwrap();
    assert!((lo + std::f64::consts::PI).abs() < 1e-12 && (hi - std::f64::consts::PI).abs() < 1e-12);

    // Torque mode on one axis, streamed to one joint (the `([dtq] j)` head).
    arm.set_control_mode(2, ControlMode::Torque).unwrap();
    arm.set_ref_torque(2, 1.5).unwrap();
    arm.flush(Duration::from_secs(1)).unwrap();
    step(&mut clk, 1);
    arm.wait_for_stamp(3, Duration::from_secs(2)).unwrap();
    let mut t = [0.0; 3];
    arm.torques(&mut t).unwrap();
    assert_eq!(t[2], 1.5);
    // Mixed modes in one part.
    arm.control_modes(&mut modes).unwrap();
    assert_eq!(modes, [ControlMode::PositionDirect, ControlMode::PositionDirect, ControlMode::Torque]);
    // Out-of-range streamed torque: clamped at the server to the device's range (10 N m).
    arm.set_ref_torque(2, 50.0).unwrap();
    arm.flush(Duration::from_secs(1)).unwrap();
    step(&mut clk, 1);
    arm.wait_for_stamp(4, Duration::from_secs(2)).unwrap();
    arm.torques(&mut t).unwrap();
    assert_eq!(t[2], 10.0);
    let st = host.status();
    assert_eq!(st.parts[0].1.clamped, 1, "{st:?}");

    // The clock's other calls.
    let time = clk.call(&ClockRequest::GetTime.to_bottle()).unwrap();
    assert_eq!(time.get(0).and_then(Value::as_f64), Some(0.004));
    let dt = clk.call(&ClockRequest::GetStepSize.to_bottle()).unwrap();
    assert_eq!(dt.get(0).and_then(Value::as_f64), Some(0.001));
    // A oneway call asked with a reply gets `[done]`.
    let done = clk.call(&ClockRequest::Step(3).to_bottle()).unwrap();
    assert_eq!(done.get(0).and_then(Value::as_vocab), Some(Vocab::new("done")));
    arm.wait_for_stamp(7, Duration::from_secs(2)).unwrap();
    host.stop().unwrap();
}

#[test]
fn the_vocab_rpc_answers_as_controlboard_nws_yarp() {
    let (_ns, net) = name_server();
    let _host = Host::start(&net, fake(&["a", "b", "c", "d"]), config(SafetyConfig::default())).unwrap();
    let mut c = RpcClient::connect(&net, "/robot/arm/rpc:i").unwrap();
    assert_eq!(rpc(&mut c, "[get] [prot]").to_text(), "[prot] 1 9 0 [ok]");
    let axes = rpc(&mut c, "[get] [axes]");
    let items = axes.items();
    assert_eq!(items.len(), 7, "{axes}");
    assert_eq!(
        (items[0].as_vocab(), items[1].as_vocab(), items[2].as_i32()),
        (Some(Vocab::new("is")), Some(Vocab::new("axes")), Some(3))
    );
    assert_eq!(items[3].as_vocab(), Some(Vocab::new("tsta")));
    assert_eq!(items[6].as_vocab(), Some(Vocab::new("ok")));
    // Each reply has the next count of the RPC's own counter.
    let again = rpc(&mut c, "[get] [axes]");
    assert_eq!(again.get(4).and_then(Value::as_i32), Some(items[4].as_i32().unwrap() + 1));
    // Encoders as a float64 list; modes as a vocab list; the single-joint mode echoes the joint.
    let encs = rpc(&mut c, "[get] [encs]");
    assert!(matches!(encs.get(2), Some(Value::List(l)) if l.len() == 3));
    assert_eq!(encs.encode()[24..26], [0x0a, 0x01], "a float64-specialised list");
    let modes = rpc(&mut c, "[get] [icmd] [cmds]");
    assert_eq!(modes.get(2).unwrap().to_text(), "([pos] [pos] [pos])");
    assert_eq!(rpc(&mut c, "[set] [icmd] [cmod] 0 [torq]").to_text(), "[ok]");
    let one = rpc(&mut c, "[get] [icmd] [cmod] 0");
    assert_eq!(
        (one.get(1).and_then(Value::as_i32), one.get(2).and_then(Value::as_vocab)),
        (Some(0), Some(Vocab::new("torq")))
    );
    // A failure is [fail] with the reason.
    let f = rpc(&mut c, "[set] [icmd] [cmod] 7 [torq]");
    assert_eq!(f.get(0).and_then(Value::as_vocab), Some(Vocab::new("fail")));
    assert!(f.get(1).and_then(Value::as_str).unwrap().contains("out of range"), "{f}");
    let f = rpc(&mut c, "[set] [icmd] [cmod] 0 [hwfa]");
    assert_eq!(f.get(0).and_then(Value::as_vocab), Some(Vocab::new("fail")));
    let f = rpc(&mut c, "[frob] [axes]");
    assert_eq!(f.get(0).and_then(Value::as_vocab), Some(Vocab::new("fail")));
    // Joint types as int32 vocabs; names as strings.
    let ty = rpc(&mut c, "[get] [type] 0");
    assert_eq!(ty.get(2).and_then(Value::as_i32), Some(Vocab::new("atrv").0 as i32));
    assert_eq!(rpc(&mut c, "[get] [name] 1").get(2).and_then(Value::as_str), Some("a"));
    // PIDs: 10 fields, kd before ki, gains per degree for position loops.
    assert_eq!(rpc(&mut c, "[set] [pid] [pid] [pos] 1 (1.0 2.0 3.0 4.0 5.0 0.0 0.0 0.0 0.0 0.0)").to_text(), "[ok]");
    let pid = rpc(&mut c, "[get] [pid] [pid] [pos] 1");
    let l = pid.get(2).and_then(Value::as_list).unwrap();
    assert_eq!(l.len(), 10);
    let x: Vec<f64> = l.iter().map(|v| v.as_f64().unwrap()).collect();
    for (a, b) in x[..5].iter().zip([1.0, 2.0, 3.0, 4.0, 5.0]) {
        assert!((a - b).abs() < 1e-12, "{x:?}");
    }
    // The other five fields are carried (offset, scale, stiction, kff); a negative gain is not.
    let f = rpc(&mut c, "[set] [pid] [pid] [pos] 1 (1.0 2.0 3.0 4.0 5.0 0.5 6.0 0.0 0.0 0.0)");
    assert_eq!(f.to_text(), "[ok]");
    let pid = rpc(&mut c, "[get] [pid] [pid] [pos] 1");
    assert_eq!(pid.get(2).unwrap().to_text(), "(1.0 2.0 3.0 4.0 5.0 0.5 6.0 0.0 0.0 0.0)");
    let f = rpc(&mut c, "[set] [pid] [pid] [pos] 1 (-1.0 2.0 3.0 4.0 5.0 0.5 0.0 0.0 0.0 0.0)");
    assert_eq!(f.get(0).and_then(Value::as_vocab), Some(Vocab::new("fail")), "a negative gain");
    // Interaction modes and impedance.
    assert_eq!(rpc(&mut c, "[set] [intm] [mode] 2 [comp]").to_text(), "[ok]");
    let im = rpc(&mut c, "[get] [intm] [mods]");
    assert_eq!(im.get(0).unwrap().to_text(), "([stif] [stif] [comp])");
    assert_eq!(rpc(&mut c, "[set] [iimp] [ipr] 2 (0.5 0.01)").to_text(), "[ok]");
    let imp = rpc(&mut c, "[get] [iimp] [ipr] 2");
    let kd: Vec<f64> = imp.get(2).and_then(Value::as_list).unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert!((kd[0] - 0.5).abs() < 1e-12 && (kd[1] - 0.01).abs() < 1e-12, "{kd:?}");
    // Group forms.
    assert_eq!(rpc(&mut c, "[set] [icmd] [cmog] 2 (1 2) ([vel] [idl])").to_text(), "[ok]");
    let g = rpc(&mut c, "[get] [icmd] [cmog] 2 (0 1)");
    assert_eq!(g.get(2).unwrap().to_text(), "([torq] [vel])");
}

#[test]
fn streamed_commands_are_refused_counted_and_harmless_when_bad() {
    let (_ns, net) = name_server();
    let host = Host::start(&net, fake(&["a", "b", "c", "d"]), config(SafetyConfig::default())).unwrap();
    let mut arm = RemoteControlBoard::connect(&net, RemoteParams::new("/robot/arm", "/ctrl/arm")).unwrap();
    arm.set_control_modes(&[ControlMode::Torque; 3]).unwrap();
    // A second, raw writer on the same command port.
    let raw = Port::builder("/evil/command:o").network(&net).open_blocking().unwrap();
    raw.connect_to_blocking("/robot/arm/command:i", Carrier::Tcp).unwrap();
    let mut bytes = Vec::new();
    let bad = [
        StreamCommand { kind: Some(CommandKind::Torque), all: true, joints: vec![], values: vec![f64::NAN, 0.0, 0.0] },
        StreamCommand { kind: Some(CommandKind::Torque), all: true, joints: vec![], values: vec![1.0] },
        StreamCommand { kind: Some(CommandKind::Torque), all: false, joints: vec![9], values: vec![1.0] },
    ];
    for c in &bad {
        c.encode(&mut bytes).unwrap();
        raw.write_encoded(&bytes, None).unwrap();
    }
    raw.write(&Bottle::from_text("hello (1 2 3)").unwrap()).unwrap();
    raw.write_encoded(&[0xff; 7], None).unwrap();
    raw.flush_blocking(Duration::from_secs(1)).unwrap();
    // And a good one from the real client.
    arm.set_ref_torques(&[1.0, 2.0, 3.0]).unwrap();
    arm.flush(Duration::from_secs(1)).unwrap();
    host.step_and_wait(1);
    arm.wait_for_stamp(1, Duration::from_secs(2)).unwrap();
    let mut t = [0.0; 3];
    arm.torques(&mut t).unwrap();
    assert_eq!(t, [1.0, 2.0, 3.0]);
    let st = host.status();
    assert_eq!(st.parts[0].1.refused, 5, "{st:?}");
    assert_eq!(st.parts[0].1.commands, 1, "{st:?}");
    // The client refuses non-finite references before sending them.
    assert!(matches!(arm.set_ref_torques(&[f64::INFINITY, 0.0, 0.0]), Err(DeviceError::NotFinite { .. })));
}

#[test]
fn a_silent_client_trips_the_watchdog_on_simulated_time_only() {
    let (_ns, net) = name_server();
    let safety = SafetyConfig { watchdog_timeout: 0.005, ..Default::default() };
    let host = Host::start(&net, fake(&["a", "b", "c", "d"]), config(safety)).unwrap();
    let mut arm = RemoteControlBoard::connect(&net, RemoteParams::new("/robot/arm", "/ctrl1/arm")).unwrap();
    arm.set_control_modes(&[ControlMode::Torque; 3]).unwrap();
    let mut clk = clock(&net);
    for k in 0..10 {
        arm.set_ref_torques(&[0.1, 0.2, 0.3]).unwrap();
        arm.flush(Duration::from_secs(1)).unwrap();
        step(&mut clk, 1);
        arm.wait_for_stamp(k + 1, Duration::from_secs(2)).unwrap();
    }
    // A pause in wall time is not a pause in robot time: nothing trips.
    std::thread::sleep(Duration::from_millis(50));
    step(&mut clk, 5);
    let mut modes = [ControlMode::Idle; 3];
    arm.wait_for_stamp(15, Duration::from_secs(2)).unwrap();
    arm.control_modes(&mut modes).unwrap();
    assert_eq!(modes, [ControlMode::Torque; 3], "5 ms of robot time have passed, not more");
    // One more millisecond past the timeout: position hold from that step on.
    step(&mut clk, 2);
    arm.wait_for_stamp(17, Duration::from_secs(2)).unwrap();
    arm.control_modes(&mut modes).unwrap();
    assert_eq!(modes, [ControlMode::Position; 3]);
    assert_eq!(host.status().parts[0].1.trips, 1);
    // Re-armed only by a mode set.
    arm.set_control_modes(&[ControlMode::Torque; 3]).unwrap();
    arm.set_ref_torques(&[0.1, 0.2, 0.3]).unwrap();
    arm.flush(Duration::from_secs(1)).unwrap();
    step(&mut clk, 1);
    arm.wait_for_stamp(18, Duration::from_secs(2)).unwrap();
    arm.control_modes(&mut modes).unwrap();
    assert_eq!(modes, [ControlMode::Torque; 3]);
}

#[test]
fn damping_is_the_other_safe_mode() {
    let (_ns, net) = name_server();
    let safety =
        SafetyConfig { watchdog_timeout: 0.002, safe_mode: SafeMode::Damping { damping: 2.0 }, ..Default::default() };
    let host = Host::start(&net, fake(&["a", "b", "c", "d"]), config(safety)).unwrap();
    let mut arm = RemoteControlBoard::connect(&net, RemoteParams::new("/robot/arm", "/ctrl/arm")).unwrap();
    // Watched from its first reference, as it asks.
    arm.request_watchdog(true).unwrap();
    arm.set_control_modes(&[ControlMode::Velocity; 3]).unwrap();
    arm.velocity_moves(&[1.0, 0.0, 0.0]).unwrap();
    arm.flush(Duration::from_secs(1)).unwrap();
    host.step_and_wait(10);
    arm.wait_for_stamp(10, Duration::from_secs(2)).unwrap();
    let mut modes = [ControlMode::Idle; 3];
    arm.control_modes(&mut modes).unwrap();
    assert_eq!(modes, [ControlMode::Torque; 3], "velocity-mode axes it commanded go to damping");
    let mut t = [0.0; 3];
    arm.torques(&mut t).unwrap();
    // The fake device's torque mode holds still: q̇ = 0, so τ = −d q̇ = 0.
    assert_eq!(t, [0.0; 3]);
}

#[test]
fn with_the_lease_a_second_controller_is_refused_clearly() {
    let (_ns, net) = name_server();
    let safety = SafetyConfig { lease: true, ..Default::default() };
    let host = Host::start(&net, fake(&["a", "b", "c", "d"]), config(safety)).unwrap();
    let mut one = RemoteControlBoard::connect(&net, RemoteParams::new("/robot/arm", "/one/arm")).unwrap();
    let mut two = RemoteControlBoard::connect(&net, RemoteParams::new("/robot/arm", "/two/arm")).unwrap();
    one.set_control_modes(&[ControlMode::Torque; 3]).unwrap();
    match two.set_control_modes(&[ControlMode::Idle; 3]) {
        Err(DeviceError::Refused(why)) => assert!(why.contains("leased by /one"), "{why}"),
        other => panic!("{other:?}"),
    }
    // Its streamed commands are refused and counted too.
    two.set_ref_torques(&[5.0, 5.0, 5.0]).unwrap();
    two.flush(Duration::from_secs(1)).unwrap();
    host.step_and_wait(1);
    one.wait_for_stamp(1, Duration::from_secs(2)).unwrap();
    let mut t = [0.0; 3];
    one.torques(&mut t).unwrap();
    assert_eq!(t, [0.0; 3]);
    assert_eq!(host.status().parts[0].1.refused, 1);
    // Getters are never leased.
    let mut q = [0.0; 3];
    two.encoders(&mut q).unwrap();
}

#[test]
fn a_paused_server_republishes_with_the_same_stamp_and_a_stopped_one_goes_stale() {
    let (_ns, net) = name_server();
    let host = Host::start(&net, fake(&["a", "b", "c", "d"]), config(SafetyConfig::default())).unwrap();
    let arm = RemoteControlBoard::connect(&net, RemoteParams::new("/robot/arm", "/ctrl/arm")).unwrap();
    host.step_and_wait(3);
    arm.wait_for_stamp(3, Duration::from_secs(2)).unwrap();
    let before = arm.counters();
    std::thread::sleep(Duration::from_millis(150));
    // Republished every 10 ms: still fresh after 150 ms, same stamp.
    assert_eq!(arm.stamp().unwrap().count, 3);
    let after = arm.counters();
    assert!(after.arrived >= before.arrived + 7, "{before:?} -> {after:?}");
    assert_eq!((after.outages, after.restarts, after.bad), (0, 0, 0));
    host.stop().unwrap();
    std::thread::sleep(Duration::from_millis(150));
    let mut q = [0.0; 3];
    assert!(matches!(arm.encoders(&mut q), Err(DeviceError::Stale { .. })), "old data is an error");
}

#[test]
fn sensor_servers_publish_every_tick_with_the_parts_stamp() {
    let (_ns, net) = name_server();
    let dev = FakeMotionControl::new(FakeParams {
        axes: ["a", "b", "c", "d"].iter().map(|s| s.to_string()).collect(),
        ft_sensors: vec!["l_foot_ft".into(), "r_foot_ft".into()],
        imu: Some("head_imu".into()),
        ..Default::default()
    })
    .unwrap();
    let mut cfg = config(SafetyConfig::default());
    cfg.sensors = vec![
        SensorServerSpec {
            kind: SensorServerKind::MultipleAnalog,
            name: "/robot/feet".into(),
            ft: vec!["r_foot_ft".into(), "l_foot_ft".into()],
            imu: vec![],
            base_link: None,
        },
        SensorServerSpec {
            kind: SensorServerKind::MultipleAnalog,
            name: "/robot/head/inertials".into(),
            ft: vec![],
            imu: vec!["head_imu".into()],
            base_link: None,
        },
        SensorServerSpec {
            kind: SensorServerKind::Analog,
            name: "/robot/left_foot/analog:o".into(),
            ft: vec!["l_foot_ft".into()],
            imu: vec![],
            base_link: None,
        },
        SensorServerSpec {
            kind: SensorServerKind::Inertial,
            name: "/robot/inertial".into(),
            ft: vec![],
            imu: vec!["head_imu".into()],
            base_link: None,
        },
    ];
    let host = Host::start(&net, Box::new(dev), cfg).unwrap();
    let analog = Port::builder("/test/analog:i").network(&net).open_blocking().unwrap();
    yarp_lite::runtime::block_on(yarp_lite::port::connect(&net, "/robot/left_foot/analog:o", "/test/analog:i", None))
        .unwrap()
        .unwrap();
    let feet = RemoteSensors::connect(
        &net,
        RemoteSensorParams { remote: "/robot/feet".into(), local: "/test/feet".into(), timeout: 0.05 },
    )
    .unwrap();
    let imu = RemoteSensors::connect(
        &net,
        RemoteSensorParams { remote: "/robot/head/inertials".into(), local: "/test/imu".into(), timeout: 0.05 },
    )
    .unwrap();
    assert_eq!(feet.ft_sensor_count(), 2);
    assert_eq!(feet.ft_sensor_name(0).unwrap(), "r_foot_ft");
    assert_eq!(imu.imu_count(), 1);
    let arm = RemoteControlBoard::connect(&net, RemoteParams::new("/robot/arm", "/ctrl/arm")).unwrap();
    host.step_and_wait(5);
    let s = arm.wait_for_stamp(5, Duration::from_secs(2)).unwrap();
    // Same tick, same stamp, on every server.
    let t0 = std::time::Instant::now();
    while feet.stamp().unwrap().count != 5 || imu.stamp().unwrap().count != 5 {
        assert!(t0.elapsed() < Duration::from_secs(2));
        std::thread::sleep(Duration::from_millis(1));
    }
    assert_eq!(feet.stamp().unwrap(), s);
    let mut w = [0.0; 6];
    let st = feet.ft_measure(0, &mut w).unwrap();
    // r_foot_ft is the device's sensor 1: k = 2.
    assert_eq!(w, [2.0, -2.0, 20.0 + 0.005, 0.1, 0.2, 0.3 + 0.005]);
    assert_eq!(st.time, 0.005);
    let (m, _) = imu.imu_measure(0).unwrap();
    for (a, b) in m.gyro.iter().zip([0.1, 0.2, 0.3]) {
        assert!((a - b).abs() < 1e-12, "radians per second again: {m:?}");
    }
    assert!((m.rpy[2] - 0.005).abs() < 1e-12);
    // The legacy ports: a stamped Vector of six, and twelve values in degrees.
    let mut last = None;
    while let Some(msg) = analog.read_blocking(Some(Duration::from_millis(100))).unwrap() {
        let done = msg.stamp().count == 5;
        last = Some(msg);
        if done {
            break;
        }
    }
    let msg = last.unwrap();
    let mut v = Vec::new();
    devices::proto::controlboard::decode_state_vector(msg.data(), &mut v).unwrap();
    assert_eq!(v, [1.0, -1.0, 10.005, 0.1, 0.2, 0.305]);
    // Staleness: a stopped server is an error at the sensor client's timeout.
    host.stop().unwrap();
    std::thread::sleep(Duration::from_millis(100));
    assert!(matches!(feet.ft_measure(0, &mut w), Err(DeviceError::Stale { .. })));
}

#[test]
fn a_restarted_server_is_found_again_and_the_gap_reported() {
    let (_ns, net) = name_server();
    let host = Host::start(&net, fake(&["a", "b", "c", "d"]), config(SafetyConfig::default())).unwrap();
    let mut arm = RemoteControlBoard::connect(&net, RemoteParams::new("/robot/arm", "/ctrl/arm")).unwrap();
    host.step_and_wait(20);
    arm.wait_for_stamp(20, Duration::from_secs(2)).unwrap();
    host.stop().unwrap();
    std::thread::sleep(Duration::from_millis(150));
    let mut q = [0.0; 3];
    assert!(matches!(arm.encoders(&mut q), Err(DeviceError::Stale { .. })));
    // A new server (a new process would be the same): new ports, a stamp from 0 again.
    let host = Host::start(&net, fake(&["a", "b", "c", "d"]), config(SafetyConfig::default())).unwrap();
    let t0 = std::time::Instant::now();
    while arm.encoders(&mut q).is_err() {
        assert!(t0.elapsed() < Duration::from_secs(5), "never reconnected");
        std::thread::sleep(Duration::from_millis(20));
    }
    let c = arm.counters();
    assert_eq!((c.outages, c.restarts), (1, 1), "{c:?}");
    // Commands and RPC work again too.
    arm.set_control_mode(0, ControlMode::PositionDirect).unwrap();
    arm.set_position(0, 0.4).unwrap();
    arm.flush(Duration::from_secs(1)).unwrap();
    host.step_and_wait(1);
    arm.wait_for_stamp(1, Duration::from_secs(2)).unwrap();
    arm.encoders(&mut q).unwrap();
    assert!((q[0] - 0.4).abs() < 1e-12, "{q:?}");
}

#[test]
fn a_restarted_name_server_breaks_nothing_that_is_connected() {
    let ns = yarp_lite::runtime::handle().block_on(NameServer::start("127.0.0.1:0".parse().unwrap(), None)).unwrap();
    let addr = ns.addr();
    let net = Network::with_name_server(addr);
    let host = Host::start(&net, fake(&["a", "b", "c", "d"]), config(SafetyConfig::default())).unwrap();
    let mut arm = RemoteControlBoard::connect(&net, RemoteParams::new("/robot/arm", "/ctrl/arm")).unwrap();
    drop(ns);
    std::thread::sleep(Duration::from_millis(100));
    let _ns2 = yarp_lite::runtime::handle().block_on(NameServer::start(addr, None)).unwrap();
    arm.set_control_modes(&[ControlMode::Velocity; 3]).unwrap();
    arm.velocity_moves(&[1.0, 0.0, 0.0]).unwrap();
    arm.flush(Duration::from_secs(1)).unwrap();
    host.step_and_wait(10);
    arm.wait_for_stamp(10, Duration::from_secs(2)).unwrap();
    let mut q = [0.0; 3];
    arm.encoders(&mut q).unwrap();
    assert!((q[0] - 0.01).abs() < 1e-9, "{q:?}");
}

/// `config` plus a part `all` of every device axis, overlapping `arm` and `head`.
fn overlapping(safety: SafetyConfig) -> HostConfig {
    let mut cfg = config(safety);
    cfg.parts.push(PartSpec { name: "all".into(), axes: ["a", "b", "c", "d"].iter().map(|s| s.to_string()).collect() });
    cfg
}

#[test]
fn parts_that_share_axes_share_their_leases() {
    let (_ns, net) = name_server();
    let host =
        Host::start(&net, fake(&["a", "b", "c", "d"]), overlapping(SafetyConfig { lease: true, ..Default::default() }))
            .unwrap();
    let mut whole = RemoteControlBoard::connect(&net, RemoteParams::new("/robot/all", "/one/all")).unwrap();
    let mut arm = RemoteControlBoard::connect(&net, RemoteParams::new("/robot/arm", "/two/arm")).unwrap();
    whole.set_control_modes(&[ControlMode::Torque; 4]).unwrap();
    match arm.set_control_modes(&[ControlMode::Idle; 3]) {
        Err(DeviceError::Refused(why)) => assert!(why.contains("leased by /one/all through all"), "{why}"),
        other => panic!("{other:?}"),
    }
    // Streamed through the other part: refused and counted on it.
    arm.set_ref_torques(&[5.0, 5.0, 5.0]).unwrap();
    arm.flush(Duration::from_secs(1)).unwrap();
    host.step_and_wait(1);
    whole.wait_for_stamp(1, Duration::from_secs(2)).unwrap();
    let mut t = [0.0; 4];
    whole.torques(&mut t).unwrap();
    assert_eq!(t, [0.0; 4]);
    assert_eq!(host.status().parts[0].1.refused, 1, "{:?}", host.status());
    // The head shares axis d with `all` too; once the holder has been silent for the lease
    // timeout (and its watchdog has tripped), another client takes over.
    let mut head = RemoteControlBoard::connect(&net, RemoteParams::new("/robot/head", "/two/head")).unwrap();
    assert!(head.set_control_mode(0, ControlMode::Torque).is_err());
    host.step_and_wait(1001);
    head.wait_for_stamp(1002, Duration::from_secs(2)).unwrap();
    head.set_control_mode(0, ControlMode::Torque).unwrap();
}

#[test]
fn a_trip_through_one_part_is_cleared_by_a_mode_set_through_another() {
    let (_ns, net) = name_server();
    let safety =
        SafetyConfig { watchdog_timeout: 0.002, safe_mode: SafeMode::Damping { damping: 2.0 }, ..Default::default() };
    let host = Host::start(&net, fake(&["a", "b", "c", "d"]), overlapping(safety)).unwrap();
    let mut whole = RemoteControlBoard::connect(&net, RemoteParams::new("/robot/all", "/one/all")).unwrap();
    whole.request_watchdog(true).unwrap();
    whole.set_control_modes(&[ControlMode::Torque; 4]).unwrap();
    whole.set_ref_torques(&[0.5; 4]).unwrap();
    whole.flush(Duration::from_secs(1)).unwrap();
    host.step_and_wait(10);
    // Tripped: damping holds every axis (τ = −d q̇ = 0 on the fake device).
    whole.wait_for_stamp(10, Duration::from_secs(2)).unwrap();
    let mut t = [0.0; 4];
    whole.torques(&mut t).unwrap();
    assert_eq!(t, [0.0; 4]);
    assert_eq!(host.status().parts[2].1.trips, 1);
    // Another controller takes the arm through its own part: its mode set ends the trip on
    // those axes, so damping no longer overrides its torques; the head's axis stays tripped.
    let mut arm = RemoteControlBoard::connect(&net, RemoteParams::new("/robot/arm", "/two/arm")).unwrap();
    arm.set_control_modes(&[ControlMode::Torque; 3]).unwrap();
    arm.set_ref_torques(&[1.5, 1.5, 1.5]).unwrap();
    arm.flush(Duration::from_secs(1)).unwrap();
    host.step_and_wait(1);
    arm.wait_for_stamp(11, Duration::from_secs(2)).unwrap();
    let mut ta = [0.0; 3];
    arm.torques(&mut ta).unwrap();
    assert_eq!(ta, [1.5; 3]);
    whole.wait_for_stamp(11, Duration::from_secs(2)).unwrap();
    whole.torques(&mut t).unwrap();
    assert_eq!(t, [1.5, 1.5, 1.5, 0.0], "device order a b c d; d is the head's, still damped");
}

#[test]
fn a_controller_that_hands_over_no_longer_trips_the_axes_another_drives() {
    let (_ns, net) = name_server();
    let safety = SafetyConfig { watchdog_timeout: 0.005, ..Default::default() };
    let host = Host::start(&net, fake(&["a", "b", "c", "d"]), overlapping(safety)).unwrap();
    // The first controller drives every axis through `all`, then goes silent.
    let mut one = RemoteControlBoard::connect(&net, RemoteParams::new("/robot/all", "/one/all")).unwrap();
    one.request_watchdog(true).unwrap();
    one.set_control_modes(&[ControlMode::Torque; 4]).unwrap();
    one.set_ref_torques(&[0.5; 4]).unwrap();
    one.flush(Duration::from_secs(1)).unwrap();
    host.step_and_wait(1);
    // The second takes the arm's axes through the arm, and keeps streaming.
    let mut two = RemoteControlBoard::connect(&net, RemoteParams::new("/robot/arm", "/two/arm")).unwrap();
    two.set_control_modes(&[ControlMode::Torque; 3]).unwrap();
    for k in 0..20 {
        two.set_ref_torques(&[1.0, 1.0, 1.0]).unwrap();
        two.flush(Duration::from_secs(1)).unwrap();
        host.step_and_wait(1);
        two.wait_for_stamp(k + 2, Duration::from_secs(2)).unwrap();
    }
    // The first one's silence tripped only the axis it still had (the head's d).
    let mut modes = [ControlMode::Idle; 4];
    one.control_modes(&mut modes).unwrap();
    assert_eq!(modes, [ControlMode::Torque, ControlMode::Torque, ControlMode::Torque, ControlMode::Position]);
    let st = host.status();
    assert_eq!((st.parts[0].1.trips, st.parts[2].1.trips), (0, 1), "{st:?}");
    // A mode set and a single reference, as a GUI sends them, stay: the watchdog is for
    // clients that stream.
    let mut head = RemoteControlBoard::connect(&net, RemoteParams::new("/robot/head", "/three/head")).unwrap();
    head.set_control_mode(0, ControlMode::Torque).unwrap();
    head.set_ref_torque(0, 0.25).unwrap();
    head.flush(Duration::from_secs(1)).unwrap();
    host.step_and_wait(100);
    head.wait_for_stamp(121, Duration::from_secs(2)).unwrap();
    assert_eq!(head.control_mode(0).unwrap(), ControlMode::Torque);
    let mut t = [0.0; 1];
    head.torques(&mut t).unwrap();
    assert_eq!(t, [0.25]);
    assert!(!head.watched_as_streaming().unwrap());
}
