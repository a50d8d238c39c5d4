//! Loopback benchmarks behind `yarp-lite bench`: RPC round trips, acked streaming and
//! port ping-pong, each beside a raw-TCP baseline measured in the same run.
//!
//! Each benchmark starts its own name server on 127.0.0.1 so it needs nothing else running.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use yarp_lite::name::NameServer;
use yarp_lite::port::{InputPolicy, Network, OutputPolicy, Port, PortError, PortOptions};
use yarp_lite::wire::Carrier;
use yarp_lite::{Bottle, RpcClient, Value};

/// What to measure.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// `RpcClient` → `RpcServer` echo round trips.
    Rpc,
    /// One-way streaming, writer → reader, lossless.
    Stream,
    /// Port ping-pong: A writes to B, B writes back to A.
    PingPong,
}

impl Mode {
    /// The mode's name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Rpc => "rpc",
            Mode::Stream => "stream",
            Mode::PingPong => "pingpong",
        }
    }
}

/// Benchmark parameters.
#[derive(Clone, Debug)]
pub struct Params {
    /// Mode.
    pub mode: Mode,
    /// Number of float64 values in each message, or blob bytes if `blob`.
    pub size: usize,
    /// Send one blob of `size` bytes instead of `size` float64 values.
    pub blob: bool,
    /// Carrier for stream and ping-pong.
    pub carrier: Carrier,
    /// Messages measured (after warm-up).
    pub count: usize,
    /// How long blocking reads and RPC calls look (yielding) for their message before they
    /// sleep (`PortOptions::read_poll`, `RpcClient::set_reply_poll`); zero to compare without.
    pub read_poll: Duration,
}

/// Results.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Report {
    /// Mode name.
    pub mode: &'static str,
    /// Carrier name.
    pub carrier: &'static str,
    /// Message size parameter.
    pub size: usize,
    /// Encoded Bottle size in bytes.
    pub message_bytes: usize,
    /// Messages measured.
    pub count: usize,
    /// Median latency (round trip for rpc/pingpong), µs; 0 for stream.
    pub p50_us: f64,
    /// 99th percentile latency, µs.
    pub p99_us: f64,
    /// Messages per second.
    pub msgs_per_s: f64,
    /// Payload bytes per second.
    pub bytes_per_s: f64,
    /// Messages lost (must be 0).
    pub dropped: u64,
    /// Raw-TCP baseline in the same run: median round trip (rpc/pingpong) in µs.
    pub baseline_p50_us: f64,
    /// Raw-TCP baseline: one-way messages per second (stream).
    pub baseline_msgs_per_s: f64,
    /// What the baseline is.
    pub baseline: &'static str,
}

