//! F/T sensor wrenches and joint torques estimated from them, on the iCub model:
//! - standing still, each sensor measures the weight of what lies beyond it plus the contact
//!   wrench there, computed independently from the URDF's link masses and frame poses;
//! - for random motions and random foot wrenches, torques estimated from the sensor wrenches
//!   equal the inverse dynamics with the contacts (which the estimator never sees);
//! - the same holds on a model re-rooted at the left sole (the sensor splits flip side);
//! - bad input is a typed error.

use nalgebra::{DVector, Vector3};
use wbi::dynamics::{self, Data, DynamicsError, State};
use wbi::ft::{estimate_joint_torques, ft_sensor_wrenches, joint_torques_from_ft, subtree_of_frame, FrameWrench};
use wbi::sensors::MeasureDirection;
use wbi::spatial::{axis_angle, Force, Se3};
use wbi::{Model, ModelOptions};

mod common;

struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
    fn v3(&mut self, s: f64) -> Vector3<f64> {
        Vector3::new(self.next() * s, self.next() * s, self.next() * s)
    }
}

fn icub(base: Option<&str>) -> (Model, urdf_rs::Robot) {
    let path = test_support::refs::require_icub_model();
    let m = Model::from_urdf_file(
        &path,
        &ModelOptions { base, joints: Some(&wbi::icub::THESIS_JOINTS), ..Default::default() },
    )
    .unwrap();
    (m, urdf_rs::read_file(&path).unwrap())
}

fn random_state(m: &Model, r: &mut Lcg) -> State {
    let rot = axis_angle(&r.v3(1.0).normalize(), r.next() * 3.0);
    State {
        base: Se3::new(rot, r.v3(1.0)),
        joint_pos: DVector::from_fn(m.n_joints(), |_, _| r.next()),
        nu: DVector::from_fn(m.nv(), |_, _| r.next() * 2.0),
    }
}

#[test]
#[ignore = "needs icub-models"]
fn standing_still_each_sensor_carries_the_weight_beyond_it_and_the_contact() {
    let (m, urdf) = icub(None);
    let mut d = Data::new(&m);
    let mut r = Lcg(7);
    for _ in 0..5 {
        let mut st = random_state(&m, &mut r);
        st.nu.fill(0.0);
        let zero = DVector::zeros(m.nv());
        let sole = m.frame("l_sole").unwrap();
        let contact = Force::new(r.v3(100.0), r.v3(5.0));
        let mut out = vec![Force::ZERO; m.ft_sensors.len()];
        ft_sensor_wrenches(&m, &mut d, &st, &zero, &[FrameWrench { frame: sole, wrench: contact }], &mut out).unwrap();
        dynamics::forward_kinematics(&m, &mut d, &st).unwrap();
        for (k, s) in m.ft_sensors.iter().enumerate() {
            let ps = dynamics::frame_pose(&m, &d, s.frame).unwrap();
            // What the parent side exerts on the child side, world axes, about the sensor origin:
            // it holds up the child side's links and balances the contact beyond it.
            let (mut f, mut tq) = (Vector3::zeros(), Vector3::zeros());
            for l in &s.child_side {
                let link = urdf.links.iter().find(|x| &x.name == l).unwrap();
                let mass = link.inertial.mass.value;
                let pl = dynamics::frame_pose(&m, &d, m.frame(l).unwrap()).unwrap();
                let com = pl.apply(&Vector3::from(link.inertial.origin.xyz.0));
                let weight = m.gravity * mass;
                f -= weight;
                tq -= (com - ps.pos).cross(&weight);
            }
            if s.child_side.iter().any(|l| l == "l_sole") {
                let pc = dynamics::frame_pose(&m, &d, sole).unwrap();
                let (fc, mc) = (pc.rot * contact.lin, pc.rot * contact.ang);
                f -= fc;
                tq -= mc + (pc.pos - ps.pos).cross(&fc);
            }
            let sign = if s.direction == MeasureDirection::ChildToParent { -1.0 } else { 1.0 };
            let expect = Force::new(ps.rot.transpose() * f * sign, ps.rot.transpose() * tq * sign);
            let err = (out[k].lin - expect.lin).norm().max((out[k].ang - expect.ang).norm());
            assert!(err < 1e-10, "{}: {:?} vs {:?}", s.name, out[k], expect);
        }
    }
}

