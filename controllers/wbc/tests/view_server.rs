//! `wbc view`'s server without a browser, against a fake robot served in this process: each
//! page gets the hello and then state frames at most 60 a second, the newest state of the
//! robot; garbage from one page closes that page only.

use std::time::{Duration, Instant};

use devices::fake::{FakeMotionControl, FakeParams};
use devices::nws::{ClockMode, Host, HostConfig, PartSpec, SafetyConfig};
use tungstenite::Message;
use wbc::view::frame::decode_state;
use wbc::view::{start, ViewConfig};

/// One test at a time: each runs a simulated robot, and one measures the demo's pace against
/// the wall clock, which two robots on two cores would not keep.
static ONE_ROBOT: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_robot() -> std::sync::MutexGuard<'static, ()> {
    ONE_ROBOT.lock().unwrap_or_else(|p| p.into_inner())
}

fn page(url: &str) -> tungstenite::WebSocket<tungstenite::stream::MaybeTlsStream<std::net::TcpStream>> {
    let (mut ws, _) = tungstenite::connect(url).expect("a WebSocket");
    if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_mut() {
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    }
    ws
}

#[test]
fn pages_get_the_newest_state_at_most_60_times_a_second_and_garbage_closes_only_its_page() {
    let _one = one_robot();
    let ns = yarp_lite::name::NameServer::start_blocking("127.0.0.1:0".parse().unwrap(), None).unwrap();
    let net = devices::nwc::Network::with_name_server(ns.addr());
    let axes: Vec<String> = ["l_shoulder_pitch", "l_shoulder_roll", "l_elbow"].iter().map(|s| s.to_string()).collect();
    let dev = FakeMotionControl::new(FakeParams { axes: axes.clone(), ..Default::default() }).unwrap();
    let cfg = HostConfig {
        realtime: devices::realtime::RealtimeOptions::none(),
        robot: "robot".into(),
        parts: vec![PartSpec { name: "left_arm".into(), axes: axes.clone() }],
        clock: ClockMode::Realtime,
        clock_port: "/clock".into(),
        period: 0.001,
        republish: 0.01,
        safety: SafetyConfig::default(),
        sensors: vec![],
    };
    let _host = Host::start(&net, Box::new(dev), cfg).unwrap();
    let urdf = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../wbi/tests/data/small.urdf");
    let vcfg = ViewConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        robot: "/robot".into(),
        local: "/view".into(),
        urdf: Some(urdf),
        ..Default::default()
    };
    let view = start(&net, &vcfg).unwrap();
    let url = format!("ws://{}/ws", view.addr());
    let mut a = page(&url);
    let mut b = page(&url);
    for p in [&mut a, &mut b] {
        let Message::Text(hello) = p.read().unwrap() else { panic!("the hello first") };
        let hello: serde_json::Value = serde_json::from_str(&hello).unwrap();
        assert_eq!(hello["joints"], serde_json::json!(axes));
        assert_eq!(hello["parts"], serde_json::json!(["left_arm"]));
    }
    // Frames of the 3 joints, at most 60 a second.
    let t0 = Instant::now();
    let mut n = 0;
    while t0.elapsed() < Duration::from_secs(1) {
        let Message::Binary(f) = b.read().unwrap() else { continue };
        let s = decode_state(&f).unwrap();
        assert_eq!(s.joints.len(), 3);
        assert!(!s.lost);
        n += 1;
    }
    assert!((30..=62).contains(&n), "{n} frames in a second");
    // Garbage from page a: a is closed, b goes on.
    a.send(Message::Text("garbage".into())).unwrap();
    let t0 = Instant::now();
    let closed = loop {
        match a.read() {
            Ok(Message::Close(_)) | Err(_) => break true,
            Ok(_) if t0.elapsed() > Duration::from_secs(3) => break false,
            Ok(_) => {}
        }
    };
    assert!(closed, "the page that sent garbage is disconnected");
    let t0 = Instant::now();
    let mut more = 0;
    while t0.elapsed() < Duration::from_millis(500) {
        if let Message::Binary(_) = b.read().unwrap() {
            more += 1;
        }
    }
    assert!(more >= 10, "the other page goes on: {more} frames in 0.5 s");
    std::thread::sleep(Duration::from_millis(100));
    assert_eq!(view.pages(), 1);
    // The page's files are served; what is not a mesh under the model's directory is not.
    let get = |path: &str| {
        use std::io::{Read, Write};
        let mut s = std::net::TcpStream::connect(view.addr()).unwrap();
        write!(s, "GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n").unwrap();
        let mut r = String::new();
        let _ = s.read_to_string(&mut r);
        r.lines().next().unwrap_or_default().to_string()
    };
    assert!(get("/").contains("200"));
    assert!(get("/vendor/three/build/three.module.js").contains("200"));
    assert!(get("/robot.urdf").contains("200"));
    assert!(get("/pkg/iCub/../../etc/passwd").contains("40"), "{}", get("/pkg/iCub/../../etc/passwd"));
}

