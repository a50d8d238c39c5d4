//! Ports, RPC and the name server on loopback, including the faults YARP handled badly.

mod common;
use common::net::{alive_tasks, open, open_fds, server, wait_until};

use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::{Duration, Instant};

use yarp_lite::name::{NameClient, NameError, NameServer};
use yarp_lite::{
    Bottle, BufferedPort, Carrier, InputPolicy, Network, OutputPolicy, Port, PortError, PortOptions, RpcClient, Stamp,
};

#[test]
fn one_writer_reaches_many_readers_on_every_carrier() {
    let (_ns, net) = server();
    let w = open(&net, "/t1/w", PortOptions::default());
    let carriers = [Carrier::Tcp, Carrier::FastTcp, Carrier::Text, Carrier::TextAck];
    let readers: Vec<Port> =
        carriers.iter().enumerate().map(|(i, _)| open(&net, &format!("/t1/r{i}"), PortOptions::default())).collect();
    for (r, c) in readers.iter().zip(carriers) {
        w.connect_to_blocking(r.name(), c).unwrap();
    }
    let b = Bottle::from_text(r#"1 2.5 "a b" (3 4) [ok] {1 2}"#).unwrap();
    w.write(&b).unwrap();
    for r in &readers {
        let m = r.read_blocking(Some(Duration::from_secs(5))).unwrap().expect("message");
        assert_eq!(m.bottle().unwrap(), b);
        assert_eq!(&*m.from, "/t1/w");
    }
}

#[test]
fn many_writers_into_one_reader_and_envelopes_arrive_with_their_data() {
    let (_ns, net) = server();
    let r: BufferedPort<Vec<f64>> =
        Port::builder("/t2/r").network(&net).input(InputPolicy::Fifo(1000)).buffered_blocking().unwrap();
    let writers: Vec<BufferedPort<Vec<f64>>> = (0..3)
        .map(|i| {
            Port::builder(&format!("/t2/w{i}")).network(&net).input(InputPolicy::Latest).buffered_blocking().unwrap()
        })
        .collect();
    for w in &writers {
        w.connect_to_blocking("/t2/r", Carrier::Tcp).unwrap();
    }
    for k in 0..50 {
        for (i, w) in writers.iter().enumerate() {
            w.write_stamped(&vec![i as f64, k as f64], Stamp::new(k, 1000.0 + k as f64 * 0.001)).unwrap();
        }
    }
    let mut v = Vec::new();
    for _ in 0..150 {
        let stamp = r.read_into(&mut v, Some(Duration::from_secs(5))).unwrap().expect("message");
        assert!(stamp.is_valid());
        // the stamp was sent with exactly this data
        assert_eq!(stamp.count as f64, v[1]);
        assert!((stamp.time - (1000.0 + v[1] * 0.001)).abs() < 1e-9);
    }
    assert_eq!(r.stats().input_dropped, 0);
}

#[test]
fn latest_policy_keeps_the_newest_and_counts_drops() {
    let (_ns, net) = server();
    let r = open(&net, "/t3/r", PortOptions { input: InputPolicy::Latest, ..Default::default() });
    let w = open(
        &net,
        "/t3/w",
        PortOptions { output: OutputPolicy { capacity: 1000, max_wait: Duration::from_secs(1) }, ..Default::default() },
    );
    w.connect_to_blocking("/t3/r", Carrier::Tcp).unwrap();
    for i in 0..200 {
        w.write(&Bottle::new().with(i)).unwrap();
    }
    wait_until("all received", || r.stats().received == 200);
    let m = r.try_read().unwrap();
    assert_eq!(m.bottle().unwrap().get(0).unwrap().as_i32(), Some(199));
    assert_eq!(r.stats().input_dropped, 199);
    assert!(r.try_read().is_none());
}

#[test]
fn a_reader_that_stops_reading_never_blocks_the_writer() {
    let (_ns, net) = server();
    // Lossless reader that nobody reads: TCP back-pressure reaches the writer's queue.
    let _r = open(&net, "/t4/r", PortOptions { input: InputPolicy::Lossless(10), ..Default::default() });
    let w = open(&net, "/t4/w", PortOptions { output: OutputPolicy::non_blocking(16), ..Default::default() });
    w.connect_to_blocking("/t4/r", Carrier::Tcp).unwrap();
    let big = Bottle::new().with(yarp_lite::Value::Blob(vec![0u8; 64 * 1024])).encode();
    let mut worst = Duration::ZERO;
    for _ in 0..2000 {
        let t = Instant::now();
        w.write_encoded(&big, None).unwrap();
        worst = worst.max(t.elapsed());
    }
    // A write is a non-blocking socket write or a queue push: bounded far below a control
    // period (checked loosely here; speed is measured in benchmarks, this guards against
    // blocking on the socket).
    assert!(worst < Duration::from_millis(200), "a write blocked for {worst:?}");
    wait_until("drops counted", || w.stats().output_dropped > 0);
}

#[test]
fn direct_and_queued_writes_interleave_without_tearing_a_message() {
    // Writers write straight to the socket when nothing is queued and hand unsent tails to the
    // connection's task; a reader that stalls makes both happen. Every message must arrive
    // whole, once, in each writer's order.
    // Writer 0 sends large messages only, writer 1 alternates small and large.
    fn is_small(t: i32, k: i32) -> bool {
        t == 1 && k % 2 == 0
    }
    let (_ns, net) = server();
    let r = open(&net, "/t14/r", PortOptions { input: InputPolicy::Lossless(8), ..Default::default() });
    // Waiting writers finish their messages themselves; non-blocking ones leave tails.
    let waiting = OutputPolicy { capacity: 64, max_wait: Duration::from_secs(10) };
    let non_blocking = OutputPolicy::non_blocking(1000);
    let cases = [
        (Carrier::Tcp, "tcp_wait", waiting),
        (Carrier::Tcp, "tcp_nb", non_blocking),
        (Carrier::FastTcp, "fast_wait", waiting),
        (Carrier::FastTcp, "fast_nb", non_blocking),
    ];
    for (carrier, tag, policy) in cases {
        let w = open(&net, &format!("/t14/w_{tag}"), PortOptions { output: policy, ..Default::default() });
        w.connect_to_blocking("/t14/r", carrier).unwrap();
        let per_thread = 60;
        let writers: Vec<_> = (0..2)
            .map(|t| {
                let w = w.clone();
                std::thread::spawn(move || {
                    for k in 0..per_thread {
                        if is_small(t, k) {
                            w.write(&Bottle::new().with(t).with(k)).unwrap();
                        } else {
                            // ~1 MiB: 60 of them overflow the socket buffers (tens of MiB)
                            // while the reader stalls, so tails go through the queue.
                            let n = (1 << 20) + k as usize * 997;
                            let blob: Vec<u8> = (0..n).map(|i| (i as u32 ^ (k as u32 * 31 + t as u32)) as u8).collect();
                            let b = Bottle::new().with(t).with(k).with(yarp_lite::Value::Blob(blob));
                            w.write_encoded(&b.encode(), None).unwrap();
                        }
                    }
                })
            })
            .collect();
        // Stall, then read everything.
        std::thread::sleep(Duration::from_millis(300));
        let mut next = [0i32; 2];
        for _ in 0..2 * per_thread {
            let m = r.read_blocking(Some(Duration::from_secs(10))).unwrap().expect("message");
            let b = m.bottle().expect("a whole Bottle");
            let t = b.get(0).unwrap().as_i32().unwrap();
            let k = b.get(1).unwrap().as_i32().unwrap();
            assert_eq!(k, next[t as usize], "{tag}: writer {t}'s messages in order");
            next[t as usize] += 1;
            if !is_small(t, k) {
                let Some(yarp_lite::Value::Blob(blob)) = b.get(2) else { panic!("{tag}: blob missing") };
                assert_eq!(blob.len(), (1 << 20) + k as usize * 997);
                assert!(
                    blob.iter().enumerate().all(|(i, &v)| v == (i as u32 ^ (k as u32 * 31 + t as u32)) as u8),
                    "{tag}: blob {k} of writer {t} intact"
                );
            }
        }
        for h in writers {
            h.join().unwrap();
        }
        assert_eq!(w.stats().output_dropped, 0, "{tag}");
        assert!(r.try_read().is_none(), "{tag}: nothing duplicated");
        drop(w);
    }
    assert_eq!(r.stats().input_dropped, 0);
}

#[test]
fn rpc_round_trip_typed_and_inline() {
    let (_ns, net) = server();
    let s = Port::builder("/t5/rpc").network(&net).rpc_server_blocking().unwrap();
    let s2 = s.clone();
    std::thread::spawn(move || {
        while let Ok(Some(m)) = s2.read_blocking(None) {
            let b = m.bottle().unwrap();
            let sum: f64 = b.iter().filter_map(|v| v.as_f64()).sum();
            m.reply(&Bottle::new().with(sum));
        }
    });
    let mut c = RpcClient::connect(&net, "/t5/rpc").unwrap();
    assert_eq!(c.call(&Bottle::from_text("1 2 3.5").unwrap()).unwrap().to_text(), "6.5");
    let r: f64 = c.call_typed(&(1.0f64, 2.0f64)).unwrap();
    assert_eq!(r, 3.0);

    let fast = Port::builder("/t5/fast").network(&net).rpc_server_blocking().unwrap();
    fast.serve(|req| req.clone());
    let mut c = RpcClient::connect(&net, "/t5/fast").unwrap();
    let b = Bottle::from_text("[get] [encs]").unwrap();
    assert_eq!(c.call(&b).unwrap(), b);
    // A filter answers what it takes on the connection task and queues the rest.
    let mixed = Port::builder("/t5/mixed").network(&net).rpc_server_blocking().unwrap();
    mixed.port().set_request_filter(|req, out| {
        let take = Bottle::decode(req).is_ok_and(|b| b.get(0).and_then(|v| v.as_i64()) == Some(1));
        if take {
            Bottle::new().with("inline").encode_into(out);
        }
        take
    });
    let m2 = mixed.port().clone();
    std::thread::spawn(move || {
        while let Ok(Some(m)) = m2.read_blocking(None) {
            m.reply(&Bottle::new().with("queued"));
        }
    });
    let mut c = RpcClient::connect(&net, "/t5/mixed").unwrap();
    assert_eq!(c.call(&Bottle::new().with(1)).unwrap().to_text(), "inline");
    assert_eq!(c.call(&Bottle::new().with(2)).unwrap().to_text(), "queued");
    assert_eq!(c.call(&Bottle::new().with(1)).unwrap().to_text(), "inline");
}

#[test]
fn rpc_to_a_plain_reader_reports_no_reply_instead_of_hanging() {
    let (_ns, net) = server();
    let _r = open(&net, "/t6/r", PortOptions::default());
    let mut c = RpcClient::connect(&net, "/t6/r").unwrap();
    c.set_timeout(Duration::from_secs(2));
    match c.call(&Bottle::from_text("1 2 3").unwrap()) {
        Err(PortError::NoReply(_)) => {}
        other => panic!("expected NoReply, got {other:?}"),
    }
}

#[test]
fn rpc_to_a_silent_server_times_out() {
    let (_ns, net) = server();
    let s = Port::builder("/t7/rpc").network(&net).rpc_server_blocking().unwrap(); // never reads
    let mut c = RpcClient::connect(&net, "/t7/rpc").unwrap();
    c.set_timeout(Duration::from_millis(300));
    let t = Instant::now();
    assert!(matches!(c.call(&Bottle::new().with(1)), Err(PortError::Timeout(..))));
    assert!(t.elapsed() < Duration::from_secs(3));
    drop(s);
}

#[test]
fn a_name_owned_by_a_live_port_is_refused_and_a_stale_one_is_cleaned() {
    let (ns, net) = server();
    let p = open(&net, "/t8/p", PortOptions::default());
    match Port::builder("/t8/p").network(&net).open_blocking() {
        Err(PortError::Name(NameError::NameInUse { name, .. })) => assert_eq!(name, "/t8/p"),
        other => panic!("expected NameInUse, got {other:?}"),
    }
    // The server refuses too, even for a client that does not check first.
    let nc = NameClient::new(ns.addr(), Duration::from_secs(2));
    assert!(nc.register("/t8/p", Some("tcp"), Some("127.0.0.1"), Some(1)).is_err());
    // A registration whose port is dead (a crashed process) is detected and cleaned.
    let dead = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    nc.register("/t8/ghost", Some("tcp"), Some("127.0.0.1"), Some(dead)).unwrap();
    let removed = nc.clean().unwrap();
    assert_eq!(removed, vec!["/t8/ghost".to_string()]);
    assert!(nc.query("/t8/p").unwrap().is_some(), "live port kept");
    drop(p);
    wait_until("unregistered on drop", || nc.query("/t8/p").unwrap().is_none());
}

#[test]
fn the_name_server_never_hands_out_a_port_another_socket_holds() {
    // Real YARP ports listen on the number the name server gives them; one already bound by
    // an unrelated socket would leave them unable to start.
    let (ns, _net) = server();
    let base = ns.addr().port();
    let taken: Vec<std::net::TcpListener> =
        (2..5).filter_map(|d| std::net::TcpListener::bind(("127.0.0.1", base.checked_add(d)?)).ok()).collect();
    let nc = NameClient::new(ns.addr(), Duration::from_secs(2));
    let c = nc.register("/t15/p", Some("tcp"), Some("127.0.0.1"), None).unwrap();
    for l in &taken {
        assert_ne!(c.port, l.local_addr().unwrap().port(), "handed out a bound port");
    }
    assert!(std::net::TcpListener::bind(("127.0.0.1", c.port)).is_ok(), "the port given is free");
}

#[test]
fn a_reconnection_never_receives_the_tail_of_a_message_cut_by_the_old_one() {
    // A reader that stays registered dies while the writer's direct writes are part-way
    // through messages (it stopped reading, so the socket was full). The writer reconnects
    // when the reader comes back; the new connection must start on a message boundary.
    use yarp_lite::wire;
    let (ns, net) = server();
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    let nc = NameClient::new(ns.addr(), Duration::from_secs(2));
    nc.register("/t16/r", Some("fast_tcp"), Some("127.0.0.1"), Some(port)).unwrap();
    // Accepts one connection and answers its handshake.
    // Bounded waits throughout: a writer that never comes back fails the test, never hangs it.
    listener.set_nonblocking(true).unwrap();
    let accept = move |l: &std::net::TcpListener| -> (TcpStream, Vec<u8>) {
        let t0 = Instant::now();
        let mut s = loop {
            match l.accept() {
                Ok((s, _)) => break s,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    assert!(t0.elapsed() < Duration::from_secs(10), "the writer never (re)connected");
                    std::thread::sleep(Duration::from_millis(5));
                }
                Err(e) => panic!("accept: {e}"),
            }
        };
        s.set_nonblocking(false).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        let mut buf = vec![0u8; 8];
        s.read_exact(&mut buf).unwrap();
        loop {
            if let Some((_, n)) = wire::decode_binary_name(&buf[8..]).unwrap() {
                s.write_all(&wire::header_reply(port)).unwrap();
                return (s, buf.split_off(8 + n));
            }
            let mut b = [0u8; 256];
            let k = s.read(&mut b).unwrap();
            assert!(k > 0, "handshake cut short");
            buf.extend_from_slice(&b[..k]);
        }
    };
    let server = std::thread::spawn(move || {
        // First life: take 300 KiB, stop reading until the socket is full (the writer's
        // direct writes then stop part-way through messages), then die with the rest unread.
        let (mut s, _) = accept(&listener);
        let mut got = 0;
        let mut b = vec![0u8; 64 * 1024];
        while got < 300 * 1024 {
            got += s.read(&mut b).unwrap();
        }
        std::thread::sleep(Duration::from_millis(400));
        drop(s);
        // Second life: every message must parse from the first byte on.
        let (mut s, mut buf) = accept(&listener);
        let mut seqs = Vec::new();
        while seqs.len() < 5 {
            while let Some(f) = wire::decode_frame(&buf, 16 << 20).expect("the stream starts on a message") {
                let b = Bottle::decode(&buf[f.data_start..f.consumed]).expect("a whole Bottle");
                let seq = b.get(0).and_then(|v| v.as_i32()).expect("sequence number");
                let Some(yarp_lite::Value::Blob(blob)) = b.get(1) else { panic!("blob missing") };
                assert!(blob.iter().enumerate().all(|(i, &v)| v == (i as i32 ^ seq) as u8), "message {seq} intact");
                seqs.push(seq);
                buf.drain(..f.consumed);
            }
            let k = s.read(&mut b).unwrap();
            assert!(k > 0, "the writer closed");
            buf.extend_from_slice(&b[..k]);
        }
        seqs
    });
    let w = open(&net, "/t16/w", PortOptions { output: OutputPolicy::non_blocking(64), ..Default::default() });
    w.connect_to_blocking("/t16/r", Carrier::FastTcp).unwrap();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let writer = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            let mut seq = 0i32;
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                let blob: Vec<u8> = (0..200 * 1024i32).map(|i| (i ^ seq) as u8).collect();
                w.write_encoded(&Bottle::new().with(seq).with(yarp_lite::Value::Blob(blob)).encode(), None).unwrap();
                seq += 1;
                std::thread::sleep(Duration::from_millis(2));
            }
        })
    };
    let seqs = server.join().expect("the second connection parsed cleanly");
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    writer.join().unwrap();
    assert!(seqs.windows(2).all(|p| p[0] < p[1]), "in order: {seqs:?}");
}

