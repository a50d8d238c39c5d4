//! `wbc view`'s server without a browser, against a fake robot served in this process: each
//! page gets the hello and then state frames at most 60 a second, the newest state of the
//! robot; garbage from one page closes that page only.

use std::time::{Duration, Instant};

use devices::fake::{FakeMotionControl, FakeParams};
use devices::nws::{ClockMode, Host, HostConfig, PartSpec, SafetyConfig};
use tungstenite::Message;
use wbc::view::frame::decode_state;
use wbc::view::{start, ViewConfig};

fn page(url: &str) -> tungstenite::WebSocket<tungstenite::stream::MaybeTlsStream<std::net::TcpStream>> {
    let (mut ws, _) = tungstenite::connect(url).expect("a WebSocket");
    if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_mut() {
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    }
    ws
}

#[test]
fn pages_get_the_newest_state_at_most_60_times_a_second_and_garbage_closes_only_its_page() {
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
    // At the wall clock's pace: a second of wall time is about a second of robot time.
    let t0 = Instant::now();
    let a = next(&mut p).time;
    while t0.elapsed() < Duration::from_secs(1) {
        next(&mut p);
    }
    let b = next(&mut p).time;
    assert!((b - a - t0.elapsed().as_secs_f64()).abs() < 0.25, "{} s of robot time in {:?}", b - a, t0.elapsed());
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
