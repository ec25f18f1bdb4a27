//! Resource limits under careless or hostile input: image bombs, truncated files, a job over
//! the pixel budget, degenerate calibrations, streams resumed past their end, npz exports past
//! their cap, CPU-heavy jobs that must not starve their own lease or cancellation, and rows the
//! program never writes.

use std::time::{Duration, Instant};

use serde_json::{Value, json};

use crate::helpers::*;

fn png_header_only(width: u32, height: u32) -> Vec<u8> {
    fn crc32(bytes: &[u8]) -> u32 {
        let mut crc = 0xFFFF_FFFFu32;
        for &b in bytes {
            crc ^= u32::from(b);
            for _ in 0..8 {
                crc = if crc & 1 != 0 {
                    (crc >> 1) ^ 0xEDB8_8320
                } else {
                    crc >> 1
                };
            }
        }
        !crc
    }
    let mut ihdr = b"IHDR".to_vec();
    ihdr.extend_from_slice(&width.to_be_bytes());
    ihdr.extend_from_slice(&height.to_be_bytes());
    // 16-bit RGBA: the most memory a decode could take.
    ihdr.extend_from_slice(&[16, 6, 0, 0, 0]);
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    // The decoder reads up to the first image data chunk before it reports a size.
    let zlib_start = b"IDAT\x78\x9c".to_vec();
    for chunk in [ihdr, zlib_start] {
        png.extend_from_slice(&(chunk.len() as u32 - 4).to_be_bytes());
        png.extend_from_slice(&chunk);
        png.extend_from_slice(&crc32(&chunk).to_be_bytes());
    }
    png
}

#[tokio::test]
async fn an_image_bomb_is_refused_from_its_header_and_a_truncated_file_is_never_stored() {
    let app = spawn_app().await;
    // 8192 × 8192 fits the side limit but not the pixel budget.
    let p = assert_problem(
        app.upload(png_header_only(8192, 8192), "image/png").await,
        422,
        Some("body"),
    )
    .await;
    let detail = p["detail"].as_str().unwrap_or_default();
    assert!(detail.contains("67108864 px"), "{detail}");

    let whole = jpeg(493, 58);
    for cut in [400, whole.len() / 2, whole.len() - 2] {
        let p = assert_problem(
            app.upload(whole[..cut].to_vec(), "image/jpeg").await,
            422,
            Some("body"),
        )
        .await;
        let detail = p["detail"].as_str().unwrap_or_default();
        // A cut inside the header is already unreadable; past it, only the marker walk notices.
        assert!(
            detail.contains("truncated") || (cut == 400 && detail.contains("header")),
            "{cut}: {p}"
        );
    }
    let png_whole = png(97, 61, 3);
    let p = assert_problem(
        app.upload(png_whole[..png_whole.len() - 20].to_vec(), "image/png")
            .await,
        422,
        Some("body"),
    )
    .await;
    assert!(!p["detail"].as_str().unwrap_or_default().is_empty());
    assert_eq!(app.count("/api/images").await, 0);

    let r = app.upload(whole.clone(), "image/jpeg").await;
    assert_eq!(r.status(), 201);
    // The same bytes again are answered from the store.
    let r = app.upload(whole, "image/jpeg").await;
    assert_eq!(r.status(), 200);
    assert_eq!(app.count("/api/images").await, 1);
}

#[tokio::test]
async fn a_job_whose_images_exceed_the_pixel_budget_is_refused() {
    let app = spawn_with(Options {
        args: vec!["--max-job-pixels".into(), "8000".into()],
        ..Options::default()
    })
    .await;
    // Three 64 × 48 images: 9216 px.
    let (instruction, scene) = small_setup(&app).await;
    let p = assert_problem(
        app.post_json(
            "/api/jobs",
            &json!({"instruction_ids": [instruction], "scene_id": scene}),
        )
        .await,
        422,
        Some("scene_id"),
    )
    .await;
    assert!(
        p["detail"].as_str().unwrap_or_default().contains("9216 px"),
        "{p}"
    );
    assert_eq!(app.count("/api/jobs").await, 0);
}

