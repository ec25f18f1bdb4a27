//! The job page's review of a plan: approving in the UI (status, history, robot exports opened),
//! and edit mode (dragging a keypoint, saving the edits as a new revision).

use std::time::{Duration, Instant};

use fantoccini::Locator;
use fantoccini::actions::{InputSource, MOUSE_BUTTON_LEFT, MouseActions, PointerAction};
use serde_json::{Value, json};

use crate::support::{Harness, SERIAL, start};

/// A job on the push-button demo scene (loaded on first start), planned through the API and
/// waited for until it succeeded. Returns the job.
async fn demo_job(h: &Harness) -> Value {
    let (_, instructions) = h
        .api(reqwest::Method::GET, "/api/instructions?limit=100", None)
        .await;
    let (_, scenes) = h
        .api(reqwest::Method::GET, "/api/scenes?limit=100", None)
        .await;
    let named = |list: &Value, key: &str| {
        list["items"]
            .as_array()
            .into_iter()
            .flatten()
            .find(|i| i[key].as_str().is_some_and(|t| t.contains("push-button")))
            .cloned()
            .unwrap_or_else(|| panic!("the push-button demo {key}: {list}"))
    };
    let (instruction, scene) = (named(&instructions, "title"), named(&scenes, "name"));
    let (status, job) = h
        .api(
            reqwest::Method::POST,
            "/api/jobs",
            Some(json!({"instruction_ids": [instruction["id"]], "scene_id": scene["id"], "mode": "crossinstruct"})),
        )
        .await;
    assert_eq!(status, 202, "{job}");
    let id = job["id"].as_str().expect("job id").to_string();
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let (_, job) = h
            .api(reqwest::Method::GET, &format!("/api/jobs/{id}"), None)
            .await;
        match job["status"].as_str() {
            Some("succeeded") => return job,
            Some("failed" | "cancelled") => panic!("the demo job ended: {job}"),
            _ => {}
        }
        assert!(Instant::now() < deadline, "job still running: {job}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Opens a job's review page and waits for revision `revision` to be on screen and drawn.
async fn open_review(h: &Harness, job_id: &str, revision: u32) {
    h.open(&format!("#/jobs/{job_id}")).await;
    h.wait_js(
        &format!(
            "const b = document.getElementById('revision-status');
             return b.dataset.revision === '{revision}' && b.dataset.status !== ''
               && !document.getElementById('plan-section').hidden
               && Array.from(document.querySelectorAll('#plan-views canvas')).length > 0
               && Array.from(document.querySelectorAll('#plan-views canvas')).every(c => +c.dataset.trajectory > 0)"
        ),
        30,
    )
    .await;
}

/// The export link `key` as the page shows it: [href or "", data-href, aria-disabled, its
/// note].
async fn export_link(h: &Harness, key: &str) -> [String; 4] {
    let v = h
        .js(&format!(
            "const a = document.getElementById('export-{key}'); if (!a) return null;
             return [a.getAttribute('href') || '', a.dataset.href || '',
                     a.getAttribute('aria-disabled') || '',
                     a.parentElement.querySelector('.export-note')?.textContent || ''];"
        ))
        .await;
    let s = |i: usize| v[i].as_str().unwrap_or_default().to_string();
    assert!(v.is_array(), "no export link {key}");
    [s(0), s(1), s(2), s(3)]
}

/// GET of a path (an export link) without parsing: status and body bytes.
async fn fetch(h: &Harness, path: &str) -> (u16, Vec<u8>) {
    let r = h.http.get(h.url(path)).send().await.expect("get");
    let status = r.status().as_u16();
    (
        status,
        r.bytes().await.map(|b| b.to_vec()).unwrap_or_default(),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn approving_in_the_ui_updates_status_history_and_opens_the_robot_exports() {
    let _serial = SERIAL.lock().await;
    let h = start().await;
    let job = demo_job(&h).await;
    let id = job["id"].as_str().expect("id").to_string();
    open_review(&h, &id, 1).await;
    assert_eq!(h.attr("revision-status", "data-status").await, "pending");
    h.wait_js(
        "return document.getElementById('review-history').dataset.count === '0'",
        10,
    )
    .await;

    // Every format has its link for revision 1; the robot-facing ones wait for approval.
    let base = format!("/api/jobs/{id}/export");
    let [href, ..] = export_link(&h, "json").await;
    assert_eq!(href, format!("{base}?format=json&revision=1"));
    let [href, ..] = export_link(&h, "npz").await;
    assert_eq!(
        href,
        format!("{base}?format=npz&samples=100&correlated=false&revision=1")
    );
    for (key, query) in [
        ("csv", "format=csv"),
        ("ros2-json", "format=ros2&encoding=json"),
        ("ros2-yaml", "format=ros2&encoding=yaml"),
        ("rlbench", "format=rlbench"),
    ] {
        let [href, data_href, disabled, note] = export_link(&h, key).await;
        assert_eq!(href, "", "{key} is not a live link before approval");
        assert_eq!(data_href, format!("{base}?{query}&revision=1"));
        assert_eq!(disabled, "true", "{key}");
        assert_eq!(note, "approve this revision first", "{key}");
    }
    // The links are what the server serves: json works now, csv is refused until approval.
    let (status, body) = fetch(&h, &format!("{base}?format=json&revision=1")).await;
    assert_eq!(status, 200, "{}", String::from_utf8_lossy(&body));
    let (status, _) = fetch(&h, &format!("{base}?format=csv&revision=1")).await;
    assert_eq!(status, 409, "csv of an unapproved revision");

    // The npz options and "export unapproved anyway" rewrite the links.
    h.js("const s = document.getElementById('export-samples'); s.value = '25'; s.dispatchEvent(new Event('input')); return true").await;
    h.click("#export-correlated").await;
    let [href, ..] = export_link(&h, "npz").await;
    assert_eq!(
        href,
        format!("{base}?format=npz&samples=25&correlated=true&revision=1")
    );
    let (status, body) = fetch(&h, &href).await;
    assert_eq!(status, 200, "{}", String::from_utf8_lossy(&body));
    h.click("#export-anyway").await;
    let [href, _, disabled, _] = export_link(&h, "csv").await;
    assert_eq!(
        href,
        format!("{base}?format=csv&revision=1&allow_unapproved=true")
    );
    assert_eq!(disabled, "");
    let (status, body) = fetch(&h, &href).await;
    assert_eq!(status, 200, "{}", String::from_utf8_lossy(&body));
    h.click("#export-anyway").await;
    let [href, ..] = export_link(&h, "csv").await;
    assert_eq!(href, "", "unticking closes the link again");
    h.js(
        "document.getElementById('review-exports').scrollIntoView({block: 'center'}); return true",
    )
    .await;
    h.screenshot("review-exports-unapproved.png").await;

    // Approve in the UI: the badge, the history and the API agree.
    h.js("document.getElementById('decision').value = 'approve'; document.getElementById('reviewer').value = 'Ana'; document.getElementById('comment').value = 'Pushes the button'; return true").await;
    h.click("#review-submit").await;
    h.wait_js(
        "return document.getElementById('revision-status').dataset.status === 'approved'",
        10,
    )
    .await;
    h.wait_js(
        "return document.getElementById('review-history').dataset.count === '1'",
        10,
    )
    .await;
    let entry = h
        .js("const li = document.querySelector('#review-history li'); return [li.dataset.decision, li.dataset.revision, li.textContent]")
        .await;
    assert_eq!(entry[0], "approve");
    assert_eq!(entry[1], "1");
    let text = entry[2].as_str().unwrap_or_default();
    assert!(
        text.contains("Ana") && text.contains("Pushes the button"),
        "{text}"
    );
    let (status, reviews) = h
        .api(
            reqwest::Method::GET,
            &format!("/api/jobs/{id}/reviews"),
            None,
        )
        .await;
    assert_eq!(status, 200, "{reviews}");
    let items = reviews["items"].as_array().expect("items");
    assert_eq!(items.len(), 1, "{reviews}");
    assert_eq!(items[0]["decision"], "approve");
    assert_eq!(items[0]["reviewer"], "Ana");
    assert_eq!(items[0]["revision"], 1);
    let (_, job) = h
        .api(reqwest::Method::GET, &format!("/api/jobs/{id}"), None)
        .await;
    assert_eq!(job["review_status"], "approved", "{job}");

    // Approved: the robot formats are plain links, and the plan can no longer be edited.
    let [href, _, disabled, _] = export_link(&h, "csv").await;
    assert_eq!(href, format!("{base}?format=csv&revision=1"));
    assert_eq!(disabled, "");
    let (status, _) = fetch(&h, &href).await;
    assert_eq!(status, 200, "csv of the approved revision");
    assert_eq!(
        h.js("return document.getElementById('export-anyway-label').hidden")
            .await,
        Value::Bool(true)
    );
    assert_eq!(
        h.js("return document.getElementById('edit-toggle').disabled")
            .await,
        Value::Bool(true)
    );
    let reason = h
        .js("const r = document.getElementById('edit-reason'); return r.hidden ? '' : r.textContent")
        .await;
    assert!(
        reason.as_str().unwrap_or_default().contains("approved"),
        "{reason}"
    );
    h.js(
        "document.getElementById('review-exports').scrollIntoView({block: 'center'}); return true",
    )
    .await;
    h.screenshot("review-approved.png").await;

    // The jobs list says where the plan stands.
    h.open("#/jobs").await;
    h.wait_js(
        &format!("const c = document.querySelector('tr[data-job-id=\"{id}\"] .review-cell'); return !!c && c.dataset.review === 'approved' && c.textContent === 'r1 · approved'"),
        10,
    )
    .await;
    h.finish().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dragging_a_keypoint_in_edit_mode_saves_a_new_revision() {
    let _serial = SERIAL.lock().await;
    let h = start().await;
    let job = demo_job(&h).await;
    let id = job["id"].as_str().expect("id").to_string();
    let (status, r1_before) = h
        .api(
            reqwest::Method::GET,
            &format!("/api/jobs/{id}/revisions/1"),
            None,
        )
        .await;
    assert_eq!(status, 200, "{r1_before}");
    let (_, scene) = h
        .api(
            reqwest::Method::GET,
            &format!("/api/scenes/{}", job["scene_id"].as_str().expect("scene")),
            None,
        )
        .await;
    let camera = &scene["views"][0]["camera"];
    let (iw, ih) = (
        camera["width"].as_f64().expect("width"),
        camera["height"].as_f64().expect("height"),
    );

    // The keypoint to move: seen in view 0, farthest from the others (so the pointer grabs it,
    // not a neighbour), and with room to move right and down.
    let keypoints = r1_before["plan"]["keypoints"]
        .as_array()
        .expect("keypoints");
    let uv_of = |k: &Value| -> Option<[f64; 2]> {
        let uv = &k["pixels"][0]["uv"];
        Some([uv[0].as_f64()?, uv[1].as_f64()?])
    };
    let seen: Vec<(usize, [f64; 2])> = keypoints
        .iter()
        .enumerate()
        .filter_map(|(i, k)| Some((i, uv_of(k)?)))
        .filter(|(_, uv)| uv[0] < iw * 0.8 && uv[1] < ih * 0.8)
        .collect();
    let isolation = |uv: [f64; 2]| {
        seen.iter()
            .map(|(_, o)| (o[0] - uv[0]).hypot(o[1] - uv[1]))
            .filter(|d| *d > 0.0)
            .fold(f64::INFINITY, f64::min)
    };
    let &(k, old) = seen
        .iter()
        .max_by(|a, b| isolation(a.1).total_cmp(&isolation(b.1)))
        .expect("a keypoint visible in view 0");

    open_review(&h, &id, 1).await;
    h.click("#edit-toggle").await;
    h.wait_js(
        "return document.getElementById('plan-views').dataset.editing === 'true' && !document.getElementById('edit-panel').hidden",
        5,
    )
    .await;
    // The opened edit panel moved the views: bring view 0 wholly on screen, since the pointer
    // is placed relative to the visible part of the canvas.
    h.js("document.getElementById('plan-view-0').scrollIntoView({block: 'center'}); return true")
        .await;
    let rect = h
        .js("const r = document.getElementById('plan-view-0').getBoundingClientRect(); return [r.width, r.height]")
        .await;
    let (w, hgt) = (
        rect[0].as_f64().expect("width"),
        rect[1].as_f64().expect("height"),
    );
    let scale = (w / iw).min(hgt / ih);

    // A real pointer drag from the marker, 30 px right and 20 px down on screen.
    let canvas = h
        .browser
        .find(Locator::Id("plan-view-0"))
        .await
        .expect("view 0");
    let (dx, dy) = (30.0, 20.0);
    let mut mouse = MouseActions::new("mouse".into())
        .then(PointerAction::MoveToElement {
            element: canvas,
            duration: None,
            x: (old[0] * scale - w / 2.0).round(),
            y: (old[1] * scale - hgt / 2.0).round(),
        })
        .then(PointerAction::Down {
            button: MOUSE_BUTTON_LEFT,
        });
    for _ in 0..10 {
        mouse = mouse.then(PointerAction::MoveBy {
            duration: Some(Duration::from_millis(15)),
            x: dx / 10.0,
            y: dy / 10.0,
        });
    }
    mouse = mouse.then(PointerAction::Up {
        button: MOUSE_BUTTON_LEFT,
    });
    h.browser.perform_actions(mouse).await.expect("drag");
    h.wait_js(
        "return document.getElementById('edit-list').dataset.count === '1'",
        5,
    )
    .await;
    let listed = h
        .js("return document.getElementById('edit-list').textContent")
        .await;
    assert!(
        listed
            .as_str()
            .unwrap_or_default()
            .starts_with(&format!("keypoint {} ", k + 1)),
        "{listed}"
    );

    // A gripper change from the form joins the same revision.
    h.js("document.getElementById('gripper-from').value = '1'; document.getElementById('gripper-to').value = '3'; document.getElementById('gripper-state').value = 'closed'; return true").await;
    h.click("#gripper-add").await;
    h.wait_js(
        "return document.getElementById('edit-list').dataset.count === '2'",
        5,
    )
    .await;
    h.screenshot("review-editing.png").await;

    h.js("document.getElementById('reviewer').value = 'Ana'; document.getElementById('edit-comment').value = 'marker on the button'; return true").await;
    h.click("#edit-save").await;
    h.wait_js(
        "const b = document.getElementById('revision-status'); return b.dataset.revision === '2' && b.dataset.status === 'pending'",
        15,
    )
    .await;
    h.wait_js(
        "return location.hash.endsWith('/revisions/2') && document.getElementById('revision-select').value === '2' && document.getElementById('edit-list').dataset.count === '0'",
        5,
    )
    .await;

    // The API has revision 2, made from 1 by Ana, with the pixel where the marker was dropped.
    let (status, list) = h
        .api(
            reqwest::Method::GET,
            &format!("/api/jobs/{id}/revisions"),
            None,
        )
        .await;
    assert_eq!(status, 200, "{list}");
    let numbers: Vec<u64> = list["items"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|r| r["revision"].as_u64())
        .collect();
    assert_eq!(numbers, [2, 1], "newest first: {list}");
    let (status, r2) = h
        .api(
            reqwest::Method::GET,
            &format!("/api/jobs/{id}/revisions/2"),
            None,
        )
        .await;
    assert_eq!(status, 200, "{r2}");
    assert_eq!(r2["parent"], 1);
    assert_eq!(r2["author"], "Ana");
    assert_eq!(r2["comment"], "marker on the button");
    assert_eq!(r2["edits"][0]["kind"], "keypoint");
    assert_eq!(r2["edits"][0]["keypoint"], k);
    assert_eq!(r2["edits"][0]["view"], 0);
    assert_eq!(r2["edits"][1]["kind"], "gripper");
    let moved = uv_of(&r2["plan"]["keypoints"][k]).expect("moved pixel");
    let expected = [old[0] + dx / scale, old[1] + dy / scale];
    // The marker moves by the pointer's motion (whole CSS pixels), so it lands within a
    // rounding of the aim.
    let slack = 1.0 / scale + 0.2;
    assert!(
        (moved[0] - expected[0]).abs() <= slack && (moved[1] - expected[1]).abs() <= slack,
        "moved to {moved:?}, expected about {expected:?} (from {old:?}, scale {scale})"
    );
    for t in 0..3 {
        assert_eq!(
            r2["plan"]["waypoints"][t]["gripper"], 1.0,
            "gripper closed at step {t}"
        );
    }
    // Revision 1 is as it was.
    let (_, r1_after) = h
        .api(
            reqwest::Method::GET,
            &format!("/api/jobs/{id}/revisions/1"),
            None,
        )
        .await;
    assert_eq!(r1_after["plan"], r1_before["plan"]);
    assert_eq!(uv_of(&r1_after["plan"]["keypoints"][k]), Some(old));

    // The page draws revision 2 with its moved keypoint, and can go back to revision 1.
    h.screenshot("review-revision-2.png").await;
    h.js("const s = document.getElementById('revision-select'); s.value = '1'; s.dispatchEvent(new Event('change')); return true").await;
    h.wait_js(
        "return document.getElementById('revision-status').dataset.revision === '1' && location.hash.endsWith('/revisions/1')",
        10,
    )
    .await;
    h.finish().await;
}
