//! State streaming at 1 kHz to 4 clients: the latency from the end of a simulation step to a
//! client's read of that tick's `stateExt`, beside the same run's raw-TCP one-way latency
//! for messages of the same size (`cargo bench -p devices --bench state_stream`; plain
//! harness, prints one table row per case; `-- --seconds S` to change the duration).
//!
//! The device is a fake simulation whose step records when it ended; the host runs it in real
//! time (1 kHz) and publishes every part after each step, as for the simulator. Each client
//! is a `RemoteControlBoard` on its own thread, reading the newest state as soon as it
//! arrives. The baseline writes the same number of bytes on 4 plain TCP sockets from one
//! thread at 1 kHz, each read by its own thread.

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use devices::fake::{FakeMotionControl, FakeParams};
use devices::interfaces::*;
use devices::nwc::{RemoteControlBoard, RemoteParams};
use devices::nws::{ClockMode, Host, HostConfig, PartSpec, SafetyConfig};
use devices::Device;
use yarp_lite::name::NameServer;
use yarp_lite::Network;

const CLIENTS: usize = 4;
const AXES: usize = 6;

/// A fake simulation that notes when each step ended.
struct Timed {
    inner: FakeMotionControl,
    ends: Arc<Mutex<Vec<Instant>>>,
}

impl Simulation for Timed {
    fn step(&mut self) -> devices::Result<()> {
        self.inner.advance(0.001);
        let mut e = self.ends.lock().unwrap();
        e.push(Instant::now());
        Ok(())
    }
    fn time(&self) -> f64 {
        Simulation::time(&self.inner)
    }
    fn step_size(&self) -> f64 {
        0.001
    }
    fn ticks(&self) -> u64 {
        Simulation::ticks(&self.inner)
    }
    fn reset(&mut self) -> devices::Result<()> {
        Simulation::reset(&mut self.inner)
    }
    fn apply_external_wrench(&mut self, l: &str, w: [f64; 6], d: f64) -> devices::Result<()> {
        self.inner.apply_external_wrench(l, w, d)
    }
}

