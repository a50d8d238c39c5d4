//! yarprobotinterface XML robot files: `icub-sim.xml` serves what `icub-sim.toml` serves, and
//! what the reader does not know is an error naming the file, the line and the element.

use std::path::{Path, PathBuf};

use robot_interface::{start, InterfaceConfig};

fn here(f: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(f)
}

/// What a configuration serves: its ports, its parts with their axes, its sensors.
type Served = (Vec<String>, Vec<(String, Vec<String>)>, String);

/// What a configuration serves, started on a name server of its own.
fn served(cfg: &InterfaceConfig) -> Served {
    let mut cfg = cfg.clone();
    cfg.network.name_server = Some("127.0.0.1:0".parse().unwrap());
    cfg.network.serve_name_server = true;
    let running = start(&cfg).unwrap();
    let mut ports: Vec<String> = running.ports().into_iter().flat_map(|(_, p)| p).collect();
    ports.sort();
    running.stop().unwrap();
    let serve = cfg.devices[0].serve.as_ref().expect("served");
    let parts = serve.parts.iter().map(|p| (p.name.clone(), p.axes.clone())).collect();
    let sensors = format!("{:?}", serve.sensors);
    (ports, parts, sensors)
}

#[test]
#[ignore = "needs icub-models"]
fn the_xml_robot_file_serves_what_the_toml_serves() {
    test_support::refs::require_icub_model();
    let (_, parts) = same_service("icub-sim");
    assert_eq!(
        parts.iter().map(|(p, _)| p.as_str()).collect::<Vec<_>>(),
        ["torso", "left_arm", "right_arm", "left_leg", "right_leg", "all_joints"]
    );
    assert_eq!(parts[1].1.len(), 4, "the default arms end at the elbow");
}

#[test]
#[ignore = "needs icub-models"]
fn the_full_robot_file_serves_what_its_toml_serves_the_head_and_arms_to_the_wrist() {
    test_support::refs::require_icub_model();
    let (ports, parts) = same_service("icub-sim-full");
    let axes = |name: &str| parts.iter().find(|(p, _)| p == name).map(|(_, a)| a.clone()).unwrap();
    assert_eq!(axes("head"), ["neck_pitch", "neck_roll", "neck_yaw"]);
    assert_eq!(axes("left_arm").len(), 7);
    assert_eq!(axes("right_arm")[4..], ["r_wrist_prosup", "r_wrist_pitch", "r_wrist_yaw"]);
    assert_eq!(axes("all_joints").len(), 23, "the whole-body board stays the torque-controlled 23");
    assert!(ports.iter().any(|p| p == "/icubSim/head/rpc:i"), "{ports:?}");
}

/// Loads `<stem>.toml` and `<stem>.xml`, checks they configure and serve the same, and
/// returns the ports and parts served.
fn same_service(stem: &str) -> (Vec<String>, Vec<(String, Vec<String>)>) {
    let toml = InterfaceConfig::load(&here(&format!("{stem}.toml"))).unwrap();
    let xml = InterfaceConfig::load(&here(&format!("{stem}.xml"))).unwrap();
    // The same devices, drivers, parameters and server settings...
    assert_eq!(xml.devices.len(), 1);
    let (t, x) = (&toml.devices[0], &xml.devices[0]);
    assert_eq!((&x.name, &x.driver, &x.params), (&t.name, &t.driver, &t.params));
    let (ts, xs) = (t.serve.as_ref().unwrap(), x.serve.as_ref().unwrap());
    assert_eq!(format!("{:?}", xs.safety), format!("{:?}", ts.safety));
    assert_eq!(
        (xs.clock, &xs.clock_port, xs.republish, xs.period),
        (ts.clock, &ts.clock_port, ts.republish, ts.period)
    );
    assert_eq!(xs.robot, ts.robot);
    // ...and, started, the same ports, parts, axes and sensors.
    let (tp, tparts, tsens) = served(&toml);
    let (xp, xparts, xsens) = served(&xml);
    assert_eq!(xparts, tparts);
    assert_eq!(xsens, tsens);
    assert_eq!(xp, tp);
    assert!(xp.iter().any(|p| p == "/icubSim/left_leg/rpc:i") && xp.iter().any(|p| p == "/clock/rpc"), "{xp:?}");
    (xp, xparts)
}

/// Writes `files` (name, text) into a fresh directory and loads the first.
fn load(files: &[(&str, &str)]) -> Result<InterfaceConfig, String> {
    // A directory per call: the tests run in parallel, and a TempDir is named by its tag and
    // the process.
    static CALLS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let k = CALLS.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    let dir = test_support::process::TempDir::new(&format!("robot-xml-{k}"));
    for (name, text) in files {
        let p = dir.path().join(name);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, text).unwrap();
    }
    InterfaceConfig::load(&dir.path().join(files[0].0)).map_err(|e| e.to_string())
}

const FAKE: &str = r#"<device name="board" type="fakeMotionControl">
    <param name="axes"> (a b c) </param>
  </device>"#;

fn robot(body: &str) -> String {
    format!("<robot name=\"r\" portprefix=\"r\" xmlns:xi=\"http://www.w3.org/2001/XInclude\">\n<devices>\n  {FAKE}\n{body}\n</devices>\n</robot>\n")
}

