//! Our control-board server and client against real YARP 3.5 (`$YARP_BIN`, then
//! `/opt/yarp-3.5/bin`; `.ci/build-real-yarp.sh` builds it), both ways:
//! - real `yarp rpc` probes of our `rpc:i` get the replies the `cb_rpc` capture shows;
//! - real `yarp read ... envelope` reads our `stateExt:o`;
//! - a real `remote_controlboard` (inside a `yarpdev` relay: `controlBoard_nws_yarp` with
//!   `remote_controlboard` as its subdevice) reads our encoders and sets torques, over tcp
//!   and over udp;
//! - our `RemoteControlBoard` drives a real `fakeMotionControl` behind `controlBoard_nws_yarp`.
//!
//! The name server is ours on 127.0.0.1 (no multicast). Every test is ignored unless run with
//! `--include-ignored`, and then fails if real YARP is missing.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use devices::fake::{FakeMotionControl, FakeParams};
use devices::interfaces::*;
use devices::nwc::{RemoteControlBoard, RemoteParams, RemoteSensorParams, RemoteSensors};
use devices::nws::{ClockMode, Host, HostConfig, PartSpec, SafetyConfig, SensorServerKind, SensorServerSpec};
use test_support::process::ChildGuard;
use test_support::yarp_tools::YarpTools;
use yarp_lite::name::NameServer;
use yarp_lite::{Bottle, Network, RpcClient, Value, Vocab};

const DEG: f64 = 180.0 / std::f64::consts::PI;

/// Our name server plus real YARP's tools (`yarp`, `yarpdev`) pointed at it.
struct Env {
    _ns: NameServer,
    net: Network,
    tools: YarpTools,
}

impl Env {
    /// Its configuration directory (`YARP_CONFIG_HOME`).
    fn conf(&self) -> &Path {
        self.tools.config_home()
    }

    /// A real YARP tool on this environment's name server.
    fn tool(&self, exe: &str, args: &[&str]) -> Command {
        self.tools.command(exe, args)
    }

    /// Waits until real YARP's name server client sees `name` registered and listening.
    fn wait_registered(&self, name: &str) {
        self.tools.wait_registered(name, Duration::from_secs(20));
    }
}

/// A real YARP build with its device server (the test fails saying how to build one).
fn yarp_bin() -> PathBuf {
    test_support::refs::require_real_yarp(&["yarp", "yarpdev"])
}

fn env(tag: &str) -> Env {
    let ns = yarp_lite::runtime::handle().block_on(NameServer::start("127.0.0.1:0".parse().unwrap(), None)).unwrap();
    let net = Network::with_name_server(ns.addr());
    let tools = YarpTools::new(yarp_bin(), ns.addr(), &format!("devices-live-{tag}"));
    Env { _ns: ns, net, tools }
}

fn host(net: &Network) -> Host {
    let dev = FakeMotionControl::new(FakeParams {
        axes: ["j0", "j1", "j2", "j3"].iter().map(|s| s.to_string()).collect(),
        limits: None,
        max_torque: Some(10.0),
        ..Default::default()
    })
    .unwrap();
    let cfg = HostConfig {
        realtime: devices::realtime::RealtimeOptions::none(),
        robot: "robot".into(),
        parts: vec![PartSpec {
            name: "part".into(),
            axes: ["j0", "j1", "j2", "j3"].iter().map(|s| s.to_string()).collect(),
        }],
        clock: ClockMode::Lockstep,
        clock_port: "/clock".into(),
        period: 0.001,
        republish: 0.01,
        // The defaults: one-off references stay; the watchdog is for clients that stream.
        safety: SafetyConfig::default(),
        sensors: vec![],
    };
    Host::start(net, Box::new(dev), cfg).unwrap()
}

/// A reply with its stamp masked (`[tsta] <count> <time>` → `[tsta] N T`), as text.
fn masked(reply: &str) -> String {
    let mut out = Vec::new();
    let mut it = reply.split_whitespace();
    while let Some(w) = it.next() {
        out.push(w.to_string());
        if w == "[tsta]" {
            it.next();
            it.next();
            out.push("N".into());
            out.push("T".into());
        }
    }
    out.join(" ")
}

