//! `wbc view` in a real browser: headless Chromium (software WebGL) loads the page against
//! the simulated iCub served by `wbc serve` in lockstep, and a screenshot shows the robot; a
//! joint moved by a command moves the drawing where that limb is and not elsewhere; the page
//! draws at a measured minimum rate and reports its latency. Release build:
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
    let mut b = Browser::open(&view.url(), w, h, "view");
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

    // The drawing rate under software rendering, and the latency from the server's send to
    // the drawing.
    let (d0, t0) = (b.eval("wbcView.drawn").as_f64().unwrap(), Instant::now());
    std::thread::sleep(Duration::from_secs(3));
    let fps = (b.eval("wbcView.drawn").as_f64().unwrap() - d0) / t0.elapsed().as_secs_f64();
    let mut lat: Vec<f64> =
        b.eval("wbcView.latencies").as_array().unwrap().iter().filter_map(serde_json::Value::as_f64).collect();
    lat.sort_by(f64::total_cmp);
    let pct = |p: f64| lat[((lat.len() - 1) as f64 * p).round() as usize];
    eprintln!(
        "view: {fps:.1} frames/s drawn; latency send → draw p50 {} ms, p99 {} ms ({} frames)",
        pct(0.5),
        pct(0.99),
        lat.len()
    );
    // Measured here (2 cores, SwiftShader, the model's 273 000 triangles at 800×600): 8.3-11.3
    // frames/s, p50 8-13 ms (to the end of the draw call; WebGL rasterizes after it).
    assert!(fps > 4.5, "frames drawn per second: {fps}");
    assert!(lat.len() > 20 && pct(0.5) < 26.0, "latency p50 {} ms", pct(0.5));
    if let Some(dir) = std::env::var_os("VIEW_SHOTS") {
        after.save(&Path::new(&dir).join("view.png"));
    }
}