/// Posts `body` to `path` and checks it is refused with 422 on `field`, saying `says`.
async fn refused(app: &TestApp, path: &str, body: &Value, field: &str, says: &str) {
    let p = assert_problem(app.post_json(path, body).await, 422, Some(field)).await;
    let detail = p["detail"].as_str().unwrap_or_default();
    assert!(detail.contains(says), "{field}: {detail}");
}

#[tokio::test]
async fn degenerate_calibrations_are_refused_with_what_to_fix() {
    let app = spawn_app().await;
    let i1 = app.upload_png(png(64, 48, 1)).await;
    let i2 = app.upload_png(png(64, 48, 2)).await;
    let good = json!({"name": "s", "views": [
        {"image_id": i1, "camera": camera(64, 48)},
        {"image_id": i2, "camera": camera_beside(64, 48)}
    ], "workspace": {"min": [-0.3, -0.3, 0.0], "max": [0.3, 0.3, 0.3]}});
    let r = app.post_json("/api/scenes", &good).await;
    assert_eq!(r.status(), 201, "{:?}", r.text().await);

    let mut twins = good.clone();
    twins["views"][1]["camera"] = camera(64, 48);
    refused(&app, "/api/scenes", &twins, "views", "0.00° apart").await;

    // Turned half a turn about y: it looks away from the workspace.
    let mut away = good.clone();
    away["views"][0]["camera"]["world_from_camera"] = json!([
        [-1.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, -1.0, -1.0],
        [0.0, 0.0, 0.0, 1.0]
    ]);
    refused(
        &app,
        "/api/scenes",
        &away,
        "views[0].camera",
        "does not look at the workspace",
    )
    .await;
    // Without a workspace, two cameras looking away from each other share nothing to see.
    let mut away_no_workspace = away.clone();
    away_no_workspace
        .as_object_mut()
        .map(|o| o.remove("workspace"));
    refused(
        &app,
        "/api/scenes",
        &away_no_workspace,
        "views",
        "common point",
    )
    .await;

    let mut absurd = good.clone();
    absurd["views"][1]["camera"]["fx"] = json!(1e300);
    absurd["views"][1]["camera"]["fy"] = json!(1e-300);
    refused(
        &app,
        "/api/scenes",
        &absurd,
        "views[1].camera",
        "focal lengths",
    )
    .await;
    assert_eq!(app.count("/api/scenes").await, 1);
}

#[tokio::test]
async fn an_event_stream_resumed_past_the_last_event_ends_when_the_job_does() {
    let app = spawn_idle().await;
    let (instruction, scene) = small_setup(&app).await;
    let r = app
        .post_json(
            "/api/jobs",
            &json!({"instruction_ids": [instruction], "scene_id": scene}),
        )
        .await;
    let job: Value = r.json().await.expect("job");
    let id = job["id"].as_str().expect("id").to_string();
    let events = app
        .get(&format!("/api/jobs/{id}/events"))
        .header("last-event-id", "1000000000")
        .send()
        .await
        .expect("events");
    assert_eq!(events.status(), 200);
    let reader = tokio::spawn(read_sse(events, 100));
    tokio::time::sleep(Duration::from_millis(300)).await;
    let r = app
        .post(&format!("/api/jobs/{id}/cancel"))
        .send()
        .await
        .expect("cancel");
    assert!(r.status().is_success(), "{}", r.status());
    // `read_sse` panics on a stream that stalls for 60 s; this one must end.
    tokio::time::timeout(Duration::from_secs(30), reader)
        .await
        .expect("the stream ended")
        .expect("reader");
}

