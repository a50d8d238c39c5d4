//! The clock: one tick (commands, watchdogs, step, state, publication), the clock thread
//! that paces ticks (lockstep or real time), and the simulation's reset.

use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use yarp_lite::Stamp;

use crate::error::DeviceError;
use crate::proto::lockstep;
use wbi::time::{sleep_until, thread_cpu_time};

use crate::nws::safety::{client_of, PartSafety, Via};

use super::commands::*;
use super::shared::*;
use super::state::*;

pub(super) fn step_and_wait(shared: &Shared, n: u64) {
    let mut c = lock(&shared.ctl);
    c.pending += n;
    c.requested += n;
    let target = c.requested;
    shared.wake.notify_all();
    while c.done < target && !shared.stop.load(Ordering::SeqCst) {
        c = shared.ticked.wait(c).unwrap_or_else(|p| p.into_inner());
    }
}

pub(super) fn clock_thread(shared: &Shared) {
    let period = Duration::from_secs_f64(shared.step_size);
    let republish = Duration::from_secs_f64(shared.cfg.republish);
    let mut deadline = Instant::now() + period;
    loop {
        if shared.stop.load(Ordering::SeqCst) {
            return;
        }
        // Decide: tick, or (paused) write the last state again.
        let (tick, realtime) = {
            let mut c = lock(&shared.ctl);
            loop {
                if shared.stop.load(Ordering::SeqCst) {
                    return;
                }
                if c.running {
                    break (true, true);
                }
                if c.pending > 0 {
                    c.pending -= 1;
                    break (true, false);
                }
                let (g, t) = shared.wake.wait_timeout(c, republish).unwrap_or_else(|p| p.into_inner());
                c = g;
                if t.timed_out() && c.pending == 0 && !c.running {
                    break (false, false);
                }
            }
        };
        let mut guard = lock(&shared.out);
        let Some(out) = guard.as_mut() else { return };
        if !tick {
            let stamp = lock(&shared.ctl).stamp;
            write_all(shared, out, stamp);
            continue;
        }
        let cpu0 = if realtime { thread_cpu_time() } else { None };
        if tick_and_publish(shared, out, None, realtime).is_err() {
            continue;
        }
        drop(guard);
        if realtime {
            let now = Instant::now();
            if now > deadline {
                let mut c = lock(&shared.ctl);
                c.late += 1;
                // Late, yet the tick used less than a period of this thread's CPU: it was kept
                // off the CPU (the machine's stall, or a lock), not slowed by its own work.
                if let (Some(a), Some(b)) = (cpu0, thread_cpu_time()) {
                    if b.saturating_sub(a) < period {
                        c.late_stalls += 1;
                    }
                }
                drop(c);
                // No burst to catch up: the next tick is one period from now.
                deadline = now + period;
            } else {
                sleep_until(deadline, shared.cfg.realtime.spin());
                deadline += period;
            }
        } else {
            deadline = Instant::now() + period;
        }
    }
}

pub(super) fn reset_simulation(shared: &Shared, out: &mut Outputs) {
    let r = {
        let mut slot = lock(&shared.slot);
        let r = match slot.dev.simulation() {
            Some(s) => s.reset(),
            None => Ok(()),
        };
        for p in &mut slot.parts {
            p.safety = PartSafety::new(p.part.len(), shared.cfg.safety.timeout_of(&p.part.name));
        }
        slot.tripped.fill(false);
        slot.velocity_since.fill(f64::NAN);
        let r = r.and_then(|_| read_state(&mut slot));
        encode_all(&slot, out);
        r
    };
    if let Err(e) = r {
        tracing::error!("resetSimulation: {e}");
    }
    let stamp = {
        let mut c = lock(&shared.ctl);
        c.time_origin = 0.0;
        c.stamp = c.stamp.next(0.0);
        c.time = 0.0;
        c.stamp
    };
    write_all(shared, out, stamp);
}

