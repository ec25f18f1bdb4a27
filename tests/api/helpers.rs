//! Starting the server, fixtures, and assertions shared by the tests.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde_json::{Value, json};

/// reqwest is built with `rustls-no-provider` (the pipeline's choice, unified by cargo), so a
/// provider must be installed before a client is built; a second install is a harmless error.
pub fn install_tls_provider() {
    #[allow(deprecated)]
    let _ = rustls::crypto::ring::default_provider().install_default();
}

pub struct TestApp {
    pub base: String,
    pub client: reqwest::Client,
    pub dir: Arc<tempfile::TempDir>,
    pub child: Child,
    pub token: Option<String>,
}

#[derive(Default, Clone)]
pub struct Options {
    /// Load the demo data (off by default so tests start from an empty store).
    pub demo: bool,
    pub workers: Option<usize>,
    pub token: Option<String>,
    pub args: Vec<String>,
    pub dir: Option<Arc<tempfile::TempDir>>,
    pub env: Vec<(String, String)>,
}

impl Drop for TestApp {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

pub async fn spawn_app() -> TestApp {
    spawn_with(Options::default()).await
}

/// A server whose jobs stay queued (no workers), for testing the queue itself.
pub async fn spawn_idle() -> TestApp {
    spawn_with(Options {
        workers: Some(0),
        ..Options::default()
    })
    .await
}

pub async fn spawn_with(options: Options) -> TestApp {
    let dir = options
        .dir
        .clone()
        .unwrap_or_else(|| Arc::new(tempfile::tempdir().expect("temp dir")));
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(dir.path().join("server.log"))
        .expect("log file");
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_crossinstruct"));
    cmd.arg("serve")
        .arg("--addr")
        .arg("127.0.0.1:0")
        .arg("--data-dir")
        .arg(dir.path().join("data"))
        .arg("--workers")
        .arg(options.workers.unwrap_or(2).to_string())
        .args(if options.demo {
            &[][..]
        } else {
            &["--no-demo"][..]
        })
        .args(&options.args)
        .env_remove("CROSSINSTRUCT_API_TOKEN")
        .env("RUST_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(Stdio::from(log));
    for (k, v) in &options.env {
        cmd.env(k, v);
    }
    if let Some(token) = &options.token {
        cmd.arg("--api-token").arg(token);
    }
    // Built before the child starts: a panic here must not leave a server running.
    install_tls_provider();
    let client = reqwest::Client::builder()
        .timeout(Duration::from_secs(60))
        .build()
        .expect("client");
    let mut child = cmd.spawn().expect("start the crossinstruct binary");
    let stdout = child.stdout.take().expect("stdout");
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut lines = BufReader::new(stdout).lines();
        let mut sent = false;
        while let Some(Ok(line)) = lines.next() {
            if !sent && let Some(url) = line.strip_prefix("listening on ") {
                let _ = tx.send(url.trim().to_string());
                sent = true;
            }
        }
    });
    let base = match rx.recv_timeout(Duration::from_secs(60)) {
        Ok(url) => url,
        Err(_) => {
            let log = std::fs::read_to_string(dir.path().join("server.log")).unwrap_or_default();
            let _ = child.kill();
            panic!("the server did not print its URL; its log:\n{log}");
        }
    };
    TestApp {
        base,
        client,
        dir,
        child,
        token: options.token,
    }
}

impl TestApp {
    /// A client that does not keep connections: for requests the server answers without
    /// reading the whole body (413), after which it closes the connection.
    pub fn one_shot(&self, method: reqwest::Method, path: &str) -> reqwest::RequestBuilder {
        install_tls_provider();
        let client = reqwest::Client::builder()
            .pool_max_idle_per_host(0)
            .build()
            .expect("client");
        self.auth(client.request(method, self.url(path)))
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{}", self.base, path)
    }

    fn auth(&self, rb: reqwest::RequestBuilder) -> reqwest::RequestBuilder {
        match &self.token {
            Some(t) => rb.bearer_auth(t),
            None => rb,
        }
    }

    pub fn get(&self, path: &str) -> reqwest::RequestBuilder {
        self.auth(self.client.get(self.url(path)))
    }

    pub fn post(&self, path: &str) -> reqwest::RequestBuilder {
        self.auth(self.client.post(self.url(path)))
    }

