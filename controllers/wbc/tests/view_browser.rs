//! `wbc view` in a real browser: headless Chromium (software WebGL) loads the page against
//! the simulated iCub served by `wbc serve` in lockstep, and a screenshot shows the robot; a
//! joint moved by a command moves the drawing where that limb is and not elsewhere; the page
//! draws at a measured minimum rate and reports its latency; on a standing robot the
//! overlays are drawn where the contacts are, a push is drawn while it acts, and the plots
//! and status fill from the stream. Release build:
//! `cargo test --release -p wbc --test view_browser -- --include-ignored`.

mod common;

use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

use common::browser::{Browser, Shot};
use devices::interfaces::PositionControl;
use devices::nwc::{RemoteClock, RemoteControlBoard, RemoteParams};
use wbc::robots::ServedRobot;
use wbc::view::{start, ViewConfig};

fn exe() -> &'static Path {
    Path::new(env!("CARGO_BIN_EXE_wbc"))
}

const BACKGROUND: [u8; 3] = [0x20, 0x24, 0x2b];

/// One browser at a time: two software-rendering browsers on two cores starve each other
/// (and the frame rate this file measures).
static ONE_BROWSER: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_browser() -> std::sync::MutexGuard<'static, ()> {
    ONE_BROWSER.lock().unwrap_or_else(|p| p.into_inner())
}

/// Pixels of the robot: brighter than the background and the grid (whose lines have no
/// channel above 0x70), below the status line.
fn robot_pixel(p: [u8; 3]) -> bool {
    p.iter().any(|&c| c > 0x90)
}

/// Pixels that differ between two shots (any channel by more than 48), within `r` pixels of
/// `(x, y)`.
fn changed_near(a: &Shot, b: &Shot, (x, y): (f64, f64), r: f64) -> usize {
    let mut n = 0;
    let (x0, x1) = ((x - r).max(0.0) as usize, ((x + r) as usize).min(a.width - 1));
    let (y0, y1) = ((y - r).max(24.0) as usize, ((y + r) as usize).min(a.height - 1));
    for yy in y0..=y1 {
        for xx in x0..=x1 {
            let (pa, pb) = (a.at(xx, yy), b.at(xx, yy));
            if pa.iter().zip(pb).any(|(u, v)| u.abs_diff(v) > 48) {
                n += 1;
            }
        }
    }
    n
}

fn screen_of(b: &mut Browser, link: &str) -> (f64, f64) {
    let v = b.eval(&format!("wbcView.screenOf('{link}')"));
    (v[0].as_f64().unwrap_or_else(|| panic!("{link}: {v}")), v[1].as_f64().unwrap())
}

/// Waits for `n` more animation frames drawn.
fn frames(b: &mut Browser, n: u64) {
    let d0 = b.eval("wbcView.drawn").as_u64().unwrap();
    b.wait_for(&format!("wbcView.drawn >= {}", d0 + n), Duration::from_secs(30));
}