/// The push-button task scaled up `factor` times: views near the per-job pixel budget, so
/// planning is seconds of CPU work.
async fn large_job(app: &TestApp, factor: f64) -> Value {
    let dir =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/tasks/push-button");
    let instruction = post_instruction_dir(app, &dir).await;

    let mut scene: Value =
        serde_json::from_slice(&std::fs::read(dir.join("scene/scene.json")).expect("scene"))
            .expect("json");
    for view in scene["views"].as_array_mut().expect("views") {
        let file = view["image"].as_str().expect("image").to_string();
        let original = image::open(dir.join("scene").join(&file)).expect("view");
        let camera = &mut view["camera"];
        let (w, h) = (
            (f64::from(original.width()) * factor).round() as u32,
            (f64::from(original.height()) * factor).round() as u32,
        );
        for key in ["fx", "fy"] {
            camera[key] = json!(camera[key].as_f64().expect("focal") * factor);
        }
        for key in ["cx", "cy"] {
            camera[key] = json!((camera[key].as_f64().expect("centre") + 0.5) * factor - 0.5);
        }
        camera["width"] = json!(w);
        camera["height"] = json!(h);
        let scaled = original.resize_exact(w, h, image::imageops::FilterType::Triangle);
        let mut png = std::io::Cursor::new(Vec::new());
        scaled
            .write_to(&mut png, image::ImageFormat::Png)
            .expect("encode");
        let id = app.upload_png(png.into_inner()).await;
        let obj = view.as_object_mut().expect("view");
        obj.remove("image");
        obj.insert("image_id".into(), Value::String(id));
    }
    let r = app.post_json("/api/scenes", &scene).await;
    assert_eq!(r.status(), 201, "{:?}", r.text().await);
    let scene: Value = r.json().await.expect("json");
    json!({"instruction_ids": [instruction], "scene_id": scene["id"]})
}

