//! Reader half of a pair (see `writer.rs`): prints what arrives on `/example/reader`.

use yarp_lite::{Network, Port, PortOptions};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let net = Network::from_config()?;
    let port = Port::open_with_blocking(&net, "/example/reader", PortOptions::default())?;
    println!("listening on {}", port.contact().uri());
    while let Some(m) = port.read_blocking(None)? {
        println!("{} from {}", m.bottle()?.to_text(), m.from);
    }
    Ok(())
}
