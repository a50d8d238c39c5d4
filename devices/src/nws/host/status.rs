//! The host's own status stream, `/<robot>/status:o` ([`crate::proto::status`]).

use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use yarp_lite::Port;

use super::shared::{lock, Shared};
use crate::proto::status::{client_prefix, HostStatusMessage};

/// How often the status is published (wall time).
pub const STATUS_PERIOD: Duration = Duration::from_millis(100);

/// Publishes the status every [`STATUS_PERIOD`] until the host stops; `control` are the
/// ports whose connections count as clients.
pub(super) fn publish_status(shared: &Shared, port: &Port, control: &[Port]) {
    let mut last = (Instant::now(), lock(&shared.ctl).done);
    let mut clients: Vec<String> = Vec::new();
    while !shared.stop.load(Ordering::SeqCst) {
        std::thread::sleep(STATUS_PERIOD);
        let (done, time, late, running) = {
            let c = lock(&shared.ctl);
            (c.done, c.time, c.late, c.running)
        };
        let (trips, refused) = {
            let slot = lock(&shared.slot);
            slot.parts.iter().fold((0, 0), |(t, r), p| (t + p.safety.counters.trips, r + p.safety.counters.refused))
        };
        let now = Instant::now();
        let dt = now.duration_since(last.0).as_secs_f64();
        let ticks_per_s = if dt > 0.0 { done.saturating_sub(last.1) as f64 / dt } else { 0.0 };
        last = (now, done);
        clients.clear();
        for p in control {
            for from in p.inputs() {
                let c = client_prefix(&from);
                if !clients.iter().any(|x| x == c) {
                    clients.push(c.to_string());
                }
            }
        }
        clients.sort();
        let m = HostStatusMessage {
            time,
            ticks: done,
            ticks_per_s,
            late_ticks: late,
            running,
            trips,
            refused,
            clients: clients.clone(),
        };
        if port.write(&m.to_bottle()).is_err() {
            return; // closed: the host is stopping
        }
    }
}
