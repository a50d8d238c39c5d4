//! The closed loop as on three hosts: the name server, the robot interface (the simulated
//! iCub) and the controller in three network namespaces of their own, joined by veth pairs to
//! a bridge, with addresses (10.77.0.0/24) that never leave the machine. Needs root and
//! iproute2 (CI runs as root): ignored unless run with `--include-ignored`.

use std::process::Stdio;
use std::time::{Duration, Instant};

use test_support::netns::Namespace;
use test_support::process::ChildGuard;

/// A switch namespace with a bridge, and the three hosts, each joined to it by a veth pair
/// with the address 10.77.0.{1,2,3}; all removed on drop.
fn setup(tag: &str) -> Result<Vec<Namespace>, String> {
    let sw = Namespace::create(&format!("{tag}sw"))?;
    sw.run(&format!("ip -n {tag}sw link add br0 type bridge && ip -n {tag}sw link set br0 up"))?;
    let mut all = vec![sw];
    for (i, h) in ["ns", "ri", "ctl"].iter().enumerate() {
        let h = Namespace::create(&format!("{tag}{h}"))?;
        let (a, b, name, sw) = (format!("v{tag}{i}"), format!("v{tag}{i}s"), h.0.clone(), format!("{tag}sw"));
        h.run(&format!(
            "ip link add {a} type veth peer name {b} && ip link set {a} netns {name} && \
             ip link set {b} netns {sw} && ip -n {sw} link set {b} master br0 && ip -n {sw} link set {b} up && \
             ip -n {name} addr add 10.77.0.{}/24 dev {a} && ip -n {name} link set {a} up",
            i + 1
        ))?;
        all.push(h);
    }
    Ok(all)
}

#[test]
#[ignore = "needs icub-models and network namespaces (root, iproute2)"]
fn name_server_robot_interface_and_controller_on_three_hosts() {
    test_support::refs::require_icub_model();
    test_support::refs::require_netns();
    let tag = format!("w{}", std::process::id() % 100_000);
    let hosts = setup(&tag).unwrap_or_else(|e| panic!("making the namespaces: {e}"));
    let exe = env!("CARGO_BIN_EXE_wbc");
    let tmp = test_support::process::TempDir::new(&format!("wbc-3hosts-{tag}"));
    let dir = tmp.path();
    std::fs::write(dir.join("yarp.conf"), "10.77.0.1 10000 yarp\n").unwrap();
    let cfg = dir.join("icub-sim.toml");
    std::fs::write(
        &cfg,
        robot_interface::ICUB_SIM_TOML.replacen("[network]", "[network]\nname_server = \"10.77.0.1:10000\"", 1),
    )
    .unwrap();
    // hosts[0] is the switch; then the name server's, the robot interface's, the controller's.
    let in_ns = |h: usize| {
        let mut c = hosts[h].command(exe);
        c.env("YARP_CONFIG_HOME", dir).stdout(Stdio::piped()).stderr(Stdio::null());
        c
    };
    let _ns = ChildGuard(in_ns(1).args(["name-server", "--listen", "10.77.0.1:10000"]).spawn().unwrap());
    std::thread::sleep(Duration::from_millis(300));
    let _ri = ChildGuard(in_ns(2).args(["serve", "--config"]).arg(&cfg).spawn().unwrap());
    // The controller retries until the robot is up.
    let t0 = Instant::now();
    let out = loop {
        let o = in_ns(3).args(["gravity-comp", "--duration", "2", "--json"]).output().unwrap();
        if o.status.success() {
            break o;
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "the controller never ran");
        std::thread::sleep(Duration::from_millis(300));
    };
    let text = String::from_utf8_lossy(&out.stdout);
    let v: wbc::gravity::HoldUpLine = serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("{e}: {text}"));
    assert_eq!(v.stats.ticks, 2000, "{v:?}");
    // 3.1 mm measured here with the simulator's default, sensed estimator (0.74 mm with the
    // exact one; 2026-12-15).
    assert!(v.metrics.base_drift_m < 6.1e-3, "{v:?}");
    assert!(v.metrics.both_feet, "{v:?}");
}