#[test]
#[ignore = "needs icub-models"]
fn the_demo_with_view_waits_for_a_page_runs_at_the_wall_clock_s_pace_and_stays_shown() {
    let _one = one_robot();
    use std::io::BufRead;
    test_support::refs::require_icub_model();
    let out = test_support::process::TempDir::new("wbc-demo-view");
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_wbc"))
        .args(["demo", "--view", "127.0.0.1:0", "--duration", "2", "--no-baseline", "--out"])
        .arg(out.path())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut child = test_support::process::ChildGuard(child);
    let (tx, rx) = std::sync::mpsc::channel();
    let stdout = child.0.stdout.take().unwrap();
    std::thread::spawn(move || {
        for l in std::io::BufReader::new(stdout).lines().map_while(Result::ok) {
            let _ = tx.send(l);
        }
    });
    let line = |what: &str| loop {
        let l = rx.recv_timeout(Duration::from_secs(120)).unwrap_or_else(|_| panic!("the demo never printed {what}"));
        if l.contains(what) {
            return l;
        }
    };
    let url = line("wbc view: http://");
    let addr = url.split("http://").nth(1).unwrap().split('/').next().unwrap().to_string();
    // The run waits for a page: none has connected, so the robot's time stays at 0.
    std::thread::sleep(Duration::from_millis(500));
    let mut p = page(&format!("ws://{addr}/ws"));
    let Message::Text(hello) = p.read().unwrap() else { panic!("the hello first") };
    assert!(hello.contains("ground truth"), "{hello}");
    let next = |p: &mut tungstenite::WebSocket<_>| loop {
        if let Message::Binary(f) = p.read().unwrap() {
            return decode_state(&f).unwrap();
        }
    };
    let first = next(&mut p);
    assert!(first.time < 0.3, "the run started with the page: t = {}", first.time);
    let z = first.base.expect("the base pose")[2];
    assert!(z > 0.5 && z < 0.7, "standing: root at {z} m");
    // At the wall clock's pace once it runs (the run connects its controller after the page
    // came, a quarter of a second here): a second of wall time is about a second of robot
    // time.
    let mut a = next(&mut p).time;
    while a == first.time {
        a = next(&mut p).time;
    }
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(1) {
        next(&mut p);
    }
    let b = next(&mut p).time;
    let lag = b - a - t0.elapsed().as_secs_f64();
    eprintln!("demo --view: {:.3} s of robot time in {:?} of wall time", b - a, t0.elapsed());
    // Measured: −2 to +12 ms; each end's frame may be up to a frame period (17 ms) old.
    assert!(lag.abs() < 0.05, "{} s of robot time in {:?}", b - a, t0.elapsed());
    // After the run the robot stays shown, its time stopped at the end (frames already in
    // our socket's buffer are read through first).
    line("goes on showing the robot");
    let newest = |p: &mut tungstenite::WebSocket<_>| {
        let t0 = Instant::now();
        let mut last = next(p);
        while t0.elapsed() < Duration::from_millis(300) {
            last = next(p);
        }
        last.time
    };
    let end = newest(&mut p);
    assert!((end - 2.0).abs() < 0.05, "the run's end: {end}");
    assert_eq!(newest(&mut p), end);
    // Ctrl-C (SIGTERM) ends it.
    // SAFETY: signals our own child, which has not been reaped.
    unsafe {
        libc::kill(child.0.id() as i32, libc::SIGTERM);
    }
    let st = child.0.wait().unwrap();
    assert!(st.success(), "{st}");
}

