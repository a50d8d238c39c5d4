//! What watching costs the robot: `wbc view` (its own process, as users run it) on a served
//! simulated iCub, with no page and with ten WebSocket pages reading every frame (60 a
//! second) plus one real headless Chromium drawing it, rounds of each interleaved:
//!
//! - lockstep: gravity compensation over TCP (the `stepWithCommands` exchange), ticks per
//!   second with and without the pages, the ratio per round;
//! - real time: the same controller following a 1 kHz server, the server's late ticks (from
//!   its `status:o`) with and without the pages;
//! - the view process's CPU time (utime + stime from `/proc`), per page, at 60 frames a second.
//!
//! `cargo bench -p wbc --bench view -- [--rounds 4] [--ticks 3000] [--seconds 5] [--pages 10] [--no-browser] [--browser-nice N] [--json]`

use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use controllers::gravity_comp::{GravityCompConfig, GravityCompensation};
use controllers::{run, Timing};
use devices::nwc::RobotMonitor;
use devices::whole_body::Barrier;
use test_support::process::{ChildGuard, TempDir};
use wbc::robots::{remote_icub, ServedRobot};
use wbi::WholeBodyRobot;

fn arg(name: &str, default: f64) -> f64 {
    let a: Vec<String> = std::env::args().collect();
    a.iter().position(|x| x == name).and_then(|k| a.get(k + 1)).and_then(|v| v.parse().ok()).unwrap_or(default)
}

/// `wbc view` on `served`'s network (a yarp.conf of its own naming the private name server);
/// returns the process and the page's address.
fn view_process(exe: &Path, served: &ServedRobot, tag: &str) -> (ChildGuard, String, TempDir) {
    let conf = TempDir::new(&format!("bench-view-{tag}"));
    let ns = served.net.name_server().expect("a name server");
    std::fs::write(conf.path().join("yarp.conf"), format!("{} {} yarp\n", ns.ip(), ns.port())).unwrap();
    let mut child = Command::new(exe)
        .args(["view", "--bind", "127.0.0.1:0", "--local", &format!("/benchview{tag}")])
        .env("YARP_CONFIG_HOME", conf.path())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let out = std::io::BufReader::new(child.stdout.take().unwrap());
    let line = out.lines().map_while(Result::ok).find(|l| l.contains("http://")).expect("the view's address");
    let addr = line.split("http://").nth(1).unwrap().trim_end_matches('/').to_string();
    (ChildGuard(child), addr, conf)
}

/// The CPU time (s) a process has used.
fn cpu_seconds(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    // After the command's closing parenthesis: state is field 3, utime 14, stime 15.
    let rest = stat.rsplit_once(')').map(|r| r.1).unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |k: usize| f.get(k - 3).and_then(|v| v.parse::<f64>().ok()).unwrap_or(f64::NAN);
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    (ticks(14) + ticks(15)) / hz
}

/// The CPU time (s) of every Chromium process (only the benchmark's runs here).
fn browser_cpu_seconds() -> f64 {
    let Ok(dir) = std::fs::read_dir("/proc") else { return 0.0 };
    dir.filter_map(Result::ok)
        .filter_map(|e| e.file_name().to_str().and_then(|n| n.parse::<u32>().ok()))
        .filter(|pid| std::fs::read_to_string(format!("/proc/{pid}/comm")).is_ok_and(|c| c.trim().starts_with("chrom")))
        .map(cpu_seconds)
        .filter(|x| x.is_finite())
        .sum()
}

/// Ten pages reading every frame, and a headless browser drawing the page.
struct Watchers {
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
    frames: Arc<AtomicU64>,
    browser: Option<(Child, TempDir)>,
}

