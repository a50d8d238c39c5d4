//! Running the simulator: in lockstep (as fast as it computes, deterministic) or against the
//! wall clock at the physics rate, with overruns counted and explained.
//!
//! Real time on a general-purpose OS, let alone a VM, loses ticks to three things; each has a
//! remedy in [`RealtimeOptions`], applied for the run and undone after it:
//! - the scheduler running something else on our CPU: `SCHED_FIFO` ([`RealtimeOptions::fifo_priority`])
//!   and a pinned CPU ([`RealtimeOptions::cpu`]);
//! - page faults: `mlockall` ([`RealtimeOptions::lock_memory`]);
//! - slow wake-ups from sleep. A CPU that idles halts, and waking a halted (virtual) CPU takes
//!   hundreds of microseconds to milliseconds. Holding `/dev/cpu_dma_latency` at 0 makes the
//!   idle loop poll instead of halting ([`RealtimeOptions::poll_idle`]); spinning through the
//!   end of every period ([`RealtimeOptions::spin`]) does it in user space.
//!
//! What no option can remove is the machine taking the CPU away (a hypervisor descheduling the
//! virtual CPU). [`RunStats`] tells those ticks ([`RunStats::stalls`]: the tick's work used
//! less CPU time than a period, yet finished late) from ticks whose work itself was too long
//! ([`RunStats::compute_overruns`]).

use std::time::{Duration, Instant};

use crate::{SimError, SimRobot};

/// How simulated time relates to the wall clock.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ClockMode {
    /// The simulation advances only when stepped; as fast as the machine allows.
    Lockstep,
    /// One step per period of the wall clock.
    Realtime(RealtimeOptions),
}

/// How the real-time loop asks the OS for timely ticks. Each measure that the OS refuses (not
/// root, not Linux) is reported in [`RealtimeSetup::refused`] and the run goes on without it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RealtimeOptions {
    /// Lock the process's memory (`mlockall`), so that no tick waits for a page fault.
    pub lock_memory: bool,
    /// Run the stepping thread under `SCHED_FIFO` at this priority (1-99). Linux's real-time
    /// throttling (`sched_rt_runtime_us`, 95 % by default) still applies, so a runaway
    /// controller cannot lock the machine up.
    pub fifo_priority: Option<i32>,
    /// Pin the stepping thread to this CPU.
    pub cpu: Option<usize>,
    /// Keep idle CPUs polling rather than halting, through the PM QoS request
    /// `/dev/cpu_dma_latency = 0` held for the run, so that the wake-up at every tick takes
    /// microseconds.
    pub poll_idle: bool,
    /// Busy-wait this long before each deadline instead of sleeping: sleeps overshoot.
    pub spin: Duration,
}

impl Default for RealtimeOptions {
    /// Every measure on, with a 200 µs spin: the configuration measured best on a 2-core VM
    /// (docs/benchmarks.md).
    fn default() -> Self {
        RealtimeOptions {
            lock_memory: true,
            fifo_priority: Some(80),
            cpu: None,
            poll_idle: true,
            spin: Duration::from_micros(200),
        }
    }
}

/// What a run measured.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct RunStats {
    /// Steps taken.
    pub steps: u64,
    /// Simulated time covered (s).
    pub sim_time: f64,
    /// Wall time taken (s).
    pub wall_time: f64,
    /// Real-time mode: ticks whose step (and callback) finished after the next tick was due.
    pub overruns: u64,
    /// Overruns whose work took less CPU time than one period: the thread did not run for
    /// part of the tick (preempted, or its CPU taken by the machine). `overruns − stalls` are
    /// the ticks whose computation itself did not fit.
    pub stalls: u64,
    /// Longest step plus callback, wall time (s).
    pub max_step: f64,
    /// Median step plus callback, wall time (s), to 1 µs.
    pub p50_step: f64,
    /// 99th percentile of step plus callback, wall time (s), to 1 µs.
    pub p99_step: f64,
    /// 99.9th percentile of step plus callback, wall time (s), to 1 µs.
    pub p999_step: f64,
    /// Real-time mode: the latest a tick finished past its deadline (s); 0 if none was late.
    pub max_lateness: f64,
    /// Real-time mode: which OS measures were applied and which refused.
    pub setup: RealtimeSetup,
}

