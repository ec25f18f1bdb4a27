//! The instruction editor: drawing with real pointer and key events, saving and reopening,
//! two-finger pinch on a touch screen, and the frame-time benchmark.

use std::time::Duration;

use fantoccini::Locator;
use fantoccini::key::Key;
use serde_json::Value;

use crate::support::{SERIAL, start};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn editor_draws_an_arrow_and_a_label_saves_and_finds_them_after_reload() {
    let _serial = SERIAL.lock().await;
    let h = start().await;
    h.new_instruction_on_fixture_image().await;

    // Arrow with the A shortcut, label with the T tool: real pointer and key events.
    h.keys(&['a']).await;
    h.wait_js(
        "return document.getElementById('editor-canvas').dataset.tool === 'arrow'",
        5,
    )
    .await;
    h.drag_on_canvas((-120.0, 40.0), (60.0, -30.0)).await;
    h.wait_js(
        "return document.getElementById('editor-canvas').dataset.strokes === '1'",
        5,
    )
    .await;
    h.click("#tool-text").await;
    h.click_on_canvas((-60.0, -100.0)).await;
    h.wait_js("return !document.getElementById('text-input').hidden", 5)
        .await;
    let input = h
        .browser
        .find(Locator::Id("text-input"))
        .await
        .expect("text field");
    input
        .send_keys(&format!("push the mug{}", char::from(Key::Enter)))
        .await
        .expect("type");
    h.wait_js(
        "return document.getElementById('editor-canvas').dataset.texts === '1'",
        5,
    )
    .await;

    // Undo removes the label, redo brings it back (Ctrl+Z, Ctrl+Shift+Z).
    let ctrl = char::from(Key::Control);
    let shift = char::from(Key::Shift);
    // Enter put the focus back on the canvas, so the shortcuts reach the editor.
    h.wait_js(
        "return document.activeElement === document.getElementById('editor-canvas')",
        5,
    )
    .await;
    h.keys(&[ctrl, 'z']).await;
    h.wait_js(
        "return document.getElementById('editor-canvas').dataset.texts === '0'",
        5,
    )
    .await;
    assert_eq!(h.attr("editor-canvas", "data-strokes").await, "1");
    h.keys(&[ctrl, shift, 'z']).await;
    h.wait_js(
        "return document.getElementById('editor-canvas').dataset.texts === '1'",
        5,
    )
    .await;

    // Save; the API has exactly what was drawn.
    h.js("const t = document.getElementById('instruction-title'); t.value = 'Push the mug right'; return true")
        .await;
    h.click("#save").await;
    h.wait_js("return location.hash.startsWith('#/editor/')", 10)
        .await;
    let (status, list) = h.api(reqwest::Method::GET, "/api/instructions", None).await;
    assert_eq!(status, 200);
    // The server may also hold demo instructions; ours is the one saved under our title.
    let items = list["items"].as_array().expect("items");
    let ours: Vec<&Value> = items
        .iter()
        .filter(|i| i["title"] == "Push the mug right")
        .collect();
    assert_eq!(ours.len(), 1, "{list}");
    let ins = ours[0];
    assert_eq!(ins["title"], "Push the mug right");
    assert_eq!(ins["strokes"].as_array().map(Vec::len), Some(1));
    assert_eq!(ins["strokes"][0]["kind"], "arrow");
    let points = ins["strokes"][0]["points"].as_array().expect("points");
    assert!(points.len() >= 2, "{points:?}");
    // The arrow went right and up on screen, so in the image too.
    let (first, last) = (&points[0], &points[points.len() - 1]);
    assert!(last[0].as_f64() > first[0].as_f64() && last[1].as_f64() < first[1].as_f64());
    assert_eq!(ins["texts"][0]["text"], "push the mug");
    h.wait_js(
        "return document.getElementById('editor-dirty').textContent === ''",
        5,
    )
    .await;
    h.screenshot("editor.png").await;

    // Reload: the instruction comes back from the server.
    h.browser.refresh().await.expect("reload");
    h.wait_js("return document.body.dataset.ready === 'true'", 30)
        .await;
    h.wait_js(
        "const c = document.getElementById('editor-canvas'); return c.dataset.strokes === '1' && c.dataset.texts === '1'",
        15,
    )
    .await;
    h.wait_js(
        "return Array.from(document.querySelectorAll('#instruction-list a')).some(a => a.textContent === 'Push the mug right')",
        10,
    )
    .await;

    // Tablet size still shows the whole toolbar and canvas.
    h.set_viewport(1024, 768).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let fits = h
        .js("const s = document.getElementById('save').getBoundingClientRect(); return s.right <= window.innerWidth && s.bottom <= window.innerHeight")
        .await;
    assert_eq!(
        fits,
        Value::Bool(true),
        "the Save button is on screen at 1024×768"
    );
    h.screenshot("editor-1024x768.png").await;
    h.finish().await;
}

