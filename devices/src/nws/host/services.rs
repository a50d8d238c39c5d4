//! The host's RPC services: each part's control-board RPC, the clock's `ClockServer`
//! requests, and the external-wrench port.

use std::sync::atomic::Ordering;
use std::time::Duration;

use yarp_lite::{Bottle, Message, Port, Value};

use crate::proto::clock::{self as clockproto, ClockRequest};
use crate::proto::lockstep;

use crate::nws::rpc::{self, RpcEffects, RpcStamps};
use crate::nws::safety::{client_of, Via};
use crate::proto::controlboard::CommandKind;
use crate::proto::safety::SafetyEvent;

use super::exchange::*;
use super::shared::*;
use super::tick::*;

/// Answers the requests of an RPC port on this thread with `answer(request, sender)`, until
/// the host stops or the port closes; an undecodable request gets `[fail]`.
pub(super) fn serve_requests(shared: &Shared, port: &Port, mut answer: impl FnMut(&Bottle, &str) -> Bottle) {
    serve_messages(shared, port, |m| {
        let reply = match m.bottle() {
            Ok(req) => answer(&req, &m.from),
            Err(e) => fail(e.to_string()),
        };
        m.reply(&reply);
    })
}

/// Hands each message of an RPC port to `f` (which replies), until the host stops or the
/// port closes. A connection's failure (a client killed mid-request) is that connection's:
/// the port's other clients go on being answered.
pub(super) fn serve_messages(shared: &Shared, port: &Port, mut f: impl FnMut(Message)) {
    loop {
        match port.read_blocking(Some(Duration::from_millis(200))) {
            Ok(Some(m)) => f(m),
            Ok(None) if shared.stop.load(Ordering::SeqCst) => return,
            Ok(None) => continue,
            Err(yarp_lite::PortError::Closed) => return,
            Err(e) => {
                if shared.stop.load(Ordering::SeqCst) {
                    return;
                }
                tracing::warn!(port = %port.name(), "reading a request: {e}; serving on");
                std::thread::sleep(Duration::from_millis(10));
            }
        }
    }
}

pub(super) fn serve_part_rpc(shared: &Shared, i: usize, port: &Port) {
    let mut stamps = RpcStamps::default();
    let mut fx = RpcEffects::default();
    serve_requests(shared, port, |req, from| answer_part(shared, i, req, client_of(from), &mut stamps, &mut fx));
}

/// Answers one RPC request on part `i`: setters pass the lease; references feed the
/// watchdog (which arms only for a client that streams) and their velocity expiry; mode sets
/// end a trip; saturations are counted. `[set] [wdog] 1|0` asks for (or declines) the
/// watchdog, `[get] [wdog]` says whether the client streams to the part.
pub(super) fn answer_part(
    shared: &Shared,
    i: usize,
    req: &Bottle,
    client: &str,
    stamps: &mut RpcStamps,
    fx: &mut RpcEffects,
) -> Bottle {
    use crate::proto::vocab as v;
    let cfg = &shared.cfg.safety;
    // Before the device lock: the tick takes the clock's lock first.
    stamps.set_time(stamp_time(shared));
    let mut guard = lock(&shared.slot);
    let slot = &mut *guard;
    let t = now(shared, slot);
    let verb = rpc::vocab_of(req.get(0));
    if rpc::vocab_of(req.get(1)) == v::WATCHDOG {
        return watchdog_request(slot, i, verb, req, client);
    }
    let is_set = verb == v::SET;
    if is_set {
        if let Err(why) = slot.lease_check(cfg, i, client, t) {
            return fail(why);
        }
    }
    let reply = rpc::respond_with(&slot.parts[i].part, &mut *slot.dev, req, stamps, fx);
    // A mode set ends a trip on its axes (whoever sets it, through whichever part).
    for &j in &fx.modes_set {
        let a = slot.parts[i].part.axes[j];
        slot.tripped[a] = false;
    }
    if !fx.references.is_empty() {
        let axes: Vec<usize> = fx.references.iter().map(|&(j, _)| j).collect();
        slot.arm(cfg, i, client, axes.iter().copied(), t, Via::Reference);
        let vel: Vec<usize> =
            fx.references.iter().filter(|(_, k)| *k == CommandKind::Velocity).map(|&(j, _)| j).collect();
        slot.velocity_referenced(i, &vel, t);
    }
    if fx.saturated > 0 {
        let rt = &mut slot.parts[i];
        rt.safety.counters.clamped += fx.saturated;
        let event =
            SafetyEvent::Saturated { part: rt.part.name.clone(), client: client.to_string(), count: fx.saturated };
        report(shared, event.to_bottle());
    }
    reply
}