#[test]
fn name_lookups_time_out_with_a_clear_error() {
    // A listener that accepts and never answers.
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = l.local_addr().unwrap();
    let _h = std::thread::spawn(move || {
        let _conns: Vec<_> = l.incoming().take(2).collect();
        std::thread::sleep(Duration::from_secs(5));
    });
    let nc = NameClient::new(addr, Duration::from_millis(300));
    let t = Instant::now();
    let e = nc.query("/x").unwrap_err();
    assert!(matches!(e, NameError::Timeout { .. }), "{e}");
    assert!(t.elapsed() < Duration::from_secs(2));
    // And an address where nothing listens is "unreachable", at once.
    let free = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap();
    let e = NameClient::new(free, Duration::from_millis(300)).query("/x").unwrap_err();
    assert!(e.to_string().contains("cannot reach the name server"), "{e}");
}

#[test]
fn ports_register_again_after_a_name_server_restart() {
    let ns = yarp_lite::runtime::handle().block_on(NameServer::start("127.0.0.1:0".parse().unwrap(), None)).unwrap();
    let addr = ns.addr();
    let net = Network::with_name_server(addr);
    let p = open(&net, "/t9/p", PortOptions::default());
    drop(ns);
    std::thread::sleep(Duration::from_millis(200));
    let t0 = Instant::now();
    let ns2 = loop {
        match yarp_lite::runtime::handle().block_on(NameServer::start(addr, None)) {
            Ok(ns) => break ns,
            Err(e) if t0.elapsed() < Duration::from_secs(5) => {
                eprintln!("rebinding {addr}: {e}");
                std::thread::sleep(Duration::from_millis(100));
            }
            Err(e) => panic!("cannot restart the name server on {addr}: {e}"),
        }
    };
    let nc = NameClient::new(ns2.addr(), Duration::from_secs(1));
    wait_until("re-registration", || nc.query("/t9/p").ok().flatten().map(|c| c.port) == Some(p.contact().port));
}

