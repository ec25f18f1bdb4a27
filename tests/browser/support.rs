//! What every browser test shares: the fixture paths, one test at a time ([`SERIAL`]), a fresh
//! server and a headless Chromium session per test ([`start`], [`Harness`]), and the small
//! actions and reads the tests are written in (open a page, wait for a script, click, drag on
//! the editor canvas, type keys, take a screenshot, count a colour's pixels).

use std::io::{BufRead, BufReader};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fantoccini::actions::{
    InputSource, KeyAction, KeyActions, MOUSE_BUTTON_LEFT, MouseActions, PointerAction,
};
use fantoccini::{Client, ClientBuilder, Locator};
use serde_json::{Value, json};

pub(crate) fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

/// The fixture scene (scene.json, view0.png, view1.png) and demo instruction (instruction.json,
/// instruction.png): the shared MetaWorld coffee-push fixture when it is there, else the
/// repository's own push-button task. Canonical, since chromedriver only accepts canonical
/// paths for file inputs.
pub(crate) fn scene_dir() -> PathBuf {
    let shared = root().join("../shared/fixtures/metaworld/coffee-push-v3/seed101");
    let dir = if shared.exists() {
        shared
    } else {
        root().join("fixtures/tasks/push-button/scene")
    };
    dir.canonicalize().unwrap_or(dir)
}

pub(crate) fn instruction_dir() -> PathBuf {
    let shared = root().join("../shared/fixtures/metaworld/coffee-push-v3/demo");
    let dir = if shared.exists() {
        shared
    } else {
        root().join("fixtures/tasks/push-button")
    };
    dir.canonicalize().unwrap_or(dir)
}

/// Browser sessions are heavy on a small machine: one test at a time.
pub(crate) static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// chromedriver in its own process group: Chromium is its child, and killing only chromedriver
/// (a test that panicked never closed its session) would leave the browser running.
struct DriverGroup(Child);

impl Drop for DriverGroup {
    fn drop(&mut self) {
        let _ = Command::new("kill")
            .args(["-TERM", "--", &format!("-{}", self.0.id())])
            .status();
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

pub(crate) struct Harness {
    pub(crate) base: String,
    pub(crate) http: reqwest::Client,
    pub(crate) browser: Client,
    _server: Killed,
    _driver: DriverGroup,
    _dir: tempfile::TempDir,
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

fn start_server(dir: &Path) -> (Killed, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_crossinstruct"))
        .arg("serve")
        .arg("--addr")
        .arg("127.0.0.1:0")
        .arg("--data-dir")
        .arg(dir.join("data"))
        .env_remove("CROSSINSTRUCT_API_TOKEN")
        .env("CROSSINSTRUCT_STATIC_DIR", root().join("static"))
        .stdout(Stdio::piped())
        .stderr(Stdio::from(
            std::fs::File::create(dir.join("server.log")).expect("log file"),
        ))
        .spawn()
        .expect("start crossinstruct");
    let stdout = child.stdout.take().expect("stdout");
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if let Some(url) = line.strip_prefix("listening on ") {
                let _ = tx.send(url.trim().to_string());
            }
        }
    });
    let base = rx
        .recv_timeout(Duration::from_secs(60))
        .expect("the server printed its URL");
    (Killed(child), base)
}

