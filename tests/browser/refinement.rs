//! The job page's refinement panel: a run in the real Meta-World sidecar (tiny budget, through
//! the API) shown with its learning curve, rates and downloads; then a run started from the
//! page's form and cancelled from it.

use std::time::{Duration, Instant};

use serde_json::{Value, json};

use crate::support::{Harness, SERIAL, root, start};

/// A succeeded job: the committed sweep-into instruction planned on a simulator scene.
async fn sweep_job(h: &Harness) -> String {
    let dir = root().join("fixtures/sim/sweep-into-v3");
    let image = h.upload(&dir.join("instruction.png")).await;
    let mut body: Value =
        serde_json::from_slice(&std::fs::read(dir.join("instruction.json")).expect("json"))
            .expect("instruction json");
    let obj = body.as_object_mut().expect("object");
    obj.remove("image");
    obj.insert("image_id".into(), image["id"].clone());
    let (status, instruction) = h
        .api(reqwest::Method::POST, "/api/instructions", Some(body))
        .await;
    assert_eq!(status, 201, "{instruction}");
    let made = tokio::process::Command::new(env!("CARGO_BIN_EXE_crossinstruct"))
        .args(["sim", "scene", "--task", "sweep-into-v3", "--seed", "0"])
        .args(["--server", &h.base])
        .output()
        .await
        .expect("sim scene");
    assert!(
        made.status.success(),
        "{}",
        String::from_utf8_lossy(&made.stderr)
    );
    let scene = String::from_utf8_lossy(&made.stdout).trim().to_string();
    let (status, job) = h
        .api(
            reqwest::Method::POST,
            "/api/jobs",
            Some(json!({"instruction_ids": [instruction["id"]], "scene_id": scene})),
        )
        .await;
    assert_eq!(status, 202, "{job}");
    let id = job["id"].as_str().expect("id").to_string();
    wait_api(h, &format!("/api/jobs/{id}"), "succeeded").await;
    id
}

async fn wait_api(h: &Harness, path: &str, wanted: &str) -> Value {
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let (_, v) = h.api(reqwest::Method::GET, path, None).await;
        let status = v["status"].as_str().unwrap_or_default();
        if status == wanted {
            return v;
        }
        assert!(
            !matches!(status, "succeeded" | "failed" | "cancelled"),
            "{path} ended {status}: {v}"
        );
        assert!(Instant::now() < deadline, "{path} still {status}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

#[tokio::test]
async fn the_job_page_plots_a_refinements_curve_and_starts_and_cancels_another() {
    let _serial = SERIAL.lock().await;
    let h = start().await;
    let job = sweep_job(&h).await;
    let (status, run) = h
        .api(
            reqwest::Method::POST,
            &format!("/api/jobs/{job}/refinements"),
            Some(
                json!({"seeds": [101], "eval_seeds": [201], "samples": 1, "steps": 100,
                        "bc_steps": 20, "offline_steps": 20, "eval_every": 100, "hidden": 16}),
            ),
        )
        .await;
    assert_eq!(status, 202, "{run}");
    let done = wait_api(&h, &format!("/api/jobs/{job}/refinements/1"), "succeeded").await;

    h.open(&format!("#/jobs/{job}")).await;
    h.wait_js(
        "const run = document.getElementById('refine-run');
         return !run.hidden && run.dataset.status === 'succeeded'
           && !!document.querySelector('#refine-curve polyline[data-method=td3_bc]')",
        60,
    )
    .await;
    // The curve: TD3+BC after the offline phase and at 100 steps; the open loop as a line at
    // its rate; the task taken from the scene's name; the downloads.
    let shown = h
        .js("const c = document.getElementById('refine-curve');
             return [c.querySelector('polyline[data-method=td3_bc]').dataset.points,
                     c.querySelector('polyline[data-method=td3]').dataset.points,
                     c.querySelector('line[data-method=open_loop]').dataset.rate,
                     document.getElementById('refine-task').value,
                     document.getElementById('refine-rates').textContent,
                     document.getElementById('refine-policy').hidden,
                     document.getElementById('refine-policy').getAttribute('href')];")
        .await;
    assert_eq!(shown[0], "2", "{shown}");
    assert_eq!(shown[1], "1", "{shown}");
    let open_loop = done["report"]["open_loop"].as_f64().expect("open loop");
    assert_eq!(
        shown[2].as_str().and_then(|s| s.parse().ok()),
        Some(open_loop)
    );
    assert_eq!(shown[3], "sweep-into-v3");
    let rates = shown[4].as_str().unwrap_or_default();
    assert!(
        rates.starts_with("Success on 1 layout held back: open-loop plan"),
        "{rates}"
    );
    assert_eq!(shown[5], false);
    assert_eq!(shown[6], done["policy_url"]);
    h.js("document.getElementById('refine-card').scrollIntoView()")
        .await;
    h.screenshot("refinement-curve.png").await;

    // The form: bad steps are refused on the page; good ones start run 2, which is cancelled.
    h.js("document.getElementById('refine-steps').value = '0'")
        .await;
    h.click("#refine-start").await;
    h.wait_js(
        "return document.getElementById('refine-form-message').textContent.includes('whole number')",
        10,
    )
    .await;
    h.js("document.getElementById('refine-steps').value = '20000'")
        .await;
    h.click("#refine-start").await;
    h.wait_js(
        "const run = document.getElementById('refine-run');
         return run.dataset.n === '2' && run.dataset.status === 'running'",
        60,
    )
    .await;
    let (_, second) = h
        .api(
            reqwest::Method::GET,
            &format!("/api/jobs/{job}/refinements/2"),
            None,
        )
        .await;
    assert_eq!(second["settings"]["steps"], 20000);
    assert_eq!(second["settings"]["task"], "sweep-into-v3");
    h.click("#refine-cancel").await;
    h.wait_js(
        "return document.getElementById('refine-run').dataset.status === 'cancelled'
           && document.getElementById('refine-cancel').hidden",
        60,
    )
    .await;
    h.finish().await;
}
