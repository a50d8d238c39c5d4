//! Real-time set-up for the thread that owns a robot's clock: a [`crate::nws::Host`]'s clock
//! thread, or an application's control loop run in real time.
//!
//! Real time on a general-purpose OS, let alone a VM, loses ticks to three things; each has a
//! remedy in [`RealtimeOptions`], applied by [`RealtimeScope::apply`] and undone when the
//! scope drops:
//! - the scheduler running something else on our CPU: `SCHED_FIFO`
//!   ([`RealtimeOptions::fifo_priority`]) and a pinned CPU ([`RealtimeOptions::cpu`]);
//! - page faults: `mlockall` ([`RealtimeOptions::lock_memory`]);
//! - slow wake-ups from sleep. A CPU that idles halts, and waking a halted (virtual) CPU takes
//!   hundreds of microseconds to milliseconds. Holding `/dev/cpu_dma_latency` at 0 makes the
//!   idle loop poll instead of halting ([`RealtimeOptions::poll_idle`]); spinning through the
//!   end of every period ([`RealtimeOptions::spin_us`], `wbi::time::sleep_until`) does it in
//!   user space.
//!
//! What no option can remove is the machine taking the CPU away (a hypervisor descheduling
//! the virtual CPU): [`probe_stalls`] measures how often that happens here.

use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

/// How a real-time loop asks the OS for timely ticks. Each measure the OS refuses (not root,
/// not Linux) is reported in [`RealtimeSetup::refused`] and the loop goes on without it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeOptions {
    /// Lock the process's memory (`mlockall`), so that no tick waits for a page fault.
    pub lock_memory: bool,
    /// Run the clock thread under `SCHED_FIFO` at this priority (1-99; 0 leaves the
    /// scheduler alone). Linux's real-time throttling (`sched_rt_runtime_us`, 95 % by default)
    /// still applies, so a runaway loop cannot lock the machine up.
    pub fifo_priority: i32,
    /// Pin the clock thread to this CPU.
    pub cpu: Option<usize>,
    /// Keep idle CPUs polling rather than halting, through the PM QoS request
    /// `/dev/cpu_dma_latency = 0` held while the scope lives, so that the wake-up at every
    /// tick takes microseconds.
    pub poll_idle: bool,
    /// Busy-wait this long (µs) before each deadline instead of sleeping: sleeps overshoot.
    pub spin_us: u64,
}

impl Default for RealtimeOptions {
    /// Every measure on, with a 200 µs spin: the configuration measured best on a 2-core VM
    /// (docs/benchmarks.md).
    fn default() -> Self {
        RealtimeOptions { lock_memory: true, fifo_priority: 80, cpu: None, poll_idle: true, spin_us: 200 }
    }
}

impl RealtimeOptions {
    /// No OS measure, only the 200 µs spin before each deadline: what a loop gets without
    /// privileges, and what tests use so as not to lock the test binary's memory.
    pub fn none() -> RealtimeOptions {
        RealtimeOptions { lock_memory: false, fifo_priority: 0, cpu: None, poll_idle: false, spin_us: 200 }
    }

    /// The spin before each deadline.
    pub fn spin(&self) -> Duration {
        Duration::from_micros(self.spin_us)
    }

    /// Checks the values (a priority within 0-99).
    pub fn validate(&self) -> Result<(), String> {
        if !(0..=99).contains(&self.fifo_priority) {
            return Err(format!("realtime.fifo_priority = {} must be within 0-99 (0: none)", self.fifo_priority));
        }
        if self.spin_us > 1_000_000 {
            return Err(format!("realtime.spin_us = {} is over a second", self.spin_us));
        }
        Ok(())
    }
}

/// The OS measures of a real-time scope, by name (`mlockall`, `SCHED_FIFO 80`, `cpu 1`,
/// `poll idle`).
#[derive(Clone, Debug, PartialEq, Eq, Default, Serialize)]
pub struct RealtimeSetup {
    /// Measures in force.
    pub applied: Vec<String>,
    /// Measures the OS refused, each with its reason.
    pub refused: Vec<String>,
}

/// The measures of [`RealtimeOptions`], in force on the calling thread (and, for `mlockall`
/// and the idle-poll request, the process) until dropped, when the thread's scheduler and
/// affinity are restored and the memory unlocked. Drop it on the thread that applied it.
pub struct RealtimeScope {
    guard: os::RealtimeGuard,
}

