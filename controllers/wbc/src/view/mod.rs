//! `wbc view`: a web page that shows a served robot in 3D, fed from its ports.
//!
//! The server joins the YARP network as a reader like any other: it subscribes to the
//! robot's control boards' state streams (their `stateExt:o`), samples the newest state at
//! most 60 times a second on a thread of its own, and pushes each sample to every connected
//! page over a WebSocket as one compact binary frame ([`frame`]). A sample replaces the
//! previous one (a `watch` channel): a slow page gets the newest frame, never a queue, and a
//! page that stops reading for [`SEND_TIMEOUT`] is dropped. It sends the robot nothing and
//! never asks it anything in its loop (only the boards' axis names, once, at connection).
//!
//! The HTTP and WebSocket server is axum (tokio's own project, HTTP/1 and WebSocket only):
//! the page, its script and the pinned three.js and urdf-loader files are embedded in the
//! binary ([`assets`]); the URDF and its meshes are read from the iCub model's directory (the
//! `icub-models` package's `share/iCub`), so nothing is fetched from elsewhere.

pub mod assets;
pub mod frame;
pub mod overlay;
pub mod replay;
pub mod sampler;
pub mod server;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use axum::body::Bytes;
use devices::interfaces::AxisInfo;
use devices::nwc::{
    Network, RemoteBaseState, RemoteControlBoard, RemoteParams, RemoteSensorParams, RemoteSensors, RobotMonitor,
};
use devices::proto::status::monitor_port;
use devices::Device;
use tokio::sync::watch;

pub use server::SEND_TIMEOUT;

pub use frame::MAX_RATE_HZ;

/// What `wbc view` shows and where it listens.
#[derive(Clone, Debug)]
pub struct ViewConfig {
    /// Address of the web server (default 127.0.0.1:8080; `0.0.0.0:…` exposes it).
    pub bind: SocketAddr,
    /// The robot's port prefix (e.g. `/icubSim`).
    pub robot: String,
    /// Our ports' prefix.
    pub local: String,
    /// Frames a second sent to the pages (at most [`MAX_RATE_HZ`]).
    pub rate_hz: f64,
    /// The URDF drawn (default: the iCub model, as the controllers find it).
    pub urdf: Option<PathBuf>,
    /// A run's telemetry port ([`devices::telemetry`]), looked for once a second until found.
    pub telemetry: String,
}

impl Default for ViewConfig {
    fn default() -> Self {
        ViewConfig {
            bind: "127.0.0.1:8080".parse().expect("an address"),
            robot: "/icubSim".into(),
            local: "/wbcview".into(),
            rate_hz: MAX_RATE_HZ,
            urdf: None,
            telemetry: devices::telemetry::DEFAULT_PORT.into(),
        }
    }
}

/// The parts a view looks for under the robot's prefix, in iCub's names.
pub const PARTS: [&str; 6] = ["torso", "head", "left_arm", "right_arm", "left_leg", "right_leg"];

/// What the pages are told once, as they connect (JSON text).
#[derive(Clone, Debug, serde::Serialize)]
struct Hello {
    kind: &'static str,
    robot: String,
    joints: Vec<String>,
    base: String,
    parts: Vec<String>,
    /// Each part's joints: indices into `joints`.
    part_joints: Vec<Vec<usize>>,
    /// What this robot does not publish, and what the page therefore lacks.
    missing: Vec<String>,
    /// The feet the overlays have (sole frames).
    feet: Vec<String>,
}

/// A running view: dropping it stops the server and the sampler.
pub struct View {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    runtime: Option<tokio::runtime::Runtime>,
    sampler: Option<std::thread::JoinHandle<()>>,
    shared: Arc<server::Shared>,
    /// Keeps a replay's (empty) frame channel open: its pages stay connected.
    _frames: Option<watch::Sender<Bytes>>,
}

impl View {
    /// Where the server listens.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The page's address.
    pub fn url(&self) -> String {
        format!("http://{}/", self.addr)
    }

    /// Pages connected now.
    pub fn pages(&self) -> usize {
        self.shared.pages()
    }
}

impl Drop for View {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(s) = self.sampler.take() {
            let _ = s.join();
        }
        if let Some(rt) = self.runtime.take() {
            rt.shutdown_timeout(Duration::from_secs(1));
        }
    }
}