/// Polls a job until `until` holds for it; returns the job and when that was seen.
async fn poll_job(app: &TestApp, id: &str, until: impl Fn(&Value) -> bool) -> (Value, Instant) {
    let deadline = Instant::now() + Duration::from_secs(180);
    loop {
        let job = app.get_json(&format!("/api/jobs/{id}")).await;
        if until(&job) {
            return (job, Instant::now());
        }
        assert!(
            Instant::now() < deadline,
            "job never reached the state: {job}"
        );
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
}

#[tokio::test]
async fn cpu_heavy_planning_keeps_its_lease_and_stops_at_once_when_cancelled() {
    // A lease of 2 s is renewed every 0.67 s; planning these views takes longer than that, so a
    // heartbeat stalled by the planning would lose the lease and the job would run again.
    let app = spawn_with(Options {
        workers: Some(1),
        args: vec!["--lease-secs".into(), "2".into()],
        ..Options::default()
    })
    .await;
    // 3264 × 2448 views and the instruction: 16.3 Mpx, within the default budget of 16.8 Mpx.
    let submit = large_job(&app, 5.1).await;

    let r = app.post_json("/api/jobs", &submit).await;
    assert_eq!(r.status(), 202);
    let id = r.json::<Value>().await.expect("job")["id"]
        .as_str()
        .expect("id")
        .to_string();
    let (_, running) = poll_job(&app, &id, |j| j["status"] == "running").await;
    let (done, finished) = poll_job(&app, &id, |j| {
        !matches!(j["status"].as_str(), Some("queued" | "running"))
    })
    .await;
    assert_eq!(done["status"], "succeeded", "{done}");
    assert_eq!(done["attempts"], 1, "the job ran again: {done}");
    let planning = finished - running;

    // The same job again, cancelled as soon as it runs: it ends long before planning would.
    let r = app.post_json("/api/jobs", &submit).await;
    let id = r.json::<Value>().await.expect("job")["id"]
        .as_str()
        .expect("id")
        .to_string();
    poll_job(&app, &id, |j| j["status"] == "running").await;
    let asked = Instant::now();
    let r = app
        .post(&format!("/api/jobs/{id}/cancel"))
        .send()
        .await
        .expect("cancel");
    assert!(r.status().is_success(), "{}", r.status());
    let (cancelled, stopped) = poll_job(&app, &id, |j| {
        !matches!(j["status"].as_str(), Some("queued" | "running"))
    })
    .await;
    assert_eq!(cancelled["status"], "cancelled", "{cancelled}");
    let took = stopped - asked;
    assert!(
        took < planning / 2,
        "cancelling took {took:?}; the whole planning takes {planning:?}"
    );
    // The worker logs the outcome the database recorded, right after recording it.
    let logged = |outcome: &str| {
        let log = std::fs::read_to_string(app.dir.path().join("server.log")).unwrap_or_default();
        log.lines()
            .any(|l| l.contains(&id) && l.contains(&format!("outcome=\"{outcome}\"")))
    };
    let deadline = Instant::now() + Duration::from_secs(10);
    while !logged("cancelled") && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert!(
        logged("cancelled"),
        "the worker did not log {id} as cancelled"
    );
    assert!(!logged("failed"), "the worker logged {id} as failed");
}

#[tokio::test]
async fn npz_exports_are_capped_in_size_and_in_how_many_run_at_once() {
    let app = spawn_with(Options {
        args: vec![
            "--max-export-bytes".into(),
            "50000000".into(),
            "--max-concurrent-exports".into(),
            "1".into(),
        ],
        ..Options::default()
    })
    .await;
    let job = run_fixture_job(&app, Duration::from_secs(120)).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    let id = job["id"].as_str().expect("id");
    let export = |query: String| {
        let app = &app;
        async move {
            app.get(&format!("/api/jobs/{id}/export?format=npz&{query}"))
                .send()
                .await
                .expect("export")
        }
    };
    // 10 000 samples of 50 steps make a 53 MB file: refused before anything is sampled.
    let p = assert_problem(export("samples=10000".into()).await, 422, Some("samples")).await;
    assert!(
        p["detail"]
            .as_str()
            .unwrap_or_default()
            .contains("at most 47.7 MiB"),
        "{p}"
    );

    // A large export whose reader has not read yet holds the one slot…
    let held = export("samples=8000".into()).await;
    assert_eq!(held.status(), 200);
    let busy = export("samples=2".into()).await;
    assert_eq!(busy.status(), 503);
    assert_eq!(
        busy.headers()
            .get("retry-after")
            .and_then(|v| v.to_str().ok()),
        Some("1")
    );
    assert_problem(busy, 503, None).await;
    // …and gives it back once it has been read to the end.
    let bytes = held.bytes().await.expect("body");
    assert!(bytes.len() > 1_000_000, "{} bytes", bytes.len());
    assert_eq!(&bytes[..2], b"PK");
    let mut ok = false;
    for _ in 0..50 {
        let r = export("samples=2".into()).await;
        if r.status() == 200 {
            ok = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert!(ok, "the export slot was never given back");
}

#[tokio::test]
async fn a_job_row_with_an_unknown_status_is_an_error_not_a_failed_job() {
    let app = spawn_idle().await;
    let (instruction, scene) = small_setup(&app).await;
    let r = app
        .post_json(
            "/api/jobs",
            &json!({"instruction_ids": [instruction], "scene_id": scene}),
        )
        .await;
    let id = r.json::<Value>().await.expect("job")["id"]
        .as_str()
        .expect("id")
        .to_string();
    {
        let db = rusqlite::Connection::open(app.db_path()).expect("open the database");
        // What a bad migration or a hand edit could leave behind (the column has no CHECK).
        db.execute_batch("PRAGMA ignore_check_constraints = ON")
            .expect("pragma");
        db.execute(
            "UPDATE jobs SET status = 'paused' WHERE id = ?1",
            [id.as_str()],
        )
        .expect("update");
    }
    let r = app
        .get(&format!("/api/jobs/{id}"))
        .send()
        .await
        .expect("get");
    let p = assert_problem(r, 500, None).await;
    assert_ne!(p["status"], "failed");
    app.assert_alive().await;
}