impl RunStats {
    /// Simulated time per wall time.
    pub fn real_time_factor(&self) -> f64 {
        if self.wall_time > 0.0 {
            self.sim_time / self.wall_time
        } else {
            f64::INFINITY
        }
    }

    /// Overruns whose computation was longer than a period.
    pub fn compute_overruns(&self) -> u64 {
        self.overruns - self.stalls
    }
}

/// The OS measures of a real-time run, by name (`mlockall`, `SCHED_FIFO 80`, `cpu 1`,
/// `poll idle`).
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct RealtimeSetup {
    /// Measures in force for the run.
    pub applied: Vec<String>,
    /// Measures the OS refused, each with its reason.
    pub refused: Vec<String>,
}

/// The real-time measures of [`RealtimeOptions`], in force on the calling thread (and, for
/// `mlockall` and the idle-poll request, the process) until dropped: for loops other than
/// [`run`]'s, such as a device host's clock thread.
pub struct RealtimeScope {
    _guard: os::RealtimeGuard,
}

impl RealtimeScope {
    /// Applies the measures; says which were applied and which the OS refused.
    pub fn apply(opts: &RealtimeOptions) -> (RealtimeScope, RealtimeSetup) {
        let g = os::RealtimeGuard::apply(opts);
        let setup = g.setup.clone();
        (RealtimeScope { _guard: g }, setup)
    }
}

/// What [`run`] steps: the simulator itself, or something that holds one (the Whole-Body
/// Interface over it, `crate::whole_body`).
pub trait HoldsSim {
    /// The simulator.
    fn sim(&mut self) -> Result<&mut SimRobot, SimError>;
}

impl HoldsSim for SimRobot {
    fn sim(&mut self) -> Result<&mut SimRobot, SimError> {
        Ok(self)
    }
}

/// Runs `robot`'s simulator for `duration` seconds of simulated time. `before_step` runs
/// before every step (a controller reading sensors and writing references, for instance).
pub fn run<R: HoldsSim>(
    robot: &mut R,
    mode: ClockMode,
    duration: f64,
    mut before_step: impl FnMut(&mut R) -> Result<(), SimError>,
) -> Result<RunStats, SimError> {
    if !(duration.is_finite() && duration >= 0.0) {
        return Err(SimError::Config(format!("duration {duration} must be finite and ≥ 0")));
    }
    let dt = robot.sim()?.dt();
    let steps = (duration / dt).round() as u64;
    let period = Duration::from_secs_f64(dt);
    let mut stats = RunStats::default();
    let mut histogram = StepHistogram::new();
    // Undone when dropped, whatever way the loop ends.
    let guard = match mode {
        ClockMode::Lockstep => None,
        ClockMode::Realtime(opts) => {
            let g = os::RealtimeGuard::apply(&opts);
            stats.setup = g.setup.clone();
            Some((g, opts.spin))
        }
    };
    let start = Instant::now();
    let mut next = start + period;
    for _ in 0..steps {
        let t0 = Instant::now();
        let cpu0 = guard.as_ref().and_then(|_| os::thread_cpu_time());
        before_step(robot)?;
        robot.sim()?.step()?;
        let now = Instant::now();
        let work = now - t0;
        histogram.record(work);
        stats.max_step = stats.max_step.max(work.as_secs_f64());
        stats.steps += 1;
        if let Some((_, spin)) = &guard {
            if now > next {
                // Late: count it and start a new schedule rather than bursting to catch up.
                stats.overruns += 1;
                stats.max_lateness = stats.max_lateness.max((now - next).as_secs_f64());
                if let (Some(c0), Some(c1)) = (cpu0, os::thread_cpu_time()) {
                    if c1.saturating_sub(c0) < period {
                        stats.stalls += 1;
                    }
                }
                next = now + period;
            } else {
                sleep_until(next, *spin);
                next += period;
            }
        }
    }
    stats.wall_time = start.elapsed().as_secs_f64();
    stats.sim_time = steps as f64 * dt;
    stats.p50_step = histogram.quantile(0.5);
    stats.p99_step = histogram.quantile(0.99);
    stats.p999_step = histogram.quantile(0.999);
    drop(guard);
    Ok(stats)
}

