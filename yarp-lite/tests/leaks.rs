//! Ports and connections that come and go give all their memory back: a global allocator
//! counts the bytes live in the whole process (runtime threads included) between rounds.
//! Resident memory alone cannot tell a leak from the allocator keeping freed pages.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicIsize, Ordering};
use std::time::{Duration, Instant};

use yarp_lite::{Bottle, Carrier, Network, Port};

mod common;
use common::net::{server, wait_until};

struct Counting;
static LIVE: AtomicIsize = AtomicIsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        LIVE.fetch_add(l.size() as isize, Ordering::Relaxed);
        System.alloc(l)
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        LIVE.fetch_sub(l.size() as isize, Ordering::Relaxed);
        System.dealloc(p, l)
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        LIVE.fetch_add(n as isize - l.size() as isize, Ordering::Relaxed);
        System.realloc(p, l, n)
    }
}

#[global_allocator]
static A: Counting = Counting;

/// The tests here count the whole process's live bytes: they take turns.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// One round: `n` ports each connect to the hub with `carrier`, send one message, and go.
fn round(net: &Network, hub: &Port, tag: &str, n: usize, carrier: Carrier) {
    let ports: Vec<Port> =
        (0..n).map(|i| Port::builder(&format!("/lk/{tag}_{i}")).network(net).open_blocking().unwrap()).collect();
    for p in &ports {
        p.connect_to_blocking("/lk/hub", carrier).unwrap();
        p.write(&Bottle::new().with(1).with("x")).unwrap();
    }
    for _ in 0..n {
        hub.read_blocking(Some(Duration::from_secs(10))).unwrap().expect("message");
    }
    drop(ports);
    wait_until("inputs gone", || hub.stats().inputs == 0);
}

#[test]
fn ports_and_connections_that_come_and_go_leak_no_memory() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (_ns, net) = server();
    let hub = Port::builder("/lk/hub").network(&net).input(yarp_lite::InputPolicy::Fifo(1000)).open_blocking().unwrap();
    // Warm-up rounds fill what is kept on purpose (buffer pools, runtime queues, name cache).
    for (k, carrier) in [Carrier::Tcp, Carrier::FastTcp, Carrier::Shm].into_iter().enumerate() {
        round(&net, &hub, &format!("warm{k}"), 100, carrier);
    }
    std::thread::sleep(Duration::from_millis(300));
    let mut live = Vec::new();
    for r in 0..6 {
        let carrier = [Carrier::Tcp, Carrier::FastTcp, Carrier::Shm][r % 3];
        let t = Instant::now();
        round(&net, &hub, &format!("r{r}"), 250, carrier);
        eprintln!("round {r} {carrier:?}: {:?}, live {}", t.elapsed(), LIVE.load(Ordering::Relaxed));
        // Connection tasks end a little after their sockets close.
        std::thread::sleep(Duration::from_millis(200));
        live.push(LIVE.load(Ordering::Relaxed));
    }
    // 250 ports and connections a round: even 1 KiB left by each would add 250 KiB a round.
    let growth = live[5] - live[2];
    assert!(growth < 256 * 1024, "live heap grew by {growth} bytes over three rounds: {live:?}");
}

#[test]
fn a_large_message_reserves_memory_as_its_bytes_arrive_not_as_its_header_declares() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    use std::io::{Read, Write};
    let (_ns, net) = server();
    let p = Port::builder("/lk/large").network(&net).max_message(64 << 20).open_blocking().unwrap();
    let mut conns = Vec::new();
    let before = LIVE.load(Ordering::Relaxed);
    // Four peers each announce a 60 MB message and send 1000 bytes of it.
    for i in 0..4 {
        let mut s = std::net::TcpStream::connect(p.contact().addr().unwrap()).unwrap();
        let mut hello = Vec::new();
        yarp_lite::wire::encode_header(Carrier::Tcp, &format!("/lk/liar{i}"), &mut hello);
        s.write_all(&hello).unwrap();
        let mut reply = [0u8; 8];
        s.read_exact(&mut reply).unwrap();
        let mut header = Vec::new();
        yarp_lite::wire::encode_message_header(
            &mut header,
            |o| yarp_lite::wire::encode_data_command(false, None, o),
            60 << 20,
        );
        s.write_all(&header).unwrap();
        s.write_all(&[0u8; 1000]).unwrap();
        conns.push(s);
    }
    wait_until("the inputs", || p.stats().inputs == 4);
    std::thread::sleep(Duration::from_millis(300));
    let grown = LIVE.load(Ordering::Relaxed) - before;
    eprintln!("4 announced 60 MB messages hold {grown} live bytes");
    // Each connection may hold its read buffer and one step (1 MiB) beyond what arrived;
    // reserving what the headers declare would be 240 MB.
    assert!(grown < 12 << 20, "{grown} bytes live for 4000 bytes received");
    drop(conns);
    wait_until("the inputs to go", || p.stats().inputs == 0);
}

#[test]
fn rpc_servers_dropped_with_requests_unread_give_back_every_byte() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (_ns, net) = server();
    let round = |k: usize| {
        let name = format!("/lk/rpc{k}");
        let server = Port::builder(&name).network(&net).rpc_server_blocking().unwrap();
        let mut client = yarp_lite::RpcClient::connect(&net, &name).unwrap();
        client.set_timeout(Duration::from_secs(3));
        let call = std::thread::spawn(move || client.call(&Bottle::new().with("unread")).is_err());
        wait_until("the request to queue", || server.port().stats().received == 1);
        drop(server);
        assert!(call.join().unwrap(), "the client got an error");
    };
    for k in 0..10 {
        round(k); // warm-up: pools, runtime queues, the name cache
    }
    std::thread::sleep(Duration::from_millis(200));
    let mut live = Vec::new();
    for r in 0..4 {
        for k in 0..30 {
            round(100 + r * 30 + k);
        }
        std::thread::sleep(Duration::from_millis(200));
        live.push(LIVE.load(Ordering::Relaxed));
    }
    eprintln!("live bytes after each 30 rounds: {live:?}");
    // A leaked server (its Core, queue and buffers) holds tens of kilobytes: 30 a round would
    // show as a steady climb.
    let growth = live[3] - live[1];
    assert!(growth < 64 * 1024, "live heap grew by {growth} bytes over 60 rounds: {live:?}");
}
