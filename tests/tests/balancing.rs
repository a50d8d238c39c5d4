//! Momentum-based balancing (controllers::balancing, thesis ch. 6-8) on the simulated iCub:
//! - the torques produce the chosen contact wrenches under the rigid-contact constraint, for
//!   every force choice, checked with the model's own forward dynamics;
//! - the two-feet CoM sinusoid of §8.1.2 (y, 0.05 m, 0.3 Hz) at 100 Hz over the 1 kHz
//!   firmware, with what the robot senses (the default estimator), a robot 5 % off the
//!   controller's model, and the base from leg kinematics: checked against the simulator's
//!   ground truth (the CoM, the feet);
//! - an infeasible reference is relaxed with finite torques; bad gains are named.

use controllers::balancing::{BalancingConfig, ForceChoice, MomentumBalancing, Projector};
use controllers::Controller;
use devices::whole_body::{BaseSource, WholeBody, WholeBodyConfig};
use nalgebra::{DMatrix, DVector, Vector6};
use sim_device::whole_body::{sim_of, whole_body_with};
use sim_device::{EstimatorConfig, SimConfig, SimRobot};
use wbi::{RobotModel, WholeBodyModel, WholeBodyRobot, WholeBodyStates};

fn feed(wb: &mut WholeBody) {
    let st = sim_of(wb).unwrap().state().clone();
    wb.set_ground_truth(st.base, Vector6::from_column_slice(&st.nu.as_slice()[..6]));
}

/// The robot as the controller sees it, with perfect sensing: exact estimator, true base.
fn perfect() -> WholeBody {
    let sim = SimConfig { estimator: EstimatorConfig::exact(), ..Default::default() };
    let base = WholeBodyConfig { base: BaseSource::GroundTruth, ..Default::default() };
    whole_body_with(SimRobot::new(sim).unwrap(), base).unwrap()
}

/// `max_k ‖J_k ν̇ + J̇_k ν‖` (m/s², rad/s²) with `M ν̇ + h = Bτ + Σ J_kᵀ f_k`, the sole wrenches
/// `f_k` world-aligned at the sole origins, from the controller's last step; and `‖τ‖`.
fn contact_acceleration(c: &MomentumBalancing, wb: &mut WholeBody) -> (f64, f64) {
    let model = wb.model().clone();
    let mut rm = RobotModel::new(model.clone());
    let nv = model.nv();
    let n = model.n_joints();
    let mut st = wbi::dynamics::State::zeros(&model);
    st.base = wb.base_pose().unwrap().value;
    let mut q = DVector::zeros(n);
    let mut qd = DVector::zeros(n);
    wb.joint_positions(&mut q).unwrap();
    wb.joint_velocities(&mut qd).unwrap();
    st.joint_pos.copy_from(&q);
    st.nu.rows_mut(0, 6).copy_from(&wb.base_velocity().unwrap().value);
    st.nu.rows_mut(6, n).copy_from(&qd);
    rm.set_state(&st).unwrap();
    let mut m = DMatrix::zeros(nv, nv);
    let mut h = DVector::zeros(nv);
    rm.mass_matrix(&mut m).unwrap();
    rm.bias_forces(&mut h).unwrap();
    let mut rhs = -h;
    for (k, tau) in c.torques().iter().enumerate() {
        rhs[6 + k] += tau;
    }
    let mut jacs = Vec::new();
    for ((patch, f), pose) in c.patches().iter().zip(c.wrenches()).zip(c.contact_poses()) {
        let mut j = DMatrix::zeros(6, nv);
        rm.frame_jacobian(patch.frame, &mut j).unwrap();
        let sole = rm.frame_pose(patch.frame).unwrap();
        let force = pose.rot * f.fixed_rows::<3>(0);
        let moment = pose.rot * f.fixed_rows::<3>(3) + (pose.pos - sole.pos).cross(&force);
        let fw = Vector6::new(force.x, force.y, force.z, moment.x, moment.y, moment.z);
        rhs += j.transpose() * fw;
        jacs.push((j, rm.frame_bias_acceleration(patch.frame).unwrap()));
    }
    let nu_dot = m.cholesky().unwrap().solve(&rhs);
    let worst = jacs.iter().map(|(j, jd)| (j * &nu_dot + jd).norm()).fold(0.0, f64::max);
    (worst, c.torques().iter().map(|t| t * t).sum::<f64>().sqrt())
}