pub(crate) async fn start() -> Harness {
    // reqwest and fantoccini share rustls built without a default provider (the pipeline's
    // choice, unified by cargo): install one; a second install is a harmless error.
    #[allow(deprecated)]
    let _ = rustls::crypto::ring::default_provider().install_default();
    let bundle = root().join("static/pkg/crossinstruct_frontend_bg.wasm");
    assert!(
        bundle.exists(),
        "no WASM bundle at {}: run `cargo xtask bundle` (cargo xtask test does)",
        bundle.display()
    );
    let dir = tempfile::tempdir().expect("temp dir");
    let (server, base) = start_server(dir.path());
    let port = free_port();
    let driver = Command::new("/usr/bin/chromedriver")
        .process_group(0)
        .arg(format!("--port={port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("start chromedriver (apt-get install chromium-driver)");
    let driver = DriverGroup(driver);
    let profile = dir.path().join("chromium-profile");
    let caps: serde_json::Map<String, Value> = serde_json::from_value(json!({
        "browserName": "chrome",
        "goog:chromeOptions": {
            "binary": "/usr/bin/chromium",
            "args": [
                "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--disable-quic", "--no-first-run", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", "--window-size=1280,800",
                format!("--user-data-dir={}", profile.display()),
            ]
        }
    }))
    .expect("capabilities");
    let deadline = Instant::now() + Duration::from_secs(30);
    let browser = loop {
        let attempt = ClientBuilder::rustls()
            .expect("rustls")
            .capabilities(caps.clone())
            .connect(&format!("http://127.0.0.1:{port}"))
            .await;
        match attempt {
            Ok(c) => break c,
            Err(e) if Instant::now() < deadline => {
                let _ = e;
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
            Err(e) => panic!("could not start a browser session: {e}"),
        }
    };
    let h = Harness {
        base,
        http: reqwest::Client::new(),
        browser,
        _server: server,
        _driver: driver,
        _dir: dir,
    };
    h.set_viewport(1280, 800).await;
    h
}

impl Harness {
    /// Sizes the window so the page itself (the viewport) is `width × height`: the window size
    /// includes the browser's own frame, even headless.
    pub(crate) async fn set_viewport(&self, width: u32, height: u32) {
        self.browser
            .set_window_size(width, height)
            .await
            .expect("window size");
        let frame = self
            .browser
            .execute(
                "return [window.outerWidth - window.innerWidth, window.outerHeight - window.innerHeight]",
                vec![],
            )
            .await
            .expect("frame size");
        let extra = |i: usize| frame[i].as_u64().unwrap_or(0) as u32;
        self.browser
            .set_window_size(width + extra(0), height + extra(1))
            .await
            .expect("window size");
    }

    /// Ends the browser session cleanly (the process group kill is the fallback).
    pub(crate) async fn finish(self) {
        let _ = self.browser.clone().close().await;
    }

    pub(crate) fn url(&self, path: &str) -> String {
        format!("{}{}", self.base, path)
    }

    pub(crate) async fn api(
        &self,
        method: reqwest::Method,
        path: &str,
        body: Option<Value>,
    ) -> (u16, Value) {
        let mut rb = self.http.request(method, self.url(path));
        if let Some(b) = body {
            rb = rb.json(&b);
        }
        let r = rb.send().await.expect("api call");
        let status = r.status().as_u16();
        let text = r.text().await.unwrap_or_default();
        (status, serde_json::from_str(&text).unwrap_or(Value::Null))
    }

    pub(crate) async fn upload(&self, path: &Path) -> Value {
        let bytes = std::fs::read(path).expect("fixture image");
        let r = self
            .http
            .post(self.url("/api/images"))
            .header("content-type", "image/png")
            .body(bytes)
            .send()
            .await
            .expect("upload");
        assert_eq!(r.status().as_u16(), 201, "image upload");
        r.json().await.expect("image json")
    }

    /// The fixture scene and demo instruction, created through the API.
    pub(crate) async fn fixture_scene_and_instruction(&self) -> (String, String) {
        let seed = scene_dir();
        let mut scene: Value = serde_json::from_str(
            &std::fs::read_to_string(seed.join("scene.json")).expect("scene.json"),
        )
        .expect("scene json");
        if let Some(views) = scene["views"].as_array_mut() {
            for view in views {
                let file = view["image"].as_str().expect("image name").to_string();
                let image = self.upload(&seed.join(file)).await;
                let obj = view.as_object_mut().expect("view");
                obj.remove("image");
                obj.insert("image_id".into(), image["id"].clone());
            }
        }
        let (status, scene) = self
            .api(reqwest::Method::POST, "/api/scenes", Some(scene))
            .await;
        assert_eq!(status, 201, "scene: {scene}");
        let demo = instruction_dir();
        let mut ins: Value = serde_json::from_str(
            &std::fs::read_to_string(demo.join("instruction.json")).expect("instruction.json"),
        )
        .expect("instruction json");
        let image = self.upload(&demo.join("instruction.png")).await;
        let obj = ins.as_object_mut().expect("instruction");
        obj.remove("image");
        obj.insert("image_id".into(), image["id"].clone());
        let (status, ins) = self
            .api(reqwest::Method::POST, "/api/instructions", Some(ins))
            .await;
        assert_eq!(status, 201, "instruction: {ins}");
        (
            scene["id"].as_str().expect("scene id").to_string(),
            ins["id"].as_str().expect("instruction id").to_string(),
        )
    }

    /// Uploads the fixture's instruction image, starts a new instruction on it in the editor
    /// and waits until the editor shows it.
    pub(crate) async fn new_instruction_on_fixture_image(&self) -> Value {
        let image = self
            .upload(&instruction_dir().join("instruction.png"))
            .await;
        self.open("#/editor").await;
        self.click("#new-instruction").await;
        self.wait_js(
            "return !!document.querySelector('#image-grid [data-image-id]')",
            20,
        )
        .await;
        self.click(&format!(
            "#image-grid [data-image-id='{}']",
            image["id"].as_str().expect("id")
        ))
        .await;
        self.wait_js("return document.getElementById('editor-empty').hidden", 10)
            .await;
        image
    }

    pub(crate) async fn open(&self, hash: &str) {
        self.browser
            .goto(&self.url(&format!("/{hash}")))
            .await
            .expect("goto");
        self.wait_js("return document.body.dataset.ready === 'true'", 30)
            .await;
    }

    pub(crate) async fn js(&self, script: &str) -> Value {
        self.browser
            .execute(script, vec![])
            .await
            .unwrap_or_else(|e| panic!("script {script:?}: {e}"))
    }

    /// Waits until `script` returns true.
    pub(crate) async fn wait_js(&self, script: &str, seconds: u64) {
        let deadline = Instant::now() + Duration::from_secs(seconds);
        loop {
            if self.js(script).await == Value::Bool(true) {
                return;
            }
            if Instant::now() > deadline {
                let status = self
                    .js("return document.getElementById('status')?.textContent || ''")
                    .await;
                panic!("timed out waiting for {script:?}; status line: {status}");
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }

    pub(crate) async fn attr(&self, id: &str, name: &str) -> String {
        self.js(&format!(
            "return document.getElementById('{id}')?.getAttribute('{name}') || ''"
        ))
        .await
        .as_str()
        .unwrap_or_default()
        .to_string()
    }

    pub(crate) async fn click(&self, css: &str) {
        self.browser
            .find(Locator::Css(css))
            .await
            .unwrap_or_else(|e| panic!("find {css}: {e}"))
            .click()
            .await
            .unwrap_or_else(|e| panic!("click {css}: {e}"));
    }

    /// A real pointer drag on the editor canvas, between offsets from its centre.
    pub(crate) async fn drag_on_canvas(&self, from: (f64, f64), to: (f64, f64)) {
        let canvas = self
            .browser
            .find(Locator::Id("editor-canvas"))
            .await
            .expect("canvas");
        let mut mouse = MouseActions::new("mouse".into())
            .then(PointerAction::MoveToElement {
                element: canvas,
                duration: None,
                x: from.0,
                y: from.1,
            })
            .then(PointerAction::Down {
                button: MOUSE_BUTTON_LEFT,
            });
        let steps = 12;
        for _ in 0..steps {
            mouse = mouse.then(PointerAction::MoveBy {
                duration: Some(Duration::from_millis(10)),
                x: ((to.0 - from.0) / f64::from(steps)).round(),
                y: ((to.1 - from.1) / f64::from(steps)).round(),
            });
        }
        mouse = mouse.then(PointerAction::Up {
            button: MOUSE_BUTTON_LEFT,
        });
        self.browser.perform_actions(mouse).await.expect("drag");
    }

    pub(crate) async fn click_on_canvas(&self, at: (f64, f64)) {
        let canvas = self
            .browser
            .find(Locator::Id("editor-canvas"))
            .await
            .expect("canvas");
        let mouse = MouseActions::new("mouse".into())
            .then(PointerAction::MoveToElement {
                element: canvas,
                duration: None,
                x: at.0,
                y: at.1,
            })
            .then(PointerAction::Down {
                button: MOUSE_BUTTON_LEFT,
            })
            .then(PointerAction::Up {
                button: MOUSE_BUTTON_LEFT,
            });
        self.browser.perform_actions(mouse).await.expect("click");
    }

    pub(crate) async fn keys(&self, chord: &[char]) {
        let mut k = KeyActions::new("keyboard".into());
        for c in chord {
            k = k.then(KeyAction::Down { value: *c });
        }
        for c in chord.iter().rev() {
            k = k.then(KeyAction::Up { value: *c });
        }
        self.browser.perform_actions(k).await.expect("keys");
    }

    pub(crate) async fn screenshot(&self, name: &str) {
        let dir = root().join("target/screenshots");
        std::fs::create_dir_all(&dir).expect("screenshot dir");
        let png = self.browser.screenshot().await.expect("screenshot");
        std::fs::write(dir.join(name), png).expect("write screenshot");
    }
}

/// Counts pixels of a canvas within `tolerance` of an RGB colour.
pub(crate) async fn count_colour(h: &Harness, canvas_id: &str, rgb: [u8; 3], tolerance: u8) -> u64 {
    let script = format!(
        "const c = document.getElementById('{canvas_id}'); if (!c) return -1;
         const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data; let n = 0;
         for (let i = 0; i < d.length; i += 4) {{
           if (Math.abs(d[i] - {r}) <= {t} && Math.abs(d[i+1] - {g}) <= {t} && Math.abs(d[i+2] - {b}) <= {t}) n++;
         }} return n;",
        r = rgb[0],
        g = rgb[1],
        b = rgb[2],
        t = tolerance
    );
    h.js(&script).await.as_i64().unwrap_or(-1).max(0) as u64
}
