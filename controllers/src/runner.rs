//! The control loop: one [`Controller`] on one [`WholeBodyRobot`].
//!
//! Each tick: `robot.update()` (one consistent snapshot), `controller.step(t)`,
//! `robot.commit()` (the references reach every part in the same tick), then
//! - [`Timing::Lockstep`]: `robot.step_clock(1)`, both in one `robot.commit_and_step(1)`
//!   (one round trip for a remote robot); the robot's time moves only here, so a run is
//!   repeatable bit for bit whatever the machine's speed. [`Timing::LockstepEvery`] steps
//!   `ticks` robot steps per control step: the thesis's 100 Hz controller over the 1 kHz
//!   firmware is `LockstepEvery { ticks: 10 }`, the references held in between;
//! - [`Timing::Paced`]: lockstep, each tick started at an absolute deadline one control
//!   period of wall time after the last: a simulator in this process run in real time;
//! - [`Timing::Realtime`]: sleep to the next absolute deadline (`period` after the last);
//!   a tick that ends after its deadline is counted as a miss and the next deadline is one
//!   period from then (no burst to catch up);
//! - [`Timing::Follow`]: no clock of its own: each update waits for the robot's next state
//!   (a real-time robot over the network, whose ticks set the pace).
//!
//! The loop allocates nothing per tick; [`RunStats`] reports the loop time's percentiles
//! (from a preallocated histogram), the deadline misses and which of them were stalls of the
//! machine. The OS's real-time measures (memory lock, `SCHED_FIFO`) are the caller's to
//! take around the run (`devices::realtime` for a robot's clock thread).

use std::time::{Duration, Instant};

use wbi::time::{sleep_until, thread_cpu_time};
use wbi::{Time, WbiError, WholeBodyRobot};

/// How long before each deadline the paced loops stop sleeping and spin: a VM's timer
/// overshoots by more than this.
pub const SPIN: Duration = Duration::from_micros(200);

/// Why a controller or the loop stopped.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// The robot refused or failed.
    #[error(transparent)]
    Robot(#[from] WbiError),
    /// A bad parameter.
    #[error("configuration: {0}")]
    Config(String),
    /// The controller's computation failed (e.g. a singular problem).
    #[error("{0}")]
    Computation(String),
}

