//! The sampler: a thread that reads the newest state of the robot's boards and streams at
//! most [`super::frame::MAX_RATE_HZ`] times a second and makes each sample one frame
//! ([`super::frame`]), with the overlays computed from it ([`super::overlay`]). With no page
//! connected it samples nothing.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use axum::body::Bytes;
use devices::interfaces::{AxisInfo, Encoders, TorqueControl};
use devices::nwc::{Network, RemoteBaseState, RemoteControlBoard, RemoteSensors, RobotMonitor};
use devices::telemetry::TelemetryReader;
use devices::Device;
use tokio::sync::watch;

use super::{frame, overlay};

/// What the sampler reads: the boards, and the other streams where the robot has them.
pub struct Sources {
    /// The control boards, in the hello's order.
    pub boards: Vec<RemoteControlBoard>,
    /// The simulator's ground-truth base state, where the robot publishes it.
    pub base: Option<RemoteBaseState>,
    /// Per foot of [`overlay::FEET`]: its F/T server and the sensor's index there.
    pub feet: Vec<Option<(RemoteSensors, usize)>>,
    /// The robot's status, pushes and safety events.
    pub monitor: RobotMonitor,
    /// The overlays' model, if the URDF loads as one.
    pub overlay: Option<overlay::OverlayModel>,
    /// The boards' joints in all.
    pub joints: usize,
    /// The run's telemetry: its port, our reader once it is found, and when it was last
    /// looked for.
    pub telemetry: (String, Option<TelemetryReader>, Option<Instant>),
    /// The network the robot is on.
    pub net: Network,
    /// Our ports' prefix.
    pub local: String,
}

impl Sources {
    /// Subscribes to the state streams, or unsubscribes from them. Best effort: a stream
    /// that cannot be attached shows as lost.
    fn watch(&mut self, on: bool) {
        for b in &mut self.boards {
            let r = if on { b.attach_state_stream() } else { b.detach_state_stream() };
            if let Err(e) = r {
                tracing::debug!("wbc view: a board's stream ({on}): {e}");
            }
        }
        for (s, _) in self.feet.iter_mut().flatten() {
            let r = if on { s.attach_stream() } else { s.detach_stream() };
            if let Err(e) = r {
                tracing::debug!("wbc view: an F/T stream ({on}): {e}");
            }
        }
        if let Some(b) = &mut self.base {
            let r = if on { b.attach() } else { b.detach() };
            if let Err(e) = r {
                tracing::debug!("wbc view: the base state ({on}): {e}");
            }
        }
    }

    /// The newest telemetry, under a second old; looks for the port once a second until a
    /// run publishes it.
    fn telemetry(&mut self) -> Option<devices::telemetry::Telemetry> {
        let (remote, reader, looked) = &mut self.telemetry;
        if reader.is_none() && looked.is_none_or(|t| t.elapsed() > Duration::from_secs(1)) {
            *looked = Some(Instant::now());
            let listed = self.net.client().and_then(|c| c.query(remote).ok().flatten()).is_some();
            if listed {
                *reader = TelemetryReader::connect(&self.net, remote, &format!("{}/telemetry:i", self.local)).ok();
            }
        }
        match reader.as_ref()?.latest() {
            Ok(Some((v, _, age))) if age < Duration::from_secs(1) => Some(v),
            _ => None,
        }
    }
}

