//! Momentum-based balancing (controllers::balancing, thesis ch. 6) on the simulated iCub, with
//! the exact estimator and the simulator's base (what the controller gets with perfect
//! sensing): standing, and the two-feet CoM sinusoid of §8.1.2 (y, 0.05 m, 0.3 Hz). With the
//! default, sensed estimator the controller is not tuned yet (M5).

use controllers::balancing::{BalancingConfig, MomentumBalancing, Postural};
use controllers::Controller;
use devices::wholebody::{BaseSource, WholeBody, WholeBodyConfig};
use sim_device::whole_body::{sim_of, whole_body_with};
use sim_device::{EstimatorConfig, SimConfig, SimRobot};
use wbi::WholeBodyRobot;

#[path = "../../tests/support/icub.rs"]
mod icub;
#[path = "../../tests/support/skip.rs"]
mod skip;

fn feed(wb: &mut WholeBody) {
    let st = sim_of(wb).unwrap().state().clone();
    wb.set_ground_truth(st.base, nalgebra::Vector6::from_column_slice(&st.nu.as_slice()[..6]));
}

/// CoM tracking RMS and worst (m), and the largest posture error (rad), over `seconds`.
fn run(cfg: BalancingConfig, seconds: f64) -> (f64, f64, f64) {
    let sim = SimConfig { estimator: EstimatorConfig::exact(), ..Default::default() };
    let base = WholeBodyConfig { base: BaseSource::GroundTruth, ..Default::default() };
    let mut wb = whole_body_with(SimRobot::new(sim).unwrap(), base).unwrap();
    let mut c = MomentumBalancing::new(cfg);
    feed(&mut wb);
    WholeBodyRobot::update(&mut wb).unwrap();
    c.configure(&mut wb).unwrap();
    c.start(&mut wb).unwrap();
    let (mut sum2, mut worst, mut posture, mut n) = (0.0, 0.0f64, 0.0f64, 0usize);
    for _ in 0..(seconds * 1000.0) as usize {
        feed(&mut wb);
        let t = WholeBodyRobot::update(&mut wb).unwrap().unwrap();
        c.step(t, &mut wb).unwrap();
        wb.commit().unwrap();
        sim_of(&mut wb).unwrap().step().unwrap();
        let s = c.status();
        let e = (s.com - s.com_ref).norm();
        sum2 += e * e;
        worst = worst.max(e);
        posture = posture.max(s.posture_error);
        n += 1;
        assert!(s.relaxed.is_none(), "the QP met every demand");
    }
    assert!(sim_of(&mut wb).unwrap().state().base.pos.z > 0.6, "it stood");
    ((sum2 / n as f64).sqrt(), worst, posture)
}

/// Measured 2026-12-15: standing with the plain gains, CoM worst (m) and posture (rad); with
/// Lemma 8.1's; the sinusoid's CoM rms and worst (m) and posture (rad).
const MEASURED: (f64, f64, f64, f64, f64, f64, f64) = (1.8e-4, 0.021, 1.8e-4, 0.021, 1.0e-3, 4.9e-3, 0.68);

#[test]
fn balances_standing_and_tracks_the_com_sinusoid_with_perfect_sensing() {
    if !icub::have_model() {
        return;
    }
    let (rms, worst, posture) = run(BalancingConfig::default(), 3.0);
    eprintln!("standing, plain gains: CoM rms {rms:.2e} worst {worst:.2e} m, posture error up to {posture:.4} rad");
    assert!(worst < 2.0 * MEASURED.0 && posture < 2.0 * MEASURED.1, "{worst} {posture}");
    let lemma = BalancingConfig { postural: Postural::Lemma81, ..Default::default() };
    let (_, worst, posture) = run(lemma, 3.0);
    eprintln!("standing, Lemma 8.1's gains: CoM worst {worst:.2e} m, posture error up to {posture:.4} rad");
    assert!(worst < 2.0 * MEASURED.2 && posture < 2.0 * MEASURED.3, "{worst} {posture}");
    let sinusoid = BalancingConfig { com_amplitude: [0.0, 0.05, 0.0], com_frequency: 0.3, ..Default::default() };
    let (rms, worst, posture) = run(sinusoid, 6.0);
    eprintln!("CoM sinusoid: rms {rms:.2e} worst {worst:.2e} m, posture error up to {posture:.3} rad");
    // The posture moves with the CoM (legs and torso) and comes back: bounded.
    assert!(rms < 2.0 * MEASURED.4 && worst < 2.0 * MEASURED.5, "{rms} {worst}");
    assert!(posture < 2.0 * MEASURED.6, "{posture}");
}

#[test]
fn a_com_reference_outside_the_feet_is_relaxed_and_bad_gains_are_named() {
    if !icub::have_model() {
        return;
    }
    // 0.3 m sideways: the CoM cannot follow within the support polygon. The QP relaxes to
    // the nearest physical wrenches (the status says how much of the demand it leaves), and
    // every torque sent is finite, whatever the robot then does.
    let sim = SimConfig { estimator: EstimatorConfig::exact(), ..Default::default() };
    let base = WholeBodyConfig { base: BaseSource::GroundTruth, ..Default::default() };
    let mut wb = whole_body_with(SimRobot::new(sim).unwrap(), base).unwrap();
    let cfg = BalancingConfig { com_amplitude: [0.0, 0.3, 0.0], com_frequency: 0.5, ..Default::default() };
    let mut c = MomentumBalancing::new(cfg);
    feed(&mut wb);
    WholeBodyRobot::update(&mut wb).unwrap();
    c.configure(&mut wb).unwrap();
    c.start(&mut wb).unwrap();
    let mut relaxed = 0;
    for _ in 0..600 {
        feed(&mut wb);
        let t = WholeBodyRobot::update(&mut wb).unwrap().unwrap();
        match c.step(t, &mut wb) {
            Ok(()) => {
                assert!(c.torques().iter().all(|v| v.is_finite()));
                if let Some(r) = c.status().relaxed {
                    assert!(r.is_finite() && r > 0.0);
                    relaxed += 1;
                }
            }
            // A numerical failure is an error and nothing is sent: also defined.
            Err(e) => {
                eprintln!("stopped: {e}");
                break;
            }
        }
        wb.commit().unwrap();
        sim_of(&mut wb).unwrap().step().unwrap();
    }
    eprintln!("relaxed on {relaxed} ticks of 600");
    assert!(relaxed > 0, "the demand outran the feet");
    // Bad gains: errors that name the key.
    for (cfg, key) in [
        (BalancingConfig { k_com_position: f64::NAN, ..Default::default() }, "k_com_position"),
        (BalancingConfig { torque_weight: 0.0, ..Default::default() }, "torque_weight"),
        (BalancingConfig { feet: vec!["no_sole".into()], ..Default::default() }, "no_sole"),
    ] {
        let e = MomentumBalancing::new(cfg).configure(&mut wb).expect_err("refused").to_string();
        assert!(e.contains(key), "{e}");
    }
}
