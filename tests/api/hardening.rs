//! The server under hostile or careless clients on the wire: connections that never finish,
//! heads hyper cannot parse, unknown host names, requests from other sites, links out of the
//! file server's directory (resource limits are in `limits.rs`).

use std::time::{Duration, Instant};

use serde_json::{Value, json};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

use crate::helpers::*;

fn addr(app: &TestApp) -> String {
    app.base.trim_start_matches("http://").to_string()
}

/// Sends raw bytes and reads until the server closes the connection (or `wait` passes).
/// Returns what was read and whether the server closed it.
async fn raw(app: &TestApp, request: &[u8], wait: Duration) -> (String, bool) {
    let mut stream = TcpStream::connect(addr(app)).await.expect("connect");
    stream.write_all(request).await.expect("write");
    let mut out = Vec::new();
    let closed = tokio::time::timeout(wait, stream.read_to_end(&mut out))
        .await
        .is_ok();
    (String::from_utf8_lossy(&out).into_owned(), closed)
}

fn body_of(response: &str) -> Value {
    let (_, body) = response.split_once("\r\n\r\n").unwrap_or_default();
    serde_json::from_str(body).unwrap_or(Value::Null)
}

#[tokio::test]
async fn a_request_head_that_never_ends_is_dropped_after_the_header_timeout() {
    let app = spawn_with(Options {
        args: vec!["--header-read-timeout-secs".into(), "1".into()],
        ..Options::default()
    })
    .await;
    let started = Instant::now();
    let (answer, closed) = raw(
        &app,
        b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\n",
        Duration::from_secs(20),
    )
    .await;
    assert!(
        closed,
        "the connection was still open after 20 s: {answer:?}"
    );
    assert!(
        started.elapsed() >= Duration::from_millis(900),
        "closed before the timeout"
    );
    // A whole request on a fresh connection is still served.
    app.assert_alive().await;
}

#[tokio::test]
async fn connections_past_the_cap_are_closed_and_the_server_recovers() {
    let app = spawn_with(Options {
        args: vec!["--max-connections".into(), "3".into()],
        ..Options::default()
    })
    .await;
    let mut held = Vec::new();
    for _ in 0..3 {
        let mut s = TcpStream::connect(addr(&app)).await.expect("connect");
        s.write_all(b"GET /api/health HTTP/1.1\r\n")
            .await
            .expect("write");
        held.push(s);
    }
    // Give the accept loop time to take the three.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let (answer, closed) = raw(
        &app,
        b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n",
        Duration::from_secs(10),
    )
    .await;
    assert!(closed && answer.is_empty(), "over the cap: {answer:?}");
    drop(held);
    tokio::time::sleep(Duration::from_millis(300)).await;
    app.assert_alive().await;
}

#[tokio::test]
async fn request_heads_hyper_cannot_parse_get_problems_too() {
    let app = spawn_app().await;
    let (answer, _) = raw(
        &app,
        b"POST /api/images HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: twelve\r\n\r\n",
        Duration::from_secs(10),
    )
    .await;
    assert!(answer.starts_with("HTTP/1.1 400"), "{answer}");
    assert!(answer.contains("application/problem+json"), "{answer}");
    assert_eq!(body_of(&answer)["status"], 400, "{answer}");

    let long = format!(
        "GET /api/images?{} HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n",
        "a".repeat(70_000)
    );
    let (answer, _) = raw(&app, long.as_bytes(), Duration::from_secs(10)).await;
    assert!(
        answer.starts_with("HTTP/1.1 414"),
        "{}",
        &answer[..100.min(answer.len())]
    );
    assert_eq!(body_of(&answer)["status"], 414);
    app.assert_alive().await;
}

