//! The view's web server: the page, its scripts and the pinned libraries (embedded,
//! [`super::assets`]), the URDF and its meshes, a stored run's frames for a replay, and the
//! WebSocket that pushes each new frame to every page.
//!
//! axum (tokio's own project; HTTP/1 and WebSocket only, no other features) on a runtime
//! of one worker thread: a view serves a few pages, and its I/O must not take the robot's
//! cores.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use axum::body::Bytes;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::State;
use axum::http::{header, StatusCode, Uri};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Router;
use tokio::sync::watch;

use super::assets;

/// How long a page may leave a frame unread before it is dropped.
pub const SEND_TIMEOUT: Duration = Duration::from_secs(2);

/// What every request handler shares.
pub struct Shared {
    hello: String,
    frames: watch::Receiver<Bytes>,
    urdf: PathBuf,
    package_root: Option<PathBuf>,
    /// A replay's frames, each prefixed by its length (u32, little-endian).
    replay: Option<Bytes>,
    pages: AtomicUsize,
}

impl Shared {
    /// Pages connected now.
    pub fn pages(&self) -> usize {
        self.pages.load(Ordering::SeqCst)
    }
}

/// Starts serving on `bind`: `hello` to each page as it connects, then every frame `frames`
/// carries; `replay` at `/replay.bin`. Serves until `stop` is set.
pub fn serve(
    hello: String,
    frames: watch::Receiver<Bytes>,
    urdf: PathBuf,
    bind: SocketAddr,
    replay: Option<Bytes>,
    stop: &Arc<AtomicBool>,
) -> Result<(SocketAddr, tokio::runtime::Runtime, Arc<Shared>)> {
    let package_root = package_root(&urdf);
    let shared = Arc::new(Shared { hello, frames, urdf, package_root, replay, pages: AtomicUsize::new(0) });
    let runtime =
        tokio::runtime::Builder::new_multi_thread().worker_threads(1).thread_name("wbc-view").enable_all().build()?;
    let listener =
        runtime.block_on(tokio::net::TcpListener::bind(bind)).with_context(|| format!("listening on {bind}"))?;
    let addr = listener.local_addr()?;
    let app = Router::new()
        .route("/ws", get(websocket))
        .route("/robot.urdf", get(urdf_file))
        .route("/replay.bin", get(replay_file))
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
    Ok((addr, runtime, shared))
}

async fn replay_file(State(shared): State<Arc<Shared>>) -> Response {
    match &shared.replay {
        Some(b) => ([(header::CONTENT_TYPE, "application/octet-stream")], b.clone()).into_response(),
        None => (StatusCode::NOT_FOUND, "not a replay").into_response(),
    }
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