impl Device for Timed {
    fn driver(&self) -> &str {
        "timed"
    }
    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
    fn as_any_mut(&mut self) -> &mut dyn std::any::Any {
        self
    }
    fn axis_info(&self) -> Option<&dyn AxisInfo> {
        Some(&self.inner)
    }
    fn encoders(&self) -> Option<&dyn Encoders> {
        Some(&self.inner)
    }
    fn control_modes(&mut self) -> Option<&mut dyn ControlModes> {
        Some(&mut self.inner)
    }
    fn torque_control(&mut self) -> Option<&mut dyn TorqueControl> {
        Some(&mut self.inner)
    }
    fn simulation(&mut self) -> Option<&mut dyn Simulation> {
        Some(self)
    }
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

fn p99(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[(v.len() * 99 / 100).min(v.len() - 1)]
}

fn ours(seconds: f64) -> (f64, f64, usize) {
    let ns = yarp_lite::runtime::handle().block_on(NameServer::start("127.0.0.1:0".parse().unwrap(), None)).unwrap();
    let net = Network::with_name_server(ns.addr());
    let axes: Vec<String> = (0..AXES).map(|i| format!("j{i}")).collect();
    let ends = Arc::new(Mutex::new(Vec::with_capacity((seconds * 1000.0) as usize + 100)));
    let dev = Timed {
        inner: FakeMotionControl::new(FakeParams { axes: axes.clone(), ..Default::default() }).unwrap(),
        ends: ends.clone(),
    };
    let cfg = HostConfig {
        realtime: devices::realtime::RealtimeOptions::none(),
        robot: "bench".into(),
        parts: vec![PartSpec { name: "part".into(), axes }],
        clock: ClockMode::Realtime,
        clock_port: "/bench/clock".into(),
        period: 0.001,
        republish: 0.005,
        safety: SafetyConfig::default(),
        sensors: vec![],
    };
    let host = Host::start(&net, Box::new(dev), cfg).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let mut threads = Vec::new();
    for c in 0..CLIENTS {
        let (net, stop, ends) = (net.clone(), stop.clone(), ends.clone());
        threads.push(std::thread::spawn(move || {
            let b =
                RemoteControlBoard::connect(&net, RemoteParams::new("/bench/part", &format!("/client{c}"))).unwrap();
            let mut lat = Vec::new();
            let mut last = -1;
            let t0 = Instant::now();
            while !stop.load(Ordering::Relaxed) {
                let Ok(s) = b.wait_for_stamp(last + 1, Duration::from_millis(100)) else { continue };
                let now = Instant::now();
                // Skip the first half second (connections settling).
                if s.count > last && t0.elapsed() > Duration::from_millis(500) {
                    let e = ends.lock().unwrap();
                    // Tick k ended at ends[k-1] (tick 0 is the state before any step).
                    if s.count >= 1 && (s.count as usize) <= e.len() {
                        lat.push((now - e[s.count as usize - 1]).as_secs_f64() * 1e6);
                    }
                }
                last = s.count;
            }
            lat
        }));
    }
    std::thread::sleep(Duration::from_secs_f64(seconds));
    stop.store(true, Ordering::Relaxed);
    let mut all: Vec<f64> = threads.into_iter().flat_map(|t| t.join().unwrap()).collect();
    let late = host.status().late_ticks as usize;
    host.stop().unwrap();
    (median(&mut all.clone()), p99(&mut all), late)
}

fn raw(seconds: f64, bytes: usize) -> (f64, f64) {
    let l = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = l.local_addr().unwrap();
    let mut readers = Vec::new();
    let mut writers = Vec::new();
    for _ in 0..CLIENTS {
        let w = TcpStream::connect(addr).unwrap();
        w.set_nodelay(true).unwrap();
        let (r, _) = l.accept().unwrap();
        writers.push(w);
        readers.push(r);
    }
    let sent: Arc<Mutex<Vec<Instant>>> = Arc::new(Mutex::new(Vec::new()));
    let mut threads = Vec::new();
    for mut r in readers {
        let sent = sent.clone();
        threads.push(std::thread::spawn(move || {
            let mut buf = vec![0u8; bytes];
            let mut lat = Vec::new();
            loop {
                if r.read_exact(&mut buf).is_err() {
                    return lat;
                }
                let now = Instant::now();
                let k = u64::from_le_bytes(buf[..8].try_into().unwrap()) as usize;
                let t = sent.lock().unwrap()[k];
                lat.push((now - t).as_secs_f64() * 1e6);
            }
        }));
    }
    let mut msg = vec![0u8; bytes];
    let t0 = Instant::now();
    let mut k = 0u64;
    let mut next = t0;
    while t0.elapsed().as_secs_f64() < seconds {
        next += Duration::from_millis(1);
        while Instant::now() < next {
            std::hint::spin_loop();
        }
        msg[..8].copy_from_slice(&k.to_le_bytes());
        sent.lock().unwrap().push(Instant::now());
        for w in &mut writers {
            w.write_all(&msg).unwrap();
        }
        k += 1;
    }
    drop(writers);
    let mut all: Vec<f64> = threads.into_iter().flat_map(|t| t.join().unwrap()).skip(500).collect();
    (median(&mut all.clone()), p99(&mut all))
}

fn main() {
    let mut seconds = 5.0;
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--seconds") {
        seconds = args[i + 1].parse().expect("--seconds S");
    }
    // The stateExt of a 6-axis part is 8 + 9·(16 + 48) + 2·(16 + 24) = 664 bytes, plus framing.
    let bytes = 664 + 40;
    println!("| case ({CLIENTS} clients, 1 kHz, {seconds} s) | p50 µs | p99 µs | note |");
    println!("|---|---|---|---|");
    for round in 0..2 {
        let (rm, rp) = raw(seconds, bytes);
        println!("| raw TCP one-way, {bytes} B (round {round}) | {rm:.1} | {rp:.1} | baseline |");
        let (om, op, late) = ours(seconds);
        println!("| end of step → client read of stateExt (round {round}) | {om:.1} | {op:.1} | {:.2}× baseline p50; {late} late ticks |", om / rm);
    }
}
