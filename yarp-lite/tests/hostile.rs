//! Hostile peers and careless users: text that once panicked the parser, lines that never
//! end, RPC servers dropped with requests unread, a name server that stops answering.
//! Each test here failed on the code before it was written.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use proptest::prelude::*;
use yarp_lite::{wire, Bottle, Carrier, Network, Port, PortError, PortOptions, RpcClient};

mod common;
use common::net::{alive_tasks, open, open_fds, server, wait_until};

proptest! {
    #![proptest_config(ProptestConfig { cases: 3000, .. ProptestConfig::default() })]

    /// Any string, brackets and multi-byte characters included: a Bottle or a typed error.
    #[test]
    fn text_parser_takes_any_string(s in "[\\[\\](){}\"\\\\ a-z0-9.eE+\\-xé€😀\\n\\t,]{0,40}") {
        if let Ok(b) = Bottle::from_text(&s) {
            // What it printed parses again.
            let _ = Bottle::from_text(&b.to_text());
        }
    }

    /// Any Unicode at all.
    #[test]
    fn text_parser_takes_any_unicode(s in "\\PC{0,60}") {
        let _ = Bottle::from_text(&s);
    }

    /// Any bytes, as the line readers hand them over (lossy UTF-8).
    #[test]
    fn text_readers_take_any_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..200)) {
        let _ = Bottle::from_text(&String::from_utf8_lossy(&bytes));
        let mut r = wire::TextBottleReader::new(64);
        for n in 0..=bytes.len() {
            match r.next_bottle(&bytes[..n]) {
                Ok(Some((t, used))) => {
                    prop_assert!(used <= n);
                    // Lossy decoding turns a bad byte into a 3-byte U+FFFD.
                    prop_assert!(t.len() <= 3 * used);
                    let _ = Bottle::from_text(&t);
                    break;
                }
                Ok(None) => {}
                Err(_) => break,
            }
        }
    }

    /// Fed byte by byte, the incremental reader finds what the one-shot decoder finds.
    #[test]
    fn incremental_text_reader_agrees_with_one_shot(lines in proptest::collection::vec("[()a-z \"\\\\]{0,12}", 1..6)) {
        let mut bytes = Vec::new();
        for l in &lines {
            bytes.extend_from_slice(l.as_bytes());
            bytes.extend_from_slice(b"\r\n");
        }
        let whole = wire::decode_text_bottle(&bytes, 1 << 16);
        let mut r = wire::TextBottleReader::new(1 << 16);
        let mut got = Ok(None);
        for n in 0..=bytes.len() {
            got = r.next_bottle(&bytes[..n]);
            if !matches!(got, Ok(None)) {
                break;
            }
        }
        prop_assert_eq!(got, whole);
    }
}

