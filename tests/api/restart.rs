//! Durability: SIGKILL the server while jobs run, start it again, and every job still ends
//! `succeeded` exactly once.

use std::collections::HashSet;
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use crate::helpers::*;

#[tokio::test]
async fn fifty_jobs_survive_a_kill_and_each_succeeds_exactly_once() {
    let app = spawn_app().await;
    let ins = fixture_instruction(&app, "coffee-push-v3").await;
    let scene = fixture_scene(&app, "coffee-push-v3", "seed101").await;
    let mut ids = Vec::new();
    for i in 0..50 {
        let r = app
            .post("/api/jobs")
            .header("idempotency-key", format!("restart-{i}"))
            .json(&json!({"instruction_ids": [ins], "scene_id": scene}))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 202);
        let job: Value = r.json().await.unwrap();
        ids.push(job["id"].as_str().unwrap().to_string());
    }
    // Let some work start, then kill it hard while jobs are running.
    let start = Instant::now();
    loop {
        let running = app.count("/api/jobs?status=running").await;
        if running > 0 {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "no job started running"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let dir = app.dir.clone();
    let mut app = app;
    app.child.kill().expect("SIGKILL");
    app.child.wait().expect("wait");
    drop(app);

    let app = spawn_with(Options {
        dir: Some(dir),
        ..Options::default()
    })
    .await;
    let jobs = app.list_all("/api/jobs").await;
    assert_eq!(jobs.len(), 50, "no job lost");
    let listed: HashSet<_> = jobs
        .iter()
        .map(|j| j["id"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(listed, ids.iter().cloned().collect::<HashSet<_>>());
    for id in &ids {
        let job = app.wait_for_job(id, Duration::from_secs(300)).await;
        assert_eq!(job["status"], "succeeded", "{job}");
    }
    // Exactly once, from the database itself.
    let db = rusqlite::Connection::open_with_flags(
        app.db_path(),
        rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY,
    )
    .unwrap();
    let bad: i64 = db
        .query_row(
            "SELECT count(*) FROM jobs WHERE completions != 1 OR plan IS NULL",
            [],
            |r| r.get(0),
        )
        .unwrap();
    assert_eq!(bad, 0, "every job completed exactly once");
    let multiple: i64 = db
        .query_row(
            "SELECT count(*) FROM (SELECT job_id FROM job_attempts WHERE outcome = 'succeeded' GROUP BY job_id HAVING count(*) != 1)",
            [],
            |r| r.get(0),
        )
        .unwrap();
    assert_eq!(multiple, 0);
    let succeeded_attempts: i64 = db
        .query_row(
            "SELECT count(*) FROM job_attempts WHERE outcome = 'succeeded'",
            [],
            |r| r.get(0),
        )
        .unwrap();
    assert_eq!(succeeded_attempts, 50);
    // The kill really hit a running job, which was run again.
    let interrupted: i64 = db
        .query_row(
            "SELECT count(*) FROM job_attempts WHERE outcome = 'interrupted'",
            [],
            |r| r.get(0),
        )
        .unwrap();
    assert!(interrupted >= 1, "no attempt was interrupted by the kill");
    // Idempotency keys survived too: resubmitting returns the same job.
    let r = app
        .post("/api/jobs")
        .header("idempotency-key", "restart-7")
        .json(&json!({"instruction_ids": [ins], "scene_id": scene}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let j: Value = r.json().await.unwrap();
    assert_eq!(j["id"], ids[7].as_str());
}
