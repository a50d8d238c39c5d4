//! The one-round-trip lockstep exchange (`stepWithCommands` on `/clock/rpc`, see
//! `devices::proto::lockstep`): it applies the commands it carries at the first tick it
//! steps, returns the state each asked port published for the last tick, gives the same
//! bits as the standard barrier (stream, flush, `stepSimulationAndWait`, read), keeps the
//! safety layer in the loop, and refuses clearly what it cannot do.

use std::time::Duration;

use devices::fake::{FakeMotionControl, FakeParams};
use devices::interfaces::*;
use devices::nwc::{RemoteControlBoard, RemoteParams};
use devices::nws::{ClockMode, Host, HostConfig, PartSpec, SafetyConfig};
use devices::proto::clock::ClockRequest;
use devices::proto::controlboard::JointData;
use devices::proto::lockstep::{self, Reply, ReplySpans};
use yarp_lite::name::NameServer;
use yarp_lite::{Bottle, Network, RpcClient, Stamp, Value};

fn name_server() -> (NameServer, Network) {
    let ns = yarp_lite::runtime::handle().block_on(NameServer::start("127.0.0.1:0".parse().unwrap(), None)).unwrap();
    let net = Network::with_name_server(ns.addr());
    (ns, net)
}

fn host(net: &Network, safety: SafetyConfig) -> Host {
    let dev = FakeMotionControl::new(FakeParams {
        axes: ["a", "b", "c"].iter().map(|s| s.to_string()).collect(),
        max_torque: Some(10.0),
        ..Default::default()
    })
    .unwrap();
    let cfg = HostConfig {
        realtime: devices::realtime::RealtimeOptions::none(),
        robot: "robot".into(),
        parts: vec![PartSpec { name: "arm".into(), axes: vec!["c".into(), "a".into(), "b".into()] }],
        clock: ClockMode::Lockstep,
        clock_port: "/clock".into(),
        period: 0.001,
        republish: 0.01,
        safety,
        sensors: vec![],
    };
    Host::start(net, Box::new(dev), cfg).unwrap()
}

/// One exchange with `board`'s kept commands; returns the reply's stamp and hands the state to
/// the board.
fn exchange(clk: &mut RpcClient, board: &mut RemoteControlBoard, ticks: u32) -> Result<Stamp, String> {
    let mut req = Vec::new();
    let cmds: Vec<(Vec<u8>, Stamp)> = board.deferred().map(|(b, s)| (b.to_vec(), s)).collect();
    let (target, sender, state) =
        (board.command_target().to_string(), board.command_sender().to_string(), board.state_source().to_string());
    lockstep::encode_request(
        &mut req,
        ticks,
        cmds.iter().map(|(b, s)| (target.as_str(), sender.as_str(), s.count, b.as_slice())),
        [state.as_str()].into_iter(),
    );
    let mut reply = Vec::new();
    clk.call_encoded(&req, &mut reply).map_err(|e| e.to_string())?;
    let mut spans = ReplySpans::default();
    match lockstep::decode_reply(&reply, &mut spans).map_err(|e| e.to_string())? {
        Reply::Done => {}
        Reply::Refused(why) => return Err(why),
    }
    board.clear_deferred();
    let stamp = Stamp::new(spans.count, spans.time);
    board.accept_state(&reply[spans.states[0].clone()], stamp).map_err(|e| e.to_string())?;
    Ok(stamp)
}

fn clock(net: &Network, name: &str) -> RpcClient {
    RpcClient::connect_as(net, "/clock/rpc", name).unwrap()
}