#[test]
#[ignore = "needs icub-models and chromium"]
fn the_page_draws_the_served_robot_and_follows_a_moved_joint() {
    let _one = one_browser();
    test_support::refs::require_icub_model();
    test_support::refs::require_chromium();
    // On its pole: a raised arm does not make the body lean (the drawing has no base pose).
    let on_pole = |t: String| {
        let from = "params = { start_mode = \"position\" }";
        assert!(t.contains(from));
        t.replacen(from, "params = { start_mode = \"position\", fixed_base = true }", 1)
    };
    let server = ServedRobot::start(exe(), on_pole, Stdio::null()).unwrap();
    let cfg = ViewConfig { bind: "127.0.0.1:0".parse().unwrap(), ..Default::default() };
    // Settled first: from the exact initial pose every joint sags a little under its load.
    let mut clock = RemoteClock::connect(&server.net, "/clock/rpc", "/test/clock").unwrap();
    clock.step_and_wait(2000).unwrap();
    let view = start(&server.net, &cfg).unwrap();
    let (w, h) = (800, 600);
    // The 3D scene alone, filling the page: what this test measured its regions on.
    let mut b = Browser::open(&format!("{}?plots=0&overlays=0", view.url()), w, h, "view");
    b.wait_for("window.wbcView && wbcView.meshesLoaded && wbcView.frames > 3", Duration::from_secs(90));
    assert_eq!(view.pages(), 1);
    let bytes = b.eval("performance.getEntriesByType('resource').reduce((s, e) => s + e.encodedBodySize, 0)");
    eprintln!("view: the page and its meshes loaded in {} ms, {} bytes fetched", b.eval("wbcView.loadedMs"), bytes);
    // The base is posed from the simulator's ground truth (on the pole: where it hangs).
    let base = b.eval("wbcView.base");
    assert!(base.as_str().unwrap().contains("ground truth"), "{base}");
    let pose = b.eval("wbcView.basePose");
    assert!(pose[2].as_f64().unwrap() > 0.5, "the root hangs above the floor: {pose}");
    frames(&mut b, 5);
    let before = b.screenshot();
    assert_eq!((before.width, before.height), (w as usize, h as usize));

    // The robot is drawn: its pixels fill the middle of the view, and the corners are empty.
    let count = |s: &Shot, xs: std::ops::Range<usize>, ys: std::ops::Range<usize>| {
        ys.flat_map(|y| xs.clone().map(move |x| (x, y))).filter(|&(x, y)| robot_pixel(s.at(x, y))).count()
    };
    let middle = count(&before, 250..550, 100..550);
    let corners = count(&before, 0..120, 480..600) + count(&before, 680..800, 30..150);
    eprintln!("view: {middle} robot pixels in the middle, {corners} in the corners");
    // Measured: 20 900 (the robot on its pole, 800×600).
    assert!(middle > 10_500, "the robot's pixels in the middle: {middle}");
    assert!(corners < 50, "pixels in the empty corners: {corners}");
    assert!(before.at(5, h as usize - 5).iter().zip(BACKGROUND).all(|(a, b)| a.abs_diff(b) < 8), "background");

    // The left shoulder pitch moved by a command: the left hand's drawing moves, the head's,
    // the knees' and the feet's do not (the right hand is hidden behind the body from here).
    let links = ["l_hand", "head", "l_lower_leg", "r_lower_leg", "l_foot", "r_foot"];
    let at_before: Vec<(f64, f64)> = links.iter().map(|l| screen_of(&mut b, l)).collect();
    let mut arm =
        RemoteControlBoard::connect(&server.net, RemoteParams::new("/icubSim/left_arm", "/test/left_arm")).unwrap();
    arm.position_move(0, -1.4).unwrap();
    arm.flush(Duration::from_secs(2)).unwrap(); // at the server before the clock steps
    std::thread::sleep(Duration::from_millis(50));
    clock.step_and_wait(3000).unwrap();
    // The joint follows its ramp (0.5 rad/s) and its PD's sag under the arm's weight: the page
    // shows what the encoder says, whatever that is, once it has moved most of the way.
    let mut q = vec![0.0f64; 4];
    devices::interfaces::Encoders::encoders(&arm, &mut q).unwrap();
    assert!(q[0] < -1.2, "the shoulder moved: {q:?}");
    b.wait_for(&format!("Math.abs(wbcView.joints.l_shoulder_pitch - ({})) < 0.002", q[0]), Duration::from_secs(10));
    frames(&mut b, 5);
    let after = b.screenshot();
    let at_after: Vec<(f64, f64)> = links.iter().map(|l| screen_of(&mut b, l)).collect();
    if let Some(dir) = std::env::var_os("VIEW_SHOTS") {
        before.save(&Path::new(&dir).join("before.png"));
        after.save(&Path::new(&dir).join("after.png"));
        eprintln!("links {links:?}: before {at_before:?}, after {at_after:?}");
    }
    let moved = (at_after[0].0 - at_before[0].0).hypot(at_after[0].1 - at_before[0].1);
    // Measured: 79-80 px and about 5 000 pixels.
    assert!(moved > 40.0, "the left hand moved {moved} px on the screen");
    let hand = changed_near(&before, &after, at_before[0], 40.0) + changed_near(&before, &after, at_after[0], 40.0);
    assert!(hand > 2500, "pixels changed where the left hand was and went: {hand}");
    for (k, l) in links.iter().enumerate().skip(1) {
        let d = (at_after[k].0 - at_before[k].0).hypot(at_after[k].1 - at_before[k].1);
        eprintln!(
            "{l}: moved {d:.2} px, {} pixels changed around it (the left hand: {moved:.1} px, {hand})",
            changed_near(&before, &after, at_before[k], 30.0)
        );
        assert!(d < 2.0, "{l} stayed where it was drawn: moved {d} px");
        // The torso gives a little under the raised arm's weight (its joints are position
        // controlled, not rigid): a fraction of a pixel, which changes some edge pixels
        // (measured: 3.5-6.6 % of the hand's around the head, none around the legs).
        let n = changed_near(&before, &after, at_before[k], 30.0);
        assert!(8 * n < hand, "pixels changed around {l}: {n}, around the moved hand {hand}");
    }

    // The drawing rate under software rendering while the robot moves (the page draws only
    // what changed: the arm going back down, stepped at about the wall clock's pace), and the
    // latency from the server's send to the drawing.
    b.eval("wbcView.latencies.length = 0");
    arm.position_move(0, 0.0).unwrap();
    arm.flush(Duration::from_secs(2)).unwrap();
    let stepping = std::thread::spawn(move || {
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_millis(3500) {
            clock.step_and_wait(10).unwrap();
            std::thread::sleep(Duration::from_millis(9));
        }
    });
    std::thread::sleep(Duration::from_millis(300));
    let (d0, t0) = (b.eval("wbcView.rendered").as_f64().unwrap(), Instant::now());
    std::thread::sleep(Duration::from_secs(3));
    let fps = (b.eval("wbcView.rendered").as_f64().unwrap() - d0) / t0.elapsed().as_secs_f64();
    stepping.join().unwrap();
    let mut lat: Vec<f64> =
        b.eval("wbcView.latencies").as_array().unwrap().iter().filter_map(serde_json::Value::as_f64).collect();
    lat.sort_by(f64::total_cmp);
    let pct = |p: f64| lat[((lat.len() - 1) as f64 * p).round() as usize];
    eprintln!(
        "view: {fps:.1} drawings/s while the arm moves; latency send → draw p50 {} ms, p99 {} ms ({} frames)",
        pct(0.5),
        pct(0.99),
        lat.len()
    );
    // Measured here (2 cores, SwiftShader, the model's 273 000 triangles at 800×600, the
    // robot stepped beside it): 7.7-8.0 drawings/s, p50 11-15 ms (to the end of the draw call;
    // WebGL rasterizes after it), 29 drawn frames of the 3.3 s.
    assert!(fps > 4.5, "drawings per second: {fps}");
    assert!(lat.len() > 14 && pct(0.5) < 30.0, "latency p50 {} ms of {} frames", pct(0.5), lat.len());
    if let Some(dir) = std::env::var_os("VIEW_SHOTS") {
        after.save(&Path::new(&dir).join("view.png"));
    }
}

