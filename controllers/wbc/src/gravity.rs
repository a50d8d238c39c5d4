//! Gravity compensation holding the robot up: the one path every `wbc` command that runs
//! it takes (`wbc sim`, `wbc gravity-comp`, the lockstep and real-time benchmarks), with what
//! the Whole-Body Interface says of how well the robot was held.

use anyhow::Result;
use controllers::gravity_comp::{GravityCompConfig, GravityCompensation};
use controllers::{run_with, ControlError, RunStats, Timing};
use devices::whole_body::WholeBody;
use nalgebra::DVector;
use wbi::{Time, WholeBodyRobot, WholeBodyStates};

/// How well the robot was held up, as the WBI estimates it (after the first 0.5 s).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HoldUp {
    /// Largest distance of the estimated base from where it was at 0.5 s (m).
    pub base_drift_m: f64,
    /// Largest |Σ f_z / (m g) − 1| of the estimated contact forces.
    pub contact_force_error: f64,
    /// Largest joint deviation from the held posture at the end (rad).
    pub posture_error_rad: f64,
    /// Both feet in contact at the end.
    pub both_feet: bool,
}

/// [`hold_up_with`] with nothing else done each tick.
pub fn hold_up(wb: &mut WholeBody, timing: Timing, duration: f64) -> Result<(RunStats, HoldUp)> {
    hold_up_with(wb, timing, duration, |_, _, _| Ok(()))
}

/// Gravity compensation with its default gains (`controllers::gravity_comp`) on `wb` for
/// `duration` seconds of robot time, through `controllers::run` with `timing`; `each_tick`
/// runs after every tick (e.g. to read a local simulator's ground truth).
pub fn hold_up_with(
    wb: &mut WholeBody,
    timing: Timing,
    duration: f64,
    mut each_tick: impl FnMut(u64, Time, &mut WholeBody) -> Result<(), ControlError>,
) -> Result<(RunStats, HoldUp)> {
    let mg = wb.model().total_mass() * wb.model().gravity.norm();
    let mut c = GravityCompensation::new(GravityCompConfig::default());
    let mut m = HoldUp::default();
    let mut base0 = None;
    let mut q = DVector::zeros(wb.model().n_joints());
    let stats = run_with(&mut c, wb, timing, duration, |k, t, robot| {
        each_tick(k, t, robot)?;
        if t.0 < 0.5 || k % 10 != 0 {
            return Ok(());
        }
        let b = robot.base_pose()?.value.pos;
        let b0 = *base0.get_or_insert(b);
        m.base_drift_m = m.base_drift_m.max((b - b0).norm());
        robot.joint_positions(&mut q)?;
        let (w, contacts) = robot.contact_wrenches();
        let fz: f64 = w.iter().map(|w| w[2]).sum();
        m.contact_force_error = m.contact_force_error.max((fz / mg - 1.0).abs());
        m.both_feet = contacts.iter().all(|&c| c);
        Ok(())
    })?;
    m.posture_error_rad = (&q - c.posture()).amax();
    Ok((stats, m))
}

/// One line (or one JSON object) of a run's loop figures and how well the robot was held.
pub fn print_hold_up(what: &str, s: &RunStats, m: &HoldUp, json: bool) {
    if json {
        println!("{}", serde_json::json!({ "run": what, "stats": s, "metrics": m }));
        return;
    }
    println!(
        "{what}: {} ticks ({:.3} s simulated) in {:.2} s: {:.0} ticks/s; loop p50 {:.0} µs, p99 {:.0} µs; \
         base drift {:.2} mm, contact force {:.2} % off m·g, posture error {:.4} rad, both feet {}",
        s.ticks,
        s.robot_time,
        s.wall_time,
        s.ticks_per_second,
        s.loop_p50_us,
        s.loop_p99_us,
        m.base_drift_m * 1e3,
        m.contact_force_error * 100.0,
        m.posture_error_rad,
        if m.both_feet { "down" } else { "NOT both down" }
    );
}

/// The JSON `wbc gravity-comp --json` prints, read back (for a caller in another process).
#[derive(Clone, Debug, PartialEq, serde::Deserialize)]
pub struct HoldUpLine {
    /// What ran.
    pub run: String,
    /// The loop's figures.
    pub stats: RunStats,
    /// How well the robot was held.
    pub metrics: HoldUp,
}
