//! The hot path of a control loop does not allocate per message: a stamped, typed,
//! fixed-size message written on one thread and read into a preallocated value on another.
//! A counting allocator counts only on the threads that opt in.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::time::Duration;

use serde::{Deserialize, Serialize};
use yarp_lite::name::NameServer;
use yarp_lite::{BufferedPort, Carrier, InputPolicy, Network, Port, Stamp};

struct Counting;
/// `NO_ALLOC_TRACE=1` prints a backtrace for each counted allocation (to find it).
static TRACE: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);
thread_local! {
    static COUNT_HERE: Cell<bool> = const { Cell::new(false) };
    /// Allocations made by this thread while counting.
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

fn count(on: bool) {
    COUNT_HERE.with(|c| c.set(on));
}

fn counted() -> u64 {
    ALLOCS.with(|a| a.get())
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if COUNT_HERE.with(|c| c.get()) {
            ALLOCS.with(|a| a.set(a.get() + 1));
            if TRACE.load(std::sync::atomic::Ordering::Relaxed) {
                COUNT_HERE.with(|c| c.set(false));
                eprintln!("alloc {} bytes at\n{}", l.size(), std::backtrace::Backtrace::force_capture());
                COUNT_HERE.with(|c| c.set(true));
            }
        }
        System.alloc(l)
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        System.dealloc(p, l)
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if COUNT_HERE.with(|c| c.get()) {
            ALLOCS.with(|a| a.set(a.get() + 1));
        }
        System.realloc(p, l, n)
    }
}

#[global_allocator]
static A: Counting = Counting;

#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
struct State {
    q: Vec<f64>,
    dq: Vec<f64>,
    ok: bool,
}

#[test]
fn stamped_typed_write_and_read_into_do_not_allocate() {
    write_and_read_without_allocating(Carrier::Tcp);
}

#[test]
fn the_shm_carrier_does_not_allocate_either() {
    write_and_read_without_allocating(Carrier::Shm);
}

fn write_and_read_without_allocating(carrier: Carrier) {
    TRACE.store(std::env::var_os("NO_ALLOC_TRACE").is_some(), std::sync::atomic::Ordering::Relaxed);
    let ns = yarp_lite::runtime::handle().block_on(NameServer::start("127.0.0.1:0".parse().unwrap(), None)).unwrap();
    let net = Network::with_name_server(ns.addr());
    let (wn, rn) = (format!("/na/{}/w", carrier.name()), format!("/na/{}/r", carrier.name()));
    let w: BufferedPort<State> =
        Port::builder(&wn).network(&net).input(InputPolicy::Latest).buffered_blocking().unwrap();
    let r: BufferedPort<State> =
        Port::builder(&rn).network(&net).input(InputPolicy::Fifo(1000)).buffered_blocking().unwrap();
    w.connect_to_blocking(&rn, carrier).unwrap();
    let (warm, measured) = (300, 700);
    let reader = std::thread::spawn(move || {
        let mut s = State { q: Vec::with_capacity(23), dq: Vec::with_capacity(23), ok: false };
        for i in 0..warm + measured {
            if i == warm {
                count(true);
            }
            let stamp = r.read_into(&mut s, Some(Duration::from_secs(5))).unwrap().expect("message");
            assert_eq!(stamp.count as f64, s.q[0]);
        }
        count(false);
        counted()
    });
    let mut s = State { q: vec![0.0; 23], dq: vec![0.0; 23], ok: true };
    for i in 0..warm + measured {
        if i == warm {
            count(true);
        }
        s.q[0] = i as f64;
        w.write_stamped(&s, Stamp::new(i, 1000.0 + i as f64 * 1e-3)).unwrap();
        // a 1 kHz-like pace: the point is steady state, not speed
        std::thread::sleep(Duration::from_micros(300));
    }
    count(false);
    let writer_allocs = counted();
    let reader_allocs = reader.join().unwrap();
    // The reader allocates nothing. The writer only grows its frame pool when more frames are
    // in flight at once than ever before: at most 64 frames (an Arc and a buffer each), never
    // one per message.
    assert_eq!(reader_allocs, 0, "reader allocations over {measured} messages");
    assert!(writer_allocs <= 2 * 64, "writer made {writer_allocs} allocations over {measured} messages");
}
