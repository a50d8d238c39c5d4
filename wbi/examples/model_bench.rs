//! Median time per call of each algorithm on a model (default: the 23-DoF floating-base
//! iCub), as one JSON object name → µs with `--json`. `jacobian_with_fk` includes the forward
//! kinematics (like Pinocchio's `computeFrameJacobian`); `jacobian` is the Jacobian alone on
//! kinematics already computed:
//!
//! `cargo run --release -p wbi --example model_bench -- [--urdf FILE] [--json]`

use std::time::Instant;

use anyhow::Result;
use clap::Parser;
use nalgebra::{DVector, Vector3};
use wbi::dynamics::{self, Data, State};
use wbi::spatial::{axis_angle, Se3};

#[derive(Parser)]
#[command(about = "Time wbi's algorithms; median µs per call")]
struct Args {
    /// URDF file (default: $ICUB_URDF, then icub-models' iCubGazeboV2_5).
    #[arg(long)]
    urdf: Option<String>,
    /// Comma-separated joints to keep (default: the 23 of the thesis).
    #[arg(long)]
    joints: Option<String>,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// Median over 51 batches of the mean time per call within a batch.
fn median_us(mut f: impl FnMut()) -> f64 {
    for _ in 0..2000 {
        f();
    }
    let per_batch = 500;
    let mut samples: Vec<f64> = (0..51)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..per_batch {
                f();
            }
            t.elapsed().as_secs_f64() * 1e6 / per_batch as f64
        })
        .collect();
    samples.sort_by(|a, b| a.partial_cmp(b).unwrap());
    samples[samples.len() / 2]
}

fn main() {
    if let Err(e) = run(Args::parse()) {
        eprintln!("model_bench: {e:#}");
        std::process::exit(1);
    }
}

fn run(args: Args) -> Result<()> {
    let model = wbi::icub::load_model(args.urdf.as_deref(), args.joints.as_deref(), false)?;
    let mut d = Data::new(&model);
    let st = State {
        base: Se3::new(axis_angle(&Vector3::new(0.3, 0.5, 0.8).normalize(), 0.7), Vector3::new(0.1, -0.2, 0.6)),
        joint_pos: DVector::from_fn(model.n_joints(), |i, _| 0.1 * i as f64 - 1.0),
        nu: DVector::from_fn(model.nv(), |i, _| 0.05 * i as f64 - 0.5),
    };
    let acc = DVector::from_fn(model.nv(), |i, _| 0.03 * i as f64);
    let frame = model.frame("l_sole").unwrap_or(model.frames.len() - 1);
    let mut res: Vec<(&str, f64)> = Vec::new();
    res.push(("rnea", median_us(|| dynamics::rnea(&model, &mut d, &st, &acc, None).unwrap())));
    res.push(("crba", median_us(|| dynamics::crba(&model, &mut d, &st).unwrap())));
    res.push((
        "fk_all",
        median_us(|| {
            dynamics::forward_kinematics(&model, &mut d, &st).unwrap();
            dynamics::frame_placements(&model, &mut d);
            std::hint::black_box(&d.omf);
        }),
    ));
    // As Pinocchio's computeFrameJacobian does: the kinematics of the frame's chain, then
    // the Jacobian.
    res.push((
        "jacobian_with_fk",
        median_us(|| dynamics::frame_jacobian_with_kinematics(&model, &mut d, &st, frame).unwrap()),
    ));
    // The Jacobian alone, on kinematics already computed (what a controller that updates
    // the state once per tick pays per frame).
    dynamics::forward_kinematics(&model, &mut d, &st)?;
    res.push(("jacobian", median_us(|| dynamics::frame_jacobian(&model, &mut d, &st, frame).unwrap())));
    res.push(("com_jacobian", median_us(|| dynamics::com_and_jacobian(&model, &mut d, &st).unwrap())));
    res.push(("cmm", median_us(|| dynamics::centroidal_momentum_matrix(&model, &mut d, &st).unwrap())));
    dynamics::rnea(&model, &mut d, &st, &acc, None)?;
    let tau = d.tau.clone();
    res.push(("aba", median_us(|| dynamics::aba(&model, &mut d, &st, &tau).unwrap())));
    if args.json {
        let obj: serde_json::Map<String, serde_json::Value> =
            res.iter().map(|(k, v)| (k.to_string(), serde_json::json!(v))).collect();
        println!("{}", serde_json::Value::Object(obj));
    } else {
        println!("{} ({} frames, nv = {}):", model.name, model.frames.len(), model.nv());
        for (k, v) in res {
            println!("  {k:14} {v:8.3} µs");
        }
    }
    Ok(())
}