/// A PNG that declares `width × height` in its header (valid chunk checksums, no pixels).
#[tokio::test]
async fn unknown_host_names_and_cross_site_writes_are_refused() {
    let app = spawn_app().await;
    let (answer, _) = raw(
        &app,
        b"GET /api/health HTTP/1.1\r\nHost: rebound.example:8080\r\nConnection: close\r\n\r\n",
        Duration::from_secs(10),
    )
    .await;
    assert!(answer.starts_with("HTTP/1.1 403"), "{answer}");
    assert!(
        body_of(&answer)["detail"]
            .as_str()
            .unwrap_or_default()
            .contains("--allowed-host rebound.example"),
        "{answer}"
    );
    for host in ["localhost:1", "ui.localhost", "[::1]:8080", "10.1.2.3:80"] {
        let request =
            format!("GET /api/health HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n");
        let (answer, _) = raw(&app, request.as_bytes(), Duration::from_secs(10)).await;
        assert!(answer.starts_with("HTTP/1.1 200"), "{host}: {answer}");
    }

    let (instruction, scene) = small_setup(&app).await;
    let submit = json!({"instruction_ids": [instruction], "scene_id": scene});
    let r = app
        .post("/api/jobs")
        .header("origin", "http://evil.example")
        .json(&submit)
        .send()
        .await
        .expect("post");
    assert_problem(r, 403, None).await;
    let r = app
        .post("/api/jobs")
        .header("sec-fetch-site", "cross-site")
        .json(&submit)
        .send()
        .await
        .expect("post");
    assert_problem(r, 403, None).await;
    assert_eq!(app.count("/api/jobs").await, 0);
    // The UI's own origin may.
    let r = app
        .post("/api/jobs")
        .header("origin", &app.base)
        .header("sec-fetch-site", "same-origin")
        .json(&submit)
        .send()
        .await
        .expect("post");
    assert_eq!(r.status(), 202);

    let named = spawn_with(Options {
        args: vec!["--allowed-host".into(), "robot-lab.example".into()],
        ..Options::default()
    })
    .await;
    let (answer, _) = raw(
        &named,
        b"GET /api/health HTTP/1.1\r\nHost: robot-lab.example:8080\r\nConnection: close\r\n\r\n",
        Duration::from_secs(10),
    )
    .await;
    assert!(answer.starts_with("HTTP/1.1 200"), "{answer}");
}

#[tokio::test]
async fn health_shows_job_counts_only_with_the_token_and_openapi_names_this_version() {
    let app = spawn_with(Options {
        token: Some("s3cret".into()),
        ..Options::default()
    })
    .await;
    let open: Value = app
        .client
        .get(app.url("/api/health"))
        .send()
        .await
        .expect("health")
        .json()
        .await
        .expect("json");
    assert_eq!(open["status"], "ok");
    assert!(open.get("jobs").is_none(), "{open}");
    let with_token = app.get_json("/api/health").await;
    assert!(with_token["jobs"].is_object(), "{with_token}");

    let doc = app.get_json("/api/openapi.json").await;
    assert_eq!(doc["info"]["version"], env!("CARGO_PKG_VERSION"));
    assert!(doc["info"].get("contact").is_none(), "{}", doc["info"]);
}

#[cfg(unix)]
#[tokio::test]
async fn the_file_server_does_not_follow_links_out_of_its_directory() {
    let outside = tempfile::tempdir().expect("dir");
    std::fs::write(outside.path().join("secret.txt"), "not for the web").expect("write");
    let web = tempfile::tempdir().expect("dir");
    std::fs::write(
        web.path().join("index.html"),
        "<!doctype html><title>ui</title>",
    )
    .expect("write");
    std::os::unix::fs::symlink(
        outside.path().join("secret.txt"),
        web.path().join("leak.txt"),
    )
    .expect("symlink");
    std::os::unix::fs::symlink(outside.path(), web.path().join("out")).expect("symlink");
    let app = spawn_with(Options {
        args: vec!["--static-dir".into(), web.path().display().to_string()],
        ..Options::default()
    })
    .await;
    let r = app.get("/").send().await.expect("index");
    assert_eq!(r.status(), 200);
    for path in [
        "/leak.txt",
        "/out/secret.txt",
        "/out/../out/secret.txt",
        "/%2e%2e/secret.txt",
    ] {
        let r = app.get(path).send().await.expect("get");
        assert_eq!(r.status(), 404, "{path}");
        assert!(
            !r.text()
                .await
                .unwrap_or_default()
                .contains("not for the web"),
            "{path}"
        );
    }
}
