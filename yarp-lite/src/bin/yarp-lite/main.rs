//! `yarp-lite`: the command line, modelled on `yarp` and `yarpserver`.

use std::io::BufRead;
use std::net::SocketAddr;
use std::time::{Duration, Instant};

mod bench;

use anyhow::{anyhow, bail, Context, Result};
use clap::{Parser, Subcommand};
use yarp_lite::name::{NameClient, NameServer, NameServerConfig};
use yarp_lite::port::{self, InputPolicy};
use yarp_lite::{Bottle, Carrier, Network, Port, RpcClient};

/// yarp-lite: a YARP-compatible middleware.
///
/// Ports find each other through a name server, located as YARP does: the file `yarp.conf`
/// in $YARP_CONFIG_HOME (else $XDG_CONFIG_HOME/yarp, else ~/.config/yarp) holding
/// `host port`. Start one with `yarp-lite server` (it writes that file), then for example:
///
///   yarp-lite read /r            # terminal 1: print what arrives on /r
///   yarp-lite write /w /r        # terminal 2: each line typed is sent to /r
///
/// Real YARP tools (`yarp read`, `yarp connect`, `yarp rpc`, `yarp name list`) work with these
/// ports and this name server, and yarp-lite tools work with real YARP ports.
#[derive(Parser, Debug)]
#[command(name = "yarp-lite", version, verbatim_doc_comment)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Run a name server (like `yarpserver`).
    ///
    /// Writes its address into yarp.conf unless --read is given, so that every tool started
    /// afterwards finds it.
    Server {
        /// Address to listen on and to register as /root.
        #[arg(long, default_value = "127.0.0.1")]
        ip: String,
        /// TCP port.
        #[arg(long, default_value_t = 10000)]
        socket: u16,
        /// Use yarp.conf as it is (do not rewrite it); --ip/--socket default to its values.
        #[arg(long)]
        read: bool,
        /// Rewrite yarp.conf (the default unless --read).
        #[arg(long)]
        write: bool,
    },
    /// Query or edit the name server: list, query, register, unregister, clean, set, get, check.
    Name {
        #[command(subcommand)]
        cmd: NameCmd,
    },
    /// Print every message arriving on a new port (like `yarp read /r [/src]`).
    Read {
        /// The port to open.
        port: String,
        /// Optionally, a port to connect from.
        source: Option<String>,
        /// Print the envelope (timestamp) before each message.
        #[arg(long)]
        envelope: bool,
        /// Exit after this many messages.
        #[arg(long)]
        count: Option<u64>,
        /// Carrier for the connection from `source`.
        #[arg(long, default_value = "tcp")]
        carrier: String,
    },
    /// Send each line of standard input as a Bottle (like `yarp write /w [/dest]`).
    Write {
        /// The port to open.
        port: String,
        /// Ports to connect to.
        destinations: Vec<String>,
        /// Carrier for the connections.
        #[arg(long, default_value = "tcp")]
        carrier: String,
    },
    /// Connect two ports (like `yarp connect /from /to [carrier]`).
    Connect {
        /// Source port (the one that will send).
        from: String,
        /// Destination port.
        to: String,
        /// Carrier: tcp, fast_tcp, udp, text, text_ack, or shm (yarp-lite's own shared-memory
        /// carrier between ports on one host; real YARP ports refuse it).
        carrier: Option<String>,
    },
    /// Disconnect two ports (like `yarp disconnect /from /to`).
    Disconnect {
        /// Source port.
        from: String,
        /// Destination port.
        to: String,
    },
    /// Send each line of standard input as a request and print the reply (like `yarp rpc`).
    Rpc {
        /// The port to talk to.
        target: String,
        /// Reply timeout in seconds.
        #[arg(long, default_value_t = 5.0)]
        timeout: f64,
    },
    /// Check that a port answers, and how fast (admin `[ver]` round trip).
    Ping {
        /// The port.
        port: String,
        /// Number of round trips.
        #[arg(long, default_value_t = 1)]
        count: u32,
    },
    /// Measure speed on loopback: rpc, stream or pingpong.
    ///
    /// Starts its own name server on 127.0.0.1, so nothing else needs to run. Prints the
    /// median and 99th-percentile latency or the rate, beside a raw-TCP baseline measured in
    /// the same run.
    Bench {
        /// rpc | stream | pingpong
        mode: String,
        /// Number of float64 values per message (or blob bytes with --blob).
        #[arg(long, default_value_t = 23)]
        size: usize,
        /// Send a blob of --size bytes instead of float64 values.
        #[arg(long)]
        blob: bool,
        /// Carrier for stream and pingpong (tcp, fast_tcp, udp, text, text_ack, shm).
        #[arg(long, default_value = "tcp")]
        carrier: String,
        /// Messages to measure.
        #[arg(long)]
        count: Option<usize>,
        /// Microseconds that blocking reads and RPC calls look (yielding) for their message
        /// before sleeping; 0 compares with plain sleeping.
        #[arg(long, default_value_t = 100)]
        read_poll_us: u64,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand, Debug)]
