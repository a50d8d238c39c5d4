//! The closed loop across processes, deterministic in lockstep (release build):
//! - the simulated iCub served by `wbc serve` (robot-interface) in a child process, gravity
//!   compensation here over TCP: two runs give bit-identical logs, with either barrier;
//! - a controller process (`wbc gravity-comp`) killed: its joints are in the safe mode from
//!   the first tick after the watchdog's timeout, whoever steps the clock;
//! - a malformed command from another client is refused and counted, and the loop goes on;
//! - a scenario against a served robot, reset before each run; a lost robot stops the run.
//!
//! The hostile writer speaks yarp-lite directly: no client in `devices` sends malformed bytes.

use std::hash::{Hash, Hasher};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use controllers::gravity_comp::{GravityCompConfig, GravityCompensation};
use controllers::{run_with, Timing};
use devices::interfaces::{AxisInfo, ControlModes};
use devices::nwc::{
    Network, RemoteClock, RemoteControlBoard, RemoteParams, RemoteSensorParams, RemoteSensors, SafetyEvents,
};
use devices::proto::safety::SafetyEvent;
use devices::whole_body::{Barrier, WholeBody, WholeBodyConfig};
use devices::{ControlMode, Device};
use nalgebra::DVector;
use test_support::process::{ChildGuard, TempDir};
use wbc::robots::ServedRobot;
use wbi::{WholeBodyRobot, WholeBodyStates};

fn exe() -> &'static Path {
    Path::new(env!("CARGO_BIN_EXE_wbc"))
}

/// `wbc serve` with icub-sim.toml on a private name server, each `(a, b)` of `replace`
/// applied to the file's text.
fn serve(replace: &[(&str, &str)]) -> ServedRobot {
    let replace: Vec<(String, String)> = replace.iter().map(|(a, b)| (a.to_string(), b.to_string())).collect();
    let edit = move |mut text: String| {
        for (a, b) in &replace {
            assert!(text.contains(a.as_str()), "{a}");
            text = text.replacen(a.as_str(), b, 1);
        }
        text
    };
    ServedRobot::start(exe(), edit, Stdio::null()).unwrap()
}

