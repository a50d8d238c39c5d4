//! YARP's `IPidControl` on the served simulated iCub (on its pole), typed as at `yarp rpc`:
//! the position loop's output and error obey its gains (`out = kp·err + offset` at rest, a
//! closed form read from the gains it reports), an offset moves the held error by
//! `offset / kp`, an error limit caps the output at `kp·lim`, a disabled loop lets the joint
//! sag and an enabled one holds it again, PID references are ordinary references
//! (saturated), the torque loop reports its friction compensation as its stiction, and the
//! fields the firmware lacks are refused with a reason. The WBI-side client
//! (`RemoteControlBoard`'s `PidControl`) reads back what it sets.

use devices::interfaces::{PidControl, PidKind};
use devices::nwc::{RemoteControlBoard, RemoteParams};
use devices::nws::{ClockMode, Host, HostConfig, PartSpec, SafetyConfig};
use sim_device::{SimConfig, SimRobot};
use yarp_lite::name::NameServer;
use yarp_lite::{Bottle, Network, RpcClient, Value};

fn served() -> (NameServer, Network, Host) {
    let ns = yarp_lite::runtime::handle().block_on(NameServer::start("127.0.0.1:0".parse().unwrap(), None)).unwrap();
    let net = Network::with_name_server(ns.addr());
    let cfg = SimConfig { fixed_base: true, start_mode: sim_device::config::StartMode::Position, ..Default::default() };
    let sim = SimRobot::new(cfg).unwrap();
    let host = HostConfig {
        realtime: devices::realtime::RealtimeOptions::none(),
        robot: "icubSim".into(),
        parts: vec![PartSpec {
            name: "left_arm".into(),
            axes: ["l_shoulder_pitch", "l_shoulder_roll", "l_shoulder_yaw", "l_elbow"]
                .iter()
                .map(|s| s.to_string())
                .collect(),
        }],
        clock: ClockMode::Lockstep,
        clock_port: "/clock".into(),
        period: 0.001,
        republish: 0.01,
        safety: SafetyConfig::default(),
        sensors: vec![],
    };
    let h = Host::start(&net, Box::new(sim), host).unwrap();
    (ns, net, h)
}

fn call(c: &mut RpcClient, text: &str) -> Bottle {
    c.call(&Bottle::from_text(text).unwrap()).unwrap()
}

fn ok(c: &mut RpcClient, text: &str) {
    let r = call(c, text);
    assert_eq!(r.to_text(), "[ok]", "{text}");
}

/// A getter's one number (`[is] [pid] x [tsta] n t [ok]`).
fn number(c: &mut RpcClient, text: &str) -> f64 {
    let r = call(c, text);
    r.get(2).and_then(Value::as_f64).unwrap_or_else(|| panic!("{text}: {r}"))
}

/// A getter's list of numbers.
fn numbers(c: &mut RpcClient, text: &str) -> Vec<f64> {
    let r = call(c, text);
    let l = r.get(2).and_then(Value::as_list).unwrap_or_else(|| panic!("{text}: {r}"));
    l.iter().map(|x| x.as_f64().unwrap()).collect()
}

fn refused(c: &mut RpcClient, text: &str, why: &str) {
    let r = call(c, text).to_text();
    assert!(r.starts_with("[fail]") && r.contains(why), "{text}: {r}");
}