enum NameCmd {
    /// List registrations (optionally under a prefix).
    List { prefix: Option<String> },
    /// Show where a port is.
    Query { port: String },
    /// Register a name: `register /name [carrier host port]`.
    Register { port: String, carrier: Option<String>, host: Option<String>, number: Option<u16> },
    /// Remove a registration.
    Unregister { port: String },
    /// Remove registrations whose port no longer answers (crashed processes).
    Clean,
    /// Set a property: `set /port key values...`.
    Set { port: String, key: String, values: Vec<String> },
    /// Get a property.
    Get { port: String, key: String },
    /// Check a property value.
    Check { port: String, key: String, value: String },
}

fn main() {
    let filter = tracing_subscriber::EnvFilter::try_from_env("YARP_LITE_LOG").unwrap_or_else(|_| "warn".into());
    tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).init();
    let cli = Cli::parse();
    if let Err(e) = run(cli) {
        eprintln!("yarp-lite: {e:#}");
        std::process::exit(1);
    }
}

fn carrier(s: &str) -> Result<Carrier> {
    let c = Carrier::from_name(s)
        .ok_or_else(|| anyhow!("unknown carrier {s:?} (try tcp, fast_tcp, udp, text, text_ack, shm)"))?;
    if !c.can_send() {
        bail!("carrier {s} is not supported by yarp-lite yet (use tcp, fast_tcp, udp, text, text_ack or shm)");
    }
    Ok(c)
}

fn net() -> Result<Network> {
    Network::default_network().context("cannot find the name server")
}

fn run(cli: Cli) -> Result<()> {
    let rt = yarp_lite::runtime::handle();
    match cli.cmd {
        Cmd::Server { ip, socket, read, write: _ } => {
            let (ip, socket) = if read {
                match NameServerConfig::load() {
                    Ok(c) => (c.host, c.port),
                    Err(_) => (ip, socket),
                }
            } else {
                (ip, socket)
            };
            let addr: SocketAddr =
                format!("{ip}:{socket}").parse().with_context(|| format!("bad address {ip}:{socket}"))?;
            let ns = rt
                .block_on(NameServer::start(addr, Some(ip.clone())))
                .with_context(|| format!("cannot listen on {addr}"))?;
            if !read {
                let path = NameServerConfig { host: ip.clone(), port: ns.addr().port(), mode: "yarp".into() }.save()?;
                eprintln!("yarp-lite: wrote {}", path.display());
            }
            println!("yarp-lite name server running at tcp://{}:{}/", ip, ns.addr().port());
            loop {
                std::thread::sleep(Duration::from_secs(3600));
            }
        }
        Cmd::Name { cmd } => name_cmd(cmd),
        Cmd::Read { port: name, source, envelope, count, carrier: car } => {
            let net = net()?;
            let p = Port::builder(&name).network(&net).input(InputPolicy::Fifo(10_000)).open_blocking()?;
            if let Some(src) = source {
                let msg = rt.block_on(port::connect(&net, &src, &name, Some(carrier(&car)?)))?;
                eprintln!("yarp-lite: {msg}");
            }
            eprintln!("yarp-lite: port {name} active at {}", p.contact().uri());
            let mut n = 0;
            loop {
                let Some(m) = p.read_blocking(None)? else {
                    continue;
                };
                let text = match m.bottle() {
                    Ok(b) => b.to_text(),
                    Err(e) => format!("(undecodable message: {e})"),
                };
                if envelope {
                    println!("{} {text}", m.envelope().unwrap_or(""));
                } else {
                    println!("{text}");
                }
                n += 1;
                if count.is_some_and(|c| n >= c) {
                    return Ok(());
                }
            }
        }
        Cmd::Write { port: name, destinations, carrier: car } => {
            let net = net()?;
            let car = carrier(&car)?;
            let p = Port::builder(&name).network(&net).open_blocking()?;
            for d in &destinations {
                p.connect_to_blocking(d, car).with_context(|| format!("cannot connect {name} to {d}"))?;
            }
            let stdin = std::io::stdin();
            let mut pending = String::new();
            for line in stdin.lock().lines() {
                let line = line?;
                pending.push_str(&line);
                if !Bottle::text_is_complete(&pending) {
                    pending.push('\n');
                    continue;
                }
                match Bottle::from_text(&pending) {
                    Ok(b) => p.write(&b)?,
                    Err(e) => eprintln!("yarp-lite: not sent: {e}"),
                }
                pending.clear();
            }
            // Let queued messages reach the readers before the port closes.
            let t0 = Instant::now();
            while t0.elapsed() < Duration::from_millis(300) {
                std::thread::sleep(Duration::from_millis(20));
            }
            Ok(())
        }
        Cmd::Connect { from, to, carrier: car } => {
            let net = net()?;
            let car = car.as_deref().map(carrier).transpose()?;
            let msg = rt.block_on(port::connect(&net, &from, &to, car))?;
            println!("Success: {msg}");
            Ok(())
        }
        Cmd::Disconnect { from, to } => {
            let net = net()?;
            let msg = rt.block_on(port::disconnect(&net, &from, &to))?;
            println!("Success: {msg}");
            Ok(())
        }
        Cmd::Rpc { target, timeout } => {
            let net = net()?;
            let mut c = RpcClient::connect(&net, &target)?;
            c.set_timeout(Duration::from_secs_f64(timeout));
            for line in std::io::stdin().lock().lines() {
                let line = line?;
                if line.trim().is_empty() {
                    continue;
                }
                let req = Bottle::from_text(&line)?;
                match c.call(&req) {
                    Ok(r) => println!("Response: {}", r.to_text()),
                    Err(e) => eprintln!("yarp-lite: {e}"),
                }
            }
            Ok(())
        }
        Cmd::Ping { port: name, count } => {
            let net = net()?;
            let c = net.client().unwrap().query(&name)?.ok_or_else(|| anyhow!("no port named {name} is registered"))?;
            println!("{name} is registered at {}", c.uri());
            for _ in 0..count {
                let t = Instant::now();
                let r = rt.block_on(port::admin_request(&net, &name, &Bottle::new().with(yarp_lite::vocab("ver"))))?;
                println!("{name} answered {} in {:.3} ms", r.to_text(), t.elapsed().as_secs_f64() * 1e3);
            }
            Ok(())
        }
        Cmd::Bench { mode, size, blob, carrier: car, count, read_poll_us, json } => {
            let mode = match mode.as_str() {
                "rpc" => bench::Mode::Rpc,
                "stream" => bench::Mode::Stream,
                "pingpong" => bench::Mode::PingPong,
                m => bail!("unknown bench mode {m:?}: use rpc, stream or pingpong"),
            };
            let default_count = match (mode, blob && size >= 1 << 16) {
                (_, true) => 2000,
                (bench::Mode::Stream, false) => 200_000,
                _ => 20_000,
            };
            let p = bench::Params {
                mode,
                size,
                blob,
                carrier: carrier(&car)?,
                count: count.unwrap_or(default_count),
                read_poll: Duration::from_micros(read_poll_us),
            };
            let r = bench::run(&p)?;
            if json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                println!("{} over {}: {} messages of {} bytes", r.mode, r.carrier, r.count, r.message_bytes);
                if r.p50_us > 0.0 {
                    println!("  latency p50 {:.1} us, p99 {:.1} us", r.p50_us, r.p99_us);
                }
                println!("  {:.0} msg/s, {:.3} GB/s, {} dropped", r.msgs_per_s, r.bytes_per_s / 1e9, r.dropped);
                if r.baseline_p50_us > 0.0 {
                    println!("  baseline ({}): p50 {:.1} us", r.baseline, r.baseline_p50_us);
                }
                if r.baseline_msgs_per_s > 0.0 {
                    println!("  baseline ({}): {:.0} msg/s", r.baseline, r.baseline_msgs_per_s);
                }
            }
            Ok(())
        }
    }
}

