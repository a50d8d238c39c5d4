//! The host's RPC services: each part's control-board RPC, the clock's `ClockServer`
//! requests, and the external-wrench port.

use std::sync::atomic::Ordering;
use std::time::Duration;

use yarp_lite::{Bottle, Message, Port, Value};

use crate::proto::clock::{self as clockproto, ClockRequest};
use crate::proto::lockstep;

use crate::nws::rpc::{self, RpcStamps};
use crate::nws::safety::client_of;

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
/// port closes.
pub(super) fn serve_messages(shared: &Shared, port: &Port, mut f: impl FnMut(Message)) {
    loop {
        match port.read_blocking(Some(Duration::from_millis(200))) {
            Ok(Some(m)) => f(m),
            Ok(None) if shared.stop.load(Ordering::SeqCst) => return,
            Ok(None) => continue,
            Err(_) => return,
        }
    }
}

pub(super) fn serve_part_rpc(shared: &Shared, i: usize, port: &Port) {
    let mut stamps = RpcStamps::default();
    serve_requests(shared, port, |req, from| answer_part(shared, i, req, client_of(from), &mut stamps));
}

/// Answers one RPC request on part `i`: setters pass the lease, references arm the
/// watchdog, mode changes clear a trip.
pub(super) fn answer_part(shared: &Shared, i: usize, req: &Bottle, client: &str, stamps: &mut RpcStamps) -> Bottle {
    use crate::proto::vocab as v;
    let mut guard = lock(&shared.slot);
    let slot = &mut *guard;
    let t = now(shared, slot);
    let is_set = req.get(0).and_then(Value::as_vocab) == Some(v::SET);
    if is_set {
        if let Err(why) = slot.lease_check(&shared.cfg.safety, i, client, t) {
            return fail(why);
        }
    }
    let reply = rpc::respond(&slot.parts[i].part, &mut *slot.dev, req, stamps);
    let ok = reply.get(0).and_then(Value::as_vocab) == Some(v::OK);
    if is_set && ok {
        let what = req.get(1).and_then(Value::as_vocab).unwrap_or_default();
        let sub = req.get(2).and_then(Value::as_vocab).unwrap_or_default();
        let n = slot.parts[i].part.len();
        let axis =
            |k: usize| req.get(k).and_then(Value::as_i64).and_then(|j| usize::try_from(j).ok()).filter(|&j| j < n);
        if what == v::ICONTROLMODE {
            // A mode set ends a trip on those axes, and makes the client answerable for them:
            // its watchdog now covers them (a client that puts an axis in a streaming mode
            // must stream to it), and no earlier client's silence trips them any more.
            let axes: Vec<usize> = match sub {
                v::CM_MODE => axis(3).into_iter().collect(),
                v::CM_MODE_GROUP => match req.get(4).and_then(Value::as_list) {
                    Some(l) => l
                        .iter()
                        .filter_map(Value::as_i64)
                        .filter_map(|j| usize::try_from(j).ok())
                        .filter(|&j| j < n)
                        .collect(),
                    None => Vec::new(),
                },
                _ => (0..n).collect(),
            };
            for &j in &axes {
                let a = slot.parts[i].part.axes[j];
                slot.tripped[a] = false;
            }
            slot.arm(i, client, axes.iter().copied(), t);
        } else if what == v::TORQUE && sub == v::REF {
            if let Some(j) = axis(3) {
                slot.arm(i, client, [j], t);
            }
        } else if what == v::TORQUE && sub == v::REFS || what == v::VELOCITY_MOVES {
            slot.arm(i, client, 0..n, t);
        }
    }
    reply
}

pub(super) fn serve_clock(shared: &Shared, port: &Port) {
    let mut scratch = CombinedScratch::default();
    let mut reply = Vec::with_capacity(16 << 10);
    serve_messages(shared, port, |m| {
        if lockstep::is_request(m.data()) {
            step_with_commands(shared, m.data(), &mut scratch, &mut reply);
            // The reply's buffer goes to the connection; this one keeps its capacity.
            m.reply_encoded(reply.clone());
            return;
        }
        let r = match m
            .bottle()
            .map_err(|e| e.to_string())
            .and_then(|b| ClockRequest::parse(&b).map_err(|e| e.to_string()))
        {
            Ok(r) => {
                let reply = clock_request(shared, r);
                if r.is_oneway() {
                    clockproto::done_reply()
                } else {
                    reply
                }
            }
            Err(e) => fail(e),
        };
        m.reply(&r);
    });
}

pub(super) fn serve_wrench(shared: &Shared, port: &Port) {
    serve_requests(shared, port, |b, _| {
        let link = b.get(0).and_then(Value::as_word);
        let nums: Vec<f64> = b.iter().skip(1).filter_map(Value::as_f64).collect();
        match (link, nums.len(), b.len()) {
            (Some(link), 7, 8) => {
                let w = [nums[0], nums[1], nums[2], nums[3], nums[4], nums[5]];
                let mut slot = lock(&shared.slot);
                match slot.dev.simulation().map(|s| s.apply_external_wrench(&link, w, nums[6])) {
                    Some(Ok(())) => Bottle::from_values(vec![Value::Vocab(crate::proto::vocab::OK)]),
                    Some(Err(e)) => fail(e.to_string()),
                    None => fail("not a simulation".into()),
                }
            }
            _ => fail("the request is: link fx fy fz tx ty tz duration (world axes, N, N m, s)".into()),
        }
    });
}

pub(super) fn clock_request(shared: &Shared, req: ClockRequest) -> Bottle {
    match req {
        ClockRequest::Pause => {
            let mut c = lock(&shared.ctl);
            c.running = false;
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
            let mut c = lock(&shared.ctl);
            c.pending += n as u64;
            c.requested += n as u64;
            shared.wake.notify_all();
            Bottle::new()
        }
        ClockRequest::StepAndWait(n) => {
            // Paused and nothing queued: tick here, on this thread, rather than hand each
            // tick to the clock thread and back (two thread wake-ups per tick saved).
            let inline = {
                let c = lock(&shared.ctl);
                !c.running && c.pending == 0
            };
            if inline {
                let mut guard = lock(&shared.out);
                if let Some(out) = guard.as_mut() {
                    for _ in 0..n {
                        {
                            let mut c = lock(&shared.ctl);
                            c.requested += 1;
                        }
                        if tick_and_publish(shared, out, None, false).is_err() || shared.stop.load(Ordering::SeqCst) {
                            break;
                        }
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
                c.requested = c.done;
            }
            let mut guard = lock(&shared.out);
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
