//! Writer half of a pair: `cargo run -p yarp-lite --example writer` (start `yarp-lite server`
//! and `cargo run -p yarp-lite --example reader` first). Sends a counter and a time, 10 Hz.

use std::time::{Duration, Instant};
use yarp_lite::{Bottle, Carrier, Network, Port};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let net = Network::default_network()?;
    let port = Port::builder("/example/writer").network(&net).open_blocking()?;
    port.connect_to_blocking("/example/reader", Carrier::Tcp)?;
    let t0 = Instant::now();
    for i in 0.. {
        let b = Bottle::new().with("tick").with(i).with(t0.elapsed().as_secs_f64());
        port.write(&b)?;
        println!("sent {}", b.to_text());
        std::thread::sleep(Duration::from_millis(100));
    }
    Ok(())
}