#[test]
fn an_exchange_applies_its_commands_at_its_first_tick_and_returns_that_tick() {
    let (_ns, net) = name_server();
    let host = host(&net, SafetyConfig::default());
    let mut arm = RemoteControlBoard::connect(&net, RemoteParams::new("/robot/arm", "/ctrl/arm")).unwrap();
    arm.set_control_modes(&[ControlMode::Torque; 3]).unwrap();
    arm.defer_commands(true).unwrap();
    arm.detach_state_stream().unwrap();
    let mut clk = clock(&net, "/ctrl/clock:o");

    // n = 0: the current state, nothing stepped.
    let s0 = exchange(&mut clk, &mut arm, 0).unwrap();
    assert_eq!(s0.count, 0);
    arm.set_ref_torques(&[1.0, 2.0, 3.0]).unwrap();
    assert_eq!(arm.deferred().len(), 1, "kept, not sent");
    let s1 = exchange(&mut clk, &mut arm, 1).unwrap();
    assert_eq!((s1.count, s1.time), (1, 0.001));
    let mut t = [0.0; 3];
    assert_eq!(arm.torques(&mut t).unwrap(), s1);
    assert_eq!(t, [1.0, 2.0, 3.0], "applied at the tick the exchange stepped");
    // Several ticks: the reply is the last one's, the command applied at the first.
    arm.set_ref_torque(1, -4.0).unwrap();
    let s4 = exchange(&mut clk, &mut arm, 3).unwrap();
    assert_eq!(s4.count, 4);
    arm.torques(&mut t).unwrap();
    assert_eq!(t, [1.0, -4.0, 3.0]);
    // More ticks than the connection task answers inline go through the host's RPC thread.
    let s30 = exchange(&mut clk, &mut arm, 26).unwrap();
    assert_eq!(s30.count, 30);
    // The server counted the stamped commands as on time.
    arm.set_command_basis(s30);
    arm.set_ref_torques(&[0.5, 0.5, 0.5]).unwrap();
    exchange(&mut clk, &mut arm, 1).unwrap();
    let st = host.status();
    assert_eq!(st.ticks, 31);
    assert_eq!(st.command_lateness[0], 1, "{st:?}");
    assert_eq!(st.command_lateness[1..].iter().sum::<u64>(), 0);
    // The standard stream still goes out to other readers, with the same stamp.
    let (jd, s) = {
        let other = RemoteControlBoard::connect(&net, RemoteParams::new("/robot/arm", "/observer/arm")).unwrap();
        let r = other.joint_data().unwrap();
        other.close().unwrap();
        r
    };
    assert_eq!(s.count, 31);
    let (mine, _) = arm.joint_data().unwrap();
    assert_eq!(jd, mine);
    host.stop().unwrap();
}

/// The torque log of `ticks` ticks of a fixed command sequence, stepped one way or the other.
fn torque_log(exchange_barrier: bool) -> Vec<[f64; 3]> {
    let (_ns, net) = name_server();
    let host = host(&net, SafetyConfig::default());
    let mut arm = RemoteControlBoard::connect(&net, RemoteParams::new("/robot/arm", "/ctrl/arm")).unwrap();
    arm.set_control_modes(&[ControlMode::Torque; 3]).unwrap();
    let mut clk = clock(&net, "/ctrl/clock:o");
    if exchange_barrier {
        arm.defer_commands(true).unwrap();
        arm.detach_state_stream().unwrap();
    }
    let mut log = Vec::new();
    for k in 0..40 {
        let x = (k as f64 * 0.37).sin() * 5.0;
        arm.set_ref_torques(&[x, -x, 0.5 * x]).unwrap();
        if exchange_barrier {
            exchange(&mut clk, &mut arm, 1).unwrap();
        } else {
            arm.flush(Duration::from_secs(1)).unwrap();
            assert_eq!(clk.call(&ClockRequest::StepAndWait(1).to_bottle()).unwrap(), Bottle::new());
            arm.wait_for_stamp(k + 1, Duration::from_secs(2)).unwrap();
        }
        let mut t = [0.0; 3];
        arm.torques(&mut t).unwrap();
        log.push(t);
    }
    host.stop().unwrap();
    log
}

#[test]
fn the_exchange_and_the_standard_barrier_give_the_same_bits() {
    let a = torque_log(true);
    let b = torque_log(false);
    assert_eq!(a.len(), 40);
    assert!(a.iter().any(|t| t[0] != 0.0));
    assert_eq!(a, b);
}

#[test]
fn commands_in_exchanges_arm_the_watchdog_and_its_silence_trips_it() {
    let (_ns, net) = name_server();
    let safety = SafetyConfig { watchdog_timeout: 0.005, ..Default::default() };
    let host = host(&net, safety);
    let mut arm = RemoteControlBoard::connect(&net, RemoteParams::new("/robot/arm", "/ctrl/arm")).unwrap();
    arm.set_control_modes(&[ControlMode::Torque; 3]).unwrap();
    arm.defer_commands(true).unwrap();
    arm.detach_state_stream().unwrap();
    let mut clk = clock(&net, "/ctrl/clock:o");
    for _ in 0..10 {
        arm.set_ref_torques(&[0.1, 0.2, 0.3]).unwrap();
        exchange(&mut clk, &mut arm, 1).unwrap();
    }
    let mut modes = [ControlMode::Idle; 3];
    exchange(&mut clk, &mut arm, 5).unwrap();
    arm.control_modes(&mut modes).unwrap();
    assert_eq!(modes, [ControlMode::Torque; 3], "5 ms without commands: not yet");
    exchange(&mut clk, &mut arm, 2).unwrap();
    arm.control_modes(&mut modes).unwrap();
    assert_eq!(modes, [ControlMode::Position; 3], "past the timeout: position hold");
    assert_eq!(host.status().parts[0].1.trips, 1);
    // A non-finite command inside an exchange is refused and counted, like a streamed one.
    let mut req = Vec::new();
    let bad = Bottle::from_text("[dtq] [all] (1.0 inf 2.0)").unwrap().encode();
    let sender = arm.command_sender().to_string();
    lockstep::encode_request(
        &mut req,
        1,
        [(arm.command_target(), sender.as_str(), -1, bad.as_slice())].into_iter(),
        std::iter::empty(),
    );
    let mut reply = Vec::new();
    clk.call_encoded(&req, &mut reply).unwrap();
    let mut spans = ReplySpans::default();
    assert_eq!(lockstep::decode_reply(&reply, &mut spans).unwrap(), Reply::Done);
    assert!(host.status().parts[0].1.refused >= 1, "{:?}", host.status());
    host.stop().unwrap();
}