/// Serves a stored run's log for replay (see [`replay`]): no robot, the page plays the
/// frames itself. `cfg.urdf` (default: the iCub model) is drawn and gives the overlays.
pub fn start_replay(file: &std::path::Path, cfg: &ViewConfig) -> Result<View> {
    let urdf = match &cfg.urdf {
        Some(p) => p.clone(),
        None => wbi::icub::find_model(None, "iCubGazeboV2_5").context("finding the iCub model to draw")?,
    };
    let model = wbi::Model::from_urdf_file(&urdf, &wbi::ModelOptions::default());
    let mut missing = Vec::new();
    let run = replay::load(file, |joints| match model {
        Ok(m) => Some(overlay::OverlayModel::new(m, joints)),
        Err(e) => {
            missing.push(format!("overlays: {} does not load as a model ({e})", urdf.display()));
            None
        }
    })
    .with_context(|| format!("replaying {}", file.display()))?;
    let hello = serde_json::to_string(&serde_json::json!({
        "kind": "hello",
        "robot": run.name,
        "joints": run.joints,
        "base": "the run's own base pose (its controller's, in the WBI's world: the left sole at the start)",
        "parts": ["all"],
        "part_joints": [(0..run.joints.len()).collect::<Vec<_>>()],
        "missing": missing,
        "feet": overlay::FEET.iter().map(|f| f.0).collect::<Vec<_>>(),
        "replay": { "source": file.display().to_string(), "frames": run.frames, "rows": run.rows, "duration": run.duration },
    }))?;
    let (tx, rx) = watch::channel(Bytes::new());
    let stop = Arc::new(AtomicBool::new(false));
    let (addr, runtime, shared) = server::serve(hello, rx, urdf, cfg.bind, Some(Bytes::from(run.bytes)), &stop)?;
    Ok(View { addr, stop, runtime: Some(runtime), sampler: None, shared, _frames: Some(tx) })
}