/// One tick, its publication with the next stamp, and the count of ticks done.
/// With `measure` (real time), the clock thread's CPU time outside the device's step is
/// added to the host's overhead figures.
pub(super) fn tick_and_publish(
    shared: &Shared,
    out: &mut Outputs,
    extra: Option<Extra<'_>>,
    measure: bool,
) -> Result<(), DeviceError> {
    let cpu0 = if measure { thread_cpu_time() } else { None };
    let (time, lateness, step_cpu) = match do_tick(shared, out, extra, measure) {
        Ok(t) => t,
        Err(e) => {
            tracing::error!("tick failed: {e}; the simulation is paused");
            let mut c = lock(&shared.ctl);
            c.running = false;
            c.pending = 0;
            c.done = c.requested;
            shared.ticked.notify_all();
            return Err(e);
        }
    };
    let stamp = {
        let mut c = lock(&shared.ctl);
        let t = if shared.simulated { time - c.time_origin } else { epoch() };
        c.stamp = c.stamp.next(t);
        c.time = t;
        for (a, b) in c.lateness.iter_mut().zip(lateness) {
            *a += b;
        }
        c.stamp
    };
    write_all(shared, out, stamp);
    let overhead = match (cpu0, thread_cpu_time(), step_cpu) {
        (Some(a), Some(b), Some(step)) => Some(b.saturating_sub(a).saturating_sub(step)),
        _ => None,
    };
    {
        let mut c = lock(&shared.ctl);
        c.done += 1;
        if c.running {
            c.requested = c.requested.max(c.done);
        }
        if let Some(o) = overhead {
            c.overhead_sum += o;
            c.overhead_max = c.overhead_max.max(o);
            c.overhead_n += 1;
        }
    }
    shared.ticked.notify_all();
    Ok(())
}

/// Commands carried by a `stepWithCommands` request, for its first tick.
#[derive(Clone, Copy)]
pub(super) struct Extra<'a> {
    pub(super) bytes: &'a [u8],
    pub(super) req: &'a lockstep::Request,
    /// The part of each command.
    pub(super) parts: &'a [usize],
}

impl Extra<'_> {
    pub(super) fn apply(&self, shared: &Shared, slot: &mut Slot, now: f64, mut lateness: impl FnMut(Stamp)) {
        for (c, &i) in self.req.commands.iter().zip(self.parts) {
            lateness(Stamp::new(c.basis, 0.0));
            let client = client_of(lockstep::text(self.bytes, &c.sender));
            apply_stream(shared, slot, i, &self.bytes[c.data.clone()], client, now, Via::Exchange);
        }
    }
}

/// One tick under the device lock; returns the device time after it. `extra`'s commands are
/// applied after those queued on the parts' `command:i` (they were sent after them).
/// With `measure`, also the CPU time of the device's step.
pub(super) fn do_tick(
    shared: &Shared,
    out: &mut Outputs,
    extra: Option<Extra<'_>>,
    measure: bool,
) -> Result<(f64, [u64; 8], Option<Duration>), DeviceError> {
    // The newest state the clients could have computed from (read before the device lock:
    // `status()` takes the two in the other order).
    let published = lock(&shared.ctl).stamp.count;
    let mut lateness = [0u64; 8];
    let mut slot = lock(&shared.slot);
    let t0 = now(shared, &mut slot);
    let slot = &mut *slot;
    let mut count = |s: Stamp| {
        if s.is_valid() {
            // Computed from tick c, it could first be applied at tick c + 1; this tick is
            // published + 1.
            let late = published.wrapping_sub(s.count).clamp(0, 7) as usize;
            lateness[late] += 1;
        }
    };
    for (i, o) in out.parts.iter().enumerate() {
        while let Some(m) = o.command.try_read() {
            count(m.stamp());
            apply_stream(shared, slot, i, m.data(), client_of(&m.from), t0, Via::Reference);
        }
    }
    if let Some(x) = extra {
        x.apply(shared, slot, t0, count);
    }
    watchdogs(shared, slot, t0)?;
    velocity_expiry(shared, slot, t0)?;
    damping(shared, slot)?;
    let s0 = if measure { thread_cpu_time() } else { None };
    if let Some(s) = slot.dev.simulation() {
        s.step()?;
    }
    let step_cpu = s0.zip(thread_cpu_time()).map(|(a, b)| b.saturating_sub(a));
    read_state(slot)?;
    for e in slot.fault_events.drain(..) {
        report(shared, e.to_bottle());
    }
    encode_all(slot, out);
    Ok((now(shared, slot), lateness, step_cpu))
}
