//! Headless Chromium driven over the DevTools protocol, for the view's tests: one page, its
//! JavaScript evaluated, its screenshots as RGBA pixels.

use std::io::{BufRead, BufReader};
use std::net::TcpStream;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use base64::Engine;
use serde_json::{json, Value};
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

/// A Chromium process with one page open.
pub struct Browser {
    child: Child,
    ws: WebSocket<MaybeTlsStream<TcpStream>>,
    session: String,
    next_id: u64,
    _profile: test_support::process::TempDir,
}

/// An RGBA screenshot.
pub struct Shot {
    pub width: usize,
    pub height: usize,
    pub rgba: Vec<u8>,
}

impl Shot {
    /// Writes it as a PNG.
    pub fn save(&self, path: &std::path::Path) {
        let f = std::io::BufWriter::new(std::fs::File::create(path).expect("a file"));
        let mut enc = png::Encoder::new(f, self.width as u32, self.height as u32);
        enc.set_color(png::ColorType::Rgba);
        enc.set_depth(png::BitDepth::Eight);
        enc.write_header().expect("a header").write_image_data(&self.rgba).expect("the pixels");
    }

    /// The pixel at (x, y).
    pub fn at(&self, x: usize, y: usize) -> [u8; 3] {
        let i = 4 * (y * self.width + x);
        [self.rgba[i], self.rgba[i + 1], self.rgba[i + 2]]
    }
}

impl Browser {
    /// Starts headless Chromium (software WebGL: SwiftShader) with a `width`×`height` page
    /// at `url`.
    pub fn open(url: &str, width: u32, height: u32, tag: &str) -> Browser {
        let exe = test_support::refs::require_chromium();
        let profile = test_support::process::TempDir::new(&format!("chromium-{tag}"));
        let mut child = Command::new(exe)
            .args(test_support::refs::CHROMIUM_HEADLESS_FLAGS)
            .args([
                "--remote-debugging-port=0",
                &format!("--window-size={width},{height}"),
                &format!("--user-data-dir={}", profile.path().display()),
                "about:blank",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("starting chromium");
        // It says where its DevTools listen on stderr.
        let stderr = child.stderr.take().expect("piped");
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if let Some(at) = line.find("ws://") {
                    let _ = tx.send(line[at..].trim().to_string());
                }
            }
        });
        let ws_url = rx.recv_timeout(Duration::from_secs(30)).expect("chromium's DevTools address");
        let (ws, _) = tungstenite::connect(ws_url.as_str()).expect("connecting to chromium's DevTools");
        let mut b = Browser { child, ws, session: String::new(), next_id: 1, _profile: profile };
        let target = b.call(None, "Target.createTarget", json!({ "url": "about:blank" }));
        let id = target["targetId"].as_str().expect("a target").to_string();
        let attached = b.call(None, "Target.attachToTarget", json!({ "targetId": id, "flatten": true }));
        b.session = attached["sessionId"].as_str().expect("a session").to_string();
        b.page(
            "Emulation.setDeviceMetricsOverride",
            json!({ "width": width, "height": height, "deviceScaleFactor": 1, "mobile": false }),
        );
        b.page("Page.navigate", json!({ "url": url }));
        b
    }

    /// Sends a command (to the page's session, or the browser's) and waits for its result.
    fn call(&mut self, session: Option<&str>, method: &str, params: Value) -> Value {
        let id = self.next_id;
        self.next_id += 1;
        let mut msg = json!({ "id": id, "method": method, "params": params });
        if let Some(s) = session {
            msg["sessionId"] = json!(s);
        }
        self.ws.send(Message::Text(msg.to_string().into())).expect("sending to chromium");
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            assert!(Instant::now() < deadline, "chromium did not answer {method}");
            let m = self.ws.read().expect("reading from chromium");
            let Message::Text(t) = m else { continue };
            let v: Value = serde_json::from_str(&t).expect("DevTools JSON");
            if v["id"].as_u64() == Some(id) {
                assert!(v.get("error").is_none(), "{method}: {}", v["error"]);
                return v["result"].clone();
            }
        }
    }

    /// A command to the page.
    pub fn page(&mut self, method: &str, params: Value) -> Value {
        let s = self.session.clone();
        self.call(Some(&s), method, params)
    }

    /// The value of a JavaScript expression in the page (JSON-serializable).
    pub fn eval(&mut self, expr: &str) -> Value {
        let r = self.page("Runtime.evaluate", json!({ "expression": expr, "returnByValue": true }));
        assert!(r.get("exceptionDetails").is_none(), "{expr}: {}", r["exceptionDetails"]);
        r["result"]["value"].clone()
    }

    /// Waits until `expr` is true in the page.
    pub fn wait_for(&mut self, expr: &str, timeout: Duration) {
        let t0 = Instant::now();
        while self.eval(&format!("Boolean({expr})")) != json!(true) {
            assert!(t0.elapsed() < timeout, "the page never had {expr}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// A screenshot of the page.
    pub fn screenshot(&mut self) -> Shot {
        let r = self.page("Page.captureScreenshot", json!({ "format": "png" }));
        let png = base64::engine::general_purpose::STANDARD.decode(r["data"].as_str().expect("data")).expect("base64");
        let mut dec = png::Decoder::new(std::io::Cursor::new(png));
        dec.set_transformations(png::Transformations::normalize_to_color8() | png::Transformations::ALPHA);
        let mut reader = dec.read_info().expect("a PNG");
        let mut buf = vec![0; reader.output_buffer_size().expect("a size")];
        let info = reader.next_frame(&mut buf).expect("a frame");
        buf.truncate(info.buffer_size());
        assert_eq!(info.color_type, png::ColorType::Rgba);
        Shot { width: info.width as usize, height: info.height as usize, rgba: buf }
    }
}

impl Drop for Browser {
    /// Closes the browser through DevTools, so that its renderer and GPU processes end with
    /// it (killing the main process alone leaves them drawing on for a while, on the CPU the
    /// next test measures), and kills it if it has not ended within 10 s.
    fn drop(&mut self) {
        let msg = json!({ "id": self.next_id, "method": "Browser.close", "params": {} });
        let _ = self.ws.send(Message::Text(msg.to_string().into()));
        let deadline = Instant::now() + Duration::from_secs(10);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
