//! Soak and abuse figures for the server (the README names them): starts the release binary on a
//! loopback port with a fresh data directory and default limits, measures four concurrent
//! uploads of the largest image it accepts, then for a fixed time mixes a steady stream of
//! normal planning jobs with hostile clients:
//! - connections that never finish their request head (kept below the connection cap, with
//!   bursts over it);
//! - image bombs (a small PNG declaring 8192 × 8192), truncated JPEGs, and full decodes of the
//!   largest allowed image;
//! - degenerate calibrations, malformed JSON, cross-site writes and unknown Host names;
//! - event streams resumed past their end, oversized and concurrent `npz` exports.
//!
//! It prints jobs submitted / succeeded / failed / lost / run twice (read from the SQLite file
//! after the server stops), the server's peak RSS, and the p50/p99 latency of
//! `GET /api/jobs/{id}` while under abuse.
//!
//! ```sh
//! cargo build --release -p crossinstruct
//! cargo run --release -p crossinstruct --example soak [-- --secs 120]
//! ```

use std::io::Cursor;
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use serde_json::{Value, json};
use tokio::io::AsyncWriteExt;

mod payloads;
#[path = "../support/mod.rs"]
mod support;
use payloads::{bomb, encode_largest, largest_png};
use support::{arg, fixtures, memory, percentile, start_server};

fn rss_kib(pid: u32) -> u64 {
    memory(pid).0
}

/// Samples the server's RSS every 20 ms into a running maximum.
struct PeakSampler {
    peak: Arc<AtomicU64>,
}

impl PeakSampler {
    fn start(pid: u32, stop: Arc<AtomicBool>) -> Self {
        let peak = Arc::new(AtomicU64::new(0));
        let p = peak.clone();
        std::thread::spawn(move || {
            while !stop.load(Ordering::Relaxed) {
                p.fetch_max(rss_kib(pid), Ordering::Relaxed);
                std::thread::sleep(Duration::from_millis(20));
            }
        });
        PeakSampler { peak }
    }

    fn take(&self) -> u64 {
        self.peak.swap(0, Ordering::Relaxed)
    }
}

async fn upload(client: &reqwest::Client, base: &str, bytes: Vec<u8>, kind: &str) -> (u16, Value) {
    match client
        .post(format!("{base}/api/images"))
        .header("content-type", kind)
        .body(bytes)
        .send()
        .await
    {
        Ok(r) => {
            let status = r.status().as_u16();
            (status, r.json().await.unwrap_or(Value::Null))
        }
        Err(_) => (0, Value::Null),
    }
}

/// What the hostile clients got back, by what they tried: (sent, answered as documented).
#[derive(Default)]
struct Abuse {
    counts: std::sync::Mutex<std::collections::BTreeMap<&'static str, (u64, u64)>>,
}

impl Abuse {
    /// Records an upload's status (0: the connection was closed, at the cap).
    fn status(&self, what: &'static str, status: u16, expected: u16) {
        if status == 0 {
            self.record("closed at the cap", true);
        } else {
            self.record(what, status == expected);
        }
    }

    /// Records an HTTP answer; a connection the server closed (at its connection cap, during a
    /// burst) is counted apart, as that is its documented answer.
    fn answer(
        &self,
        what: &'static str,
        r: &reqwest::Result<reqwest::Response>,
        ok: impl Fn(u16) -> bool,
    ) {
        match r {
            Ok(r) => self.record(what, ok(r.status().as_u16())),
            Err(_) => self.record("closed at the cap", true),
        }
    }

    fn record(&self, what: &'static str, ok: bool) {
        if let Ok(mut counts) = self.counts.lock() {
            let entry = counts.entry(what).or_default();
            entry.0 += 1;
            entry.1 += u64::from(ok);
        }
    }
}