/// What [`probe_stalls`] saw: how often a thread that never sleeps lost the CPU.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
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
/// imposes on any program (hypervisor, interrupts, other tasks), which no real-time loop
/// can avoid. Run it with the same [`RealtimeOptions`] as the loop to compare like with like.
pub fn probe_stalls(duration: Duration, opts: Option<&RealtimeOptions>) -> (StallProbe, RealtimeSetup) {
    // A spinning SCHED_FIFO thread would be throttled by the kernel (it never sleeps): probe
    // under the normal scheduler, with the other measures.
    let guard = opts.map(|o| os::RealtimeGuard::apply(&RealtimeOptions { fifo_priority: None, ..*o }));
    let setup = guard.as_ref().map(|g| g.setup.clone()).unwrap_or_default();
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
    drop(guard);
    (p, setup)
}

/// Sleeps until `deadline`: the OS sleep for most of the wait, then a spin of `spin`.
fn sleep_until(deadline: Instant, spin: Duration) {
    loop {
        let now = Instant::now();
        if now >= deadline {
            return;
        }
        let left = deadline - now;
        if left > spin {
            std::thread::sleep(left - spin);
        } else {
            std::hint::spin_loop();
        }
    }
}

/// Step durations in 1 µs bins up to 10 ms (longer ones in the last bin), allocated once.
struct StepHistogram {
    bins: Vec<u64>,
    count: u64,
}

impl StepHistogram {
    const BINS: usize = 10_000;

    fn new() -> Self {
        StepHistogram { bins: vec![0; Self::BINS], count: 0 }
    }

    fn record(&mut self, d: Duration) {
        let us = (d.as_micros() as usize).min(Self::BINS - 1);
        self.bins[us] += 1;
        self.count += 1;
    }

    /// The upper edge (s) of the bin holding quantile `q`; 0 with no samples.
    fn quantile(&self, q: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let rank = ((self.count as f64) * q).ceil().max(1.0) as u64;
        let mut seen = 0;
        for (us, &n) in self.bins.iter().enumerate() {
            seen += n;
            if seen >= rank {
                return (us + 1) as f64 * 1e-6;
            }
        }
        Self::BINS as f64 * 1e-6
    }
}

#[cfg(target_os = "linux")]
mod os {
    //! The Linux calls behind [`super::RealtimeOptions`].
    use super::{RealtimeOptions, RealtimeSetup};
    use std::io::Write;
    use std::time::Duration;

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
            if let Some(prio) = opts.fifo_priority {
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
            // SAFETY: restores what `apply` saved, on the same thread (the guard never leaves
            // `run`'s stack frame).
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

    /// CPU time this thread has used.
    pub fn thread_cpu_time() -> Option<Duration> {
        let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
        // SAFETY: writes one timespec we own.
        if unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) } != 0 {
            return None;
        }
        Some(Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32))
    }
}

#[cfg(not(target_os = "linux"))]
mod os {
    //! Elsewhere the measures are refused and stalls cannot be told from compute overruns
    //! (every overrun counts as computation).
    use super::{RealtimeOptions, RealtimeSetup};
    use std::time::Duration;

    pub struct RealtimeGuard {
        pub setup: RealtimeSetup,
    }

    impl RealtimeGuard {
        pub fn apply(opts: &RealtimeOptions) -> Self {
            let mut setup = RealtimeSetup::default();
            let wanted = [
                (opts.lock_memory, "mlockall"),
                (opts.fifo_priority.is_some(), "SCHED_FIFO"),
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

    pub fn thread_cpu_time() -> Option<Duration> {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_quantiles_are_bin_upper_edges() {
        let mut h = StepHistogram::new();
        assert_eq!(h.quantile(0.5), 0.0);
        for us in 0..100u64 {
            h.record(Duration::from_nanos(us * 1000 + 500));
        }
        h.record(Duration::from_secs(1));
        assert!((h.quantile(0.5) - 51e-6).abs() < 1e-12, "{}", h.quantile(0.5));
        assert!((h.quantile(0.99) - 100e-6).abs() < 1e-12);
        assert!((h.quantile(1.0) - 10e-3).abs() < 1e-12, "long steps land in the last bin");
    }
}