/// `[set] [wdog] 1|0` and `[get] [wdog]`: our extension, for a client that wants the watchdog
/// from its first reference (or no longer).
fn watchdog_request(slot: &mut Slot, i: usize, verb: yarp_lite::Vocab, req: &Bottle, client: &str) -> Bottle {
    use crate::proto::vocab as v;
    let safety = &mut slot.parts[i].safety;
    match verb {
        v::SET => match req.get(2).and_then(Value::as_i64) {
            Some(x @ (0 | 1)) => {
                safety.request(client, x == 1);
                Bottle::from_values(vec![Value::Vocab(v::OK)])
            }
            _ => fail("[set] [wdog] takes 1 (watch this client as streaming) or 0 (as not)".into()),
        },
        v::GET => Bottle::from_values(vec![
            Value::Vocab(v::IS),
            Value::Vocab(v::WATCHDOG),
            Value::Int32(safety.is_streaming(client) as i32),
            Value::Vocab(v::OK),
        ]),
        _ => fail("[wdog] is [get] or [set]".into()),
    }
}

/// The reply to a `ClockServer` request: its own, or `[done]` for a oneway call (a refusal
/// goes back either way, for a caller that waits for a reply).
pub(super) fn clock_reply(shared: &Shared, r: ClockRequest) -> Bottle {
    let reply = clock_request(shared, r);
    let refused = reply.get(0).and_then(Value::as_vocab) == Some(crate::proto::vocab::FAIL);
    if refused {
        tracing::warn!("/clock/rpc: {}", reply.to_text());
    }
    if r.is_oneway() && !refused {
        clockproto::done_reply()
    } else {
        reply
    }
}

/// Whether a `ClockServer` request is answered on its connection's own thread: all but the
/// long steps (more than `inline_ticks`), which go to the clock's RPC thread. So a client's
/// pause, time query or short step goes between another's long step's chunks.
pub(super) fn answered_inline(r: ClockRequest, inline_ticks: u32) -> bool {
    !matches!(r, ClockRequest::StepAndWait(n) if n > inline_ticks)
}

pub(super) fn serve_clock(shared: &Shared, port: &Port) {
    let mut scratch = CombinedScratch::default();
    let mut reply = Vec::with_capacity(16 << 10);
    serve_messages(shared, port, |m| {
        if lockstep::is_request(m.data()) {
            step_with_commands(shared, &m.from, m.data(), &mut scratch, &mut reply);
            // The reply's buffer goes to the connection; this one keeps its capacity.
            m.reply_encoded(reply.clone());
            return;
        }
        let r = match m
            .bottle()
            .map_err(|e| e.to_string())
            .and_then(|b| ClockRequest::parse(&b).map_err(|e| e.to_string()))
        {
            Ok(r) => clock_reply(shared, r),
            Err(e) => fail(e),
        };
        m.reply(&r);
    });
}

/// gazebo-yarp-plugins' `externalwrench` requests; each accepted one is published on
/// `applied` (ours, [`crate::proto::status::AppliedWrench`]) with the robot time it starts at.
pub(super) fn serve_wrench(shared: &Shared, port: &Port, applied: Option<&Port>) {
    serve_requests(shared, port, |b, _| {
        let link = b.get(0).and_then(Value::as_word);
        let nums: Vec<f64> = b.iter().skip(1).filter_map(Value::as_f64).collect();
        match (link, nums.len(), b.len()) {
            (Some(link), 7, 8) => {
                let w = [nums[0], nums[1], nums[2], nums[3], nums[4], nums[5]];
                let mut slot = lock(&shared.slot);
                let start = slot.dev.simulation().map(|s| s.time());
                match slot.dev.simulation().map(|s| s.apply_external_wrench(&link, w, nums[6])) {
                    Some(Ok(())) => {
                        drop(slot);
                        if let (Some(out), Some(start)) = (applied, start) {
                            let a = crate::proto::status::AppliedWrench { link, wrench: w, duration: nums[6], start };
                            let _ = out.write(&a.to_bottle());
                        }
                        Bottle::from_values(vec![Value::Vocab(crate::proto::vocab::OK)])
                    }
                    Some(Err(e)) => fail(e.to_string()),
                    None => fail("not a simulation".into()),
                }
            }
            _ => fail("the request is: link fx fy fz tx ty tz duration (world axes, N, N m, s)".into()),
        }
    });
}

/// The most robot time one `stepSimulation` or `stepSimulationAndWait` may ask for (s):
/// longer runs are asked for in several calls, so that no one call holds the simulation.
pub const MAX_STEP_SECONDS: f64 = 60.0;

/// Ticks a `stepSimulationAndWait` runs per hold of the output lock (0.1 s of robot time at
/// 1 kHz).
const STEP_CHUNK: u64 = 100;

/// Refuses a step request past [`MAX_STEP_SECONDS`] of robot time, with the reason.
fn check_step_request(shared: &Shared, n: u32, what: &str) -> Result<(), String> {
    let seconds = n as f64 * shared.step_size;
    if seconds > MAX_STEP_SECONDS + 1e-9 {
        return Err(format!(
            "{what}({n}): {seconds:.1} s of robot time at {} s a step, more than the {MAX_STEP_SECONDS} s one call \
             may ask for; ask in several calls",
            shared.step_size
        ));
    }
    Ok(())
}

