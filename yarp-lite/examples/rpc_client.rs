//! RPC client half of a pair (see `rpc_server.rs`).

use yarp_lite::{Bottle, Network, RpcClient};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let net = Network::default_network()?;
    let mut c = RpcClient::connect(&net, "/example/rpc")?;
    let r = c.call(&Bottle::from_text("[add] 2 40")?)?;
    println!("[add] 2 40 -> {}", r.to_text());
    Ok(())
}
