//! Whether the official iCub model is installed, for tests that need it (`pip install
//! icub-models`): otherwise they skip (and fail under `CI=true`, see `skip.rs`). Include
//! `skip.rs` as `mod skip` beside this file.

/// True if the iCubGazeboV2_5 URDF is found; else skips, saying why.
pub fn have_model() -> bool {
    if wbi::icub::find_model(None, "iCubGazeboV2_5").map(|p| p.is_file()).unwrap_or(false) {
        true
    } else {
        super::skip::skip("iCub model not found (pip install icub-models)");
        false
    }
}
