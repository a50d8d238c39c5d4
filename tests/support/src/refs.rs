//! The references tests compare against, found or reported missing.
//!
//! Each `require_*` returns what was found, or panics saying what is missing and how to
//! install it. A test that calls one is `#[ignore = "needs <what>"]`: a plain `cargo test`
//! counts it as ignored on every machine (never as passed), and `cargo test -- --include-ignored`
//! (what `.ci/run` runs, after installing the references) runs it and fails where the
//! reference is still missing.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// The official iCub URDF the tests use: `iCubGazeboV2_5`, from `$ICUB_URDF` or the PyPI
/// package `icub-models`. Found independently of `wbi::icub`, which the tests check.
pub fn icub_model() -> Result<PathBuf, String> {
    if let Some(p) = std::env::var_os("ICUB_URDF") {
        let p = PathBuf::from(p);
        return if p.is_file() { Ok(p) } else { Err(format!("ICUB_URDF={} is not a file", p.display())) };
    }
    let out = python(&["-c", "import icub_models; print(icub_models.get_model_file('iCubGazeboV2_5'))"])?;
    let p = PathBuf::from(out.trim());
    if p.is_file() {
        Ok(p)
    } else {
        Err(format!("icub_models names {}, which is not a file", p.display()))
    }
}

/// [`icub_model`], or a panic saying how to get it.
pub fn require_icub_model() -> PathBuf {
    icub_model().unwrap_or_else(|why| missing("the iCub model (`pip install icub-models`, or set ICUB_URDF)", &why))
}

/// Whether Python imports every module of `modules` (e.g. `pinocchio`, `idyntree`).
pub fn python_modules(modules: &[&str]) -> Result<(), String> {
    python(&["-c", &format!("import {}", modules.join(", "))]).map(|_| ())
}

/// Pinocchio's Python bindings (`pip install pin`).
pub fn require_pinocchio() {
    python_modules(&["pinocchio"]).unwrap_or_else(|why| missing("Pinocchio (`pip install pin`)", &why))
}

/// iDynTree's Python bindings (`pip install idyntree`).
pub fn require_idyntree() {
    python_modules(&["idyntree"]).unwrap_or_else(|why| missing("iDynTree (`pip install idyntree`)", &why))
}

/// The directory of a real YARP 3.5 build holding every tool of `tools` (e.g. `yarp`,
/// `yarpserver`, `yarpdev`): `$YARP_BIN`, then `/opt/yarp-3.5/bin`, then where `yarp` is on
/// the `PATH`.
pub fn real_yarp(tools: &[&str]) -> Result<PathBuf, String> {
    let on_path = Command::new("sh")
        .args(["-c", "command -v yarp"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .and_then(|o| PathBuf::from(String::from_utf8_lossy(&o.stdout).trim()).parent().map(Path::to_path_buf));
    let candidates =
        [std::env::var_os("YARP_BIN").map(PathBuf::from), Some(PathBuf::from("/opt/yarp-3.5/bin")), on_path];
    let mut looked = Vec::new();
    for dir in candidates.into_iter().flatten() {
        if tools.iter().all(|t| dir.join(t).is_file()) {
            return Ok(dir);
        }
        looked.push(dir.display().to_string());
    }
    Err(format!("no directory holds {} (looked in {})", tools.join(", "), looked.join(", ")))
}

/// [`real_yarp`], or a panic saying how to build it.
pub fn require_real_yarp(tools: &[&str]) -> PathBuf {
    real_yarp(tools)
        .unwrap_or_else(|why| missing("a real YARP 3.5 build (`bash .ci/build-real-yarp.sh`, or set YARP_BIN)", &why))
}

/// Network namespaces can be made here (`ip netns`, as root).
pub fn netns() -> Result<(), String> {
    let st = Command::new("ip").args(["netns", "list"]).stdout(Stdio::null()).stderr(Stdio::null()).status();
    match st {
        Ok(s) if s.success() => Ok(()),
        Ok(s) => Err(format!("`ip netns list` exited with {s}")),
        Err(e) => Err(format!("`ip`: {e}")),
    }
}

/// [`netns`], or a panic saying what is needed.
pub fn require_netns() {
    netns().unwrap_or_else(|why| missing("network namespaces (root and iproute2)", &why))
}

/// A C++ compiler (`g++`).
pub fn require_gxx() {
    let ok = Command::new("g++").arg("--version").stdout(Stdio::null()).status().is_ok_and(|s| s.success());
    if !ok {
        missing("g++ (`apt-get install g++`)", "g++ --version did not run");
    }
}

fn python(args: &[&str]) -> Result<String, String> {
    let out = Command::new("python3").args(args).output().map_err(|e| format!("python3: {e}"))?;
    if out.status.success() {
        Ok(String::from_utf8_lossy(&out.stdout).into_owned())
    } else {
        let err = String::from_utf8_lossy(&out.stderr);
        Err(err.lines().last().unwrap_or("python3 failed").to_string())
    }
}

fn missing(what: &str, why: &str) -> ! {
    panic!("this test needs {what}: {why}. Without it the test is ignored; it ran because of --include-ignored")
}

/// A Chromium to run pages in headless: `$CHROMIUM`, else `chromium` on the `PATH` (Debian's
/// package, which `.ci/run` installs).
pub fn chromium() -> Result<PathBuf, String> {
    if let Some(p) = std::env::var_os("CHROMIUM") {
        let p = PathBuf::from(p);
        return if p.is_file() { Ok(p) } else { Err(format!("CHROMIUM={} is not a file", p.display())) };
    }
    let out = Command::new("sh").args(["-c", "command -v chromium"]).output().map_err(|e| e.to_string())?;
    let p = String::from_utf8_lossy(&out.stdout).trim().to_string();
    if out.status.success() && !p.is_empty() {
        Ok(PathBuf::from(p))
    } else {
        Err("chromium is not on the PATH".into())
    }
}

/// The flags every headless Chromium of ours runs with: software WebGL (SwiftShader, what
/// Debian's Chromium draws with on a machine without a GPU) and nothing fetched from the
/// network by the browser itself.
pub const CHROMIUM_HEADLESS_FLAGS: [&str; 9] = [
    "--headless",
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-quic",
];

/// [`chromium`], or a panic saying how to get it.
pub fn require_chromium() -> PathBuf {
    chromium().unwrap_or_else(|why| missing("Chromium (`apt-get install chromium`, or set CHROMIUM)", &why))
}
