//! A private name server and port helpers for the loopback tests.

use std::time::{Duration, Instant};

use yarp_lite::name::NameServer;
use yarp_lite::{Network, Port, PortOptions};

/// A name server of the test's own on 127.0.0.1, and a network that uses it.
pub fn server() -> (NameServer, Network) {
    let ns = yarp_lite::runtime::handle().block_on(NameServer::start("127.0.0.1:0".parse().unwrap(), None)).unwrap();
    let net = Network::with_name_server(ns.addr());
    (ns, net)
}

/// Opens a port or fails the test.
pub fn open(net: &Network, name: &str, opts: PortOptions) -> Port {
    Port::builder(name).network(net).options(opts).open_blocking().unwrap()
}

/// Waits for `f` to hold, failing the test after 10 s.
pub fn wait_until(what: &str, f: impl Fn() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(t0.elapsed() < Duration::from_secs(10), "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Descriptors this process has open (sockets included).
pub fn open_fds() -> usize {
    std::fs::read_dir("/proc/self/fd").map(|d| d.count()).unwrap_or(0)
}

/// Tasks alive on the library's runtime.
pub fn alive_tasks() -> usize {
    yarp_lite::runtime::handle().metrics().num_alive_tasks()
}
