//! A global allocator that counts the allocations of the calling thread inside [`count`], for
//! the tests that check a hot path allocates nothing. Include it as `mod counting_alloc`
//! (through `#[path]`); it installs itself as the test binary's global allocator.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;
thread_local! {
    static ON: Cell<bool> = const { Cell::new(false) };
    static N: Cell<u64> = const { Cell::new(0) };
}
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if ON.with(|c| c.get()) {
            N.with(|n| n.set(n.get() + 1));
        }
        System.alloc(l)
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        System.dealloc(p, l)
    }
}
#[global_allocator]
static A: Counting = Counting;

/// Runs `f` and returns its result with the allocations this thread made meanwhile.
pub fn count<R>(f: impl FnOnce() -> R) -> (R, u64) {
    let before = N.with(|n| n.get());
    ON.with(|c| c.set(true));
    let r = f();
    ON.with(|c| c.set(false));
    (r, N.with(|n| n.get()) - before)
}
