//! The closed loop across processes, deterministic in lockstep (release build):
//! - the simulated iCub served by `wbc serve` (robot-interface) in a child process, gravity
//!   compensation here over TCP: two runs give bit-identical logs;
//! - a controller process (`wbc gravity-comp`) killed: its joints are in the safe mode from
//!   the first tick after the watchdog's timeout, whoever steps the clock;
//! - a malformed command from another client is refused and counted, and the loop goes on.

use std::hash::{Hash, Hasher};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use controllers::gravity_comp::{GravityCompConfig, GravityCompensation};
use controllers::{run, Timing};
use devices::interfaces::ControlModes;
use devices::nwc::{RemoteControlBoard, RemoteParams, RemoteSensorParams, RemoteSensors};
use devices::wholebody::{Barrier, WholeBody, WholeBodyConfig};
use devices::{ControlMode, Device};
use nalgebra::DVector;
use wbi::{WholeBodyRobot, WholeBodyStates};
use yarp_lite::name::NameServer;
use yarp_lite::{Bottle, Network, RpcClient, Value};

#[path = "../../../tests/support/icub.rs"]
mod icub;
#[path = "../../../tests/support/skip.rs"]
mod skip;
use icub::have_model;

struct Kill(Child);
impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

struct Server {
    _child: Kill,
    _dir: Dir,
}

