//! The F/T sensor conventions against an independent implementation, iDynTree (PyPI
//! `idyntree`, the library of iCub's own whole-body estimator). For random motions of the
//! 23-DoF iCub with random wrenches on both feet, both compute what the six sensors measure
//! from the same URDF: the same wrenches means the same frames, directions and signs. The
//! motions are made consistent with the wrenches by our own dynamics (the free base's
//! acceleration solves its Newton-Euler balance), and iDynTree, asked what else must act on
//! the base, must find nothing: an agreement of the two dynamics besides the conventions.

use std::io::Write;
use std::process::{Command, Stdio};

use nalgebra::{DVector, Vector3};
use serde_json::{json, Value};
use wbi::dynamics::{Data, State};
use wbi::ft::{ft_sensor_wrenches, FrameWrench};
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

/// The iCub URDF, with iDynTree importable (each panics saying what is missing).
fn references() -> std::path::PathBuf {
    test_support::refs::require_idyntree();
    test_support::refs::require_icub_model()
}

fn idyntree(req: &Value) -> Value {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/reference/idyntree_ft.py");
    let mut child = Command::new("python3").arg(script).stdin(Stdio::piped()).stdout(Stdio::piped()).spawn().unwrap();
    child.stdin.take().unwrap().write_all(req.to_string().as_bytes()).unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "the iDynTree reference script failed");
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
#[ignore = "needs idyntree and icub-models"]
fn ft_sensor_wrenches_agree_with_idyntree() {
    let urdf = references();
    let joints = wbi::icub::THESIS_JOINTS;
    let m = Model::from_urdf_file(&urdf, &ModelOptions { joints: Some(&joints), ..Default::default() }).unwrap();
    let mut d = Data::new(&m);
    let mut r = Lcg(31);
    let feet = ["l_foot", "r_foot"].map(|l| m.frame(l).unwrap());
    let mut cases = Vec::new();
    let mut ours = Vec::new();
    for k in 0..12 {
        let rot = axis_angle(&r.v3(1.0).normalize(), r.next() * 3.0);
        let mut st = State {
            base: Se3::new(rot, r.v3(1.0)),
            joint_pos: DVector::from_fn(m.n_joints(), |_, _| r.next()),
            nu: DVector::from_fn(m.nv(), |_, _| r.next() * 2.0),
        };
        let mut nu_dot = DVector::from_fn(m.nv(), |_, _| r.next() * 3.0);
        if k == 0 {
            // Standing still first: gravity alone, the floor under both feet.
            st.nu.fill(0.0);
            nu_dot.fill(0.0);
        }
        let contacts: Vec<FrameWrench> =
            feet.iter().map(|&f| FrameWrench { frame: f, wrench: Force::new(r.v3(150.0), r.v3(10.0)) }).collect();
        // The free base's acceleration that these wrenches and some joint torques produce.
        let fext = common::body_wrenches(&m, &contacts);
        common::free_base_acceleration(&m, &mut d, &st, &fext, &mut nu_dot);
        let mut w = vec![Force::ZERO; m.ft_sensors.len()];
        ft_sensor_wrenches(&m, &mut d, &st, &nu_dot, &contacts, &mut w).unwrap();
        ours.push(w);
        // iDynTree's inputs: the base link's motion in its own frame, gravity in the proper
        // acceleration.
        let rt = st.base.rot.transpose();
        let p_ddot = Vector3::new(nu_dot[0], nu_dot[1], nu_dot[2]);
        let proper = rt * (p_ddot - m.gravity);
        let w_b = rt * Vector3::new(st.nu[3], st.nu[4], st.nu[5]);
        let wd_b = rt * Vector3::new(nu_dot[3], nu_dot[4], nu_dot[5]);
        cases.push(json!({
            "q": st.joint_pos.as_slice(),
            "dq": &st.nu.as_slice()[6..],
            "ddq": &nu_dot.as_slice()[6..],
            "base_proper_acc": proper.as_slice(),
            "base_ang_vel": w_b.as_slice(),
            "base_ang_acc": wd_b.as_slice(),
            "contacts": contacts.iter().map(|c| json!({
                "link": m.frames[c.frame].name,
                "wrench": [c.wrench.lin.x, c.wrench.lin.y, c.wrench.lin.z, c.wrench.ang.x, c.wrench.ang.y, c.wrench.ang.z],
            })).collect::<Vec<_>>(),
        }));
    }
    let theirs = idyntree(&json!({ "urdf": urdf, "joints": joints, "cases": cases }));
    let names: Vec<String> = theirs["sensors"].as_array().unwrap().iter().map(|v| v.as_str().unwrap().into()).collect();
    let (mut worst, mut worst_unknown): (f64, f64) = (0.0, 0.0);
    let weight = m.total_mass() * 9.81;
    for (k, case) in theirs["cases"].as_array().unwrap().iter().enumerate() {
        for (i, name) in names.iter().enumerate() {
            let s = m.ft_sensors.iter().position(|x| &x.name == name).unwrap_or_else(|| panic!("sensor {name}"));
            let t: Vec<f64> = case["ft"][i].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
            let o = &ours[k][s];
            let ov = [o.lin.x, o.lin.y, o.lin.z, o.ang.x, o.ang.y, o.ang.z];
            let scale = t.iter().fold(1.0f64, |a, x| a.max(x.abs()));
            let e = ov.iter().zip(&t).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max) / scale;
            assert!(e < 1e-6, "case {k}, {name}: ours {ov:?}, iDynTree {t:?}");
            worst = worst.max(e);
        }
        let u: Vec<f64> = case["unknown"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        worst_unknown = worst_unknown.max(u.iter().fold(0.0f64, |a, x| a.max(x.abs())) / weight);
    }
    eprintln!(
        "12 motions, 6 sensors: worst relative difference {worst:e}; iDynTree's residual wrench on the base {worst_unknown:e} of the weight"
    );
    assert!(worst < 1e-12, "sensor wrenches: {worst:e}");
    assert!(worst_unknown < 1e-12, "the two dynamics disagree on the base's balance: {worst_unknown:e}");
}