/// A private name server, and `icub-sim.toml` (with `edit` applied) configured to use it.
fn icub_sim_config(
    edit: impl Fn(&str) -> String,
) -> (yarp_lite::name::NameServer, devices::nwc::Network, robot_interface::InterfaceConfig) {
    let ns = yarp_lite::name::NameServer::start_blocking("127.0.0.1:0".parse().unwrap(), None).unwrap();
    let net = devices::nwc::Network::with_name_server(ns.addr());
    let text = edit(robot_interface::ICUB_SIM_TOML).replacen(
        "[network]",
        &format!("[network]\nname_server = \"{}\"", ns.addr()),
        1,
    );
    (ns, net, robot_interface::InterfaceConfig::parse(&text).unwrap())
}

/// The next state frame a page reads (within the socket's 5 s timeout).
fn next_state(
    p: &mut tungstenite::WebSocket<tungstenite::stream::MaybeTlsStream<std::net::TcpStream>>,
) -> wbc::view::frame::DecodedState {
    loop {
        if let Message::Binary(f) = p.read().expect("a frame") {
            return decode_state(&f).expect("a state frame");
        }
    }
}

/// Reads frames until one satisfies `want`, or fails after `within` saying `what`.
fn until(
    p: &mut tungstenite::WebSocket<tungstenite::stream::MaybeTlsStream<std::net::TcpStream>>,
    within: Duration,
    what: &str,
    want: impl Fn(&wbc::view::frame::DecodedState) -> bool,
) -> (wbc::view::frame::DecodedState, Duration) {
    let t0 = Instant::now();
    loop {
        let f = next_state(p);
        if want(&f) {
            return (f, t0.elapsed());
        }
        assert!(t0.elapsed() < within, "{what} within {within:?}: last frame lost={} t={}", f.lost, f.time);
    }
}

#[test]
#[ignore = "needs icub-models"]
fn a_robot_that_goes_away_shows_as_lost_and_comes_back_when_it_returns() {
    let _one = one_robot();
    test_support::refs::require_icub_model();
    let (_ns, net, cfg) = icub_sim_config(str::to_string);
    let robot = robot_interface::start(&cfg).unwrap();
    let mut clock = devices::nwc::RemoteClock::connect(&net, "/clock/rpc", "/test/clock").unwrap();
    clock.step_and_wait(300).unwrap();
    let view = start(&net, &ViewConfig { bind: "127.0.0.1:0".parse().unwrap(), ..Default::default() }).unwrap();
    let mut p = page(&format!("ws://{}/ws", view.addr()));
    let Message::Text(_) = p.read().unwrap() else { panic!("the hello first") };
    let has = |f: &wbc::view::frame::DecodedState, tag: u8| f.section(tag).is_some();
    let (live, _) = until(&mut p, Duration::from_secs(5), "a live frame", |f| {
        !f.lost && f.base.is_some() && has(f, wbc::view::frame::tag::STATUS)
    });
    assert!((live.time - 0.3).abs() < 1e-9, "{}", live.time);
    // The robot goes away: its frames say lost, its status and base pose are gone.
    drop(clock);
    robot.stop().unwrap();
    let (gone, after) = until(&mut p, Duration::from_secs(5), "lost", |f| f.lost);
    eprintln!("view: the robot shown lost {after:?} after it stopped");
    let (gone, _) = if has(&gone, wbc::view::frame::tag::STATUS) {
        until(&mut p, Duration::from_secs(5), "the status gone", |f| !has(f, wbc::view::frame::tag::STATUS))
    } else {
        (gone, Duration::ZERO)
    };
    assert!(gone.lost && gone.base.is_none(), "lost, and no base pose");
    // It returns (a new process would serve the same ports): shown again, from its new start.
    let robot = robot_interface::start(&cfg).unwrap();
    let mut clock = devices::nwc::RemoteClock::connect(&net, "/clock/rpc", "/test/clock2").unwrap();
    clock.step_and_wait(100).unwrap();
    let (back, after) = until(&mut p, Duration::from_secs(10), "back", |f| {
        !f.lost && f.base.is_some() && has(f, wbc::view::frame::tag::STATUS)
    });
    eprintln!("view: the robot shown again {after:?} after it returned");
    assert!((back.time - 0.1).abs() < 1e-9, "the returned robot's own time: {}", back.time);
    let feet = back.section(wbc::view::frame::tag::FEET).unwrap();
    assert_eq!(feet[0] & 1, 1, "its feet's F/T read again");
    drop(clock);
    robot.stop().unwrap();
}