#[test]
#[ignore = "needs icub-models"]
fn the_pid_interface_reports_and_drives_the_firmware_loops() {
    test_support::refs::require_icub_model();
    let (_ns, net, h) = served();
    let mut arm = RpcClient::connect(&net, "/icubSim/left_arm/rpc:i").unwrap();
    h.step_and_wait(1500); // settled: the arm at rest
    let pid = numbers(&mut arm, "get pid pid pos 3");
    assert_eq!(pid.len(), 10);
    let (kp, ki, offset) = (pid[0], pid[2], pid[5]);
    assert!(kp > 0.0 && ki == 0.0 && offset == 0.0, "{pid:?}");
    // Held against gravity, at rest: the output is kp × the error (kd sees no motion).
    let err = number(&mut arm, "get pid err pos 3");
    let out = number(&mut arm, "get pid out pos 3");
    let trq = number(&mut arm, "get torq trq 3");
    assert!(out.abs() > 0.2, "the elbow carries its forearm: {out} N m");
    assert!((out - kp * err).abs() < 1e-3 * out.abs(), "out {out} = kp {kp} × err {err}");
    assert!((out - trq).abs() < 0.05 * out.abs() + 0.02, "the output is the torque the joint gets: {out} vs {trq}");
    // The errors of all joints, and the reference: the reference minus the error is the
    // joint's position, up to the joint encoder's rounding (half of 360°/4096: the firmware
    // closes its loop on the finer motor side).
    let errs = numbers(&mut arm, "get pid errs pos");
    assert!((errs[3] - err).abs() < 1e-9, "{errs:?}");
    let q = number(&mut arm, "get enc 3");
    let r = number(&mut arm, "get pid ref pos 3");
    assert!((r - err - q).abs() <= 0.5 * 360.0 / 4096.0, "ref {r} − err {err} = q {q}");

    // An offset carries part of the load: the held error shrinks by offset / kp.
    let off = 0.5 * out;
    ok(&mut arm, &format!("set pid off pos 3 {off}"));
    h.step_and_wait(500);
    assert_eq!(numbers(&mut arm, "get pid pid pos 3")[5], off);
    let err2 = number(&mut arm, "get pid err pos 3");
    assert!((err2 - (err - off / kp)).abs() < 0.02 * err.abs(), "err {err} → {err2}, expected {}", err - off / kp);
    ok(&mut arm, "set pid off pos 3 0");
    h.step_and_wait(500);

    // An error limit below the held error caps the output at kp·lim: the joint sags until the
    // load it no longer carries rests elsewhere (its end stop), the error past the limit.
    let lim = 0.25 * err.abs();
    ok(&mut arm, &format!("set pid lim pos 3 {lim}"));
    assert_eq!(number(&mut arm, "get pid lim pos 3"), lim);
    h.step_and_wait(1500);
    let out3 = number(&mut arm, "get pid out pos 3");
    let err3 = number(&mut arm, "get pid err pos 3");
    assert!(err3.abs() > 2.0 * lim, "the error grew past the limit: {err3} (limit {lim})");
    assert!((out3.abs() - kp * lim).abs() < 0.02 * kp * lim, "output {out3} capped at kp·lim = {}", kp * lim);
    ok(&mut arm, "set pid lim pos 3 inf");
    h.step_and_wait(1500);
    let err4 = number(&mut arm, "get pid err pos 3");
    assert!((err4 - err).abs() < 0.05 * err.abs(), "back to the held error: {err4} vs {err}");

    // Disabled, the loop outputs nothing and the joint sags; enabled, it holds again.
    let q0 = number(&mut arm, "get enc 3");
    ok(&mut arm, "set pid dis pos 3");
    assert_eq!(number(&mut arm, "get pid ena pos 3"), 0.0);
    h.step_and_wait(300);
    assert_eq!(number(&mut arm, "get pid out pos 3"), 0.0);
    let q1 = number(&mut arm, "get enc 3");
    assert!((q1 - q0).abs() > 1.0, "the elbow sagged with its loop off: {q0} → {q1} deg");
    ok(&mut arm, "set pid ena pos 3");
    ok(&mut arm, "set pid res pos 3");
    assert_eq!(number(&mut arm, "get pid ena pos 3"), 1.0);
    h.step_and_wait(1500);
    let q2 = number(&mut arm, "get enc 3");
    assert!((q2 - q0).abs() < 0.1 * (q1 - q0).abs(), "held again near {q0}: {q2}");

    // A PID reference is an ordinary reference: a position target past the limit saturates.
    let (_, hi) = {
        let r = call(&mut arm, "get llim 3");
        (r.get(2).and_then(Value::as_f64).unwrap(), r.get(3).and_then(Value::as_f64).unwrap())
    };
    ok(&mut arm, &format!("set pid ref pos 3 {}", hi + 30.0));
    assert_eq!(number(&mut arm, "get pos 3"), hi, "saturated to the upper limit");
    ok(&mut arm, &format!("set pos 3 {q0}"));
    h.step_and_wait(1500);

    // The torque loop: its stiction is the friction compensation (the identified k_c); its
    // reference is the torque reference.
    let tpid = numbers(&mut arm, "get pid pid trq 3");
    assert!(tpid[7] > 0.0 && tpid[7] == tpid[8] && tpid[9] == 1.0, "stiction = k_c, kff 1: {tpid:?}");
    let hold = number(&mut arm, "get torq trq 3");
    ok(&mut arm, "set icmd cmod 3 torq");
    ok(&mut arm, &format!("set pid ref trq 3 {hold}"));
    assert_eq!(number(&mut arm, "get torq ref 3"), hold);
    h.step_and_wait(300);
    assert!((number(&mut arm, "get pid ref trq 3") - hold).abs() < 1e-12);
    let terr = number(&mut arm, "get pid err trq 3");
    assert!(terr.abs() < 0.05 * hold.abs() + 0.01, "the torque loop tracks: error {terr} of {hold}");
    let tout = number(&mut arm, "get pid out trq 3");
    assert!((tout - hold).abs() < 0.1 * hold.abs() + 0.05, "its output carries the load: {tout} vs {hold}");
    let mut with = tpid.clone();
    with[7] = 0.3;
    with[8] = 0.3;
    let text = |x: &[f64]| x.iter().map(|v| format!("{v:?}")).collect::<Vec<_>>().join(" ");
    ok(&mut arm, &format!("set pid pid trq 3 ({})", text(&with)));
    assert_eq!(numbers(&mut arm, "get pid pid trq 3")[7], 0.3);
    with[8] = 0.1;
    refused(&mut arm, &format!("set pid pid trq 3 ({})", text(&with)), "symmetric");
    // The position loop has no feed-forward; there is no current loop.
    let mut ff = pid.clone();
    ff[9] = 1.0;
    refused(&mut arm, &format!("set pid pid pos 3 ({})", text(&ff)), "no feed-forward");
    refused(&mut arm, "get pid pid cur 3", "no current loop");
    refused(&mut arm, "set pid lim pos 3 -1", "must be positive");

    // The WBI's client reads back what it sets, error limit included (in SI units).
    let mut board =
        RemoteControlBoard::connect(&net, RemoteParams::new("/icubSim/left_arm", "/client/left_arm")).unwrap();
    let mut p = board.pid(PidKind::Position, 2).unwrap();
    p.offset = 0.1;
    p.error_limit = 0.2;
    p.kp *= 1.5;
    board.set_pid(PidKind::Position, 2, p).unwrap();
    let back = board.pid(PidKind::Position, 2).unwrap();
    assert!((back.kp - p.kp).abs() < 1e-9 * p.kp && back.offset == 0.1, "{back:?} vs {p:?}");
    assert!((back.error_limit - 0.2).abs() < 1e-12, "{back:?}");
    let st = board.pid_state(PidKind::Position, 2).unwrap();
    assert!(st.enabled && st.output != 0.0, "{st:?}");
    board.set_pid_enabled(PidKind::Position, 2, false).unwrap();
    assert!(!board.pid_state(PidKind::Position, 2).unwrap().enabled);
}
