//! Running the simulator: in lockstep (as fast as it computes, deterministic) or against the
//! wall clock at the physics rate, with overruns counted.

use std::time::{Duration, Instant};

use crate::{SimError, SimRobot};

/// How simulated time relates to the wall clock.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ClockMode {
    /// The simulation advances only when stepped; as fast as the machine allows.
    Lockstep,
    /// One step per period of the wall clock.
    Realtime,
}

/// What a run measured.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct RunStats {
    /// Steps taken.
    pub steps: u64,
    /// Simulated time covered (s).
    pub sim_time: f64,
    /// Wall time taken (s).
    pub wall_time: f64,
    /// Real-time mode: ticks whose step (and callback) finished after the next tick was due.
    pub overruns: u64,
    /// Longest step plus callback (s).
    pub max_step: f64,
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
}

/// Runs `robot` for `duration` seconds of simulated time. `before_step` runs before every
/// step (a controller reading sensors and writing references, for instance).
pub fn run(
    robot: &mut SimRobot,
    mode: ClockMode,
    duration: f64,
    mut before_step: impl FnMut(&mut SimRobot) -> Result<(), SimError>,
) -> Result<RunStats, SimError> {
    if !(duration.is_finite() && duration >= 0.0) {
        return Err(SimError::Config(format!("duration {duration} must be finite and ≥ 0")));
    }
    let dt = robot.dt();
    let steps = (duration / dt).round() as u64;
    let period = Duration::from_secs_f64(dt);
    let start = Instant::now();
    let mut stats = RunStats::default();
    let mut next = start + period;
    for _ in 0..steps {
        let t0 = Instant::now();
        before_step(robot)?;
        robot.step()?;
        let now = Instant::now();
        stats.max_step = stats.max_step.max((now - t0).as_secs_f64());
        stats.steps += 1;
        if mode == ClockMode::Realtime {
            if now > next {
                // Late: count it and start a new schedule rather than bursting to catch up.
                stats.overruns += 1;
                next = now + period;
            } else {
                sleep_until(next);
                next += period;
            }
        }
    }
    stats.wall_time = start.elapsed().as_secs_f64();
    stats.sim_time = steps as f64 * dt;
    Ok(stats)
}

/// Sleeps until `deadline`: the OS sleep for most of the wait, then a short spin, since
/// sleeps on a loaded machine overshoot by tens of microseconds.
fn sleep_until(deadline: Instant) {
    const SPIN: Duration = Duration::from_micros(200);
    loop {
        let now = Instant::now();
        if now >= deadline {
            return;
        }
        let left = deadline - now;
        if left > SPIN {
            std::thread::sleep(left - SPIN);
        } else {
            std::hint::spin_loop();
        }
    }
}
