//! Time: the robot's clock ([`Time`]), and the two wall-clock helpers every loop that keeps
//! a period needs (the controllers' runner, a device host's clock thread).

use std::time::{Duration, Instant};

/// Seconds on the robot's clock (wall or simulated).
#[derive(Clone, Copy, Debug, PartialEq, PartialOrd, Default)]
pub struct Time(pub f64);

/// Sleeps until `deadline`: the OS sleep for all but the last `spin`, then a busy wait
/// through it, since a sleep overshoots (by hundreds of microseconds on a VM) and a spin
/// does not. Returns at once if the deadline has passed.
pub fn sleep_until(deadline: Instant, spin: Duration) {
    let now = Instant::now();
    if deadline > now + spin {
        std::thread::sleep(deadline - now - spin);
    }
    while Instant::now() < deadline {
        std::hint::spin_loop();
    }
}

/// CPU time the calling thread has used (`CLOCK_THREAD_CPUTIME_ID`); `None` where the OS
/// does not tell. A tick that finished late yet used less CPU than its period was kept off
/// the CPU (a stall of the machine), not slowed by its own work.
pub fn thread_cpu_time() -> Option<Duration> {
    #[cfg(target_os = "linux")]
    {
        let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
        // SAFETY: writes one timespec we own.
        if unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) } == 0 {
            return Some(Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32));
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sleep_until_never_returns_early_and_a_past_deadline_returns_at_once() {
        for spin in [Duration::ZERO, Duration::from_micros(200), Duration::from_millis(5)] {
            let deadline = Instant::now() + Duration::from_millis(2);
            sleep_until(deadline, spin);
            assert!(Instant::now() >= deadline, "spin {spin:?}");
        }
        let past = Instant::now();
        std::thread::sleep(Duration::from_millis(1));
        let t0 = Instant::now();
        sleep_until(past, Duration::from_micros(200));
        // A liveness bound, generous: no sleep was taken.
        assert!(t0.elapsed() < Duration::from_millis(500));
    }

    #[test]
    fn thread_cpu_time_counts_this_threads_work_not_its_sleep() {
        let Some(a) = thread_cpu_time() else { return };
        std::thread::sleep(Duration::from_millis(30));
        let b = thread_cpu_time().unwrap();
        let mut x = 0u64;
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_millis(30) {
            x = std::hint::black_box(x.wrapping_add(1));
        }
        let c = thread_cpu_time().unwrap();
        // The sleep used (almost) no CPU; the spin used some.
        assert!(b - a < Duration::from_millis(15), "{:?}", b - a);
        assert!(c > b, "{x}");
    }
}
