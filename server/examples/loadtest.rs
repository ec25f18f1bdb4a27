//! Load figure for the server (the README names it): starts the release binary on a loopback
//! port with a fresh data directory, then measures
//! - `POST /api/jobs`: N submissions, 200 at once, all accepted (202), then all finished;
//! - `GET /api/jobs/{id}`: a fixed time of polling with 64 concurrent clients;
//! - the server's resident memory at idle, during the run (peak, `VmHWM`) and after.
//!
//! ```sh
//! cargo build --release -p crossinstruct
//! cargo run --release -p crossinstruct --example loadtest [-- --jobs 400 --concurrency 200 --poll-secs 10]
//! ```

use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde_json::{Value, json};

#[path = "support/mod.rs"]
mod support;
use support::{arg, fixtures, memory, percentile, start_server};

fn report(name: &str, mut lat: Vec<Duration>, wall: Duration) {
    lat.sort();
    println!(
        "{name:<22} {:>6} requests  {:>8.1} req/s  p50 {:>7.2} ms  p99 {:>7.2} ms  max {:>7.2} ms",
        lat.len(),
        lat.len() as f64 / wall.as_secs_f64(),
        percentile(&lat, 0.50).as_secs_f64() * 1e3,
        percentile(&lat, 0.99).as_secs_f64() * 1e3,
        lat.last().copied().unwrap_or_default().as_secs_f64() * 1e3,
    );
}

async fn upload(client: &reqwest::Client, base: &str, path: &Path) -> String {
    let r = client
        .post(format!("{base}/api/images"))
        .header("content-type", "image/png")
        .body(std::fs::read(path).expect("fixture image"))
        .send()
        .await
        .expect("upload");
    let v: Value = r.json().await.expect("json");
    v["id"].as_str().expect("image id").to_string()
}

