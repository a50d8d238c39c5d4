//! Reader half of a pair (see `writer.rs`): prints what arrives on `/example/reader`.

use yarp_lite::{Network, Port};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let net = Network::default_network()?;
    let port = Port::builder("/example/reader").network(&net).open_blocking()?;
    println!("listening on {}", port.contact().uri());
    while let Some(m) = port.read_blocking(None)? {
        println!("{} from {}", m.bottle()?.to_text(), m.from);
    }
    Ok(())
}
