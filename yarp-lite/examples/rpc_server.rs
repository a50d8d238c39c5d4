//! RPC server half of a pair: answers `[add] a b` with the sum and anything else with
//! `[fail]`. Try it with `yarp-lite rpc /example/rpc` or real `yarp rpc /example/rpc`.

use yarp_lite::{vocab, Bottle, Network, Port};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let net = Network::default_network()?;
    let server = Port::builder("/example/rpc").network(&net).rpc_server_blocking()?;
    println!("serving on {}", server.port().contact().uri());
    while let Some(req) = server.read_blocking(None)? {
        let b = req.bottle()?;
        let reply = match (
            b.get(0).and_then(|v| v.as_word()).as_deref(),
            b.get(1).and_then(|v| v.as_f64()),
            b.get(2).and_then(|v| v.as_f64()),
        ) {
            (Some("add"), Some(x), Some(y)) => Bottle::new().with(vocab("ok")).with(x + y),
            _ => Bottle::new().with(vocab("fail")).with("usage: [add] a b"),
        };
        req.reply(&reply);
    }
    Ok(())
}
