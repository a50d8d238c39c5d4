//! The workspace's architecture, checked (docs/architecture.md):
//! - the crate graph, read from `cargo metadata`, dev-dependencies included, is the one the
//!   design draws, and only `devices` and the applications speak yarp-lite;
//! - the applications use yarp-lite only to run or find a name server;
//! - no crate has an import cycle among its modules (`test_support::modules`).
//!
//! `cargo test -p integration-tests --test architecture`

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The workspace's root.
fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("tests/ sits in the workspace").to_path_buf()
}

/// Each workspace package, its manifest's directory and its dependencies on other workspace
/// packages (name, kind: `normal`, `dev` or `build`).
fn workspace() -> BTreeMap<String, (PathBuf, BTreeSet<(String, String)>)> {
    let out = Command::new(env!("CARGO"))
        .args(["metadata", "--format-version", "1", "--no-deps", "--offline", "--manifest-path"])
        .arg(root().join("Cargo.toml"))
        .output()
        .expect("cargo metadata runs");
    assert!(out.status.success(), "cargo metadata: {}", String::from_utf8_lossy(&out.stderr));
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout).expect("cargo metadata's JSON");
    let packages = meta["packages"].as_array().expect("packages");
    let names: BTreeSet<String> = packages.iter().map(|p| p["name"].as_str().unwrap().to_string()).collect();
    packages
        .iter()
        .map(|p| {
            let deps = p["dependencies"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|d| names.contains(d["name"].as_str().unwrap()))
                .map(|d| (d["name"].as_str().unwrap().to_string(), d["kind"].as_str().unwrap_or("normal").to_string()))
                .collect();
            let dir = Path::new(p["manifest_path"].as_str().unwrap()).parent().unwrap().to_path_buf();
            (p["name"].as_str().unwrap().to_string(), (dir, deps))
        })
        .collect()
}

/// The arrows the design allows, normal and dev alike (`ARCHITECTURE.md`):
/// `yarp-lite ← devices → wbi ← controllers`, `sim-device → devices, wbi`, and the
/// applications on top. `test-support` depends on none and any crate's tests may use it.
fn allowed(from: &str, to: &str, kind: &str) -> bool {
    let lib = match from {
        "yarp-lite" | "wbi" | "test-support" => &[][..],
        "devices" => &["yarp-lite", "wbi"][..],
        "controllers" => &["wbi"][..],
        "sim-device" => &["devices", "wbi"][..],
        // Applications: robot-interface serves the devices it ships; wbc puts everything
        // together; the integration tests test everything together.
        "robot-interface" => &["devices", "sim-device", "yarp-lite"][..],
        "wbc" => &["controllers", "devices", "robot-interface", "sim-device", "wbi", "yarp-lite"][..],
        "integration-tests" => &["controllers", "devices", "sim-device", "wbi", "yarp-lite"][..],
        other => {
            panic!("a crate the architecture does not know: {other}; add it to this test and to docs/architecture.md")
        }
    };
    lib.contains(&to) || (kind == "dev" && to == "test-support")
}

#[test]
fn the_crate_graph_is_the_designs() {
    let ws = workspace();
    let mut wrong = Vec::new();
    for (name, (_, deps)) in &ws {
        for (to, kind) in deps {
            if !allowed(name, to, kind) {
                wrong.push(format!("{name} → {to} ({kind})"));
            }
        }
    }
    assert!(wrong.is_empty(), "arrows the design forbids:\n{}", wrong.join("\n"));
    // The rules that matter most, spelled out: they fail if `allowed` is ever loosened.
    let deps_of = |n: &str| ws[n].1.iter().map(|(d, _)| d.clone()).collect::<BTreeSet<_>>();
    assert!(deps_of("controllers").iter().all(|d| d == "wbi" || d == "test-support"), "{:?}", deps_of("controllers"));
    assert!(!deps_of("sim-device").contains("controllers"), "the plant must not depend on a controller");
    let speaks_yarp: BTreeSet<&str> =
        ws.iter().filter(|(_, (_, d))| d.iter().any(|(t, _)| t == "yarp-lite")).map(|(n, _)| n.as_str()).collect();
    let may: BTreeSet<&str> = ["devices", "robot-interface", "wbc", "integration-tests"].into();
    assert!(speaks_yarp.is_subset(&may), "yarp-lite used by {speaks_yarp:?}");
}

