//! The host under clients that misbehave or ask too much: a client killed mid-request, an
//! oversized message, a step request past the per-call maximum, and a long
//! `stepSimulationAndWait` that other clients must be able to pause and step beside.

use std::io::Write;
use std::net::TcpStream;
use std::time::{Duration, Instant};

use devices::fake::{FakeMotionControl, FakeParams};
use devices::nws::{ClockMode, Host, HostConfig, PartSpec, SafetyConfig, MAX_STEP_SECONDS};
use devices::proto::clock::ClockRequest;
use yarp_lite::name::NameServer;
use yarp_lite::{Bottle, Network, RpcClient, Value};

fn name_server() -> (NameServer, Network) {
    let ns = yarp_lite::runtime::handle().block_on(NameServer::start("127.0.0.1:0".parse().unwrap(), None)).unwrap();
    let net = Network::with_name_server(ns.addr());
    (ns, net)
}

fn host(net: &Network) -> Host {
    let dev = FakeMotionControl::new(FakeParams {
        axes: ["a", "b"].iter().map(|s| s.to_string()).collect(),
        ..Default::default()
    })
    .unwrap();
    let cfg = HostConfig {
        realtime: devices::realtime::RealtimeOptions::none(),
        robot: "robot".into(),
        parts: vec![PartSpec { name: "arm".into(), axes: vec!["a".into(), "b".into()] }],
        clock: ClockMode::Lockstep,
        clock_port: "/clock".into(),
        period: 0.001,
        republish: 0.01,
        safety: SafetyConfig::default(),
        sensors: vec![],
    };
    Host::start(net, Box::new(dev), cfg).unwrap()
}

/// A raw tcp connection to `port`, handshaken as YARP's tcp carrier (with acks) from `/raw`.
fn raw_connection(net: &Network, port: &str) -> TcpStream {
    let addr = net.client().unwrap().query(port).unwrap().expect("registered");
    let mut s = TcpStream::connect((addr.host.as_str(), addr.port)).unwrap();
    s.write_all(&[0x59, 0x41, 0xe4, 0x1e, 0x00, 0x00, 0x52, 0x50]).unwrap();
    s.write_all(&[5, 0, 0, 0]).unwrap();
    s.write_all(b"/raw\0").unwrap();
    s
}

/// The index of one message of `len` payload bytes in one block.
fn index(len: u32) -> Vec<u8> {
    let mut v = vec![0x59, 0x41, 0x0a, 0x00, 0x00, 0x00, 0x52, 0x50, 1, 1];
    v.extend([0xff; 8]);
    v.extend(len.to_le_bytes());
    v.extend(0u32.to_le_bytes());
    v
}

fn answers(c: &mut RpcClient) -> bool {
    c.call(&Bottle::from_text("[get] [axes]").unwrap()).is_ok_and(|b| b.get(2).and_then(Value::as_i32) == Some(2))
}

#[test]
fn a_client_killed_mid_request_leaves_the_rpc_serving_the_others() {
    let (_ns, net) = name_server();
    let _h = host(&net);
    let mut c = RpcClient::connect(&net, "/robot/arm/rpc:i").unwrap();
    assert!(answers(&mut c));
    for _ in 0..3 {
        // A request whose index promises 100 bytes, of which 12 arrive; then the client dies.
        let mut s = raw_connection(&net, "/robot/arm/rpc:i");
        s.write_all(&index(100)).unwrap();
        s.write_all(&[0, 0, 0, 0, b'~', b'd', 0, 1, 0, 1, 0, 0]).unwrap();
        drop(s);
        // And one that sends garbage where the index should be.
        let mut s = raw_connection(&net, "/robot/arm/rpc:i");
        s.write_all(b"this is not an index at all").unwrap();
        drop(s);
    }
    std::thread::sleep(Duration::from_millis(100));
    assert!(answers(&mut c), "the connected client is still answered");
    let mut fresh = RpcClient::connect_as(&net, "/robot/arm/rpc:i", "/fresh/rpc:o").unwrap();
    assert!(answers(&mut fresh), "and a new one too");
}