fn check_estimate_matches_inverse_dynamics(m: &Model, seed: u64) {
    let mut d = Data::new(m);
    let mut r = Lcg(seed);
    let soles = [m.frame("l_sole").unwrap(), m.frame("r_sole").unwrap()];
    let mut worst: f64 = 0.0;
    for _ in 0..20 {
        let st = random_state(m, &mut r);
        let nu_dot = DVector::from_fn(m.nv(), |_, _| r.next() * 3.0);
        let contacts: Vec<FrameWrench> =
            soles.iter().map(|&f| FrameWrench { frame: f, wrench: Force::new(r.v3(150.0), r.v3(10.0)) }).collect();
        let mut measured = vec![Force::ZERO; m.ft_sensors.len()];
        ft_sensor_wrenches(m, &mut d, &st, &nu_dot, &contacts, &mut measured).unwrap();
        let mut est = DVector::zeros(m.n_joints());
        joint_torques_from_ft(m, &mut d, &st, &nu_dot, &measured, &mut est).unwrap();
        // Inverse dynamics with the contacts, as body wrenches.
        let fext = common::body_wrenches(m, &contacts);
        dynamics::rnea(m, &mut d, &st, &nu_dot, Some(&fext)).unwrap();
        let truth = d.tau.rows(m.base_dofs(), m.n_joints()).into_owned();
        let scale = truth.amax().max(1.0);
        worst = worst.max((&est - &truth).amax() / scale);
    }
    assert!(worst < 1e-12, "worst relative error {worst:e}");
}

#[test]
#[ignore = "needs icub-models"]
fn torques_from_sensor_wrenches_equal_inverse_dynamics_with_the_unseen_contacts() {
    let (m, _) = icub(None);
    check_estimate_matches_inverse_dynamics(&m, 11);
}