/// Pixels within `tol` of `color` (per channel) in the disc of radius `r` around `(x, y)`,
/// and in all the shot outside every disc of `discs`.
fn colour_near(s: &Shot, color: u32, (x, y): (f64, f64), r: f64) -> usize {
    let c = [(color >> 16) as u8, (color >> 8) as u8, color as u8];
    let mut n = 0;
    for yy in ((y - r).max(0.0) as usize)..=((y + r) as usize).min(s.height - 1) {
        for xx in ((x - r).max(0.0) as usize)..=((x + r) as usize).min(s.width - 1) {
            let d = (xx as f64 - x).hypot(yy as f64 - y);
            if d <= r && s.at(xx, yy).iter().zip(c).all(|(a, b)| a.abs_diff(b) <= 6) {
                n += 1;
            }
        }
    }
    n
}

fn colour_total(s: &Shot, color: u32) -> usize {
    colour_near(s, color, (s.width as f64 / 2.0, s.height as f64 / 2.0), (s.width + s.height) as f64)
}

fn world_to_screen(b: &mut Browser, p: &serde_json::Value) -> (f64, f64) {
    let v = b.eval(&format!("wbcView.screenOfWorld({p})"));
    (v[0].as_f64().unwrap_or_else(|| panic!("{p}: {v}")), v[1].as_f64().unwrap())
}

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