/// The sampler: the newest state of every board and stream, at most once a `period`, as one
/// frame.
pub fn sample(mut src: Sources, period: Duration, tx: &watch::Sender<Bytes>, stop: &AtomicBool) {
    let n = src.joints;
    let (mut q, mut tau) = (vec![0.0; n], vec![f64::NAN; n]);
    let mut scratch: Vec<Vec<f64>> = src.boards.iter().map(|b| vec![0.0; b.axes()]).collect();
    let mut ft: Vec<Option<[f64; 6]>> = vec![None; src.feet.len()];
    let mut next = Instant::now();
    // Whether the state streams are subscribed, and since when.
    let mut watching: Option<Instant> = Some(Instant::now());
    while !stop.load(Ordering::SeqCst) {
        // No page connected (the server's own receiver only): the state streams are
        // unsubscribed (the robot writes nothing for us) and nothing is sampled, but the
        // events are taken as they come, so that none is lost from the count.
        if tx.receiver_count() <= 1 {
            if watching.take().is_some() {
                src.watch(false);
            }
            src.monitor.poll();
            std::thread::sleep(period);
            next = Instant::now();
            continue;
        }
        if watching.is_none() {
            src.watch(true);
            watching = Some(Instant::now());
        }
        // The streams' first messages take a few milliseconds to come after a subscription:
        // no state is called lost before.
        let settling = watching.is_some_and(|t| t.elapsed() < Duration::from_millis(300));
        let mut lost = false;
        let mut time = f64::NAN;
        let mut k = 0;
        for (b, s) in src.boards.iter_mut().zip(&mut scratch) {
            match Encoders::encoders(b, s) {
                Ok(st) if st.is_valid() => time = if time.is_nan() { st.time } else { time.max(st.time) },
                Ok(_) => {}
                Err(_) => lost = true,
            }
            q[k..k + s.len()].copy_from_slice(s);
            match TorqueControl::torques(b, s) {
                Ok(_) => tau[k..k + s.len()].copy_from_slice(s),
                Err(_) => tau[k..k + s.len()].fill(f64::NAN),
            }
            k += s.len();
        }
        for (m, f) in ft.iter_mut().zip(&src.feet) {
            *m = f.as_ref().and_then(|(s, i)| {
                let mut w = [0.0; 6];
                s.ft_sensors()?.ft_measure(*i, &mut w).ok().map(|_| w)
            });
        }
        let sent_ms = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs_f64() * 1e3)
            .unwrap_or(0.0);
        let truth = src.base.as_ref().and_then(|b| match b.latest() {
            // Older than a second of wall time: the robot (or its publisher) went away.
            Ok(Some((s, _, age))) if age < Duration::from_secs(1) => Some(pose_of(&s)),
            Ok(_) => None,
            Err(_) => None,
        });
        if src.base.is_some() && truth.is_none() {
            lost = true;
        }
        let seen = src.monitor.poll().clone();
        let overlays =
            src.overlay.as_mut().map(|o| o.update(&q, truth.as_ref(), &ft, seen.push.as_ref(), time).clone());
        let (pose, estimated) = match (truth, overlays.as_ref().and_then(|o| o.base)) {
            (Some(p), _) => (Some(p), false),
            (None, Some((p, est))) => (Some(p), est),
            (None, None) => (None, false),
        };
        let status = src.monitor.fresh_status(Duration::from_secs(1)).cloned();
        let telemetry = src.telemetry();
        let extras = frame::Extras {
            torques: Some(&tau),
            overlays: overlays.as_ref(),
            status: status.as_ref(),
            events: seen.last_event.as_deref().map(|t| (seen.events, t)),
            telemetry: telemetry.as_ref(),
            base_estimated: estimated,
        };
        if settling && lost {
            std::thread::sleep(period);
            continue;
        }
        let bytes =
            frame::encode_state_with(&frame::StateFrame { lost, time, sent_ms, base: pose, joints: &q }, &extras);
        // Only the newest sample is kept: pages that lag skip to it. (Shared, not copied, by
        // every page.)
        tx.send_replace(Bytes::from(bytes));
        next += period;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else {
            next = now;
        }
    }
}

/// Position and quaternion (x y z w) of a base state's pose (roll, pitch, yaw: `R = Rz Ry Rx`).
fn pose_of(s: &devices::interfaces::BaseState) -> [f64; 7] {
    let v = &s.values;
    let q = nalgebra::UnitQuaternion::from_euler_angles(v[3], v[4], v[5]);
    [v[0], v[1], v[2], q.i, q.j, q.k, q.w]
}
