//! Refinement runs over the API (`/api/jobs/{id}/refinements`): one end to end on the real
//! Meta-World sidecar with the real planner on a tiny budget (progress and curve over SSE, the
//! report, the policy and the dataset downloaded), cancellation, refused requests, and sidecars
//! that crash, stall or print garbage: each run fails with the reason, the server stays up and
//! nothing of a result is left. A run the server was killed under is queued again.

use std::time::{Duration, Instant};

use serde_json::{Value, json};

use crate::helpers::*;

fn fake_sidecar(mode: &str) -> String {
    format!(
        "python3 {}/refine/tests/fake_sidecar.py {mode}",
        env!("CARGO_MANIFEST_DIR")
    )
}

/// Waits until the refinement's status satisfies `done`.
async fn wait_for_refinement(
    app: &TestApp,
    path: &str,
    timeout: Duration,
    done: impl Fn(&str) -> bool,
) -> Value {
    let start = Instant::now();
    loop {
        let r = app.get_json(path).await;
        if done(r["status"].as_str().unwrap_or_default()) {
            return r;
        }
        assert!(start.elapsed() < timeout, "still {r}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// The committed sweep-into instruction (`fixtures/sim`), posted.
async fn sweep_instruction(app: &TestApp) -> String {
    let dir =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/sim/sweep-into-v3");
    post_instruction_dir(app, &dir).await
}

/// Plans `instruction` on `scene` and waits until the job has succeeded; returns its id.
async fn succeeded_job(app: &TestApp, instruction: &str, scene: &str) -> String {
    let r = app
        .post_json(
            "/api/jobs",
            &json!({"instruction_ids": [instruction], "scene_id": scene}),
        )
        .await;
    let job: Value = r.json().await.expect("job");
    let id = job["id"].as_str().expect("id").to_string();
    let done = app.wait_for_job(&id, Duration::from_secs(120)).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    id
}

/// A succeeded job on one of our own small scenes (not a simulator scene).
async fn small_job(app: &TestApp) -> String {
    let (instruction, scene) = small_setup(app).await;
    succeeded_job(app, &instruction, &scene).await
}

/// A refinement of a small job (task reach-v3, one layout each): its collection's path.
async fn submit_small_run(app: &TestApp) -> String {
    let job = small_job(app).await;
    let path = format!("/api/jobs/{job}/refinements");
    let r = app
        .post_json(
            &path,
            &json!({"task": "reach-v3", "seeds": [1], "eval_seeds": [2]}),
        )
        .await;
    assert_eq!(r.status(), 202);
    path
}

#[tokio::test]
async fn a_refinement_runs_in_meta_world_streams_its_curve_and_serves_its_policy_and_dataset() {
    let app = spawn_app().await;
    let instruction = sweep_instruction(&app).await;
    let made = tokio::process::Command::new(env!("CARGO_BIN_EXE_crossinstruct"))
        .args(["sim", "scene", "--task", "sweep-into-v3", "--seed", "0"])
        .args(["--server", &app.base])
        .output()
        .await
        .expect("sim scene");
    assert!(
        made.status.success(),
        "{}",
        String::from_utf8_lossy(&made.stderr)
    );
    let scene = String::from_utf8_lossy(&made.stdout).trim().to_string();
    let job_id = succeeded_job(&app, &instruction, &scene).await;

    // The task comes from the scene's name; the budget is tiny.
    let r = app
        .post_json(
            &format!("/api/jobs/{job_id}/refinements"),
            &json!({"seeds": [101], "eval_seeds": [201], "samples": 1, "steps": 100,
                    "bc_steps": 20, "offline_steps": 20, "eval_every": 100, "hidden": 16}),
        )
        .await;
    assert_eq!(r.status(), 202);
    let location = r
        .headers()
        .get("location")
        .and_then(|v| v.to_str().ok())
        .map(str::to_string);
    assert_eq!(
        location.as_deref(),
        Some(format!("/api/jobs/{job_id}/refinements/1").as_str())
    );
    let queued: Value = r.json().await.expect("refinement");
    assert_eq!(queued["n"], 1);
    assert_eq!(queued["settings"]["task"], "sweep-into-v3");
    assert_eq!(queued["settings"]["lambda"], 0.1);
    assert_eq!(queued["settings"]["spread"], 1.0);
    assert_eq!(queued["settings"]["conditioning"], "state");
    assert!(queued["policy_url"].is_null());

    // Followed over SSE from the start: progress, the curve as it grows, the final status.
    let path = format!("/api/jobs/{job_id}/refinements/1");
    let stream = app
        .get(&format!("{path}/events"))
        .send()
        .await
        .expect("events");
    assert_eq!(stream.status(), 200);
    let events = read_sse(stream, 10_000).await;
    let kinds: Vec<&str> = events.iter().map(|(_, k, _)| k.as_str()).collect();
    assert_eq!(kinds.first(), Some(&"status"));
    assert!(kinds.contains(&"progress"), "{kinds:?}");
    let (_, last_kind, last) = events.last().expect("events");
    assert_eq!(last_kind, "status");
    assert_eq!(last["status"], "succeeded", "{last}");
    let streamed: Vec<&Value> = events
        .iter()
        .filter(|(_, k, _)| k == "curve")
        .map(|(_, _, d)| d)
        .collect();
    // The open loop and BC, then TD3+BC after the offline phase and at 100 steps, and TD3 at
    // 100 steps.
    let methods: Vec<&str> = streamed
        .iter()
        .filter_map(|p| p["method"].as_str())
        .collect();
    assert_eq!(
        methods,
        ["open_loop", "bc", "td3_bc", "td3_bc", "td3"],
        "{streamed:?}"
    );
    assert!(events.windows(2).all(|w| w[0].0 < w[1].0), "ids increase");

    let r = app.get_json(&path).await;
    assert_eq!(r["status"], "succeeded", "{r}");
    assert_eq!(r["progress"], 1.0);
    let curve = r["curve"].as_array().expect("curve");
    assert_eq!(curve.len(), streamed.len());
    assert!(curve.iter().zip(&streamed).all(|(a, b)| a == *b));
    let report = &r["report"];
    assert_eq!(curve[0]["success_rate"], report["open_loop"]);
    assert_eq!(curve[1]["success_rate"], report["bc"]);
    assert_eq!(curve[4]["success_rate"], report["td3"]);
    for rate in ["open_loop", "bc", "td3", "td3_bc"] {
        let v = report[rate].as_f64().unwrap_or(-1.0);
        assert!((0.0..=1.0).contains(&v), "{rate}: {report}");
    }
    assert_eq!(report["eval_seeds"], json!([201]));
    assert_eq!(report["dataset"]["episodes"], 2, "the mean and one sample");

    // The policy: safetensors with the actor and the state normalisation (by default a policy of
    // the observation alone: Meta-World's 39 numbers).
    let policy = app
        .get(r["policy_url"].as_str().expect("policy url"))
        .send()
        .await
        .expect("policy");
    assert_eq!(policy.status(), 200);
    let disposition = policy.headers()["content-disposition"]
        .to_str()
        .expect("ascii")
        .to_string();
    assert!(
        disposition.ends_with("policy.safetensors\""),
        "{disposition}"
    );
    let bytes = policy.bytes().await.expect("bytes");
    let header_len = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes")) as usize;
    let header: Value = serde_json::from_slice(&bytes[8..8 + header_len]).expect("header JSON");
    assert_eq!(header["state_mean"]["shape"], json!([39]));
    assert_eq!(header["actor.0.weight"]["shape"], json!([39, 16]));
    let dataset = app
        .get(r["dataset_url"].as_str().expect("dataset url"))
        .send()
        .await
        .expect("dataset");
    assert_eq!(dataset.status(), 200);
    let bytes = dataset.bytes().await.expect("bytes");
    assert_eq!(&bytes[..2], b"PK");
    assert!(
        bytes.windows(16).any(|w| w == b"observations.npy"),
        "the npz holds observations"
    );

    // A finished stream says so at once; the list has the run.
    let after = events.last().map(|(id, _, _)| *id).unwrap_or(0);
    let again = app
        .get(&format!("{path}/events"))
        .header("last-event-id", after.to_string())
        .send()
        .await
        .expect("events");
    assert_eq!(again.status(), 204);
    let list = app
        .get_json(&format!("/api/jobs/{job_id}/refinements"))
        .await;
    assert_eq!(list["items"].as_array().map(Vec::len), Some(1));
    let r = app
        .post(&format!("{path}/cancel"))
        .send()
        .await
        .expect("cancel");
    assert_problem(r, 409, None).await;

    // A second run, cancelled while it runs: it stops, and leaves no result.
    let r = app
        .post_json(&format!("/api/jobs/{job_id}/refinements"), &json!({}))
        .await;
    assert_eq!(r.status(), 202);
    let second = format!("/api/jobs/{job_id}/refinements/2");
    wait_for_refinement(&app, &second, Duration::from_secs(60), |s| s != "queued").await;
    let r = app
        .post(&format!("{second}/cancel"))
        .send()
        .await
        .expect("cancel");
    assert_eq!(r.status(), 202);
    let ended = wait_for_refinement(&app, &second, Duration::from_secs(60), is_final).await;
    assert_eq!(ended["status"], "cancelled", "{ended}");
    assert!(ended["report"].is_null() && ended["policy_url"].is_null());
    let r = app
        .get(&format!("{second}/policy"))
        .send()
        .await
        .expect("policy");
    let problem = assert_problem(r, 409, None).await;
    assert!(
        problem["detail"]
            .as_str()
            .unwrap_or_default()
            .contains("cancelled"),
        "{problem}"
    );
}

#[tokio::test]
async fn refinement_requests_that_cannot_run_are_refused_with_what_to_fix() {
    let app = spawn_with(Options {
        args: vec!["--refine-runners".into(), "0".into()],
        ..Options::default()
    })
    .await;
    let job = small_job(&app).await;
    let path = format!("/api/jobs/{job}/refinements");
    // Our own scene was not made by `sim scene`: the task must be named.
    let r = app.post_json(&path, &json!({})).await;
    let problem = assert_problem(r, 422, Some("task")).await;
    assert!(
        problem["detail"]
            .as_str()
            .unwrap_or_default()
            .contains("sim scene"),
        "{problem}"
    );
    let r = app.post_json(&path, &json!({"task": "fly-v3"})).await;
    assert_problem(r, 422, Some("task")).await;
    let r = app
        .post_json(
            &path,
            &json!({"task": "reach-v3", "seeds": [201], "eval_seeds": [201]}),
        )
        .await;
    assert_problem(r, 422, Some("eval_seeds")).await;
    let r = app
        .post_json(&path, &json!({"task": "reach-v3", "spread": 0}))
        .await;
    assert_problem(r, 422, Some("spread")).await;
    let r = app
        .post_json(&path, &json!({"task": "reach-v3", "speed": 3}))
        .await;
    assert_problem(r, 422, None).await;
    let r = app
        .post_json(
            &path,
            &json!({"task": "reach-v3", "conditioning": "sideways"}),
        )
        .await;
    let problem = assert_problem(r, 422, None).await;
    let detail = problem["detail"].as_str().unwrap_or_default();
    assert!(
        detail.contains("residual") && detail.contains("state"),
        "{problem}"
    );
    let r = app
        .post(&path)
        .header("content-type", "application/json")
        .body("{\"task\": ")
        .send()
        .await
        .expect("post");
    assert_problem(r, 400, None).await;
    let r = app
        .post_json(
            "/api/jobs/job_missing/refinements",
            &json!({"task": "reach-v3"}),
        )
        .await;
    assert_problem(r, 404, None).await;
    let r = app.get(&format!("{path}/1")).send().await.expect("get");
    assert_problem(r, 404, None).await;
    let r = app.get(&format!("{path}/zero")).send().await.expect("get");
    assert_problem(r, 404, None).await;

    // A job that has not succeeded has nothing to refine.
    let idle = spawn_idle().await;
    let (instruction, scene) = small_setup(&idle).await;
    let r = idle
        .post_json(
            "/api/jobs",
            &json!({"instruction_ids": [instruction], "scene_id": scene}),
        )
        .await;
    let queued: Value = r.json().await.expect("job");
    let r = idle
        .post_json(
            &format!(
                "/api/jobs/{}/refinements",
                queued["id"].as_str().expect("id")
            ),
            &json!({"task": "reach-v3"}),
        )
        .await;
    assert_problem(r, 409, None).await;

    // Queued (no runner here), then cancelled before it started.
    let r = app.post_json(&path, &json!({"task": "reach-v3"})).await;
    assert_eq!(r.status(), 202);
    let r = app
        .post(&format!("{path}/1/cancel"))
        .send()
        .await
        .expect("cancel");
    assert_eq!(r.status(), 202);
    let cancelled: Value = r.json().await.expect("json");
    assert_eq!(cancelled["status"], "cancelled");
}

#[tokio::test]
async fn a_sidecar_that_crashes_stalls_or_prints_garbage_fails_its_run_and_the_server_stays_up() {
    for (mode, expected) in [
        ("crash", "boom in the simulator"),
        ("stall", "within"),
        ("garbage", "Warning: something printed to stdout"),
    ] {
        let app = spawn_with(Options {
            args: vec![
                "--sim-sidecar".into(),
                fake_sidecar(mode),
                "--sim-timeout-secs".into(),
                "2".into(),
            ],
            ..Options::default()
        })
        .await;
        let path = submit_small_run(&app).await;
        let ended = wait_for_refinement(
            &app,
            &format!("{path}/1"),
            Duration::from_secs(60),
            is_final,
        )
        .await;
        assert_eq!(ended["status"], "failed", "{mode}: {ended}");
        let error = ended["error"].as_str().unwrap_or_default();
        assert!(error.contains(expected), "{mode}: {error}");
        assert!(ended["report"].is_null() && ended["policy_url"].is_null());
        let r = app
            .get(&format!("{path}/1/dataset"))
            .send()
            .await
            .expect("dataset");
        assert_problem(r, 409, None).await;
        app.assert_alive().await;
    }
}

#[tokio::test]
async fn a_refinement_the_server_was_killed_under_is_queued_again() {
    let app = spawn_with(Options {
        args: vec!["--sim-sidecar".into(), fake_sidecar("stall")],
        ..Options::default()
    })
    .await;
    let path = submit_small_run(&app).await;
    wait_for_refinement(&app, &format!("{path}/1"), Duration::from_secs(30), |s| {
        s == "running"
    })
    .await;
    let dir = app.dir.clone();
    let mut app = app;
    app.child.kill().expect("SIGKILL");
    app.child.wait().expect("wait");
    drop(app);

    let app = spawn_with(Options {
        dir: Some(dir),
        args: vec!["--refine-runners".into(), "0".into()],
        ..Options::default()
    })
    .await;
    let r = app.get_json(&format!("{path}/1")).await;
    assert_eq!(r["status"], "queued", "{r}");
    assert_eq!(r["attempts"], 1);
    assert_eq!(r["message"], "server stopped; queued again");
}