#[test]
#[ignore = "needs icub-models"]
fn pushes_between_the_sensors_are_estimated_per_subtree_and_leave_the_torques_exact() {
    // A push on the chest (the base's subtree) and one on the left thigh (between the left leg
    // and foot sensors), with both feet on the floor: the sensors see them only through the
    // motion's balance. Declared as unknown wrenches (one frame per subtree) they are recovered
    // and the torques are those of inverse dynamics; declared known, the same; ignored, the
    // joints on whose far side they act (torso, left hip yaw) are wrong.
    let (m, _) = icub(None);
    let mut d = Data::new(&m);
    let mut r = Lcg(5);
    let f = |n: &str| m.frame(n).unwrap_or_else(|| panic!("frame {n}"));
    let (chest, thigh, lsole, rsole) = (f("chest"), f("l_upper_leg"), f("l_sole"), f("r_sole"));
    assert_eq!(subtree_of_frame(&m, chest).unwrap().0, None, "the chest is in the base's subtree");
    let leg = m.ft_sensors.iter().position(|s| s.name == "l_leg_ft").unwrap();
    assert_eq!(subtree_of_frame(&m, thigh).unwrap().0, Some(leg), "the thigh is beyond the left leg sensor");
    let (mut worst_tau, mut worst_w, mut ignored): (f64, f64, f64) = (0.0, 0.0, 0.0);
    for _ in 0..20 {
        let st = random_state(&m, &mut r);
        let mut nu_dot = DVector::from_fn(m.nv(), |_, _| r.next() * 3.0);
        let acting = [
            FrameWrench { frame: chest, wrench: Force::new(r.v3(60.0), r.v3(5.0)) },
            FrameWrench { frame: thigh, wrench: Force::new(r.v3(40.0), r.v3(3.0)) },
            FrameWrench { frame: lsole, wrench: Force::new(r.v3(150.0), r.v3(10.0)) },
            FrameWrench { frame: rsole, wrench: Force::new(r.v3(150.0), r.v3(10.0)) },
        ];
        // A motion the wrenches and some joint torques can produce.
        let fext = common::body_wrenches(&m, &acting);
        common::free_base_acceleration(&m, &mut d, &st, &fext, &mut nu_dot);
        dynamics::rnea(&m, &mut d, &st, &nu_dot, Some(&fext)).unwrap();
        assert!(d.tau.rows(0, 6).amax() < 1e-9, "the free base needs no wrench");
        let truth = d.tau.rows(6, m.n_joints()).into_owned();
        let mut measured = vec![Force::ZERO; m.ft_sensors.len()];
        ft_sensor_wrenches(&m, &mut d, &st, &nu_dot, &acting, &mut measured).unwrap();
        let scale = truth.amax().max(1.0);
        let mut est = DVector::zeros(m.n_joints());
        let frames = [chest, thigh, lsole, rsole];
        let mut found = [Force::ZERO; 4];
        estimate_joint_torques(&m, &mut d, &st, &nu_dot, &measured, &[], &frames, &mut est, &mut found).unwrap();
        worst_tau = worst_tau.max((&est - &truth).amax() / scale);
        for (w, a) in found.iter().zip(&acting) {
            let e = (w.lin - a.wrench.lin).norm().max((w.ang - a.wrench.ang).norm());
            worst_w = worst_w.max(e / a.wrench.lin.norm());
        }
        // The pushes known instead: the same torques.
        estimate_joint_torques(&m, &mut d, &st, &nu_dot, &measured, &acting[..2], &[], &mut est, &mut []).unwrap();
        worst_tau = worst_tau.max((&est - &truth).amax() / scale);
        joint_torques_from_ft(&m, &mut d, &st, &nu_dot, &measured, &mut est).unwrap();
        ignored = ignored.max((&est - &truth).amax() / scale);
    }
    eprintln!("worst relative errors: torques {worst_tau:e}, wrenches {worst_w:e}; ignoring the pushes {ignored:e}");
    assert!(worst_tau < 1e-13, "torques: worst relative error {worst_tau:e}");
    assert!(worst_w < 1e-13, "estimated wrenches: worst relative error {worst_w:e}");
    assert!(ignored > 0.1, "ignoring the pushes must show: {ignored:e}");
    // One unknown per subtree: two in the base's is refused.
    let st = State::zeros(&m);
    let zero = DVector::zeros(m.nv());
    let mut est = DVector::zeros(m.n_joints());
    let two = [chest, f("root_link")];
    let mut out = [Force::ZERO; 2];
    assert!(matches!(
        estimate_joint_torques(&m, &mut d, &st, &zero, &vec![Force::ZERO; 6], &[], &two, &mut est, &mut out),
        Err(DynamicsError::SameSubtree { .. })
    ));
}

