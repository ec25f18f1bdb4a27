//! Jobs against a reasoner that cannot answer: temporary failures are retried with backoff and
//! then fail with the reason; a job stuck in a backend call can be cancelled; the backend's key
//! reaches neither the log nor the database.

use std::time::Duration;

use serde_json::json;

use crate::helpers::*;

fn reasoner_at(url: &str) -> Vec<(String, String)> {
    [
        ("CROSSINSTRUCT_REASONER", "openai"),
        ("CROSSINSTRUCT_REASONER_BASE_URL", url),
        ("CROSSINSTRUCT_REASONER_API_KEY", "sk-test-very-secret"),
        ("CROSSINSTRUCT_RETRIES", "0"),
        ("CROSSINSTRUCT_CALL_TIMEOUT_SECS", "60"),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v.to_string()))
    .collect()
}

#[tokio::test]
async fn unreachable_backend_is_retried_then_fails_with_the_reason() {
    // A port nobody listens on: every call is refused at once.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let app = spawn_with(Options {
        env: reasoner_at(&format!("http://127.0.0.1:{port}/v1")),
        args: vec!["--max-attempts".into(), "2".into()],
        ..Options::default()
    })
    .await;
    let job = run_fixture_job(&app, Duration::from_secs(60)).await;
    assert_eq!(job["status"], "failed", "{job}");
    assert_eq!(job["attempts"], 2, "{job}");
    let error = job["error"].as_str().unwrap();
    assert!(error.contains("gave up after 2 attempts"), "{error}");
    // The key is in neither the log nor the database.
    let log = std::fs::read_to_string(app.dir.path().join("server.log")).unwrap();
    assert!(!log.contains("sk-test-very-secret"));
    let db = std::fs::read(app.db_path()).unwrap();
    assert!(!db.windows(19).any(|w| w == b"sk-test-very-secret"));
    let h = app.get_json("/api/health").await;
    assert!(
        h["backends"]["reasoner"]
            .as_str()
            .unwrap()
            .starts_with("openai")
    );
}

#[tokio::test]
async fn a_running_job_stuck_in_a_backend_call_can_be_cancelled() {
    // Accepts connections and never answers.
    let silent = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = silent.local_addr().unwrap().port();
    let app = spawn_with(Options {
        env: reasoner_at(&format!("http://127.0.0.1:{port}/v1")),
        ..Options::default()
    })
    .await;
    let ins = fixture_instruction(&app, "coffee-push-v3").await;
    let scene = fixture_scene(&app, "coffee-push-v3", "seed101").await;
    let r = app
        .post_json(
            "/api/jobs",
            &json!({"instruction_ids": [ins], "scene_id": scene}),
        )
        .await;
    let job: serde_json::Value = r.json().await.unwrap();
    let id = job["id"].as_str().unwrap().to_string();
    let start = std::time::Instant::now();
    while app.get_json(&format!("/api/jobs/{id}")).await["status"] != "running" {
        assert!(start.elapsed() < Duration::from_secs(20), "never started");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let r = app
        .post(&format!("/api/jobs/{id}/cancel"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    let asked: serde_json::Value = r.json().await.unwrap();
    assert!(asked["cancel_requested"].as_bool().unwrap());
    let job = app.wait_for_job(&id, Duration::from_secs(10)).await;
    assert_eq!(job["status"], "cancelled", "{job}");
    drop(silent);
}