struct Dir(std::path::PathBuf);
impl Drop for Dir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// `wbc serve` with icub-sim.toml, on our name server, with `extra` appended to the TOML.
fn serve(ns: &NameServer, tag: &str, replace: &[(&str, &str)]) -> Server {
    let dir = std::env::temp_dir().join(format!("wbc-test-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut text =
        robot_interface::ICUB_SIM_TOML.replacen("[network]", &format!("[network]\nname_server = \"{}\"", ns.addr()), 1);
    for (a, b) in replace {
        assert!(text.contains(a), "{a}");
        text = text.replacen(a, b, 1);
    }
    let cfg = dir.join("icub-sim.toml");
    std::fs::write(&cfg, text).unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_wbc"))
        .args(["serve", "--config"])
        .arg(&cfg)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let net = Network::with_name_server(ns.addr());
    let t0 = Instant::now();
    while net.client().unwrap().query("/clock/rpc").ok().flatten().is_none() {
        assert!(t0.elapsed() < Duration::from_secs(60), "the server did not come up");
        std::thread::sleep(Duration::from_millis(20));
    }
    Server { _child: Kill(child), _dir: Dir(dir) }
}

/// A YARP configuration directory (for `YARP_CONFIG_HOME`) whose yarp.conf names `ns`;
/// removed on drop.
fn yarp_conf(ns: &NameServer, tag: &str) -> Dir {
    let conf = std::env::temp_dir().join(format!("wbc-test-{tag}-conf-{}", std::process::id()));
    std::fs::create_dir_all(&conf).unwrap();
    std::fs::write(conf.join("yarp.conf"), format!("127.0.0.1 {} yarp\n", ns.addr().port())).unwrap();
    Dir(conf)
}

fn name_server() -> (NameServer, Network) {
    let ns = yarp_lite::runtime::handle().block_on(NameServer::start("127.0.0.1:0".parse().unwrap(), None)).unwrap();
    let net = Network::with_name_server(ns.addr());
    (ns, net)
}

fn remote(net: &Network, local: &str) -> WholeBody {
    remote_with(net, local, Barrier::Exchange)
}

fn remote_with(net: &Network, local: &str, barrier: Barrier) -> WholeBody {
    let model = wbi::icub::load_model(None, None, false).unwrap();
    let mut boards: Vec<Box<dyn Device>> = Vec::new();
    for p in ["torso", "left_arm", "right_arm", "left_leg", "right_leg"] {
        let b = RemoteControlBoard::connect(net, RemoteParams::new(&format!("/icubSim/{p}"), &format!("{local}/{p}")))
            .unwrap();
        boards.push(Box::new(b));
    }
    let mut sensors: Vec<Box<dyn Device>> = Vec::new();
    for s in ["left_foot", "right_foot"] {
        let p = RemoteSensorParams { remote: format!("/icubSim/{s}"), local: format!("{local}/{s}"), timeout: 0.05 };
        sensors.push(Box::new(RemoteSensors::connect(net, p).unwrap()));
    }
    let mut wb = WholeBody::new(model, boards, sensors, WholeBodyConfig::default()).unwrap();
    wb.use_remote_clock_with(net, "/clock/rpc", &format!("{local}/clock:o"), barrier).unwrap();
    assert_eq!(wb.barrier(), barrier, "our server has the exchange");
    wb
}

/// One lockstep run of 0.5 s; the hash of every tick's stamp, joint positions, base pose and
/// torques, bit for bit.
fn logged_run(tag: &str, barrier: Barrier) -> (u64, u64) {
    logged_runs(tag, &[(barrier, 0.5)])
}

/// Lockstep runs of gravity compensation one after the other on one server, the barrier
/// switched between them; the hash of every tick's stamp, joint positions, base pose and
/// torques, bit for bit, and the ticks.
fn logged_runs(tag: &str, parts: &[(Barrier, f64)]) -> (u64, u64) {
    let (ns, net) = name_server();
    let _server = serve(&ns, tag, &[]);
    let mut wb = remote_with(&net, "/ctrl", parts[0].0);
    let mut c = GravityCompensation::new(GravityCompConfig::default());
    let mut h = std::collections::hash_map::DefaultHasher::new();
    let mut q = DVector::zeros(wb.model().n_joints());
    let mut tau = DVector::zeros(wb.model().n_joints());
    let mut ticks = 0;
    for &(barrier, secs) in parts {
        wb.set_barrier(barrier).unwrap();
        assert_eq!(wb.barrier(), barrier);
        let stats = run(&mut c, &mut wb, Timing::Lockstep, secs, |_, t, robot| {
            robot.joint_positions(&mut q)?;
            robot.joint_torques(&mut tau)?;
            let base = robot.base_pose()?.value;
            t.0.to_bits().hash(&mut h);
            for x in q.iter().chain(tau.iter()).chain(base.pos.iter()).chain(base.rot.iter()) {
                x.to_bits().hash(&mut h);
            }
            Ok(())
        })
        .unwrap();
        assert_eq!(stats.ticks, (secs * 1000.0).round() as u64);
        ticks += stats.ticks;
    }
    (h.finish(), ticks)
}

#[test]
fn lockstep_runs_across_processes_give_the_same_bits_with_either_barrier() {
    if !have_model() {
        return;
    }
    let a = logged_run("det-a", Barrier::Exchange);
    let b = logged_run("det-b", Barrier::Exchange);
    assert_eq!(a, b, "the logs differ");
    // The standard barrier (YARP's ports only) steps the same ticks with the same commands.
    let c = logged_run("det-c", Barrier::Streams);
    assert_eq!(a, c, "the exchange and the standard barrier differ");
    // Switching barriers in the middle of a run, either way round, changes nothing either.
    let d = logged_runs("det-d", &[(Barrier::Exchange, 0.25), (Barrier::Streams, 0.25)]);
    let e = logged_runs("det-e", &[(Barrier::Streams, 0.25), (Barrier::Exchange, 0.25)]);
    assert_eq!(d.1, 500);
    assert_eq!(d, e, "switching the barrier changed the run");
}

#[test]
fn a_killed_controller_process_leaves_its_joints_safe_from_the_first_tick_after_the_timeout() {
    if !have_model() {
        return;
    }
    let (ns, net) = name_server();
    let _server = serve(&ns, "kill", &[]);
    // The controller in its own process, stepping the clock itself.
    let conf = yarp_conf(&ns, "kill");
    let mut ctrl = Kill(
        Command::new(env!("CARGO_BIN_EXE_wbc"))
            .args(["gravity-comp", "--duration", "1000", "--local", "/victim"])
            .env("YARP_CONFIG_HOME", &conf.0)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    // An observer of the left leg.
    let leg = RemoteControlBoard::connect(&net, RemoteParams::new("/icubSim/left_leg", "/observer/left_leg")).unwrap();
    let t0 = Instant::now();
    loop {
        if leg.stamp().is_ok_and(|s| s.count > 200) && leg.control_mode(0).ok() == Some(ControlMode::Torque) {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "the controller never took the robot");
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = ctrl.0.kill();
    let _ = ctrl.0.wait();
    // Nobody steps: time stands, nothing trips, however long we wait.
    std::thread::sleep(Duration::from_millis(300));
    let last = leg.stamp().unwrap();
    assert_eq!(leg.control_mode(0).unwrap(), ControlMode::Torque, "a paused simulation never trips the watchdog");
    // Someone else steps: 50 ms of robot time after the controller's last reference, the
    // joints are in position hold. The last reference was applied at the last tick's start.
    let mut clock = RpcClient::connect_as(&net, "/clock/rpc", "/observer/clock").unwrap();
    let step = |c: &mut RpcClient, n: u32| {
        c.call(&devices::proto::clock::ClockRequest::StepAndWait(n).to_bottle()).unwrap();
    };
    step(&mut clock, 49);
    leg.wait_for_stamp(last.count + 49, Duration::from_secs(5)).unwrap();
    assert_eq!(leg.control_mode(0).unwrap(), ControlMode::Torque, "49 ms: not yet");
    step(&mut clock, 2);
    leg.wait_for_stamp(last.count + 51, Duration::from_secs(5)).unwrap();
    let mut modes = [ControlMode::Idle; 6];
    leg.control_modes(&mut modes).unwrap();
    assert_eq!(modes, [ControlMode::Position; 6], "safe from the first tick after the timeout");
}

#[test]
fn a_malformed_command_is_refused_and_the_loop_goes_on() {
    if !have_model() {
        return;
    }
    // The same 0.3 s of gravity compensation with and without a hostile writer on the left
    // leg's command port: refused whole, its commands change nothing, to the bit.
    let clean = malformed_run("clean", false);
    let hostile = malformed_run("bad", true);
    assert_eq!(clean, hostile, "the refused commands changed the run");
}

/// The bits of the base pose and the joint positions after 0.3 s, with `evil` sending
/// malformed and non-finite commands every 50 ticks (then also checks the server's refusal
/// events and that its board still answers).
fn malformed_run(tag: &str, evil: bool) -> Vec<u64> {
    let (ns, net) = name_server();
    let _server = serve(&ns, tag, &[]);
    let mut wb = remote(&net, "/ctrl");
    let status = yarp_lite::Port::builder("/test/safety:i").network(&net).open_blocking().unwrap();
    yarp_lite::runtime::block_on(yarp_lite::port::connect(&net, "/icubSim/safety:o", "/test/safety:i", None))
        .unwrap()
        .unwrap();
    let bad = yarp_lite::Port::builder("/evil/command:o").network(&net).open_blocking().unwrap();
    if evil {
        bad.connect_to_blocking("/icubSim/left_leg/command:i", yarp_lite::Carrier::Tcp).unwrap();
    }
    let mut c = GravityCompensation::new(GravityCompConfig::default());
    let stats = run(&mut c, &mut wb, Timing::Lockstep, 0.3, |k, _, _| {
        if evil && k % 50 == 0 {
            let _ = bad.write(&Bottle::from_text("([dtqs]) (1.0 nan)").unwrap_or_default());
            let _ = bad.write_encoded(&[1, 2, 3], None);
            let _ = bad.flush_blocking(Duration::from_secs(1));
        }
        Ok(())
    })
    .unwrap();
    assert_eq!(stats.ticks, 300);
    let base = wb.base_pose().unwrap().value;
    let mut q = DVector::zeros(wb.model().n_joints());
    wb.joint_positions(&mut q).unwrap();
    let bits = base.pos.iter().chain(base.rot.iter()).chain(q.iter()).map(|x| x.to_bits()).collect();
    if evil {
        // The server says so on its status port, and over RPC the board still answers.
        let m = status.read_blocking(Some(Duration::from_secs(2))).unwrap().expect("a safety event");
        let ev = m.bottle().unwrap();
        assert_eq!(ev.get(0).and_then(Value::as_str), Some("refused"), "{ev}");
        assert_eq!(ev.get(2).and_then(Value::as_str), Some("/evil"), "{ev}");
        let mut rpc = RpcClient::connect(&net, "/icubSim/left_leg/rpc:i").unwrap();
        let r = rpc.call(&Bottle::from_text("[get] [axes]").unwrap()).unwrap();
        assert_eq!(r.get(2).and_then(Value::as_i32), Some(6));
    }
    bits
}

#[test]
fn in_real_time_a_killed_controller_s_joints_are_safe_one_watchdog_timeout_after_its_last_reference() {
    if !have_model() {
        return;
    }
    let (ns, net) = name_server();
    let _server = serve(&ns, "kill-rt", &[("clock = \"lockstep\"", "clock = \"realtime\"")]);
    let safety = yarp_lite::Port::builder("/observer/safety:i").network(&net).open_blocking().unwrap();
    yarp_lite::runtime::block_on(yarp_lite::port::connect(&net, "/icubSim/safety:o", "/observer/safety:i", None))
        .unwrap()
        .unwrap();
    let conf = yarp_conf(&ns, "kill-rt");
    // The controller at 1 kHz against the wall clock, in its own process.
    let mut ctrl = Kill(
        Command::new(env!("CARGO_BIN_EXE_wbc"))
            .args(["gravity-comp", "--duration", "1000", "--local", "/victim", "--realtime", "0.001"])
            .env("YARP_CONFIG_HOME", &conf.0)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let leg = RemoteControlBoard::connect(&net, RemoteParams::new("/icubSim/left_leg", "/observer/leg2")).unwrap();
    let t0 = Instant::now();
    while leg.control_mode(0).ok() != Some(ControlMode::Torque) {
        assert!(t0.elapsed() < Duration::from_secs(60), "the controller never took the robot");
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(500));
    while safety.try_read().is_some() {}
    let killed = Instant::now();
    let _ = ctrl.0.kill();
    let _ = ctrl.0.wait();
    // The trip event: (watchdog part client time (axes) last).
    let deadline = Instant::now() + Duration::from_secs(5);
    let (event, seen) = loop {
        let m = safety.read_blocking(Some(Duration::from_millis(500))).unwrap();
        if let Some(b) = m.and_then(|m| m.bottle().ok()) {
            if b.get(0).and_then(Value::as_str) == Some("watchdog")
                && b.get(2).and_then(Value::as_str) == Some("/victim/all_joints")
            {
                break (b, killed.elapsed());
            }
        }
        assert!(Instant::now() < deadline, "no watchdog event within 5 s of the kill");
    };
    let tripped = event.get(3).and_then(Value::as_f64).unwrap();
    let last = event.get(5).and_then(Value::as_f64).unwrap();
    let robot_delay = tripped - last;
    eprintln!(
        "trip {:.1} ms of robot time after the last reference; event {:.1} ms of wall time after the kill",
        robot_delay * 1e3,
        seen.as_secs_f64() * 1e3
    );
    // The first tick past the 50 ms timeout (1 ms ticks).
    assert!(robot_delay > 0.050 && robot_delay < 0.0515, "{robot_delay}");
    // The kill came at most a tick or so after the last reference; late ticks of this VM
    // stretch the wall time a little.
    assert!(seen > Duration::from_millis(45) && seen < Duration::from_millis(100), "{seen:?}");
    // The event goes out before the state of its tick: read a later tick's state.
    let now = leg.stamp().unwrap().count;
    leg.wait_for_stamp(now + 2, Duration::from_secs(2)).unwrap();
    let mut modes = [ControlMode::Idle; 6];
    leg.control_modes(&mut modes).unwrap();
    assert_eq!(modes, [ControlMode::Position; 6]);
}

/// Measured 2026-12-15: the one-foot scenario's CoM RMS against a served robot, 1.37 mm.
const REMOTE_ONE_FOOT_COM_RMS: f64 = 1.4e-3;

#[test]
fn a_scenario_runs_against_a_served_robot_reset_before_each_run() {
    if !have_model() {
        return;
    }
    let (ns, _net) = name_server();
    let _server = serve(&ns, "scenario", &[]);
    let conf = yarp_conf(&ns, "scenario");
    let out = conf.0.join("out");
    let run = || {
        let res = Command::new(env!("CARGO_BIN_EXE_wbc"))
            .args(["scenario", "one-foot", "--remote", "--json", "--out"])
            .arg(&out)
            .env("YARP_CONFIG_HOME", &conf.0)
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&res.stdout).to_string();
        assert!(res.status.success(), "{text}\n{}", String::from_utf8_lossy(&res.stderr));
        let r: serde_json::Value = serde_json::from_str(text.lines().last().unwrap_or("")).unwrap();
        eprintln!("{}", r["numbers"]);
        r
    };
    // Twice: the second run starts from the reset robot, not from where the first left it
    // (on one foot, the right leg up).
    let runs = [run(), run()];
    assert_eq!(runs[0]["numbers"], runs[1]["numbers"], "lockstep from the same reset state: the same run");
    for r in runs {
        assert!(r["claims"].as_array().unwrap().iter().all(|c| c["holds"] == true), "{r}");
        assert_eq!(r["numbers"]["upright"], 1.0, "{r}");
        let rms = r["numbers"]["com_rms"].as_f64().unwrap();
        assert!(rms < 2.0 * REMOTE_ONE_FOOT_COM_RMS, "{rms}");
        // The controller's own logs name the robot it ran on.
        assert!(r["outputs"].as_array().is_some_and(|o| !o.is_empty()), "{r}");
    }
}

/// The robot-interface process killed under a running controller: the run ends with an
/// error: at the next tick in lockstep (the balancer), and within the sensors' staleness
/// limit in real time against a real-time server (gravity compensation). No hang on a dead
/// socket, no control on stale state; the runner stops the controller. The robot's own watchdog is the tests above.
#[test]
fn a_lost_robot_stops_the_controller_with_an_error() {
    if !have_model() {
        return;
    }
    for (tag, realtime) in [("lost-lockstep", false), ("lost-realtime", true)] {
        let (ns, net) = name_server();
        let server = if realtime {
            serve(&ns, tag, &[("clock = \"lockstep\"", "clock = \"realtime\"")])
        } else {
            serve(&ns, tag, &[])
        };
        let (tx, rx) = std::sync::mpsc::channel();
        let local = format!("/{tag}");
        std::thread::spawn(move || {
            let mut server = Some(server);
            let mut wb = if realtime {
                let model = wbi::icub::load_model(None, None, false).unwrap();
                devices::wholebody::remote_icub(&net, model, "/icubSim", &local, None, WholeBodyConfig::default())
                    .unwrap()
            } else {
                remote(&net, &local)
            };
            let mut balancing =
                controllers::balancing::MomentumBalancing::new(controllers::balancing::BalancingConfig::default());
            let mut gravity = GravityCompensation::new(GravityCompConfig::default());
            let (c, timing): (&mut dyn controllers::Controller, _) = if realtime {
                (&mut gravity, Timing::Realtime { period: 0.002 })
            } else {
                (&mut balancing, Timing::LockstepEvery { ticks: 10, delay: 0 })
            };
            // When the server was killed, and the ticks the controller ran after it.
            let (mut killed_at, mut ticks_after) = (None, 0u32);
            let r = run(c, &mut wb, timing, 30.0, |_, t, _| {
                if killed_at.is_some() {
                    ticks_after += 1;
                } else if t.0 >= 0.3 {
                    server.take();
                    killed_at = Some(Instant::now());
                }
                Ok(())
            });
            let after = killed_at.map(|k| k.elapsed());
            tx.send((r.map(|s| s.ticks).map_err(|e| e.to_string()), after, ticks_after)).unwrap();
        });
        let (r, after, ticks_after) = rx.recv_timeout(Duration::from_secs(60)).expect("the run ended");
        eprintln!("{tag}: {r:?}, {after:?} and {ticks_after} ticks after the kill");
        let e = r.expect_err("the run fails");
        assert!(!e.is_empty());
        assert!(after.is_some(), "the server was killed");
        if realtime {
            // The sensors' 50 ms staleness limit at 2 ms a tick: at most 25 ticks, and the one
            // that sees it (measured 21; a slower loop runs fewer).
            assert!(ticks_after <= 26, "{ticks_after}");
        } else {
            // The next step's clock RPC fails: no tick after the kill.
            assert_eq!(ticks_after, 0);
        }
    }
}