fn name_cmd(cmd: NameCmd) -> Result<()> {
    let nc = NameClient::from_config()?;
    match cmd {
        NameCmd::List { prefix } => {
            let r = nc.raw(&match prefix {
                Some(p) => format!("list {p}"),
                None => "list".into(),
            })?;
            print!("{}", r.replace("\r\n", "\n"));
        }
        NameCmd::Query { port } => match nc.query(&port)? {
            Some(c) => println!("registration name {} ip {} port {} type {}", c.name, c.host, c.port, c.carrier),
            None => bail!("no port named {port} is registered"),
        },
        NameCmd::Register { port, carrier, host, number } => {
            let c = nc.register(&port, carrier.as_deref(), host.as_deref(), number)?;
            println!("registration name {} ip {} port {} type {}", c.name, c.host, c.port, c.carrier);
        }
        NameCmd::Unregister { port } => {
            nc.unregister(&port)?;
            println!("Unregistered name.");
        }
        NameCmd::Clean => {
            let removed = nc.clean()?;
            for r in &removed {
                println!("Removed stale registration {r}");
            }
            println!("{} stale registration(s) removed.", removed.len());
        }
        NameCmd::Set { port, key, values } => {
            let r = nc.raw(&format!("set {port} {key} {}", values.join(" ")))?;
            print!("{}", r.replace("\r\n", "\n"));
        }
        NameCmd::Get { port, key } => {
            let r = nc.raw(&format!("get {port} {key}"))?;
            print!("{}", r.replace("\r\n", "\n"));
        }
        NameCmd::Check { port, key, value } => {
            let r = nc.raw(&format!("check {port} {key} {value}"))?;
            print!("{}", r.replace("\r\n", "\n"));
        }
    }
    Ok(())
}