    pub fn put(&self, path: &str) -> reqwest::RequestBuilder {
        self.auth(self.client.put(self.url(path)))
    }

    pub fn delete(&self, path: &str) -> reqwest::RequestBuilder {
        self.auth(self.client.delete(self.url(path)))
    }

    pub async fn get_json(&self, path: &str) -> Value {
        let r = self.get(path).send().await.expect("request");
        assert_eq!(r.status(), 200, "GET {path}");
        r.json().await.expect("json")
    }

    pub async fn post_json(&self, path: &str, body: &Value) -> reqwest::Response {
        self.post(path).json(body).send().await.expect("request")
    }

    pub async fn upload(&self, bytes: Vec<u8>, content_type: &str) -> reqwest::Response {
        self.post("/api/images")
            .header("content-type", content_type)
            .body(bytes)
            .send()
            .await
            .expect("request")
    }

    pub async fn upload_png(&self, bytes: Vec<u8>) -> String {
        let r = self.upload(bytes, "image/png").await;
        assert!(
            r.status() == 201 || r.status() == 200,
            "upload: {}",
            r.status()
        );
        let v: Value = r.json().await.expect("json");
        v["id"].as_str().expect("id").to_string()
    }

    /// Every item of a paginated list, following `next_cursor`.
    pub async fn list_all(&self, path: &str) -> Vec<Value> {
        let mut items = Vec::new();
        let mut cursor: Option<String> = None;
        loop {
            let sep = if path.contains('?') { '&' } else { '?' };
            let url = match &cursor {
                Some(c) => format!("{path}{sep}limit=100&cursor={c}"),
                None => format!("{path}{sep}limit=100"),
            };
            let page = self.get_json(&url).await;
            items.extend(page["items"].as_array().expect("items").iter().cloned());
            match page["next_cursor"].as_str() {
                Some(c) => cursor = Some(c.to_string()),
                None => return items,
            }
        }
    }

    pub async fn count(&self, path: &str) -> usize {
        self.list_all(path).await.len()
    }

    /// The server still answers.
    pub async fn assert_alive(&self) {
        let r = self
            .client
            .get(self.url("/api/health"))
            .send()
            .await
            .expect("health");
        assert_eq!(r.status(), 200);
    }

    pub async fn wait_for_job(&self, id: &str, timeout: Duration) -> Value {
        let start = Instant::now();
        loop {
            let job = self.get_json(&format!("/api/jobs/{id}")).await;
            let status = job["status"].as_str().unwrap_or("");
            if is_final(status) {
                return job;
            }
            assert!(
                start.elapsed() < timeout,
                "job {id} still {status} after {timeout:?}"
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }

    pub fn db_path(&self) -> PathBuf {
        self.dir.path().join("data").join("crossinstruct.db")
    }
}

/// Checks a problem response: status, content type, the RFC 9457 members, and the field.
/// Whether a job's or a refinement's status is final.
pub fn is_final(status: &str) -> bool {
    matches!(status, "succeeded" | "failed" | "cancelled")
}

pub async fn assert_problem(r: reqwest::Response, status: u16, field: Option<&str>) -> Value {
    assert_eq!(r.status().as_u16(), status, "status of {}", r.url());
    let ct = r
        .headers()
        .get("content-type")
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_string();
    assert!(
        ct.starts_with("application/problem+json"),
        "content type {ct:?}"
    );
    let body: Value = r.json().await.expect("problem json");
    assert_eq!(body["status"], status);
    assert!(
        body["type"].is_string() && body["title"].is_string(),
        "{body}"
    );
    assert!(
        body["detail"].as_str().is_some_and(|d| !d.is_empty()),
        "{body}"
    );
    if let Some(field) = field {
        assert_eq!(body["field"], field, "{body}");
    }
    body
}

/// A colour gradient, shifted by `seed` so two images differ.
fn gradient(x: u32, y: u32, seed: u8) -> image::Rgb<u8> {
    image::Rgb([(x as u8).wrapping_add(seed), y as u8, seed])
}

/// `img` encoded as PNG.
fn encoded_png(img: &image::RgbImage) -> Vec<u8> {
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png)
        .expect("encode png");
    out.into_inner()
}

pub fn png(width: u32, height: u32, seed: u8) -> Vec<u8> {
    encoded_png(&image::RgbImage::from_fn(width, height, |x, y| {
        gradient(x, y, seed)
    }))
}

pub fn jpeg(width: u32, height: u32) -> Vec<u8> {
    let img = image::RgbImage::from_fn(width, height, |x, y| image::Rgb([x as u8, y as u8, 7]));
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Jpeg)
        .expect("encode jpeg");
    out.into_inner()
}