#[test]
#[ignore = "needs icub-models"]
fn the_torques_produce_the_chosen_wrenches_under_rigid_contacts() {
    test_support::refs::require_icub_model();
    // Moving (a few ticks into the sinusoid) so that velocity terms count.
    // Both pseudo-inverses of (6.17): any right inverse of Λ meets the constraint.
    for projector in [Projector::MinimumNorm, Projector::Inertia] {
        let mut norms = Vec::new();
        for (choice, ineq) in [
            (ForceChoice::MinWrenchNorm, true),
            (ForceChoice::MinWrenchNorm, false),
            (ForceChoice::MinTorqueNorm, true),
            (ForceChoice::MinTorqueNorm, false),
        ] {
            let mut wb = perfect();
            let cfg = BalancingConfig {
                force_choice: choice,
                inequalities: ineq,
                projector,
                com_amplitude: [0.0, 0.05, 0.0],
                com_frequency: 0.3,
                com_ramp: 0.0,
                ..Default::default()
            };
            let mut c = MomentumBalancing::new(cfg);
            feed(&mut wb);
            WholeBodyRobot::update(&mut wb).unwrap();
            c.configure(&mut wb).unwrap();
            c.start(&mut wb).unwrap();
            let mut worst = 0.0f64;
            let mut norm = 0.0;
            for _ in 0..30 {
                feed(&mut wb);
                let t = WholeBodyRobot::update(&mut wb).unwrap().unwrap();
                c.step(t, &mut wb).unwrap();
                let (a, tn) = contact_acceleration(&c, &mut wb);
                worst = worst.max(a);
                norm = tn;
                wb.commit().unwrap();
                sim_of(&mut wb).unwrap().step().unwrap();
            }
            eprintln!(
            "{projector:?}, {choice:?}, inequalities {ineq}: contact acceleration up to {worst:.1e}, ‖τ‖ {norm:.2} N m"
        );
            // Measured 2.4e-12 to 3.1e-12: the torque map is exact up to round-off.
            assert!(worst < 6e-12, "{projector:?} {choice:?} {ineq}: {worst}");
            norms.push(norm);
        }
        // The least torque norm has less torque than the least wrench norm, with or without
        // the inequalities.
        assert!(norms[2] < norms[0] && norms[3] < norms[1], "{projector:?}: {norms:?}");
    }
}

/// Measured 2026-12-15 (`cargo test --release -p sim-device --test balancing -- --nocapture`):
/// CoM RMS and worst (m), the soles' largest slide (m), the closest true CoP to an edge (m).
const SINUSOID: (f64, f64, f64, f64) = (1.3e-3, 2.4e-3, 3.8e-4, 8.7e-3);

