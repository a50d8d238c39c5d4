//! # test-support: what the tests of every crate share
//!
//! - [`refs`]: the references a test compares against, found or reported missing. A test
//!   that needs one is `#[ignore = "needs <what>"]`, so that a plain `cargo test` counts it
//!   as ignored on every machine, and calls the matching `require_*` first, which panics
//!   with how to install the reference when it runs (`-- --include-ignored`) without it.
//! - [`process`]: child processes killed when their guard drops, and polling with a bound.
//! - [`yarp_tools`]: real YARP's command-line tools pointed at a given name server through a
//!   private `YARP_CONFIG_HOME`, and a wait for a port to be registered and listening, asked
//!   of YARP's own `yarp name query`.
//! - [`netns`]: network namespaces made for a test and removed after it (real `yarpserver`
//!   uses multicast; several hosts on one machine).
//! - [`alloc`]: a global allocator that counts the calling thread's allocations.
//! - [`captures`]: the recorded real-YARP traffic, parsed.
//! - [`modules`]: a crate's module graph from its sources, and its cycles.
//! - [`rates`]: the plain harness of the step benchmarks (rates in rounds, the median kept).
//!
//! It depends on none of the workspace's crates, so that it can check them all.

pub mod alloc;
pub mod captures;
pub mod modules;
pub mod netns;
pub mod process;
pub mod rates;
pub mod refs;
pub mod yarp_tools;
