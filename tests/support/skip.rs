//! What a test does when a reference it compares against (real YARP, `pin`, `icub-models`)
//! is missing. Shared by every crate's tests through `#[path]`.

/// Skips the rest of a test for `why`, saying so on the terminal even while cargo captures
/// the test's output (a direct write to stderr, not `eprintln!`). Under `CI=true` a missing
/// reference fails the test instead: in CI, skipped is not passed.
pub fn skip(why: &str) {
    if std::env::var("CI").is_ok_and(|v| v == "true" || v == "1") {
        panic!("CI=true and a reference is missing: {why}");
    }
    use std::io::Write;
    let _ = writeln!(std::io::stderr(), "SKIPPED {}: {why}", std::thread::current().name().unwrap_or("test"));
}