impl RealtimeScope {
    /// Applies the measures; says which were applied and which the OS refused.
    pub fn apply(opts: &RealtimeOptions) -> (RealtimeScope, RealtimeSetup) {
        let guard = os::RealtimeGuard::apply(opts);
        let setup = guard.setup.clone();
        (RealtimeScope { guard }, setup)
    }

    /// What was applied and refused.
    pub fn setup(&self) -> &RealtimeSetup {
        &self.guard.setup
    }
}

/// What [`probe_stalls`] saw: how often a thread that never sleeps lost the CPU.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize)]
pub struct StallProbe {
    /// Seconds probed.
    pub duration: f64,
    /// Gaps between consecutive clock reads longer than 0.5 ms.
    pub over_500us: u64,
    /// Gaps longer than 1 ms (a 1 kHz tick missed, whatever the program does).
    pub over_1ms: u64,
    /// The longest gap (s).
    pub longest: f64,
}

/// Spins for `duration` reading the clock and records the gaps: the stalls this machine
/// imposes on any program (hypervisor, interrupts, other tasks), which no real-time loop can
/// avoid. Run it with the loop's [`RealtimeOptions`] to compare like with like (a spinning
/// `SCHED_FIFO` thread would be throttled by the kernel, so it probes under the normal
/// scheduler with the other measures).
pub fn probe_stalls(duration: Duration, opts: Option<&RealtimeOptions>) -> (StallProbe, RealtimeSetup) {
    let scope = opts.map(|o| RealtimeScope::apply(&RealtimeOptions { fifo_priority: 0, ..*o }));
    let setup = scope.as_ref().map(|(_, s)| s.clone()).unwrap_or_default();
    let start = Instant::now();
    let mut last = start;
    let mut p = StallProbe { duration: duration.as_secs_f64(), ..Default::default() };
    while last - start < duration {
        let now = Instant::now();
        let gap = now - last;
        if gap > Duration::from_micros(500) {
            p.over_500us += 1;
            if gap > Duration::from_millis(1) {
                p.over_1ms += 1;
            }
            p.longest = p.longest.max(gap.as_secs_f64());
        }
        last = now;
    }
    drop(scope);
    (p, setup)
}

#[cfg(target_os = "linux")]
mod os {
    //! The Linux calls behind [`super::RealtimeOptions`].
    use super::{RealtimeOptions, RealtimeSetup};
    use std::io::Write;

    /// Holds the measures in force and undoes them when dropped.
    pub struct RealtimeGuard {
        pub setup: RealtimeSetup,
        locked: bool,
        old_sched: Option<(i32, libc::sched_param)>,
        old_affinity: Option<libc::cpu_set_t>,
        /// The PM QoS request lasts while this file stays open.
        _latency_request: Option<std::fs::File>,
    }

    fn last_os_error() -> String {
        std::io::Error::last_os_error().to_string()
    }

    impl RealtimeGuard {
        pub fn apply(opts: &RealtimeOptions) -> Self {
            let mut setup = RealtimeSetup::default();
            let mut locked = false;
            if opts.lock_memory {
                // SAFETY: mlockall takes flags only and touches no Rust-visible memory.
                if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
                    locked = true;
                    setup.applied.push("mlockall".into());
                } else {
                    setup.refused.push(format!("mlockall: {}", last_os_error()));
                }
            }
            let mut old_affinity = None;
            if let Some(cpu) = opts.cpu {
                // SAFETY: cpu_set_t is plain data; the calls get its true size; pid 0 is this thread.
                unsafe {
                    let mut old: libc::cpu_set_t = std::mem::zeroed();
                    let size = std::mem::size_of::<libc::cpu_set_t>();
                    let mut set: libc::cpu_set_t = std::mem::zeroed();
                    if cpu >= 8 * size {
                        setup.refused.push(format!("cpu {cpu}: beyond the CPU set"));
                    } else if libc::sched_getaffinity(0, size, &mut old) != 0 {
                        setup.refused.push(format!("cpu {cpu}: {}", last_os_error()));
                    } else {
                        libc::CPU_SET(cpu, &mut set);
                        if libc::sched_setaffinity(0, size, &set) == 0 {
                            old_affinity = Some(old);
                            setup.applied.push(format!("cpu {cpu}"));
                        } else {
                            setup.refused.push(format!("cpu {cpu}: {}", last_os_error()));
                        }
                    }
                }
            }
            let mut old_sched = None;
            if opts.fifo_priority > 0 {
                let prio = opts.fifo_priority;
                // SAFETY: sched_param is plain data; pid 0 is the calling thread.
                unsafe {
                    let mut old_param: libc::sched_param = std::mem::zeroed();
                    let old_policy = libc::sched_getscheduler(0);
                    libc::sched_getparam(0, &mut old_param);
                    let param = libc::sched_param { sched_priority: prio };
                    if libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0 {
                        old_sched = Some((old_policy, old_param));
                        setup.applied.push(format!("SCHED_FIFO {prio}"));
                    } else {
                        setup.refused.push(format!("SCHED_FIFO {prio}: {}", last_os_error()));
                    }
                }
            }
            let mut latency_request = None;
            if opts.poll_idle {
                let request = std::fs::OpenOptions::new()
                    .write(true)
                    .open("/dev/cpu_dma_latency")
                    .and_then(|mut f| f.write_all(&0i32.to_ne_bytes()).map(|_| f));
                match request {
                    Ok(f) => {
                        latency_request = Some(f);
                        setup.applied.push("poll idle".into());
                    }
                    Err(e) => setup.refused.push(format!("poll idle (/dev/cpu_dma_latency): {e}")),
                }
            }
            RealtimeGuard { setup, locked, old_sched, old_affinity, _latency_request: latency_request }
        }
    }

    impl Drop for RealtimeGuard {
        fn drop(&mut self) {
            // SAFETY: restores what `apply` saved; the scope is dropped on the thread that
            // applied it (its documented contract).
            unsafe {
                if let Some((policy, param)) = self.old_sched {
                    libc::sched_setscheduler(0, policy, &param);
                }
                if let Some(set) = self.old_affinity {
                    libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
                }
                if self.locked {
                    libc::munlockall();
                }
            }
        }
    }
}

