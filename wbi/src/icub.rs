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

/// The other revolute joints of `iCubGazeboV2_5`: the neck and the wrists, which iCub's
/// firmware runs in position control (the `head` part and the arms' last three axes).
pub const NECK_AND_WRISTS: [&str; 9] = [
    "neck_pitch",
    "neck_roll",
    "neck_yaw",
    "l_wrist_prosup",
    "l_wrist_pitch",
    "l_wrist_yaw",
    "r_wrist_prosup",
    "r_wrist_pitch",
    "r_wrist_yaw",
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

/// Loads the model the command-line tools work on: `urdf` (default: [`find_model`] for
/// iCubGazeboV2_5) reduced to the comma-separated `joints` (default: [`THESIS_JOINTS`]).
pub fn load_model(urdf: Option<&str>, joints: Option<&str>, fixed_base: bool) -> Result<crate::Model, ModelError> {
    load_model_locked(urdf, joints, fixed_base, &[])
}

/// [`load_model`] with the joints it does not keep locked at the given positions (rad; the
/// others at 0): e.g. the neck and wrists where a served robot holds them.
pub fn load_model_locked(
    urdf: Option<&str>,
    joints: Option<&str>,
    fixed_base: bool,
    locked: &[(&str, f64)],
) -> Result<crate::Model, ModelError> {
    let path = find_model(urdf, "iCubGazeboV2_5")?;
    let list: Vec<String> = match joints {
        Some(j) => j.split(',').map(|s| s.trim().to_string()).filter(|s| !s.is_empty()).collect(),
        None => THESIS_JOINTS.iter().map(|s| s.to_string()).collect(),
    };
    let refs: Vec<&str> = list.iter().map(String::as_str).collect();
    crate::Model::from_urdf_file(
        &path,
        &crate::ModelOptions { joints: Some(&refs), fixed_base, locked, ..Default::default() },
    )
}
