//! Reviews, revisions and exports through the API, on a real Meta-World fixture job. Exports
//! are read back by independent readers (Debian's Python: jsonschema, csv, PyYAML, NumPy).

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_json::{Value, json};

use crate::helpers::{TestApp, assert_problem, fixtures, run_fixture_job, spawn_app};

/// The fixture `run_fixture_job` plans on.
const TASK: &str = "coffee-push-v3";
const SEED: &str = "seed101";

/// A succeeded job on a fixture scene, and its plan.
async fn planned_job(app: &TestApp) -> (String, Value) {
    let job = run_fixture_job(app, Duration::from_secs(120)).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    let id = job["id"].as_str().unwrap().to_string();
    let plan = app.get_json(&format!("/api/jobs/{id}/plan")).await;
    (id, plan)
}

/// A ground-truth point of the fixture: world position and its pixel in each view.
fn truth_point(name: &str) -> ([f64; 3], Vec<[f64; 2]>) {
    let path = fixtures().join(TASK).join(SEED).join("truth.json");
    let truth: Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
    let p = truth["points"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == name)
        .unwrap_or_else(|| panic!("no truth point {name}"));
    let f = |v: &Value| v.as_f64().unwrap();
    let position = [
        f(&p["position"][0]),
        f(&p["position"][1]),
        f(&p["position"][2]),
    ];
    let pixels = p["pixels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|px| [f(&px["uv"][0]), f(&px["uv"][1])])
        .collect();
    (position, pixels)
}

fn distance(a: &Value, b: [f64; 3]) -> f64 {
    (0..3)
        .map(|i| (a[i].as_f64().unwrap() - b[i]).powi(2))
        .sum::<f64>()
        .sqrt()
}

async fn review(app: &TestApp, id: &str, body: Value) -> reqwest::Response {
    app.post_json(&format!("/api/jobs/{id}/reviews"), &body)
        .await
}

#[tokio::test]
async fn reviews_set_the_status_of_a_revision_and_the_history_is_kept() {
    let app = spawn_app().await;
    let (id, _) = planned_job(&app).await;
    let job = app.get_json(&format!("/api/jobs/{id}")).await;
    assert_eq!(job["revision"], 1);
    assert_eq!(job["review_status"], "pending");

    let r = review(
        &app,
        &id,
        json!({"decision": "reject", "reviewer": "ana", "comment": "grasp too high"}),
    )
    .await;
    assert_eq!(r.status(), 201);
    let first: Value = r.json().await.unwrap();
    assert_eq!(first["revision"], 1);
    assert_eq!(first["decision"], "reject");
    assert_eq!(first["comment"], "grasp too high");
    let job = app.get_json(&format!("/api/jobs/{id}")).await;
    assert_eq!(job["review_status"], "rejected");

    let r = review(&app, &id, json!({"decision": "approve", "reviewer": "ben"})).await;
    assert_eq!(r.status(), 201);
    let job = app.get_json(&format!("/api/jobs/{id}")).await;
    assert_eq!(job["review_status"], "approved");

    let history = app.get_json(&format!("/api/jobs/{id}/reviews")).await;
    let items = history["items"].as_array().unwrap();
    assert_eq!(items.len(), 2);
    assert_eq!(items[0]["reviewer"], "ben", "newest first");
    assert_eq!(items[1]["id"], first["id"]);
    let page = app
        .get_json(&format!("/api/jobs/{id}/reviews?limit=1"))
        .await;
    assert_eq!(page["items"].as_array().unwrap().len(), 1);
    let next = page["next_cursor"].as_str().expect("a second page");
    let rest = app
        .get_json(&format!("/api/jobs/{id}/reviews?limit=1&cursor={next}"))
        .await;
    assert_eq!(rest["items"][0]["id"], first["id"]);
    let revisions = app.get_json(&format!("/api/jobs/{id}/revisions")).await;
    assert_eq!(revisions["items"][0]["status"], "approved");
    assert_eq!(revisions["items"][0]["latest_review"]["reviewer"], "ben");

    // Bad reviews say what to fix and store nothing.
    for (body, field) in [
        (json!({"decision": "maybe", "reviewer": "ana"}), "decision"),
        (json!({"decision": "approve", "reviewer": "  "}), "reviewer"),
        (
            json!({"decision": "approve", "reviewer": "ana", "revision": 7}),
            "revision",
        ),
        (
            json!({"decision": "approve", "reviewer": "ana", "comment": "x".repeat(4001)}),
            "comment",
        ),
        (
            json!({"decision": "approve", "reviewer": "ana", "colour": "red"}),
            "colour",
        ),
    ] {
        let p = assert_problem(review(&app, &id, body.clone()).await, 422, None).await;
        assert!(
            p["field"].as_str().unwrap_or("").contains(field)
                || p["detail"].as_str().unwrap_or("").contains(field),
            "{body} → {p}"
        );
    }
    let r = app
        .post(&format!("/api/jobs/{id}/reviews"))
        .header("content-type", "application/json")
        .body("{\"decision\": ")
        .send()
        .await
        .unwrap();
    assert_problem(r, 400, None).await;
    assert_problem(
        review(
            &app,
            "job_nope",
            json!({"decision": "approve", "reviewer": "ana"}),
        )
        .await,
        404,
        None,
    )
    .await;
    assert_eq!(app.count(&format!("/api/jobs/{id}/reviews")).await, 2);
}

#[tokio::test]
async fn a_job_without_a_plan_cannot_be_reviewed_revised_or_exported() {
    let app = crate::helpers::spawn_idle().await;
    let (ins, scene) = crate::helpers::small_setup(&app).await;
    let r = app
        .post_json(
            "/api/jobs",
            &json!({"instruction_ids": [ins], "scene_id": scene}),
        )
        .await;
    let id = r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string();
    let p = assert_problem(
        review(&app, &id, json!({"decision": "approve", "reviewer": "ana"})).await,
        409,
        None,
    )
    .await;
    assert!(p["detail"].as_str().unwrap().contains("queued"), "{p}");
    assert_problem(
        app.get(&format!("/api/jobs/{id}/export?format=json"))
            .send()
            .await
            .unwrap(),
        409,
        None,
    )
    .await;
    assert_problem(
        app.post_json(
            &format!("/api/jobs/{id}/revisions"),
            &json!({"author": "ana", "edits": [{"kind": "gripper", "from_step": 0, "to_step": 1, "gripper": 1.0}]}),
        )
        .await,
        409,
        None,
    )
    .await;
    let job = app.get_json(&format!("/api/jobs/{id}")).await;
    assert!(
        job["revision"].is_null() && job["review_status"].is_null(),
        "{job}"
    );
}

#[tokio::test]
async fn an_edit_creates_a_revision_relifted_from_the_moved_pixels_and_the_original_stays() {
    let app = spawn_app().await;
    let (id, original) = planned_job(&app).await;
    let h = original["horizon"].as_u64().unwrap() as usize;
    let (mug, mug_px) = truth_point("mug");
    let (hand, hand_px) = truth_point("hand");
    let step = h / 2;
    // Flip the gripper at the end, so the edit is visible whatever the planner chose.
    let flipped = 1.0
        - original["waypoints"][h - 1]["gripper"]
            .as_f64()
            .unwrap()
            .round();
    let edits = json!([
        {"kind": "keypoint", "keypoint": 0, "view": 0, "uv": mug_px[0]},
        {"kind": "keypoint", "keypoint": 0, "view": 1, "uv": mug_px[1]},
        {"kind": "trajectory_point", "view": 0, "step": step, "uv": hand_px[0], "spread": 0},
        {"kind": "trajectory_point", "view": 1, "step": step, "uv": hand_px[1], "spread": 0},
        {"kind": "gripper", "from_step": h - 3, "to_step": h - 1, "gripper": flipped},
    ]);
    let r = app
        .post_json(
            &format!("/api/jobs/{id}/revisions"),
            &json!({"author": "ana", "comment": "grasp the mug itself", "edits": edits}),
        )
        .await;
    assert_eq!(r.status(), 201, "{:?}", r.text().await);
    assert_eq!(
        r.headers()["location"].to_str().unwrap(),
        format!("/api/jobs/{id}/revisions/2")
    );
    let rev: Value = r.json().await.unwrap();
    assert_eq!(rev["revision"], 2);
    assert_eq!(rev["parent"], 1);
    assert_eq!(rev["status"], "pending");
    assert_eq!(rev["edits"], edits);
    let plan = &rev["plan"];

    // The truth pixels are published to 1e-3 px; at ≈1.1–1.4 m depth and a focal length of
    // several hundred pixels that moves a triangulated point by well under 0.1 mm.
    let kp = &plan["keypoints"][0];
    assert_eq!(kp["pixels"][0]["uv"], json!(mug_px[0]));
    assert!(
        distance(&kp["position"], mug) < 1e-4,
        "keypoint {kp} vs {mug:?}"
    );
    let w = &plan["waypoints"][step];
    assert!(
        distance(&w["mean"], hand) < 1e-4,
        "step {step}: {w} vs {hand:?}"
    );
    assert_eq!(plan["trajectories_2d"][0][step], json!(hand_px[0]));
    for t in 0..h {
        let expected = if t >= h - 3 {
            json!(flipped)
        } else {
            original["waypoints"][t]["gripper"].clone()
        };
        assert_eq!(plan["waypoints"][t]["gripper"], expected, "step {t}");
    }
    // The trajectory near the keypoint's old pixel followed it by the documented falloff
    // (weight exp(-d²/2r²), r = 20 px, ignored below 0.01); every other step is as it was.
    let f = |v: &Value| v.as_f64().unwrap();
    let mut untouched = Vec::new();
    for t in 0..h {
        let mut moved = false;
        for v in 0..2 {
            let old = &original["keypoints"][0]["pixels"][v]["uv"];
            let (ox, oy) = (f(&old[0]), f(&old[1]));
            let p = &original["trajectories_2d"][v][t];
            let (px, py) = (f(&p[0]), f(&p[1]));
            let w = (-((px - ox).powi(2) + (py - oy).powi(2)) / (2.0 * 20.0 * 20.0)).exp();
            let w = if w >= 0.01 { w } else { 0.0 };
            moved |= w > 0.0;
            let expected = if t == step {
                hand_px[v]
            } else {
                [px + w * (mug_px[v][0] - ox), py + w * (mug_px[v][1] - oy)]
            };
            let got = &plan["trajectories_2d"][v][t];
            assert!(
                (f(&got[0]) - expected[0]).abs() < 1e-9 && (f(&got[1]) - expected[1]).abs() < 1e-9,
                "view {v} step {t}: {got} vs {expected:?}"
            );
        }
        if !moved && t != step && t < h - 3 {
            untouched.push(t);
        }
    }
    for &t in &untouched {
        assert_eq!(plan["waypoints"][t], original["waypoints"][t]);
    }
    let last = plan["transcript"]
        .as_array()
        .unwrap()
        .last()
        .unwrap()
        .clone();
    assert!(
        last["backend"].as_str().unwrap().contains("review edit"),
        "{last}"
    );

    // The original is exactly as the pipeline wrote it; the latest is the edit.
    let first = app
        .get_json(&format!("/api/jobs/{id}/plan?revision=1"))
        .await;
    assert_eq!(first, original);
    let rev1 = app.get_json(&format!("/api/jobs/{id}/revisions/1")).await;
    assert_eq!(rev1["plan"], original);
    assert!(rev1["parent"].is_null());
    let latest = app.get_json(&format!("/api/jobs/{id}/plan")).await;
    assert_eq!(&latest, plan);
    let job = app.get_json(&format!("/api/jobs/{id}")).await;
    assert_eq!(job["revision"], 2);
    let list = app.get_json(&format!("/api/jobs/{id}/revisions")).await;
    let numbers: Vec<u64> = list["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["revision"].as_u64().unwrap())
        .collect();
    assert_eq!(numbers, [2, 1]);

    // Edits that cannot apply name the edit at fault; nothing is stored.
    for (edit, field) in [
        (
            json!({"kind": "keypoint", "keypoint": 99, "view": 0, "uv": [10, 10]}),
            "edits[0].keypoint",
        ),
        (
            json!({"kind": "keypoint", "keypoint": 0, "view": 5, "uv": [10, 10]}),
            "edits[0].view",
        ),
        (
            json!({"kind": "trajectory_point", "view": 0, "step": 0, "uv": [-5, 10]}),
            "edits[0].uv",
        ),
        (
            json!({"kind": "trajectory_point", "view": 0, "step": h, "uv": [5, 10]}),
            "edits[0].step",
        ),
        (
            json!({"kind": "gripper", "from_step": 5, "to_step": 2, "gripper": 1.0}),
            "edits[0].to_step",
        ),
        (
            json!({"kind": "gripper", "from_step": 0, "to_step": 2, "gripper": 2.0}),
            "edits[0].gripper",
        ),
    ] {
        let p = assert_problem(
            app.post_json(
                &format!("/api/jobs/{id}/revisions"),
                &json!({"author": "ana", "edits": [edit]}),
            )
            .await,
            422,
            Some(field),
        )
        .await;
        assert!(!p["detail"].as_str().unwrap().is_empty());
    }
    for body in [
        json!({"author": "ana", "edits": []}),
        json!({"author": "", "edits": [{"kind": "gripper", "from_step": 0, "to_step": 0, "gripper": 1.0}]}),
        json!({"author": "ana", "edits": [{"kind": "teleport", "step": 1}]}),
        json!({"author": "ana", "parent": 9, "edits": [{"kind": "gripper", "from_step": 0, "to_step": 0, "gripper": 1.0}]}),
    ] {
        let r = app
            .post_json(&format!("/api/jobs/{id}/revisions"), &body)
            .await;
        assert!(
            matches!(r.status().as_u16(), 404 | 422),
            "{body}: {}",
            r.status()
        );
    }
    assert_eq!(
        app.get_json(&format!("/api/jobs/{id}/revisions")).await["items"]
            .as_array()
            .unwrap()
            .len(),
        2
    );
}

#[tokio::test]
async fn an_approved_revision_refuses_edits_but_its_unapproved_ancestors_do_not() {
    let app = spawn_app().await;
    let (id, _) = planned_job(&app).await;
    let edit = json!([{"kind": "gripper", "from_step": 0, "to_step": 0, "gripper": 1.0}]);
    let r = app
        .post_json(
            &format!("/api/jobs/{id}/revisions"),
            &json!({"author": "ana", "edits": edit}),
        )
        .await;
    assert_eq!(r.status(), 201);
    let r = review(
        &app,
        &id,
        json!({"decision": "approve", "reviewer": "ben", "revision": 2}),
    )
    .await;
    assert_eq!(r.status(), 201);
    let before = app
        .get_json(&format!("/api/jobs/{id}/plan?revision=2"))
        .await;
    let p = assert_problem(
        app.post_json(
            &format!("/api/jobs/{id}/revisions"),
            &json!({"author": "ana", "edits": edit}),
        )
        .await,
        409,
        None,
    )
    .await;
    assert!(p["detail"].as_str().unwrap().contains("immutable"), "{p}");
    assert_eq!(
        app.get_json(&format!("/api/jobs/{id}/plan?revision=2"))
            .await,
        before
    );
    // Revision 1 was never approved: a reviewer may still branch from it.
    let r = app
        .post_json(
            &format!("/api/jobs/{id}/revisions"),
            &json!({"author": "ana", "parent": 1, "edits": edit}),
        )
        .await;
    assert_eq!(r.status(), 201);
    let rev: Value = r.json().await.unwrap();
    assert_eq!(
        (rev["revision"].as_u64(), rev["parent"].as_u64()),
        (Some(3), Some(1))
    );
    // Reviews apply to one revision: revision 2 stays approved, the new latest is pending.
    let list = app.get_json(&format!("/api/jobs/{id}/revisions")).await;
    let status: Vec<&str> = list["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["status"].as_str().unwrap())
        .collect();
    assert_eq!(status, ["pending", "approved", "pending"]);
}

// ---- exports -----------------------------------------------------------------------------------

fn python() -> PathBuf {
    std::env::var_os("CROSSINSTRUCT_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/usr/bin/python3"))
}

/// Runs tests/readers.py and returns what it printed.
fn read_with_python(args: &[&Path]) -> Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/readers.py");
    let out = std::process::Command::new(python())
        .arg(script)
        .args(args)
        .output()
        .expect("Debian's python3 (cargo xtask setup installs it with numpy, yaml, jsonschema)");
    assert!(
        out.status.success(),
        "readers.py {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("readers.py prints JSON")
}

async fn export(app: &TestApp, id: &str, query: &str) -> reqwest::Response {
    app.get(&format!("/api/jobs/{id}/export?{query}"))
        .send()
        .await
        .unwrap()
}

async fn export_to(app: &TestApp, id: &str, query: &str, dir: &Path, name: &str) -> PathBuf {
    let r = export(app, id, query).await;
    assert_eq!(r.status(), 200, "{query}: {:?}", r.text().await);
    let disposition = r.headers()["content-disposition"]
        .to_str()
        .unwrap()
        .to_string();
    assert!(
        disposition.starts_with("attachment; filename=\""),
        "{disposition}"
    );
    let path = dir.join(name);
    std::fs::write(&path, r.bytes().await.unwrap()).unwrap();
    path
}

fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

#[tokio::test]
async fn robot_formats_need_approval_and_every_export_loads_in_an_independent_reader() {
    let app = spawn_app().await;
    let (id, plan) = planned_job(&app).await;
    let dir = tempfile::tempdir().unwrap();
    let h = plan["waypoints"].as_array().unwrap().len();

    // Before approval: json and npz work, robot-facing formats are refused unless overridden.
    for format in ["csv", "ros2", "rlbench"] {
        let p = assert_problem(
            export(&app, &id, &format!("format={format}")).await,
            409,
            None,
        )
        .await;
        assert!(
            p["detail"].as_str().unwrap().contains("allow_unapproved"),
            "{p}"
        );
        assert_eq!(
            export(&app, &id, &format!("format={format}&allow_unapproved=true"))
                .await
                .status(),
            200
        );
    }
    assert_eq!(
        export(&app, &id, "format=npz&samples=2").await.status(),
        200
    );
    for (query, status) in [
        ("format=pdf", 422),
        ("format=npz&samples=0", 422),
        ("format=ros2&allow_unapproved=true&speed=-1", 422),
        ("format=ros2&allow_unapproved=true&frame_id=a%20b", 422),
        ("format=json&revision=4", 404),
        ("format=json&colour=red", 400),
        ("format=npz&samples=many", 400),
    ] {
        assert_problem(export(&app, &id, query).await, status, None).await;
    }
    let r = review(&app, &id, json!({"decision": "approve", "reviewer": "ben"})).await;
    assert_eq!(r.status(), 201);

    // json: valid against the OpenAPI document's PlanExport schema, and carries provenance.
    let openapi = dir.path().join("openapi.json");
    std::fs::write(
        &openapi,
        app.get_json("/api/openapi.json").await.to_string(),
    )
    .unwrap();
    let json_path = export_to(&app, &id, "format=json", dir.path(), "plan.json").await;
    let verdict = read_with_python(&[
        Path::new("schema"),
        &openapi,
        Path::new("PlanExport"),
        &json_path,
    ]);
    assert_eq!(verdict["valid"], true, "{verdict}");
    let exported: Value = serde_json::from_slice(&std::fs::read(&json_path).unwrap()).unwrap();
    assert_eq!(exported["plan"], plan);
    assert_eq!(exported["provenance"]["job_id"], id);
    assert_eq!(exported["provenance"]["revision"], 1);
    assert_eq!(exported["provenance"]["review_status"], "approved");
    assert_eq!(exported["provenance"]["review"]["reviewer"], "ben");
    // The schema check can fail: a plan with a malformed waypoint is refused.
    let mut broken = exported.clone();
    broken["plan"]["waypoints"][0]["mean"] = json!([1.0, 2.0]);
    let broken_path = dir.path().join("broken.json");
    std::fs::write(&broken_path, broken.to_string()).unwrap();
    let verdict = read_with_python(&[
        Path::new("schema"),
        &openapi,
        Path::new("PlanExport"),
        &broken_path,
    ]);
    assert_eq!(verdict["valid"], false, "{verdict}");

    // csv: read by column name.
    let csv_path = export_to(&app, &id, "format=csv", dir.path(), "plan.csv").await;
    let table = read_with_python(&[Path::new("csv"), &csv_path]);
    assert_eq!(
        table["columns"],
        json!([
            "t", "x", "y", "z", "qx", "qy", "qz", "qw", "gripper", "sx", "sy", "sz"
        ])
    );
    let rows = table["rows"].as_array().unwrap();
    assert_eq!(rows.len(), h);
    for (row, w) in rows.iter().zip(plan["waypoints"].as_array().unwrap()) {
        assert_eq!(num(&row["t"]), num(&w["t"]));
        for (i, c) in ["x", "y", "z"].iter().enumerate() {
            assert_eq!(num(&row[c]), num(&w["mean"][i]));
        }
        for (i, c) in ["sx", "sy", "sz"].iter().enumerate() {
            let sd = num(&row[c]);
            assert!((sd * sd - num(&w["cov"][i][i])).abs() <= 1e-12 + 1e-9 * sd * sd);
        }
        for (i, c) in ["qx", "qy", "qz", "qw"].iter().enumerate() {
            assert!((num(&row[c]) - num(&w["orientation"][i])).abs() < 1e-12);
        }
        assert_eq!(num(&row["gripper"]), num(&w["gripper"]));
    }

    // rlbench: [x, y, z, qx, qy, qz, qw, gripper_open] per waypoint.
    let r = export(&app, &id, "format=rlbench").await;
    let actions: Vec<Vec<f64>> = r.json().await.unwrap();
    assert_eq!(actions.len(), h);
    for (a, w) in actions.iter().zip(plan["waypoints"].as_array().unwrap()) {
        assert_eq!(a.len(), 8);
        assert_eq!(a[0], num(&w["mean"][0]));
        let open = if num(&w["gripper"]) < 0.5 { 1.0 } else { 0.0 };
        assert_eq!(a[7], open);
    }

    // ros2: the YAML (as `ros2 topic pub` reads it, PyYAML) equals the JSON and follows the
    // message definitions field by field.
    let yaml_path = export_to(
        &app,
        &id,
        "format=ros2&encoding=yaml&speed=0.2&frame_id=base_link",
        dir.path(),
        "ros2.yaml",
    )
    .await;
    let from_yaml = read_with_python(&[Path::new("yaml"), &yaml_path]);
    let from_json: Value = export(&app, &id, "format=ros2&speed=0.2&frame_id=base_link")
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(from_yaml, from_json, "YAML and JSON encodings differ");
    check_path(&from_yaml["path"], &plan, "base_link");
    check_multi_dof(&from_yaml["trajectory"], &plan, "base_link", 0.2);
    let only_path = export_to(
        &app,
        &id,
        "format=ros2&encoding=yaml&message=path",
        dir.path(),
        "path.yaml",
    )
    .await;
    check_path(
        &read_with_python(&[Path::new("yaml"), &only_path]),
        &plan,
        "world",
    );

    // npz: numpy reads it; sampled means converge to the plan's mean; correlated samples are
    // smoother by the roughness measure of readers.py.
    let mut errors = Vec::new();
    for n in [10, 1000] {
        let npz = export_to(
            &app,
            &id,
            &format!("format=npz&samples={n}&seed=3"),
            dir.path(),
            &format!("s{n}.npz"),
        )
        .await;
        let stats = read_with_python(&[Path::new("npz"), &npz, &json_path]);
        let rows = (n * h) as u64;
        for (name, shape, dtype) in [
            ("observations", json!([rows, 8]), "float32"),
            ("next_observations", json!([rows, 8]), "float32"),
            ("actions", json!([rows, 7]), "float32"),
            ("rewards", json!([rows]), "float32"),
            ("terminals", json!([rows]), "bool"),
            ("timeouts", json!([rows]), "bool"),
            ("episode_ids", json!([rows]), "int64"),
            ("episode_starts", json!([n]), "int64"),
        ] {
            assert_eq!(stats["arrays"][name]["shape"], shape, "{name}");
            assert_eq!(stats["arrays"][name]["dtype"], dtype, "{name}");
        }
        assert_eq!(stats["episodes"], n);
        assert_eq!(stats["episode_starts_ok"], true);
        assert_eq!(stats["episode_ids_ok"], true);
        assert_eq!(stats["terminals"], n);
        assert_eq!(stats["terminal_at_ends"], true);
        assert_eq!(stats["timeouts"], 0);
        assert_eq!(num(&stats["reward_sum"]), n as f64);
        assert!(num(&stats["actions_chain_max_error_m"]) < 1e-5, "{stats}");
        assert!(num(&stats["quaternion_norm_max_error"]) < 1e-5, "{stats}");
        // Each per-axis mean error is N(0, σ²/n): its RMS is ≈ σ/√n; 3× leaves room for the
        // spread of an RMS over 3H values.
        let sigma = num(&stats["mean_sigma_m"]);
        let err = num(&stats["rms_mean_error_m"]);
        assert!(
            err < 3.0 * sigma / (n as f64).sqrt(),
            "n = {n}: {err} vs σ = {sigma}"
        );
        errors.push(err);
    }
    // 100× the samples: the error shrinks by √100 = 10 in expectation; 4× is a safe margin.
    assert!(
        errors[1] < errors[0] / 4.0,
        "means do not converge: {errors:?}"
    );

    let independent = export_to(
        &app,
        &id,
        "format=npz&samples=300&seed=1",
        dir.path(),
        "i.npz",
    )
    .await;
    let correlated = export_to(
        &app,
        &id,
        "format=npz&samples=300&seed=1&correlated=true&length_scale=5",
        dir.path(),
        "c.npz",
    )
    .await;
    let rough_i =
        num(&read_with_python(&[Path::new("npz"), &independent, &json_path])["roughness"]);
    let rough_c = num(&read_with_python(&[Path::new("npz"), &correlated, &json_path])["roughness"]);
    // Independent: 6 in expectation. Squared-exponential, l = 5 steps: 6 - 8k(1) + 2k(2) ≈ 0.005.
    assert!(
        (5.0..7.0).contains(&rough_i),
        "independent roughness {rough_i}"
    );
    assert!(rough_c < 0.1, "correlated roughness {rough_c}");
}

fn check_time(t: &Value) -> f64 {
    let obj = t
        .as_object()
        .expect("builtin_interfaces Time/Duration is a message");
    assert_eq!(obj.len(), 2, "{t}");
    let sec = t["sec"].as_i64().expect("sec: int32");
    let nanosec = t["nanosec"].as_u64().expect("nanosec: uint32");
    assert!(i32::try_from(sec).is_ok() && nanosec < 1_000_000_000, "{t}");
    sec as f64 + nanosec as f64 * 1e-9
}

fn check_header(header: &Value, frame_id: &str) {
    let obj = header.as_object().expect("std_msgs/Header");
    assert_eq!(obj.len(), 2, "{header}");
    check_time(&header["stamp"]);
    assert_eq!(header["frame_id"], frame_id);
}

/// geometry_msgs Point/Vector3 (x, y, z) or Quaternion (x, y, z, w): float64 fields only.
fn check_floats(v: &Value, fields: &[&str]) -> Vec<f64> {
    let obj = v.as_object().expect("a message");
    assert_eq!(obj.len(), fields.len(), "{v}");
    fields
        .iter()
        .map(|f| {
            assert!(v[*f].is_f64(), "{f} must be float64 (a YAML float): {v}");
            num(&v[*f])
        })
        .collect()
}

/// nav_msgs/msg/Path: header, poses: geometry_msgs/PoseStamped[] (header, pose{position, orientation}).
fn check_path(path: &Value, plan: &Value, frame_id: &str) {
    let obj = path.as_object().expect("nav_msgs/Path");
    assert_eq!(obj.len(), 2);
    check_header(&path["header"], frame_id);
    let poses = path["poses"].as_array().unwrap();
    let waypoints = plan["waypoints"].as_array().unwrap();
    assert_eq!(poses.len(), waypoints.len());
    for (pose, w) in poses.iter().zip(waypoints) {
        check_header(&pose["header"], frame_id);
        assert_eq!(pose["pose"].as_object().unwrap().len(), 2);
        let p = check_floats(&pose["pose"]["position"], &["x", "y", "z"]);
        let q = check_floats(&pose["pose"]["orientation"], &["x", "y", "z", "w"]);
        for i in 0..3 {
            assert_eq!(p[i], num(&w["mean"][i]));
        }
        let norm = q.iter().map(|c| c * c).sum::<f64>().sqrt();
        assert!((norm - 1.0).abs() < 1e-9);
    }
}

/// trajectory_msgs/msg/MultiDOFJointTrajectory: header, joint_names: string[], points:
/// MultiDOFJointTrajectoryPoint[] (transforms: Transform[], velocities: Twist[],
/// accelerations: Twist[], time_from_start: Duration).
fn check_multi_dof(traj: &Value, plan: &Value, frame_id: &str, speed: f64) {
    assert_eq!(traj.as_object().unwrap().len(), 3);
    check_header(&traj["header"], frame_id);
    assert_eq!(traj["joint_names"], json!(["end_effector"]));
    let points = traj["points"].as_array().unwrap();
    let waypoints = plan["waypoints"].as_array().unwrap();
    assert_eq!(points.len(), waypoints.len());
    let mut previous: Option<(f64, Vec<f64>)> = None;
    for (point, w) in points.iter().zip(waypoints) {
        assert_eq!(point.as_object().unwrap().len(), 4, "{point}");
        let transforms = point["transforms"].as_array().unwrap();
        assert_eq!(transforms.len(), 1, "one transform per joint");
        assert_eq!(transforms[0].as_object().unwrap().len(), 2);
        let p = check_floats(&transforms[0]["translation"], &["x", "y", "z"]);
        check_floats(&transforms[0]["rotation"], &["x", "y", "z", "w"]);
        for i in 0..3 {
            assert_eq!(p[i], num(&w["mean"][i]));
        }
        for twist in point["velocities"].as_array().unwrap() {
            assert_eq!(twist.as_object().unwrap().len(), 2);
            check_floats(&twist["linear"], &["x", "y", "z"]);
            check_floats(&twist["angular"], &["x", "y", "z"]);
        }
        assert!(point["accelerations"].is_array());
        let t = check_time(&point["time_from_start"]);
        if let Some((t0, p0)) = &previous {
            // Strictly increasing, and no step faster than the configured speed.
            assert!(t > *t0, "time_from_start must increase");
            let d = (0..3).map(|i| (p[i] - p0[i]).powi(2)).sum::<f64>().sqrt();
            assert!(
                d / (t - t0) <= speed * (1.0 + 1e-6) + 1e-9,
                "{d} m in {} s",
                t - t0
            );
        }
        previous = Some((t, p));
    }
}