const WRAP: &str = r#"<device name="w" type="controlBoard_nws_yarp">
    <param name="name"> /${portprefix}/arm </param>
    <action phase="startup" level="5" type="attach"><paramlist name="networks"><elem name="x"> board </elem></paramlist></action>
  </device>"#;

#[test]
fn a_small_robot_file_with_an_include_and_ranges_reads_as_expected() {
    let main = robot(r#"<xi:include href="sub/wrappers.xml" />"#);
    let sub = r#"<devices>
  <device name="w" type="controlboardwrapper2">
    <param name="name"> /${portprefix}/arm </param>
    <param name="period"> 10 </param>
    <param name="joints"> 2 </param>
    <paramlist name="networks"><elem name="n"> 0 1 1 2 </elem></paramlist>
    <action phase="startup" level="5" type="attach"><paramlist name="networks"><elem name="n"> board </elem></paramlist></action>
  </device>
</devices>"#;
    let cfg = load(&[("robot.xml", &main), ("sub/wrappers.xml", sub)]).unwrap();
    let d = &cfg.devices[0];
    assert_eq!(d.driver, "fakeMotionControl");
    let s = d.serve.as_ref().unwrap();
    assert_eq!(s.robot, "r");
    assert_eq!((s.parts[0].name.as_str(), s.parts[0].axes.clone()), ("arm", vec!["b".to_string(), "c".to_string()]));
    assert!((s.period - 0.01).abs() < 1e-12, "10 ms, as controlboardwrapper2 takes it: {}", s.period);
}

#[test]
fn what_the_reader_does_not_know_is_an_error_naming_file_line_and_element() {
    let cases: Vec<(String, &str)> = vec![
        (robot("  <device name=\"x\" type=\"noSuchDriver\"></device>"), "noSuchDriver"),
        (
            robot(
                &WRAP.replace("<param name=\"name\">", "<param name=\"bogus\"> 1 </param>\n    <param name=\"name\">"),
            ),
            "unknown parameter \"bogus\"",
        ),
        (robot(&WRAP.replace("</device>", "<frobnicate/></device>")), "<frobnicate>"),
        (
            robot(
                r#"<device name="m" type="controlboardremapper"><param name="axesNames"> (a) </param><param name="colour"> red </param></device>"#,
            ),
            "unknown parameter \"colour\" of controlboardremapper",
        ),
        (robot(&WRAP.replace("${portprefix}", "${nope}")), "${nope}"),
        (robot(&WRAP.replace("type=\"attach\"", "type=\"calibrate\"")), "\"calibrate\""),
        (robot(&WRAP.replace("> board <", "> nothing <")), "\"nothing\""),
        (robot("<xi:include href=\"missing.xml\" />"), "missing.xml"),
        // Twice over, a self-include would be read 2^16 times before a depth limit stopped it.
        (robot("<xi:include href=\"robot.xml\" /><xi:include href=\"robot.xml\" />"), "includes itself"),
        ("<robot name=\"r\" colour=\"red\"></robot>".into(), "unknown attribute \"colour\""),
        ("<robot name=\"r\"><devices>".into(), "never closed"),
        ("<devices/>".into(), "root is <robot"),
    ];
    for (text, want) in cases {
        let e = match load(&[("robot.xml", &text)]) {
            Err(e) => e,
            Ok(c) => match robot_interface::start(&InterfaceConfig {
                network: robot_interface::NetworkConfig {
                    name_server: Some("127.0.0.1:0".parse().unwrap()),
                    serve_name_server: true,
                },
                ..c
            }) {
                Err(e) => e.to_string(),
                Ok(_) => panic!("accepted: {text}"),
            },
        };
        assert!(e.contains(want), "{e}\n(for {text})");
        if want != "noSuchDriver" && want != "root is <robot" {
            assert!(e.contains("robot.xml:") || e.contains("missing.xml"), "names the file and line: {e}");
        }
    }
}

/// A small xorshift, for reproducible mutations.
struct Rng(u64);

impl Rng {
    fn below(&mut self, n: usize) -> usize {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 % n as u64) as usize
    }
}

#[test]
fn mangled_robot_files_are_errors_never_panics() {
    let text = robot(WRAP);
    assert!(load(&[("robot.xml", &text)]).is_ok(), "the file before mangling reads");
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let pieces: [&[u8]; 8] =
        [b"<", b">", b"\"", b"${", b"</device>", b"&amp;", b"\xff", b"<xi:include href=\"robot.xml\"/>"];
    let (mut ok, mut refused) = (0, 0);
    for _ in 0..400 {
        let mut b = text.as_bytes().to_vec();
        for _ in 0..1 + rng.below(4) {
            let at = rng.below(b.len());
            match rng.below(3) {
                0 => {
                    b.remove(at);
                }
                1 => b.insert(at, b"<>/\"=x ${}()"[rng.below(12)]),
                _ => {
                    let p = pieces[rng.below(pieces.len())];
                    b.splice(at..at, p.iter().copied());
                }
            }
        }
        let s = String::from_utf8_lossy(&b).into_owned();
        match std::panic::catch_unwind(|| load(&[("robot.xml", &s)])) {
            Ok(Ok(_)) => ok += 1,
            Ok(Err(_)) => refused += 1,
            Err(_) => panic!("the reader panicked on:\n{s}"),
        }
    }
    eprintln!("{ok} mangled files still read, {refused} refused");
    assert!(refused > 100, "most mangled files are refused: {refused}");
}
