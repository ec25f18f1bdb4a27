//! The scenes page: a bad calibration is explained where it was typed, a good one shows its
//! camera's frustum (and the workspace box) in the 3D overview.

use fantoccini::Locator;
use serde_json::{Value, json};

use crate::support::{SERIAL, scene_dir, start};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_bad_calibration_is_explained_and_a_good_one_shows_its_frustum() {
    let _serial = SERIAL.lock().await;
    let h = start().await;
    h.open("#/scenes").await;
    let (good, good_second) = {
        let scene: Value = serde_json::from_str(
            &std::fs::read_to_string(scene_dir().join("scene.json")).expect("scene"),
        )
        .expect("json");
        (
            scene["views"][0]["camera"].clone(),
            scene["views"][1]["camera"].clone(),
        )
    };
    let mut bad = good.clone();
    bad["fx"] = json!(-5.0);
    for (i, cal) in [&good, &bad].iter().enumerate() {
        let image = scene_dir().join(format!("view{i}.png"));
        h.browser
            .find(Locator::Id(&format!("scene-image-{i}")))
            .await
            .expect("file input")
            .send_keys(&image.display().to_string())
            .await
            .expect("choose file");
        h.wait_js(
            &format!("return document.getElementById('scene-image-state-{i}').textContent.includes('uploaded')"),
            15,
        )
        .await;
        let ta = h
            .browser
            .find(Locator::Id(&format!("scene-calibration-{i}")))
            .await
            .expect("textarea");
        ta.send_keys(&cal.to_string()).await.expect("paste");
    }
    // Checked right away with core's camera model…
    h.wait_js(
        "return document.getElementById('scene-calibration-check-1').textContent.includes('fx')",
        5,
    )
    .await;
    assert!(
        h.js("return document.getElementById('scene-calibration-check-0').textContent")
            .await
            .as_str()
            .unwrap_or_default()
            .starts_with('✓')
    );
    let cameras = h.attr("scene-3d", "data-cameras").await;
    assert_eq!(cameras, "1", "the valid camera is drawn");
    // …and the server's own message is shown when creating.
    h.js("document.getElementById('scene-name').value = 'bench'; return true")
        .await;
    h.click("#scene-form button[type=submit]").await;
    h.wait_js(
        "return document.getElementById('scene-form-message').textContent.startsWith('Not created')",
        10,
    )
    .await;
    let message = h
        .js("return document.getElementById('scene-form-message').textContent")
        .await;
    assert!(
        message.as_str().unwrap_or_default().contains("views[1]"),
        "{message}"
    );
    let (_, scenes) = h.api(reqwest::Method::GET, "/api/scenes", None).await;
    let named_bench = scenes["items"]
        .as_array()
        .into_iter()
        .flatten()
        .filter(|s| s["name"] == "bench")
        .count();
    assert_eq!(named_bench, 0, "nothing was stored: {scenes}");

    // With the second view's own calibration in its row (two copies of one camera are refused:
    // they cannot be lifted from), a workspace box: an inverted one is explained in the form and
    // not sent; a right one is stored with the scene.
    h.js(&format!(
        "const t = document.getElementById('scene-calibration-1'); t.value = {}; t.dispatchEvent(new Event('input')); return true",
        serde_json::to_string(&good_second.to_string()).expect("json string")
    ))
    .await;
    let set_workspace = |values: [&str; 6]| {
        let ids = [
            "ws-min-x", "ws-min-y", "ws-min-z", "ws-max-x", "ws-max-y", "ws-max-z",
        ];
        ids.iter()
            .zip(values)
            .map(|(id, v)| format!("document.getElementById('{id}').value = '{v}'; document.getElementById('{id}').dispatchEvent(new Event('input'));"))
            .collect::<String>()
            + "return true"
    };
    h.js(&set_workspace(["-0.5", "1.0", "0", "0.5", "0.25", "0.55"]))
        .await;
    let check = h
        .js("return document.getElementById('scene-workspace-check').textContent")
        .await;
    assert!(
        check.as_str().unwrap_or_default().contains("Workspace y"),
        "{check}"
    );
    h.click("#scene-form button[type=submit]").await;
    h.wait_js(
        "return document.getElementById('scene-form-message').textContent.includes('Workspace y')",
        10,
    )
    .await;
    h.js(&set_workspace(["-0.5", "0.25", "0", "0.5", "1.05", "0.55"]))
        .await;
    h.click("#scene-form button[type=submit]").await;
    h.wait_js(
        "return document.getElementById('scene-form-message').textContent.includes('created')",
        10,
    )
    .await;
    let (_, scenes) = h.api(reqwest::Method::GET, "/api/scenes", None).await;
    let bench = scenes["items"]
        .as_array()
        .into_iter()
        .flatten()
        .find(|s| s["name"] == "bench")
        .cloned()
        .unwrap_or_else(|| panic!("the scene was stored: {scenes}"));
    assert_eq!(
        bench["workspace"],
        json!({"min": [-0.5, 0.25, 0.0], "max": [0.5, 1.05, 0.55]})
    );
    h.screenshot("scene-form.png").await;
    h.finish().await;
}
