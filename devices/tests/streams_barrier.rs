//! The standard lockstep barrier (stream, flush, `stepSimulationAndWait`, read) waits on the
//! stamps' *time* where the server stamps its states with its clock's: a server that
//! publishes on a period of its own (gazebo's wrappers do, not once a tick) has counts that
//! run apart from the ticks, and waiting on the count would accept a state from before the
//! step. Here a second publisher replays an old state with a count far ahead: waiting on the
//! count takes it, waiting on the time does not.

use std::time::Duration;

use devices::fake::{FakeMotionControl, FakeParams};
use devices::nwc::{RemoteControlBoard, RemoteParams};
use devices::nws::{ClockMode, Host, HostConfig, PartSpec, SafetyConfig};
use devices::whole_body::{Barrier, BaseSource, WholeBody, WholeBodyConfig};
use wbi::interface::WholeBodyRobot;
use yarp_lite::name::NameServer;
use yarp_lite::{Carrier, Network, Port, Stamp};

fn setup() -> (NameServer, Network, Host, WholeBody) {
    let ns = yarp_lite::runtime::handle().block_on(NameServer::start("127.0.0.1:0".parse().unwrap(), None)).unwrap();
    let net = Network::with_name_server(ns.addr());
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
        // Republished every 0.3 s while paused: after a replay, the real state comes again
        // only then (a barrier waiting on time waits for it).
        republish: 0.3,
        safety: SafetyConfig::default(),
        sensors: vec![],
    };
    let h = Host::start(&net, Box::new(dev), cfg).unwrap();
    let urdf = include_str!("../../wbi/tests/data/small.urdf");
    let model = wbi::Model::from_urdf_str(urdf, &wbi::ModelOptions { fixed_base: true, ..Default::default() }).unwrap();
    let board = RemoteControlBoard::connect(&net, RemoteParams::new("/robot/part", "/wbi/part")).unwrap();
    let cfg = WholeBodyConfig { base: BaseSource::GroundTruth, ..Default::default() };
    let mut wb = WholeBody::new(model, vec![Box::new(board)], vec![], cfg).unwrap();
    wb.use_remote_clock_with(&net, "/clock/rpc", "/wbi/clock:o", Barrier::Streams).unwrap();
    (ns, net, h, wb)
}

/// Steps 10 ticks, then replays `old` (a state message of t = 0) with a count 1000 ahead, as
/// a publisher with counts of its own would; returns the time the update then reads.
fn step_with_a_replay(net: &Network, wb: &mut WholeBody, old: &[u8], k: usize) -> f64 {
    let rogue = Port::builder(&format!("/rogue{k}/stateExt:o")).network(net).open_blocking().unwrap();
    rogue.connect_to_blocking("/wbi/part/stateExt:i", Carrier::Tcp).unwrap();
    wb.update().unwrap();
    wb.commit_and_step(10).unwrap();
    // The step's own state is in first.
    std::thread::sleep(Duration::from_millis(20));
    rogue.write_encoded(old, Some(Stamp::new(1000, 0.0).to_envelope().as_str())).unwrap();
    rogue.flush_blocking(Duration::from_secs(1)).unwrap();
    wb.update().unwrap().stamp.time
}

#[test]
fn the_streams_barrier_waits_on_the_time_and_a_replayed_count_does_not_fool_it() {
    let (_ns, net, _h, mut wb) = setup();
    assert!(wb.waits_on_time(), "our lockstep server stamps its states with the clock's time");
    // An old state message, as the server wrote it at t = 0.
    let spy = Port::builder("/spy/stateExt:i").network(&net).open_blocking().unwrap();
    let n = net.clone();
    yarp_lite::runtime::block_on(async move {
        yarp_lite::port::connect(&n, "/robot/part/stateExt:o", "/spy/stateExt:i", Some(Carrier::Tcp)).await
    })
    .unwrap()
    .unwrap();
    let old = spy.read_blocking(Some(Duration::from_secs(2))).unwrap().expect("a state").data().to_vec();
    // Waiting on the time: the replay is not taken for the step's state.
    let t = step_with_a_replay(&net, &mut wb, &old, 1);
    assert!((t - 0.01).abs() < 1e-9, "the state of the step: {t}");
    // Waiting on the count: the replay (count 1000 ≥ 20) is taken, a state from t = 0.
    wb.set_waits_on_time(false);
    let t = step_with_a_replay(&net, &mut wb, &old, 2);
    assert_eq!(t, 0.0, "the replayed state of t = 0 passed for the step's");
}