fn message(p: &Params) -> Bottle {
    if p.blob {
        Bottle::new().with(Value::Blob((0..p.size).map(|i| i as u8).collect()))
    } else {
        (0..p.size).map(|i| Value::Float64(i as f64 * 0.5)).collect()
    }
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// Runs one benchmark.
pub fn run(p: &Params) -> Result<Report, PortError> {
    let ns = yarp_lite::runtime::handle()
        .block_on(NameServer::start("127.0.0.1:0".parse().unwrap(), None))
        .map_err(|e| PortError::Io { context: "bench name server".into(), source: e })?;
    let net = Network::with_name_server(ns.addr());
    let msg = message(p).encode();
    let tag = std::process::id();
    match p.mode {
        Mode::Rpc => bench_rpc(&net, p, &msg, tag),
        Mode::Stream => bench_stream(&net, p, &msg, tag),
        Mode::PingPong => bench_pingpong(&net, p, &msg, tag),
    }
}

fn report(p: &Params, msg: &[u8], mut lat: Vec<f64>, total: Duration, dropped: u64) -> Report {
    lat.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let rate = p.count as f64 / total.as_secs_f64();
    Report {
        mode: p.mode.name(),
        carrier: p.carrier.name(),
        size: p.size,
        message_bytes: msg.len(),
        count: p.count,
        p50_us: percentile(&lat, 0.5),
        p99_us: percentile(&lat, 0.99),
        msgs_per_s: rate,
        bytes_per_s: rate * msg.len() as f64,
        dropped,
        baseline_p50_us: 0.0,
        baseline_msgs_per_s: 0.0,
        baseline: "",
    }
}

fn bench_rpc(net: &Network, p: &Params, msg: &[u8], tag: u32) -> Result<Report, PortError> {
    let name = format!("/bench{tag}/rpc");
    let server = Port::builder(&name).network(net).rpc_server_blocking()?;
    server.port().set_request_handler(|req, out| out.extend_from_slice(req));
    let mut client = RpcClient::connect(net, &name)?;
    client.set_reply_poll(p.read_poll);
    let mut rep = Vec::with_capacity(msg.len());
    for _ in 0..p.count.min(2000) {
        client.call_encoded(msg, &mut rep)?;
    }
    let mut lat = Vec::with_capacity(p.count);
    let t0 = Instant::now();
    for _ in 0..p.count {
        let t = Instant::now();
        client.call_encoded(msg, &mut rep)?;
        lat.push(t.elapsed().as_secs_f64() * 1e6);
    }
    let total = t0.elapsed();
    if rep != msg {
        return Err(PortError::Protocol("echo mismatch".into()));
    }
    let mut r = report(p, msg, lat, total, 0);
    // Baseline: the same request bytes (index + command + Bottle) bounced over raw TCP.
    let mut framed = Vec::new();
    yarp_lite::wire::encode_message(&yarp_lite::wire::Command::Data { reply: true, envelope: None }, msg, &mut framed);
    r.baseline_p50_us = raw_pingpong(framed.len(), msg.len() + 8, p.count)?;
    r.baseline = "raw loopback TCP ping-pong of the same request and reply bytes";
    Ok(r)
}

/// Median round trip of `req` bytes out and `rep` bytes back over a plain TCP socket.
fn raw_pingpong(req: usize, rep: usize, count: usize) -> Result<f64, PortError> {
    let io = |e| PortError::Io { context: "baseline".into(), source: e };
    let l = TcpListener::bind("127.0.0.1:0").map_err(io)?;
    let addr = l.local_addr().map_err(io)?;
    let h = std::thread::spawn(move || -> std::io::Result<()> {
        let (mut s, _) = l.accept()?;
        s.set_nodelay(true)?;
        let mut a = vec![0u8; req];
        let b = vec![1u8; rep];
        while s.read_exact(&mut a).is_ok() {
            s.write_all(&b)?;
        }
        Ok(())
    });
    let mut s = TcpStream::connect(addr).map_err(io)?;
    s.set_nodelay(true).map_err(io)?;
    let a = vec![0u8; req];
    let mut b = vec![0u8; rep];
    let mut lat = Vec::with_capacity(count);
    for i in 0..count + count.min(2000) {
        let t = Instant::now();
        s.write_all(&a).map_err(io)?;
        s.read_exact(&mut b).map_err(io)?;
        if i >= count.min(2000) {
            lat.push(t.elapsed().as_secs_f64() * 1e6);
        }
    }
    drop(s);
    let _ = h.join();
    lat.sort_by(|a, b| a.partial_cmp(b).unwrap());
    Ok(percentile(&lat, 0.5))
}

/// One-way rate of fixed-size frames over a plain TCP socket, with one 8-byte ack back per
/// message read by a second thread (the same work an acked carrier does).
fn raw_stream(frame: usize, count: usize, acks: bool) -> Result<f64, PortError> {
    let io = |e| PortError::Io { context: "baseline".into(), source: e };
    let l = TcpListener::bind("127.0.0.1:0").map_err(io)?;
    let addr: SocketAddr = l.local_addr().map_err(io)?;
    let h = std::thread::spawn(move || -> std::io::Result<()> {
        let (mut s, _) = l.accept()?;
        s.set_nodelay(true)?;
        let mut buf = vec![0u8; frame.max(1 << 16)];
        let mut got = 0usize;
        let mut ackbuf = Vec::new();
        while got < frame * count {
            let n = s.read(&mut buf)?;
            if n == 0 {
                break;
            }
            let before = got / frame;
            got += n;
            if acks {
                ackbuf.clear();
                for _ in before..got / frame {
                    ackbuf.extend_from_slice(&yarp_lite::wire::ACK);
                }
                s.write_all(&ackbuf)?;
            }
        }
        Ok(())
    });
    let s = TcpStream::connect(addr).map_err(io)?;
    s.set_nodelay(true).map_err(io)?;
    let mut rd = s.try_clone().map_err(io)?;
    let drain = std::thread::spawn(move || {
        let mut b = [0u8; 65536];
        while let Ok(n) = rd.read(&mut b) {
            if n == 0 {
                break;
            }
        }
    });
    let mut w = s;
    let batch = (65536 / frame.max(1)).max(1);
    let chunk = vec![7u8; frame * batch];
    let t0 = Instant::now();
    let mut sent = 0;
    while sent < count {
        let k = batch.min(count - sent);
        w.write_all(&chunk[..k * frame]).map_err(io)?;
        sent += k;
    }
    let _ = h.join();
    let dt = t0.elapsed();
    let _ = w.shutdown(std::net::Shutdown::Both);
    let _ = drain.join();
    Ok(count as f64 / dt.as_secs_f64())
}

fn bench_stream(net: &Network, p: &Params, msg: &[u8], tag: u32) -> Result<Report, PortError> {
    let wname = format!("/bench{tag}/out");
    let rname = format!("/bench{tag}/in");
    // Queues sized by bytes (16 MiB each way, at most 4096 messages): what a real
    // application would configure, and what keeps large-message runs in reused buffers.
    let depth = ((16usize << 20) / msg.len().max(1)).clamp(4, 4096);
    let wopts = PortOptions {
        output: OutputPolicy { capacity: depth, max_wait: Duration::from_secs(5) },
        ..Default::default()
    };
    let ropts = PortOptions { input: InputPolicy::Lossless(depth), read_poll: p.read_poll, ..Default::default() };
    let w = Port::builder(&wname).network(net).options(wopts).open_blocking()?;
    let r = Port::builder(&rname).network(net).options(ropts).open_blocking()?;
    w.connect_to_blocking(&rname, p.carrier)?;
    let warm = p.count.min(1000);
    let total_msgs = warm + p.count;
    let reader = {
        let r = r.clone();
        std::thread::spawn(move || -> Result<(Instant, Instant, usize), PortError> {
            let mut n = 0usize;
            let mut t_first = Instant::now();
            let mut t_last = t_first;
            // Lossy carriers (udp) may never deliver everything: stop after 1 s of silence.
            let mut wait = Duration::from_secs(10);
            while n < total_msgs {
                match r.read_blocking(Some(wait))? {
                    Some(_) => {
                        n += 1;
                        t_last = Instant::now();
                        wait = Duration::from_secs(1);
                        if n == warm {
                            t_first = t_last;
                        }
                    }
                    None => break,
                }
            }
            Ok((t_first, t_last, n))
        })
    };
    for _ in 0..total_msgs {
        w.write_encoded(msg, None)?;
    }
    let (t_first, t_last, n) = reader.join().map_err(|_| PortError::Protocol("reader panicked".into()))??;
    let dropped = w.stats().output_dropped + r.stats().input_dropped + (total_msgs - n) as u64;
    // The rate is of what arrived after warm-up.
    let delivered = Params { count: n.saturating_sub(warm).max(1), ..p.clone() };
    let mut rep = report(&delivered, msg, Vec::new(), t_last - t_first, dropped);
    let frame = yarp_lite::wire::INDEX_LEN + 8 + msg.len();
    rep.baseline_msgs_per_s = raw_stream(frame, p.count, p.carrier.acks())?;
    rep.baseline =
        "raw loopback TCP bandwidth for the same framed bytes (plus one 8-byte ack per message if the carrier acks), no per-message work";
    Ok(rep)
}

fn bench_pingpong(net: &Network, p: &Params, msg: &[u8], tag: u32) -> Result<Report, PortError> {
    let opts = || PortOptions { read_poll: p.read_poll, ..Default::default() };
    let a_out = Port::builder(&format!("/bench{tag}/a:o")).network(net).options(opts()).open_blocking()?;
    let a_in = Port::builder(&format!("/bench{tag}/a:i")).network(net).options(opts()).open_blocking()?;
    let b_out = Port::builder(&format!("/bench{tag}/b:o")).network(net).options(opts()).open_blocking()?;
    let b_in = Port::builder(&format!("/bench{tag}/b:i")).network(net).options(opts()).open_blocking()?;
    a_out.connect_to_blocking(b_in.name(), p.carrier)?;
    b_out.connect_to_blocking(a_in.name(), p.carrier)?;
    let stop = Arc::new(AtomicBool::new(false));
    let ponger = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            while !stop.load(Ordering::Relaxed) {
                if let Ok(Some(m)) = b_in.read_blocking(Some(Duration::from_millis(100))) {
                    if b_out.write_encoded(m.data(), None).is_err() {
                        return;
                    }
                }
            }
        })
    };
    let warm = p.count.min(1000);
    let mut lat = Vec::with_capacity(p.count);
    let t0 = Instant::now();
    let mut t_meas = t0;
    for i in 0..warm + p.count {
        if i == warm {
            t_meas = Instant::now();
        }
        let t = Instant::now();
        a_out.write_encoded(msg, None)?;
        match a_in.read_blocking(Some(Duration::from_secs(5)))? {
            Some(_) => {}
            None => return Err(PortError::Timeout("ping-pong", Duration::from_secs(5))),
        }
        if i >= warm {
            lat.push(t.elapsed().as_secs_f64() * 1e6);
        }
    }
    let total = t_meas.elapsed();
    stop.store(true, Ordering::SeqCst);
    let _ = ponger.join();
    let mut r = report(p, msg, lat, total, 0);
    let frame = yarp_lite::wire::INDEX_LEN + 8 + msg.len();
    r.baseline_p50_us = raw_pingpong(frame, frame, p.count)?;
    r.baseline = "raw loopback TCP ping-pong of the same framed bytes";
    Ok(r)
}