impl Watchers {
    fn start(addr: &str, pages: usize, browser: Option<&Path>, nice: i32) -> Watchers {
        let stop = Arc::new(AtomicBool::new(false));
        let frames = Arc::new(AtomicU64::new(0));
        let threads = (0..pages)
            .map(|_| {
                let (stop, frames, url) = (stop.clone(), frames.clone(), format!("ws://{addr}/ws"));
                std::thread::spawn(move || {
                    let (mut ws, _) = tungstenite::connect(url.as_str()).expect("a page");
                    if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_mut() {
                        let _ = s.set_read_timeout(Some(Duration::from_millis(200)));
                    }
                    while !stop.load(Ordering::SeqCst) {
                        if let Ok(tungstenite::Message::Binary(_)) = ws.read() {
                            frames.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                    let _ = ws.close(None);
                })
            })
            .collect();
        let browser = browser.map(|exe| {
            let profile = TempDir::new("bench-view-chromium");
            // Under `nice`, when asked: a viewer on the robot's machine yields the CPUs to it.
            let mut cmd = Command::new("nice");
            cmd.args(["-n", &nice.to_string()]).arg(exe);
            let child = cmd
                .args(test_support::refs::CHROMIUM_HEADLESS_FLAGS)
                .args([
                    "--window-size=800,600",
                    &format!("--user-data-dir={}", profile.path().display()),
                    &format!("http://{addr}/"),
                ])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .expect("chromium");
            (child, profile)
        });
        Watchers { stop, threads, frames, browser }
    }

    fn stop(mut self) -> u64 {
        self.stop.store(true, Ordering::SeqCst);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
        if let Some((mut c, _p)) = self.browser.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
        self.frames.load(Ordering::Relaxed)
    }
}

/// Waits until the browser has loaded the page and its meshes (16 MB of STL parsed, a few
/// seconds of CPU): until its processes use under a fifth of a core over half a second, at
/// most 30 s. Measuring while it loads would count the loading, which happens once a page.
fn wait_browser_settled() {
    let t0 = Instant::now();
    std::thread::sleep(Duration::from_millis(500));
    while t0.elapsed() < Duration::from_secs(30) {
        let c0 = browser_cpu_seconds();
        std::thread::sleep(Duration::from_millis(500));
        if browser_cpu_seconds() - c0 < 0.1 {
            return;
        }
    }
    eprintln!("the browser did not settle in 30 s");
}

/// Waits until the view reports `n` pages (its receivers), by reading frames.
fn wait_pages(frames: &AtomicU64, want: u64) {
    let t0 = Instant::now();
    while frames.load(Ordering::Relaxed) < want && t0.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[derive(Default, serde::Serialize)]
struct Round {
    lockstep_tps_0: f64,
    lockstep_tps_pages: f64,
    ratio: f64,
    late_0: u64,
    late_pages: u64,
    ticks_0: u64,
    ticks_pages: u64,
    view_cpu_0: f64,
    view_cpu_pages: f64,
    browser_cpu: f64,
    frames_per_page_per_s: f64,
}

fn late_ticks(m: &mut RobotMonitor) -> (u64, u64) {
    let t0 = Instant::now();
    loop {
        let s = m.poll().status.clone();
        if let Some((s, at)) = s {
            if at.elapsed() < Duration::from_millis(150) {
                return (s.late_ticks, s.ticks);
            }
        }
        assert!(t0.elapsed() < Duration::from_secs(5), "no status from the real-time robot");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn main() {
    if wbi::icub::find_model(None, "iCubGazeboV2_5").map(|p| !p.is_file()).unwrap_or(true) {
        eprintln!("SKIP: iCub model not found (pip install icub-models)");
        return;
    }
    let rounds = arg("--rounds", 4.0) as usize;
    // The WebSocket pages beside the browser (10 by default).
    let pages = arg("--pages", 10.0) as usize;
    // The browser's niceness (0: as it comes).
    let nice = arg("--browser-nice", 0.0) as i32;
    let ticks = arg("--ticks", 3000.0) as u64;
    let seconds = arg("--seconds", 5.0);
    let json = std::env::args().any(|a| a == "--json");
    let browser: Option<PathBuf> =
        if std::env::args().any(|a| a == "--no-browser") { None } else { test_support::refs::chromium().ok() };
    if browser.is_none() {
        eprintln!("no headless browser (chromium): the pages are the {pages} WebSocket readers only");
    }
    let exe = Path::new(env!("CARGO_BIN_EXE_wbc"));
    let mut out: Vec<Round> = (0..rounds).map(|_| Round::default()).collect();
    // The pages (and the browser, settled once it has loaded) on the view at `addr`.
    let watch = |addr: &str| {
        let w = Watchers::start(addr, pages, browser.as_deref(), nice);
        wait_pages(&w.frames, 5 * pages as u64);
        if browser.is_some() {
            wait_browser_settled();
        }
        w
    };
    // Lockstep: the robot, its view, the controller over TCP; nothing else runs.
    {
        let lock = ServedRobot::start(exe, |t| t, Stdio::null()).unwrap();
        let (view, addr, _conf) = view_process(exe, &lock, "l");
        let mut wb = remote_icub(&lock.net, "/icubSim", "/wbc").unwrap();
        wb.use_remote_clock_with(&lock.net, "/clock/rpc", "/wbc/clock:o", Barrier::Exchange).unwrap();
        let dt = wb.step_size().unwrap();
        let mut ctrl = GravityCompensation::new(GravityCompConfig::default());
        // Warm-up: connections, caches, the controller's first solve.
        run(&mut ctrl, &mut wb, Timing::Lockstep, 500.0 * dt).unwrap();
        for (r, row) in out.iter_mut().enumerate() {
            // Alternate which case goes first, so that a drift of the machine within a round
            // falls on both.
            for case in if r % 2 == 0 { [false, true] } else { [true, false] } {
                let watchers = case.then(|| watch(&addr));
                let f0 = watchers.as_ref().map(|w| w.frames.load(Ordering::Relaxed)).unwrap_or(0);
                let (cpu0, b0) = (cpu_seconds(view.0.id()), browser_cpu_seconds());
                let s = run(&mut ctrl, &mut wb, Timing::Lockstep, ticks as f64 * dt).unwrap();
                let cpu = (cpu_seconds(view.0.id()) - cpu0) / s.wall_time;
                let bcpu = (browser_cpu_seconds() - b0) / s.wall_time;
                if case {
                    let w = watchers.unwrap();
                    row.frames_per_page_per_s =
                        (w.frames.load(Ordering::Relaxed) - f0) as f64 / s.wall_time / pages.max(1) as f64;
                    (row.lockstep_tps_pages, row.view_cpu_pages, row.browser_cpu) = (s.ticks_per_second, cpu, bcpu);
                    w.stop();
                } else {
                    (row.lockstep_tps_0, row.view_cpu_0) = (s.ticks_per_second, cpu);
                }
            }
            row.ratio = row.lockstep_tps_pages / row.lockstep_tps_0;
        }
    }
    // Real time: the robot at 1 kHz, its view, the controller following its ticks.
    {
        let rt =
            ServedRobot::start(exe, |t| t.replacen("clock = \"lockstep\"", "clock = \"realtime\"", 1), Stdio::null())
                .unwrap();
        let (_view, addr, _conf) = view_process(exe, &rt, "r");
        let mut wb = remote_icub(&rt.net, "/icubSim", "/wbc").unwrap();
        let mut monitor = RobotMonitor::connect(&rt.net, "/icubSim", "/benchmon").unwrap();
        let mut ctrl = GravityCompensation::new(GravityCompConfig::default());
        run(&mut ctrl, &mut wb, Timing::Follow { period: 0.001 }, 1.0).unwrap();
        for (r, row) in out.iter_mut().enumerate() {
            for case in if r % 2 == 0 { [false, true] } else { [true, false] } {
                let watchers = case.then(|| watch(&addr));
                let (late0, ticks0) = late_ticks(&mut monitor);
                run(&mut ctrl, &mut wb, Timing::Follow { period: 0.001 }, seconds).unwrap();
                let (late1, ticks1) = late_ticks(&mut monitor);
                if case {
                    (row.late_pages, row.ticks_pages) = (late1 - late0, ticks1 - ticks0);
                } else {
                    (row.late_0, row.ticks_0) = (late1 - late0, ticks1 - ticks0);
                }
                if let Some(w) = watchers {
                    w.stop();
                }
            }
        }
    }
    let pages = pages + browser.is_some() as usize;
    if json {
        println!("{}", serde_json::json!({ "pages": pages, "rounds": out }));
        return;
    }
    println!(
        "| round | lockstep ticks/s, 0 pages | {pages} pages | ratio | real time: late ticks, 0 pages | {pages} pages | view CPU, 0 pages | {pages} pages | per page | browser CPU | frames/s per page |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for (k, r) in out.iter().enumerate() {
        println!(
            "| {} | {:.0} | {:.0} | {:.3} | {} of {} | {} of {} | {:.1} % | {:.1} % | {:.2} % | {:.1} % | {:.1} |",
            k + 1,
            r.lockstep_tps_0,
            r.lockstep_tps_pages,
            r.ratio,
            r.late_0,
            r.ticks_0,
            r.late_pages,
            r.ticks_pages,
            100.0 * r.view_cpu_0,
            100.0 * r.view_cpu_pages,
            100.0 * (r.view_cpu_pages - r.view_cpu_0) / pages as f64,
            100.0 * r.browser_cpu,
            r.frames_per_page_per_s
        );
    }
    let mut ratios: Vec<f64> = out.iter().map(|r| r.ratio).collect();
    ratios.sort_by(f64::total_cmp);
    let median = ratios.get(ratios.len() / 2).copied().unwrap_or(f64::NAN);
    let (late0, late1): (u64, u64) = (out.iter().map(|r| r.late_0).sum(), out.iter().map(|r| r.late_pages).sum());
    println!(
        "median ratio {median:.3} (goal ≥ 0.95: {}); late ticks in all {late0} without pages, {late1} with (goal: no more: {})",
        if median >= 0.95 { "met" } else { "NOT met" },
        if late1 <= late0 { "met" } else { "NOT met" }
    );
}
