//! The `shm` carrier: ports on one host exchanging messages through a shared-memory ring.

mod common;
use common::net::{open, server, wait_until};

use std::io::{Read, Write};
use std::net::TcpStream;
use std::sync::Arc;
use std::time::{Duration, Instant};

use yarp_lite::name::NameClient;
use yarp_lite::wire::{self, ShmDescriptor};
use yarp_lite::{Bottle, Carrier, InputPolicy, OutputPolicy, Port, PortError, PortOptions, Value};

/// Ring files this process created that are still linked.
fn my_ring_files() -> Vec<String> {
    let prefix = format!("yarp-lite-shm-{}-", std::process::id());
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.flatten().filter_map(|e| e.file_name().into_string().ok()).filter(|n| n.starts_with(&prefix)).collect()
        })
        .unwrap_or_default()
}

/// Checks that no ring file of this process stays linked. Tests run in parallel and another
/// one may be in the middle of a handshake: every file seen now must be gone soon after.
fn assert_no_ring_files_left() {
    let seen = my_ring_files();
    let t0 = Instant::now();
    while seen.iter().any(|f| std::path::Path::new("/dev/shm").join(f).exists()) {
        assert!(t0.elapsed() < Duration::from_secs(5), "ring files left behind: {seen:?}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// A message tagged with its writer and sequence number, `len` bytes of blob that say so too.
fn tagged(writer: i32, seq: i32, len: usize) -> Bottle {
    let blob: Vec<u8> = (0..len).map(|i| (i as i32 ^ seq ^ writer) as u8).collect();
    Bottle::new().with(writer).with(seq).with(Value::Blob(blob))
}

fn check_tagged(b: &Bottle) -> (i32, i32) {
    let (w, s) = (b.get(0).unwrap().as_i64().unwrap() as i32, b.get(1).unwrap().as_i64().unwrap() as i32);
    let Some(Value::Blob(blob)) = b.get(2) else { panic!("no blob in {b:?}") };
    assert!(blob.iter().enumerate().all(|(i, &x)| x == (i as i32 ^ s ^ w) as u8), "message {w}/{s} is torn");
    (w, s)
}

#[test]
fn small_and_large_messages_from_two_threads_arrive_whole_and_in_order() {
    let (_ns, net) = server();
    // A small ring, so that it wraps (with pads) many times and writers wait for room.
    let wopts = PortOptions {
        output: OutputPolicy { capacity: 16, max_wait: Duration::from_secs(5) },
        shm_ring: 256 * 1024,
        ..Default::default()
    };
    let w = open(&net, "/s1/w", wopts);
    let r = open(&net, "/s1/r", PortOptions { input: InputPolicy::Lossless(8), ..Default::default() });
    w.connect_to_blocking("/s1/r", Carrier::Shm).unwrap();
    assert_no_ring_files_left();
    const N: i32 = 400;
    let writers: Vec<_> = (0..2)
        .map(|k| {
            let w = w.clone();
            std::thread::spawn(move || {
                for s in 0..N {
                    // 0.1 to 100 KiB
                    let len = 100 + (s as usize * 7919 + k * 31) % 100_000;
                    w.write(&tagged(k as i32, s, len)).unwrap();
                }
            })
        })
        .collect();
    let mut next = [0i32; 2];
    for _ in 0..2 * N {
        let m = r.read_blocking(Some(Duration::from_secs(10))).unwrap().expect("message");
        assert_eq!(&*m.from, "/s1/w");
        let (k, s) = check_tagged(&m.bottle().unwrap());
        assert_eq!(s, next[k as usize], "writer {k} out of order");
        next[k as usize] += 1;
    }
    for t in writers {
        t.join().unwrap();
    }
    assert_eq!(w.stats().output_dropped, 0);
    assert_eq!(r.stats().input_dropped, 0);
    assert_eq!(r.inputs(), vec!["/s1/w".to_string()]);
}

#[test]
fn a_reader_that_stops_reading_never_blocks_the_writer_and_every_drop_is_counted() {
    let (_ns, net) = server();
    let w = open(&net, "/s2/w", PortOptions { shm_ring: 64 * 1024, ..Default::default() });
    let r = open(&net, "/s2/r", PortOptions { input: InputPolicy::Lossless(4), ..Default::default() });
    w.connect_to_blocking("/s2/r", Carrier::Shm).unwrap();
    // The reader's queue fills, then the ring, then the writer's queue (64): the default
    // policy never waits and drops the oldest queued message instead.
    let msg = Bottle::new().with(Value::Blob(vec![7u8; 4000]));
    let mut slowest = Duration::ZERO;
    for _ in 0..500 {
        let t = Instant::now();
        w.write(&msg).unwrap();
        slowest = slowest.max(t.elapsed());
    }
    assert!(slowest < Duration::from_millis(200), "a write took {slowest:?}");
    wait_until("drops", || w.stats().output_dropped > 0);
    // Reading again drains the queue, the ring and the writer's queue: nothing else is lost.
    let mut got = 0u64;
    while r.read_blocking(Some(Duration::from_millis(500))).unwrap().is_some() {
        got += 1;
    }
    assert_eq!(got + w.stats().output_dropped, 500, "received {got}, dropped {}", w.stats().output_dropped);
}

#[test]
fn a_message_larger_than_the_ring_gets_a_bigger_ring_and_order_holds() {
    let (_ns, net) = server();
    let w = open(&net, "/s3/w", PortOptions { shm_ring: 64 * 1024, ..Default::default() });
    let r = open(&net, "/s3/r", PortOptions::default());
    w.connect_to_blocking("/s3/r", Carrier::Shm).unwrap();
    for k in 0..20 {
        w.write(&tagged(0, k, 100)).unwrap();
    }
    // 300 KB, then 3 MB: each renews the connection with a ring twice its size.
    w.write(&tagged(0, 20, 300_000)).unwrap();
    w.write(&tagged(0, 21, 10)).unwrap();
    w.write(&tagged(0, 22, 3_000_000)).unwrap();
    w.write(&tagged(0, 23, 10)).unwrap();
    for k in 0..24 {
        let m = r.read_blocking(Some(Duration::from_secs(5))).unwrap().expect("message");
        assert_eq!(check_tagged(&m.bottle().unwrap()), (0, k));
    }
    assert_eq!(w.stats().output_dropped, 0);
    wait_until("one input", || r.inputs().len() == 1);
    assert_no_ring_files_left();
}

#[test]
fn a_writer_allowed_to_wait_loses_nothing_while_its_ring_is_renewed() {
    let (_ns, net) = server();
    // A short queue: the burst written during the renewal has to wait for room, not drop.
    let wopts = PortOptions {
        output: OutputPolicy { capacity: 2, max_wait: Duration::from_secs(5) },
        shm_ring: 64 * 1024,
        ..Default::default()
    };
    let w = open(&net, "/s10/w", wopts);
    let r = open(&net, "/s10/r", PortOptions { input: InputPolicy::Lossless(4), ..Default::default() });
    w.connect_to_blocking("/s10/r", Carrier::Shm).unwrap();
    let reader = std::thread::spawn(move || {
        for k in 0..60 {
            let m = r.read_blocking(Some(Duration::from_secs(10))).unwrap().expect("message");
            assert_eq!(check_tagged(&m.bottle().unwrap()), (1, k));
        }
    });
    for k in 0..60 {
        w.write(&tagged(1, k, 200_000)).unwrap();
    }
    reader.join().unwrap();
    assert_eq!(w.stats().output_dropped, 0);
}

#[test]
fn the_writer_reconnects_with_a_new_ring_when_the_reader_comes_back() {
    let (_ns, net) = server();
    let w = open(&net, "/s4/w", PortOptions::default());
    let r = open(&net, "/s4/r", PortOptions::default());
    w.connect_to_blocking("/s4/r", Carrier::Shm).unwrap();
    w.write(&Bottle::new().with(1)).unwrap();
    assert_eq!(r.read_blocking(Some(Duration::from_secs(5))).unwrap().unwrap().bottle().unwrap().to_text(), "1");
    // The reader dies but its name stays registered (a crash), then a new one takes the name.
    let nc = NameClient::new(net.client().unwrap().addr(), Duration::from_secs(2));
    let old = r.contact();
    drop(r);
    nc.register("/s4/r", Some("tcp"), Some("127.0.0.1"), Some(old.port)).unwrap();
    std::thread::sleep(Duration::from_millis(100));
    let r2 = open(&net, "/s4/r", PortOptions::default());
    wait_until("reconnection", || r2.inputs() == vec!["/s4/w".to_string()]);
    w.write(&Bottle::new().with(2)).unwrap();
    let m = r2.read_blocking(Some(Duration::from_secs(5))).unwrap().expect("message after reconnection");
    assert_eq!(m.bottle().unwrap().to_text(), "2");
    drop(w);
    wait_until("input gone", || r2.inputs().is_empty());
    assert_no_ring_files_left();
}

#[test]
fn the_admin_protocol_connects_with_shm() {
    let (_ns, net) = server();
    let w = open(&net, "/s5/w", PortOptions::default());
    let r = open(&net, "/s5/r", PortOptions::default());
    let rt = yarp_lite::runtime::handle();
    let msg = rt.block_on(yarp_lite::port::connect(&net, "/s5/w", "/s5/r", Some(Carrier::Shm))).unwrap();
    assert_eq!(msg, "Added connection from /s5/w to shm://s5/r");
    w.write(&Bottle::from_text("hello (1 2.5)").unwrap()).unwrap();
    let m = r.read_blocking(Some(Duration::from_secs(5))).unwrap().expect("message");
    assert_eq!(m.bottle().unwrap().to_text(), "hello (1 2.5)");
}

#[test]
fn a_peer_that_does_not_speak_shm_is_a_clear_error() {
    // A listener that answers as a real YARP port does to a carrier it does not know.
    let (ns, net) = server();
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = l.local_addr().unwrap().port();
    NameClient::new(ns.addr(), Duration::from_secs(2))
        .register("/s6/yarp", None, Some("127.0.0.1"), Some(port))
        .unwrap();
    let peer = std::thread::spawn(move || {
        let (mut s, _) = l.accept().unwrap();
        let mut magic = [0u8; 8];
        s.read_exact(&mut magic).unwrap();
        s.write_all(wire::PROTOCOL_NOT_FOUND.as_bytes()).unwrap();
        magic
    });
    let w = open(&net, "/s6/w", PortOptions::default());
    let e = w.connect_to_blocking("/s6/yarp", Carrier::Shm).unwrap_err();
    assert!(matches!(e, PortError::Shm(_)), "{e}");
    assert!(e.to_string().contains("does not speak shm"), "{e}");
    assert_eq!(&peer.join().unwrap(), b"SHMRING1");
    assert_no_ring_files_left();
}

#[test]
fn a_hostile_ring_description_is_refused_and_the_port_carries_on() {
    let (_ns, net) = server();
    let r = open(&net, "/s7/r", PortOptions::default());
    let addr = r.contact().addr().unwrap();
    let try_desc = |d: &ShmDescriptor| -> String {
        let mut s = TcpStream::connect(addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let mut hdr = Vec::new();
        wire::encode_header(Carrier::Shm, "/evil", &mut hdr);
        wire::encode_shm_descriptor(d, &mut hdr);
        s.write_all(&hdr).unwrap();
        let mut reply = String::new();
        let _ = s.read_to_string(&mut reply);
        reply
    };
    let passwd = ShmDescriptor { capacity: 1 << 20, token: [0; 16], path: "/etc/passwd".into() };
    let reply = try_desc(&passwd);
    assert!(reply.starts_with("* Error. shm:") && reply.contains("not a ring file"), "{reply}");
    // Named like a ring, but not one (wrong size, no header).
    let fake = format!("/dev/shm/yarp-lite-shm-{}-fake", std::process::id());
    std::fs::write(&fake, vec![0u8; 4096]).unwrap();
    let reply = try_desc(&ShmDescriptor { capacity: 1 << 20, token: [0; 16], path: fake.clone() });
    assert!(reply.contains("not a ring of"), "{reply}");
    std::fs::remove_file(&fake).unwrap();
    // Bytes that are no descriptor at all: the connection ends.
    {
        let mut s = TcpStream::connect(addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let mut hdr = Vec::new();
        wire::encode_header(Carrier::Shm, "/evil", &mut hdr);
        hdr.extend_from_slice(&[9, 0, 0, 0, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff]);
        hdr.extend_from_slice(&[0u8; 24]);
        s.write_all(&hdr).unwrap();
        let mut b = Vec::new();
        let _ = s.read_to_end(&mut b);
    }
    assert!(r.inputs().is_empty());
    // A good writer still gets through.
    let w = open(&net, "/s7/w", PortOptions::default());
    w.connect_to_blocking("/s7/r", Carrier::Shm).unwrap();
    w.write(&Bottle::new().with("ok")).unwrap();
    let m = r.read_blocking(Some(Duration::from_secs(5))).unwrap().expect("message");
    assert_eq!(m.bottle().unwrap().to_text(), "ok");
}

#[test]
fn many_shm_connections_come_and_go_without_leaking_files_or_sockets() {
    let (_ns, net) = server();
    let r = Arc::new(open(&net, "/s8/r", PortOptions { input: InputPolicy::Fifo(1000), ..Default::default() }));
    let fds = || std::fs::read_dir("/proc/self/fd").map(|d| d.count()).unwrap_or(0);
    let before = fds();
    for round in 0..5 {
        let ws: Vec<Port> = (0..20)
            .map(|i| {
                let w =
                    open(&net, &format!("/s8/w{round}_{i}"), PortOptions { shm_ring: 64 * 1024, ..Default::default() });
                w.connect_to_blocking("/s8/r", Carrier::Shm).unwrap();
                w.write(&Bottle::new().with(i)).unwrap();
                w
            })
            .collect();
        for _ in 0..20 {
            r.read_blocking(Some(Duration::from_secs(5))).unwrap().expect("message");
        }
        drop(ws);
        wait_until("inputs gone", || r.inputs().is_empty());
    }
    assert_no_ring_files_left();
    wait_until("sockets closed", || fds() <= before + 4);
}

#[test]
fn another_process_reads_through_the_ring() {
    // `yarp-lite read` in its own process, our writer here: the ring is shared across
    // processes, the reader maps the file and the writer unlinks it.
    let (ns, net) = server();
    let conf = std::env::temp_dir().join(format!("yarp-lite-shm-conf-{}", std::process::id()));
    std::fs::create_dir_all(&conf).unwrap();
    std::fs::write(conf.join("yarp.conf"), format!("127.0.0.1 {} yarp\n", ns.addr().port())).unwrap();
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_yarp-lite"))
        .args(["read", "/s9/r", "--count", "3"])
        .env("YARP_CONFIG_HOME", &conf)
        .env_remove("YARP_NAMESPACE")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let up = loop {
        if let Ok(Some(c)) = net.client().unwrap().query("/s9/r") {
            if yarp_lite::name::is_alive(&c, Duration::from_millis(200)) {
                break true;
            }
        }
        if t0.elapsed() > Duration::from_secs(10) {
            break false;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let w = open(&net, "/s9/w", PortOptions::default());
    let connected = up && w.connect_to_blocking("/s9/r", Carrier::Shm).is_ok();
    if connected {
        w.write(&Bottle::from_text("1 2.5 \"a b\" (3 4)").unwrap()).unwrap();
        w.write(&Bottle::new().with(Value::Blob(vec![65u8; 3000]))).unwrap();
        w.write(&Bottle::from_text("done").unwrap()).unwrap();
    }
    let mut out = String::new();
    let done = (0..100).any(|_| {
        std::thread::sleep(Duration::from_millis(50));
        matches!(child.try_wait(), Ok(Some(_)))
    });
    if !done {
        let _ = child.kill();
    }
    let _ = child.wait();
    child.stdout.take().unwrap().read_to_string(&mut out).unwrap();
    let _ = std::fs::remove_dir_all(&conf);
    assert!(up, "yarp-lite read never came up");
    assert!(connected, "no shm connection to the other process");
    let lines: Vec<&str> = out.lines().collect();
    let short: Vec<&str> = lines.iter().map(|l| &l[..l.len().min(40)]).collect();
    assert!(done, "the reader did not get 3 messages: {short:?}");
    assert_eq!(lines.len(), 3, "{short:?}");
    assert_eq!(lines[0], "1 2.5 \"a b\" (3 4)");
    assert!(lines[1].starts_with("{65 65 ") && lines[1].split(' ').count() == 3000, "blob line {}", short[1]);
    assert_eq!(lines[2], "done");
    assert_no_ring_files_left();
}