#[test]
fn a_peer_killed_mid_message_only_drops_its_own_connection() {
    let (_ns, net) = server();
    let r = open(&net, "/t10/r", PortOptions::default());
    let addr = r.contact().addr().unwrap();
    // A raw peer: tcp handshake, then half a message, then gone.
    {
        let mut s = TcpStream::connect(addr).unwrap();
        let mut hdr = Vec::new();
        yarp_lite::wire::encode_header(Carrier::Tcp, "/evil", &mut hdr);
        s.write_all(&hdr).unwrap();
        let mut reply = [0u8; 8];
        s.read_exact(&mut reply).unwrap();
        let mut msg = Vec::new();
        yarp_lite::wire::encode_message(
            &yarp_lite::wire::Command::Data { reply: false, envelope: None },
            &Bottle::new().with(1).encode(),
            &mut msg,
        );
        s.write_all(&msg[..msg.len() - 3]).unwrap();
    }
    // Garbage and an absurd length from another peer.
    {
        let mut s = TcpStream::connect(addr).unwrap();
        s.write_all(&Carrier::Tcp.magic()).unwrap();
        s.write_all(&[0xff, 0xff, 0xff, 0x7f]).unwrap();
        let mut b = [0u8; 16];
        let _ = s.read(&mut b); // closed by the port
    }
    // A good writer still gets through.
    let w = open(&net, "/t10/w", PortOptions::default());
    w.connect_to_blocking("/t10/r", Carrier::Tcp).unwrap();
    w.write(&Bottle::new().with("ok")).unwrap();
    let m = r.read_blocking(Some(Duration::from_secs(5))).unwrap().unwrap();
    assert_eq!(m.bottle().unwrap().to_text(), "ok");
    assert_eq!(r.stats().received, 1);
}

