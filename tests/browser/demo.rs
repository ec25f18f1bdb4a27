//! A newcomer's first minute: a fresh server loads the demo tasks, and the Jobs page offers them
//! preselected, so one press of Plan makes a plan that is drawn in every view.

use std::time::{Duration, Instant};

use serde_json::Value;

use crate::support::{SERIAL, count_colour, start};

#[tokio::test]
async fn a_fresh_server_offers_its_demo_tasks_and_plans_one_with_a_single_click() {
    let _serial = SERIAL.lock().await;
    let h = start().await;
    h.open("#/jobs").await;
    h.wait_js(
        "return document.querySelectorAll('#job-instructions input').length >= 4 && document.querySelectorAll('#job-scene option').length >= 4",
        20,
    )
    .await;
    let titles = h
        .js("return Array.from(document.querySelectorAll('#job-instructions label')).map(l => l.textContent)")
        .await;
    let scenes = h
        .js("return Array.from(document.querySelectorAll('#job-scene option')).map(o => o.textContent)")
        .await;
    let as_strings = |v: &Value| -> Vec<String> {
        v.as_array()
            .into_iter()
            .flatten()
            .filter_map(|s| s.as_str().map(str::to_string))
            .collect()
    };
    let (titles, scenes) = (as_strings(&titles), as_strings(&scenes));
    for task in ["slide-block", "push-button", "close-drawer", "lift-block"] {
        assert!(
            titles.iter().any(|t| t.contains(task)),
            "demo instruction {task} listed: {titles:?}"
        );
        assert!(
            scenes.iter().any(|s| s.contains(task)),
            "demo scene {task} listed: {scenes:?}"
        );
    }
    // What is preselected belongs together: the instruction and the scene of one task.
    let picked = h
        .js("return [document.querySelector('#job-instructions input:checked').parentElement.textContent, document.getElementById('job-scene').selectedOptions[0].textContent]")
        .await;
    let picked = as_strings(&picked);
    let task = ["slide-block", "push-button", "close-drawer", "lift-block"]
        .into_iter()
        .find(|t| picked[0].contains(t))
        .unwrap_or_else(|| panic!("a demo instruction is preselected: {picked:?}"));
    assert!(picked[1].contains(task), "scene matches: {picked:?}");

    h.click("#job-submit").await;
    h.wait_js("return location.hash.startsWith('#/jobs/')", 10)
        .await;
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let status = h.attr("page-review", "data-status").await;
        match status.as_str() {
            "succeeded" => break,
            "failed" | "cancelled" => {
                h.screenshot("demo-job.png").await;
                panic!("the demo job {status}");
            }
            _ => {}
        }
        assert!(Instant::now() < deadline, "demo job still {status}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    h.wait_js(
        "return Array.from(document.querySelectorAll('#plan-views canvas')).length === 2 && Array.from(document.querySelectorAll('#plan-views canvas')).every(c => +c.dataset.trajectory > 0)",
        20,
    )
    .await;
    h.screenshot("demo-plan.png").await;
    // A lift seen from the side is a short stroke: ask for a visible line in every view, not
    // a long one.
    for view in 0..2 {
        let id = format!("plan-view-{view}");
        let trajectory_pixels = count_colour(&h, &id, [0x00, 0xe5, 0xff], 12).await;
        assert!(
            trajectory_pixels > 10,
            "view {view}: {trajectory_pixels} trajectory pixels"
        );
    }
    h.finish().await;
}