#[test]
#[ignore = "needs icub-models"]
fn a_robot_without_ground_truth_is_drawn_at_the_wbi_s_estimate_labelled_as_such() {
    let _one = one_robot();
    test_support::refs::require_icub_model();
    // The simulated iCub without its base-state port: as a real robot, no ground truth.
    let truth_port = "[[device.serve.sensors]]\nkind = \"base_state\"\nname = \"/icubSim/floating_base/state:o\"\nbase_link = \"root_link\"\n";
    assert!(robot_interface::ICUB_SIM_TOML.contains(truth_port));
    let (_ns, net, cfg) = icub_sim_config(|t| t.replacen(truth_port, "", 1));
    let robot = robot_interface::start(&cfg).unwrap();
    let mut clock = devices::nwc::RemoteClock::connect(&net, "/clock/rpc", "/test/clock").unwrap();
    clock.step_and_wait(1000).unwrap();
    let view = start(&net, &ViewConfig { bind: "127.0.0.1:0".parse().unwrap(), ..Default::default() }).unwrap();
    let mut p = page(&format!("ws://{}/ws", view.addr()));
    let Message::Text(hello) = p.read().unwrap() else { panic!("the hello first") };
    let hello: serde_json::Value = serde_json::from_str(&hello).unwrap();
    let base = hello["base"].as_str().unwrap();
    assert!(base.contains("estimate") && !base.contains("ground truth"), "{hello}");
    assert!(hello["missing"][0].as_str().unwrap().starts_with("/icubSim/floating_base/state:o"), "{hello}");
    let (f, _) = until(&mut p, Duration::from_secs(5), "an estimated base", |f| f.base.is_some());
    assert!(f.base_estimated && !f.lost, "flagged as estimated");
    // Against the simulator's truth, read in-process: the estimate's world is the left sole at
    // the start, so the root must be where the truth has it seen from the left sole.
    let (root, sole) = robot.hosts().next().unwrap().1.with_device(|d| {
        let sim = d.as_any_mut().downcast_mut::<sim_device::SimRobot>().unwrap();
        (sim.state().base, sim.frame_pose("l_sole").unwrap())
    });
    let want = sole.inverse().compose(&root);
    let b = f.base.unwrap().map(f64::from);
    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(b[6], b[3], b[4], b[5]));
    let dp = (nalgebra::Vector3::new(b[0], b[1], b[2]) - want.pos).norm();
    let dr = q.angle_to(&nalgebra::UnitQuaternion::from_matrix(&want.rot));
    eprintln!("view: the estimated root is {:.2} mm and {:.4} rad from the truth", dp * 1e3, dr);
    // Measured: 0.41 mm and 0.0009 rad (the leg kinematics through the encoders).
    assert!(dp < 0.9e-3 && dr < 2e-3, "estimate {b:?} against {want:?}");
    drop(clock);
    robot.stop().unwrap();
}