#[test]
fn admin_protocol_connects_lists_and_disconnects() {
    let (_ns, net) = server();
    let w = open(&net, "/t11/w", PortOptions::default());
    let r = open(&net, "/t11/r", PortOptions::default());
    let rt = yarp_lite::runtime::handle();
    let msg = rt.block_on(yarp_lite::port::connect(&net, "/t11/w", "/t11/r", Some(Carrier::Text))).unwrap();
    assert_eq!(msg, "Added connection from /t11/w to text://t11/r");
    let detail = rt
        .block_on(yarp_lite::port::admin_request(
            &net,
            "/t11/w",
            &Bottle::from_text(r#"[list] [out] "/t11/r""#).unwrap(),
        ))
        .unwrap();
    assert_eq!(detail.to_text(), r#"(from "/t11/w") (to "/t11/r") (carrier text)"#);
    wait_until("input seen", || r.inputs() == vec!["/t11/w".to_string()]);
    let ver =
        rt.block_on(yarp_lite::port::admin_request(&net, "/t11/r", &Bottle::from_text("[ver]").unwrap())).unwrap();
    assert_eq!(ver.to_text(), "[ver] 1 2 3");
    rt.block_on(yarp_lite::port::disconnect(&net, "/t11/w", "/t11/r")).unwrap();
    assert!(w.outputs().is_empty());
    assert!(rt.block_on(yarp_lite::port::disconnect(&net, "/t11/w", "/t11/r")).is_err());
}

#[test]
fn a_thousand_ports_and_connections_come_and_go_without_leaking() {
    let (_ns, net) = server();
    let hub = open(&net, "/t12/hub", PortOptions::default());
    // warm up the runtime and name client before counting
    drop(open(&net, "/t12/warm", PortOptions::default()));
    std::thread::sleep(Duration::from_millis(300));
    let before = open_fds();
    let tasks_before = alive_tasks();
    for round in 0..4 {
        let ports: Vec<Port> =
            (0..250).map(|i| open(&net, &format!("/t12/p{round}_{i}"), PortOptions::default())).collect();
        for p in &ports {
            p.connect_to_blocking("/t12/hub", Carrier::FastTcp).unwrap();
        }
        wait_until("inputs", || hub.stats().inputs == 250);
        drop(ports);
        wait_until("inputs gone", || hub.stats().inputs == 0);
    }
    wait_until("sockets closed", || open_fds() <= before + 4);
    // Every connection task ends (other tests share the runtime: allow their few). Memory is
    // checked in `tests/leaks.rs`, which counts every allocation.
    wait_until("tasks ended", || alive_tasks() <= tasks_before + 16);
    let nc = net.client().unwrap();
    assert_eq!(nc.list(Some("/t12/p")).unwrap().len(), 0, "every name unregistered");
}

#[test]
fn blocking_calls_from_async_code_are_refused_not_deadlocked() {
    let (_ns, net) = server();
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    let r = rt.block_on(async { Port::builder("/t13/p").network(&net).open_blocking() });
    assert!(matches!(r, Err(PortError::BlockingInAsync(_))));
}

#[test]
fn udp_streams_and_disconnects_out_of_band() {
    let (_ns, net) = server();
    let w = open(&net, "/t14/w", PortOptions::default());
    let r = open(&net, "/t14/r", PortOptions::default());
    w.connect_to_blocking("/t14/r", Carrier::Udp).unwrap();
    wait_until("udp input", || r.inputs() == vec!["/t14/w".to_string()]);
    // A message larger than one datagram is cut and reassembled.
    let big = Bottle::new().with(yarp_lite::Value::Blob((0..200_000u32).map(|i| i as u8).collect()));
    w.write(&Bottle::from_text("1 2.5 hello").unwrap()).unwrap();
    w.write(&big).unwrap();
    let m = r.read_blocking(Some(Duration::from_secs(5))).unwrap().unwrap();
    assert_eq!(m.bottle().unwrap().to_text(), "1 2.5 hello");
    let m = r.read_blocking(Some(Duration::from_secs(5))).unwrap().unwrap();
    assert_eq!(m.bottle().unwrap(), big);
    // Disconnecting the writer tells the reader through a text connection (`~/t14/w`).
    assert!(w.disconnect_from("/t14/r"));
    wait_until("udp input removed", || r.inputs().is_empty());
}

#[test]
fn flush_returns_once_every_message_is_queued_at_the_readers() {
    let (_ns, net) = server();
    let w = open(&net, "/flush/w", PortOptions::default());
    let r1 = open(&net, "/flush/r1", PortOptions { input: InputPolicy::Fifo(10_000), ..Default::default() });
    let r2 = open(&net, "/flush/r2", PortOptions { input: InputPolicy::Fifo(10_000), ..Default::default() });
    w.connect_to_blocking("/flush/r1", Carrier::Tcp).unwrap();
    w.connect_to_blocking("/flush/r2", Carrier::Tcp).unwrap();
    for round in 0..20 {
        for k in 0..50 {
            w.write(&Bottle::new().with(round * 50 + k)).unwrap();
        }
        w.flush_blocking(Duration::from_secs(5)).unwrap();
        // Acked means queued: both readers hold all 50 without waiting.
        for r in [&r1, &r2] {
            for k in 0..50 {
                let m = r.try_read().unwrap_or_else(|| panic!("round {round}: message {k} not queued after flush"));
                assert_eq!(m.bottle().unwrap().get(0).and_then(|v| v.as_i32()), Some(round * 50 + k));
            }
        }
    }
    // With no output, or a closed port, it returns at once or says why.
    let lonely = open(&net, "/flush/lonely", PortOptions::default());
    lonely.flush_blocking(Duration::from_millis(1)).unwrap();
    lonely.close_blocking().unwrap();
    assert!(lonely.flush_blocking(Duration::from_millis(1)).is_err());
}

/// Threads of this process named `name`.
fn threads_named(name: &str) -> usize {
    std::fs::read_dir("/proc/self/task")
        .map(|d| {
            d.filter_map(|t| std::fs::read_to_string(t.ok()?.path().join("comm")).ok())
                .filter(|c| c.trim() == name)
                .count()
        })
        .unwrap_or(0)
}

#[test]
fn inputs_on_their_own_threads_serve_filtered_queued_streamed_and_admin_messages() {
    let (_ns, net) = server();
    let before = threads_named("yarp-lite input");
    let opts = PortOptions { input_threads: true, read_poll: Duration::from_millis(1), ..Default::default() };
    let s = Port::builder("/t20/rpc").network(&net).options(opts).rpc_server_blocking().unwrap();
    // Requests starting with "inline" are answered on the connection's thread; the others
    // are queued for the reader below.
    s.port().set_request_filter(|req, out| {
        let b = Bottle::decode(req).unwrap_or_default();
        if b.get(0).and_then(|v| v.as_str()) != Some("inline") {
            return false;
        }
        Bottle::new().with("filtered").with(b.len() as i32).encode_into(out);
        true
    });
    let reader = s.port().clone();
    let queued = std::thread::spawn(move || {
        let mut plain = Vec::new();
        while let Ok(Some(m)) = reader.read_blocking(None) {
            let b = m.bottle().unwrap();
            if m.wants_reply() {
                m.reply(&Bottle::new().with("queued").with(b.to_text()));
            } else {
                plain.push(b.to_text());
            }
        }
        plain
    });
    let mut c = RpcClient::connect(&net, "/t20/rpc").unwrap();
    for k in 0..200 {
        let r = c.call(&Bottle::from_text(&format!("inline {k} x")).unwrap()).unwrap();
        assert_eq!(r.to_text(), "filtered 3");
        let r = c.call(&Bottle::from_text(&format!("other {k}")).unwrap()).unwrap();
        assert_eq!(r.to_text(), format!(r#"queued "other {k}""#));
    }
    assert_eq!(threads_named("yarp-lite input"), before + 1, "one thread for the one connection");
    // A streaming writer, and the admin protocol, reach the same port.
    let w = open(&net, "/t20/w", PortOptions::default());
    w.connect_to_blocking("/t20/rpc", Carrier::Tcp).unwrap();
    w.write(&Bottle::from_text("streamed 1").unwrap()).unwrap();
    w.flush_blocking(Duration::from_secs(5)).unwrap();
    let ver = yarp_lite::runtime::handle()
        .block_on(yarp_lite::port::admin_request(&net, "/t20/rpc", &Bottle::from_text("[ver]").unwrap()))
        .unwrap();
    assert_eq!(ver.to_text(), "[ver] 1 2 3");
    // A peer that sends garbage after its handshake loses only its own connection.
    {
        let mut raw = TcpStream::connect(s.port().contact().addr().unwrap()).unwrap();
        let mut hdr = Vec::new();
        yarp_lite::wire::encode_header(Carrier::Tcp, "/evil", &mut hdr);
        raw.write_all(&hdr).unwrap();
        let mut reply = [0u8; 8];
        raw.read_exact(&mut reply).unwrap();
        raw.write_all(&[0xff; 64]).unwrap();
        let mut b = [0u8; 16];
        raw.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        assert!(matches!(raw.read(&mut b), Ok(0) | Err(_)), "closed by the port");
    }
    assert_eq!(c.call(&Bottle::from_text("inline again").unwrap()).unwrap().to_text(), "filtered 2");
    // Closing the port ends every input thread; a client's next call fails at once.
    drop(w);
    s.close_blocking().unwrap();
    let plain = queued.join().unwrap();
    assert_eq!(plain, vec!["streamed 1".to_string()]);
    c.set_timeout(Duration::from_secs(5));
    let t = Instant::now();
    assert!(c.call(&Bottle::from_text("inline late").unwrap()).is_err());
    assert!(t.elapsed() < Duration::from_secs(2), "{:?}", t.elapsed());
    wait_until("input threads gone", || threads_named("yarp-lite input") == before);
}