/// The shortest time of a few runs of `f`, in seconds.
fn best_of(runs: usize, f: impl Fn()) -> f64 {
    (0..runs)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn text_parsing_time_grows_linearly_with_the_input() {
    // Inputs that a quadratic parser chokes on: one huge number-like token (strtod used to
    // try every shorter prefix), deep-ish lists, a long quoted string, many tokens.
    type Make = fn(usize) -> String;
    let cases: [(&str, Make); 5] = [
        ("one long float token", |n| format!("1.{}e", "5".repeat(n))),
        // Digits then many exponents: every shorter prefix fails only after the digits.
        ("a float token whose valid prefix is short", |n| format!("{}{}", "5".repeat(n / 2), "e5".repeat(n / 4))),
        ("a long string", |n| format!("\"{}\"", "ab".repeat(n / 2))),
        ("many numbers", |n| "1.5 ".repeat(n / 4)),
        ("nested lists", |n| "(1 (2 (3 (4 x)))) ".repeat(n / 18)),
    ];
    for (what, make) in cases {
        let small = make(100_000);
        let large = make(800_000);
        let t_small = best_of(5, || {
            let _ = Bottle::from_text(&small);
        });
        let t_large = best_of(5, || {
            let _ = Bottle::from_text(&large);
        });
        // 8x the input: 8x the time when linear, 64x when quadratic (the old strtod measured
        // 63x). Linear code measures 8-18x here: the large input no longer fits the caches.
        let ratio = t_large / t_small;
        eprintln!("{what}: 8x the input, {ratio:.1}x the time");
        assert!(ratio < 32.0, "{what}: 8x the input took {ratio:.1}x the time ({t_small:.4} s -> {t_large:.4} s)");
    }
}

#[test]
fn a_name_server_survives_text_that_used_to_panic_it() {
    let (ns, net) = server();
    for hostile in ["query [é", "query (a)é", "query {1}é", "[\u{10FFFF}", "query \"é\" [é"] {
        let mut s = TcpStream::connect(ns.addr()).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        s.write_all(format!("CONNACK /hostile\r\nd\r\n{hostile}\r\n").as_bytes()).unwrap();
        let mut got = Vec::new();
        let mut chunk = [0u8; 1024];
        // A welcome and an answer (or a clean close): never a connection left hanging.
        let t0 = Instant::now();
        while !String::from_utf8_lossy(&got).contains("<ACK>") && t0.elapsed() < Duration::from_secs(5) {
            match s.read(&mut chunk) {
                Ok(0) | Err(_) => break,
                Ok(n) => got.extend_from_slice(&chunk[..n]),
            }
        }
        let got = String::from_utf8_lossy(&got);
        assert!(got.starts_with("Welcome /hostile") && got.contains("<ACK>"), "{hostile:?}: no answer, got {got:?}");
    }
    // Still serving.
    let _p = open(&net, "/hostile/after", PortOptions::default());
    assert!(net.client().unwrap().query("/hostile/after").unwrap().is_some());
}

#[test]
fn a_text_line_that_never_ends_is_cut_off_at_the_text_limit() {
    let (_ns, net) = server();
    let p = Port::builder("/hostile/lines").network(&net).max_text(4096).open_blocking().unwrap();
    let addr = p.contact().addr().unwrap();
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    s.write_all(b"CONNACK /hostile/w\r\n").unwrap();
    let mut welcome = [0u8; 20];
    s.read_exact(&mut welcome[..19]).unwrap();
    wait_until("the input", || p.stats().inputs == 1);
    s.write_all(b"d\r\n").unwrap();
    // Far more than the limit, with no newline: the port must hang up, not keep it all.
    let junk = vec![b'a'; 1024];
    let mut sent = 0;
    let t0 = Instant::now();
    while sent < 4 << 20 && t0.elapsed() < Duration::from_secs(10) {
        match s.write(&junk) {
            Ok(n) => sent += n,
            Err(_) => break,
        }
    }
    assert!(sent < 4 << 20, "the port kept reading a line of {sent} bytes");
    wait_until("the input to go", || p.stats().inputs == 0);
    // The port goes on working.
    let w = open(&net, "/hostile/w2", PortOptions::default());
    w.connect_to_blocking("/hostile/lines", Carrier::Text).unwrap();
    w.write(&Bottle::from_text("still here").unwrap()).unwrap();
    let m = p.read_blocking(Some(Duration::from_secs(5))).unwrap().expect("a message");
    assert_eq!(m.bottle().unwrap().to_text(), "still here");
}

#[test]
fn an_rpc_server_dropped_with_a_request_unread_frees_everything_and_its_client_hears_at_once() {
    let (_ns, net) = server();
    // Warm-up: the runtime's and name server's own sockets and tasks.
    {
        let s = Port::builder("/hostile/rpc_warm").network(&net).rpc_server_blocking().unwrap();
        let mut c = RpcClient::connect(&net, "/hostile/rpc_warm").unwrap();
        s.serve(|b| b.clone());
        c.call(&Bottle::new().with(1)).unwrap();
    }
    std::thread::sleep(Duration::from_millis(200));
    let (fds0, tasks0) = (open_fds(), alive_tasks());
    for round in 0..30 {
        let name = format!("/hostile/rpc{round}");
        let server = Port::builder(&name).network(&net).rpc_server_blocking().unwrap();
        let mut client = RpcClient::connect(&net, &name).unwrap();
        client.set_timeout(Duration::from_secs(3));
        let call = std::thread::spawn(move || {
            let t = Instant::now();
            let r = client.call(&Bottle::from_text("are you there").unwrap());
            (r, t.elapsed())
        });
        wait_until("the request to queue", || server.port().stats().received == 1);
        drop(server); // never read
        let (r, took) = call.join().unwrap();
        assert!(matches!(r, Err(PortError::NoReply(_))), "round {round}: {r:?}");
        assert!(took < Duration::from_secs(1), "round {round}: the client waited {took:?} for a closed server");
    }
    // Every connection task ended and every socket closed.
    wait_until("tasks and sockets back to where they were", || alive_tasks() <= tasks0 && open_fds() <= fds0 + 2);
}

#[test]
fn closing_a_port_unregisters_it_and_reports_a_name_server_that_does_not_answer() {
    let (_ns, net) = server();
    let p = open(&net, "/hostile/close", PortOptions::default());
    yarp_lite::runtime::handle().block_on(async { p.close().await }).unwrap();
    assert!(p.is_closed());
    assert!(net.client().unwrap().query("/hostile/close").unwrap().is_none());
    assert!(matches!(p.write(&Bottle::new().with(1)), Err(PortError::Closed)));
    assert!(matches!(p.read_blocking(Some(Duration::from_millis(10))), Err(PortError::Closed)));
    // A second close does nothing.
    p.close_blocking().unwrap();

    let proxy = NameProxy::start(_ns.addr());
    let net2 = Network::with_name_server(proxy.addr);
    let q = open(&net2, "/hostile/close2", PortOptions::default());
    proxy.stall(true);
    let t = Instant::now();
    let r = q.close_blocking();
    assert!(matches!(r, Err(PortError::Name(_))), "{r:?}");
    assert!(q.is_closed(), "closed even though the name server was not told");
    assert!(t.elapsed() < Duration::from_secs(4), "bounded by the name client's timeout");
}

/// A name server in front of the real one that can be made to stop answering: it accepts
/// connections and then neither reads nor answers, as a hung or overloaded server does.
struct NameProxy {
    addr: SocketAddr,
    stalled: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
}

impl NameProxy {
    fn start(real: SocketAddr) -> NameProxy {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        l.set_nonblocking(true).unwrap();
        let addr = l.local_addr().unwrap();
        let stalled = Arc::new(AtomicBool::new(false));
        let stop = Arc::new(AtomicBool::new(false));
        let (st, sp) = (stalled.clone(), stop.clone());
        std::thread::spawn(move || {
            let held: Mutex<Vec<TcpStream>> = Mutex::new(Vec::new());
            while !sp.load(Ordering::Relaxed) {
                let Ok((c, _)) = l.accept() else {
                    std::thread::sleep(Duration::from_millis(2));
                    continue;
                };
                c.set_nonblocking(false).unwrap();
                if st.load(Ordering::Relaxed) {
                    held.lock().unwrap().push(c);
                    continue;
                }
                let Ok(up) = TcpStream::connect(real) else { continue };
                let (mut a, mut b) = (c.try_clone().unwrap(), up.try_clone().unwrap());
                std::thread::spawn(move || {
                    let _ = std::io::copy(&mut a, &mut b);
                    let _ = b.shutdown(std::net::Shutdown::Write);
                });
                let (mut a, mut b) = (up, c);
                std::thread::spawn(move || {
                    let _ = std::io::copy(&mut a, &mut b);
                    let _ = b.shutdown(std::net::Shutdown::Write);
                });
            }
        });
        NameProxy { addr, stalled, stop }
    }

    fn stall(&self, on: bool) {
        self.stalled.store(on, Ordering::Relaxed);
    }
}

impl Drop for NameProxy {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

#[test]
fn a_name_server_that_stops_answering_does_not_stall_other_ports_traffic() {
    let (ns, _) = server();
    let proxy = NameProxy::start(ns.addr());
    let net = Network::with_name_server(proxy.addr);
    let w = open(&net, "/hostile/stall/w", PortOptions::default());
    let r = open(&net, "/hostile/stall/r", PortOptions::default());
    w.connect_to_blocking("/hostile/stall/r", Carrier::Tcp).unwrap();
    let doomed: Vec<Port> =
        (0..8).map(|i| open(&net, &format!("/hostile/stall/d{i}"), PortOptions::default())).collect();
    proxy.stall(true);
    // Ports dropped on the runtime's own threads: each would hold a worker for the name
    // client's 2 s timeout if its drop waited for the name server.
    for p in doomed {
        yarp_lite::runtime::handle().spawn(async move { drop(p) });
    }
    // Meanwhile traffic between the live ports flows as usual.
    for k in 0..40 {
        w.write(&Bottle::new().with(k)).unwrap();
        let t = Instant::now();
        let m = r.read_blocking(Some(Duration::from_secs(1))).unwrap();
        let m = m.unwrap_or_else(|| panic!("message {k} stalled for {:?}", t.elapsed()));
        assert_eq!(m.bottle().unwrap().get(0).and_then(|v| v.as_i32()), Some(k));
        assert!(t.elapsed() < Duration::from_millis(500), "message {k} took {:?}", t.elapsed());
        std::thread::sleep(Duration::from_millis(25));
    }
}

#[test]
fn a_panic_inside_a_connection_task_closes_that_connection_cleanly() {
    let (_ns, net) = server();
    let s = Port::builder("/hostile/panics").network(&net).rpc_server_blocking().unwrap();
    s.port().set_request_handler(|req, out| {
        let b = Bottle::decode(req).unwrap();
        if b.get(0).and_then(|v| v.as_str()) == Some("boom") {
            panic!("a handler bug");
        }
        b.encode_into(out);
    });
    let mut c = RpcClient::connect(&net, "/hostile/panics").unwrap();
    c.set_timeout(Duration::from_secs(3));
    wait_until("the input", || s.port().stats().inputs == 1);
    let t = Instant::now();
    let r = c.call(&Bottle::new().with("boom"));
    assert!(matches!(r, Err(PortError::NoReply(_))), "{r:?}");
    assert!(t.elapsed() < Duration::from_secs(1));
    // The input left the port's list (no ghost), and the port serves the next client.
    wait_until("the input to go", || s.port().stats().inputs == 0 && s.port().inputs().is_empty());
    let mut c2 = RpcClient::connect(&net, "/hostile/panics").unwrap();
    assert_eq!(c2.call(&Bottle::new().with("fine")).unwrap().to_text(), "fine");
}

/// A reader that takes the connection and then never reads again: registered under `name`,
/// it answers the handshake and lets the socket's buffers fill.
fn stalled_reader(net: &Network, name: &str) {
    let l = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = l.local_addr().unwrap().port();
    net.client().unwrap().register(name, Some("tcp"), Some("127.0.0.1"), Some(port)).unwrap();
    std::thread::spawn(move || {
        let Ok((mut s, _)) = l.accept() else { return };
        let mut hello = [0u8; 64];
        let _ = s.read(&mut hello);
        let _ = s.write_all(&wire::header_reply(port));
        // Hold the socket unread for longer than the test runs.
        std::thread::sleep(Duration::from_secs(20));
        drop(s);
    });
}

#[test]
fn a_write_waits_at_most_max_wait_in_all_over_several_stalled_readers_and_never_blocks_another_writer() {
    let (_ns, net) = server();
    let max_wait = Duration::from_millis(150);
    let w = Port::builder("/hostile/bound/w")
        .network(&net)
        .output(yarp_lite::OutputPolicy { capacity: 2, max_wait })
        .open_blocking()
        .unwrap();
    for i in 0..4 {
        stalled_reader(&net, &format!("/hostile/bound/r{i}"));
    }
    for i in 0..4 {
        w.connect_to_blocking(&format!("/hostile/bound/r{i}"), Carrier::Tcp).unwrap();
    }
    let msg = vec![7u8; 1 << 20];
    let bytes = Bottle::new().with(yarp_lite::Value::Blob(msg)).encode();
    // Fill every socket buffer and queue: from here on each connection makes writers wait.
    for _ in 0..12 {
        w.write_encoded(&bytes, None).unwrap();
    }
    // Two writers at once on the same port.
    let w2 = w.clone();
    let b2 = bytes.clone();
    let other = std::thread::spawn(move || {
        (0..5)
            .map(|_| {
                let t = Instant::now();
                w2.write_encoded(&b2, None).unwrap();
                t.elapsed()
            })
            .max()
            .unwrap()
    });
    let mut worst = Duration::ZERO;
    for _ in 0..5 {
        let t = Instant::now();
        w.write_encoded(&bytes, None).unwrap();
        worst = worst.max(t.elapsed());
    }
    let worst_other = other.join().unwrap();
    eprintln!("worst write {worst:?} and {worst_other:?} against max_wait {max_wait:?} over 4 stalled readers");
    // Four stalled connections used to cost up to four (or more) max_waits per write, and
    // a second writer waited for the first one's whole write on top of its own.
    let bound = max_wait + Duration::from_millis(100);
    assert!(worst <= bound && worst_other <= bound, "writes took {worst:?} and {worst_other:?}");
    assert!(w.stats().output_dropped > 0, "the stalled readers' queues dropped, and counted it");
}

#[test]
fn a_port_refuses_connections_past_its_cap_and_says_why() {
    let (_ns, net) = server();
    let p = Port::builder("/hostile/cap").network(&net).max_connections(4).open_blocking().unwrap();
    let addr = p.contact().addr().unwrap();
    // Four sockets that connect and say nothing hold every slot (handshakes count).
    let idle: Vec<TcpStream> = (0..4).map(|_| TcpStream::connect(addr).unwrap()).collect();
    std::thread::sleep(Duration::from_millis(200));
    let w = open(&net, "/hostile/cap/w", PortOptions::default());
    match w.connect_to_blocking("/hostile/cap", Carrier::Tcp) {
        Err(PortError::Refused { port, reason }) => {
            assert_eq!(port, "/hostile/cap");
            assert!(reason.contains("too many connections") && reason.contains('4'), "{reason}");
        }
        other => panic!("expected a refusal, got {other:?}"),
    }
    match RpcClient::connect(&net, "/hostile/cap") {
        Err(PortError::Refused { reason, .. }) => assert!(reason.contains("too many connections")),
        other => panic!("expected a refusal, got {other:?}"),
    }
    // Slots come back when their connections end.
    drop(idle);
    let t0 = Instant::now();
    loop {
        match w.connect_to_blocking("/hostile/cap", Carrier::Tcp) {
            Ok(()) => break,
            Err(e) => assert!(t0.elapsed() < Duration::from_secs(5), "still refused: {e}"),
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    w.write(&Bottle::new().with("in")).unwrap();
    assert!(p.read_blocking(Some(Duration::from_secs(5))).unwrap().is_some());
}

#[test]
fn a_name_server_bounds_its_connections_its_table_and_its_properties() {
    use yarp_lite::name::{NameClient, NameServer, NameServerOptions};
    let opts = NameServerOptions { max_connections: 2, max_names: 6 };
    let ns = yarp_lite::runtime::handle()
        .block_on(NameServer::start_with("127.0.0.1:0".parse().unwrap(), None, opts))
        .unwrap();
    let nc = NameClient::new(ns.addr(), Duration::from_secs(2));
    // `/root` and `fallback` are two of the six names.
    for i in 0..4 {
        nc.register(&format!("/cap/n{i}"), Some("tcp"), Some("127.0.0.1"), Some(20000 + i)).unwrap();
    }
    let full = nc.register("/cap/n4", Some("tcp"), Some("127.0.0.1"), Some(20004));
    assert!(format!("{full:?}").contains("table is full"), "{full:?}");
    nc.unregister("/cap/n0").unwrap();
    nc.register("/cap/n4", Some("tcp"), Some("127.0.0.1"), Some(20004)).unwrap();
    // Properties per name are bounded too.
    for k in 0..64 {
        nc.set("/cap/n1", &format!("k{k}"), &["v"]).unwrap();
    }
    let too_many = nc.raw("set /cap/n1 k64 v").unwrap();
    assert!(too_many.contains("64 properties"), "{too_many}");
    // Two idle sockets hold both connection slots: the next command is refused, not queued.
    // The server counts a socket once it has accepted it, which on a loaded machine can take
    // longer than any fixed sleep, and frees the slot of the last command's connection only
    // once that connection's task ends: an idle socket accepted before then is itself refused
    // (the server writes the refusal and closes it). So replace any idle socket the server has
    // answered, and ask until it refuses (a server that queued instead would time the query
    // out, which is not this refusal).
    let connect_idle = || TcpStream::connect(ns.addr()).unwrap();
    let mut idle: Vec<TcpStream> = (0..2).map(|_| connect_idle()).collect();
    let t0 = Instant::now();
    loop {
        for s in idle.iter_mut() {
            s.set_nonblocking(true).unwrap();
            let mut byte = [0u8; 1];
            let answered = !matches!(s.peek(&mut byte), Err(e) if e.kind() == std::io::ErrorKind::WouldBlock);
            if answered {
                *s = connect_idle();
            }
        }
        match nc.query("/cap/n1") {
            Ok(_) => assert!(t0.elapsed() < Duration::from_secs(5), "never refused with both slots held"),
            Err(e) => {
                assert!(format!("{e:?}").contains("too many connections"), "{e:?}");
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    drop(idle);
    let t0 = Instant::now();
    while nc.query("/cap/n1").is_err() {
        assert!(t0.elapsed() < Duration::from_secs(5), "slots never came back");
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn udp_inputs_stay_however_idle_and_past_their_bound_the_longest_idle_goes() {
    let (_ns, net) = server();
    let r = Port::builder("/hostile/udp")
        .network(&net)
        .options(PortOptions { max_udp_inputs: 2, ..Default::default() })
        .open_blocking()
        .unwrap();
    let ws: Vec<Port> = (0..3).map(|i| open(&net, &format!("/hostile/udp/w{i}"), PortOptions::default())).collect();
    ws[0].connect_to_blocking("/hostile/udp", Carrier::Udp).unwrap();
    ws[1].connect_to_blocking("/hostile/udp", Carrier::Udp).unwrap();
    wait_until("two udp inputs", || r.stats().inputs == 2);
    // Idle for a while: nothing ends them.
    std::thread::sleep(Duration::from_millis(1500));
    assert_eq!(r.stats().inputs, 2);
    ws[0].write(&Bottle::new().with(0)).unwrap();
    assert!(r.read_blocking(Some(Duration::from_secs(2))).unwrap().is_some());
    std::thread::sleep(Duration::from_millis(20));
    ws[1].write(&Bottle::new().with(1)).unwrap();
    assert!(r.read_blocking(Some(Duration::from_secs(2))).unwrap().is_some());
    // A third: w0 has been idle longest and is evicted.
    ws[2].connect_to_blocking("/hostile/udp", Carrier::Udp).unwrap();
    wait_until("w0 evicted", || {
        let inputs = r.inputs();
        inputs.len() == 2 && !inputs.iter().any(|i| i == "/hostile/udp/w0")
    });
    for (k, w) in ws.iter().enumerate().skip(1) {
        w.write(&Bottle::new().with(k as i32)).unwrap();
        let m = r.read_blocking(Some(Duration::from_secs(2))).unwrap().expect("a message");
        assert_eq!(m.from.as_ref(), format!("/hostile/udp/w{k}"));
    }
}