/// A YARP configuration directory (for `YARP_CONFIG_HOME`) whose yarp.conf names `net`'s
/// name server; removed on drop.
fn yarp_conf(net: &Network, tag: &str) -> TempDir {
    let conf = TempDir::new(&format!("wbc-test-{tag}-conf"));
    let addr = net.name_server().expect("a name server");
    std::fs::write(conf.path().join("yarp.conf"), format!("{} {} yarp\n", addr.ip(), addr.port())).unwrap();
    conf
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
fn logged_run(barrier: Barrier) -> (u64, u64) {
    logged_runs(&[(barrier, 0.5)])
}

/// Lockstep runs of gravity compensation one after the other on one server, the barrier
/// switched between them; the hash of every tick's stamp, joint positions, base pose and
/// torques, bit for bit, and the ticks.
fn logged_runs(parts: &[(Barrier, f64)]) -> (u64, u64) {
    let server = serve(&[]);
    let mut wb = remote_with(&server.net, "/ctrl", parts[0].0);
    let mut c = GravityCompensation::new(GravityCompConfig::default());
    let mut h = std::collections::hash_map::DefaultHasher::new();
    let mut q = DVector::zeros(wb.model().n_joints());
    let mut tau = DVector::zeros(wb.model().n_joints());
    let mut ticks = 0;
    for &(barrier, secs) in parts {
        wb.set_barrier(barrier).unwrap();
        assert_eq!(wb.barrier(), barrier);
        let stats = run_with(&mut c, &mut wb, Timing::Lockstep, secs, |_, t, robot| {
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
#[ignore = "needs icub-models"]
fn lockstep_runs_across_processes_give_the_same_bits_with_either_barrier() {
    test_support::refs::require_icub_model();
    let a = logged_run(Barrier::Exchange);
    let b = logged_run(Barrier::Exchange);
    assert_eq!(a, b, "the logs differ");
    // The standard barrier (YARP's ports only) steps the same ticks with the same commands.
    let c = logged_run(Barrier::Streams);
    assert_eq!(a, c, "the exchange and the standard barrier differ");
    // Switching barriers in the middle of a run, either way round, changes nothing either.
    let d = logged_runs(&[(Barrier::Exchange, 0.25), (Barrier::Streams, 0.25)]);
    let e = logged_runs(&[(Barrier::Streams, 0.25), (Barrier::Exchange, 0.25)]);
    assert_eq!(d.1, 500);
    assert_eq!(d, e, "switching the barrier changed the run");
}

#[test]
#[ignore = "needs icub-models"]
fn a_killed_controller_process_leaves_its_joints_safe_from_the_first_tick_after_the_timeout() {
    test_support::refs::require_icub_model();
    let server = serve(&[]);
    let net = server.net.clone();
    // The controller in its own process, stepping the clock itself.
    let conf = yarp_conf(&net, "kill");
    let mut ctrl = ChildGuard(
        Command::new(exe())
            .args(["gravity-comp", "--duration", "1000", "--local", "/victim"])
            .env("YARP_CONFIG_HOME", conf.path())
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
    let mut clock = RemoteClock::connect(&net, "/clock/rpc", "/observer/clock").unwrap();
    clock.step_and_wait(49).unwrap();
    leg.wait_for_stamp(last.count + 49, Duration::from_secs(5)).unwrap();
    assert_eq!(leg.control_mode(0).unwrap(), ControlMode::Torque, "49 ms: not yet");
    clock.step_and_wait(2).unwrap();
    leg.wait_for_stamp(last.count + 51, Duration::from_secs(5)).unwrap();
    let mut modes = [ControlMode::Idle; 6];
    leg.control_modes(&mut modes).unwrap();
    assert_eq!(modes, [ControlMode::Position; 6], "safe from the first tick after the timeout");
}

#[test]
#[ignore = "needs icub-models"]
fn a_malformed_command_is_refused_and_the_loop_goes_on() {
    test_support::refs::require_icub_model();
    // The same 0.3 s of gravity compensation with and without a hostile writer on the left
    // leg's command port: refused whole, its commands change nothing, to the bit.
    let clean = malformed_run(false);
    let hostile = malformed_run(true);
    assert_eq!(clean, hostile, "the refused commands changed the run");
}

/// The bits of the base pose and the joint positions after 0.3 s, with `evil` sending
/// malformed and non-finite commands every 50 ticks (then also checks the server's refusal
/// events and that its board still answers).
fn malformed_run(evil: bool) -> Vec<u64> {
    let server = serve(&[]);
    let net = server.net.clone();
    let mut wb = remote(&net, "/ctrl");
    let events = SafetyEvents::connect(&net, "/icubSim", "/test/safety:i").unwrap();
    let bad = yarp_lite::Port::builder("/evil/command:o").network(&net).open_blocking().unwrap();
    if evil {
        bad.connect_to_blocking("/icubSim/left_leg/command:i", yarp_lite::Carrier::Tcp).unwrap();
    }
    let mut c = GravityCompensation::new(GravityCompConfig::default());
    let stats = run_with(&mut c, &mut wb, Timing::Lockstep, 0.3, |k, _, _| {
        if evil && k % 50 == 0 {
            let _ = bad.write(&yarp_lite::Bottle::from_text("([dtqs]) (1.0 nan)").unwrap_or_default());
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
        // The server says so on its safety port, and over RPC the board still answers.
        let ev = events.next(Duration::from_secs(2)).unwrap().expect("a safety event");
        assert!(matches!(&ev, SafetyEvent::Refused { client, .. } if client == "/evil"), "{ev:?}");
        let leg = RemoteControlBoard::connect(&net, RemoteParams::new("/icubSim/left_leg", "/test/left_leg")).unwrap();
        assert_eq!(leg.axes(), 6);
    }
    bits
}

#[test]
#[ignore = "needs icub-models"]
fn in_real_time_a_killed_controller_s_joints_are_safe_one_watchdog_timeout_after_its_last_reference() {
    test_support::refs::require_icub_model();
    let server = serve(&[("clock = \"lockstep\"", "clock = \"realtime\"")]);
    let net = server.net.clone();
    let events = SafetyEvents::connect(&net, "/icubSim", "/observer/safety:i").unwrap();
    let conf = yarp_conf(&net, "kill-rt");
    // The controller at 1 kHz against the wall clock, in its own process.
    let mut ctrl = ChildGuard(
        Command::new(exe())
            .args(["gravity-comp", "--duration", "1000", "--local", "/victim", "--realtime", "0.001"])
            .env("YARP_CONFIG_HOME", conf.path())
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
    while events.next(Duration::ZERO).unwrap().is_some() {}
    let killed = Instant::now();
    let _ = ctrl.0.kill();
    let _ = ctrl.0.wait();
    // The trip event of the victim's board, within a generous liveness bound.
    let want = |e: &SafetyEvent| matches!(e, SafetyEvent::Watchdog { client, .. } if client == "/victim/all_joints");
    let event =
        events.wait_for(Duration::from_secs(5), want).unwrap().expect("a watchdog event within 5 s of the kill");
    let seen = killed.elapsed();
    let SafetyEvent::Watchdog { time: tripped, last, .. } = event else { unreachable!() };
    let robot_delay = tripped - last;
    eprintln!(
        "trip {:.1} ms of robot time after the last reference; event {:.1} ms of wall time after the kill",
        robot_delay * 1e3,
        seen.as_secs_f64() * 1e3
    );
    // The first tick past the 50 ms timeout (1 ms ticks).
    assert!(robot_delay > 0.050 && robot_delay < 0.0515, "{robot_delay}");
    // Not before the timeout could have elapsed (the kill came at most a tick or so after the
    // last reference). How soon after it is the machine's speed: not asserted.
    assert!(seen > Duration::from_millis(45), "{seen:?}");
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
#[ignore = "needs icub-models"]
fn a_scenario_runs_against_a_served_robot_reset_before_each_run() {
    test_support::refs::require_icub_model();
    use wbc::experiments::scenarios::{run_scenario, Ctx, Remote, Variant};
    let server = serve(&[]);
    let out = TempDir::new("wbc-test-remote-scenario");
    let remote = Remote {
        net: server.net.clone(),
        robot: "/icubSim".into(),
        local: "/wbc".into(),
        runs: Default::default(),
        telemetry: None,
        pace: false,
    };
    let ctx = Ctx {
        variant: Variant::ModelError,
        out: out.path(),
        base: None,
        seed: None,
        remote: Some(&remote),
        quick: false,
    };
    // Twice: the second run starts from the reset robot, not from where the first left it
    // (on one foot, the right leg up).
    let runs = [run_scenario("one-foot", &ctx).unwrap(), run_scenario("one-foot", &ctx).unwrap()];
    assert_eq!(runs[0].numbers, runs[1].numbers, "lockstep from the same reset state: the same run");
    for r in runs {
        eprintln!("{:?}", r.numbers);
        // Our switch holds its claims over the network too (the thesis's method, read
        // literally, falls in the transfer here as in-process: scenarios.rs decides that).
        let ours: Vec<bool> = r.claims.iter().filter(|c| c.thesis.ends_with("(ours)")).map(|c| c.holds).collect();
        assert_eq!(ours, [true, true], "{r:?}");
        assert_eq!(r.number("upright"), 1.0, "{r:?}");
        let rms = r.number("com_rms");
        assert!(rms < 2.0 * REMOTE_ONE_FOOT_COM_RMS, "{rms}");
        // The controller's own logs name the robot it ran on.
        assert!(!r.outputs.is_empty(), "{r:?}");
    }
}

/// The robot-interface process killed under a running controller: the run ends with an
/// error: at the next tick in lockstep (the balancer), and within the sensors' staleness
/// limit in real time against a real-time server (gravity compensation). No hang on a dead
/// socket, no control on stale state; the runner stops the controller. The robot's own watchdog is the tests above.
#[test]
#[ignore = "needs icub-models"]
fn a_lost_robot_stops_the_controller_with_an_error() {
    test_support::refs::require_icub_model();
    for (tag, realtime) in [("lost-lockstep", false), ("lost-realtime", true)] {
        let server = if realtime { serve(&[("clock = \"lockstep\"", "clock = \"realtime\"")]) } else { serve(&[]) };
        let net = server.net.clone();
        let (tx, rx) = std::sync::mpsc::channel();
        let local = format!("/{tag}");
        std::thread::spawn(move || {
            let mut server = Some(server);
            let mut wb = if realtime {
                let model = wbi::icub::load_model(None, None, false).unwrap();
                devices::whole_body::remote_icub(&net, model, "/icubSim", &local, None, WholeBodyConfig::default())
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
            let r = run_with(c, &mut wb, timing, 30.0, |_, t, _| {
                if killed_at.is_some() {
                    ticks_after += 1;
                } else if t.0 >= 0.3 {
                    // Killed, as a crash would: no SIGTERM, no port unregistered.
                    if let Some(mut s) = server.take() {
                        let _ = s.process.0.kill();
                    }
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

/// Where the full robot's left wrist pitch starts (rad).
const WRIST: f64 = 0.3;

/// `wbc serve` with icub-sim-full.toml (the head part, arms to the wrist) on a private name
/// server, its left wrist pitch at [`WRIST`].
fn serve_full() -> ServedRobot {
    let edit = |text: String| {
        let ns = text.lines().find(|l| l.starts_with("name_server = ")).expect("the name server's line").to_string();
        let text = robot_interface::ICUB_SIM_FULL_TOML.replacen("[network]", &format!("[network]\n{ns}"), 1);
        // A wrist held away from 0, for the reduced model to lock where it is.
        let start = "params = { start_mode = \"position\",";
        assert!(text.contains(start));
        text.replacen(start, &format!("{start} initial_positions = {{ l_wrist_pitch = {WRIST} }},"), 1)
    };
    ServedRobot::start(exe(), edit, Stdio::null()).unwrap()
}

#[test]
#[ignore = "needs icub-models"]
fn the_full_robot_serves_its_head_and_wrists_in_position_and_balances_on_the_thesis_s_joints() {
    test_support::refs::require_icub_model();
    let server = serve_full();
    let net = &server.net;
    let connect = |part: &str| {
        RemoteControlBoard::connect(net, RemoteParams::new(&format!("/icubSim/{part}"), &format!("/check/{part}")))
            .unwrap()
    };
    let mut head = connect("head");
    let mut arm = connect("left_arm");
    assert_eq!(head.axes(), 3);
    assert_eq!(arm.axes(), 7);
    assert_eq!(arm.axis_name(4).unwrap(), "l_wrist_prosup");
    let mut modes = vec![ControlMode::Idle; 7];
    arm.control_modes(&mut modes).unwrap();
    assert_eq!(modes[4..], [ControlMode::Position; 3], "the wrists hold their position");
    // Position-controlled only, as iCub's: torque mode is refused with the reason.
    let e = head.set_control_mode(2, ControlMode::Torque).unwrap_err().to_string();
    assert!(e.contains("position-controlled only"), "{e}");
    let e = arm.set_control_mode(5, ControlMode::Torque).unwrap_err().to_string();
    assert!(e.contains("position-controlled only"), "{e}");
    // A controller's reduced model locks the neck and wrists where they are measured: its left
    // hand is posed as the 32-joint model poses it with that wrist angle (and not as a model
    // locked at 0 would).
    let others =
        devices::whole_body::measured_other_joints(net, "/icubSim", "/check/locks", &wbi::icub::THESIS_JOINTS).unwrap();
    assert_eq!(others.len(), 9, "{others:?}");
    let wrist = others.iter().find(|(n, _)| n == "l_wrist_pitch").unwrap().1;
    assert!((wrist - WRIST).abs() <= std::f64::consts::PI / 4096.0, "{wrist} (the encoder's counts round it)");
    let hand = |model: &wbi::Model, q: &[(&str, f64)]| {
        let mut data = wbi::Data::new(model);
        let mut st = wbi::dynamics::State::zeros(model);
        for (name, x) in q {
            st.joint_pos[model.joint(name).unwrap()] = *x;
        }
        wbi::dynamics::forward_kinematics(model, &mut data, &st).unwrap();
        let pose = wbi::dynamics::frame_pose(model, &data, model.frame("l_hand").unwrap()).unwrap();
        nalgebra::DVector::from_iterator(12, pose.pos.iter().chain(pose.rot.iter()).copied())
    };
    let all = sim_device::config::all_icub_joints().join(",");
    let full = wbi::icub::load_model(None, Some(&all), false).unwrap();
    let locked: Vec<(&str, f64)> = others.iter().map(|(n, q)| (n.as_str(), *q)).collect();
    let reduced = wbi::icub::load_model_locked(None, None, false, &locked).unwrap();
    let at_zero = wbi::icub::load_model(None, None, false).unwrap();
    let truth = hand(&full, &locked);
    assert!((hand(&reduced, &[]) - &truth).norm() < 1e-12, "{} vs {truth}", hand(&reduced, &[]));
    assert!((hand(&at_zero, &[]) - &truth).norm() > 0.01, "the wrist's angle moves the hand");
    // The neck moves where it is told (its encoder says so).
    let mut clock = RemoteClock::connect(net, "/clock/rpc", "/check/clock").unwrap();
    use devices::interfaces::{Encoders, PositionControl};
    head.position_move(2, 0.35).unwrap();
    clock.step_and_wait(2000).unwrap();
    std::thread::sleep(Duration::from_millis(100));
    let mut q = vec![0.0f64; 3];
    Encoders::encoders(&head, &mut q).unwrap();
    assert!((q[2] - 0.35).abs() < 0.01, "neck yaw at {} rad, sent to 0.35", q[2]);

    // The thesis's balancing on the 23 joints (`all_joints`), the neck and wrists held by
    // their firmware: its claims hold as on the default robot.
    use wbc::experiments::scenarios::{run_scenario, Ctx, Remote, Variant};
    let out = TempDir::new("wbc-test-full-robot");
    let remote = Remote {
        net: net.clone(),
        robot: "/icubSim".into(),
        local: "/wbc".into(),
        runs: Default::default(),
        telemetry: None,
        pace: false,
    };
    let ctx = Ctx {
        variant: Variant::ModelError,
        out: out.path(),
        base: None,
        seed: None,
        remote: Some(&remote),
        quick: false,
    };
    let r = run_scenario("two-feet-sinusoid", &ctx).unwrap();
    eprintln!("{:?}", r.numbers);
    assert!(r.claims.iter().all(|c| c.holds), "{r:?}");
    // Through the run the wrists stayed where they were held (within a degree).
    std::thread::sleep(Duration::from_millis(100));
    let mut qa = vec![0.0f64; 7];
    Encoders::encoders(&arm, &mut qa).unwrap();
    let held =
        ["l_wrist_prosup", "l_wrist_pitch", "l_wrist_yaw"].map(|n| others.iter().find(|(m, _)| m == n).unwrap().1);
    assert!(
        qa[4..].iter().zip(held).all(|(x, h)| (x - h).abs() < 0.0175),
        "wrists at {:?} rad, held at {held:?}",
        &qa[4..]
    );
}
