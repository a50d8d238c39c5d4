//! The one-round-trip lockstep exchange, `stepWithCommands` (`crate::proto::lockstep`): its
//! commands applied at the first tick, the state of the last one in the reply.

use std::sync::atomic::Ordering;

use crate::nws::safety::{client_of, same_client};
use crate::proto::lockstep;

use super::shared::*;
use super::tick::*;

/// The most ticks a `stepWithCommands` is answered with on the I/O runtime (~2 ms of physics).
pub(super) const INLINE_TICKS: u32 = 10;

/// Where a `stepWithCommands` reply's state comes from.
#[derive(Clone, Copy)]
pub(super) enum StateSource {
    StateExt(usize),
    State(usize),
    Sensor(usize),
}

/// The clock RPC thread's reusable lists for `stepWithCommands`.
#[derive(Default)]
pub(super) struct CombinedScratch {
    pub(super) req: lockstep::Request,
    pub(super) parts: Vec<usize>,
    pub(super) states: Vec<StateSource>,
}

/// `stepWithCommands` (see [`crate::proto::lockstep`]) arriving over the connection of the
/// port `from`: the commands applied at the first tick, `n` ticks inline on this thread, and
/// the reply with the last tick's state. Each command must name a sender of the connection's
/// own client ([`same_client`]).
pub(super) fn step_with_commands(
    shared: &Shared,
    from: &str,
    bytes: &[u8],
    s: &mut CombinedScratch,
    reply: &mut Vec<u8>,
) {
    if let Err(e) = lockstep::decode_request(bytes, &mut s.req) {
        return lockstep::encode_refusal(reply, &e.to_string());
    }
    for c in &s.req.commands {
        let sender = lockstep::text(bytes, &c.sender);
        if !same_client(from, sender) {
            return lockstep::encode_refusal(
                reply,
                &format!(
                    "a command from {sender} cannot come over {from}'s connection: a client's command \
                     ports are named under the prefix of the port it steps the clock with ({})",
                    client_of(from)
                ),
            );
        }
    }
    let mut guard = lock_out(shared);
    let Some(out) = guard.as_mut() else {
        return lockstep::encode_refusal(reply, "the host is stopping");
    };
    s.parts.clear();
    for c in &s.req.commands {
        let name = lockstep::text(bytes, &c.port);
        match out.parts.iter().position(|p| p.command.name() == name) {
            Some(i) => s.parts.push(i),
            None => return lockstep::encode_refusal(reply, &format!("no part here takes commands at {name}")),
        }
    }
    s.states.clear();
    for r in &s.req.states {
        let name = lockstep::text(bytes, r);
        let found = out.parts.iter().enumerate().find_map(|(i, p)| {
            if p.state_ext.name() == name {
                Some(StateSource::StateExt(i))
            } else if p.state.name() == name {
                Some(StateSource::State(i))
            } else {
                None
            }
        });
        let found = found.or_else(|| out.sensors.iter().position(|o| o.port.name() == name).map(StateSource::Sensor));
        match found {
            Some(f) => s.states.push(f),
            None => return lockstep::encode_refusal(reply, &format!("no state port here is called {name}")),
        }
    }
    {
        let c = lock(&shared.ctl);
        if c.running || c.pending > 0 {
            return lockstep::encode_refusal(
                reply,
                "the simulation is running or has steps queued: stepWithCommands needs it paused",
            );
        }
    }
    let extra = Extra { bytes, req: &s.req, parts: &s.parts };
    if s.req.ticks == 0 {
        // Applied now, they take effect at the next tick, as if queued on command:i.
        let mut slot = lock(&shared.slot);
        let t = now(shared, &mut slot);
        extra.apply(shared, &mut slot, t, |_| {});
    }
    for k in 0..s.req.ticks {
        lock(&shared.ctl).requested += 1;
        if let Err(e) = tick_and_publish(shared, out, (k == 0).then_some(extra), false) {
            return lockstep::encode_refusal(reply, &format!("the tick failed: {e}"));
        }
        if shared.stop.load(Ordering::SeqCst) {
            return lockstep::encode_refusal(reply, "the host is stopping");
        }
    }
    let stamp = lock(&shared.ctl).stamp;
    // The stamp exactly as the ports' envelopes carry it (time to 15 significant digits, as
    // YARP writes it), so that what a client reads does not depend on the barrier.
    let stamp = stamp.as_carried();
    lockstep::begin_reply(reply, stamp.count, stamp.time, s.states.len());
    for src in &s.states {
        let b = match *src {
            StateSource::StateExt(i) => &out.parts[i].ext_buf,
            StateSource::State(i) => &out.parts[i].state_buf,
            StateSource::Sensor(j) => &out.sensors[j].buf,
        };
        lockstep::push_state(reply, b);
    }
}
