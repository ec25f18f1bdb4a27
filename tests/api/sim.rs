//! `crossinstruct sim scene` and `sim run` against a real server and the real Meta-World
//! sidecar: a scene straight from the simulator, a plan on it, the plan executed in physics.

use std::time::Duration;

use serde_json::json;

use crate::helpers::*;

async fn cli(app: &TestApp, args: &[&str]) -> std::process::Output {
    let mut command = tokio::process::Command::new(env!("CARGO_BIN_EXE_crossinstruct"));
    command.args(args).args(["--server", &app.base]);
    command.output().await.expect("run crossinstruct")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

#[tokio::test]
async fn a_scene_from_the_simulator_plans_and_its_plan_runs_in_physics() {
    let app = spawn_with(Options {
        demo: true,
        ..Options::default()
    })
    .await;
    let made = cli(
        &app,
        &["sim", "scene", "--task", "shelf-place-v3", "--seed", "201"],
    )
    .await;
    assert!(made.status.success(), "{}", text(&made.stderr));
    let scene_id = text(&made.stdout).trim().to_string();
    let scene = app.get_json(&format!("/api/scenes/{scene_id}")).await;
    assert_eq!(scene["name"], "meta-world shelf-place-v3 seed 201");
    let views = scene["views"].as_array().expect("views");
    assert_eq!(views.len(), 2);
    for view in views {
        assert_eq!(view["camera"]["width"], 480);
        assert_eq!(view["camera"]["convention"], "opencv");
    }
    // The reachable box of the hand, below the shelf and above the table.
    let lo = scene["workspace"]["min"].as_array().expect("workspace");
    let hi = scene["workspace"]["max"].as_array().expect("workspace");
    for k in 0..3 {
        assert!(lo[k].as_f64() < hi[k].as_f64());
    }

    // Any plan on it runs: the demo's slide instruction, planned by the built-in backends.
    let instructions = app.list_all("/api/instructions").await;
    let slide = instructions
        .iter()
        .find(|i| {
            i["title"]
                .as_str()
                .is_some_and(|t| t.starts_with("slide-block"))
        })
        .expect("the slide-block demo instruction");
    let r = app
        .post_json(
            "/api/jobs",
            &json!({"instruction_ids": [slide["id"]], "scene_id": scene_id, "mode": "crossinstruct"}),
        )
        .await;
    assert_eq!(r.status(), 202);
    let job: serde_json::Value = r.json().await.expect("job");
    let job_id = job["id"].as_str().expect("id").to_string();
    let done = app.wait_for_job(&job_id, Duration::from_secs(120)).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    let plan = app.get_json(&format!("/api/jobs/{job_id}/plan")).await;
    let n_waypoints = plan["waypoints"].as_array().expect("waypoints").len();

    let out = tempfile::tempdir().expect("temp dir");
    let json_path = out.path().join("run.json");
    let json_arg = json_path.to_str().expect("utf-8 path");
    let ran = cli(&app, &["sim", "run", "--job", &job_id, "--json", json_arg]).await;
    assert!(ran.status.success(), "{}", text(&ran.stderr));
    let line = text(&ran.stdout);
    assert!(line.starts_with("shelf-place-v3 seed 201: "), "{line}");
    let result: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&json_path).expect("the JSON")).expect("JSON");
    assert_eq!(result["waypoints"], n_waypoints);
    let steps = result["steps"].as_u64().expect("steps");
    assert!((1..=500).contains(&steps), "{result}");
    let success = result["success"].as_bool().expect("success");
    assert_eq!(line.contains("success at step"), success, "{line}");
    if success {
        assert!(result["success_step"].as_u64() <= Some(steps));
    }
}

#[tokio::test]
async fn sim_run_says_how_to_name_the_layout_of_a_scene_it_did_not_make() {
    let app = spawn_app().await;
    let (instruction, scene) = small_setup(&app).await;
    let r = app
        .post_json(
            "/api/jobs",
            &json!({"instruction_ids": [instruction], "scene_id": scene, "mode": "crossinstruct"}),
        )
        .await;
    let job: serde_json::Value = r.json().await.expect("job");
    let job_id = job["id"].as_str().expect("id").to_string();
    app.wait_for_job(&job_id, Duration::from_secs(60)).await;
    let ran = cli(&app, &["sim", "run", "--job", &job_id]).await;
    assert!(!ran.status.success());
    let err = text(&ran.stderr);
    assert!(
        err.contains("was not made by `crossinstruct sim scene`"),
        "{err}"
    );
    assert!(err.contains("--task and --seed"), "{err}");

    let missing = cli(&app, &["sim", "run", "--job", "job_nope"]).await;
    assert!(!missing.status.success());
    assert!(
        text(&missing.stderr).contains("404"),
        "{}",
        text(&missing.stderr)
    );
}