#[test]
fn a_message_larger_than_a_control_port_takes_is_refused_at_the_wire() {
    let (_ns, net) = name_server();
    let h = host(&net);
    // 100 kB to a part's rpc:i (its largest real request is a few kB; the limit is 64 kB).
    let mut c = RpcClient::connect_as(&net, "/robot/arm/rpc:i", "/big/rpc:o").unwrap();
    let big = Bottle::from_values(vec![Value::String("x".repeat(100_000))]);
    assert!(c.call(&big).is_err(), "an oversized request gets no answer: its connection is dropped");
    let mut other = RpcClient::connect(&net, "/robot/arm/rpc:i").unwrap();
    assert!(answers(&mut other));
    // A request of the same form under the limit is answered (with a refusal: it is no request).
    let small = Bottle::from_values(vec![Value::String("x".repeat(1000))]);
    let r = other.call(&small).unwrap();
    assert!(r.to_text().starts_with("[fail]"), "{r}");
    // The same to command:i: refused, counted nowhere, harmless.
    let mut s = raw_connection(&net, "/robot/arm/command:i");
    s.write_all(&index(200_000)).unwrap();
    let _ = s.write_all(&vec![0u8; 200_000]);
    drop(s);
    h.step_and_wait(1);
    assert_eq!(h.status().parts[0].1.commands, 0);
    assert!(answers(&mut other));
}

#[test]
fn a_step_request_past_the_per_call_maximum_is_refused_with_the_reason() {
    let (_ns, net) = name_server();
    let h = host(&net);
    let mut clk = RpcClient::connect(&net, "/clock/rpc").unwrap();
    // 1 ms a step: 60 s is 60000 steps; one more is refused, as a oneway step is.
    let too_many = (MAX_STEP_SECONDS * 1000.0) as u32 + 1;
    for req in [ClockRequest::StepAndWait(too_many), ClockRequest::Step(too_many)] {
        let r = clk.call(&req.to_bottle()).unwrap();
        let text = r.to_text();
        assert!(text.starts_with("[fail]") && text.contains("60 s") && text.contains("several calls"), "{text}");
    }
    assert_eq!(h.status().ticks, 0);
    // At the maximum, it is a step request as any other.
    assert!(clk.call(&ClockRequest::StepAndWait(500).to_bottle()).unwrap().is_empty());
    assert_eq!(h.status().ticks, 500);
}

#[test]
fn a_long_step_and_wait_lets_other_clients_step_and_pause_between_its_chunks() {
    let (_ns, net) = name_server();
    let h = host(&net);
    let long = std::thread::spawn({
        let net = net.clone();
        move || {
            let mut clk = RpcClient::connect_as(&net, "/clock/rpc", "/long/clock:o").unwrap();
            assert!(clk.call(&ClockRequest::StepAndWait(60_000).to_bottle()).unwrap().is_empty());
        }
    });
    // Once it has started, another client's single step goes between its chunks...
    let t0 = Instant::now();
    while h.status().ticks < 200 {
        assert!(t0.elapsed() < Duration::from_secs(20), "the long request never started");
        std::thread::sleep(Duration::from_millis(1));
    }
    let mut other = RpcClient::connect_as(&net, "/clock/rpc", "/other/clock:o").unwrap();
    let before = h.status().ticks;
    assert!(other.call(&ClockRequest::StepAndWait(1).to_bottle()).unwrap().is_empty());
    let during = h.status().ticks;
    assert!(!long.is_finished(), "the single step came back while the long request still ran");
    // ...its time query too...
    let t = other.call(&ClockRequest::GetTime.to_bottle()).unwrap();
    assert!(t.get(0).and_then(Value::as_f64).is_some_and(|t| t > 0.0 && t < 60.0), "{t}");
    // ...and its pause ends the long request at the next tick.
    assert_eq!(other.call(&ClockRequest::Pause.to_bottle()).unwrap().to_text(), "[done]");
    long.join().unwrap();
    let after = h.status().ticks;
    assert!(before < during && after < 60_001, "the pause stopped the long request: {before} {during} {after}");
    // Paused means paused: nothing ticks until someone steps.
    std::thread::sleep(Duration::from_millis(50));
    assert_eq!(h.status().ticks, after);
}
