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

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use axum::body::Bytes;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::State;
use axum::http::{header, StatusCode, Uri};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Router;
use devices::interfaces::{AxisInfo, Encoders, TorqueControl};
use devices::nwc::{
    Network, RemoteBaseState, RemoteControlBoard, RemoteParams, RemoteSensorParams, RemoteSensors, RobotMonitor,
};
use devices::Device;
use tokio::sync::watch;

/// How long a page may leave a frame unread before it is dropped.
pub const SEND_TIMEOUT: Duration = Duration::from_secs(2);

/// The most frames a second a page is sent.
pub const MAX_RATE_HZ: f64 = 60.0;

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
}

impl Default for ViewConfig {
    fn default() -> Self {
        ViewConfig {
            bind: "127.0.0.1:8080".parse().expect("an address"),
            robot: "/icubSim".into(),
            local: "/wbcview".into(),
            rate_hz: MAX_RATE_HZ,
            urdf: None,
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
    /// How many of the joints each part has, in order.
    part_sizes: Vec<usize>,
    /// What this robot does not publish, and what the page therefore lacks.
    missing: Vec<String>,
    /// The feet the overlays have (sole frames).
    feet: Vec<String>,
}

/// What the sampler reads: the boards, and the other streams where the robot has them.
struct Sources {
    boards: Vec<RemoteControlBoard>,
    base: Option<RemoteBaseState>,
    /// Per foot of [`overlay::FEET`]: its F/T server and the sensor's index there.
    feet: Vec<Option<(RemoteSensors, usize)>>,
    monitor: RobotMonitor,
    overlay: Option<overlay::OverlayModel>,
    joints: usize,
}

struct Shared {
    hello: String,
    frames: watch::Receiver<Bytes>,
    urdf: PathBuf,
    package_root: Option<PathBuf>,
    pages: AtomicUsize,
}

/// A running view: dropping it stops the server and the sampler.
pub struct View {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    runtime: Option<tokio::runtime::Runtime>,
    sampler: Option<std::thread::JoinHandle<()>>,
    shared: Arc<Shared>,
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
        self.shared.pages.load(Ordering::SeqCst)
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
    let mut boards = Vec::new();
    let mut parts = Vec::new();
    for part in PARTS {
        let remote = format!("{}/{part}", cfg.robot);
        let served = net.client().and_then(|c| c.query(&format!("{remote}/rpc:i")).ok().flatten()).is_some();
        if !served {
            continue;
        }
        let b = RemoteControlBoard::connect(net, RemoteParams::new(&remote, &format!("{}/{part}", cfg.local)))
            .with_context(|| format!("connecting to {remote}"))?;
        boards.push(b);
        parts.push(part.to_string());
    }
    if boards.is_empty() {
        anyhow::bail!("{} serves none of the parts {PARTS:?}", cfg.robot);
    }
    let mut joints = Vec::new();
    for b in &boards {
        for a in 0..b.axes() {
            joints.push(b.axis_name(a).context("an axis name")?.to_string());
        }
    }
    // The base pose: the simulator's ground truth where the robot publishes it.
    let base_port = format!("{}/floating_base/state:o", cfg.robot);
    let published = net.client().and_then(|c| c.query(&base_port).ok().flatten()).is_some();
    let base = if published {
        Some(
            RemoteBaseState::connect(net, &base_port, &format!("{}/floating_base/state:i", cfg.local))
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
                RemoteSensors::connect(net, p).ok()
            })
            .flatten()
            .and_then(|s| {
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
    let estimated = base.is_none() && overlay.as_ref().is_some_and(|o| o.can_estimate_base());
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
        part_sizes: boards.iter().map(|b| b.axes()).collect(),
        parts,
        missing,
        feet: overlay.as_ref().map(|o| o.feet().iter().map(|f| f.to_string()).collect()).unwrap_or_default(),
    })?;
    let (tx, rx) = watch::channel(Bytes::new());
    let stop = Arc::new(AtomicBool::new(false));
    let sampler = {
        let stop = stop.clone();
        let period = Duration::from_secs_f64(1.0 / cfg.rate_hz);
        let sources = Sources { boards, base, feet, monitor, overlay, joints: joints.len() };
        std::thread::Builder::new()
            .name("wbc-view-sampler".into())
            .spawn(move || sample(sources, period, &tx, &stop))?
    };
    let package_root = package_root(&urdf);
    let shared = Arc::new(Shared { hello, frames: rx, urdf, package_root, pages: AtomicUsize::new(0) });
    let runtime =
        tokio::runtime::Builder::new_multi_thread().worker_threads(1).thread_name("wbc-view").enable_all().build()?;
    let listener = runtime
        .block_on(tokio::net::TcpListener::bind(cfg.bind))
        .with_context(|| format!("listening on {}", cfg.bind))?;
    let addr = listener.local_addr()?;
    let app = Router::new()
        .route("/ws", get(websocket))
        .route("/robot.urdf", get(urdf_file))
        .fallback(get(file))
        .with_state(shared.clone());
    let stop2 = stop.clone();
    runtime.spawn(async move {
        let until_stopped = async move {
            while !stop2.load(Ordering::SeqCst) {
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        };
        if let Err(e) = axum::serve(listener, app).with_graceful_shutdown(until_stopped).await {
            tracing::warn!("wbc view: the web server stopped: {e}");
        }
    });
    Ok(View { addr, stop, runtime: Some(runtime), sampler: Some(sampler), shared })
}

/// The sampler: the newest state of every board and stream, at most once a `period`, as one
/// frame.
fn sample(mut src: Sources, period: Duration, tx: &watch::Sender<Bytes>, stop: &AtomicBool) {
    let n = src.joints;
    let (mut q, mut tau) = (vec![0.0; n], vec![f64::NAN; n]);
    let mut scratch: Vec<Vec<f64>> = src.boards.iter().map(|b| vec![0.0; b.axes()]).collect();
    let mut ft: Vec<Option<[f64; 6]>> = vec![None; src.feet.len()];
    let mut next = Instant::now();
    while !stop.load(Ordering::SeqCst) {
        let mut lost = false;
        let mut time = f64::NAN;
        let mut k = 0;
        for (b, s) in src.boards.iter_mut().zip(&mut scratch) {
            match Encoders::encoders(b, s) {
                Ok(st) if st.is_valid() => time = if time.is_nan() { st.time } else { time.max(st.time) },
                Ok(_) => {}
                Err(_) => lost = true,
            }
            q[k..k + s.len()].copy_from_slice(s);
            match TorqueControl::torques(b, s) {
                Ok(_) => tau[k..k + s.len()].copy_from_slice(s),
                Err(_) => tau[k..k + s.len()].fill(f64::NAN),
            }
            k += s.len();
        }
        for (m, f) in ft.iter_mut().zip(&src.feet) {
            *m = f.as_ref().and_then(|(s, i)| {
                let mut w = [0.0; 6];
                s.ft_sensors()?.ft_measure(*i, &mut w).ok().map(|_| w)
            });
        }
        let sent_ms = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs_f64() * 1e3)
            .unwrap_or(0.0);
        let truth = src.base.as_ref().and_then(|b| match b.latest() {
            // Older than a second of wall time: the robot (or its publisher) went away.
            Ok(Some((s, _, age))) if age < Duration::from_secs(1) => Some(pose_of(&s)),
            Ok(_) => None,
            Err(_) => None,
        });
        if src.base.is_some() && truth.is_none() {
            lost = true;
        }
        let seen = src.monitor.poll().clone();
        let overlays =
            src.overlay.as_mut().map(|o| o.update(&q, truth.as_ref(), &ft, seen.push.as_ref(), time).clone());
        let (pose, estimated) = match (truth, overlays.as_ref().and_then(|o| o.base)) {
            (Some(p), _) => (Some(p), false),
            (None, Some((p, est))) => (Some(p), est),
            (None, None) => (None, false),
        };
        let status = src.monitor.fresh_status(Duration::from_secs(1)).cloned();
        let extras = frame::Extras {
            torques: Some(&tau),
            overlays: overlays.as_ref(),
            status: status.as_ref(),
            events: seen.last_event.as_deref().map(|t| (seen.events, t)),
            telemetry: None,
            base_estimated: estimated,
        };
        let bytes =
            frame::encode_state_with(&frame::StateFrame { lost, time, sent_ms, base: pose, joints: &q }, &extras);
        // Only the newest sample is kept: pages that lag skip to it. (Shared, not copied, by
        // every page.)
        tx.send_replace(Bytes::from(bytes));
        next += period;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else {
            next = now;
        }
    }
}

/// Position and quaternion (x y z w) of a base state's pose (roll, pitch, yaw: `R = Rz Ry Rx`).
fn pose_of(s: &devices::interfaces::BaseState) -> [f64; 7] {
    let v = &s.values;
    let q = nalgebra::UnitQuaternion::from_euler_angles(v[3], v[4], v[5]);
    [v[0], v[1], v[2], q.i, q.j, q.k, q.w]
}

/// `share/iCub` for a URDF under `share/iCub/robots/<name>/model.urdf` (its `package://iCub/`).
fn package_root(urdf: &Path) -> Option<PathBuf> {
    let robots = urdf.parent()?.parent()?;
    (robots.file_name()? == "robots").then(|| robots.parent().map(Path::to_path_buf)).flatten()
}

async fn websocket(ws: WebSocketUpgrade, State(shared): State<Arc<Shared>>) -> Response {
    ws.max_message_size(4096).on_upgrade(move |socket| page(socket, shared))
}

/// One page: the hello, then every new frame; any message from the page ends it (a page
/// only listens), as does a frame left unsent for [`SEND_TIMEOUT`].
async fn page(mut socket: WebSocket, shared: Arc<Shared>) {
    shared.pages.fetch_add(1, Ordering::SeqCst);
    let mut frames = shared.frames.clone();
    let _ = page_loop(&mut socket, &shared.hello, &mut frames).await;
    shared.pages.fetch_sub(1, Ordering::SeqCst);
}

async fn page_loop(
    socket: &mut WebSocket,
    hello: &str,
    frames: &mut watch::Receiver<Bytes>,
) -> Result<(), axum::Error> {
    socket.send(Message::Text(hello.to_string().into())).await?;
    loop {
        tokio::select! {
            changed = frames.changed() => {
                if changed.is_err() {
                    return Ok(()); // the view stopped
                }
                let bytes = frames.borrow_and_update().clone();
                let send = socket.send(Message::Binary(bytes));
                match tokio::time::timeout(SEND_TIMEOUT, send).await {
                    Ok(r) => r?,
                    Err(_) => return Ok(()), // a page that stopped reading
                }
            }
            incoming = socket.recv() => match incoming {
                Some(Ok(Message::Ping(_) | Message::Pong(_))) => {}
                // The page sends nothing: anything else (or garbage) ends this page only.
                _ => return Ok(()),
            },
        }
    }
}

async fn urdf_file(State(shared): State<Arc<Shared>>) -> Response {
    match read_file(shared.urdf.clone()).await {
        Ok(b) => ([(header::CONTENT_TYPE, "application/xml")], b).into_response(),
        Err(e) => (StatusCode::NOT_FOUND, format!("the URDF: {e}")).into_response(),
    }
}

/// The embedded files, and the model's meshes under `/pkg/iCub/`.
async fn file(State(shared): State<Arc<Shared>>, uri: Uri) -> Response {
    let path = uri.path();
    if let Some(a) = assets::find(path) {
        return ([(header::CONTENT_TYPE, a.mime)], a.bytes).into_response();
    }
    if let Some(rel) = path.strip_prefix("/pkg/iCub/") {
        let Some(root) = &shared.package_root else {
            return (StatusCode::NOT_FOUND, "the URDF is not in an iCub package directory").into_response();
        };
        let Some(file) = mesh_path(root, rel) else {
            return (StatusCode::FORBIDDEN, "only the model's meshes are served").into_response();
        };
        return match read_file(file).await {
            Ok(b) => ([(header::CONTENT_TYPE, "application/octet-stream")], b).into_response(),
            Err(_) => (StatusCode::NOT_FOUND, format!("{rel}: no such mesh")).into_response(),
        };
    }
    (StatusCode::NOT_FOUND, format!("{path}: not here")).into_response()
}

/// A file's bytes, read off the server's I/O thread.
async fn read_file(path: PathBuf) -> std::io::Result<Vec<u8>> {
    tokio::task::spawn_blocking(move || std::fs::read(path)).await.map_err(std::io::Error::other)?
}

/// A mesh file under `root` for the URL path `rel`: plain components only (no `..`, no
/// absolute parts), under `meshes/`, with a mesh's extension.
fn mesh_path(root: &Path, rel: &str) -> Option<PathBuf> {
    let parts: Vec<&str> = rel.split('/').collect();
    let plain = |p: &&str| !p.is_empty() && *p != "." && *p != ".." && !p.contains('\\');
    if parts.first() != Some(&"meshes") || !parts.iter().all(plain) {
        return None;
    }
    let ext = rel.rsplit('.').next()?.to_ascii_lowercase();
    if !["stl", "dae", "obj", "png", "jpg"].contains(&ext.as_str()) {
        return None;
    }
    Some(parts.iter().fold(root.to_path_buf(), |p, c| p.join(c)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_model_s_meshes_are_served() {
        let root = Path::new("/share/iCub");
        assert_eq!(mesh_path(root, "meshes/simmechanics/a.stl"), Some(root.join("meshes/simmechanics/a.stl")));
        for bad in [
            "../etc/passwd",
            "meshes/../../x.stl",
            "meshes/a.txt",
            "robots/x/model.urdf",
            "meshes//a.stl",
            "meshes/a\\..\\b.stl",
        ] {
            assert_eq!(mesh_path(root, bad), None, "{bad}");
        }
        assert_eq!(
            package_root(Path::new("/s/share/iCub/robots/iCubGazeboV2_5/model.urdf")),
            Some(PathBuf::from("/s/share/iCub"))
        );
        assert_eq!(package_root(Path::new("/tmp/model.urdf")), None);
    }
}