#[test]
#[ignore = "needs icub-models and real YARP 3.5"]
fn a_robot_served_by_real_yarp_shows_what_its_standard_ports_carry_and_says_what_is_missing() {
    let _one = one_robot();
    test_support::refs::require_icub_model();
    let bin = test_support::refs::require_real_yarp(&["yarpdev"]);
    let ns = yarp_lite::name::NameServer::start_blocking("127.0.0.1:0".parse().unwrap(), None).unwrap();
    let net = devices::nwc::Network::with_name_server(ns.addr());
    let yarp = test_support::yarp_tools::YarpTools::new(bin, ns.addr(), "view-fake");
    // A left arm of YARP's own fake board, under a robot prefix of its own.
    let ini = yarp.config_home().join("fakebot.ini");
    std::fs::write(
        &ini,
        "device controlBoard_nws_yarp\nsubdevice fakeMotionControl\nname /fakebot/left_arm\nperiod 0.01\n\
         [GENERAL]\nJoints 4\nAxisName \"l_shoulder_pitch\" \"l_shoulder_roll\" \"l_shoulder_yaw\" \"l_elbow\"\n",
    )
    .unwrap();
    let dev = yarp.command("yarpdev", &["--from", ini.to_str().unwrap()]);
    let mut dev = dev;
    let _dev = test_support::process::ChildGuard(
        dev.stdout(std::process::Stdio::null()).stderr(std::process::Stdio::null()).spawn().unwrap(),
    );
    yarp.wait_registered("/fakebot/left_arm/rpc:i", Duration::from_secs(30));
    yarp.wait_registered("/fakebot/left_arm/stateExt:o", Duration::from_secs(30));
    let cfg = ViewConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        robot: "/fakebot".into(),
        local: "/fv".into(),
        ..Default::default()
    };
    let view = start(&net, &cfg).unwrap();
    let mut p = page(&format!("ws://{}/ws", view.addr()));
    let Message::Text(hello) = p.read().unwrap() else { panic!("the hello first") };
    let hello: serde_json::Value = serde_json::from_str(&hello).unwrap();
    assert_eq!(hello["parts"], serde_json::json!(["left_arm"]));
    assert_eq!(
        hello["joints"],
        serde_json::json!(["l_shoulder_pitch", "l_shoulder_roll", "l_shoulder_yaw", "l_elbow"])
    );
    // What it does not publish, each named.
    let missing: Vec<String> =
        hello["missing"].as_array().unwrap().iter().map(|m| m.as_str().unwrap().to_string()).collect();
    eprintln!("view of real YARP's fake board: missing {missing:#?}; base: {}", hello["base"]);
    for want in [
        "/fakebot/left_foot/measures:o",
        "/fakebot/right_foot/measures:o",
        "/fakebot/status:o",
        "/fakebot/applyExternalWrench/applied:o",
        "/fakebot/safety:o",
        "/fakebot/floating_base/state:o",
    ] {
        assert!(missing.iter().any(|m| m.starts_with(want)), "{want} listed as missing: {missing:?}");
    }
    assert!(hello["base"].as_str().unwrap().contains("not estimable"), "{}", hello["base"]);
    // Its joints, as its stateExt:o carries them: a move of the elbow arrives.
    let (f, _) = until(&mut p, Duration::from_secs(5), "a live frame", |f| !f.lost);
    assert!(f.base.is_none() && f.section(wbc::view::frame::tag::STATUS).is_none());
    let mut arm = devices::nwc::RemoteControlBoard::connect(
        &net,
        devices::nwc::RemoteParams::new("/fakebot/left_arm", "/test/left_arm"),
    )
    .unwrap();
    devices::interfaces::PositionControl::position_move(&mut arm, 3, 0.5).unwrap();
    until(&mut p, Duration::from_secs(5), "the elbow moved", |f| (f.joints[3] - 0.5).abs() < 1e-6);
}

#[test]
#[ignore = "needs icub-models"]
fn a_scenario_with_view_shows_its_runs_their_telemetry_and_their_pushes() {
    use std::io::BufRead;
    let _one = one_robot();
    test_support::refs::require_icub_model();
    let out = test_support::process::TempDir::new("wbc-scenario-view");
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_wbc"))
        .args(["scenario", "push-recovery", "--quick", "--view", "127.0.0.1:0", "--out"])
        .arg(out.path())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut child = test_support::process::ChildGuard(child);
    let stdout = std::io::BufReader::new(child.0.stdout.take().unwrap());
    let url = stdout
        .lines()
        .map_while(Result::ok)
        .find(|l| l.contains("wbc view: http://"))
        .expect("the scenario prints the view's address");
    let addr = url.split("http://").nth(1).unwrap().split('/').next().unwrap().to_string();
    let mut p = page(&format!("ws://{addr}/ws"));
    let Message::Text(_) = p.read().unwrap() else { panic!("the hello first") };
    use wbc::view::frame::tag;
    // The first run's telemetry, then its push (20 N forward at 1 s, for 0.1 s), drawn while
    // it acts.
    let (f, _) = until(&mut p, Duration::from_secs(30), "telemetry", |f| f.section(tag::TELEMETRY).is_some());
    let tm = f.section_f32s(tag::TELEMETRY).unwrap();
    assert!(tm.iter().all(|x| x.is_finite()) && (tm[3] - tm[0]).abs() < 0.02, "the CoM near its reference: {tm:?}");
    let (f, _) = until(&mut p, Duration::from_secs(30), "the push", |f| f.section(tag::PUSH).is_some());
    let push = f.section_f32s(tag::PUSH).unwrap();
    eprintln!("scenario --view: push at t = {:.3} s: {push:?}", f.time);
    assert!(f.time >= 1.0 - 1e-6 && f.time < 1.1 + 0.02, "while it acts: t = {}", f.time);
    assert_eq!(&push[3..], &[-20.0, 0.0, 0.0], "forward (iCub's x points backwards)");
    let (f, _) = until(&mut p, Duration::from_secs(5), "the push over", |f| f.time > 1.12);
    assert!(f.section(tag::PUSH).is_none(), "not drawn once it has ended");
}