#[tokio::main]
async fn main() {
    let jobs = arg("--jobs", 400) as usize;
    let concurrency = arg("--concurrency", 200) as usize;
    let poll_secs = arg("--poll-secs", 10);
    let workers = arg("--workers", 2);

    let dir = tempfile::tempdir().expect("temp dir");
    let workers_arg = workers.to_string();
    let (mut child, base) = start_server(&["--workers", &workers_arg], dir.path());
    let pid = child.id();
    let client = reqwest::Client::builder()
        .pool_max_idle_per_host(concurrency)
        .timeout(Duration::from_secs(60))
        .build()
        .expect("client");
    tokio::time::sleep(Duration::from_secs(1)).await;
    let (idle_rss, _) = memory(pid);

    // Inputs: the coffee-push fixture.
    let fx = fixtures().join("coffee-push-v3");
    let mut ins: Value = serde_json::from_slice(
        &std::fs::read(fx.join("demo/instruction.json")).expect("instruction"),
    )
    .expect("json");
    let img = upload(&client, &base, &fx.join("demo/instruction.png")).await;
    ins.as_object_mut().expect("obj").remove("image");
    ins["image_id"] = json!(img);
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
        let id = upload(
            &client,
            &base,
            &fx.join("seed101").join(v["image"].as_str().expect("image")),
        )
        .await;
        v.as_object_mut().expect("obj").remove("image");
        v["image_id"] = json!(id);
    }
    let scene: Value = client
        .post(format!("{base}/api/scenes"))
        .json(&scene)
        .send()
        .await
        .expect("post")
        .json()
        .await
        .expect("json");
    let body = Arc::new(json!({"instruction_ids": [ins["id"]], "scene_id": scene["id"]}));

    // Sample memory while the load runs.
    let sampling = Arc::new(std::sync::atomic::AtomicBool::new(true));
    let sampler = {
        let sampling = sampling.clone();
        std::thread::spawn(move || {
            let mut peak = 0;
            while sampling.load(std::sync::atomic::Ordering::Relaxed) {
                peak = peak.max(memory(pid).0);
                std::thread::sleep(Duration::from_millis(20));
            }
            peak
        })
    };

    // POST /api/jobs, `concurrency` at a time.
    let semaphore = Arc::new(tokio::sync::Semaphore::new(concurrency));
    let start = Instant::now();
    let mut tasks = Vec::new();
    for _ in 0..jobs {
        let (client, base, body, permit) = (
            client.clone(),
            base.clone(),
            body.clone(),
            semaphore.clone().acquire_owned().await.expect("permit"),
        );
        tasks.push(tokio::spawn(async move {
            let t = Instant::now();
            let r = client
                .post(format!("{base}/api/jobs"))
                .json(&*body)
                .send()
                .await;
            let took = t.elapsed();
            drop(permit);
            let r = r.expect("submit");
            let status = r.status().as_u16();
            let v: Value = r.json().await.unwrap_or(Value::Null);
            (status, v["id"].as_str().unwrap_or("").to_string(), took)
        }));
    }
    let mut ids = Vec::new();
    let mut lat = Vec::new();
    let mut refused = 0;
    for t in tasks {
        let (status, id, took) = t.await.expect("task");
        if status == 202 {
            ids.push(id);
        } else {
            refused += 1;
        }
        lat.push(took);
    }
    let submit_wall = start.elapsed();

    // GET /api/jobs/{id} for a fixed time, 64 clients.
    let ids = Arc::new(ids);
    let deadline = Instant::now() + Duration::from_secs(poll_secs);
    let start = Instant::now();
    let mut pollers = Vec::new();
    for k in 0..64usize {
        let (client, base, ids) = (client.clone(), base.clone(), ids.clone());
        pollers.push(tokio::spawn(async move {
            let mut lat = Vec::new();
            let mut i = k;
            while Instant::now() < deadline && !ids.is_empty() {
                let id = &ids[i % ids.len()];
                i += 64;
                let t = Instant::now();
                let r = client
                    .get(format!("{base}/api/jobs/{id}"))
                    .send()
                    .await
                    .expect("poll");
                let ok = r.status() == 200;
                let _ = r.bytes().await;
                lat.push(t.elapsed());
                assert!(ok, "GET /api/jobs/{{id}} failed");
            }
            lat
        }));
    }
    let mut poll_lat = Vec::new();
    for p in pollers {
        poll_lat.extend(p.await.expect("poller"));
    }
    let poll_wall = start.elapsed();

    // Wait until every job has finished (bounded).
    let start = Instant::now();
    let (mut succeeded, mut failed, mut other);
    loop {
        let h: Value = client
            .get(format!("{base}/api/health"))
            .send()
            .await
            .expect("health")
            .json()
            .await
            .expect("json");
        let n = |s: &str| h["jobs"][s].as_u64().unwrap_or(0) as usize;
        (succeeded, failed, other) = (
            n("succeeded"),
            n("failed"),
            n("queued") + n("running") + n("cancelled"),
        );
        if succeeded + failed >= ids.len() || start.elapsed() > Duration::from_secs(900) {
            break;
        }
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
    let drain = start.elapsed();
    sampling.store(false, std::sync::atomic::Ordering::Relaxed);
    let sampled_peak = sampler.join().unwrap_or(0);
    let (_, hwm) = memory(pid);
    tokio::time::sleep(Duration::from_secs(2)).await;
    let (after_rss, _) = memory(pid);

    println!(
        "crossinstruct load test: {} CPUs, {workers} workers, loopback",
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(0)
    );
    report("POST /api/jobs", lat, submit_wall);
    println!(
        "  accepted {} of {jobs} ({concurrency} at once), refused {refused}",
        ids.len()
    );
    report("GET /api/jobs/{id}", poll_lat, poll_wall);
    println!(
        "  jobs finished: {succeeded} succeeded, {failed} failed, {other} not finished; {:.1} s after the polling phase",
        drain.as_secs_f64()
    );
    println!(
        "server memory: idle {:.1} MiB, peak during the run {:.1} MiB (VmHWM {:.1} MiB), after {:.1} MiB",
        idle_rss as f64 / 1024.0,
        sampled_peak as f64 / 1024.0,
        hwm as f64 / 1024.0,
        after_rss as f64 / 1024.0
    );
    let _ = child.kill();
    let _ = child.wait();
}
