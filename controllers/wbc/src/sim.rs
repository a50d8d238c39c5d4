//! `wbc sim`: the simulated iCub in this process, standing under gravity compensation or
//! falling with every joint idle, in lockstep or at 1 kHz against the wall clock, with what
//! only a local simulator can tell: the ground truth of the base, the contact forces, the F/T
//! sensors and the torque estimates.

use anyhow::{bail, Result};
use controllers::{run_with, ControlError, Controller, RunStats, Timing};
use devices::realtime::{RealtimeOptions, RealtimeScope, RealtimeSetup};
use devices::whole_body::WholeBody;
use sim_device::whole_body::{sim_of, whole_body};
use sim_device::{Foot, SimConfig, SimRobot};
use wbi::{ControlMode, JointSelector, Time, WholeBodyRobot};

use crate::gravity::{hold_up_with, HoldUp};

/// What drives the joints.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Drive {
    /// Every joint idle: the robot falls like a rag doll.
    Idle,
    /// PD plus gravity and contact-force compensation (thesis (6.11)) through the WBI.
    GravityComp,
}

/// A `wbc sim` run.
#[derive(Clone, Debug)]
pub struct SimRun {
    /// The simulator.
    pub config: SimConfig,
    /// What drives the joints.
    pub drive: Drive,
    /// Simulated seconds.
    pub duration: f64,
    /// `Some`: at 1 kHz against the wall clock, under these OS measures; `None`: lockstep.
    pub realtime: Option<RealtimeOptions>,
}

/// What a run measured: the loop, and the simulator's truth after the first second (or half
/// the run, if shorter).
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct SimReport {
    /// The drive.
    pub controller: String,
    /// `lockstep` or `realtime`.
    pub mode: String,
    /// The loop's figures (in real time: deadline misses and stalls).
    pub stats: RunStats,
    /// The real-time measures applied and refused.
    pub realtime: RealtimeSetup,
    /// The WBI's view, under gravity compensation.
    pub held: Option<HoldUp>,
    /// Largest distance of the true base from where it was once settled (m).
    pub base_drift_m: f64,
    /// The true base height at the end (m).
    pub base_height_m: f64,
    /// The true base's distance at the end from where it was once settled (m).
    pub final_base_drift_m: f64,
    /// How far the base sank while settling (m).
    pub settling_sink_m: f64,
    /// The true vertical contact force over m·g, averaged after settling.
    pub contact_force_z_over_mg: f64,
    /// Its largest relative error.
    pub max_contact_force_z_error: f64,
    /// The feet's true vertical forces at the end (N).
    pub left_foot_fz_n: f64,
    /// Right.
    pub right_foot_fz_n: f64,
    /// The largest static F/T force error (N).
    pub max_ft_error_n: f64,
    /// The largest error of the torque estimates the firmware closes its loop on (N m).
    pub max_torque_estimate_error_nm: f64,
    /// When the measurements start (s).
    pub settle_s: f64,
}

/// Puts every joint in idle mode and sends nothing.
struct IdleJoints;

impl Controller for IdleJoints {
    fn configure(&mut self, _robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        Ok(())
    }
    fn start(&mut self, robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        Ok(robot.set_control_mode(JointSelector::All, ControlMode::Idle)?)
    }
    fn step(&mut self, _t: Time, _robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        Ok(())
    }
    fn stop(&mut self, _robot: &mut dyn WholeBodyRobot) -> Result<(), ControlError> {
        Ok(())
    }
}

/// The truth a run accumulates after settling.
#[derive(Default)]
struct Truth {
    base0: Option<nalgebra::Vector3<f64>>,
    drift: f64,
    fz_sum: f64,
    fz_n: u64,
    fz_worst: f64,
    ft_worst: f64,
    tau_worst: f64,
}

/// Runs `spec`.
pub fn run_sim(spec: &SimRun) -> Result<SimReport> {
    if !(spec.duration.is_finite() && spec.duration > 0.0) {
        bail!("the duration must be a positive number of seconds, not {}", spec.duration);
    }
    let robot = SimRobot::new(spec.config.clone())?;
    let model = robot.model().clone();
    let mg = model.total_mass() * model.gravity.norm();
    let start_height = robot.state().base.pos.z;
    let settle = 1.0_f64.min(spec.duration / 2.0);
    let mut wb = whole_body(robot)?;
    let mut truth = Truth::default();
    let mut measure = |_: u64, _: Time, wb: &mut WholeBody| -> Result<(), ControlError> {
        let r = sim_of(wb).map_err(|e| ControlError::Computation(e.to_string()))?;
        if r.time() < settle {
            return Ok(());
        }
        let pos = r.state().base.pos;
        // Drift is measured from where the robot stands once its feet have settled.
        let b0 = *truth.base0.get_or_insert(pos);
        truth.drift = truth.drift.max((pos - b0).norm());
        let fz = r.total_contact_force_z();
        truth.fz_sum += fz;
        truth.fz_n += 1;
        truth.fz_worst = truth.fz_worst.max((fz / mg - 1.0).abs());
        truth.tau_worst = truth.tau_worst.max((r.estimated_joint_torques() - r.true_joint_torques()).amax());
        let ft = r.static_ft_force_error().map_err(|e| ControlError::Computation(e.to_string()))?;
        truth.ft_worst = truth.ft_worst.max(ft);
        Ok(())
    };
    let timing = match &spec.realtime {
        Some(rt) => Timing::Paced { ticks: 1, spin: rt.spin() },
        None => Timing::Lockstep,
    };
    // The measures hold for the run on this thread, and are undone when the scope drops.
    let scope = spec.realtime.map(|o| RealtimeScope::apply(&o));
    let (stats, held) = match spec.drive {
        Drive::GravityComp => {
            let (s, h) = hold_up_with(&mut wb, timing, spec.duration, &mut measure)?;
            (s, Some(h))
        }
        Drive::Idle => (run_with(&mut IdleJoints, &mut wb, timing, spec.duration, &mut measure)?, None),
    };
    let realtime = scope.map(|(_, setup)| setup).unwrap_or_default();
    let r = sim_of(&mut wb)?;
    let base = r.state().base.pos;
    let base0 = truth.base0.unwrap_or(base);
    Ok(SimReport {
        controller: match spec.drive {
            Drive::Idle => "idle",
            Drive::GravityComp => "gravity-comp",
        }
        .into(),
        mode: if spec.realtime.is_some() { "realtime" } else { "lockstep" }.into(),
        stats,
        realtime,
        held,
        base_drift_m: truth.drift,
        base_height_m: base.z,
        final_base_drift_m: (base - base0).norm(),
        settling_sink_m: start_height - base0.z,
        contact_force_z_over_mg: if truth.fz_n > 0 { truth.fz_sum / truth.fz_n as f64 / mg } else { 0.0 },
        max_contact_force_z_error: truth.fz_worst,
        left_foot_fz_n: r.foot_wrench(Foot::Left)[2],
        right_foot_fz_n: r.foot_wrench(Foot::Right)[2],
        max_ft_error_n: truth.ft_worst,
        max_torque_estimate_error_nm: truth.tau_worst,
        settle_s: settle,
    })
}