#[test]
#[ignore = "needs icub-models and chromium"]
fn overlays_show_the_contacts_a_push_while_it_acts_and_the_plots_and_status_fill() {
    let _one = one_browser();
    test_support::refs::require_icub_model();
    test_support::refs::require_chromium();
    let server = ServedRobot::start(exe(), |t| t, Stdio::null()).unwrap();
    let mut clock = RemoteClock::connect(&server.net, "/clock/rpc", "/test/clock").unwrap();
    clock.step_and_wait(1500).unwrap();
    let cfg = ViewConfig { bind: "127.0.0.1:0".parse().unwrap(), ..Default::default() };
    let view = start(&server.net, &cfg).unwrap();
    let (w, h) = (800, 600);
    let mut b = Browser::open(&view.url(), w, h, "overlays");
    b.wait_for(
        "window.wbcView && wbcView.meshesLoaded && wbcView.frames > 3 && wbcView.feet.length == 2",
        Duration::from_secs(90),
    );
    frames(&mut b, 3);

    // Standing on both feet: each foot in contact, and the normal forces carry the robot's
    // weight (the model's mass times g: a static balance the F/T sensors must satisfy).
    let feet = b.eval("wbcView.feet");
    let model = wbi::Model::from_urdf_file(wbi::icub::find_model(None, "iCubGazeboV2_5").unwrap(), &Default::default())
        .unwrap();
    let weight = model.total_mass() * 9.81;
    let fz: f64 = (0..2).map(|k| f(&feet[k]["force"][2])).sum();
    eprintln!("overlays: feet {feet}; Σ fz = {fz:.1} N against m g = {weight:.1} N");
    for k in 0..2 {
        assert_eq!(feet[k]["contact"], serde_json::Value::Bool(true), "foot {k} in contact: {feet}");
    }
    assert!((fz - weight).abs() < 0.03 * weight, "the feet carry the weight: {fz} N against {weight} N");
    // The CoM's ground projection and both CoPs are inside the support polygon.
    let support: Vec<(f64, f64)> =
        b.eval("wbcView.support").as_array().unwrap().iter().map(|p| (f(&p[0]), f(&p[1]))).collect();
    assert!(support.len() >= 4, "{support:?}");
    let inside = |(x, y): (f64, f64)| {
        (0..support.len()).all(|i| {
            let (a, c) = (support[i], support[(i + 1) % support.len()]);
            (c.0 - a.0) * (y - a.1) - (c.1 - a.1) * (x - a.0) >= 0.0
        })
    };
    let com = b.eval("wbcView.com");
    assert!(inside((f(&com[0]), f(&com[1]))), "the CoM over the support polygon: {com}, {support:?}");
    for k in 0..2 {
        let c = &feet[k]["cop"];
        assert!(inside((f(&c[0]), f(&c[1]))), "CoP {k} in the support polygon: {c}");
    }
    assert!(!inside((f(&com[0]) + 0.5, f(&com[1]))), "a point half a metre ahead is outside");

    // Drawn where they are: the CoP markers' colour around each projected CoP, the CoM's
    // around the projected CoM, and the force arrows' colour along the arrows.
    let colors = b.eval("wbcView.colors");
    let colour = |k: &str| colors[k].as_u64().unwrap() as u32;
    let shot = b.screenshot();
    let cops: Vec<(f64, f64)> = (0..2).map(|k| world_to_screen(&mut b, &feet[k]["cop"])).collect();
    let com_at = world_to_screen(&mut b, &com);
    let near_cops: Vec<usize> = cops.iter().map(|&c| colour_near(&shot, colour("cop"), c, 12.0)).collect();
    let com_near = colour_near(&shot, colour("com"), com_at, 14.0);
    let cop_all = colour_total(&shot, colour("cop"));
    let tips: Vec<(f64, f64)> = (0..2)
        .map(|k| {
            let c = &feet[k]["cop"];
            let tip = serde_json::json!([
                f(&c[0]) + 0.5 * 0.002 * f(&feet[k]["force"][0]),
                f(&c[1]) + 0.5 * 0.002 * f(&feet[k]["force"][1]),
                f(&c[2]) + 0.5 * 0.002 * f(&feet[k]["force"][2])
            ]);
            world_to_screen(&mut b, &tip)
        })
        .collect();
    let arrows: Vec<usize> = tips.iter().map(|&t| colour_near(&shot, colour("force"), t, 10.0)).collect();
    eprintln!(
        "overlays: CoP pixels {near_cops:?} (of {cop_all} in all), CoM pixels {com_near}, arrow pixels mid-way {arrows:?}; \
         CoPs at {cops:?}, CoM at {com_at:?}"
    );
    if let Some(dir) = std::env::var_os("VIEW_SHOTS") {
        shot.save(&Path::new(&dir).join("overlays.png"));
    }
    // Measured (800×600, SwiftShader): 52-56 CoP pixels each, all of that colour there; 20
    // arrow pixels mid-way up each arrow; 79 CoM pixels.
    for k in 0..2 {
        assert!(near_cops[k] > 28, "CoP {k} drawn where it is: {near_cops:?}");
        assert!(arrows[k] > 10, "force arrow {k} drawn along its force: {arrows:?}");
    }
    assert!(near_cops.iter().sum::<usize>() * 10 > cop_all * 9, "the CoP colour is only at the CoPs: {cop_all}");
    assert!(com_near > 40, "the CoM drawn where it is: {com_near}");
    // Switched off: none of it is drawn.
    b.eval("wbcView.setOverlays(false)");
    frames(&mut b, 3);
    let off = b.screenshot();
    let off_counts =
        (colour_total(&off, colour("cop")), colour_total(&off, colour("com")), colour_total(&off, colour("force")));
    assert_eq!(off_counts, (0, 0, 0), "overlays off");
    b.eval("wbcView.setOverlays(true)");

    // A push on the chest: drawn while it acts, at the chest, and gone once it has ended.
    let mut pusher = devices::nwc::RemoteWrench::connect(&server.net, "/icubSim", "/test/push").unwrap();
    // Gentle enough that the position-controlled robot stays up.
    pusher.apply("chest", [20.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0.3).unwrap();
    clock.step_and_wait(100).unwrap();
    b.wait_for("wbcView.push !== null", Duration::from_secs(10));
    frames(&mut b, 3);
    let push = b.eval("wbcView.push");
    let chest = screen_of(&mut b, "chest");
    let at = world_to_screen(&mut b, &push["at"]);
    assert!((at.0 - chest.0).hypot(at.1 - chest.1) < 3.0, "the push acts at the chest: {at:?} {chest:?}");
    let shot = b.screenshot();
    // Mid-way along the arrow, which ends at the chest (drawn at twice the feet's scale).
    let tail = serde_json::json!([f(&push["at"][0]) - 0.5 * 0.004 * 20.0, f(&push["at"][1]), f(&push["at"][2])]);
    let push_px = colour_near(&shot, colour("push"), world_to_screen(&mut b, &tail), 10.0);
    eprintln!("overlays: push {push}, {push_px} pixels mid-arrow");
    // Measured: 18 (the arrow's shaft, a line; the cone is at the chest).
    assert!(push_px > 9, "the push arrow drawn: {push_px}");
    // Half a second more, in steps the page sees: the plots get a point per step.
    for _ in 0..20 {
        clock.step_and_wait(25).unwrap();
        std::thread::sleep(Duration::from_millis(40));
    }
    b.wait_for("wbcView.push === null", Duration::from_secs(10));

    // The plots: the legs' torques and the feet's forces have points; the status says the
    // robot's time and its clients (this test's clock, and the view itself).
    frames(&mut b, 3);
    let plotted = b.eval("wbcView.plotted");
    eprintln!("plots: {plotted}");
    // Measured: 54-60 and 18-20 (6 joints and 2 feet, 9-10 distinct robot times seen).
    assert!(plotted[0]["points"].as_u64().unwrap() > 27 && plotted[1]["points"].as_u64().unwrap() > 9, "{plotted}");
    if let Some(dir) = std::env::var_os("VIEW_SHOTS") {
        b.screenshot().save(&Path::new(&dir).join("plots.png"));
    }
    let status = b.eval("wbcView.status");
    let clients: Vec<&str> = status["clients"].as_array().unwrap().iter().filter_map(|c| c.as_str()).collect();
    assert!(clients.contains(&"/test") && clients.contains(&"/wbcview"), "{status}");
    assert!((f(&status["time"]) - 2.1).abs() < 1e-6 && status["running"] == false, "{status}");
    assert_eq!(b.eval("wbcView.missing"), serde_json::json!([]), "the simulated iCub publishes everything");
}

#[test]
#[ignore = "needs icub-models and chromium"]
fn a_stored_run_replays_to_its_last_frame_scrubs_and_shows_its_rows() {
    let _one = one_browser();
    test_support::refs::require_icub_model();
    test_support::refs::require_chromium();
    // A short demo's log, written as every run writes it.
    let out = test_support::process::TempDir::new("wbc-replay-run");
    let status = std::process::Command::new(exe())
        .args(["demo", "--duration", "2", "--no-baseline", "--out"])
        .arg(out.path())
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    let csv = out.path().join("demo-over-tcp.csv");
    // The rows, read here from the file: time and the left knee's column.
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines().filter(|l| !l.starts_with('#'));
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let knee = header.iter().position(|h| *h == "q_l_knee").expect("the knee's column");
    let rows: Vec<(f64, f64)> = lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[0].parse().unwrap(), f[knee].parse().unwrap())
        })
        .collect();
    let cfg = ViewConfig { bind: "127.0.0.1:0".parse().unwrap(), ..Default::default() };
    let view = wbc::view::start_replay(&csv, &cfg).unwrap();
    let mut b = Browser::open(&view.url(), 800, 600, "replay");
    b.wait_for(
        "window.wbcView && wbcView.meshesLoaded && wbcView.replay && wbcView.frames > 0",
        Duration::from_secs(90),
    );
    let frames = b.eval("wbcView.replay.frames").as_u64().unwrap();
    eprintln!("replay: {} rows, {frames} frames", rows.len());
    let duration = rows.last().unwrap().0 - rows[0].0;
    assert!(
        frames as f64 <= 60.0 * duration + 2.0 && 2 * frames >= rows.len() as u64,
        "decimated to at most 60 a second of robot time: {frames} of {} rows over {duration} s",
        rows.len()
    );
    // Played faster, it reaches the last frame: the log's last row.
    b.eval("wbcView.setSpeed(4)");
    b.wait_for("wbcView.replay.reachedEnd && !wbcView.replay.playing", Duration::from_secs(30));
    frames_drawn(&mut b);
    let (t_end, knee_end) = *rows.last().unwrap();
    assert!((f(&b.eval("wbcView.time")) - t_end).abs() < 1e-9, "the last frame is the last row");
    assert!((f(&b.eval("wbcView.joints.l_knee")) - knee_end).abs() < 1e-6);
    // Scrubbed back to the middle: the frame shows the row of its time.
    b.eval(&format!("wbcView.seek({})", frames / 2));
    frames_drawn(&mut b);
    let t = f(&b.eval("wbcView.time"));
    let row = rows.iter().find(|r| (r.0 - t).abs() < 1e-9).unwrap_or_else(|| panic!("no row at t = {t}"));
    let shown = f(&b.eval("wbcView.joints.l_knee"));
    assert!((shown - row.1).abs() < 1e-6, "at t = {t}: the knee at {shown}, the row says {}", row.1);
    assert!(t > 0.5 && t < t_end - 0.5, "the middle: {t}");
    assert!(!b.eval("wbcView.replay.playing").as_bool().unwrap(), "a seek does not start playing");
    // The run's own plots: the feet's forces, its CoM against the reference and its errors
    // (a log keeps no joint torques).
    let plotted = b.eval("wbcView.plotted");
    assert_eq!(plotted.as_array().unwrap().len(), 3, "{plotted}");
    // The whole run, 4 series of the CoM panel a frame each.
    assert_eq!(plotted[1]["points"].as_u64().unwrap(), 4 * frames, "{plotted}");
    if let Some(dir) = std::env::var_os("VIEW_SHOTS") {
        b.screenshot().save(&Path::new(&dir).join("replay.png"));
    }
}

fn frames_drawn(b: &mut Browser) {
    frames(b, 3);
}
