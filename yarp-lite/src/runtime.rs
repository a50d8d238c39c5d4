//! The library's own tokio runtime: every socket and background task lives on it, so blocking
//! callers (a 1 kHz control thread) never need to own a runtime, and async callers on any
//! runtime can await the same objects.

use std::future::Future;
use std::sync::OnceLock;

static RUNTIME: OnceLock<tokio::runtime::Runtime> = OnceLock::new();

/// The shared runtime (two worker threads named `yarp-lite`, or `$YARP_LITE_WORKERS`),
/// created on first use.
pub fn handle() -> tokio::runtime::Handle {
    RUNTIME
        .get_or_init(|| {
            tokio::runtime::Builder::new_multi_thread()
                .worker_threads(workers())
                .thread_name("yarp-lite")
                .enable_all()
                .build()
                .expect("cannot start the yarp-lite runtime")
        })
        .handle()
        .clone()
}

/// Worker threads: `$YARP_LITE_WORKERS` when it is a number in 1..=64, else 2.
fn workers() -> usize {
    std::env::var("YARP_LITE_WORKERS")
        .ok()
        .and_then(|v| v.trim().parse().ok())
        .filter(|n| (1..=64).contains(n))
        .unwrap_or(2)
}

/// Error from a blocking call made where blocking is not allowed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("a blocking yarp-lite call was made from inside an async task; use the async method instead")]
pub struct BlockingInAsync;

/// Runs `f` to completion on the shared runtime from a plain thread.
pub fn block_on<F: Future + Send>(f: F) -> Result<F::Output, BlockingInAsync>
where
    F::Output: Send,
{
    if tokio::runtime::Handle::try_current().is_ok() {
        return Err(BlockingInAsync);
    }
    Ok(handle().block_on(f))
}
