//! What a port is opened with: its input policy and its [`PortOptions`].

use std::net::SocketAddr;
use std::time::Duration;

pub use crate::transport::output::OutputPolicy;
use crate::transport::ring;

/// What a reading port keeps when messages arrive faster than they are read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InputPolicy {
    /// Keep only the newest message (what a controller wants from a state stream).
    Latest,
    /// Keep up to this many, dropping the oldest when full (drops are counted).
    Fifo(usize),
    /// Keep up to this many and stop reading the sockets when full, so that writers feel
    /// back-pressure: nothing is dropped here.
    Lossless(usize),
}

/// Options of a port.
#[derive(Clone, Debug)]
pub struct PortOptions {
    /// Input queue policy.
    pub input: InputPolicy,
    /// Output queue policy.
    pub output: OutputPolicy,
    /// Largest message accepted from the network, in bytes.
    pub max_message: usize,
    /// Longest text line accepted from the network, in bytes (default 1 MiB): a text-carrier
    /// Bottle with all its continuation lines, the text handshake, admin commands. Enforced as
    /// the bytes arrive, so a peer that never ends its line costs at most this much memory.
    pub max_text: usize,
    /// Connections accepted at once (default 1024), handshakes in progress included; past
    /// it a connection is refused with a text line saying why, which a yarp-lite sender
    /// reports as [`PortError::Refused`].
    pub max_connections: usize,
    /// udp inputs kept at once (default 64). A udp input is never ended for being idle (a
    /// real `remote_controlboard` sends its `[add]` once; a paused simulation sends nothing
    /// for a while); past this bound the longest-idle one is evicted for the new one.
    pub max_udp_inputs: usize,
    /// Local address to listen on (default all interfaces, any free TCP port).
    pub listen: SocketAddr,
    /// How long [`Port::read_blocking`] keeps looking at an empty queue, yielding the CPU
    /// between looks, before it sleeps (default 100 µs; zero sleeps at once). The library's
    /// I/O thread that receives the message is usually woken on the reader's CPU; a
    /// yielding reader lets it run there and finds the message without being woken from
    /// another CPU, which costs tens of microseconds on a VM whose idle CPUs halt (ping-pong
    /// here: 23-31 µs instead of 80-110 µs). The price is at most this much CPU per read
    /// that has to wait. Threads under a real-time policy (`SCHED_FIFO`, `SCHED_RR`) never
    /// poll: their yield would keep the I/O thread off their CPU.
    pub read_poll: Duration,
    /// Bytes of the shared-memory ring of each `shm` output connection at first (default
    /// 1 MiB, reserved in memory when the connection opens; kept within 64 KiB..=1 GiB). A
    /// message larger than the ring waits while the connection is renewed with a ring that
    /// holds four of it; one larger than 1 GiB is dropped and counted. Set it to a few times
    /// the largest message to skip the renewal.
    pub shm_ring: usize,
    /// Serve each `tcp` / `fast_tcp` input connection on a thread of its own, with blocking
    /// reads that look for the next message (yielding) for `read_poll` first, instead of on
    /// the library's I/O runtime (default false). For RPC servers whose requests are
    /// latency-critical and whose handlers compute (a lockstep simulation's step): a request
    /// then needs no wake-up of a runtime thread (~20 µs a request here), and a request
    /// filter ([`crate::Port::set_request_filter`]) may compute without holding one. A thread per
    /// connection: for ports with few peers.
    pub input_threads: bool,
}

impl Default for PortOptions {
    fn default() -> Self {
        PortOptions {
            input: InputPolicy::Fifo(100),
            output: OutputPolicy::non_blocking(64),
            max_message: 64 << 20,
            max_text: 1 << 20,
            max_connections: 1024,
            max_udp_inputs: 64,
            listen: "0.0.0.0:0".parse().unwrap(),
            read_poll: Duration::from_micros(100),
            shm_ring: ring::DEFAULT_RING,
            input_threads: false,
        }
    }
}
