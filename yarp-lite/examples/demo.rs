//! The main job for now: a name server, a typed stream with timestamps, and RPC, all on
//! loopback in one process, with what happened and how fast.
//!
//! `cargo run --release -p yarp-lite --example demo`

use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};
use yarp_lite::name::NameServer;
use yarp_lite::{Bottle, BufferedPort, Carrier, InputPolicy, Network, OutputPolicy, Port, RpcClient, Stamp};

/// A joint-state message as a robot would stream it (travels as a YARP Bottle).
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
struct JointState {
    positions: Vec<f64>,
    velocities: Vec<f64>,
    valid: bool,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let rt = yarp_lite::runtime::handle();
    let ns = rt.block_on(NameServer::start("127.0.0.1:0".parse()?, None))?;
    println!("name server at tcp://{}/ (YARP protocol)", ns.addr());
    let net = Network::with_name_server(ns.addr());

    // The writer may wait up to 1 s for room in a connection's queue: a lossless burst.
    let state_out: BufferedPort<JointState> = Port::builder("/demo/state:o")
        .network(&net)
        .output(OutputPolicy { capacity: 256, max_wait: Duration::from_secs(1) })
        .buffered_blocking()?;
    let state_in: BufferedPort<JointState> =
        Port::builder("/demo/state:i").network(&net).input(InputPolicy::Fifo(2000)).buffered_blocking()?;
    state_out.connect_to_blocking("/demo/state:i", Carrier::Tcp)?;
    println!("connected /demo/state:o -> /demo/state:i (tcp, acked)");

    let n = 1000;
    let t0 = Instant::now();
    for i in 0..n {
        let s = JointState { positions: vec![i as f64 * 1e-3; 23], velocities: vec![0.0; 23], valid: true };
        state_out.write_stamped(&s, Stamp::new(i, t0.elapsed().as_secs_f64()))?;
    }
    let mut last = JointState { positions: Vec::with_capacity(23), velocities: Vec::with_capacity(23), valid: false };
    let mut got = 0;
    let mut last_stamp = Stamp::NONE;
    while got < n {
        match state_in.read_into(&mut last, Some(Duration::from_secs(5)))? {
            Some(stamp) => {
                got += 1;
                last_stamp = stamp;
            }
            None => break,
        }
    }
    let dt = t0.elapsed();
    println!(
        "streamed {got}/{n} JointState messages (23+23 float64) in {:.1} ms; last stamp {:?}; drops: {} out, {} in",
        dt.as_secs_f64() * 1e3,
        last_stamp,
        state_out.stats().output_dropped,
        state_in.stats().input_dropped
    );
    assert_eq!(last.positions[0], (n - 1) as f64 * 1e-3);

    let server = Port::builder("/demo/rpc:i").network(&net).rpc_server_blocking()?;
    server.serve(|req| {
        let sum: f64 = req.iter().filter_map(|v| v.as_f64()).sum();
        Bottle::new().with(yarp_lite::vocab("ok")).with(sum)
    });
    let mut client = RpcClient::connect(&net, "/demo/rpc:i")?;
    let reply = client.call(&Bottle::from_text("1 2 3.5")?)?;
    println!("rpc: [1 2 3.5] -> {}", reply.to_text());
    let k = 2000;
    let t = Instant::now();
    let req = Bottle::from_text("1 2 3.5")?.encode();
    let mut rep = Vec::new();
    for _ in 0..k {
        client.call_encoded(&req, &mut rep)?;
    }
    println!("rpc: {k} round trips, mean {:.1} us", t.elapsed().as_secs_f64() * 1e6 / k as f64);
    println!(
        "ports: {:?}",
        net.client().unwrap().list(Some("/demo"))?.iter().map(|c| c.name.as_str()).collect::<Vec<_>>()
    );
    Ok(())
}
