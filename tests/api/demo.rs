//! Demo data: a fresh data directory opens on the demo tasks, loaded once, and they plan.

use std::sync::Arc;
use std::time::Duration;

use serde_json::json;

use crate::helpers::*;

#[tokio::test]
async fn a_fresh_start_loads_the_demo_tasks_once_and_they_plan() {
    let dir = Arc::new(tempfile::tempdir().expect("temp dir"));
    let options = Options {
        demo: true,
        dir: Some(dir.clone()),
        ..Options::default()
    };
    let app = spawn_with(options.clone()).await;
    let instructions = app.list_all("/api/instructions").await;
    let scenes = app.list_all("/api/scenes").await;
    assert_eq!(instructions.len(), 4, "{instructions:?}");
    assert_eq!(scenes.len(), 4);
    let push = instructions
        .iter()
        .find(|i| {
            i["title"]
                .as_str()
                .is_some_and(|t| t.starts_with("push-button"))
        })
        .expect("the push-button demo instruction");
    let scene = scenes
        .iter()
        .find(|s| {
            s["name"]
                .as_str()
                .is_some_and(|n| n.contains("push-button"))
        })
        .expect("the push-button demo scene");
    let r = app
        .post_json(
            "/api/jobs",
            &json!({"instruction_ids": [push["id"]], "scene_id": scene["id"], "mode": "crossinstruct"}),
        )
        .await;
    assert_eq!(r.status(), 202);
    let job: serde_json::Value = r.json().await.expect("job JSON");
    let done = app
        .wait_for_job(job["id"].as_str().expect("id"), Duration::from_secs(60))
        .await;
    assert_eq!(done["status"], "succeeded", "{done}");
    drop(app);

    // A second start on the same directory adds nothing.
    let again = spawn_with(options).await;
    assert_eq!(again.count("/api/instructions").await, 4);
    assert_eq!(again.count("/api/scenes").await, 4);
}
