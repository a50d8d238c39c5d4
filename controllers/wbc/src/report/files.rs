//! A balancing run's files: its log as CSV, its figure as SVG, its metrics as JSON, each
//! with the run's commit and seed.

use std::io::Write;
use std::path::Path;

use anyhow::{Context, Result};

use super::claim::COMMIT;
use super::log::Log;
use super::metrics::{real_patches, Metrics};
use super::plot::plot_svg;

/// The columns of the configuration a CSV row ends with (when the run recorded it): the
/// base pose in the WBI's world (position, then quaternion x y z w), then each joint's
/// position as `q_<joint>` (rad), the model's joints in order. `wbc view --replay` draws them.
pub const BASE_POSE_COLUMNS: [&str; 7] = ["base_px", "base_py", "base_pz", "base_qx", "base_qy", "base_qz", "base_qw"];

/// The log as CSV, with the run's metadata as `#` comment lines first; `joints` names the
/// model's joints, for the configuration columns ([`BASE_POSE_COLUMNS`]).
pub fn write_csv(path: &Path, log: &Log, joints: &[&str]) -> Result<()> {
    // Every sample's configuration, or none (a baseline records none).
    let configurations = (log.configurations.len() == log.samples.len()
        && log.configurations.iter().all(|(_, c)| c.joint_pos.len() == joints.len()))
    .then_some(&log.configurations);
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).with_context(|| format!("{}", path.display()))?);
    writeln!(f, "# {}", log.name)?;
    writeln!(f, "# {}", serde_json::to_string(&log.meta)?)?;
    write!(f, "t,com_x,com_y,com_z,com_ref_x,com_ref_y,com_ref_z,momentum_error,posture_error,torque_norm,torque_max,relaxed,base_z")?;
    for name in &log.feet {
        for col in [
            "fz",
            "cop_x",
            "cop_y",
            "fz_measured",
            "cop_x_measured",
            "cop_y_measured",
            "fz_true",
            "cop_x_true",
            "cop_y_true",
            "slip",
            "lift",
        ] {
            write!(f, ",{name}_{col}")?;
        }
    }
    if configurations.is_some() {
        for c in BASE_POSE_COLUMNS {
            write!(f, ",{c}")?;
        }
        for j in joints {
            write!(f, ",q_{j}")?;
        }
    }
    writeln!(f)?;
    let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.6e}"));
    for (k, x) in log.samples.iter().enumerate() {
        write!(
            f,
            "{:.4},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{},{}",
            x.t,
            x.com[0],
            x.com[1],
            x.com[2],
            x.com_ref[0],
            x.com_ref[1],
            x.com_ref[2],
            x.momentum_error,
            x.posture_error,
            x.torque_norm,
            x.torque_max,
            x.relaxed as u8,
            opt(x.base_z)
        )?;
        for fs in &x.feet {
            write!(
                f,
                ",{:.6e},{},{},{:.6e},{},{},{},{},{},{},{}",
                fs.fz,
                opt(fs.cop.map(|c| c.0)),
                opt(fs.cop.map(|c| c.1)),
                fs.fz_measured,
                opt(fs.cop_measured.map(|c| c.0)),
                opt(fs.cop_measured.map(|c| c.1)),
                opt(fs.fz_true),
                opt(fs.cop_true.map(|c| c.0)),
                opt(fs.cop_true.map(|c| c.1)),
                opt(fs.slip),
                opt(fs.lift)
            )?;
        }
        if let Some((_, c)) = configurations.map(|c| &c[k]) {
            let q = nalgebra::UnitQuaternion::from_matrix(&c.base.rot);
            for v in [c.base.pos.x, c.base.pos.y, c.base.pos.z, q.i, q.j, q.k, q.w] {
                write!(f, ",{v:.9e}")?;
            }
            for v in c.joint_pos.iter() {
                write!(f, ",{v:.9e}")?;
            }
        }
        writeln!(f)?;
    }
    Ok(())
}

/// Writes a run's CSV, SVG and JSON metrics into `dir` as `NAME.csv`, `NAME.svg`,
/// `NAME.json`; returns the paths written.
pub fn write_outputs(dir: &Path, log: &Log, m: &Metrics, model: &wbi::Model) -> Result<Vec<std::path::PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let stem: String = log.name.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' { c } else { '_' }).collect();
    let patches = real_patches(model, &log.feet)?;
    let (csv, svg, json) =
        (dir.join(format!("{stem}.csv")), dir.join(format!("{stem}.svg")), dir.join(format!("{stem}.json")));
    let joints: Vec<&str> = model.joints.iter().map(|j| j.name.as_str()).collect();
    write_csv(&csv, log, &joints)?;
    let seed = log.meta.pointer("/run/seed").map(|v| v.to_string()).unwrap_or_else(|| "-".into());
    let caption = format!("{} · commit {} · seed {}", log.name, COMMIT, seed);
    plot_svg(&svg, log, &patches, &caption)?;
    std::fs::write(
        &json,
        serde_json::to_string_pretty(&serde_json::json!({ "name": log.name, "meta": log.meta, "metrics": m }))?,
    )?;
    Ok(vec![csv, svg, json])
}
