//! The WBI over devices against a clock server that does not know `stepWithCommands` and
//! answers it with nothing (only the ack, as a YARP port whose reader does not reply does):
//! `use_remote_clock` falls back to the standard barrier and the robot steps through it. The
//! same relay passing `stepWithCommands` on keeps the exchange, so the check can fail. (A
//! server that answers `[fail]`, as YARP 3.5's thrift servers do, is tried in `live_yarp.rs`
//! against a real `yarpidl_thrift` ClockServer.)

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use devices::fake::{FakeMotionControl, FakeParams};
use devices::nwc::{RemoteControlBoard, RemoteParams};
use devices::nws::{ClockMode, Host, HostConfig, PartSpec, SafetyConfig};
use devices::proto::lockstep;
use devices::whole_body::{Barrier, BaseSource, WholeBody, WholeBodyConfig};
use wbi::interface::WholeBodyRobot;
use yarp_lite::name::NameServer;
use yarp_lite::{Network, Port, RpcClient};

/// Serves `/<tag>/clock/rpc`, relaying every request to the host's `/clock/rpc` except
/// `stepWithCommands`, which gets no reply unless `pass_exchange`. Stops when `stop` is set.
fn relay(net: &Network, tag: &str, pass_exchange: bool, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<()> {
    let server = Port::builder(&format!("/{tag}/clock/rpc")).network(net).rpc_server_blocking().unwrap();
    let mut upstream = RpcClient::connect_as(net, "/clock/rpc", &format!("/{tag}/relay:o")).unwrap();
    std::thread::spawn(move || {
        let mut reply = Vec::new();
        while !stop.load(Ordering::SeqCst) {
            let Some(m) = server.read_blocking(Some(Duration::from_millis(50))).unwrap() else { continue };
            if lockstep::is_request(m.data()) && !pass_exchange {
                m.reply_encoded(Vec::new()); // the ack alone
                continue;
            }
            upstream.call_encoded(m.data(), &mut reply).unwrap();
            m.reply_encoded(reply.clone());
        }
    })
}

fn host(net: &Network) -> Host {
    let dev = FakeMotionControl::new(FakeParams {
        axes: ["j1", "j2", "j3"].iter().map(|s| s.to_string()).collect(),
        ..Default::default()
    })
    .unwrap();
    let cfg = HostConfig {
        realtime: devices::realtime::RealtimeOptions::none(),
        robot: "robot".into(),
        parts: vec![PartSpec { name: "part".into(), axes: vec!["j1".into(), "j2".into(), "j3".into()] }],
        clock: ClockMode::Lockstep,
        clock_port: "/clock".into(),
        period: 0.001,
        republish: 0.3,
        safety: SafetyConfig::default(),
        sensors: vec![],
    };
    Host::start(net, Box::new(dev), cfg).unwrap()
}

/// Connects a WBI through the relay asking for the exchange, steps it 3 × 10 ticks, and
/// returns the barrier it got and the time it then reads.
fn run(net: &Network, tag: &str, pass_exchange: bool) -> (Barrier, f64) {
    let stop = Arc::new(AtomicBool::new(false));
    let relay = relay(net, tag, pass_exchange, stop.clone());
    let urdf = include_str!("../../wbi/tests/data/small.urdf");
    let model = wbi::Model::from_urdf_str(urdf, &wbi::ModelOptions { fixed_base: true, ..Default::default() }).unwrap();
    let board = RemoteControlBoard::connect(net, RemoteParams::new("/robot/part", &format!("/{tag}/part"))).unwrap();
    let cfg = WholeBodyConfig { base: BaseSource::GroundTruth, ..Default::default() };
    let mut wb = WholeBody::new(model, vec![Box::new(board)], vec![], cfg).unwrap();
    wb.use_remote_clock_with(net, &format!("/{tag}/clock/rpc"), &format!("/{tag}/clock:o"), Barrier::Exchange)
        .expect("a clock server without stepWithCommands is still a clock");
    let barrier = wb.barrier();
    let t0 = wb.update().unwrap().stamp.time;
    for _ in 0..3 {
        wb.update().unwrap();
        wb.commit_and_step(10).unwrap();
    }
    let t = wb.update().unwrap().stamp.time - t0;
    stop.store(true, Ordering::SeqCst);
    relay.join().unwrap();
    (barrier, t)
}

#[test]
fn a_clock_server_that_answers_step_with_commands_with_nothing_gets_the_standard_barrier() {
    let ns = yarp_lite::runtime::handle().block_on(NameServer::start("127.0.0.1:0".parse().unwrap(), None)).unwrap();
    let net = Network::with_name_server(ns.addr());
    let _h = host(&net);
    let (barrier, t) = run(&net, "silent", false);
    assert_eq!(barrier, Barrier::Streams, "no reply to stepWithCommands: the standard barrier");
    assert!((t - 0.03).abs() < 1e-9, "30 ticks stepped through the standard barrier: {t}");
    // The opposite case: the same relay passing the method on keeps the exchange.
    let (barrier, t) = run(&net, "passing", true);
    assert_eq!(barrier, Barrier::Exchange);
    assert!((t - 0.03).abs() < 1e-9, "30 ticks stepped through the exchange: {t}");
}
