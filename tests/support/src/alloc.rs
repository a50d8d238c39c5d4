//! A global allocator that counts the calling thread's allocations inside [`count`], for
//! the tests that check that a hot path allocates nothing. A test binary installs it with
//!
//! ```
//! #[global_allocator]
//! static ALLOC: test_support::alloc::Counting = test_support::alloc::Counting;
//!
//! fn main() {
//!     let (sum, allocations) = test_support::alloc::count(|| vec![1u64, 2, 3].iter().sum::<u64>());
//!     assert_eq!((sum, allocations), (6, 1));
//!     let (_, none) = test_support::alloc::count(|| 1 + 2);
//!     assert_eq!(none, 0);
//! }
//! ```

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// The system allocator, counting the allocations a thread makes inside [`count`].
pub struct Counting;

thread_local! {
    static ON: Cell<bool> = const { Cell::new(false) };
    static N: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: every call is forwarded to the system allocator unchanged; the counters are
// thread-local cells that never allocate.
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

/// Runs `f` and returns its result with the allocations this thread made meanwhile.
///
/// # Panics
/// If the binary's global allocator is not [`Counting`]: every count would then be 0, and a
/// test asserting none would pass whatever the code did.
pub fn count<R>(f: impl FnOnce() -> R) -> (R, u64) {
    assert!(installed(), "test_support::alloc::Counting is not this binary's #[global_allocator]");
    let before = N.with(|n| n.get());
    ON.with(|c| c.set(true));
    let r = f();
    ON.with(|c| c.set(false));
    (r, N.with(|n| n.get()) - before)
}

/// Whether [`Counting`] is the global allocator: a probe allocation is counted.
fn installed() -> bool {
    let before = N.with(|n| n.get());
    ON.with(|c| c.set(true));
    drop(std::hint::black_box(Box::new(0u64)));
    ON.with(|c| c.set(false));
    let after = N.with(|n| n.get());
    N.with(|n| n.set(before));
    after > before
}
