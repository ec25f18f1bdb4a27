//! Health, OpenAPI, the UI page, routing errors, headers, shutdown.

use std::time::Duration;

use crate::helpers::*;

#[tokio::test]
async fn health_reports_status_version_and_backends() {
    let app = spawn_app().await;
    let h = app.get_json("/api/health").await;
    assert_eq!(h["status"], "ok");
    assert_eq!(h["version"], env!("CARGO_PKG_VERSION"));
    assert!(h["backends"]["reasoner"].is_string());
    assert!(h["backends"]["pointer"].is_string());
}

#[tokio::test]
async fn openapi_document_describes_every_endpoint() {
    let app = spawn_app().await;
    let doc = app.get_json("/api/openapi.json").await;
    assert!(doc["openapi"].as_str().is_some_and(|v| v.starts_with("3.")));
    let paths = doc["paths"].as_object().expect("paths");
    for p in [
        "/api/health",
        "/api/images",
        "/api/images/{id}",
        "/api/instructions",
        "/api/instructions/{id}",
        "/api/scenes",
        "/api/scenes/{id}",
        "/api/jobs",
        "/api/jobs/{id}",
        "/api/jobs/{id}/events",
        "/api/jobs/{id}/cancel",
        "/api/jobs/{id}/plan",
    ] {
        assert!(
            paths.contains_key(p),
            "{p} missing from the OpenAPI document"
        );
    }
    for m in ["get", "put", "delete"] {
        assert!(paths["/api/instructions/{id}"].get(m).is_some(), "{m}");
    }
    let schemas = doc["components"]["schemas"].as_object().expect("schemas");
    for s in [
        "Problem",
        "Instruction",
        "Stroke",
        "CameraCalibration",
        "Job",
    ] {
        assert!(schemas.contains_key(s), "schema {s}");
    }
}

#[tokio::test]
async fn root_serves_html_with_strict_security_headers() {
    let app = spawn_app().await;
    let r = app.client.get(app.url("/")).send().await.expect("get /");
    assert_eq!(r.status(), 200);
    let h = r.headers();
    assert!(
        h["content-type"]
            .to_str()
            .unwrap_or("")
            .starts_with("text/html")
    );
    assert_eq!(h["x-content-type-options"], "nosniff");
    let csp = h["content-security-policy"].to_str().unwrap_or("");
    assert!(csp.contains("default-src 'self'") && csp.contains("frame-ancestors 'none'"));
    assert!(
        h.get("access-control-allow-origin").is_none(),
        "no CORS by default"
    );
}

#[tokio::test]
async fn unknown_routes_and_methods_are_problems() {
    let app = spawn_app().await;
    assert_problem(
        app.get("/api/nothing-here").send().await.unwrap(),
        404,
        None,
    )
    .await;
    assert_problem(app.get("/no/such/page").send().await.unwrap(), 404, None).await;
    assert_problem(app.delete("/api/jobs").send().await.unwrap(), 405, None).await;
    app.assert_alive().await;
}

#[tokio::test]
async fn sigterm_shuts_down_cleanly() {
    let mut app = spawn_app().await;
    app.assert_alive().await;
    let pid = app.child.id().to_string();
    let status = std::process::Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .expect("kill");
    assert!(status.success());
    let start = std::time::Instant::now();
    loop {
        if let Some(status) = app.child.try_wait().expect("wait") {
            assert!(status.success(), "exit status {status}");
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "did not stop on SIGTERM"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

#[tokio::test]
async fn a_second_server_on_the_same_data_dir_is_refused() {
    let app = spawn_app().await;
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_crossinstruct"))
        .args(["serve", "--addr", "127.0.0.1:0", "--data-dir"])
        .arg(app.dir.path().join("data"))
        .output()
        .expect("run");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("another crossinstruct server"));
    app.assert_alive().await;
}
