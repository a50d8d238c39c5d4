//! Physics checks that need no other implementation: M symmetric positive definite, energy
//! balance (νᵀṀν = 2νᵀCν, i.e. Ṁ − 2C skew along ν), Jacobians and J̇ν equal to finite
//! differences of the kinematics, momentum consistent with the CoM, ABA ∘ RNEA = identity,
//! the block-diagonal mass matrix of (7.11), and typed errors for bad input.

use nalgebra::{DMatrix, DVector, Vector3};
use wbi::dynamics::{self, Data, DynamicsError, State};
use wbi::spatial::{axis_angle, Se3};
use wbi::{Model, ModelError, ModelOptions};

const SMALL: &str = include_str!("data/small.urdf");

struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

/// The small model, with a floating and with a fixed base.
fn small_models() -> Vec<Model> {
    vec![
        Model::from_urdf_str(SMALL, &ModelOptions::default()).unwrap(),
        Model::from_urdf_str(SMALL, &ModelOptions { fixed_base: true, ..Default::default() }).unwrap(),
    ]
}

/// The 23-DoF iCub (needs icub-models).
fn icub_models() -> Vec<Model> {
    let path = test_support::refs::require_icub_model();
    vec![Model::from_urdf_file(&path, &ModelOptions { joints: Some(&ICUB), ..Default::default() }).unwrap()]
}