/// Connects to the robot's parts found under `cfg.robot` and starts serving the page.
pub fn start(net: &Network, cfg: &ViewConfig) -> Result<View> {
    if !(cfg.rate_hz.is_finite() && cfg.rate_hz > 0.0 && cfg.rate_hz <= MAX_RATE_HZ) {
        anyhow::bail!("the frame rate {} Hz must be in (0, {MAX_RATE_HZ}]", cfg.rate_hz);
    }
    let urdf = match &cfg.urdf {
        Some(p) => p.clone(),
        None => wbi::icub::find_model(None, "iCubGazeboV2_5").context("finding the iCub model to draw")?,
    };
    std::fs::metadata(&urdf).with_context(|| format!("reading the URDF {}", urdf.display()))?;
    // The view's streams only need the newest message: `fast_tcp` (no acks for the robot to
    // read back).
    let params = |remote: &str, local: &str| {
        let mut p = RemoteParams::new(remote, local);
        p.state_carrier = Some("fast_tcp".into());
        p
    };
    let listed = |port: &str| net.client().and_then(|c| c.query(port).ok().flatten()).is_some();
    let mut boards = Vec::new();
    let mut parts = Vec::new();
    let mut part_joints: Vec<Vec<String>> = Vec::new();
    for part in PARTS {
        let remote = format!("{}/{part}", cfg.robot);
        if !listed(&format!("{remote}/rpc:i")) {
            continue;
        }
        let b = RemoteControlBoard::connect(net, params(&remote, &format!("{}/{part}", cfg.local)))
            .with_context(|| format!("connecting to {remote}"))?;
        part_joints.push((0..b.axes()).map(|a| b.axis_name(a).map(str::to_string)).collect::<Result<_, _>>()?);
        boards.push(b);
        parts.push(part.to_string());
    }
    if boards.is_empty() {
        anyhow::bail!("{} serves none of the parts {PARTS:?}", cfg.robot);
    }
    // One stream for the whole body where the robot serves it (ours: `all_joints`), instead of
    // one a part: the robot writes one message a tick for us, not five. It must carry every
    // part's joints.
    let all = format!("{}/all_joints", cfg.robot);
    if listed(&format!("{all}/rpc:i")) {
        let b = RemoteControlBoard::connect(net, params(&all, &format!("{}/all_joints", cfg.local)))
            .with_context(|| format!("connecting to {all}"))?;
        let names: Vec<String> = (0..b.axes()).map(|a| b.axis_name(a).map(str::to_string)).collect::<Result<_, _>>()?;
        if part_joints.iter().flatten().all(|j| names.contains(j)) {
            boards = vec![b];
        }
    }
    // Where the robot has them (ours), the streams' monitor twins: the same messages at most
    // every 10 ms, not every tick, so that watching costs the robot (and us) a hundred
    // messages a second a stream, not a thousand or more.
    let monitor = |port: &str| Some(monitor_port(&cfg.robot, port)).filter(|m| listed(m));
    for b in &mut boards {
        if let Some(m) = monitor(b.state_source()) {
            b.set_state_source(&m).with_context(|| format!("subscribing to {m}"))?;
        }
    }
    let mut joints = Vec::new();
    for b in &boards {
        for a in 0..b.axes() {
            joints.push(b.axis_name(a).context("an axis name")?.to_string());
        }
    }
    // Each part's joints, as indices into the frames' joints.
    let part_indices: Vec<Vec<usize>> = part_joints
        .iter()
        .map(|names| names.iter().filter_map(|n| joints.iter().position(|j| j == n)).collect())
        .collect();
    // The base pose: the simulator's ground truth where the robot publishes it.
    let base_port = format!("{}/floating_base/state:o", cfg.robot);
    let published = net.client().and_then(|c| c.query(&base_port).ok().flatten()).is_some();
    let base = if published {
        Some(
            RemoteBaseState::connect_with(
                net,
                &monitor(&base_port).unwrap_or_else(|| base_port.clone()),
                &format!("{}/floating_base/state:i", cfg.local),
                devices::nwc::Carrier::FastTcp,
            )
            .with_context(|| format!("subscribing to {base_port}"))?,
        )
    } else {
        None
    };
    let mut missing = Vec::new();
    let overlay = match wbi::Model::from_urdf_file(&urdf, &wbi::ModelOptions::default()) {
        Ok(m) => Some(overlay::OverlayModel::new(m, &joints)),
        Err(e) => {
            missing.push(format!("overlays: {} does not load as a model ({e})", urdf.display()));
            None
        }
    };
    let mut feet = Vec::new();
    for (server, (_, sensor)) in ["left_foot", "right_foot"].into_iter().zip(overlay::FEET) {
        let remote = format!("{}/{server}", cfg.robot);
        let listed = net.client().and_then(|c| c.query(&format!("{remote}/measures:o")).ok().flatten()).is_some();
        let found = listed
            .then(|| {
                let p = RemoteSensorParams {
                    remote: remote.clone(),
                    local: format!("{}/{server}", cfg.local),
                    timeout: 1.0,
                };
                RemoteSensors::connect_with(net, p, devices::nwc::Carrier::FastTcp).ok()
            })
            .flatten()
            .and_then(|mut s| {
                if let Some(m) = monitor(s.state_source()) {
                    s.set_stream_source(&m).ok()?;
                }
                let f = s.ft_sensors()?;
                let i = (0..f.ft_sensor_count()).find(|&i| f.ft_sensor_name(i).ok() == Some(sensor))?;
                Some((s, i))
            });
        if found.is_none() {
            missing.push(format!(
                "{remote}/measures:o with {sensor}: not served, so no contact force, CoP or support polygon for that foot"
            ));
        }
        feet.push(found);
    }
    let monitor = RobotMonitor::connect(net, &cfg.robot, &format!("{}/monitor", cfg.local))
        .with_context(|| format!("subscribing to {}'s status streams", cfg.robot))?;
    for m in monitor.missing() {
        missing.push(format!("{m}: not published by this robot"));
    }
    // Estimated only from both feet's F/T sensors (they decide the anchor foot).
    let estimated =
        base.is_none() && overlay.as_ref().is_some_and(|o| o.can_estimate_base()) && feet.iter().all(Option::is_some);
    if base.is_none() {
        missing.push(format!(
            "{base_port}: not published by this robot, so no ground truth: the base is {}",
            if estimated { "the WBI's estimate" } else { "drawn at a fixed height" }
        ));
    }
    let hello = serde_json::to_string(&Hello {
        kind: "hello",
        robot: cfg.robot.clone(),
        joints: joints.clone(),
        base: if base.is_some() {
            format!("the simulator's ground truth ({base_port})")
        } else if estimated {
            format!(
                "the WBI's estimate from leg kinematics and the feet's F/T sensors ({base_port} is not published): \
                 estimated"
            )
        } else {
            format!("not published by this robot ({base_port}) and not estimable: the root is drawn at a fixed height")
        },
        part_joints: part_indices,
        parts,
        missing,
        feet: overlay.as_ref().map(|o| o.feet().iter().map(|f| f.to_string()).collect()).unwrap_or_default(),
    })?;
    let (tx, rx) = watch::channel(Bytes::new());
    let stop = Arc::new(AtomicBool::new(false));
    let sampler = {
        let stop = stop.clone();
        let period = Duration::from_secs_f64(1.0 / cfg.rate_hz);
        let sources = sampler::Sources {
            boards,
            base,
            feet,
            monitor,
            overlay,
            joints: joints.len(),
            telemetry: (cfg.telemetry.clone(), None, None),
            net: net.clone(),
            local: cfg.local.clone(),
        };
        std::thread::Builder::new()
            .name("wbc-view-sampler".into())
            .spawn(move || sampler::sample(sources, period, &tx, &stop))?
    };
    let (addr, runtime, shared) = server::serve(hello, rx, urdf, cfg.bind, None, &stop)?;
    Ok(View { addr, stop, runtime: Some(runtime), sampler: Some(sampler), shared, _frames: None })
}