/// Not a pass/fail figure (tests check behaviour, not time): prints the editor's frame time
/// with 2,000 strokes on screen, and checks the benchmark really drew them.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn editor_frame_time_with_2000_strokes() {
    let _serial = SERIAL.lock().await;
    let h = start().await;
    h.open("#/editor").await;
    let mut times = Vec::new();
    for (mode, frames) in [
        ("full", 30),
        ("drawing", 60),
        ("drag", 30),
        ("undo", 30),
        ("pan", 30),
        ("zoom", 30),
    ] {
        let ms = h
            .js(&format!(
                "return window.crossinstruct.bench_editor_frame(2000, {frames}, '{mode}')"
            ))
            .await
            .as_f64()
            .expect("a number");
        assert!(ms.is_finite() && ms >= 0.0, "{mode}: {ms}");
        times.push(format!("{mode} {ms:.2} ms"));
        if mode == "full" {
            let raster = h.attr("editor-canvas", "data-raster-ms").await;
            times.push(format!(
                "(of which strokes, painted in Rust and handed to the canvas, {raster} ms)"
            ));
        }
    }
    assert_eq!(h.attr("editor-canvas", "data-strokes").await, "2000");
    // What the incremental frames leave on screen is what a full repaint paints: 30 frames of
    // undo and redo in turn end on the whole document again.
    let checksum = "const c = document.getElementById('editor-canvas');
        const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        let sum = 0; for (let i = 0; i < d.length; i++) { sum = (sum * 31 + d[i]) % 1000000007; }
        return sum";
    h.js("return window.crossinstruct.bench_editor_frame(2000, 30, 'undo')")
        .await;
    let incremental = h.js(checksum).await;
    h.js("return window.crossinstruct.bench_editor_frame(2000, 1, 'full')")
        .await;
    assert_eq!(
        incremental,
        h.js(checksum).await,
        "undo/redo frames match a full repaint"
    );
    eprintln!(
        "editor frame time with 2000 strokes on screen (1280×800, headless software rendering), \
         mean per frame: {}",
        times.join(", ")
    );
    h.screenshot("editor-2000-strokes.png").await;
    h.finish().await;
}

/// Two fingers on the editor canvas zoom and pan it and add nothing; one finger still draws.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_fingers_pinch_zoom_the_editor_and_cancel_the_stroke_in_progress() {
    let _serial = SERIAL.lock().await;
    let h = start().await;
    h.new_instruction_on_fixture_image().await;
    h.click("#tool-pen").await;
    // Touch events as a touch screen sends them, relative to the canvas centre.
    h.js("window.touch = (type, id, dx, dy) => {
            const c = document.getElementById('editor-canvas');
            const r = c.getBoundingClientRect();
            c.dispatchEvent(new PointerEvent(type, {
                pointerId: id, pointerType: 'touch', isPrimary: id === 1, bubbles: true,
                cancelable: true, button: type === 'pointermove' ? -1 : 0,
                buttons: type === 'pointerup' ? 0 : 1,
                clientX: r.left + r.width / 2 + dx, clientY: r.top + r.height / 2 + dy,
            }));
          }; return true")
        .await;
    let zoom = |v: String| v.parse::<f64>().unwrap_or(f64::NAN);
    let before = zoom(h.attr("editor-canvas", "data-zoom").await);
    assert!(before.is_finite() && before > 0.0, "{before}");

    // One finger starts a stroke; a second lands and the two spread to 300 px apart.
    h.js(
        "touch('pointerdown', 1, -50, 0); touch('pointermove', 1, -45, 10);
          touch('pointermove', 1, -40, 20); return true",
    )
    .await;
    h.js("touch('pointerdown', 2, 50, 0);
          for (let k = 1; k <= 10; k++) {
              touch('pointermove', 1, -50 - 10 * k, 0); touch('pointermove', 2, 50 + 10 * k, 0);
          }
          touch('pointerup', 1, -150, 0); touch('pointerup', 2, 150, 0); return true")
        .await;
    h.wait_js(
        &format!("return +document.getElementById('editor-canvas').dataset.zoom > {before} * 2.5"),
        5,
    )
    .await;
    let after = zoom(h.attr("editor-canvas", "data-zoom").await);
    // The first finger had moved to (-40, 20) when the second landed at (50, 0).
    let spread = 300.0 / 90.0f64.hypot(20.0);
    assert!(
        (after / before - spread).abs() < 0.01,
        "zoomed by the spread of the fingers ({spread:.3}×): {before} → {after}"
    );
    assert_eq!(h.attr("editor-canvas", "data-strokes").await, "0");
    assert_eq!(
        h.js("return document.getElementById('undo').disabled")
            .await,
        Value::Bool(true),
        "nothing to undo: the cancelled stroke never reached the history"
    );

    // A single finger afterwards draws with the pen as before.
    h.js("touch('pointerdown', 3, -60, 40);
          for (let k = 1; k <= 10; k++) touch('pointermove', 3, -60 + 12 * k, 40 - 4 * k);
          touch('pointerup', 3, 60, 0); return true")
        .await;
    h.wait_js(
        "return document.getElementById('editor-canvas').dataset.strokes === '1'",
        5,
    )
    .await;
    assert_eq!(zoom(h.attr("editor-canvas", "data-zoom").await), after);
    h.finish().await;
}
