//! Evaluates the model at one state and prints one JSON object, for checking against other
//! libraries:
//!
//! `cargo run --release -p wbi --example model_eval -- --urdf FILE --joints j1,j2,... --input state.json`
//!
//! Input: `{"base_position":[x,y,z], "base_quaternion_wxyz":[w,x,y,z], "joint_positions":{name:v},
//! "base_velocity":[6 MIXED], "joint_velocities":{...}, "base_acceleration":[6],
//! "joint_accelerations":{...}, "frames":["l_sole", ...]}`; missing entries are zero.
//! Output (MIXED, generalized order: base linear, base angular, joints in `--joints` order;
//! matrices as lists of rows): `total_mass`, `com`, `mass_matrix`, `bias_forces`,
//! `gravity_forces`, `inverse_dynamics`, `frame_poses`, `frame_jacobians`,
//! `centroidal_momentum_matrix`, `centroidal_momentum`.

use anyhow::{anyhow, bail, Context, Result};
use clap::Parser;
use nalgebra::{DMatrix, DVector, Quaternion, UnitQuaternion, Vector3};
use serde_json::{json, Map, Value};
use wbi::dynamics::{self, Data, State};
use wbi::spatial::Se3;
use wbi::Model;

#[derive(Parser)]
#[command(about = "Evaluate wbi's model at one state; prints JSON")]
struct Args {
    /// URDF file (default: $ICUB_URDF, then the PyPI package icub-models' iCubGazeboV2_5).
    #[arg(long)]
    urdf: Option<String>,
    /// Comma-separated joints to keep, in the generalized-coordinate order (default: the 23 of the thesis).
    #[arg(long)]
    joints: Option<String>,
    /// State file (JSON), `-` for standard input.
    #[arg(long)]
    input: String,
    /// Fixed base instead of floating.
    #[arg(long)]
    fixed_base: bool,
}

fn vec_n(v: &Value, key: &str, n: usize) -> Result<Vec<f64>> {
    match v.get(key) {
        None | Some(Value::Null) => Ok(vec![0.0; n]),
        Some(Value::Array(a)) if a.len() == n => {
            a.iter().map(|x| x.as_f64().ok_or_else(|| anyhow!("{key}: not a number: {x}"))).collect()
        }
        Some(other) => bail!("{key} must be an array of {n} numbers, got {other}"),
    }
}

fn named(v: &Value, key: &str, model: &Model) -> Result<Vec<f64>> {
    let mut out = vec![0.0; model.n_joints()];
    if let Some(obj) = v.get(key) {
        let obj = obj.as_object().ok_or_else(|| anyhow!("{key} must be an object name → value"))?;
        for (name, x) in obj {
            let k = model.joint(name).ok_or_else(|| anyhow!("{key}: unknown joint {name:?} (not in --joints)"))?;
            out[k] = x.as_f64().ok_or_else(|| anyhow!("{key}.{name}: not a number"))?;
        }
    }
    Ok(out)
}

fn rows(m: &DMatrix<f64>) -> Value {
    Value::Array((0..m.nrows()).map(|r| Value::Array((0..m.ncols()).map(|c| json!(m[(r, c)])).collect())).collect())
}

fn main() {
    if let Err(e) = run(Args::parse()) {
        eprintln!("model_eval: {e:#}");
        std::process::exit(1);
    }
}

fn run(args: Args) -> Result<()> {
    let model = wbi::icub::load_model(args.urdf.as_deref(), args.joints.as_deref(), args.fixed_base)?;
    let text = if args.input == "-" {
        std::io::read_to_string(std::io::stdin())?
    } else {
        std::fs::read_to_string(&args.input).with_context(|| format!("cannot read {}", args.input))?
    };
    let input: Value = serde_json::from_str(&text).context("input is not JSON")?;
    let p = vec_n(&input, "base_position", 3)?;
    let qw = match input.get("base_quaternion_wxyz") {
        None => vec![1.0, 0.0, 0.0, 0.0],
        Some(_) => vec_n(&input, "base_quaternion_wxyz", 4)?,
    };
    let quat = Quaternion::new(qw[0], qw[1], qw[2], qw[3]);
    if quat.norm().is_nan() || quat.norm() <= 1e-9 {
        bail!("base_quaternion_wxyz has zero norm");
    }
    let rot = *UnitQuaternion::from_quaternion(quat).to_rotation_matrix().matrix();
    let nb = model.base_dofs();
    let mut nu = DVector::zeros(model.nv());
    let mut nu_dot = DVector::zeros(model.nv());
    if nb == 6 {
        for (k, x) in vec_n(&input, "base_velocity", 6)?.into_iter().enumerate() {
            nu[k] = x;
        }
        for (k, x) in vec_n(&input, "base_acceleration", 6)?.into_iter().enumerate() {
            nu_dot[k] = x;
        }
    }
    for (k, x) in named(&input, "joint_velocities", &model)?.into_iter().enumerate() {
        nu[nb + k] = x;
    }
    for (k, x) in named(&input, "joint_accelerations", &model)?.into_iter().enumerate() {
        nu_dot[nb + k] = x;
    }
    let st = State {
        base: Se3::new(rot, Vector3::new(p[0], p[1], p[2])),
        joint_pos: DVector::from_vec(named(&input, "joint_positions", &model)?),
        nu,
    };
    let mut d = Data::new(&model);
    let mut out = Map::new();
    out.insert("total_mass".into(), json!(model.total_mass()));
    dynamics::crba(&model, &mut d, &st)?;
    out.insert("mass_matrix".into(), rows(&d.mass_matrix));
    dynamics::bias_forces(&model, &mut d, &st)?;
    out.insert("bias_forces".into(), json!(d.tau.as_slice()));
    dynamics::gravity_forces(&model, &mut d, &st)?;
    out.insert("gravity_forces".into(), json!(d.tau.as_slice()));
    dynamics::rnea(&model, &mut d, &st, &nu_dot, None)?;
    out.insert("inverse_dynamics".into(), json!(d.tau.as_slice()));
    dynamics::centroidal_momentum_matrix(&model, &mut d, &st)?;
    out.insert("com".into(), json!(d.com.as_slice()));
    out.insert("centroidal_momentum_matrix".into(), rows(&d.cmm));
    out.insert("centroidal_momentum".into(), json!((&d.cmm * &st.nu).as_slice()));
    dynamics::forward_kinematics(&model, &mut d, &st)?;
    let mut poses = Map::new();
    let mut jacs = Map::new();
    let frames: Vec<String> = match input.get("frames") {
        None => Vec::new(),
        Some(Value::Array(a)) => a
            .iter()
            .map(|f| f.as_str().map(str::to_owned).ok_or_else(|| anyhow!("frames must be strings")))
            .collect::<Result<_>>()?,
        Some(_) => bail!("frames must be an array of names"),
    };
    for name in &frames {
        let fid = model.frame(name).ok_or_else(|| anyhow!("unknown frame {name:?}"))?;
        let pose = dynamics::frame_pose(&model, &d, fid)?;
        let q = UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(pose.rot));
        poses.insert(name.clone(), json!({"position": pose.pos.as_slice(), "quaternion_wxyz": [q.w, q.i, q.j, q.k]}));
        dynamics::frame_jacobian(&model, &mut d, &st, fid)?;
        jacs.insert(name.clone(), rows(&d.jacobian));
    }
    out.insert("frame_poses".into(), Value::Object(poses));
    out.insert("frame_jacobians".into(), Value::Object(jacs));
    println!("{}", Value::Object(out));
    Ok(())
}
