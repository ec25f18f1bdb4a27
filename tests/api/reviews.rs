//! Reviews and revisions through the API, on a real Meta-World fixture job (exports of the same
//! job are in `exports.rs`).

use std::time::Duration;

use serde_json::{Value, json};

use crate::helpers::{TestApp, assert_problem, fixtures, run_fixture_job, spawn_app};

/// The fixture `run_fixture_job` plans on.
const TASK: &str = "coffee-push-v3";
const SEED: &str = "seed101";

/// A succeeded job on a fixture scene, and its plan.
pub(crate) async fn planned_job(app: &TestApp) -> (String, Value) {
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

pub(crate) async fn review(app: &TestApp, id: &str, body: Value) -> reqwest::Response {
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