/// `/<robot>/faults/rpc:i` (ours): `stale_torque <axis name> on|off` keeps that axis's torque
/// measurement from arriving, or lets it arrive again; a simulated firmware then faults the
/// joint (`hwfa`).
pub(super) fn serve_faults(shared: &Shared, port: &Port) {
    serve_requests(shared, port, |b, _| {
        let word = |k: usize| b.get(k).and_then(Value::as_word);
        let usage = || fail("the request is: stale_torque <axis name> on|off".into());
        let (Some(what), Some(axis), Some(on)) = (word(0), word(1), word(2)) else { return usage() };
        let on = match on.as_str() {
            "on" | "1" | "true" => true,
            "off" | "0" | "false" => false,
            _ => return usage(),
        };
        if what != "stale_torque" || b.len() != 3 {
            return usage();
        }
        let mut slot = lock(&shared.slot);
        let Some(a) = slot.dev.axis_info().and_then(|i| i.axis_index(&axis).ok()) else {
            return fail(format!("no axis named {axis:?} on this robot"));
        };
        match slot.dev.simulation().map(|s| s.set_torque_measurement_stale(a, on)) {
            Some(Ok(())) => Bottle::from_values(vec![Value::Vocab(crate::proto::vocab::OK)]),
            Some(Err(e)) => fail(e.to_string()),
            None => fail("not a simulation".into()),
        }
    });
}

pub(super) fn clock_request(shared: &Shared, req: ClockRequest) -> Bottle {
    match req {
        ClockRequest::Pause => {
            let mut c = lock(&shared.ctl);
            c.running = false;
            c.cancels += 1;
            c.pending = 0;
            c.requested = c.done;
            shared.ticked.notify_all();
            Bottle::new()
        }
        ClockRequest::Continue => {
            lock(&shared.ctl).running = true;
            shared.wake.notify_all();
            Bottle::new()
        }
        ClockRequest::Step(n) => {
            if let Err(why) = check_step_request(shared, n, "stepSimulation") {
                return fail(why);
            }
            let mut c = lock(&shared.ctl);
            c.pending += n as u64;
            c.requested += n as u64;
            shared.wake.notify_all();
            Bottle::new()
        }
        ClockRequest::StepAndWait(n) => {
            if let Err(why) = check_step_request(shared, n, "stepSimulationAndWait") {
                return fail(why);
            }
            // Paused and nothing queued: tick here, on this thread, rather than hand each
            // tick to the clock thread and back (two thread wake-ups per tick saved).
            let (inline, cancels) = {
                let c = lock(&shared.ctl);
                (!c.running && c.pending == 0, c.cancels)
            };
            if inline {
                let mut left = n as u64;
                // In chunks that release the output lock, so that other clients' steps and
                // the clock thread's republishing go between; a pause or a reset from any
                // client ends the request at the next tick.
                'chunks: while left > 0 {
                    let mut guard = lock_out(shared);
                    let Some(out) = guard.as_mut() else { break };
                    for _ in 0..left.min(STEP_CHUNK) {
                        {
                            let mut c = lock(&shared.ctl);
                            if c.cancels != cancels || c.running {
                                break 'chunks;
                            }
                            c.requested += 1;
                        }
                        left -= 1;
                        if tick_and_publish(shared, out, None, false).is_err() || shared.stop.load(Ordering::SeqCst) {
                            break 'chunks;
                        }
                    }
                    drop(guard);
                    // Let those waiting in (the lock is not fair), for a few milliseconds at most.
                    let t = std::time::Instant::now();
                    while shared.out_waiters.load(Ordering::SeqCst) > 0 && t.elapsed() < Duration::from_millis(5) {
                        std::thread::yield_now();
                    }
                }
            } else {
                step_and_wait(shared, n as u64);
            }
            Bottle::new()
        }
        ClockRequest::ResetTime => {
            let mut c = lock(&shared.ctl);
            c.time_origin += c.time;
            c.time = 0.0;
            Bottle::new()
        }
        ClockRequest::GetTime => Bottle::from_values(vec![Value::Float64(lock(&shared.ctl).time)]),
        ClockRequest::GetStepSize => Bottle::from_values(vec![Value::Float64(shared.step_size)]),
        ClockRequest::Reset => {
            {
                let mut c = lock(&shared.ctl);
                c.pending = 0;
                c.cancels += 1;
                c.requested = c.done;
            }
            let mut guard = lock_out(shared);
            if let Some(out) = guard.as_mut() {
                reset_simulation(shared, out);
            }
            Bottle::new()
        }
        ClockRequest::Help => Bottle::from_values(vec![
            Value::from("many"),
            Value::List(
                [
                    "pauseSimulation",
                    "continueSimulation",
                    "stepSimulation",
                    "stepSimulationAndWait",
                    "resetSimulationTime",
                    "getSimulationTime",
                    "getStepSize",
                    "resetSimulation",
                ]
                .iter()
                .map(|s| Value::from(*s))
                .collect(),
            ),
        ]),
    }
}
