//! Browser tests of the web UI: the real server (port 0, fresh data directory) driven through
//! headless Debian Chromium with chromedriver and fantoccini. Real pointer and key events draw
//! in the editor; jobs run on the fixture scene with the built-in planner. Screenshots go to
//! `target/screenshots/` so anyone can see what a user sees.
//!
//! Needs the WASM bundle in `static/pkg/` (`cargo xtask test` and `cargo xtask bundle` build it)
//! and `/usr/bin/chromium` + `/usr/bin/chromedriver` (`cargo xtask setup` installs them).

use std::io::{BufRead, BufReader};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fantoccini::actions::{
    InputSource, KeyAction, KeyActions, MOUSE_BUTTON_LEFT, MouseActions, PointerAction,
};
use fantoccini::key::Key;
use fantoccini::{Client, ClientBuilder, Locator};
use serde_json::{Value, json};

mod demo;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

/// The fixture scene (scene.json, view0.png, view1.png) and demo instruction (instruction.json,
/// instruction.png): the shared MetaWorld coffee-push fixture when it is there, else the
/// repository's own push-button task. Canonical, since chromedriver only accepts canonical
/// paths for file inputs.
fn scene_dir() -> PathBuf {
    let shared = root().join("../shared/fixtures/metaworld/coffee-push-v3/seed101");
    let dir = if shared.exists() {
        shared
    } else {
        root().join("fixtures/tasks/push-button/scene")
    };
    dir.canonicalize().unwrap_or(dir)
}

fn instruction_dir() -> PathBuf {
    let shared = root().join("../shared/fixtures/metaworld/coffee-push-v3/demo");
    let dir = if shared.exists() {
        shared
    } else {
        root().join("fixtures/tasks/push-button")
    };
    dir.canonicalize().unwrap_or(dir)
}

/// Browser sessions are heavy on a small machine: one test at a time.
static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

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

