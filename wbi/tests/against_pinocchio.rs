//! wbi against Pinocchio (PyPI `pin`), on many random states of the 23-DoF floating-base iCub
//! (iCubGazeboV2_5 from PyPI `icub-models`) and of a small model with a tilted axis, a
//! prismatic joint and merged fixed links. All quantities MIXED, to 1e-13 relative (round-off:
//! the worst measured is 5e-15, on J̇ν). Ignored unless run with `--include-ignored`: they
//! need `pin` (and `icub-models`).

use std::io::Write;
use std::process::{Command, Stdio};

use nalgebra::{DVector, UnitQuaternion, Vector3};
use serde_json::{json, Value};
use wbi::dynamics::{self, Data, State};
use wbi::spatial::Se3;
use wbi::{Model, ModelOptions};

const ICUB_JOINTS: [&str; 23] = wbi::icub::THESIS_JOINTS;

/// A small hand-checkable model: tilted axis, prismatic and continuous joints, merged fixed links.
const SMALL: &str = include_str!("data/small.urdf");

/// A small deterministic generator (tests must be reproducible).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

fn reference(req: &Value) -> Value {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/reference/pin_reference.py");
    let mut child = Command::new("python3").arg(script).stdin(Stdio::piped()).stdout(Stdio::piped()).spawn().unwrap();
    child.stdin.take().unwrap().write_all(req.to_string().as_bytes()).unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "reference script failed");
    serde_json::from_slice(&out.stdout).unwrap()
}

fn random_states(model: &Model, n: usize, seed: u64) -> Vec<State> {
    let mut r = Lcg(seed);
    (0..n)
        .map(|_| {
            let q = UnitQuaternion::from_euler_angles(r.next() * 3.0, r.next() * 1.5, r.next() * 3.0);
            let base = Se3::new(*q.to_rotation_matrix().matrix(), Vector3::new(r.next(), r.next(), r.next() + 0.5));
            State {
                base,
                joint_pos: DVector::from_fn(model.n_joints(), |_, _| r.next() * 1.2),
                nu: DVector::from_fn(model.nv(), |_, _| r.next() * 2.0),
            }
        })
        .collect()
}

fn state_json(st: &State, nu_dot: &DVector<f64>, tau: &DVector<f64>) -> Value {
    let q = UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(st.base.rot));
    json!({
        "base_pos": [st.base.pos.x, st.base.pos.y, st.base.pos.z],
        "base_quat_wxyz": [q.w, q.i, q.j, q.k],
        "s": st.joint_pos.as_slice(),
        "nu": st.nu.as_slice(),
        "nu_dot": nu_dot.as_slice(),
        "tau": tau.as_slice(),
    })
}

/// max |a - b| / max(1, max |b|): relative to the magnitude of the reference.
fn rel_err(ours: &[f64], theirs: &[f64]) -> f64 {
    assert_eq!(ours.len(), theirs.len());
    let scale = theirs.iter().fold(1.0f64, |m, x| m.max(x.abs()));
    ours.iter().zip(theirs).fold(0.0f64, |m, (a, b)| m.max((a - b).abs())) / scale
}

fn flat(v: &Value) -> Vec<f64> {
    match v {
        Value::Array(a) => a.iter().flat_map(flat).collect(),
        Value::Number(n) => vec![n.as_f64().unwrap()],
        _ => panic!("not numeric: {v}"),
    }
}