#[cfg(not(target_os = "linux"))]
mod os {
    //! Elsewhere every measure is refused.
    use super::{RealtimeOptions, RealtimeSetup};

    pub struct RealtimeGuard {
        pub setup: RealtimeSetup,
    }

    impl RealtimeGuard {
        pub fn apply(opts: &RealtimeOptions) -> Self {
            let mut setup = RealtimeSetup::default();
            let wanted = [
                (opts.lock_memory, "mlockall"),
                (opts.fifo_priority > 0, "SCHED_FIFO"),
                (opts.cpu.is_some(), "cpu"),
                (opts.poll_idle, "poll idle"),
            ];
            for (on, name) in wanted {
                if on {
                    setup.refused.push(format!("{name}: not supported on this OS"));
                }
            }
            RealtimeGuard { setup }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The calling thread's scheduling policy.
    #[cfg(target_os = "linux")]
    fn sched_policy() -> i32 {
        // SAFETY: a query of the calling thread.
        unsafe { libc::sched_getscheduler(0) }
    }

    #[test]
    #[cfg(target_os = "linux")]
    fn every_measure_is_applied_or_refused_and_the_thread_is_restored() {
        // On a thread of its own: SCHED_FIFO and the affinity are the thread's.
        std::thread::spawn(|| {
            let before = sched_policy();
            let opts = RealtimeOptions { lock_memory: false, cpu: Some(0), ..Default::default() };
            let (scope, setup) = RealtimeScope::apply(&opts);
            assert_eq!(setup.applied.len() + setup.refused.len(), 3, "SCHED_FIFO, cpu 0, poll idle: {setup:?}");
            if setup.applied.iter().any(|m| m.starts_with("SCHED_FIFO")) {
                assert_eq!(sched_policy(), libc::SCHED_FIFO);
            }
            drop(scope);
            assert_eq!(sched_policy(), before, "the scheduler is restored");
            // Nothing asked, nothing applied or refused.
            let (_, none) = RealtimeScope::apply(&RealtimeOptions::none());
            assert!(none.applied.is_empty() && none.refused.is_empty(), "{none:?}");
        })
        .join()
        .unwrap();
    }

    #[test]
    fn bad_options_are_named() {
        let e = RealtimeOptions { fifo_priority: 100, ..Default::default() }.validate().unwrap_err();
        assert!(e.contains("fifo_priority"), "{e}");
        assert!(RealtimeOptions::default().validate().is_ok());
    }

    #[test]
    fn the_stall_probe_spins_for_its_duration() {
        let t0 = Instant::now();
        let (p, setup) = probe_stalls(Duration::from_millis(50), None);
        assert!(t0.elapsed() >= Duration::from_millis(50));
        assert!(p.over_1ms <= p.over_500us && setup.applied.is_empty());
        assert!(p.longest >= 0.0);
    }
}