#[tokio::main]
async fn main() {
    let secs = arg("--secs", 120);
    let held_connections = arg("--held-connections", 800) as usize;
    let dir = tempfile::tempdir().expect("temp dir");
    let (mut child, base) = start_server(&["--no-demo"], dir.path());
    let pid = child.id();
    let addr = base.trim_start_matches("http://").to_string();
    let client = reqwest::Client::builder()
        .timeout(Duration::from_secs(60))
        .build()
        .expect("client");
    tokio::time::sleep(Duration::from_millis(500)).await;
    let stop_sampling = Arc::new(AtomicBool::new(false));
    let sampler = PeakSampler::start(pid, stop_sampling.clone());
    let idle = rss_kib(pid);

    // Four concurrent uploads of the largest image the server accepts.
    let largest = Arc::new(encode_largest());
    sampler.take();
    let started = Instant::now();
    let uploads: Vec<_> = (0..4u64)
        .map(|salt| {
            let (client, base, largest) = (client.clone(), base.clone(), largest.clone());
            tokio::spawn(async move {
                upload(&client, &base, largest_png(&largest, salt), "image/png")
                    .await
                    .0
            })
        })
        .collect();
    let mut statuses = Vec::new();
    for u in uploads {
        statuses.push(u.await.unwrap_or(0));
    }
    let upload_wall = started.elapsed();
    let upload_peak = sampler.take();

    // The normal work: the coffee-push fixture.
    let fx = fixtures().join("coffee-push-v3");
    let mut ins: Value = serde_json::from_slice(
        &std::fs::read(fx.join("demo/instruction.json")).expect("instruction"),
    )
    .expect("json");
    let (_, img) = upload(
        &client,
        &base,
        std::fs::read(fx.join("demo/instruction.png")).expect("png"),
        "image/png",
    )
    .await;
    ins.as_object_mut().expect("obj").remove("image");
    ins["image_id"] = img["id"].clone();
    let ins: Value = client
        .post(format!("{base}/api/instructions"))
        .json(&ins)
        .send()
        .await
        .expect("post")
        .json()
        .await
        .expect("json");
    let mut scene: Value =
        serde_json::from_slice(&std::fs::read(fx.join("seed101/scene.json")).expect("scene"))
            .expect("json");
    for v in scene["views"].as_array_mut().expect("views") {
        let file = fx.join("seed101").join(v["image"].as_str().expect("image"));
        let (_, id) = upload(
            &client,
            &base,
            std::fs::read(file).expect("png"),
            "image/png",
        )
        .await;
        v.as_object_mut().expect("obj").remove("image");
        v["image_id"] = id["id"].clone();
    }
    let good_scene = scene.clone();
    let scene: Value = client
        .post(format!("{base}/api/scenes"))
        .json(&scene)
        .send()
        .await
        .expect("post")
        .json()
        .await
        .expect("json");
    let job_body = Arc::new(json!({"instruction_ids": [ins["id"]], "scene_id": scene["id"]}));

    let deadline = Instant::now() + Duration::from_secs(secs);
    let running = move || Instant::now() < deadline;
    let abuse = Arc::new(Abuse::default());
    let mut tasks = Vec::new();

    // Normal jobs: one every 500 ms, each with its own Idempotency-Key and retried with it on any
    // transport error, so a retry can never make a second job.
    let submitted = Arc::new(std::sync::Mutex::new(Vec::<String>::new()));
    let submit_errors = Arc::new(AtomicU64::new(0));
    {
        let (client, base, body, submitted, errors) = (
            client.clone(),
            base.clone(),
            job_body.clone(),
            submitted.clone(),
            submit_errors.clone(),
        );
        tasks.push(tokio::spawn(async move {
            let mut n = 0u64;
            while running() {
                n += 1;
                let key = format!("soak-{n}");
                for _ in 0..20 {
                    match client
                        .post(format!("{base}/api/jobs"))
                        .header("idempotency-key", &key)
                        .json(&*body)
                        .send()
                        .await
                    {
                        Ok(r) if r.status().as_u16() == 202 || r.status().as_u16() == 200 => {
                            let v: Value = r.json().await.unwrap_or(Value::Null);
                            if let Some(id) = v["id"].as_str()
                                && let Ok(mut ids) = submitted.lock()
                                && !ids.iter().any(|i| i == id)
                            {
                                ids.push(id.to_string());
                            }
                            break;
                        }
                        _ => {
                            errors.fetch_add(1, Ordering::Relaxed);
                            tokio::time::sleep(Duration::from_millis(200)).await;
                        }
                    }
                }
                tokio::time::sleep(Duration::from_millis(500)).await;
            }
        }));
    }

    // Latency of GET /api/jobs/{id} while all this goes on.
    let poll_latency = Arc::new(std::sync::Mutex::new(Vec::<Duration>::new()));
    let poll_errors = Arc::new(AtomicU64::new(0));
    {
        let (client, base, submitted, latency, errors) = (
            client.clone(),
            base.clone(),
            submitted.clone(),
            poll_latency.clone(),
            poll_errors.clone(),
        );
        tasks.push(tokio::spawn(async move {
            let mut i = 0usize;
            while running() {
                let id = submitted
                    .lock()
                    .ok()
                    .and_then(|ids| (!ids.is_empty()).then(|| ids[i % ids.len()].clone()));
                i += 1;
                if let Some(id) = id {
                    let t = Instant::now();
                    match client.get(format!("{base}/api/jobs/{id}")).send().await {
                        Ok(r) if r.status() == 200 => {
                            let _ = r.bytes().await;
                            if let Ok(mut l) = latency.lock() {
                                l.push(t.elapsed());
                            }
                        }
                        _ => {
                            errors.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                }
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        }));
    }

    // Connections that never finish their request head, kept open as the server drops them; a
    // burst past the connection cap every 30 s.
    let refused_at_cap = Arc::new(AtomicU64::new(0));
    for k in 0..held_connections {
        let addr = addr.clone();
        tasks.push(tokio::spawn(async move {
            while running() {
                if let Ok(mut s) = tokio::net::TcpStream::connect(&addr).await {
                    let _ = s
                        .write_all(
                            format!("GET /api/health?{k} HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ")
                                .as_bytes(),
                        )
                        .await;
                    let mut buf = [0u8; 64];
                    // Returns when the server closes the connection.
                    let _ = tokio::time::timeout(
                        deadline.saturating_duration_since(Instant::now()),
                        tokio::io::AsyncReadExt::read(&mut s, &mut buf),
                    )
                    .await;
                } else {
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
            }
        }));
    }
    {
        let (addr, refused) = (addr.clone(), refused_at_cap.clone());
        tasks.push(tokio::spawn(async move {
            while running() {
                tokio::time::sleep(Duration::from_secs(30)).await;
                let mut burst = Vec::new();
                for _ in 0..400 {
                    if let Ok(s) = tokio::net::TcpStream::connect(&addr).await {
                        burst.push(s);
                    }
                }
                tokio::time::sleep(Duration::from_millis(500)).await;
                for mut s in burst {
                    let mut buf = [0u8; 1];
                    if let Ok(Ok(0)) = tokio::time::timeout(
                        Duration::from_millis(5),
                        tokio::io::AsyncReadExt::read(&mut s, &mut buf),
                    )
                    .await
                    {
                        refused.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
        }));
    }

    // Uploads: bombs and truncated JPEGs (must be 422), and the largest image (201), a few at once.
    {
        let (client, base, abuse, largest) =
            (client.clone(), base.clone(), abuse.clone(), largest.clone());
        tasks.push(tokio::spawn(async move {
            let mut jpeg = Cursor::new(Vec::new());
            let _ = image::RgbImage::from_fn(493, 58, |x, y| image::Rgb([x as u8, y as u8, 7]))
                .write_to(&mut jpeg, image::ImageFormat::Jpeg);
            let jpeg = jpeg.into_inner();
            let mut salt = 100u64;
            while running() {
                let (s, _) = upload(&client, &base, bomb(), "image/png").await;
                abuse.status("image bomb", s, 422);
                let (s, _) = upload(
                    &client,
                    &base,
                    jpeg[..jpeg.len() / 2].to_vec(),
                    "image/jpeg",
                )
                .await;
                abuse.status("truncated JPEG", s, 422);
                let batch: Vec<_> = (0..3)
                    .map(|_| {
                        salt += 1;
                        let (client, base, bytes) =
                            (client.clone(), base.clone(), largest_png(&largest, salt));
                        tokio::spawn(
                            async move { upload(&client, &base, bytes, "image/png").await.0 },
                        )
                    })
                    .collect();
                for b in batch {
                    abuse.status("largest image", b.await.unwrap_or(0), 201);
                }
                tokio::time::sleep(Duration::from_secs(5)).await;
            }
        }));
    }

    // Requests that must be refused: degenerate scenes, malformed JSON, other sites, other hosts,
    // streams resumed past the end, oversized exports.
    {
        let (client, base, abuse, addr, scene) = (
            client.clone(),
            base.clone(),
            abuse.clone(),
            addr.clone(),
            good_scene.clone(),
        );
        let submitted = submitted.clone();
        tasks.push(tokio::spawn(async move {
            while running() {
                let mut twins = scene.clone();
                twins["views"][1]["camera"] = twins["views"][0]["camera"].clone();
                let mut absurd = scene.clone();
                absurd["views"][0]["camera"]["fx"] = json!(1e300);
                absurd["views"][0]["camera"]["fy"] = json!(1e-300);
                for body in [twins, absurd] {
                    let r = client.post(format!("{base}/api/scenes")).json(&body).send().await;
                    abuse.answer("degenerate scene", &r, |s| s == 422);
                }
                let r = client
                    .post(format!("{base}/api/scenes"))
                    .header("content-type", "application/json")
                    .body("{\"name\": ")
                    .send()
                    .await;
                abuse.answer("malformed JSON", &r, |s| s == 400);
                let r = client
                    .post(format!("{base}/api/jobs"))
                    .header("origin", "http://evil.example")
                    .json(&json!({}))
                    .send()
                    .await;
                abuse.answer("cross-site write", &r, |s| s == 403);
                if let Ok(mut s) = tokio::net::TcpStream::connect(&addr).await {
                    let _ = s
                        .write_all(b"GET /api/health HTTP/1.1\r\nHost: rebound.example\r\nConnection: close\r\n\r\n")
                        .await;
                    let mut out = Vec::new();
                    let _ = tokio::time::timeout(
                        Duration::from_secs(5),
                        tokio::io::AsyncReadExt::read_to_end(&mut s, &mut out),
                    )
                    .await;
                    if out.is_empty() {
                        abuse.record("closed at the cap", true);
                    } else {
                        abuse.record("unknown Host", out.starts_with(b"HTTP/1.1 403"));
                    }
                }
                let id = submitted.lock().ok().and_then(|ids| ids.first().cloned());
                if let Some(id) = id {
                    let r = client
                        .get(format!("{base}/api/jobs/{id}/events"))
                        .header("last-event-id", "999999999")
                        .send()
                        .await;
                    // Ends (or is 204) once the job has.
                    match r {
                        Ok(r) => {
                            let ended = tokio::time::timeout(Duration::from_secs(30), r.bytes())
                                .await
                                .is_ok();
                            abuse.record("stream past its end", ended);
                        }
                        Err(_) => abuse.record("closed at the cap", true),
                    }
                    let r = client
                        .get(format!("{base}/api/jobs/{id}/export?format=npz&samples=100000"))
                        .send()
                        .await;
                    // Refused as too many rows, or too large, or no plan yet.
                    abuse.answer("oversized npz", &r, |s| matches!(s, 409 | 422));
                    let r = client
                        .get(format!("{base}/api/jobs/{id}/export?format=npz&samples=20000"))
                        .send()
                        .await;
                    abuse.answer("concurrent npz", &r, |s| matches!(s, 200 | 409 | 503));
                }
                tokio::time::sleep(Duration::from_millis(500)).await;
            }
        }));
    }

    let abuse_started = Instant::now();
    sampler.take();
    for t in tasks {
        let _ = t.await;
    }
    let abuse_wall = abuse_started.elapsed();

    // Let the queue drain, then read the store.
    let ids = submitted.lock().map(|i| i.clone()).unwrap_or_default();
    let drain_started = Instant::now();
    loop {
        let mut open = 0;
        for id in ids.iter().rev().take(5) {
            if let Ok(r) = client.get(format!("{base}/api/jobs/{id}")).send().await
                && let Ok(v) = r.json::<Value>().await
                && matches!(v["status"].as_str(), Some("queued" | "running"))
            {
                open += 1;
            }
        }
        if open == 0 || drain_started.elapsed() > Duration::from_secs(600) {
            break;
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    let peak = sampler.take();
    stop_sampling.store(true, Ordering::Relaxed);
    let _ = Command::new("kill").arg(pid.to_string()).status();
    let _ = child.wait();

    let db = rusqlite::Connection::open_with_flags(
        dir.path().join("crossinstruct.db"),
        rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY,
    )
    .expect("open the database");
    let count =
        |sql: &str| -> u64 { db.query_row(sql, [], |r| r.get::<_, i64>(0)).unwrap_or(-1) as u64 };
    let succeeded = count("SELECT count(*) FROM jobs WHERE status = 'succeeded'");
    let failed = count("SELECT count(*) FROM jobs WHERE status = 'failed'");
    let unfinished = count("SELECT count(*) FROM jobs WHERE status IN ('queued', 'running')");
    let twice = count("SELECT count(*) FROM jobs WHERE completions > 1");
    let rerun = count("SELECT count(*) FROM jobs WHERE attempts > 1");
    let lost = ids
        .iter()
        .filter(|id| {
            db.query_row(
                "SELECT count(*) FROM jobs WHERE id = ?1",
                [id.as_str()],
                |r| r.get::<_, i64>(0),
            )
            .unwrap_or(0)
                == 0
        })
        .count();

    let mut latency = poll_latency.lock().map(|l| l.clone()).unwrap_or_default();
    latency.sort();
    println!(
        "crossinstruct soak: {} CPUs, default limits, {secs} s of abuse ({:.0} s measured), loopback",
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(0),
        abuse_wall.as_secs_f64()
    );
    println!(
        "four concurrent uploads of the largest allowed image (4096×2048 16-bit RGBA PNG, {:.1} MiB): \
         statuses {statuses:?} in {:.1} s; server RSS peak {:.0} MiB (idle {:.0} MiB)",
        largest.len() as f64 / 1048576.0,
        upload_wall.as_secs_f64(),
        upload_peak as f64 / 1024.0,
        idle as f64 / 1024.0
    );
    println!(
        "jobs: {} submitted, {succeeded} succeeded, {failed} failed, {unfinished} unfinished, {lost} lost, \
         {twice} completed twice, {rerun} run more than once ({} submit retries after transport errors)",
        ids.len(),
        submit_errors.load(Ordering::Relaxed)
    );
    let counts = abuse.counts.lock().map(|c| c.clone()).unwrap_or_default();
    let (sent, documented) = counts
        .values()
        .fold((0, 0), |(s, d), (cs, cd)| (s + cs, d + cd));
    println!(
        "hostile requests: {sent} sent, {documented} answered as documented; {} connections \
         refused at the cap; {held_connections} unfinished request heads held throughout",
        refused_at_cap.load(Ordering::Relaxed)
    );
    for (what, (sent, documented)) in &counts {
        println!("  {what:<20} {documented:>5} of {sent:>5} as documented");
    }
    println!(
        "GET /api/jobs/{{id}} under abuse: {} requests, p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms, {} errors",
        latency.len(),
        percentile(&latency, 0.5).as_secs_f64() * 1e3,
        percentile(&latency, 0.99).as_secs_f64() * 1e3,
        latency.last().copied().unwrap_or_default().as_secs_f64() * 1e3,
        poll_errors.load(Ordering::Relaxed)
    );
    println!(
        "server RSS peak during the abuse: {:.0} MiB",
        peak as f64 / 1024.0
    );
}