struct Harness {
    base: String,
    http: reqwest::Client,
    browser: Client,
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

async fn start() -> Harness {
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
    async fn set_viewport(&self, width: u32, height: u32) {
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
    async fn finish(self) {
        let _ = self.browser.clone().close().await;
    }

    fn url(&self, path: &str) -> String {
        format!("{}{}", self.base, path)
    }

    async fn api(&self, method: reqwest::Method, path: &str, body: Option<Value>) -> (u16, Value) {
        let mut rb = self.http.request(method, self.url(path));
        if let Some(b) = body {
            rb = rb.json(&b);
        }
        let r = rb.send().await.expect("api call");
        let status = r.status().as_u16();
        let text = r.text().await.unwrap_or_default();
        (status, serde_json::from_str(&text).unwrap_or(Value::Null))
    }

    async fn upload(&self, path: &Path) -> Value {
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
    async fn fixture_scene_and_instruction(&self) -> (String, String) {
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
    async fn new_instruction_on_fixture_image(&self) -> Value {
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

    async fn open(&self, hash: &str) {
        self.browser
            .goto(&self.url(&format!("/{hash}")))
            .await
            .expect("goto");
        self.wait_js("return document.body.dataset.ready === 'true'", 30)
            .await;
    }

    async fn js(&self, script: &str) -> Value {
        self.browser
            .execute(script, vec![])
            .await
            .unwrap_or_else(|e| panic!("script {script:?}: {e}"))
    }

    /// Waits until `script` returns true.
    async fn wait_js(&self, script: &str, seconds: u64) {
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

    async fn attr(&self, id: &str, name: &str) -> String {
        self.js(&format!(
            "return document.getElementById('{id}')?.getAttribute('{name}') || ''"
        ))
        .await
        .as_str()
        .unwrap_or_default()
        .to_string()
    }

    async fn click(&self, css: &str) {
        self.browser
            .find(Locator::Css(css))
            .await
            .unwrap_or_else(|e| panic!("find {css}: {e}"))
            .click()
            .await
            .unwrap_or_else(|e| panic!("click {css}: {e}"));
    }

    /// A real pointer drag on the editor canvas, between offsets from its centre.
    async fn drag_on_canvas(&self, from: (f64, f64), to: (f64, f64)) {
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

    async fn click_on_canvas(&self, at: (f64, f64)) {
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

    async fn keys(&self, chord: &[char]) {
        let mut k = KeyActions::new("keyboard".into());
        for c in chord {
            k = k.then(KeyAction::Down { value: *c });
        }
        for c in chord.iter().rev() {
            k = k.then(KeyAction::Up { value: *c });
        }
        self.browser.perform_actions(k).await.expect("keys");
    }

    async fn screenshot(&self, name: &str) {
        let dir = root().join("target/screenshots");
        std::fs::create_dir_all(&dir).expect("screenshot dir");
        let png = self.browser.screenshot().await.expect("screenshot");
        std::fs::write(dir.join(name), png).expect("write screenshot");
    }
}

/// Counts pixels of a canvas within `tolerance` of an RGB colour.
async fn count_colour(h: &Harness, canvas_id: &str, rgb: [u8; 3], tolerance: u8) -> u64 {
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

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn editor_draws_an_arrow_and_a_label_saves_and_finds_them_after_reload() {
    let _serial = SERIAL.lock().await;
    let h = start().await;
    h.new_instruction_on_fixture_image().await;

    // Arrow with the A shortcut, label with the T tool: real pointer and key events.
    h.keys(&['a']).await;
    h.wait_js(
        "return document.getElementById('editor-canvas').dataset.tool === 'arrow'",
        5,
    )
    .await;
    h.drag_on_canvas((-120.0, 40.0), (60.0, -30.0)).await;
    h.wait_js(
        "return document.getElementById('editor-canvas').dataset.strokes === '1'",
        5,
    )
    .await;
    h.click("#tool-text").await;
    h.click_on_canvas((-60.0, -100.0)).await;
    h.wait_js("return !document.getElementById('text-input').hidden", 5)
        .await;
    let input = h
        .browser
        .find(Locator::Id("text-input"))
        .await
        .expect("text field");
    input
        .send_keys(&format!("push the mug{}", char::from(Key::Enter)))
        .await
        .expect("type");
    h.wait_js(
        "return document.getElementById('editor-canvas').dataset.texts === '1'",
        5,
    )
    .await;

    // Undo removes the label, redo brings it back (Ctrl+Z, Ctrl+Shift+Z).
    let ctrl = char::from(Key::Control);
    let shift = char::from(Key::Shift);
    // Enter put the focus back on the canvas, so the shortcuts reach the editor.
    h.wait_js(
        "return document.activeElement === document.getElementById('editor-canvas')",
        5,
    )
    .await;
    h.keys(&[ctrl, 'z']).await;
    h.wait_js(
        "return document.getElementById('editor-canvas').dataset.texts === '0'",
        5,
    )
    .await;
    assert_eq!(h.attr("editor-canvas", "data-strokes").await, "1");
    h.keys(&[ctrl, shift, 'z']).await;
    h.wait_js(
        "return document.getElementById('editor-canvas').dataset.texts === '1'",
        5,
    )
    .await;

    // Save; the API has exactly what was drawn.
    h.js("const t = document.getElementById('instruction-title'); t.value = 'Push the mug right'; return true")
        .await;
    h.click("#save").await;
    h.wait_js("return location.hash.startsWith('#/editor/')", 10)
        .await;
    let (status, list) = h.api(reqwest::Method::GET, "/api/instructions", None).await;
    assert_eq!(status, 200);
    // The server may also hold demo instructions; ours is the one saved under our title.
    let items = list["items"].as_array().expect("items");
    let ours: Vec<&Value> = items
        .iter()
        .filter(|i| i["title"] == "Push the mug right")
        .collect();
    assert_eq!(ours.len(), 1, "{list}");
    let ins = ours[0];
    assert_eq!(ins["title"], "Push the mug right");
    assert_eq!(ins["strokes"].as_array().map(Vec::len), Some(1));
    assert_eq!(ins["strokes"][0]["kind"], "arrow");
    let points = ins["strokes"][0]["points"].as_array().expect("points");
    assert!(points.len() >= 2, "{points:?}");
    // The arrow went right and up on screen, so in the image too.
    let (first, last) = (&points[0], &points[points.len() - 1]);
    assert!(last[0].as_f64() > first[0].as_f64() && last[1].as_f64() < first[1].as_f64());
    assert_eq!(ins["texts"][0]["text"], "push the mug");
    h.wait_js(
        "return document.getElementById('editor-dirty').textContent === ''",
        5,
    )
    .await;
    h.screenshot("editor.png").await;

    // Reload: the instruction comes back from the server.
    h.browser.refresh().await.expect("reload");
    h.wait_js("return document.body.dataset.ready === 'true'", 30)
        .await;
    h.wait_js(
        "const c = document.getElementById('editor-canvas'); return c.dataset.strokes === '1' && c.dataset.texts === '1'",
        15,
    )
    .await;
    h.wait_js(
        "return Array.from(document.querySelectorAll('#instruction-list a')).some(a => a.textContent === 'Push the mug right')",
        10,
    )
    .await;

    // Tablet size still shows the whole toolbar and canvas.
    h.set_viewport(1024, 768).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let fits = h
        .js("const s = document.getElementById('save').getBoundingClientRect(); return s.right <= window.innerWidth && s.bottom <= window.innerHeight")
        .await;
    assert_eq!(
        fits,
        Value::Bool(true),
        "the Save button is on screen at 1024×768"
    );
    h.screenshot("editor-1024x768.png").await;
    h.finish().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_shows_its_stages_draws_its_plan_and_records_the_review() {
    let _serial = SERIAL.lock().await;
    let h = start().await;
    let (scene_id, _instruction_id) = h.fixture_scene_and_instruction().await;
    // Two clicks: the Jobs page preselects the newest instruction and scene; press Plan.
    h.open("#/jobs").await;
    h.wait_js(
        &format!("return document.getElementById('job-scene').value === '{scene_id}' && !!document.querySelector('#job-instructions input:checked')"),
        15,
    )
    .await;
    h.click("#job-submit").await;
    h.wait_js("return location.hash.startsWith('#/jobs/')", 10)
        .await;
    let job_id = h
        .js("return location.hash.split('/')[2]")
        .await
        .as_str()
        .expect("job id")
        .to_string();

    // Watch the stages until the job ends, remembering every state shown.
    let mut seen = std::collections::BTreeSet::new();
    let deadline = Instant::now() + Duration::from_secs(240);
    let status = loop {
        let states = h
            .js("return Array.from(document.querySelectorAll('#review-stages li')).map(l => l.dataset.stage + ':' + l.dataset.state)")
            .await;
        for s in states.as_array().into_iter().flatten() {
            seen.insert(s.as_str().unwrap_or_default().to_string());
        }
        let status = h.attr("page-review", "data-status").await;
        if matches!(status.as_str(), "succeeded" | "failed" | "cancelled") {
            break status;
        }
        assert!(
            Instant::now() < deadline,
            "job still {status}; seen {seen:?}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    assert!(
        seen.iter().any(|s| s.starts_with("reasoning:")),
        "stages are listed: {seen:?}"
    );
    let (_, job) = h
        .api(reqwest::Method::GET, &format!("/api/jobs/{job_id}"), None)
        .await;
    assert_eq!(job["status"].as_str(), Some(status.as_str()));
    if status != "succeeded" {
        // The page says why, in the server's words.
        let shown = h
            .js("return document.getElementById('review-error').textContent")
            .await;
        let error = job["error"].as_str().unwrap_or_default();
        h.screenshot("review.png").await;
        assert!(
            shown.as_str().unwrap_or_default().contains(error),
            "shown {shown} vs error {error}"
        );
        panic!("the built-in planner failed on the fixture scene: {error}");
    }
    // Every stage of the mode ends done.
    let states = h
        .js("return Array.from(document.querySelectorAll('#review-stages li')).map(l => l.dataset.state)")
        .await;
    let states: Vec<&str> = states
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(Value::as_str)
        .collect();
    assert_eq!(states, vec!["done"; 5], "seen on the way: {seen:?}");

    // The plan is drawn in every view and in 3D.
    h.wait_js("return !document.getElementById('plan-section').hidden", 20)
        .await;
    h.wait_js(
        "return document.querySelectorAll('#plan-views canvas').length === 2",
        10,
    )
    .await;
    h.wait_js(
        "return Array.from(document.querySelectorAll('#plan-views canvas')).every(c => +c.dataset.trajectory > 0)",
        10,
    )
    .await;
    for view in 0..2 {
        let id = format!("plan-view-{view}");
        let keypoints: u32 = h.attr(&id, "data-keypoints").await.parse().unwrap_or(0);
        assert!(keypoints > 0, "view {view} shows keypoints");
        let trajectory_pixels = count_colour(&h, &id, [0x00, 0xe5, 0xff], 12).await;
        let keypoint_pixels = count_colour(&h, &id, [0xff, 0x17, 0x44], 12).await;
        assert!(
            trajectory_pixels > 20,
            "view {view}: {trajectory_pixels} trajectory pixels"
        );
        assert!(
            keypoint_pixels > 10,
            "view {view}: {keypoint_pixels} keypoint pixels"
        );
    }
    let drawn: u32 = h.attr("plan-3d", "data-drawn").await.parse().unwrap_or(0);
    assert!(drawn > 1, "3D view draws the waypoints ({drawn})");
    let path_pixels = count_colour(&h, "plan-3d", [0xff, 0xd5, 0x4f], 10).await;
    assert!(path_pixels > 30, "3D path pixels: {path_pixels}");

    // The time slider moves the highlight in every view at once.
    let before = h
        .js("return document.getElementById('plan-view-0').toDataURL()")
        .await;
    h.js("const s = document.getElementById('time-slider'); s.value = String(Math.floor(s.max / 2)); s.dispatchEvent(new Event('input')); return true").await;
    let after = h
        .js("return document.getElementById('plan-view-0').toDataURL()")
        .await;
    assert_ne!(before, after, "the highlighted step moved");
    assert!(
        h.js("return document.getElementById('time-label').textContent")
            .await
            .as_str()
            .unwrap_or_default()
            .starts_with("step "),
    );
    h.screenshot("review.png").await;

    // Approve with a comment.
    h.js("document.getElementById('decision').value = 'approve'; document.getElementById('reviewer').value = 'Ana'; document.getElementById('comment').value = 'Looks right'; return true").await;
    h.click("#review-submit").await;
    h.wait_js(
        "return document.getElementById('review-form-message').textContent !== ''",
        10,
    )
    .await;
    let (status, reviews) = h
        .api(
            reqwest::Method::GET,
            &format!("/api/jobs/{job_id}/reviews"),
            None,
        )
        .await;
    assert_eq!(status, 200, "{reviews}");
    let text = reviews.to_string();
    assert!(
        text.contains("approve") && text.contains("Looks right"),
        "{text}"
    );
    h.wait_js(
        "return document.getElementById('review-history').dataset.count === '1'",
        10,
    )
    .await;
    h.finish().await;
}

/// A job on the push-button demo scene (loaded on first start), planned through the API and
/// waited for until it succeeded. Returns the job.
async fn demo_job(h: &Harness) -> Value {
    let (_, instructions) = h
        .api(reqwest::Method::GET, "/api/instructions?limit=100", None)
        .await;
    let (_, scenes) = h
        .api(reqwest::Method::GET, "/api/scenes?limit=100", None)
        .await;
    let named = |list: &Value, key: &str| {
        list["items"]
            .as_array()
            .into_iter()
            .flatten()
            .find(|i| i[key].as_str().is_some_and(|t| t.contains("push-button")))
            .cloned()
            .unwrap_or_else(|| panic!("the push-button demo {key}: {list}"))
    };
    let (instruction, scene) = (named(&instructions, "title"), named(&scenes, "name"));
    let (status, job) = h
        .api(
            reqwest::Method::POST,
            "/api/jobs",
            Some(json!({"instruction_ids": [instruction["id"]], "scene_id": scene["id"], "mode": "crossinstruct"})),
        )
        .await;
    assert_eq!(status, 202, "{job}");
    let id = job["id"].as_str().expect("job id").to_string();
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let (_, job) = h
            .api(reqwest::Method::GET, &format!("/api/jobs/{id}"), None)
            .await;
        match job["status"].as_str() {
            Some("succeeded") => return job,
            Some("failed" | "cancelled") => panic!("the demo job ended: {job}"),
            _ => {}
        }
        assert!(Instant::now() < deadline, "job still running: {job}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Opens a job's review page and waits for revision `revision` to be on screen and drawn.
async fn open_review(h: &Harness, job_id: &str, revision: u32) {
    h.open(&format!("#/jobs/{job_id}")).await;
    h.wait_js(
        &format!(
            "const b = document.getElementById('revision-status');
             return b.dataset.revision === '{revision}' && b.dataset.status !== ''
               && !document.getElementById('plan-section').hidden
               && Array.from(document.querySelectorAll('#plan-views canvas')).length > 0
               && Array.from(document.querySelectorAll('#plan-views canvas')).every(c => +c.dataset.trajectory > 0)"
        ),
        30,
    )
    .await;
}

/// The export link `key` as the page shows it: [href or "", data-href, aria-disabled, its
/// note].
async fn export_link(h: &Harness, key: &str) -> [String; 4] {
    let v = h
        .js(&format!(
            "const a = document.getElementById('export-{key}'); if (!a) return null;
             return [a.getAttribute('href') || '', a.dataset.href || '',
                     a.getAttribute('aria-disabled') || '',
                     a.parentElement.querySelector('.export-note')?.textContent || ''];"
        ))
        .await;
    let s = |i: usize| v[i].as_str().unwrap_or_default().to_string();
    assert!(v.is_array(), "no export link {key}");
    [s(0), s(1), s(2), s(3)]
}

/// GET of a path (an export link) without parsing: status and body bytes.
async fn fetch(h: &Harness, path: &str) -> (u16, Vec<u8>) {
    let r = h.http.get(h.url(path)).send().await.expect("get");
    let status = r.status().as_u16();
    (
        status,
        r.bytes().await.map(|b| b.to_vec()).unwrap_or_default(),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn approving_in_the_ui_updates_status_history_and_opens_the_robot_exports() {
    let _serial = SERIAL.lock().await;
    let h = start().await;
    let job = demo_job(&h).await;
    let id = job["id"].as_str().expect("id").to_string();
    open_review(&h, &id, 1).await;
    assert_eq!(h.attr("revision-status", "data-status").await, "pending");
    h.wait_js(
        "return document.getElementById('review-history').dataset.count === '0'",
        10,
    )
    .await;

    // Every format has its link for revision 1; the robot-facing ones wait for approval.
    let base = format!("/api/jobs/{id}/export");
    let [href, ..] = export_link(&h, "json").await;
    assert_eq!(href, format!("{base}?format=json&revision=1"));
    let [href, ..] = export_link(&h, "npz").await;
    assert_eq!(
        href,
        format!("{base}?format=npz&samples=100&correlated=false&revision=1")
    );
    for (key, query) in [
        ("csv", "format=csv"),
        ("ros2-json", "format=ros2&encoding=json"),
        ("ros2-yaml", "format=ros2&encoding=yaml"),
        ("rlbench", "format=rlbench"),
    ] {
        let [href, data_href, disabled, note] = export_link(&h, key).await;
        assert_eq!(href, "", "{key} is not a live link before approval");
        assert_eq!(data_href, format!("{base}?{query}&revision=1"));
        assert_eq!(disabled, "true", "{key}");
        assert_eq!(note, "approve this revision first", "{key}");
    }
    // The links are what the server serves: json works now, csv is refused until approval.
    let (status, body) = fetch(&h, &format!("{base}?format=json&revision=1")).await;
    assert_eq!(status, 200, "{}", String::from_utf8_lossy(&body));
    let (status, _) = fetch(&h, &format!("{base}?format=csv&revision=1")).await;
    assert_eq!(status, 409, "csv of an unapproved revision");

    // The npz options and "export unapproved anyway" rewrite the links.
    h.js("const s = document.getElementById('export-samples'); s.value = '25'; s.dispatchEvent(new Event('input')); return true").await;
    h.click("#export-correlated").await;
    let [href, ..] = export_link(&h, "npz").await;
    assert_eq!(
        href,
        format!("{base}?format=npz&samples=25&correlated=true&revision=1")
    );
    let (status, body) = fetch(&h, &href).await;
    assert_eq!(status, 200, "{}", String::from_utf8_lossy(&body));
    h.click("#export-anyway").await;
    let [href, _, disabled, _] = export_link(&h, "csv").await;
    assert_eq!(
        href,
        format!("{base}?format=csv&revision=1&allow_unapproved=true")
    );
    assert_eq!(disabled, "");
    let (status, body) = fetch(&h, &href).await;
    assert_eq!(status, 200, "{}", String::from_utf8_lossy(&body));
    h.click("#export-anyway").await;
    let [href, ..] = export_link(&h, "csv").await;
    assert_eq!(href, "", "unticking closes the link again");
    h.js(
        "document.getElementById('review-exports').scrollIntoView({block: 'center'}); return true",
    )
    .await;
    h.screenshot("review-exports-unapproved.png").await;

    // Approve in the UI: the badge, the history and the API agree.
    h.js("document.getElementById('decision').value = 'approve'; document.getElementById('reviewer').value = 'Ana'; document.getElementById('comment').value = 'Pushes the button'; return true").await;
    h.click("#review-submit").await;
    h.wait_js(
        "return document.getElementById('revision-status').dataset.status === 'approved'",
        10,
    )
    .await;
    h.wait_js(
        "return document.getElementById('review-history').dataset.count === '1'",
        10,
    )
    .await;
    let entry = h
        .js("const li = document.querySelector('#review-history li'); return [li.dataset.decision, li.dataset.revision, li.textContent]")
        .await;
    assert_eq!(entry[0], "approve");
    assert_eq!(entry[1], "1");
    let text = entry[2].as_str().unwrap_or_default();
    assert!(
        text.contains("Ana") && text.contains("Pushes the button"),
        "{text}"
    );
    let (status, reviews) = h
        .api(
            reqwest::Method::GET,
            &format!("/api/jobs/{id}/reviews"),
            None,
        )
        .await;
    assert_eq!(status, 200, "{reviews}");
    let items = reviews["items"].as_array().expect("items");
    assert_eq!(items.len(), 1, "{reviews}");
    assert_eq!(items[0]["decision"], "approve");
    assert_eq!(items[0]["reviewer"], "Ana");
    assert_eq!(items[0]["revision"], 1);
    let (_, job) = h
        .api(reqwest::Method::GET, &format!("/api/jobs/{id}"), None)
        .await;
    assert_eq!(job["review_status"], "approved", "{job}");

    // Approved: the robot formats are plain links, and the plan can no longer be edited.
    let [href, _, disabled, _] = export_link(&h, "csv").await;
    assert_eq!(href, format!("{base}?format=csv&revision=1"));
    assert_eq!(disabled, "");
    let (status, _) = fetch(&h, &href).await;
    assert_eq!(status, 200, "csv of the approved revision");
    assert_eq!(
        h.js("return document.getElementById('export-anyway-label').hidden")
            .await,
        Value::Bool(true)
    );
    assert_eq!(
        h.js("return document.getElementById('edit-toggle').disabled")
            .await,
        Value::Bool(true)
    );
    let reason = h
        .js("const r = document.getElementById('edit-reason'); return r.hidden ? '' : r.textContent")
        .await;
    assert!(
        reason.as_str().unwrap_or_default().contains("approved"),
        "{reason}"
    );
    h.js(
        "document.getElementById('review-exports').scrollIntoView({block: 'center'}); return true",
    )
    .await;
    h.screenshot("review-approved.png").await;

    // The jobs list says where the plan stands.
    h.open("#/jobs").await;
    h.wait_js(
        &format!("const c = document.querySelector('tr[data-job-id=\"{id}\"] .review-cell'); return !!c && c.dataset.review === 'approved' && c.textContent === 'r1 · approved'"),
        10,
    )
    .await;
    h.finish().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dragging_a_keypoint_in_edit_mode_saves_a_new_revision() {
    let _serial = SERIAL.lock().await;
    let h = start().await;
    let job = demo_job(&h).await;
    let id = job["id"].as_str().expect("id").to_string();
    let (status, r1_before) = h
        .api(
            reqwest::Method::GET,
            &format!("/api/jobs/{id}/revisions/1"),
            None,
        )
        .await;
    assert_eq!(status, 200, "{r1_before}");
    let (_, scene) = h
        .api(
            reqwest::Method::GET,
            &format!("/api/scenes/{}", job["scene_id"].as_str().expect("scene")),
            None,
        )
        .await;
    let camera = &scene["views"][0]["camera"];
    let (iw, ih) = (
        camera["width"].as_f64().expect("width"),
        camera["height"].as_f64().expect("height"),
    );

    // The keypoint to move: seen in view 0, farthest from the others (so the pointer grabs it,
    // not a neighbour), and with room to move right and down.
    let keypoints = r1_before["plan"]["keypoints"]
        .as_array()
        .expect("keypoints");
    let uv_of = |k: &Value| -> Option<[f64; 2]> {
        let uv = &k["pixels"][0]["uv"];
        Some([uv[0].as_f64()?, uv[1].as_f64()?])
    };
    let seen: Vec<(usize, [f64; 2])> = keypoints
        .iter()
        .enumerate()
        .filter_map(|(i, k)| Some((i, uv_of(k)?)))
        .filter(|(_, uv)| uv[0] < iw * 0.8 && uv[1] < ih * 0.8)
        .collect();
    let isolation = |uv: [f64; 2]| {
        seen.iter()
            .map(|(_, o)| (o[0] - uv[0]).hypot(o[1] - uv[1]))
            .filter(|d| *d > 0.0)
            .fold(f64::INFINITY, f64::min)
    };
    let &(k, old) = seen
        .iter()
        .max_by(|a, b| isolation(a.1).total_cmp(&isolation(b.1)))
        .expect("a keypoint visible in view 0");

    open_review(&h, &id, 1).await;
    h.click("#edit-toggle").await;
    h.wait_js(
        "return document.getElementById('plan-views').dataset.editing === 'true' && !document.getElementById('edit-panel').hidden",
        5,
    )
    .await;
    // The opened edit panel moved the views: bring view 0 wholly on screen, since the pointer
    // is placed relative to the visible part of the canvas.
    h.js("document.getElementById('plan-view-0').scrollIntoView({block: 'center'}); return true")
        .await;
    let rect = h
        .js("const r = document.getElementById('plan-view-0').getBoundingClientRect(); return [r.width, r.height]")
        .await;
    let (w, hgt) = (
        rect[0].as_f64().expect("width"),
        rect[1].as_f64().expect("height"),
    );
    let scale = (w / iw).min(hgt / ih);

    // A real pointer drag from the marker, 30 px right and 20 px down on screen.
    let canvas = h
        .browser
        .find(Locator::Id("plan-view-0"))
        .await
        .expect("view 0");
    let (dx, dy) = (30.0, 20.0);
    let mut mouse = MouseActions::new("mouse".into())
        .then(PointerAction::MoveToElement {
            element: canvas,
            duration: None,
            x: (old[0] * scale - w / 2.0).round(),
            y: (old[1] * scale - hgt / 2.0).round(),
        })
        .then(PointerAction::Down {
            button: MOUSE_BUTTON_LEFT,
        });
    for _ in 0..10 {
        mouse = mouse.then(PointerAction::MoveBy {
            duration: Some(Duration::from_millis(15)),
            x: dx / 10.0,
            y: dy / 10.0,
        });
    }
    mouse = mouse.then(PointerAction::Up {
        button: MOUSE_BUTTON_LEFT,
    });
    h.browser.perform_actions(mouse).await.expect("drag");
    h.wait_js(
        "return document.getElementById('edit-list').dataset.count === '1'",
        5,
    )
    .await;
    let listed = h
        .js("return document.getElementById('edit-list').textContent")
        .await;
    assert!(
        listed
            .as_str()
            .unwrap_or_default()
            .starts_with(&format!("keypoint {} ", k + 1)),
        "{listed}"
    );

    // A gripper change from the form joins the same revision.
    h.js("document.getElementById('gripper-from').value = '1'; document.getElementById('gripper-to').value = '3'; document.getElementById('gripper-state').value = 'closed'; return true").await;
    h.click("#gripper-add").await;
    h.wait_js(
        "return document.getElementById('edit-list').dataset.count === '2'",
        5,
    )
    .await;
    h.screenshot("review-editing.png").await;

    h.js("document.getElementById('reviewer').value = 'Ana'; document.getElementById('edit-comment').value = 'marker on the button'; return true").await;
    h.click("#edit-save").await;
    h.wait_js(
        "const b = document.getElementById('revision-status'); return b.dataset.revision === '2' && b.dataset.status === 'pending'",
        15,
    )
    .await;
    h.wait_js(
        "return location.hash.endsWith('/revisions/2') && document.getElementById('revision-select').value === '2' && document.getElementById('edit-list').dataset.count === '0'",
        5,
    )
    .await;

    // The API has revision 2, made from 1 by Ana, with the pixel where the marker was dropped.
    let (status, list) = h
        .api(
            reqwest::Method::GET,
            &format!("/api/jobs/{id}/revisions"),
            None,
        )
        .await;
    assert_eq!(status, 200, "{list}");
    let numbers: Vec<u64> = list["items"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|r| r["revision"].as_u64())
        .collect();
    assert_eq!(numbers, [2, 1], "newest first: {list}");
    let (status, r2) = h
        .api(
            reqwest::Method::GET,
            &format!("/api/jobs/{id}/revisions/2"),
            None,
        )
        .await;
    assert_eq!(status, 200, "{r2}");
    assert_eq!(r2["parent"], 1);
    assert_eq!(r2["author"], "Ana");
    assert_eq!(r2["comment"], "marker on the button");
    assert_eq!(r2["edits"][0]["kind"], "keypoint");
    assert_eq!(r2["edits"][0]["keypoint"], k);
    assert_eq!(r2["edits"][0]["view"], 0);
    assert_eq!(r2["edits"][1]["kind"], "gripper");
    let moved = uv_of(&r2["plan"]["keypoints"][k]).expect("moved pixel");
    let expected = [old[0] + dx / scale, old[1] + dy / scale];
    // The marker moves by the pointer's motion (whole CSS pixels), so it lands within a
    // rounding of the aim.
    let slack = 1.0 / scale + 0.2;
    assert!(
        (moved[0] - expected[0]).abs() <= slack && (moved[1] - expected[1]).abs() <= slack,
        "moved to {moved:?}, expected about {expected:?} (from {old:?}, scale {scale})"
    );
    for t in 0..3 {
        assert_eq!(
            r2["plan"]["waypoints"][t]["gripper"], 1.0,
            "gripper closed at step {t}"
        );
    }
    // Revision 1 is as it was.
    let (_, r1_after) = h
        .api(
            reqwest::Method::GET,
            &format!("/api/jobs/{id}/revisions/1"),
            None,
        )
        .await;
    assert_eq!(r1_after["plan"], r1_before["plan"]);
    assert_eq!(uv_of(&r1_after["plan"]["keypoints"][k]), Some(old));

    // The page draws revision 2 with its moved keypoint, and can go back to revision 1.
    h.screenshot("review-revision-2.png").await;
    h.js("const s = document.getElementById('revision-select'); s.value = '1'; s.dispatchEvent(new Event('change')); return true").await;
    h.wait_js(
        "return document.getElementById('revision-status').dataset.revision === '1' && location.hash.endsWith('/revisions/1')",
        10,
    )
    .await;
    h.finish().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_bad_calibration_is_explained_and_a_good_one_shows_its_frustum() {
    let _serial = SERIAL.lock().await;
    let h = start().await;
    h.open("#/scenes").await;
    let (good, good_second) = {
        let scene: Value = serde_json::from_str(
            &std::fs::read_to_string(scene_dir().join("scene.json")).expect("scene"),
        )
        .expect("json");
        (
            scene["views"][0]["camera"].clone(),
            scene["views"][1]["camera"].clone(),
        )
    };
    let mut bad = good.clone();
    bad["fx"] = json!(-5.0);
    for (i, cal) in [&good, &bad].iter().enumerate() {
        let image = scene_dir().join(format!("view{i}.png"));
        h.browser
            .find(Locator::Id(&format!("scene-image-{i}")))
            .await
            .expect("file input")
            .send_keys(&image.display().to_string())
            .await
            .expect("choose file");
        h.wait_js(
            &format!("return document.getElementById('scene-image-state-{i}').textContent.includes('uploaded')"),
            15,
        )
        .await;
        let ta = h
            .browser
            .find(Locator::Id(&format!("scene-calibration-{i}")))
            .await
            .expect("textarea");
        ta.send_keys(&cal.to_string()).await.expect("paste");
    }
    // Checked right away with core's camera model…
    h.wait_js(
        "return document.getElementById('scene-calibration-check-1').textContent.includes('fx')",
        5,
    )
    .await;
    assert!(
        h.js("return document.getElementById('scene-calibration-check-0').textContent")
            .await
            .as_str()
            .unwrap_or_default()
            .starts_with('✓')
    );
    let cameras = h.attr("scene-3d", "data-cameras").await;
    assert_eq!(cameras, "1", "the valid camera is drawn");
    // …and the server's own message is shown when creating.
    h.js("document.getElementById('scene-name').value = 'bench'; return true")
        .await;
    h.click("#scene-form button[type=submit]").await;
    h.wait_js(
        "return document.getElementById('scene-form-message').textContent.startsWith('Not created')",
        10,
    )
    .await;
    let message = h
        .js("return document.getElementById('scene-form-message').textContent")
        .await;
    assert!(
        message.as_str().unwrap_or_default().contains("views[1]"),
        "{message}"
    );
    let (_, scenes) = h.api(reqwest::Method::GET, "/api/scenes", None).await;
    let named_bench = scenes["items"]
        .as_array()
        .into_iter()
        .flatten()
        .filter(|s| s["name"] == "bench")
        .count();
    assert_eq!(named_bench, 0, "nothing was stored: {scenes}");

    // With the second view's own calibration in its row (two copies of one camera are refused:
    // they cannot be lifted from), a workspace box: an inverted one is explained in the form and
    // not sent; a right one is stored with the scene.
    h.js(&format!(
        "const t = document.getElementById('scene-calibration-1'); t.value = {}; t.dispatchEvent(new Event('input')); return true",
        serde_json::to_string(&good_second.to_string()).expect("json string")
    ))
    .await;
    let set_workspace = |values: [&str; 6]| {
        let ids = [
            "ws-min-x", "ws-min-y", "ws-min-z", "ws-max-x", "ws-max-y", "ws-max-z",
        ];
        ids.iter()
            .zip(values)
            .map(|(id, v)| format!("document.getElementById('{id}').value = '{v}'; document.getElementById('{id}').dispatchEvent(new Event('input'));"))
            .collect::<String>()
            + "return true"
    };
    h.js(&set_workspace(["-0.5", "1.0", "0", "0.5", "0.25", "0.55"]))
        .await;
    let check = h
        .js("return document.getElementById('scene-workspace-check').textContent")
        .await;
    assert!(
        check.as_str().unwrap_or_default().contains("Workspace y"),
        "{check}"
    );
    h.click("#scene-form button[type=submit]").await;
    h.wait_js(
        "return document.getElementById('scene-form-message').textContent.includes('Workspace y')",
        10,
    )
    .await;
    h.js(&set_workspace(["-0.5", "0.25", "0", "0.5", "1.05", "0.55"]))
        .await;
    h.click("#scene-form button[type=submit]").await;
    h.wait_js(
        "return document.getElementById('scene-form-message').textContent.includes('created')",
        10,
    )
    .await;
    let (_, scenes) = h.api(reqwest::Method::GET, "/api/scenes", None).await;
    let bench = scenes["items"]
        .as_array()
        .into_iter()
        .flatten()
        .find(|s| s["name"] == "bench")
        .cloned()
        .unwrap_or_else(|| panic!("the scene was stored: {scenes}"));
    assert_eq!(
        bench["workspace"],
        json!({"min": [-0.5, 0.25, 0.0], "max": [0.5, 1.05, 0.55]})
    );
    h.screenshot("scene-form.png").await;
    h.finish().await;
}

/// Not a pass/fail figure (tests check behaviour, not time): prints the editor's frame time
/// with 2,000 strokes on screen, and checks the benchmark really drew them.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn editor_frame_time_with_2000_strokes() {
    let _serial = SERIAL.lock().await;
    let h = start().await;
    h.open("#/editor").await;
    let mut times = Vec::new();
    for (mode, frames) in [
        ("full", 30),
        ("drawing", 60),
        ("drag", 30),
        ("undo", 30),
        ("pan", 30),
        ("zoom", 30),
    ] {
        let ms = h
            .js(&format!(
                "return window.crossinstruct.bench_editor_frame(2000, {frames}, '{mode}')"
            ))
            .await
            .as_f64()
            .expect("a number");
        assert!(ms.is_finite() && ms >= 0.0, "{mode}: {ms}");
        times.push(format!("{mode} {ms:.2} ms"));
        if mode == "full" {
            let raster = h.attr("editor-canvas", "data-raster-ms").await;
            times.push(format!(
                "(of which strokes, painted in Rust and handed to the canvas, {raster} ms)"
            ));
        }
    }
    assert_eq!(h.attr("editor-canvas", "data-strokes").await, "2000");
    // What the incremental frames leave on screen is what a full repaint paints: 30 frames of
    // undo and redo in turn end on the whole document again.
    let checksum = "const c = document.getElementById('editor-canvas');
        const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        let sum = 0; for (let i = 0; i < d.length; i++) { sum = (sum * 31 + d[i]) % 1000000007; }
        return sum";
    h.js("return window.crossinstruct.bench_editor_frame(2000, 30, 'undo')")
        .await;
    let incremental = h.js(checksum).await;
    h.js("return window.crossinstruct.bench_editor_frame(2000, 1, 'full')")
        .await;
    assert_eq!(
        incremental,
        h.js(checksum).await,
        "undo/redo frames match a full repaint"
    );
    eprintln!(
        "editor frame time with 2000 strokes on screen (1280×800, headless software rendering), \
         mean per frame: {}",
        times.join(", ")
    );
    h.screenshot("editor-2000-strokes.png").await;
    h.finish().await;
}

/// Two fingers on the editor canvas zoom and pan it and add nothing; one finger still draws.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_fingers_pinch_zoom_the_editor_and_cancel_the_stroke_in_progress() {
    let _serial = SERIAL.lock().await;
    let h = start().await;
    h.new_instruction_on_fixture_image().await;
    h.click("#tool-pen").await;
    // Touch events as a touch screen sends them, relative to the canvas centre.
    h.js("window.touch = (type, id, dx, dy) => {
            const c = document.getElementById('editor-canvas');
            const r = c.getBoundingClientRect();
            c.dispatchEvent(new PointerEvent(type, {
                pointerId: id, pointerType: 'touch', isPrimary: id === 1, bubbles: true,
                cancelable: true, button: type === 'pointermove' ? -1 : 0,
                buttons: type === 'pointerup' ? 0 : 1,
                clientX: r.left + r.width / 2 + dx, clientY: r.top + r.height / 2 + dy,
            }));
          }; return true")
        .await;
    let zoom = |v: String| v.parse::<f64>().unwrap_or(f64::NAN);
    let before = zoom(h.attr("editor-canvas", "data-zoom").await);
    assert!(before.is_finite() && before > 0.0, "{before}");

    // One finger starts a stroke; a second lands and the two spread to 300 px apart.
    h.js(
        "touch('pointerdown', 1, -50, 0); touch('pointermove', 1, -45, 10);
          touch('pointermove', 1, -40, 20); return true",
    )
    .await;
    h.js("touch('pointerdown', 2, 50, 0);
          for (let k = 1; k <= 10; k++) {
              touch('pointermove', 1, -50 - 10 * k, 0); touch('pointermove', 2, 50 + 10 * k, 0);
          }
          touch('pointerup', 1, -150, 0); touch('pointerup', 2, 150, 0); return true")
        .await;
    h.wait_js(
        &format!("return +document.getElementById('editor-canvas').dataset.zoom > {before} * 2.5"),
        5,
    )
    .await;
    let after = zoom(h.attr("editor-canvas", "data-zoom").await);
    // The first finger had moved to (-40, 20) when the second landed at (50, 0).
    let spread = 300.0 / 90.0f64.hypot(20.0);
    assert!(
        (after / before - spread).abs() < 0.01,
        "zoomed by the spread of the fingers ({spread:.3}×): {before} → {after}"
    );
    assert_eq!(h.attr("editor-canvas", "data-strokes").await, "0");
    assert_eq!(
        h.js("return document.getElementById('undo').disabled")
            .await,
        Value::Bool(true),
        "nothing to undo: the cancelled stroke never reached the history"
    );

    // A single finger afterwards draws with the pen as before.
    h.js("touch('pointerdown', 3, -60, 40);
          for (let k = 1; k <= 10; k++) touch('pointermove', 3, -60 + 12 * k, 40 - 4 * k);
          touch('pointerup', 3, 60, 0); return true")
        .await;
    h.wait_js(
        "return document.getElementById('editor-canvas').dataset.strokes === '1'",
        5,
    )
    .await;
    assert_eq!(zoom(h.attr("editor-canvas", "data-zoom").await), after);
    h.finish().await;
}
