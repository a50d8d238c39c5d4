//! A balancing run's metrics, from its log: CoM tracking, CoP margins (desired, measured,
//! true), momentum and posture errors and their trends, torques, the feet's slip.

use anyhow::{Context, Result};
use controllers::contact::{centre_of_pressure, ContactPatch};
use controllers::wrench_qp::ContactPose;
use nalgebra::{Vector3, Vector6};

use super::log::Log;

/// The real (unshrunk) patch of each foot, for the CoP margins.
pub fn real_patches(model: &wbi::Model, feet: &[String]) -> Result<Vec<ContactPatch>> {
    feet.iter().map(|f| ContactPatch::from_sole_box(model, f).with_context(|| format!("the patch of {f}"))).collect()
}

/// The CoP, in a patch's contact frame, of a wrench given world-aligned about the sole
/// frame's origin (force first), the contact frame at `pose`.
pub fn cop_of_sole_wrench(patch: &ContactPatch, pose: &ContactPose, w: &Vector6<f64>) -> Option<(f64, f64)> {
    let (f, m) = (w.fixed_rows::<3>(0).into_owned(), w.fixed_rows::<3>(3).into_owned());
    // The sole's origin in world: the contact origin minus the patch's offset.
    let sole = pose.pos - pose.rot * patch.placement.pos;
    let m_c = m - (pose.pos - sole).cross(&f);
    let (fc, mc) = (pose.rot.transpose() * f, pose.rot.transpose() * m_c);
    centre_of_pressure(&Vector6::new(fc.x, fc.y, fc.z, mc.x, mc.y, mc.z))
}

/// Distance of a CoP inside a patch's rectangle to its nearest edge (m; negative outside).
pub fn edge_distance(patch: &ContactPatch, cop: (f64, f64)) -> f64 {
    let (x, y) = cop;
    (x + patch.x.0).min(patch.x.1 - x).min(y + patch.y.0).min(patch.y.1 - y)
}

/// The metrics of a run.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Metrics {
    /// Ticks logged and simulated seconds.
    pub ticks: usize,
    /// Simulated time reached (s).
    pub time: f64,
    /// The CoM's tracking error: RMS and worst (m).
    pub com_rms: f64,
    /// Worst.
    pub com_worst: f64,
    /// The smallest distance of a CoP to its foot's real edge (m), as the controller asked
    /// it, as the F/T sensors measured it, and as it truly was (in-process).
    pub cop_margin_desired: f64,
    /// Measured.
    pub cop_margin_measured: f64,
    /// True (in-process).
    pub cop_margin_true: Option<f64>,
    /// The momentum error: worst, and RMS over the last second.
    pub momentum_error_worst: f64,
    /// RMS over the last second.
    pub momentum_error_final: f64,
    /// The momentum error's RMS over the last quarter of the run against its RMS over the
    /// second quarter (after the start's transient), falls included: about 1 while it
    /// stays bounded ([`MOMENTUM_BOUNDED_RATIO`]).
    pub momentum_error_growth: f64,
    /// The posture error: worst, and the slope of its linear fit over the run (rad/s).
    pub posture_worst: f64,
    /// Slope.
    pub posture_growth: f64,
    /// The largest torque (N m).
    pub torque_max: f64,
    /// Ticks where the QP was relaxed.
    pub relaxed_ticks: usize,
    /// The largest slide and lift of a sole in the contact set from where it started (m;
    /// in-process).
    pub foot_slip: Option<f64>,
    /// Lift.
    pub foot_lift: Option<f64>,
    /// Whether the robot stayed up (in-process: the base above 0.45 m; else: the run ended).
    pub upright: bool,
    /// Until when the trends (posture growth, final momentum error) are taken: the run's end,
    /// or half a second before a fall.
    pub upright_time: f64,
}

/// Least-squares slope of `y` against `x`.
pub fn slope(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len() as f64;
    if x.len() < 2 {
        return 0.0;
    }
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let sxx: f64 = x.iter().map(|a| (a - mx) * (a - mx)).sum();
    if sxx > 0.0 {
        sxy / sxx
    } else {
        0.0
    }
}

/// The momentum error is bounded when [`Metrics::momentum_error_growth`] is at most this. The
/// two-feet sinusoid measures 0.92 over 10 s and 1.08 over 6 s (a periodic steady state); a
/// run that falls, 3700 (a 300 N push)
/// (`controllers/wbc/tests/claims.rs`).
pub const MOMENTUM_BOUNDED_RATIO: f64 = 2.0;