#[test]
#[ignore = "needs icub-models"]
fn a_model_rerooted_beyond_a_sensor_splits_it_the_other_way() {
    let (m, _) = icub(Some("l_sole"));
    let foot = m.ft_sensors.iter().find(|s| s.name == "l_foot_ft").unwrap();
    assert!(!foot.split.downstream_is_child, "seen from the left sole, the leg lies beyond the foot sensor");
    let arm = m.ft_sensors.iter().find(|s| s.name == "l_arm_ft").unwrap();
    assert!(arm.split.downstream_is_child);
    // The left sole is now the base, upstream of every sensor: check the identity with a
    // contact on the right sole, which is downstream of the right foot sensor.
    let mut d = Data::new(&m);
    let mut r = Lcg(3);
    let sole = m.frame("r_sole").unwrap();
    for _ in 0..10 {
        let st = random_state(&m, &mut r);
        let nu_dot = DVector::from_fn(m.nv(), |_, _| r.next());
        let c = [FrameWrench { frame: sole, wrench: Force::new(r.v3(100.0), r.v3(5.0)) }];
        let mut measured = vec![Force::ZERO; m.ft_sensors.len()];
        ft_sensor_wrenches(&m, &mut d, &st, &nu_dot, &c, &mut measured).unwrap();
        let mut est = DVector::zeros(m.n_joints());
        joint_torques_from_ft(&m, &mut d, &st, &nu_dot, &measured, &mut est).unwrap();
        dynamics::forward_kinematics(&m, &mut d, &st).unwrap();
        let mut fext = vec![Force::ZERO; m.bodies.len()];
        let fr = &m.frames[sole];
        fext[fr.body] = fr.placement.act_force(&c[0].wrench);
        dynamics::rnea(&m, &mut d, &st, &nu_dot, Some(&fext)).unwrap();
        let truth = d.tau.rows(6, m.n_joints()).into_owned();
        assert!((&est - &truth).amax() < 1e-9 * truth.amax().max(1.0));
    }
    // And the sensor readings do not depend on which link is the base.
    let (m0, _) = icub(None);
    let mut d0 = Data::new(&m0);
    let st0 = State { base: Se3::IDENTITY, ..State::zeros(&m0) };
    let zero0 = DVector::zeros(m0.nv());
    let mut w0 = vec![Force::ZERO; 6];
    ft_sensor_wrenches(&m0, &mut d0, &st0, &zero0, &[], &mut w0).unwrap();
    dynamics::forward_kinematics(&m0, &mut d0, &st0).unwrap();
    let sole_pose = dynamics::frame_pose(&m0, &d0, m0.frame("l_sole").unwrap()).unwrap();
    let st1 = State { base: sole_pose, ..State::zeros(&m) };
    let zero1 = DVector::zeros(m.nv());
    let mut w1 = vec![Force::ZERO; 6];
    // Each model's base carries the weight, so only the sensors between the two bases differ.
    ft_sensor_wrenches(&m, &mut d, &st1, &zero1, &[], &mut w1).unwrap();
    for (k, s) in m0.ft_sensors.iter().enumerate() {
        if s.name == "l_foot_ft" || s.name == "l_leg_ft" {
            continue; // they carry the support in one model and not in the other
        }
        let j = m.ft_sensors.iter().position(|x| x.name == s.name).unwrap();
        let e = (w0[k].lin - w1[j].lin).norm().max((w0[k].ang - w1[j].ang).norm());
        assert!(e < 1e-9, "{}: {:?} vs {:?}", s.name, w0[k], w1[j]);
    }
}

#[test]
#[ignore = "needs icub-models"]
fn bad_input_is_a_typed_error() {
    let (m, _) = icub(None);
    let mut d = Data::new(&m);
    let st = State::zeros(&m);
    let zero = DVector::zeros(m.nv());
    let mut out = vec![Force::ZERO; 6];
    let mut short = vec![Force::ZERO; 5];
    assert!(matches!(ft_sensor_wrenches(&m, &mut d, &st, &zero, &[], &mut short), Err(DynamicsError::Size { .. })));
    let bad = [FrameWrench { frame: 100_000, wrench: Force::ZERO }];
    assert!(matches!(ft_sensor_wrenches(&m, &mut d, &st, &zero, &bad, &mut out), Err(DynamicsError::NoFrame(_))));
    let nan = [FrameWrench { frame: 0, wrench: Force::new(Vector3::new(f64::NAN, 0.0, 0.0), Vector3::zeros()) }];
    assert!(matches!(ft_sensor_wrenches(&m, &mut d, &st, &zero, &nan, &mut out), Err(DynamicsError::NotFinite { .. })));
    let mut tau = DVector::zeros(m.n_joints());
    let measured = vec![Force::new(Vector3::new(0.0, f64::INFINITY, 0.0), Vector3::zeros()); 6];
    assert!(matches!(
        joint_torques_from_ft(&m, &mut d, &st, &zero, &measured, &mut tau),
        Err(DynamicsError::NotFinite { .. })
    ));
    let mut short_tau = DVector::zeros(3);
    assert!(matches!(
        joint_torques_from_ft(&m, &mut d, &st, &zero, &out, &mut short_tau),
        Err(DynamicsError::Size { .. })
    ));
}
