//! The benchmark hook behind `bench_editor_frame`: synthetic strokes drawn through the editor's
//! real draw path on its real canvas, timed frame by frame.

use crossinstruct_core::domain::{Color, Sketch, Stroke, StrokeKind};

use super::{EditorPage, with};
use crate::document::{Document, Editor, Tool};
use crate::web::dom;

const MODES: [&str; 6] = ["full", "drawing", "drag", "undo", "pan", "zoom"];

/// Loads `strokes` synthetic strokes and draws `frames` frames of `mode` (see
/// `bench_editor_frame`) through the editor's real draw path on its real canvas; returns the
/// mean frame time in ms.
pub fn bench(strokes: usize, frames: usize, mode: &str) -> f64 {
    if !MODES.contains(&mode) {
        dom::error(&format!(
            "bench_editor_frame: unknown mode {mode:?}; one of {}",
            MODES.join(", ")
        ));
        return f64::NAN;
    }
    with(|p| {
        load_synthetic(p, strokes);
        let first = p
            .editor
            .doc
            .strokes()
            .first()
            .and_then(|s| s.points.first().copied())
            .unwrap_or([0.0, 0.0]);
        match mode {
            "drawing" => {
                p.editor.set_tool(Tool::Pen);
                p.editor.pointer_down([100.0, 100.0], 1.0, false);
            }
            "drag" => {
                p.editor.set_tool(Tool::Select);
                p.editor.pointer_down(first, p.tolerance(), false);
            }
            _ => {}
        }
        let mut total = 0.0;
        for f in 0..frames.max(1) {
            step(p, mode, f, first);
            // Reading a pixel back forces the canvas to rasterise what was recorded, so the
            // time includes the painting, not only the recording of draw calls.
            let start = dom::now_ms();
            p.draw();
            force_rasterise(p);
            total += dom::now_ms() - start;
        }
        p.editor.cancel_gesture();
        total / frames.max(1) as f64
    })
    .unwrap_or(f64::NAN)
}

/// A 1280×960 document of `strokes` short wavy strokes of every kind, drawn once fitted.
fn load_synthetic(p: &mut EditorPage, strokes: usize) {
    let (w, h) = (1280.0, 960.0);
    let mut sketch = Sketch::default();
    for i in 0..strokes {
        let (x, y) = ((i * 37 % 1200) as f64 + 20.0, (i * 53 % 900) as f64 + 20.0);
        sketch.strokes.push(Stroke {
            kind: [StrokeKind::Freehand, StrokeKind::Arrow, StrokeKind::Line][i % 3],
            points: (0..24)
                .map(|k| {
                    let t = k as f64 / 23.0;
                    [x + 40.0 * t, y + 12.0 * (t * 6.0).sin()]
                })
                .collect(),
            color: Color([(i * 7 % 255) as u8, 120, 200]),
            width: 3.0,
        });
    }
    p.editor = Editor::new(Document::from_sketch(w, h, sketch));
    p.image_id = Some(String::new());
    p.image = None;
    p.fit_pending = true;
    p.loads += 1;
    p.draw();
    p.fit_pending = false;
}

/// Frame `f` of `mode`'s change; `first` is the first stroke's first point (what "drag" grabs).
fn step(p: &mut EditorPage, mode: &str, f: usize, first: [f64; 2]) {
    let t = f as f64;
    match mode {
        "drawing" => p
            .editor
            .pointer_move([100.0 + 5.0 * t, 100.0 + 3.0 * t], 1.0, false),
        "drag" => p.editor.pointer_move(
            [first[0] + 2.0 * (t + 1.0), first[1] + t + 1.0],
            p.tolerance(),
            false,
        ),
        "undo" => {
            // Whether there was anything to undo or redo does not matter to the timing.
            if f.is_multiple_of(2) {
                p.editor.doc.undo();
            } else {
                p.editor.doc.redo();
            }
        }
        "pan" => p.view.pan(3.0, -2.0),
        "zoom" => {
            p.zoom_gesture();
            p.view.zoom_at([640.0, 400.0], 1.02);
        }
        // "full" (the modes are checked above): everything repainted, as after a zoom comes to
        // rest.
        _ => {
            p.layer_key = None;
            p.painter.invalidate();
        }
    }
}

/// Reads one pixel back, which makes the canvas rasterise what was recorded. Only the wait
/// matters: the pixel itself (or a refusal to read it) is of no interest.
fn force_rasterise(p: &EditorPage) {
    drop(p.ctx.get_image_data(0.0, 0.0, 1.0, 1.0));
}