/// Each check over a list of models runs as two tests: `small_model::NAME` on the small
/// model everywhere, `icub::NAME` on the iCub where icub-models is installed.
macro_rules! on_every_model {
    ($($check:ident),* $(,)?) => {
        mod small_model {
            $( #[test] fn $check() { super::$check(super::small_models()) } )*
        }
        mod icub {
            $( #[test] #[ignore = "needs icub-models"] fn $check() { super::$check(super::icub_models()) } )*
        }
    };
}

on_every_model!(
    mass_matrix_is_symmetric_positive_definite,
    energy_balance_mdot_minus_2c_is_skew_along_nu,
    jacobians_and_jdot_nu_equal_finite_differences,
    momentum_is_consistent_with_the_com,
    aba_inverts_rnea,
    change_of_variables_block_diagonalizes_the_mass_matrix,
    the_bias_acceleration_leaves_the_wrenches_and_torques_alone,
    the_base_acceleration_from_an_imu_is_the_one_that_moved_it,
);

const ICUB: [&str; 23] = wbi::icub::THESIS_JOINTS;

fn random_state(m: &Model, r: &mut Lcg) -> State {
    let rot = axis_angle(&Vector3::new(r.next(), r.next(), r.next()).normalize(), r.next() * 3.0);
    State {
        base: if m.floating { Se3::new(rot, Vector3::new(r.next(), r.next(), r.next())) } else { Se3::IDENTITY },
        joint_pos: DVector::from_fn(m.n_joints(), |_, _| r.next()),
        nu: DVector::from_fn(m.nv(), |_, _| r.next() * 2.0),
    }
}

/// The state reached after moving for time `h` with constant ν (exact for the base).
fn advance(m: &Model, st: &State, h: f64) -> State {
    let mut s = st.clone();
    if m.floating {
        let w = Vector3::new(st.nu[3], st.nu[4], st.nu[5]);
        let n = w.norm();
        let rot = if n > 0.0 { axis_angle(&(w / n), n * h) } else { nalgebra::Matrix3::identity() };
        s.base = Se3::new(rot * st.base.rot, st.base.pos + Vector3::new(st.nu[0], st.nu[1], st.nu[2]) * h);
    }
    for k in 0..m.n_joints() {
        s.joint_pos[k] += st.nu[m.base_dofs() + k] * h;
    }
    s
}

fn mass_matrix_is_symmetric_positive_definite(models: Vec<Model>) {
    for m in models {
        let mut d = Data::new(&m);
        let mut r = Lcg(1);
        for _ in 0..20 {
            let st = random_state(&m, &mut r);
            dynamics::crba(&m, &mut d, &st).unwrap();
            let mm = d.mass_matrix.clone();
            assert!((&mm - mm.transpose()).amax() < 1e-12 * mm.amax());
            assert!(mm.clone().cholesky().is_some(), "{}: M not positive definite", m.name);
        }
    }
}

fn energy_balance_mdot_minus_2c_is_skew_along_nu(models: Vec<Model>) {
    for m in models {
        let mut d = Data::new(&m);
        let mut r = Lcg(2);
        for _ in 0..10 {
            let st = random_state(&m, &mut r);
            let h = 1e-6;
            dynamics::crba(&m, &mut d, &advance(&m, &st, h)).unwrap();
            let mp = d.mass_matrix.clone();
            dynamics::crba(&m, &mut d, &advance(&m, &st, -h)).unwrap();
            let mdot = (mp - &d.mass_matrix) / (2.0 * h);
            dynamics::bias_forces(&m, &mut d, &st).unwrap();
            let hb = d.tau.clone();
            dynamics::gravity_forces(&m, &mut d, &st).unwrap();
            let cnu = hb - &d.tau;
            let lhs = st.nu.dot(&(&mdot * &st.nu));
            let rhs = 2.0 * st.nu.dot(&cnu);
            assert!((lhs - rhs).abs() < 1e-6 * (1.0 + lhs.abs()), "{}: ν'Ṁν = {lhs}, 2ν'Cν = {rhs}", m.name);
        }
    }
}

/// log of a rotation close to the identity: vee(R − Rᵀ)/2 (sin θ ≈ θ to θ²/6 here; acos-based
/// logs lose precision at such small angles).
fn log_so3(r: &nalgebra::Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(r[(2, 1)] - r[(1, 2)], r[(0, 2)] - r[(2, 0)], r[(1, 0)] - r[(0, 1)]) / 2.0
}

fn jacobians_and_jdot_nu_equal_finite_differences(models: Vec<Model>) {
    for m in models {
        let mut d = Data::new(&m);
        let mut r = Lcg(3);
        for fid in 0..m.frames.len() {
            let st = random_state(&m, &mut r);
            let h = 1e-6;
            let pose = |d: &mut Data, s: &State| {
                dynamics::forward_kinematics(&m, d, s).unwrap();
                dynamics::frame_pose(&m, d, fid).unwrap()
            };
            let pp = pose(&mut d, &advance(&m, &st, h));
            let pm = pose(&mut d, &advance(&m, &st, -h));
            let lin = (pp.pos - pm.pos) / (2.0 * h);
            let ang = log_so3(&(pp.rot * pm.rot.transpose())) / (2.0 * h);
            dynamics::forward_kinematics(&m, &mut d, &st).unwrap();
            dynamics::frame_jacobian(&m, &mut d, &st, fid).unwrap();
            let jv = &d.jacobian * &st.nu;
            let fd = nalgebra::Vector6::new(lin.x, lin.y, lin.z, ang.x, ang.y, ang.z);
            assert!(
                (jv.fixed_rows::<6>(0) - fd).amax() < 1e-6 * (1.0 + fd.amax()),
                "{} frame {}: J ν {} vs finite differences {}",
                m.name,
                m.frames[fid].name,
                jv,
                fd
            );
            // J̇ν: derivative of J ν along the motion.
            let jnu = |d: &mut Data, s: &State| {
                dynamics::forward_kinematics(&m, d, s).unwrap();
                dynamics::frame_jacobian(&m, d, s, fid).unwrap();
                &d.jacobian * &st.nu
            };
            let fd2 = (jnu(&mut d, &advance(&m, &st, h)) - jnu(&mut d, &advance(&m, &st, -h))) / (2.0 * h);
            let jd = dynamics::frame_bias_acceleration(&m, &mut d, &st, fid).unwrap();
            let jdv = nalgebra::Vector6::new(jd.lin.x, jd.lin.y, jd.lin.z, jd.ang.x, jd.ang.y, jd.ang.z);
            assert!(
                (fd2.fixed_rows::<6>(0) - jdv).amax() < 1e-5 * (1.0 + jdv.amax()),
                "{} frame {}: J̇ν",
                m.name,
                m.frames[fid].name
            );
        }
    }
}

fn momentum_is_consistent_with_the_com(models: Vec<Model>) {
    for m in models.into_iter().filter(|m| m.floating) {
        let mut d = Data::new(&m);
        let mut r = Lcg(4);
        for _ in 0..10 {
            let st = random_state(&m, &mut r);
            dynamics::com_and_jacobian(&m, &mut d, &st).unwrap();
            let vcom = &d.com_jacobian * &st.nu;
            dynamics::centroidal_momentum_matrix(&m, &mut d, &st).unwrap();
            let hg = &d.cmm * &st.nu;
            let mass = m.total_mass();
            for k in 0..3 {
                assert!((hg[k] - mass * vcom[k]).abs() < 1e-10 * (1.0 + hg[k].abs()), "linear momentum = m v_com");
            }
            // König: the kinetic energy is that of the whole mass at the CoM velocity plus the
            // (non-negative) energy of the motion about the CoM.
            dynamics::crba(&m, &mut d, &st).unwrap();
            let ke = 0.5 * st.nu.dot(&(&d.mass_matrix * &st.nu));
            let translation = 0.5 * mass * vcom.norm_squared();
            assert!(ke >= translation * (1.0 - 1e-12), "{}: KE {ke} < ½ m |v_G|² {translation}", m.name);
        }
    }
}

fn aba_inverts_rnea(models: Vec<Model>) {
    for m in models {
        let mut d = Data::new(&m);
        let mut r = Lcg(5);
        for _ in 0..20 {
            let st = random_state(&m, &mut r);
            let acc = DVector::from_fn(m.nv(), |_, _| r.next() * 3.0);
            dynamics::rnea(&m, &mut d, &st, &acc, None).unwrap();
            let tau = d.tau.clone();
            dynamics::aba(&m, &mut d, &st, &tau).unwrap();
            assert!(
                (&d.nu_dot - &acc).amax() < 1e-8 * (1.0 + acc.amax()),
                "{}: ABA(RNEA(a)) = {} vs {}",
                m.name,
                d.nu_dot,
                acc
            );
        }
    }
}

fn change_of_variables_block_diagonalizes_the_mass_matrix(models: Vec<Model>) {
    for m in models.into_iter().filter(|m| m.floating) {
        let mut d = Data::new(&m);
        let mut r = Lcg(6);
        for _ in 0..10 {
            let st = random_state(&m, &mut r);
            dynamics::change_of_variables(&m, &mut d, &st).unwrap();
            let tinv = d.transform.clone().try_inverse().unwrap();
            let mbar = tinv.transpose() * &d.mass_matrix * &tinv;
            let nv = m.nv();
            let off = mbar.view((0, 6), (6, nv - 6)).amax();
            assert!(off < 1e-9 * mbar.amax(), "{}: coupling {off} left in T⁻ᵀMT⁻¹", m.name);
            // M̄_b = blkdiag(m I3, I(q)) (7.11), ḡ = m g e3 (7.11c)
            let mass = m.total_mass();
            let mb: DMatrix<f64> = mbar.view((0, 0), (6, 6)).into_owned();
            assert!((mb.view((0, 0), (3, 3)).into_owned() - DMatrix::identity(3, 3) * mass).amax() < 1e-9 * mass);
            assert!(mb.view((0, 3), (3, 3)).amax() < 1e-9 * mass);
            dynamics::gravity_forces(&m, &mut d, &st).unwrap();
            let gbar = tinv.transpose() * &d.tau;
            assert!(
                (gbar[2] - mass * 9.81).abs() < 1e-9 * mass && gbar.rows(3, nv - 3).amax() < 1e-8 * mass,
                "ḡ = {gbar}"
            );
        }
    }
}

#[test]
fn bad_input_gives_typed_errors() {
    let m = Model::from_urdf_str(SMALL, &ModelOptions::default()).unwrap();
    let mut d = Data::new(&m);
    let mut st = State::zeros(&m);
    st.joint_pos[1] = f64::NAN;
    assert_eq!(dynamics::crba(&m, &mut d, &st), Err(DynamicsError::NotFinite { what: "joint_pos", index: 1 }));
    let short = State { joint_pos: DVector::zeros(2), ..State::zeros(&m) };
    assert_eq!(
        dynamics::rnea(&m, &mut d, &short, &DVector::zeros(m.nv()), None),
        Err(DynamicsError::Size { what: "joint_pos", got: 2, expected: 3 })
    );
    assert!(
        matches!(Model::from_urdf_str(SMALL, &ModelOptions { joints: Some(&["nope"]), ..Default::default() }), Err(ModelError::UnknownJoint(j)) if j == "nope")
    );
    assert!(matches!(
        Model::from_urdf_str(SMALL, &ModelOptions { joints: Some(&["tip"]), ..Default::default() }),
        Err(ModelError::UnsupportedJoint { .. })
    ));
    assert!(matches!(Model::from_urdf_str("<robot><link", &ModelOptions::default()), Err(ModelError::Urdf { .. })));
    assert!(matches!(
        Model::from_urdf_file("/nonexistent.urdf", &ModelOptions::default()),
        Err(ModelError::Urdf { .. })
    ));
    assert_eq!(dynamics::frame_pose(&m, &d, 999), Err(DynamicsError::NoFrame(999)));
    let both = ModelOptions { joints: Some(&["j1"]), locked: &[("j1", 0.3)], ..Default::default() };
    assert!(
        matches!(Model::from_urdf_str(SMALL, &both), Err(ModelError::Invalid(m)) if m.contains("both kept and locked"))
    );
    let mut bad_base = State::zeros(&m);
    bad_base.base.pos.x = f64::INFINITY;
    assert!(matches!(
        dynamics::crba(&m, &mut d, &bad_base),
        Err(DynamicsError::NotFinite { what: "base position", .. })
    ));
}

/// The same robot with its floating base at another link (the tree re-rooted there) is the
/// same mechanical system: placed so that the links coincide, every frame pose and the CoM
/// agree, and the same motion has the same kinetic energy.
#[test]
fn a_base_at_another_link_describes_the_same_robot() {
    let small = vec!["j1", "j2", "j3"];
    rerooted_is_the_same_robot(&[(SMALL.to_string(), small.clone(), "sole"), (SMALL.to_string(), small, "l2")]);
}

/// [`a_base_at_another_link_describes_the_same_robot`] on the iCub, re-rooted at its left sole.
#[test]
#[ignore = "needs icub-models"]
fn a_base_at_another_link_describes_the_same_icub() {
    let urdf = std::fs::read_to_string(test_support::refs::require_icub_model()).unwrap();
    rerooted_is_the_same_robot(&[(urdf, ICUB.to_vec(), "l_sole")]);
}

fn rerooted_is_the_same_robot(cases: &[(String, Vec<&str>, &str)]) {
    for (urdf, joints, new_base) in cases {
        let (joints, new_base) = (joints.as_slice(), *new_base);
        let a = Model::from_urdf_str(urdf, &ModelOptions { joints: Some(joints), ..Default::default() }).unwrap();
        let b = Model::from_urdf_str(
            urdf,
            &ModelOptions { base: Some(new_base), joints: Some(joints), ..Default::default() },
        )
        .unwrap();
        assert!((a.total_mass() - b.total_mass()).abs() < 1e-12);
        let (mut da, mut db) = (Data::new(&a), Data::new(&b));
        let mut r = Lcg(8);
        for _ in 0..5 {
            let sa = random_state(&a, &mut r);
            dynamics::forward_kinematics(&a, &mut da, &sa).unwrap();
            let fb = a.frame(new_base).unwrap();
            let base_pose = dynamics::frame_pose(&a, &da, fb).unwrap();
            // the same motion: the new base moves as that frame does
            dynamics::frame_jacobian(&a, &mut da, &sa, fb).unwrap();
            let vb = &da.jacobian * &sa.nu;
            let mut nu = DVector::zeros(b.nv());
            for k in 0..6 {
                nu[k] = vb[k];
            }
            for k in 0..b.n_joints() {
                nu[6 + k] = sa.nu[6 + k];
            }
            let sb = State { base: base_pose, joint_pos: sa.joint_pos.clone(), nu };
            dynamics::forward_kinematics(&b, &mut db, &sb).unwrap();
            for f in &a.frames {
                let pa = dynamics::frame_pose(&a, &da, a.frame(&f.name).unwrap()).unwrap();
                let pb = dynamics::frame_pose(&b, &db, b.frame(&f.name).unwrap()).unwrap();
                assert!(
                    (pa.pos - pb.pos).amax() < 1e-12 && (pa.rot - pb.rot).amax() < 1e-12,
                    "{new_base}: frame {}",
                    f.name
                );
            }
            dynamics::com_and_jacobian(&a, &mut da, &sa).unwrap();
            dynamics::com_and_jacobian(&b, &mut db, &sb).unwrap();
            assert!((da.com - db.com).amax() < 1e-12, "{new_base}: CoM");
            dynamics::crba(&a, &mut da, &sa).unwrap();
            dynamics::crba(&b, &mut db, &sb).unwrap();
            let ka = 0.5 * sa.nu.dot(&(&da.mass_matrix * &sa.nu));
            let kb = 0.5 * sb.nu.dot(&(&db.mass_matrix * &sb.nu));
            assert!((ka - kb).abs() < 1e-10 * ka, "{new_base}: kinetic energy {ka} vs {kb}");
            assert!(db.mass_matrix.clone().cholesky().is_some());
        }
    }
}

#[test]
fn aba_on_a_degenerate_model_is_an_error_not_zeros() {
    // Two massless links: nothing to accelerate, the base's articulated inertia is zero.
    let massless = r#"<robot name="m"><link name="a"/><link name="b"/>
      <joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
      <limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"#;
    let m = Model::from_urdf_str(massless, &ModelOptions::default()).unwrap();
    let mut d = Data::new(&m);
    let st = State::zeros(&m);
    let r = dynamics::aba(&m, &mut d, &st, &DVector::zeros(m.nv()));
    assert!(matches!(r, Err(DynamicsError::Singular(_))), "{r:?}");
    // Fixed to the world, the one joint moves nothing either.
    let fixed = Model::from_urdf_str(massless, &ModelOptions { fixed_base: true, ..Default::default() }).unwrap();
    let mut d = Data::new(&fixed);
    let r = dynamics::aba(&fixed, &mut d, &State::zeros(&fixed), &DVector::zeros(fixed.nv()));
    assert!(matches!(r, Err(DynamicsError::Singular(_))), "{r:?}");
}

fn the_bias_acceleration_leaves_the_wrenches_and_torques_alone(models: Vec<Model>) {
    let mut r = Lcg(7);
    for m in models {
        let mut d = Data::new(&m);
        let st = random_state(&m, &mut r);
        let nd = DVector::from_fn(m.nv(), |_, _| r.next());
        dynamics::rnea(&m, &mut d, &st, &nd, None).unwrap();
        let (tau, f) = (d.tau.clone(), d.f.clone());
        let frame = m.frames.len() - 1;
        let a = dynamics::frame_bias_acceleration(&m, &mut d, &st, frame).unwrap();
        assert!(a.lin.iter().chain(a.ang.iter()).all(|x| x.is_finite()));
        assert_eq!(d.tau, tau, "data.tau changed");
        assert!(d.f.iter().zip(&f).all(|(a, b)| a.lin == b.lin && a.ang == b.ang), "data.f changed");
    }
}

fn the_base_acceleration_from_an_imu_is_the_one_that_moved_it(models: Vec<Model>) {
    // The readings an IMU on a link makes for a motion (gyro derivative and proper
    // acceleration, its own frame), with the joint accelerations, give back the base's.
    for m in models.into_iter().filter(|m| m.floating) {
        let mut d = Data::new(&m);
        let mut r = Lcg(23);
        let imu = m.frame("imu_frame").or_else(|| m.frame("l3")).unwrap();
        let mut worst: f64 = 0.0;
        for _ in 0..20 {
            let st = State {
                base: Se3::new(
                    axis_angle(&Vector3::new(r.next(), r.next(), r.next()).normalize(), r.next() * 3.0),
                    Vector3::new(r.next(), r.next(), r.next()),
                ),
                joint_pos: DVector::from_fn(m.n_joints(), |_, _| r.next()),
                nu: DVector::from_fn(m.nv(), |_, _| r.next() * 2.0),
            };
            let nu_dot = DVector::from_fn(m.nv(), |_, _| r.next() * 3.0);
            // Truth: the IMU frame's acceleration J ν̇ + J̇ν, in its own axes.
            let jd = dynamics::frame_bias_acceleration(&m, &mut d, &st, imu).unwrap();
            dynamics::frame_jacobian(&m, &mut d, &st, imu).unwrap();
            let a = &d.jacobian * &nu_dot;
            let x = dynamics::frame_pose(&m, &d, imu).unwrap();
            let p_ddot = Vector3::new(a[0], a[1], a[2]) + jd.lin;
            let w_dot = Vector3::new(a[3], a[4], a[5]) + jd.ang;
            let accel = x.rot.transpose() * (p_ddot - m.gravity);
            let gyro_dot = x.rot.transpose() * w_dot;
            let joints = &nu_dot.as_slice()[6..];
            let base = wbi::estimation::imu_base_acceleration(&m, &mut d, &st, joints, imu, &gyro_dot, &accel).unwrap();
            let truth = nu_dot.rows(0, 6);
            worst = worst.max((base - truth).amax() / truth.amax());
        }
        assert!(worst < 1e-13, "{}: worst relative error {worst:e}", m.name);
    }
}

#[test]
fn joint_damping_is_read_from_the_urdf() {
    let urdf = r#"<robot name="r"><link name="a"/><link name="b"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link><link name="c"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
        <joint name="j1" type="continuous"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/><dynamics damping="0.7" friction="0.1"/></joint>
        <joint name="j2" type="continuous"><parent link="b"/><child link="c"/><axis xyz="0 0 1"/></joint></robot>"#;
    let m = Model::from_urdf_str(urdf, &ModelOptions { fixed_base: true, ..Default::default() }).unwrap();
    assert_eq!(m.joints[m.joint("j1").unwrap()].damping, 0.7);
    assert_eq!(m.joints[m.joint("j2").unwrap()].damping, 0.0);
}
