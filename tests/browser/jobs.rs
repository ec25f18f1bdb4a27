//! The jobs page and a job's life on its page: submit a job with two clicks, watch its stages
//! until it succeeds, see its plan drawn in every view and in 3D, and record a review.

use std::time::{Duration, Instant};

use serde_json::Value;

use crate::support::{SERIAL, count_colour, start};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_shows_its_stages_draws_its_plan_and_records_the_review() {
    let _serial = SERIAL.lock().await;
    let h = start().await;
    let (scene_id, _instruction_id) = h.fixture_scene_and_instruction().await;
    // Two clicks: the Jobs page preselects the newest instruction and scene; press Plan.
    h.open("#/jobs").await;
    h.wait_js(
        &format!("return document.getElementById('job-scene').value === '{scene_id}' && !!document.querySelector('#job-instructions input:checked')"),
        15,
    )
    .await;
    h.click("#job-submit").await;
    h.wait_js("return location.hash.startsWith('#/jobs/')", 10)
        .await;
    let job_id = h
        .js("return location.hash.split('/')[2]")
        .await
        .as_str()
        .expect("job id")
        .to_string();

    // Watch the stages until the job ends, remembering every state shown.
    let mut seen = std::collections::BTreeSet::new();
    let deadline = Instant::now() + Duration::from_secs(240);
    let status = loop {
        let states = h
            .js("return Array.from(document.querySelectorAll('#review-stages li')).map(l => l.dataset.stage + ':' + l.dataset.state)")
            .await;
        for s in states.as_array().into_iter().flatten() {
            seen.insert(s.as_str().unwrap_or_default().to_string());
        }
        let status = h.attr("page-review", "data-status").await;
        if matches!(status.as_str(), "succeeded" | "failed" | "cancelled") {
            break status;
        }
        assert!(
            Instant::now() < deadline,
            "job still {status}; seen {seen:?}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    assert!(
        seen.iter().any(|s| s.starts_with("reasoning:")),
        "stages are listed: {seen:?}"
    );
    let (_, job) = h
        .api(reqwest::Method::GET, &format!("/api/jobs/{job_id}"), None)
        .await;
    assert_eq!(job["status"].as_str(), Some(status.as_str()));
    if status != "succeeded" {
        // The page says why, in the server's words.
        let shown = h
            .js("return document.getElementById('review-error').textContent")
            .await;
        let error = job["error"].as_str().unwrap_or_default();
        h.screenshot("review.png").await;
        assert!(
            shown.as_str().unwrap_or_default().contains(error),
            "shown {shown} vs error {error}"
        );
        panic!("the built-in planner failed on the fixture scene: {error}");
    }
    // Every stage of the mode ends done.
    let states = h
        .js("return Array.from(document.querySelectorAll('#review-stages li')).map(l => l.dataset.state)")
        .await;
    let states: Vec<&str> = states
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(Value::as_str)
        .collect();
    assert_eq!(states, vec!["done"; 5], "seen on the way: {seen:?}");

    // The plan is drawn in every view and in 3D.
    h.wait_js("return !document.getElementById('plan-section').hidden", 20)
        .await;
    h.wait_js(
        "return document.querySelectorAll('#plan-views canvas').length === 2",
        10,
    )
    .await;
    h.wait_js(
        "return Array.from(document.querySelectorAll('#plan-views canvas')).every(c => +c.dataset.trajectory > 0)",
        10,
    )
    .await;
    for view in 0..2 {
        let id = format!("plan-view-{view}");
        let keypoints: u32 = h.attr(&id, "data-keypoints").await.parse().unwrap_or(0);
        assert!(keypoints > 0, "view {view} shows keypoints");
        let trajectory_pixels = count_colour(&h, &id, [0x00, 0xe5, 0xff], 12).await;
        let keypoint_pixels = count_colour(&h, &id, [0xff, 0x17, 0x44], 12).await;
        assert!(
            trajectory_pixels > 20,
            "view {view}: {trajectory_pixels} trajectory pixels"
        );
        assert!(
            keypoint_pixels > 10,
            "view {view}: {keypoint_pixels} keypoint pixels"
        );
    }
    let drawn: u32 = h.attr("plan-3d", "data-drawn").await.parse().unwrap_or(0);
    assert!(drawn > 1, "3D view draws the waypoints ({drawn})");
    let path_pixels = count_colour(&h, "plan-3d", [0xff, 0xd5, 0x4f], 10).await;
    assert!(path_pixels > 30, "3D path pixels: {path_pixels}");

    // The time slider moves the highlight in every view at once.
    let before = h
        .js("return document.getElementById('plan-view-0').toDataURL()")
        .await;
    h.js("const s = document.getElementById('time-slider'); s.value = String(Math.floor(s.max / 2)); s.dispatchEvent(new Event('input')); return true").await;
    let after = h
        .js("return document.getElementById('plan-view-0').toDataURL()")
        .await;
    assert_ne!(before, after, "the highlighted step moved");
    assert!(
        h.js("return document.getElementById('time-label').textContent")
            .await
            .as_str()
            .unwrap_or_default()
            .starts_with("step "),
    );
    h.screenshot("review.png").await;

    // Approve with a comment.
    h.js("document.getElementById('decision').value = 'approve'; document.getElementById('reviewer').value = 'Ana'; document.getElementById('comment').value = 'Looks right'; return true").await;
    h.click("#review-submit").await;
    h.wait_js(
        "return document.getElementById('review-form-message').textContent !== ''",
        10,
    )
    .await;
    let (status, reviews) = h
        .api(
            reqwest::Method::GET,
            &format!("/api/jobs/{job_id}/reviews"),
            None,
        )
        .await;
    assert_eq!(status, 200, "{reviews}");
    let text = reviews.to_string();
    assert!(
        text.contains("approve") && text.contains("Looks right"),
        "{text}"
    );
    h.wait_js(
        "return document.getElementById('review-history').dataset.count === '1'",
        10,
    )
    .await;
    h.finish().await;
}
