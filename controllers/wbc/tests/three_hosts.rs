//! The closed loop as on three hosts: the name server, the robot interface (the simulated
//! iCub) and the controller in three network namespaces of their own, joined by veth pairs to
//! a bridge, with addresses (10.77.0.0/24) that never leave the machine. Needs root and
//! iproute2 (CI runs as root); says why it skips otherwise.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

#[path = "../../../tests/support/skip.rs"]
mod skip;
use skip::skip;
#[path = "../../../tests/support/icub.rs"]
mod icub;
use icub::have_model;

fn sh(cmd: &str) -> bool {
    Command::new("sh")
        .arg("-c")
        .arg(cmd)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// The namespaces and links, removed on drop.
struct Net {
    names: Vec<String>,
}

impl Drop for Net {
    fn drop(&mut self) {
        for n in &self.names {
            let _ = sh(&format!("ip netns del {n}"));
        }
    }
}

struct Kill(Child);
impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn setup(tag: &str) -> Option<Net> {
    let sw = format!("{tag}sw");
    let hosts = ["ns", "ri", "ctl"].map(|h| format!("{tag}{h}"));
    let mut net = Net { names: vec![sw.clone()] };
    if !sh(&format!("ip netns add {sw} && ip -n {sw} link add br0 type bridge && ip -n {sw} link set br0 up")) {
        return None;
    }
    for (i, h) in hosts.iter().enumerate() {
        net.names.push(h.clone());
        let (a, b) = (format!("v{tag}{i}"), format!("v{tag}{i}s"));
        let ok = sh(&format!(
            "ip netns add {h} && ip link add {a} type veth peer name {b} && ip link set {a} netns {h} && \
             ip link set {b} netns {sw} && ip -n {sw} link set {b} master br0 && ip -n {sw} link set {b} up && \
             ip -n {h} addr add 10.77.0.{}/24 dev {a} && ip -n {h} link set {a} up && ip -n {h} link set lo up",
            i + 1
        ));
        if !ok {
            return None;
        }
    }
    Some(net)
}

#[test]
fn name_server_robot_interface_and_controller_on_three_hosts() {
    if !have_model() {
        return;
    }
    let tag = format!("w{}", std::process::id() % 100_000);
    let Some(_net) = setup(&tag) else {
        skip("cannot create network namespaces (needs root and iproute2)");
        return;
    };
    let exe = env!("CARGO_BIN_EXE_wbc");
    let dir = std::env::temp_dir().join(format!("wbc-3hosts-{tag}"));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("yarp.conf"), "10.77.0.1 10000 yarp\n").unwrap();
    let cfg = dir.join("icub-sim.toml");
    std::fs::write(
        &cfg,
        robot_interface::ICUB_SIM_TOML.replacen("[network]", "[network]\nname_server = \"10.77.0.1:10000\"", 1),
    )
    .unwrap();
    let in_ns = |h: &str| {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", &format!("{tag}{h}"), exe]);
        c.env("YARP_CONFIG_HOME", &dir).stdout(Stdio::piped()).stderr(Stdio::null());
        c
    };
    let _ns = Kill(in_ns("ns").args(["name-server", "--listen", "10.77.0.1:10000"]).spawn().unwrap());
    std::thread::sleep(Duration::from_millis(300));
    let _ri = Kill(in_ns("ri").args(["serve", "--config"]).arg(&cfg).spawn().unwrap());
    // The controller retries until the robot is up.
    let t0 = Instant::now();
    let out = loop {
        let o = in_ns("ctl").args(["gravity-comp", "--duration", "2", "--json"]).output().unwrap();
        if o.status.success() {
            break o;
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "the controller never ran");
        std::thread::sleep(Duration::from_millis(300));
    };
    let text = String::from_utf8_lossy(&out.stdout);
    let v: serde_json::Value = serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("{e}: {text}"));
    assert_eq!(v["stats"]["ticks"], 2000, "{v}");
    let drift = v["metrics"]["base_drift_m"].as_f64().unwrap();
    // 3.1 mm measured here with the simulator's default, sensed estimator (0.74 mm with the
    // exact one; 2026-12-15).
    assert!(drift < 6.1e-3, "{v}");
    assert_eq!(v["metrics"]["both_feet"], true, "{v}");
    let _ = std::fs::remove_dir_all(&dir);
}