fn compare(urdf: &str, joints: &[&str], frames: &[&str], n_states: usize) {
    let opts = ModelOptions { joints: Some(joints), ..Default::default() };
    let model = Model::from_urdf_file(urdf, &opts).unwrap();
    let mut data = Data::new(&model);
    let states = random_states(&model, n_states, 7);
    let mut r = Lcg(99);
    let accs: Vec<DVector<f64>> = states.iter().map(|_| DVector::from_fn(model.nv(), |_, _| r.next() * 3.0)).collect();
    let taus: Vec<DVector<f64>> = states.iter().map(|_| DVector::from_fn(model.nv(), |_, _| r.next() * 20.0)).collect();
    let req = json!({
        "urdf": urdf,
        "joints": joints,
        "frames": frames,
        "states": states.iter().zip(&accs).zip(&taus).map(|((s, a), t)| state_json(s, a, t)).collect::<Vec<_>>(),
    });
    let reference = reference(&req);
    let tol = 1e-13;
    let mass = reference["total_mass"].as_f64().unwrap();
    assert!((model.total_mass() - mass).abs() < 1e-13 * mass, "total mass");
    let mut worst = std::collections::BTreeMap::<&str, f64>::new();
    let mut note = |k: &'static str, e: f64| {
        let w = worst.entry(k).or_insert(0.0);
        *w = w.max(e);
    };
    for (i, st) in states.iter().enumerate() {
        let rf = &reference["results"][i];
        dynamics::crba(&model, &mut data, st).unwrap();
        // row-major flatten of our matrix
        let m: Vec<f64> = (0..model.nv())
            .flat_map(|r| (0..model.nv()).map(move |c| (r, c)))
            .map(|(r, c)| data.mass_matrix[(r, c)])
            .collect();
        note("M", rel_err(&m, &flat(&rf["M"])));
        dynamics::rnea(&model, &mut data, st, &accs[i], None).unwrap();
        note("rnea", rel_err(data.tau.as_slice(), &flat(&rf["tau"])));
        dynamics::aba(&model, &mut data, st, &taus[i]).unwrap();
        note("aba", rel_err(data.nu_dot.as_slice(), &flat(&rf["aba"])));
        dynamics::bias_forces(&model, &mut data, st).unwrap();
        note("h", rel_err(data.tau.as_slice(), &flat(&rf["h"])));
        dynamics::gravity_forces(&model, &mut data, st).unwrap();
        note("g", rel_err(data.tau.as_slice(), &flat(&rf["g"])));
        dynamics::com_and_jacobian(&model, &mut data, st).unwrap();
        note("com", rel_err(data.com.as_slice(), &flat(&rf["com"])));
        let jc: Vec<f64> =
            (0..3).flat_map(|r| (0..model.nv()).map(move |c| (r, c))).map(|(r, c)| data.com_jacobian[(r, c)]).collect();
        note("Jcom", rel_err(&jc, &flat(&rf["Jcom"])));
        dynamics::centroidal_momentum_matrix(&model, &mut data, st).unwrap();
        let a: Vec<f64> =
            (0..6).flat_map(|r| (0..model.nv()).map(move |c| (r, c))).map(|(r, c)| data.cmm[(r, c)]).collect();
        note("cmm", rel_err(&a, &flat(&rf["cmm"])));
        dynamics::forward_kinematics(&model, &mut data, st).unwrap();
        for name in frames {
            let fid = model.frame(name).unwrap_or_else(|| panic!("frame {name}"));
            let fr = &rf["frames"][*name];
            let pose = dynamics::frame_pose(&model, &data, fid).unwrap();
            let e = rel_err(pose.pos.as_slice(), &flat(&fr["pos"]));
            if e > 1e-9 && i == 0 {
                eprintln!("frame {name}: ours {:?} pinocchio {:?}", pose.pos.as_slice(), flat(&fr["pos"]));
            }
            note("frame pos", e);
            let rot: Vec<f64> =
                (0..3).flat_map(|r| (0..3).map(move |c| (r, c))).map(|(r, c)| pose.rot[(r, c)]).collect();
            note("frame rot", rel_err(&rot, &flat(&fr["rot"])));
            dynamics::frame_jacobian(&model, &mut data, st, fid).unwrap();
            let j: Vec<f64> =
                (0..6).flat_map(|r| (0..model.nv()).map(move |c| (r, c))).map(|(r, c)| data.jacobian[(r, c)]).collect();
            note("frame J", rel_err(&j, &flat(&fr["J"])));
            // The same Jacobian from the frame's chain alone, on placements of another state.
            let mut chain_only = Data::new(&model);
            dynamics::frame_jacobian_with_kinematics(&model, &mut chain_only, st, fid).unwrap();
            let j: Vec<f64> = (0..6)
                .flat_map(|r| (0..model.nv()).map(move |c| (r, c)))
                .map(|(r, c)| chain_only.jacobian[(r, c)])
                .collect();
            note("frame J, chain-only kinematics", rel_err(&j, &flat(&fr["J"])));
            // Every frame's placement at once, as the one-by-one pose.
            dynamics::frame_placements(&model, &mut data);
            let all = data.omf[fid];
            note("frame placements", rel_err(all.pos.as_slice(), &flat(&fr["pos"])));
            note("frame placements", rel_err(all.rot.transpose().as_slice(), &rot));
            let jd = dynamics::frame_bias_acceleration(&model, &mut data, st, fid).unwrap();
            let jdv = [jd.lin.x, jd.lin.y, jd.lin.z, jd.ang.x, jd.ang.y, jd.ang.z];
            note("Jdot nu", rel_err(&jdv, &flat(&fr["jdotnu"])));
            dynamics::forward_kinematics(&model, &mut data, st).unwrap();
        }
    }
    eprintln!("worst relative errors over {n_states} states: {worst:?}");
    for (k, e) in &worst {
        assert!(*e < tol, "{k}: relative error {e:e} > {tol:e}");
    }
}

#[test]
#[ignore = "needs pin"]
fn small_model_matches_pinocchio() {
    test_support::refs::require_pinocchio();
    let path = std::env::temp_dir().join(format!("wbi-small-{}.urdf", std::process::id()));
    std::fs::write(&path, SMALL).unwrap();
    compare(path.to_str().unwrap(), &["j1", "j2", "j3"], &["base", "l1", "l1_tip", "l2", "l3", "sole"], 50);
    let _ = std::fs::remove_file(path);
}

#[test]
#[ignore = "needs pin and icub-models"]
fn icub_matches_pinocchio_on_random_states() {
    test_support::refs::require_pinocchio();
    let urdf = test_support::refs::require_icub_model();
    compare(
        urdf.to_str().expect("a UTF-8 path"),
        &ICUB_JOINTS,
        &[
            "l_sole",
            "r_sole",
            "root_link",
            "chest",
            "l_hand",
            "r_foot",
            "head",
            "l_leg_ft_sensor",
            "r_foot_ft_sensor",
            "l_arm_ft_sensor",
        ],
        40,
    );
}
