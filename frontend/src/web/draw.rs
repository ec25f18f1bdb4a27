//! Canvas drawing shared by the pages: sketch strokes and labels (in image pixels, under the
//! context's current transform).

use crossinstruct_core::domain::{Stroke, StrokeKind, TextLabel};
use wasm_bindgen::JsValue;
use web_sys::CanvasRenderingContext2d;

use crate::document::{arrow_base, arrowhead};

/// Drops a canvas call's error: the failure is cosmetic. A 2D context throws only on arguments
/// no frame here passes on purpose (a negative radius, an image that is not decoded: images are
/// kept only once loaded), and all it costs is one shape of one frame, redrawn with the next
/// change; there is nothing a user could do about it.
pub fn cosmetic<T>(result: Result<T, JsValue>) {
    drop(result);
}

pub fn stroke(ctx: &CanvasRenderingContext2d, s: &Stroke, alpha: f64) {
    let Some(first) = s.points.first() else {
        return;
    };
    ctx.set_global_alpha(alpha);
    let color = s.color.to_string();
    ctx.set_stroke_style_str(&color);
    ctx.set_line_width(s.width);
    ctx.set_line_cap("round");
    ctx.set_line_join("round");
    ctx.begin_path();
    ctx.move_to(first[0], first[1]);
    for p in &s.points[1..] {
        ctx.line_to(p[0], p[1]);
    }
    if s.kind == StrokeKind::Ellipse {
        ctx.close_path();
    }
    ctx.stroke();
    if s.kind == StrokeKind::Arrow
        && let (Some(tip), Some(base)) = (s.points.last(), arrow_base(&s.points, s.width))
        && let Some([l, r]) = arrowhead(base, *tip, s.width)
    {
        ctx.set_fill_style_str(&color);
        ctx.begin_path();
        ctx.move_to(tip[0], tip[1]);
        ctx.line_to(l[0], l[1]);
        ctx.line_to(r[0], r[1]);
        ctx.close_path();
        ctx.fill();
    }
    ctx.set_global_alpha(1.0);
}

/// Labels at opacity `alpha`, moved by `shift`, in order. Font, halo and colour are set only
/// when they change from one label to the next: parsing a font or colour string costs far more
/// than drawing a short text.
pub fn labels<'a>(
    ctx: &CanvasRenderingContext2d,
    labels: impl IntoIterator<Item = (&'a TextLabel, f64, [f64; 2])>,
) {
    let mut size = None;
    let mut color = None;
    let mut alpha = 1.0;
    ctx.set_global_alpha(1.0);
    ctx.set_text_baseline("alphabetic");
    // A dark halo keeps labels readable on any image.
    ctx.set_stroke_style_str("rgba(0,0,0,0.7)");
    ctx.set_line_join("round");
    for (t, a, shift) in labels {
        if a != alpha {
            ctx.set_global_alpha(a);
            alpha = a;
        }
        if size != Some(t.size) {
            ctx.set_font(&format!("600 {}px system-ui, sans-serif", t.size));
            ctx.set_line_width((t.size / 6.0).max(2.0));
            size = Some(t.size);
        }
        let (x, y) = (t.at[0] + shift[0], t.at[1] + shift[1]);
        cosmetic(ctx.stroke_text(&t.text, x, y));
        if color != Some(t.color) {
            ctx.set_fill_style_str(&t.color.to_string());
            color = Some(t.color);
        }
        cosmetic(ctx.fill_text(&t.text, x, y));
    }
    ctx.set_global_alpha(1.0);
}