#[test]
#[ignore = "needs real YARP 3.5"]
fn real_yarp_rpc_gets_the_captured_replies_from_our_board() {
    let e = env("rpc");
    let _h = host(&e.net);
    // The requests of the cb_rpc capture, sent by real `yarp rpc`, and what real
    // fakeMotionControl behind controlBoard_nws_yarp answered (stamps masked). Ours differs
    // where the devices do: `[set] [torq] [ref]` succeeds once the joint is in torque mode.
    let script = [
        ("[get] [prot]", "[prot] 1 9 0 [ok]"),
        ("[get] [axes]", "[is] [axes] 4 [tsta] N T [ok]"),
        ("[get] [enc] 0", "[is] [enc] 0.0 [tsta] N T [ok]"),
        ("[get] [encs]", "[is] [encs] (0.0 0.0 0.0 0.0) [tsta] N T [ok]"),
        ("[get] [icmd] [cmds]", "[is] [cmds] ([pos] [pos] [pos] [pos]) [tsta] N T [ok]"),
        ("[set] [icmd] [cmod] 0 [torq]", "[ok]"),
        ("[get] [icmd] [cmod] 0", "[is] 0 [torq] [tsta] N T [ok]"),
        ("[set] [torq] [ref] 0 1.5", "[ok]"),
        ("[get] [torq] [refs]", "[is] [torq] (1.5 0.0 0.0 0.0) [tsta] N T [ok]"),
        ("[set] [icmd] [cmod] 1 [pos]", "[ok]"),
        ("[set] [pos] 1 10.0", "[ok]"),
        ("[set] [icmd] [cmod] 2 [vel]", "[ok]"),
        ("[set] [icmd] [cmod] 3 [idl]", "[ok]"),
        ("[get] [icmd] [cmds]", "[is] [cmds] ([torq] [pos] [vel] [idl]) [tsta] N T [ok]"),
    ];
    let mut c = e
        .tool("yarp", &["rpc", "/robot/part/rpc:i"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    {
        let stdin = c.stdin.as_mut().unwrap();
        for (req, _) in &script {
            writeln!(stdin, "{req}").unwrap();
        }
    }
    drop(c.stdin.take());
    let out = c.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let got: Vec<String> = text.lines().filter_map(|l| l.strip_prefix("Response: ")).map(masked).collect();
    let want: Vec<&str> = script.iter().map(|(_, r)| *r).collect();
    assert_eq!(got, want, "yarp rpc printed {text}");
    // The capture's own replies have this shape too.
    let captured =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../yarp-lite/tests/captures/cb_rpc.console.txt"))
            .unwrap();
    let cap: Vec<String> = captured.lines().filter_map(|l| l.strip_prefix("Response: ")).map(masked).collect();
    for (i, r) in [(0, 0), (1, 1), (2, 2), (3, 3), (4, 4), (5, 5), (6, 6)] {
        assert_eq!(cap[i], want[r], "capture reply {i}");
    }
}

/// Real `yarp rpc`, one session: types `lines` and returns what it printed after `Response: `.
fn yarp_rpc(e: &Env, port: &str, lines: &[&str]) -> Vec<String> {
    let mut c = e
        .tool("yarp", &["rpc", port])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    {
        let stdin = c.stdin.as_mut().unwrap();
        for l in lines {
            writeln!(stdin, "{l}").unwrap();
        }
    }
    drop(c.stdin.take());
    let out = c.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    text.lines().filter_map(|l| l.strip_prefix("Response: ")).map(masked).collect()
}

#[test]
#[ignore = "needs real YARP 3.5"]
fn real_yarp_rpc_typed_as_icub_users_type_it_keeps_what_it_set() {
    let e = env("rpc-words");
    let h = host(&e.net);
    // Bare words, as iCub's tutorials type them; YARP reads a string as a vocab.
    let got = yarp_rpc(
        &e,
        "/robot/part/rpc:i",
        &[
            "get encs",
            "set pos 0 10",
            "set icmd cmod 3 torq",
            "set torq ref 3 1.5",
            "set icmd cmod 2 vel",
            "set vmo 2 5.0",
        ],
    );
    assert_eq!(got, ["[is] [encs] (0.0 0.0 0.0 0.0) [tsta] N T [ok]", "[ok]", "[ok]", "[ok]", "[ok]", "[ok]"]);
    // Half a second of robot time: ten watchdog timeouts, five velocity timeouts.
    h.step_and_wait(500);
    let got = yarp_rpc(&e, "/robot/part/rpc:i", &["get icmd cmod 3", "get torq ref 3", "get icmd cmod 2", "get vmo 2"]);
    assert_eq!(
        got,
        [
            "[is] 3 [torq] [tsta] N T [ok]",
            "[is] [torq] 1.5 [tsta] N T [ok]",
            "[is] 2 [vel] [tsta] N T [ok]",
            "[is] [vmo] 0.0 [tsta] N T [ok]",
        ],
        "the torque set once stays; the velocity sent once has stopped, in velocity mode"
    );
    assert_eq!(h.status().parts[0].1.trips, 0);
}

#[test]
#[ignore = "needs real YARP 3.5"]
fn real_yarp_read_reads_our_state_ext_with_its_envelope() {
    let e = env("read");
    let h = host(&e.net);
    h.with_device(|d| {
        d.control_modes().unwrap().set_control_mode(1, ControlMode::PositionDirect).unwrap();
        d.position_direct().unwrap().set_position(1, 0.5).unwrap();
    });
    h.step_and_wait(2);
    let rd = ChildGuard(
        e.tool("yarp", &["read", "/real/sr", "/robot/part/stateExt:o", "envelope"])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    std::thread::sleep(Duration::from_millis(1500));
    let mut rd = rd;
    let _ = rd.0.kill();
    let mut text = String::new();
    use std::io::Read;
    rd.0.stdout.take().unwrap().read_to_string(&mut text).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    // Envelope line, then the Bottle; republished while paused with the same stamp.
    let i = lines.iter().position(|l| l.starts_with("2 0.002")).unwrap_or_else(|| panic!("no envelope in {text:?}"));
    let body = lines[i + 1];
    let b = Bottle::from_text(body).unwrap();
    assert_eq!(b.len(), 22, "{body}");
    let pos: Vec<f64> = b.get(0).and_then(Value::as_list).unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert!((pos[1] - 0.5 * DEG).abs() < 1e-9, "{pos:?}");
    assert_eq!(
        b.get(18).unwrap().to_text(),
        format!("({} {} {} {})", Vocab::new("pos").0, Vocab::new("posd").0, Vocab::new("pos").0, Vocab::new("pos").0)
    );
    assert_eq!(b.get(19).and_then(Value::as_vocab), Some(Vocab::new("ok")));
    // PWM and current: n entries, flagged invalid.
    assert_eq!(b.get(14).unwrap().to_text(), "(0.0 0.0 0.0 0.0)");
    assert_eq!(b.get(15).and_then(Value::as_vocab), Some(Vocab::new("fail")));
}

/// A real `remote_controlboard` on our server, inside a real relay server.
fn relay_drives_our_board(carrier: &str) {
    let e = env(&format!("relay-{carrier}"));
    let h = host(&e.net);
    h.with_device(|d| d.encoders().is_some());
    let mut args = vec![
        "--device",
        "controlBoard_nws_yarp",
        "--subdevice",
        "remote_controlboard",
        "--remote",
        "/robot/part",
        "--local",
        "/relay/c",
        "--name",
        "/relay/part",
        "--period",
        "0.01",
    ];
    if carrier == "udp" {
        args.extend(["--carrier", "udp"]);
    }
    let _relay = ChildGuard(e.tool("yarpdev", &args).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap());
    e.wait_registered("/relay/part/rpc:i");
    let mut c = RpcClient::connect(&e.net, "/relay/part/rpc:i").unwrap();
    let call = |c: &mut RpcClient, t: &str| c.call(&Bottle::from_text(t).unwrap()).unwrap();
    // Encoders through the real client come from our stateExt.
    h.with_device(|d| {
        d.control_modes().unwrap().set_control_mode(2, ControlMode::PositionDirect).unwrap();
        d.position_direct().unwrap().set_position(2, -0.25).unwrap();
    });
    h.step_and_wait(1);
    let t0 = Instant::now();
    loop {
        let r = call(&mut c, "[get] [encs]");
        let x: Option<Vec<f64>> =
            r.get(2).and_then(Value::as_list).map(|l| l.iter().filter_map(Value::as_f64).collect());
        if let Some(x) = x.filter(|x| x.len() == 4 && (x[2] + 0.25 * DEG).abs() < 1e-9) {
            assert_eq!(x[0], 0.0);
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "the relay never saw our encoders: {r}");
        std::thread::sleep(Duration::from_millis(20));
    }
    // Modes and a torque: the real client's setRefTorque streams `([dtq] 0) (1.5)`.
    assert_eq!(call(&mut c, "[set] [icmd] [cmod] 0 [torq]").to_text(), "[ok]");
    assert_eq!(call(&mut c, "[set] [torq] [ref] 0 1.5").to_text(), "[ok]");
    let t0 = Instant::now();
    loop {
        h.step_and_wait(1);
        let t = h.with_device(|d| {
            let mut r = [0.0; 4];
            d.torque_control().unwrap().ref_torques(&mut r).unwrap();
            r[0]
        });
        if t == 1.5 {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "the streamed torque never arrived over {carrier}");
        std::thread::sleep(Duration::from_millis(10));
    }
    // One command:i message (the relay's remote_controlboard sent the GUI-like single torque
    // as one): it stays, in torque mode, for ten watchdog timeouts.
    h.step_and_wait(500);
    let (mode, t) = h.with_device(|d| {
        let mut r = [0.0; 4];
        d.torque_control().unwrap().ref_torques(&mut r).unwrap();
        (d.control_modes().unwrap().control_mode(0).unwrap(), r[0])
    });
    assert_eq!((mode, t), (ControlMode::Torque, 1.5), "a single command:i reference trips nothing");
    // All-joint torques (`[dtqs]`) need every axis in torque mode.
    assert_eq!(call(&mut c, "[set] [icmd] [cmds] ([torq] [torq] [torq] [torq])").to_text(), "[ok]");
    assert_eq!(call(&mut c, "[set] [torq] [refs] (0.5 -0.5 1.0 -1.0)").to_text(), "[ok]");
    let t0 = Instant::now();
    loop {
        h.step_and_wait(1);
        let t = h.with_device(|d| {
            let mut r = [0.0; 4];
            d.torque_control().unwrap().ref_torques(&mut r).unwrap();
            r
        });
        if t == [0.5, -0.5, 1.0, -1.0] {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "all-joint torques never arrived: {t:?}");
        std::thread::sleep(Duration::from_millis(10));
    }
    // A stream through the relay: twelve references, each stepped until it has arrived (a few
    // ticks apart at most, a tick taking 5 ms of wall time or more: faster than 20 Hz), then
    // silence.
    for k in 0..12 {
        let x = 0.1 * (k + 1) as f64;
        assert_eq!(call(&mut c, &format!("[set] [torq] [ref] 1 {x}")).to_text(), "[ok]");
        let t0 = Instant::now();
        loop {
            h.step_and_wait(1);
            let t = h.with_device(|d| {
                let mut r = [0.0; 4];
                d.torque_control().unwrap().ref_torques(&mut r).unwrap();
                r[1]
            });
            if t == x {
                break;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(10),
                "streamed torque {k} never arrived over {carrier} (watchdog trips: {})",
                h.status().parts[0].1.trips
            );
            // Simulated time runs only as fast as the wall clock lets the relay keep up: stepping
            // flat out, a loaded machine let 50 ticks pass before the relay forwarded, and the
            // watchdog (rightly) tripped.
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    assert_eq!(h.status().parts[0].1.trips, 0);
    // Silent past the timeout (50 ms): the axes it streamed to go to position hold.
    h.step_and_wait(60);
    let modes = h.with_device(|d| {
        let mut m = [ControlMode::Idle; 4];
        for (a, m) in m.iter_mut().enumerate() {
            *m = d.control_modes().unwrap().control_mode(a).unwrap();
        }
        m
    });
    assert_eq!(h.status().parts[0].1.trips, 1);
    assert_eq!(modes[1], ControlMode::Position, "{modes:?}");
    assert_eq!(h.status().parts[0].1.refused, 0);
}

#[test]
#[ignore = "needs real YARP 3.5"]
fn a_real_remote_controlboard_drives_our_board_over_tcp() {
    relay_drives_our_board("tcp");
}

#[test]
#[ignore = "needs real YARP 3.5"]
fn a_real_remote_controlboard_drives_our_board_over_udp() {
    relay_drives_our_board("udp");
}

#[test]
#[ignore = "needs real YARP 3.5"]
fn our_remote_board_drives_real_fake_motion_control() {
    let e = env("fake");
    let ini = e.conf().join("fakebot.ini");
    std::fs::write(
        &ini,
        "device controlBoard_nws_yarp\nsubdevice fakeMotionControl\nname /fake/part\nperiod 0.01\n\
         [GENERAL]\nJoints 4\nAxisName \"j0\" \"j1\" \"j2\" \"j3\"\n",
    )
    .unwrap();
    let _dev = ChildGuard(
        e.tool("yarpdev", &["--from", ini.to_str().unwrap()])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    e.wait_registered("/fake/part/rpc:i");
    e.wait_registered("/fake/part/stateExt:o");
    let mut b = RemoteControlBoard::connect(&e.net, RemoteParams::new("/fake/part", "/ours/part")).unwrap();
    assert_eq!(b.axes(), 4);
    assert_eq!(b.axis_name(2).unwrap(), "j2");
    let mut modes = [BoardMode::Unknown; 4];
    b.board_modes(&mut modes).unwrap();
    assert_eq!(modes, [BoardMode::Control(ControlMode::Position); 4]);
    // fakeMotionControl's moves are instant: the encoders (radians here, degrees at its
    // wire) follow at its next publication.
    b.position_move(1, 0.2).unwrap();
    let t0 = Instant::now();
    let mut q = [0.0; 4];
    loop {
        b.encoders(&mut q).unwrap();
        if (q[1] - 0.2).abs() < 1e-9 {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(5), "{q:?}");
        std::thread::sleep(Duration::from_millis(10));
    }
    b.set_control_mode(3, ControlMode::Torque).unwrap();
    let t0 = Instant::now();
    while b.control_mode(3).unwrap() != ControlMode::Torque {
        assert!(t0.elapsed() < Duration::from_secs(5));
        std::thread::sleep(Duration::from_millis(10));
    }
    // It streams PWM and currents: we decode all 22 fields.
    let (jd, stamp) = b.joint_data().unwrap();
    assert!(stamp.is_valid());
    assert_eq!(jd.floats[7].0.len(), 4);
    assert!((b.target_position(1).unwrap() - 0.2).abs() < 1e-9);
}

#[test]
#[ignore = "needs real YARP 3.5"]
fn real_multiple_analog_sensors_client_reads_ours_and_we_read_a_real_server() {
    let e = env("mas");
    let dev = FakeMotionControl::new(FakeParams {
        axes: vec!["j0".into()],
        ft_sensors: vec!["l_foot_ft".into()],
        imu: Some("head_imu".into()),
        ..Default::default()
    })
    .unwrap();
    let cfg = HostConfig {
        realtime: devices::realtime::RealtimeOptions::none(),
        robot: "robot".into(),
        parts: vec![PartSpec { name: "part".into(), axes: vec!["j0".into()] }],
        clock: ClockMode::Lockstep,
        clock_port: "/clock".into(),
        period: 0.001,
        republish: 0.005,
        safety: SafetyConfig::default(),
        sensors: vec![SensorServerSpec {
            kind: SensorServerKind::MultipleAnalog,
            name: "/robot/sensors".into(),
            ft: vec!["l_foot_ft".into()],
            imu: vec!["head_imu".into()],
            base_link: None,
        }],
    };
    let h = Host::start(&e.net, Box::new(dev), cfg).unwrap();
    h.step_and_wait(3);
    // A real server whose subdevice is the real client reading ours: what it republishes is
    // what the real client read.
    let _relay = ChildGuard(
        e.tool(
            "yarpdev",
            &[
                "--device",
                "multipleanalogsensorsserver",
                "--subdevice",
                "multipleanalogsensorsclient",
                "--remote",
                "/robot/sensors",
                "--local",
                "/relay/masc",
                "--name",
                "/relay/sensors",
                "--period",
                "10",
            ],
        )
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap(),
    );
    e.wait_registered("/relay/sensors/measures:o");
    e.wait_registered("/relay/sensors/rpc:o");
    // The real server republishes every 10 ms: allow 50 ms of age.
    let t0 = Instant::now();
    let ours = loop {
        match RemoteSensors::connect(
            &e.net,
            RemoteSensorParams { remote: "/relay/sensors".into(), local: "/ours/relayed".into(), timeout: 0.05 },
        ) {
            Ok(r) => break r,
            Err(err) => {
                assert!(t0.elapsed() < Duration::from_secs(10), "never read the real server: {err}");
                std::thread::sleep(Duration::from_millis(100));
            }
        }
    };
    assert_eq!(ours.ft_sensor_name(0).unwrap(), "l_foot_ft");
    assert_eq!(ours.imu_name(0).unwrap(), "head_imu");
    let mut w = [0.0; 6];
    let t0 = Instant::now();
    loop {
        if ours.ft_measure(0, &mut w).is_ok() && w == [1.0, -1.0, 10.003, 0.1, 0.2, 0.303] {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "{w:?}");
        std::thread::sleep(Duration::from_millis(10));
    }
    let (m, _) = ours.imu_measure(0).unwrap();
    for (a, b) in m.gyro.iter().zip([0.1, 0.2, 0.3]) {
        assert!((a - b).abs() < 1e-12, "{m:?}");
    }
    assert!((m.rpy[2] - 0.003).abs() < 1e-12, "{m:?}");
}

/// gazebo-yarp-plugins' `ClockServer` service, as its thrift file declares it.
const CLOCK_THRIFT: &str = "namespace yarp GazeboYarpPlugins
service ClockServer {
  oneway void pauseSimulation();
  oneway void continueSimulation();
  oneway void stepSimulation(1: i32 numberOfSteps = 1);
  void stepSimulationAndWait(1: i32 numberOfSteps = 1);
  void resetSimulationTime();
  double getSimulationTime();
  double getStepSize();
  oneway void resetSimulation();
}
";

const CLOCK_CLIENT: &str = r#"
#include <cstdio>
#include <yarp/os/Network.h>
#include <yarp/os/RpcClient.h>
#include <GazeboYarpPlugins/ClockServer.h>
int main() {
    yarp::os::Network yarp;
    yarp::os::RpcClient port;
    if (!port.open("/cxx/clock")) return 2;
    if (!yarp::os::Network::connect("/cxx/clock", "/clock/rpc")) return 3;
    GazeboYarpPlugins::ClockServer clock;
    clock.yarp().attachAsClient(port);
    std::printf("step %.6f\n", clock.getStepSize());
    clock.stepSimulationAndWait(5);
    std::printf("after5 %.6f\n", clock.getSimulationTime());
    clock.stepSimulationAndWait(20);
    std::printf("after25 %.6f\n", clock.getSimulationTime());
    clock.resetSimulationTime();
    std::printf("reset %.6f\n", clock.getSimulationTime());
    return 0;
}
"#;

#[test]
#[ignore = "needs real YARP 3.5 and g++"]
fn a_real_clock_server_client_steps_our_simulation() {
    test_support::refs::require_gxx();
    let e = env("clock");
    let h = host(&e.net);
    let exe = build_clock_program(&e, &e.conf().join("cxx"), CLOCK_CLIENT);
    let run = Command::new(&exe).env("YARP_CONFIG_HOME", e.conf()).env_remove("YARP_NAMESPACE").output().unwrap();
    let text = String::from_utf8_lossy(&run.stdout);
    assert!(run.status.success(), "client failed: {text} {}", String::from_utf8_lossy(&run.stderr));
    assert!(text.contains("step 0.001000"), "{text}");
    assert!(text.contains("after5 0.005000"), "{text}");
    assert!(text.contains("after25 0.025000"), "{text}");
    assert!(text.contains("reset 0.000000"), "{text}");
    assert_eq!(h.status().ticks, 25);
}

/// Builds a real thrift `ClockServer` program from `source` (C++, `yarpidl_thrift`'s
/// generated service beside it) into `dir`, and returns its path.
fn build_clock_program(e: &Env, dir: &Path, source: &str) -> PathBuf {
    let bin = e.tools.bin().to_path_buf();
    let prefix = bin.join("..");
    std::fs::create_dir_all(dir.join("out")).unwrap();
    std::fs::write(dir.join("ClockServer.thrift"), CLOCK_THRIFT).unwrap();
    std::fs::write(dir.join("main.cpp"), source).unwrap();
    let st = Command::new(bin.join("yarpidl_thrift"))
        .args(["--gen", "yarp", "--I"])
        .arg(dir)
        .arg("--out")
        .arg(dir.join("out"))
        .arg(dir.join("ClockServer.thrift"))
        .output()
        .unwrap();
    assert!(st.status.success(), "yarpidl_thrift: {}", String::from_utf8_lossy(&st.stderr));
    let (inc, lib) = (prefix.join("include"), prefix.join("lib"));
    let exe = dir.join("program");
    let st = Command::new("g++")
        .args(["-std=c++14", "-O0", "-o"])
        .arg(&exe)
        .arg(dir.join("main.cpp"))
        .arg(dir.join("out/GazeboYarpPlugins/ClockServer.cpp"))
        .arg(format!("-I{}", dir.join("out").display()))
        .arg(format!("-I{}", inc.display()))
        .arg(format!("-L{}", lib.display()))
        .arg(format!("-Wl,-rpath,{}", lib.display()))
        .args(["-lYARP_os", "-lYARP_init"])
        .output()
        .unwrap();
    assert!(st.status.success(), "g++: {}", String::from_utf8_lossy(&st.stderr));
    exe
}

#[test]
#[ignore = "needs real YARP 3.5 and g++"]
fn the_wbi_falls_back_to_the_standard_barrier_on_a_real_thrift_clock_server() {
    use devices::whole_body::{Barrier, BaseSource, WholeBody, WholeBodyConfig};
    use wbi::interface::WholeBodyRobot;
    test_support::refs::require_gxx();
    let e = env("clock-server");
    // Our server: three axes named as the model's joints.
    let dev = FakeMotionControl::new(FakeParams {
        axes: ["j1", "j2", "j3"].iter().map(|s| s.to_string()).collect(),
        ..Default::default()
    })
    .unwrap();
    let cfg = HostConfig {
        realtime: devices::realtime::RealtimeOptions::none(),
        robot: "robot".into(),
        parts: vec![PartSpec { name: "part".into(), axes: vec!["j1".into(), "j2".into(), "j3".into()] }],
        clock: ClockMode::Lockstep,
        clock_port: "/clock".into(),
        period: 0.001,
        republish: 0.01,
        safety: SafetyConfig::default(),
        sensors: vec![],
    };
    let h = Host::start(&e.net, Box::new(dev), cfg).unwrap();
    // A real thrift ClockServer *server* (generated by yarpidl_thrift, as gazebo's), which
    // knows no stepWithCommands: it relays the standard calls to our clock.
    let exe = build_clock_program(&e, &e.conf().join("relay"), include_str!("data/clock_relay.cpp"));
    let mut relay = ChildGuard(
        Command::new(&exe)
            .args(["/other/clock/rpc", "/clock/rpc"])
            .env("YARP_CONFIG_HOME", e.conf())
            .env_remove("YARP_NAMESPACE")
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    e.wait_registered("/other/clock/rpc");
    // Our exchange, asked of it as the WBI asks it.
    {
        let mut c = RpcClient::connect_as(&e.net, "/other/clock/rpc", "/probe/clock:o").unwrap();
        let mut req = Vec::new();
        devices::proto::lockstep::encode_request(
            &mut req,
            0,
            std::iter::empty(),
            ["/robot/part/stateExt:o"].into_iter(),
        );
        let mut reply = Vec::new();
        c.call_encoded(&req, &mut reply).unwrap();
        // What a generated YARP 3.5 server answers a method it does not know: `[fail]`.
        assert_eq!(Bottle::decode(&reply).unwrap().to_text(), "[fail]");
    }
    let urdf = include_str!("../../wbi/tests/data/small.urdf");
    let model = wbi::Model::from_urdf_str(urdf, &wbi::ModelOptions { fixed_base: true, ..Default::default() }).unwrap();
    let board = RemoteControlBoard::connect(&e.net, RemoteParams::new("/robot/part", "/wbi/part")).unwrap();
    let cfg = WholeBodyConfig { base: BaseSource::GroundTruth, ..Default::default() };
    let mut wb = WholeBody::new(model, vec![Box::new(board)], vec![], cfg).unwrap();
    wb.use_remote_clock(&e.net, "/other/clock/rpc", "/wbi/clock:o").unwrap();
    assert_eq!(wb.barrier(), Barrier::Streams, "no stepWithCommands there: the standard barrier");
    assert_eq!(wb.step_size(), Some(0.001));
    // Lockstep through it: each step's state is that step's.
    wb.update().unwrap();
    for k in 1..=5u32 {
        wb.commit_and_step(10).unwrap();
        let s = wb.update().unwrap().stamp;
        assert!((s.time - 0.01 * k as f64).abs() < 1e-9 && s.count == 10 * k as i32, "step {k}: {s:?}");
    }
    assert_eq!(h.status().ticks, 50);
    let _ = relay.0.kill();
}