/// A valid calibration for a `width × height` image, looking along world +z.
pub fn camera(width: u32, height: u32) -> Value {
    json!({
        "width": width, "height": height,
        "fx": 50.0, "fy": 50.0,
        "cx": (width as f64 - 1.0) / 2.0, "cy": (height as f64 - 1.0) / 2.0,
        "world_from_camera": [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, -1.0], [0.0, 0.0, 0.0, 1.0]],
        "convention": "opencv"
    })
}

/// A second view for [`camera`]: 20 cm to the side, turned to look at the world origin, so the
/// two views see the scene from directions about 11° apart (identical views cannot be lifted
/// from, and the server refuses them).
pub fn camera_beside(width: u32, height: u32) -> Value {
    let (s, c) = (-0.2f64 / 1.04f64.sqrt(), 1.0 / 1.04f64.sqrt());
    json!({
        "width": width, "height": height,
        "fx": 50.0, "fy": 50.0,
        "cx": (width as f64 - 1.0) / 2.0, "cy": (height as f64 - 1.0) / 2.0,
        "world_from_camera": [[c, 0.0, s, 0.2], [0.0, 1.0, 0.0, 0.0], [-s, 0.0, c, -1.0], [0.0, 0.0, 0.0, 1.0]],
        "convention": "opencv"
    })
}

pub fn instruction_body(image_id: &str, title: &str) -> Value {
    json!({
        "title": title,
        "image_id": image_id,
        "strokes": [{"kind": "arrow", "points": [[5.0, 5.0], [40.0, 30.0]], "color": "#ff0000", "width": 3}],
        "texts": [{"text": "push", "at": [10.0, 10.0], "color": "#ffffff", "size": 12}]
    })
}

/// [`png`] with a red disc of radius 5 at (40, 30), where the instruction's arrow ends: the
/// one thing the pointer can find (a gradient matches itself everywhere, a texture); both
/// cameras of the small scene see a point of the world plane z = 0 there at about that pixel.
fn small_png(seed: u8) -> Vec<u8> {
    encoded_png(&image::RgbImage::from_fn(64, 48, |x, y| {
        let (dx, dy) = (x as f64 - 40.0, y as f64 - 30.0);
        if dx.hypot(dy) <= 5.0 {
            image::Rgb([220, 30, 30])
        } else {
            gradient(x, y, seed)
        }
    }))
}

/// A small image, an instruction on it and a two-view scene of it: enough to submit jobs.
pub async fn small_setup(app: &TestApp) -> (String, String) {
    let image = app.upload_png(small_png(1)).await;
    let r = app
        .post_json("/api/instructions", &instruction_body(&image, "small"))
        .await;
    assert_eq!(r.status(), 201);
    let ins: Value = r.json().await.expect("json");
    let image2 = app.upload_png(small_png(2)).await;
    let scene = json!({"name": "small", "views": [
        {"image_id": image, "camera": camera(64, 48)},
        {"image_id": image2, "camera": camera_beside(64, 48)}
    ]});
    let r = app.post_json("/api/scenes", &scene).await;
    assert_eq!(r.status(), 201);
    let scene: Value = r.json().await.expect("json");
    (
        ins["id"].as_str().expect("id").to_string(),
        scene["id"].as_str().expect("id").to_string(),
    )
}

/// The Meta-World fixtures (`shared/fixtures/metaworld`, beside the repository).
pub fn fixtures() -> PathBuf {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    let candidates = [
        std::env::var_os("CROSSINSTRUCT_FIXTURES").map(PathBuf::from),
        Some(manifest.join("../../shared/fixtures/metaworld")),
        Some(manifest.join("../shared/fixtures/metaworld")),
    ];
    for c in candidates.into_iter().flatten() {
        if c.join("MANIFEST.json").is_file() {
            return c;
        }
    }
    panic!(
        "the Meta-World fixtures are missing: expected shared/fixtures/metaworld beside the \
         repository ({}/../../shared/fixtures/metaworld), or set CROSSINSTRUCT_FIXTURES",
        manifest.display()
    );
}