#[test]
#[ignore = "needs icub-models"]
fn balances_the_com_sinusoid_with_sensed_state_a_wrong_model_and_an_estimated_base() {
    test_support::refs::require_icub_model();
    // Everything default: sensed estimator on a robot 5 % off its URDF, the base from leg
    // kinematics, the WBI's world at the left sole.
    let robot = SimRobot::new(SimConfig::default()).unwrap();
    let mut wb = whole_body_with(robot, WholeBodyConfig::default()).unwrap();
    let cfg = BalancingConfig { com_amplitude: [0.0, 0.05, 0.0], com_frequency: 0.3, ..Default::default() };
    let mut c = MomentumBalancing::new(cfg);
    let (mut sum2, mut n, mut worst, mut slip, mut margin) = (0.0, 0usize, 0.0f64, 0.0f64, f64::INFINITY);
    WholeBodyRobot::update(&mut wb).unwrap();
    c.configure(&mut wb).unwrap();
    c.start(&mut wb).unwrap();
    let mut start = None;
    // 100 Hz over the 1 kHz firmware, in lockstep (what `Timing::LockstepEvery { ticks: 10 }`
    // does, written out to read the controller's status each tick).
    for _ in 0..1000 {
        let t = WholeBodyRobot::update(&mut wb).unwrap().unwrap();
        c.step(t, &mut wb).unwrap();
        wb.commit_and_step(10).unwrap();
        let s = c.status();
        let e = (s.com - s.com_ref).norm();
        sum2 += e * e;
        n += 1;
        worst = worst.max(e);
        let sim = sim_of(&mut wb).unwrap();
        let soles = [sim.frame_pose("l_sole").unwrap(), sim.frame_pose("r_sole").unwrap()];
        let s0 = *start.get_or_insert(soles);
        for k in 0..2 {
            slip = slip.max((soles[k].pos - s0[k].pos).norm());
        }
        // The true CoPs against the real soles (their faces 10.5 mm below the sole frames).
        for (k, foot) in [sim_device::Foot::Left, sim_device::Foot::Right].into_iter().enumerate() {
            let w = sim.foot_wrench(foot);
            let r = soles[k].rot.transpose();
            let f = r * nalgebra::Vector3::new(w[0], w[1], w[2]);
            let mo = r * nalgebra::Vector3::new(w[3], w[4], w[5]);
            if f.z > 20.0 {
                let zc = -0.0105;
                let (x, y) = ((zc * f.x - mo.y) / f.z, (mo.x + zc * f.y) / f.z);
                let (ylo, yhi) = if k == 0 { (-0.031, 0.041) } else { (-0.041, 0.031) };
                margin = margin.min((x + 0.0535).min(0.1065 - x).min(y - ylo).min(yhi - y));
            }
        }
    }
    let rms = (sum2 / n as f64).sqrt();
    eprintln!(
        "10 s at 100 Hz: CoM RMS {rms:.2e} m, worst {worst:.2e} m; soles slid {slip:.2e} m; closest true CoP {margin:.2e} m from an edge"
    );
    let sim = sim_of(&mut wb).unwrap();
    assert!(sim.state().base.pos.z > 0.6, "it stood");
    assert!(rms < 2.0 * SINUSOID.0 && worst < 2.0 * SINUSOID.1, "{rms} {worst}");
    assert!(slip < 2.0 * SINUSOID.2, "{slip}");
    assert!(margin > SINUSOID.3 / 2.0, "{margin}");
}

#[test]
#[ignore = "needs icub-models"]
fn a_com_reference_outside_the_feet_is_relaxed_and_bad_gains_are_named() {
    test_support::refs::require_icub_model();
    // 0.3 m sideways: the CoM cannot follow within the support polygon. The QP relaxes to
    // the nearest physical wrenches (the status says how much of the demand it leaves), and
    // every torque sent is finite, whatever the robot then does.
    let mut wb = perfect();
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
    // Bad gains and tasks: errors that name the key.
    let hand = |frame: &str, duration: f64, offset: [f64; 3]| BalancingConfig {
        hand_tasks: vec![controllers::balancing::HandTask { frame: frame.into(), start: 1.0, duration, offset }],
        ..Default::default()
    };
    for (cfg, key) in [
        (BalancingConfig { k_com_position: f64::NAN, ..Default::default() }, "k_com_position"),
        (BalancingConfig { torque_weight: 0.0, ..Default::default() }, "torque_weight"),
        (BalancingConfig { feet: vec!["no_sole".into()], ..Default::default() }, "no_sole"),
        (BalancingConfig { cop_margin: 0.5, ..Default::default() }, "cop_margin"),
        (BalancingConfig { torque_norm_regularization: -1.0, ..Default::default() }, "torque_norm_regularization"),
        (hand("no_hand", 1.0, [0.0; 3]), "hand_tasks[0].frame"),
        (hand("r_hand", 0.0, [0.0; 3]), "hand_tasks[0]"),
        (hand("r_hand", 1.0, [2.0, 0.0, 0.0]), "hand_tasks[0]: no posture"),
    ] {
        let e = MomentumBalancing::new(cfg).configure(&mut wb).expect_err("refused").to_string();
        assert!(e.contains(key), "{e}");
    }
}