/// RMS of `v` over the last quarter of `t`'s span against its RMS over the second quarter.
pub fn late_to_early_rms(t: &[f64], v: &[f64]) -> f64 {
    let (Some(&t0), Some(&t1)) = (t.first(), t.last()) else { return f64::NAN };
    let q = (t1 - t0) / 4.0;
    let rms = |lo: f64, hi: f64| {
        let w: Vec<f64> = t.iter().zip(v).filter(|(x, _)| **x >= lo && **x <= hi).map(|(_, y)| *y).collect();
        (w.iter().map(|y| y * y).sum::<f64>() / w.len().max(1) as f64).sqrt()
    };
    rms(t1 - q, t1) / rms(t0 + q, t0 + 2.0 * q)
}

/// The metrics of a log; `patches` are the feet's real patches.
pub fn metrics(log: &Log, patches: &[ContactPatch], completed: bool) -> Metrics {
    let s = &log.samples;
    let mut m = Metrics { ticks: s.len(), time: s.last().map_or(0.0, |x| x.t), ..Default::default() };
    if s.is_empty() {
        return m;
    }
    let e: Vec<f64> = s.iter().map(|x| (Vector3::from(x.com) - Vector3::from(x.com_ref)).norm()).collect();
    m.com_rms = (e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt();
    m.com_worst = e.iter().cloned().fold(0.0, f64::max);
    let (mut dd, mut dm, mut dt) = (f64::INFINITY, f64::INFINITY, None::<f64>);
    let (mut slip, mut lift) = (None::<f64>, None::<f64>);
    for x in s {
        for (k, f) in x.feet.iter().enumerate() {
            let Some(p) = patches.get(k) else { continue };
            // A foot out of the contact set (lifted) is not judged.
            if f.cop.is_none() && f.fz == 0.0 {
                continue;
            }
            if let Some(c) = f.cop {
                dd = dd.min(edge_distance(p, c));
            }
            if let Some(c) = f.cop_measured.filter(|_| f.fz_measured > 20.0) {
                dm = dm.min(edge_distance(p, c));
            }
            if let Some(c) = f.cop_true.filter(|_| f.fz_true.unwrap_or(0.0) > 20.0) {
                let d = edge_distance(p, c);
                dt = Some(dt.map_or(d, |v: f64| v.min(d)));
            }
            if let Some(v) = f.slip {
                slip = Some(slip.map_or(v, |a: f64| a.max(v)));
            }
            if let Some(v) = f.lift {
                lift = Some(lift.map_or(v, |a: f64| a.max(v)));
            }
        }
    }
    m.cop_margin_desired = dd;
    m.cop_margin_measured = dm;
    m.cop_margin_true = dt;
    m.foot_slip = slip;
    m.foot_lift = lift;
    m.momentum_error_worst = s.iter().map(|x| x.momentum_error).fold(0.0, f64::max);
    let (ts, es): (Vec<f64>, Vec<f64>) = s.iter().map(|x| (x.t, x.momentum_error)).unzip();
    m.momentum_error_growth = late_to_early_rms(&ts, &es);
    m.upright = completed && log.meta.get("fell_at").is_none();
    // The trends are over the time the robot stood: up to half a second before a fall (or
    // before the run stopped).
    let t_end = match log.meta.get("fell_at").and_then(|v| v.as_f64()) {
        Some(t) => t - 0.5,
        None if !completed => m.time - 0.5,
        None => m.time,
    };
    m.upright_time = t_end.max(0.0);
    let last: Vec<f64> = s.iter().filter(|x| x.t >= t_end - 1.0 && x.t <= t_end).map(|x| x.momentum_error).collect();
    m.momentum_error_final = (last.iter().map(|v| v * v).sum::<f64>() / last.len().max(1) as f64).sqrt();
    m.posture_worst = s.iter().map(|x| x.posture_error).fold(0.0, f64::max);
    let t: Vec<f64> = s.iter().filter(|x| x.t <= t_end).map(|x| x.t).collect();
    let p: Vec<f64> = s.iter().filter(|x| x.t <= t_end).map(|x| x.posture_error).collect();
    m.posture_growth = slope(&t, &p);
    m.torque_max = s.iter().map(|x| x.torque_max).fold(0.0, f64::max);
    m.relaxed_ticks = s.iter().filter(|x| x.relaxed).count();
    m
}
