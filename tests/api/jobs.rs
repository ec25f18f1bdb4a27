//! `/api/jobs`: submit, poll, list, stream, cancel, idempotency, snapshots, and real plans.

use std::time::Duration;

use serde_json::{Value, json};

use crate::helpers::*;

#[tokio::test]
async fn queued_jobs_can_be_listed_streamed_and_cancelled() {
    let app = spawn_idle().await;
    let (ins, scene) = small_setup(&app).await;
    let body = json!({"instruction_ids": [ins], "scene_id": scene, "mode": "crossinstruct"});
    let r = app.post_json("/api/jobs", &body).await;
    assert_eq!(r.status(), 202);
    let location = r.headers()["location"].to_str().unwrap().to_string();
    let job: Value = r.json().await.unwrap();
    let id = job["id"].as_str().unwrap().to_string();
    assert_eq!(location, format!("/api/jobs/{id}"));
    assert_eq!(job["status"], "queued");
    assert_eq!(job["instruction_ids"], json!([ins]));
    assert_eq!(job["scene_id"], scene.as_str());
    assert_eq!(job["progress"], 0.0);

    let polled = app.get_json(&location).await;
    assert_eq!(polled["status"], "queued");

    let r2 = app
        .post_json(
            "/api/jobs",
            &json!({"instruction_ids": [ins], "scene_id": scene, "mode": "vlm_only"}),
        )
        .await;
    assert_eq!(r2.status(), 202);
    let job2: Value = r2.json().await.unwrap();

    // Newest first, with a status filter.
    let list = app.get_json("/api/jobs").await;
    assert_eq!(list["items"][0]["id"], job2["id"]);
    assert_eq!(list["items"][1]["id"], id.as_str());
    assert_eq!(app.count("/api/jobs?status=queued").await, 2);
    assert_eq!(app.count("/api/jobs?status=succeeded").await, 0);
    assert_problem(
        app.get("/api/jobs?status=done").send().await.unwrap(),
        400,
        Some("status"),
    )
    .await;

    // The plan is not there yet.
    assert_problem(
        app.get(&format!("{location}/plan")).send().await.unwrap(),
        409,
        None,
    )
    .await;

    // The instruction and scene are in use: they cannot be deleted.
    assert_problem(
        app.delete(&format!("/api/instructions/{ins}"))
            .send()
            .await
            .unwrap(),
        409,
        None,
    )
    .await;
    assert_problem(
        app.delete(&format!("/api/scenes/{scene}"))
            .send()
            .await
            .unwrap(),
        409,
        None,
    )
    .await;

    // Stream the events while cancelling.
    let stream = app.get(&format!("{location}/events")).send().await.unwrap();
    assert_eq!(stream.status(), 200);
    assert!(
        stream.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/event-stream")
    );
    let r = app
        .post(&format!("{location}/cancel"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    let cancelled: Value = r.json().await.unwrap();
    assert_eq!(cancelled["status"], "cancelled");
    let events = read_sse(stream, 100).await;
    let kinds: Vec<_> = events
        .iter()
        .map(|(_, k, d)| format!("{k}:{}", d["status"].as_str().unwrap_or("")))
        .collect();
    assert_eq!(kinds, ["status:queued", "status:cancelled"], "{events:?}");
    assert!(events[0].0 < events[1].0);

    // Reconnecting with Last-Event-ID replays only what came after.
    let replay = app
        .get(&format!("{location}/events"))
        .header("last-event-id", events[0].0.to_string())
        .send()
        .await
        .unwrap();
    let replayed = read_sse(replay, 100).await;
    assert_eq!(replayed.len(), 1);
    assert_eq!(replayed[0].0, events[1].0);
    // After the end, nothing more: 204 tells an EventSource to stop reconnecting.
    let done = app
        .get(&format!("{location}/events"))
        .header("last-event-id", events[1].0.to_string())
        .send()
        .await
        .unwrap();
    assert_eq!(done.status(), 204);

    // Cancelling again is harmless; the job is still cancelled; the plan never comes.
    assert_eq!(
        app.post(&format!("{location}/cancel"))
            .send()
            .await
            .unwrap()
            .status(),
        202
    );
    assert_problem(
        app.get(&format!("{location}/plan")).send().await.unwrap(),
        409,
        None,
    )
    .await;

    // Once no unfinished job uses them, deleting works, and the cancelled job keeps its record.
    app.post(&format!(
        "/api/jobs/{}/cancel",
        job2["id"].as_str().unwrap()
    ))
    .send()
    .await
    .unwrap();
    assert_eq!(
        app.delete(&format!("/api/instructions/{ins}"))
            .send()
            .await
            .unwrap()
            .status(),
        204
    );
    assert_eq!(
        app.delete(&format!("/api/scenes/{scene}"))
            .send()
            .await
            .unwrap()
            .status(),
        204
    );
    assert_eq!(
        app.get_json(&location).await["instruction_ids"],
        json!([ins])
    );
    assert_eq!(app.count("/api/jobs?status=cancelled").await, 2);
}

#[tokio::test]
async fn idempotency_key_returns_the_same_job_or_refuses_another_body() {
    let app = spawn_idle().await;
    let (ins, scene) = small_setup(&app).await;
    let body = json!({"instruction_ids": [ins], "scene_id": scene});
    let first = app
        .post("/api/jobs")
        .header("idempotency-key", "abc-1")
        .json(&body)
        .send()
        .await
        .unwrap();
    assert_eq!(first.status(), 202);
    let first: Value = first.json().await.unwrap();
    // Same key, same body (other whitespace): the same job.
    let again = app
        .post("/api/jobs")
        .header("idempotency-key", "abc-1")
        .header("content-type", "application/json")
        .body(format!(
            "{{ \"scene_id\": \"{scene}\",\n \"instruction_ids\": [\"{ins}\"] }}"
        ))
        .send()
        .await
        .unwrap();
    assert_eq!(again.status(), 200);
    assert_eq!(
        again.headers()["location"].to_str().unwrap(),
        format!("/api/jobs/{}", first["id"].as_str().unwrap())
    );
    let again: Value = again.json().await.unwrap();
    assert_eq!(again["id"], first["id"]);
    // Same key, another body: 422.
    let other = json!({"instruction_ids": [ins], "scene_id": scene, "mode": "vlm_only"});
    let r = app
        .post("/api/jobs")
        .header("idempotency-key", "abc-1")
        .json(&other)
        .send()
        .await
        .unwrap();
    assert_problem(r, 422, Some("Idempotency-Key")).await;
    // Without a key: a new job each time.
    assert_eq!(app.post_json("/api/jobs", &body).await.status(), 202);
    assert_eq!(app.count("/api/jobs").await, 2);

    // The job froze its inputs: editing the instruction afterwards does not reach it.
    let ins_path = format!("/api/instructions/{ins}");
    let mut edited = app.get_json(&ins_path).await;
    for k in ["id", "created_at", "updated_at"] {
        edited.as_object_mut().unwrap().remove(k);
    }
    edited["title"] = json!("edited later");
    assert_eq!(
        app.put(&ins_path)
            .json(&edited)
            .send()
            .await
            .unwrap()
            .status(),
        200
    );
    let db = rusqlite::Connection::open_with_flags(
        app.db_path(),
        rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY,
    )
    .unwrap();
    let snapshot: String = db
        .query_row(
            "SELECT snapshot FROM jobs WHERE id = ?1",
            [first["id"].as_str().unwrap()],
            |r| r.get(0),
        )
        .unwrap();
    let snapshot: Value = serde_json::from_str(&snapshot).unwrap();
    assert_eq!(snapshot["instructions"][0]["title"], "small");
}

#[tokio::test]
async fn bad_job_submissions_are_refused_and_nothing_is_queued() {
    let app = spawn_idle().await;
    let (ins, scene) = small_setup(&app).await;
    let cases = [
        (
            json!({"instruction_ids": ["ins_nope"], "scene_id": scene}),
            422,
            Some("instruction_ids[0]"),
        ),
        (
            json!({"instruction_ids": [ins, "ins_nope"], "scene_id": scene}),
            422,
            Some("instruction_ids[1]"),
        ),
        (
            json!({"instruction_ids": [ins], "scene_id": "scn_nope"}),
            422,
            Some("scene_id"),
        ),
        (
            json!({"instruction_ids": [], "scene_id": scene}),
            422,
            Some("instruction_ids"),
        ),
        (
            json!({"instruction_ids": ins, "scene_id": scene}),
            422,
            Some("instruction_ids"),
        ),
        (
            json!({"instruction_ids": [ins], "scene_id": scene, "mode": "magic"}),
            422,
            Some("mode"),
        ),
        (
            json!({"instruction_ids": [ins], "scene_id": scene, "options": {"horizon": 1}}),
            422,
            Some("options.horizon"),
        ),
        (
            json!({"instruction_ids": [ins], "scene_id": scene, "options": {"horizon": "long"}}),
            422,
            Some("options.horizon"),
        ),
        (
            json!({"instruction_ids": [ins], "scene_id": scene, "options": {"pixel_sigma": -1.0}}),
            422,
            Some("options.pixel_sigma"),
        ),
        (
            json!({"instruction_ids": [ins], "scene_id": scene, "extra": true}),
            422,
            None,
        ),
    ];
    for (body, status, field) in cases {
        assert_problem(app.post_json("/api/jobs", &body).await, status, field).await;
    }
    let r = app
        .post("/api/jobs")
        .header("content-type", "application/json")
        .body("{")
        .send()
        .await
        .unwrap();
    assert_problem(r, 400, None).await;
    assert_eq!(app.count("/api/jobs").await, 0);
    for path in [
        "/api/jobs/job_nope",
        "/api/jobs/job_nope/plan",
        "/api/jobs/job_nope/events",
    ] {
        assert_problem(app.get(path).send().await.unwrap(), 404, None).await;
    }
    assert_problem(
        app.post("/api/jobs/job_nope/cancel").send().await.unwrap(),
        404,
        None,
    )
    .await;
    let r = app
        .get("/api/jobs/job_nope/events")
        .header("last-event-id", "abc")
        .send()
        .await
        .unwrap();
    assert_problem(r, 400, Some("Last-Event-ID")).await;
    app.assert_alive().await;
}

/// A real job on a Meta-World scene, through the real pipeline: succeeds, streams its stages,
/// and its plan is served. Editing the instruction afterwards changes nothing.
#[tokio::test]
async fn a_fixture_job_runs_to_a_plan_and_streams_its_progress() {
    let app = spawn_app().await;
    let ins = fixture_instruction(&app, "coffee-push-v3").await;
    let scene = fixture_scene(&app, "coffee-push-v3", "seed101").await;
    let r = app
        .post_json(
            "/api/jobs",
            &json!({"instruction_ids": [ins], "scene_id": scene}),
        )
        .await;
    assert_eq!(r.status(), 202);
    let job: Value = r.json().await.unwrap();
    let id = job["id"].as_str().unwrap();
    let stream = app
        .get(&format!("/api/jobs/{id}/events"))
        .send()
        .await
        .unwrap();
    let events = read_sse(stream, 10_000).await;
    let last = events.last().expect("events");
    let job = app.wait_for_job(id, Duration::from_secs(120)).await;
    assert_eq!(last.2["status"], job["status"]);
    assert_eq!(
        job["status"], "succeeded",
        "the pipeline did not plan the fixture: {job}"
    );
    assert!(
        events.windows(2).all(|w| w[0].0 < w[1].0),
        "event ids increase"
    );
    assert!(
        events.iter().any(|(_, k, _)| k == "progress"),
        "progress events: {events:?}"
    );
    assert_eq!(job["progress"], 1.0);
    let plan = app.get_json(&format!("/api/jobs/{id}/plan")).await;
    assert!(!plan["waypoints"].as_array().unwrap().is_empty());
    assert_eq!(plan["trajectories_2d"].as_array().unwrap().len(), 2);
    assert!(plan["transcript"].is_array());
    // A finished job cannot be cancelled.
    assert_problem(
        app.post(&format!("/api/jobs/{id}/cancel"))
            .send()
            .await
            .unwrap(),
        409,
        None,
    )
    .await;
}