#[test]
fn what_an_exchange_cannot_do_is_refused_clearly() {
    let (_ns, net) = name_server();
    let host = host(&net, SafetyConfig::default());
    let mut clk = clock(&net, "/ctrl/clock:o");
    let call = |clk: &mut RpcClient, req: &[u8]| -> Reply {
        let mut reply = Vec::new();
        clk.call_encoded(req, &mut reply).unwrap();
        lockstep::decode_reply(&reply, &mut ReplySpans::default()).unwrap()
    };
    let mut req = Vec::new();
    lockstep::encode_request(&mut req, 1, std::iter::empty(), ["/robot/leg/stateExt:o"].into_iter());
    assert_eq!(call(&mut clk, &req), Reply::Refused("no state port here is called /robot/leg/stateExt:o".into()));
    let cmd = Bottle::from_text("[dtq] [all] (1.0 2.0 3.0)").unwrap().encode();
    lockstep::encode_request(
        &mut req,
        1,
        [("/robot/leg/command:i", "/ctrl/x", -1, &cmd[..])].into_iter(),
        std::iter::empty(),
    );
    assert_eq!(call(&mut clk, &req), Reply::Refused("no part here takes commands at /robot/leg/command:i".into()));
    // A command in another client's name: the connection (/ctrl/clock:o) speaks for /ctrl
    // only, so it cannot re-arm /other's watchdog or take its lease.
    lockstep::encode_request(
        &mut req,
        1,
        [("/robot/arm/command:i", "/other/arm/command:o", -1, &cmd[..])].into_iter(),
        std::iter::empty(),
    );
    match call(&mut clk, &req) {
        Reply::Refused(why) => {
            assert!(why.contains("/other/arm/command:o") && why.contains("/ctrl/clock:o"), "{why}")
        }
        r => panic!("{r:?}"),
    }
    // A name that only starts like it is no member either.
    lockstep::encode_request(
        &mut req,
        1,
        [("/robot/arm/command:i", "/ctrlx/arm/command:o", -1, &cmd[..])].into_iter(),
        std::iter::empty(),
    );
    assert!(matches!(call(&mut clk, &req), Reply::Refused(_)));
    assert_eq!(host.status().ticks, 0, "refused before any tick");
    // Damaged bytes: a clear refusal, not a hang.
    lockstep::encode_request(&mut req, 1, std::iter::empty(), ["/robot/arm/stateExt:o"].into_iter());
    let cut = req.len() - 3;
    match call(&mut clk, &req[..cut]) {
        Reply::Refused(why) => assert!(why.contains("truncated") || why.contains("expected"), "{why}"),
        r => panic!("{r:?}"),
    }
    // A running clock has nothing to step.
    assert!(clk.call(&ClockRequest::Continue.to_bottle()).unwrap().get(0).and_then(Value::as_vocab).is_some());
    match call(&mut clk, &req) {
        Reply::Refused(why) => assert!(why.contains("needs it paused"), "{why}"),
        r => panic!("{r:?}"),
    }
    clk.call(&ClockRequest::Pause.to_bottle()).unwrap();
    // The plain ClockServer calls still work on the same connection.
    assert!(matches!(call(&mut clk, &req), Reply::Done));
    let dt = clk.call(&ClockRequest::GetStepSize.to_bottle()).unwrap();
    assert_eq!(dt.get(0).and_then(Value::as_f64), Some(0.001));
    // The reply's state is the port's jointData.
    let mut reply = Vec::new();
    clk.call_encoded(&req, &mut reply).unwrap();
    let mut spans = ReplySpans::default();
    lockstep::decode_reply(&reply, &mut spans).unwrap();
    let mut jd = JointData::with_axes(3);
    jd.decode_from(&reply[spans.states[0].clone()]).unwrap();
    assert_eq!(jd.axes(), 3);
    host.stop().unwrap();
}