/// A whole-body controller: configured against a robot, started, stepped, stopped.
pub trait Controller {
    /// Reads what it needs from the robot (model, initial posture); called after one update.
    fn configure(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError>;
    /// Puts the robot in the control modes it needs.
    fn start(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError>;
    /// One step at robot time `t`, after the robot's update: sends references.
    fn step(&mut self, t: Time, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError>;
    /// Leaves the robot safe (e.g. position hold).
    fn stop(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError>;
}

/// How the loop keeps time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Timing {
    /// The loop steps the robot's clock by one robot step after each tick.
    Lockstep,
    /// The loop steps the robot's clock by `ticks` robot steps after each tick (the robot
    /// holds the references meanwhile): a controller slower than the robot's firmware.
    LockstepEvery {
        /// Robot steps per control step (≥ 1).
        ticks: u32,
        /// Robot steps the references take to arrive (`< ticks`): the robot runs this many
        /// steps on the previous references first, as behind a network one tick late.
        delay: u32,
    },
    /// [`Timing::LockstepEvery`] with no delay, each tick started at an absolute deadline
    /// `ticks` robot steps of wall time after the last: a simulator in this process run in
    /// real time (1 kHz for `ticks = 1`). Misses are counted as in [`Timing::Realtime`].
    Paced {
        /// Robot steps per control step (≥ 1).
        ticks: u32,
        /// How long before each deadline the loop stops sleeping and spins ([`SPIN`] is what
        /// the other paced loops use).
        spin: Duration,
    },
    /// Ticks every `period` seconds of wall time.
    Realtime {
        /// The period (s).
        period: f64,
    },
    /// Ticks when the robot has a new state: each update waits for the robot's next tick
    /// (a real-time robot over the network, followed tick by tick; `period` is its tick).
    Follow {
        /// The robot's tick (s), for the number of ticks in `duration`.
        period: f64,
    },
}

/// What a run did.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunStats {
    /// Ticks run.
    pub ticks: u64,
    /// Robot time at the end (s).
    pub robot_time: f64,
    /// Wall time of the run (s).
    pub wall_time: f64,
    /// Ticks per wall second.
    pub ticks_per_second: f64,
    /// Real time: ticks that ended after their deadline.
    pub deadline_misses: u64,
    /// Of those, the ticks whose work used less of this thread's CPU time than a period: the
    /// thread was kept off the CPU (a stall of the machine), not slowed by its own work.
    /// `deadline_misses − deadline_stalls` are the ticks whose computation did not fit.
    pub deadline_stalls: u64,
    /// Real time: the latest a tick ended past its deadline (µs; 0 if none was late).
    pub max_lateness_us: f64,
    /// Loop time (update + step + commit + clock step), µs, to 1 µs: median, 99th and 99.9th
    /// percentiles, maximum.
    pub loop_p50_us: f64,
    /// 99th percentile.
    pub loop_p99_us: f64,
    /// 99.9th percentile.
    pub loop_p999_us: f64,
    /// Maximum.
    pub loop_max_us: f64,
}

impl RunStats {
    /// Robot time per wall time.
    pub fn real_time_factor(&self) -> f64 {
        if self.wall_time > 0.0 {
            self.robot_time / self.wall_time
        } else {
            f64::INFINITY
        }
    }
}

/// A histogram of loop times in 1 µs bins up to 100 ms (preallocated: no allocation per tick).
struct Histogram {
    bins: Vec<u32>,
    max: Duration,
    n: u64,
}

impl Histogram {
    fn new() -> Self {
        Histogram { bins: vec![0; 100_000], max: Duration::ZERO, n: 0 }
    }
    fn add(&mut self, d: Duration) {
        let us = (d.as_micros() as usize).min(self.bins.len() - 1);
        self.bins[us] += 1;
        self.max = self.max.max(d);
        self.n += 1;
    }
    fn quantile(&self, q: f64) -> f64 {
        let target = ((self.n as f64) * q).ceil().max(1.0) as u64;
        let mut acc = 0u64;
        for (us, &c) in self.bins.iter().enumerate() {
            acc += c as u64;
            if acc >= target {
                return us as f64;
            }
        }
        self.max.as_secs_f64() * 1e6
    }
}

/// Runs `controller` on `robot` for `duration` seconds of robot time (lockstep: `duration /
/// step` ticks; real time: `duration / period` ticks): configured, started, stepped each
/// tick, stopped at the end or when a tick fails (that error is returned, after the stop).
pub fn run<R: WholeBodyRobot>(
    controller: &mut dyn Controller,
    robot: &mut R,
    timing: Timing,
    duration: f64,
) -> Result<RunStats, ControlError> {
    run_with(controller, robot, timing, duration, |_, _, _| Ok(()))
}

/// [`run`], with `on_tick(tick, t, robot)` called after each tick (for logs and checks; keep
/// it cheap in real time). An error it returns ends the run like a failed tick.
pub fn run_with<R: WholeBodyRobot>(
    controller: &mut dyn Controller,
    robot: &mut R,
    timing: Timing,
    duration: f64,
    mut on_tick: impl FnMut(u64, Time, &mut R) -> Result<(), ControlError>,
) -> Result<RunStats, ControlError> {
    let (lockstep_ticks, delay) = match timing {
        Timing::Lockstep => (Some(1), 0),
        Timing::LockstepEvery { ticks, delay } if ticks == 0 || delay >= ticks => {
            return Err(ControlError::Config(format!(
                "lockstep ticks = {ticks} must be at least 1 and more than the delay {delay}"
            )))
        }
        Timing::LockstepEvery { ticks, delay } => (Some(ticks), delay),
        Timing::Paced { ticks: 0, .. } => {
            return Err(ControlError::Config("paced ticks = 0 must be at least 1".into()))
        }
        Timing::Paced { ticks, .. } => (Some(ticks), 0),
        _ => (None, 0),
    };
    let paced = matches!(timing, Timing::Realtime { .. } | Timing::Paced { .. });
    let spin = match timing {
        Timing::Paced { spin, .. } => spin,
        _ => SPIN,
    };
    let dt = match timing {
        Timing::Lockstep | Timing::LockstepEvery { .. } | Timing::Paced { .. } => {
            robot
                .step_size()
                .ok_or_else(|| ControlError::Config("lockstep needs a robot whose clock can be stepped".into()))?
                * lockstep_ticks.unwrap_or(1) as f64
        }
        Timing::Realtime { period } | Timing::Follow { period } if period.is_finite() && period > 0.0 => period,
        Timing::Realtime { period } | Timing::Follow { period } => {
            return Err(ControlError::Config(format!("period = {period} must be positive")))
        }
    };
    if !(duration.is_finite() && duration >= 0.0) {
        return Err(ControlError::Config(format!("duration = {duration} must be finite and >= 0")));
    }
    let ticks = (duration / dt).round() as u64;
    robot.update()?;
    controller.configure(robot)?;
    controller.start(robot)?;
    let mut hist = Histogram::new();
    let (mut misses, mut stalls, mut lateness) = (0, 0, Duration::ZERO);
    let start = Instant::now();
    let period = Duration::from_secs_f64(dt);
    let mut deadline = start + period;
    let mut t = Time(0.0);
    let mut result = Ok(());
    let mut done = 0;
    for k in 0..ticks {
        let t0 = Instant::now();
        let cpu0 = if paced { thread_cpu_time() } else { None };
        let r = (|| -> Result<(), ControlError> {
            if let Timing::Follow { .. } = timing {
                robot.wait_next()?;
            }
            t = robot.update()?.unwrap_or(Time(k as f64 * dt));
            if delay > 0 {
                // The robot runs on the previous references while this tick's are "in
                // flight"; the controller still sees the state of the update above.
                robot.step_clock(delay)?;
            }
            controller.step(t, robot)?;
            if let Some(n) = lockstep_ticks {
                robot.commit_and_step(n - delay)?;
            } else {
                robot.commit()?;
            }
            Ok(())
        })();
        hist.add(t0.elapsed());
        if let Err(e) = r.and_then(|_| on_tick(k, t, robot)) {
            result = Err(e);
            break;
        }
        done = k + 1;
        if paced {
            let now = Instant::now();
            if now > deadline {
                misses += 1;
                lateness = lateness.max(now - deadline);
                if let (Some(a), Some(b)) = (cpu0, thread_cpu_time()) {
                    if b.saturating_sub(a) < period {
                        stalls += 1;
                    }
                }
                // No burst to catch up: the next deadline is one period from now.
                deadline = now + period;
            } else {
                sleep_until(deadline, spin);
                deadline += period;
            }
        }
    }
    let wall = start.elapsed().as_secs_f64();
    let stop = controller.stop(robot);
    result?;
    stop?;
    let robot_time = robot.update().ok().flatten().map_or(t.0, |t| t.0);
    Ok(RunStats {
        ticks: done,
        robot_time,
        wall_time: wall,
        ticks_per_second: if wall > 0.0 { done as f64 / wall } else { 0.0 },
        deadline_misses: misses,
        deadline_stalls: stalls,
        max_lateness_us: lateness.as_secs_f64() * 1e6,
        loop_p50_us: hist.quantile(0.5),
        loop_p99_us: hist.quantile(0.99),
        loop_p999_us: hist.quantile(0.999),
        loop_max_us: hist.max.as_secs_f64() * 1e6,
    })
}
