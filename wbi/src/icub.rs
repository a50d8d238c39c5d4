//! Finding the official iCub model and the thesis's joint list.

use std::path::PathBuf;

use crate::model::ModelError;

/// The 23 torque-controlled joints of the thesis (torso, arms without wrists, legs).
pub const THESIS_JOINTS: [&str; 23] = [
    "torso_pitch",
    "torso_roll",
    "torso_yaw",
    "l_shoulder_pitch",
    "l_shoulder_roll",
    "l_shoulder_yaw",
    "l_elbow",
    "r_shoulder_pitch",
    "r_shoulder_roll",
    "r_shoulder_yaw",
    "r_elbow",
    "l_hip_pitch",
    "l_hip_roll",
    "l_hip_yaw",
    "l_knee",
    "l_ankle_pitch",
    "l_ankle_roll",
    "r_hip_pitch",
    "r_hip_roll",
    "r_hip_yaw",
    "r_knee",
    "r_ankle_pitch",
    "r_ankle_roll",
];

/// Finds `<name>/model.urdf` of the official iCub models (e.g. `iCubGazeboV2_5`): an explicit
/// path if given, else `$ICUB_URDF`, else the PyPI package `icub-models`.
pub fn find_model(explicit: Option<&str>, name: &str) -> Result<PathBuf, ModelError> {
    if let Some(p) = explicit {
        return Ok(PathBuf::from(p));
    }
    if let Some(p) = std::env::var_os("ICUB_URDF") {
        return Ok(PathBuf::from(p));
    }
    let script = format!("import icub_models; print(icub_models.get_model_file('{name}'))");
    let missing = || {
        ModelError::Invalid(format!(
            "cannot find the iCub model {name}: pass --urdf FILE, set ICUB_URDF, or `pip install icub-models`"
        ))
    };
    let out = std::process::Command::new("python3").args(["-c", &script]).output().map_err(|_| missing())?;
    if !out.status.success() {
        return Err(missing());
    }
    let p = PathBuf::from(String::from_utf8_lossy(&out.stdout).trim());
    if p.exists() {
        Ok(p)
    } else {
        Err(missing())
    }
}