#[test]
fn a_forbidden_arrow_is_caught() {
    // The check itself, on the opposite case.
    assert!(!allowed("controllers", "devices", "normal"));
    assert!(!allowed("controllers", "yarp-lite", "dev"));
    assert!(!allowed("sim-device", "controllers", "dev"));
    assert!(allowed("sim-device", "test-support", "dev") && !allowed("sim-device", "test-support", "normal"));
}

/// The `yarp_lite::...` paths a crate's library and binary sources name.
fn yarp_lite_paths(src: &Path) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let mut stack = vec![src.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                let text = test_support::modules::strip(&std::fs::read_to_string(&p).unwrap());
                for (k, _) in text.match_indices("yarp_lite::") {
                    let tail: String = text[k..]
                        .chars()
                        .take_while(|c| {
                            c.is_alphanumeric() || *c == '_' || *c == ':' || *c == '{' || *c == ',' || *c == ' '
                        })
                        .collect();
                    out.insert(format!("{}: {}", p.strip_prefix(src).unwrap().display(), tail.trim_end()));
                }
            }
        }
    }
    out
}

#[test]
fn the_applications_use_yarp_lite_only_for_a_name_server() {
    // Everything else they need of the network, devices has a client for (devices::nwc).
    let ws = workspace();
    for app in ["wbc", "robot-interface"] {
        let src = ws[app].0.join("src");
        let other: Vec<String> = yarp_lite_paths(&src)
            .into_iter()
            .filter(|p| !p.split(": ").nth(1).is_some_and(|path| path.starts_with("yarp_lite::name::NameServer")))
            .collect();
        assert!(other.is_empty(), "{app} speaks yarp-lite beyond running a name server:\n{}", other.join("\n"));
    }
}

#[test]
fn no_crate_has_an_import_cycle() {
    let mut report = Vec::new();
    let mut modules = 0;
    for (name, (dir, _)) in workspace() {
        let src = dir.join("src");
        if !src.join("lib.rs").is_file() {
            continue;
        }
        let g = test_support::modules::library_graph(&src).unwrap_or_else(|e| panic!("{name}: {e}"));
        modules += g.edges.len();
        for c in g.cycles() {
            report.push(format!("{name}: {} ({})", c.join(", "), g.explain(&c).join("; ")));
        }
    }
    eprintln!("{modules} modules read");
    assert!(modules > 100, "the sources were read: {modules} modules");
    assert!(report.is_empty(), "import cycles:\n{}", report.join("\n"));
}

#[test]
fn no_library_file_is_over_a_thousand_lines() {
    // A file of more is split by concern, or says in its first comment why it is one.
    let mut long = Vec::new();
    let mut files = 0;
    for (name, (dir, _)) in workspace() {
        let mut stack = vec![dir.join("src")];
        while let Some(d) = stack.pop() {
            let Ok(entries) = std::fs::read_dir(&d) else { continue };
            for e in entries {
                let p = e.unwrap().path();
                if p.is_dir() {
                    stack.push(p);
                } else if p.extension().is_some_and(|x| x == "rs") {
                    files += 1;
                    let text = std::fs::read_to_string(&p).unwrap();
                    let first = text.lines().next().unwrap_or("");
                    if text.lines().count() > 1000 && !first.contains("one concern") {
                        long.push(format!("{name}: {} ({} lines)", p.display(), text.lines().count()));
                    }
                }
            }
        }
    }
    assert!(files > 100, "{files} files read");
    assert!(long.is_empty(), "over 1000 lines:\n{}", long.join("\n"));
}