/// Posts a fixture scene (`task`/`seedNNN`) and returns its id.
pub async fn fixture_scene(app: &TestApp, task: &str, seed: &str) -> String {
    let dir = fixtures().join(task).join(seed);
    let mut scene: Value =
        serde_json::from_slice(&std::fs::read(dir.join("scene.json")).expect("scene.json"))
            .expect("scene json");
    for view in scene["views"].as_array_mut().expect("views") {
        let file = view["image"].as_str().expect("image").to_string();
        let id = app
            .upload_png(std::fs::read(dir.join(&file)).expect("view png"))
            .await;
        let obj = view.as_object_mut().expect("view");
        obj.remove("image");
        obj.insert("image_id".into(), Value::String(id));
    }
    let r = app.post_json("/api/scenes", &scene).await;
    assert_eq!(r.status(), 201, "{:?}", r.text().await);
    let v: Value = r.json().await.expect("json");
    v["id"].as_str().expect("id").to_string()
}

/// Posts a fixture's demo instruction and returns its id.
pub async fn fixture_instruction(app: &TestApp, task: &str) -> String {
    post_instruction_dir(app, &fixtures().join(task).join("demo")).await
}

/// Posts the instruction in `dir` (`instruction.json`, whose `"image"` names a PNG beside it;
/// the directory's name is the title when it has none) and returns its id.
pub async fn post_instruction_dir(app: &TestApp, dir: &Path) -> String {
    let mut body: Value = serde_json::from_slice(
        &std::fs::read(dir.join("instruction.json")).expect("instruction.json"),
    )
    .expect("instruction json");
    let file = body["image"].as_str().expect("image").to_string();
    let id = app
        .upload_png(std::fs::read(dir.join(&file)).expect("instruction png"))
        .await;
    let title = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let obj = body.as_object_mut().expect("body");
    obj.remove("image");
    obj.insert("image_id".into(), Value::String(id));
    obj.entry("title").or_insert(Value::String(title));
    let r = app.post_json("/api/instructions", &body).await;
    assert_eq!(r.status(), 201);
    let v: Value = r.json().await.expect("json");
    v["id"].as_str().expect("id").to_string()
}

/// Reads a Server-Sent Events response until it ends (or `max` events), returning (id, event, data).
pub async fn read_sse(mut r: reqwest::Response, max: usize) -> Vec<(i64, String, Value)> {
    let mut buf = String::new();
    let mut events = Vec::new();
    while events.len() < max {
        let chunk = match tokio::time::timeout(Duration::from_secs(60), r.chunk()).await {
            Ok(Ok(Some(c))) => c,
            Ok(Ok(None)) => break,
            Ok(Err(e)) => panic!("sse read failed: {e}"),
            Err(_) => panic!("sse stream stalled"),
        };
        buf.push_str(&String::from_utf8_lossy(&chunk));
        while let Some(end) = buf.find("\n\n") {
            let block: String = buf.drain(..end + 2).collect();
            let (mut id, mut kind, mut data) = (None, String::new(), String::new());
            for line in block.lines() {
                if let Some(v) = line.strip_prefix("id:") {
                    id = v.trim().parse().ok();
                } else if let Some(v) = line.strip_prefix("event:") {
                    kind = v.trim().to_string();
                } else if let Some(v) = line.strip_prefix("data:") {
                    data.push_str(v.trim_start());
                }
            }
            if let Some(id) = id {
                events.push((id, kind, serde_json::from_str(&data).unwrap_or(Value::Null)));
            }
        }
    }
    events
}

/// Submits one job on the coffee-push-v3 Meta-World fixture (its demo instruction, scene
/// seed101) and waits until it ends; returns the finished job.
pub async fn run_fixture_job(app: &TestApp, timeout: Duration) -> Value {
    let ins = fixture_instruction(app, "coffee-push-v3").await;
    let scene = fixture_scene(app, "coffee-push-v3", "seed101").await;
    let r = app
        .post_json(
            "/api/jobs",
            &serde_json::json!({"instruction_ids": [ins], "scene_id": scene}),
        )
        .await;
    assert_eq!(r.status(), 202);
    let job: Value = r.json().await.expect("job json");
    app.wait_for_job(job["id"].as_str().expect("id"), timeout)
        .await
}
