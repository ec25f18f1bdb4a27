//! Painting the editor: the committed document (background, image, strokes painted by
//! [`crate::raster`], labels) onto an offscreen layer reused while only the gesture changes,
//! the gesture's preview and the selection over it, and the toolbar, test hooks and text field
//! that follow the editor's state.

use web_sys::{CanvasRenderingContext2d, HtmlElement, HtmlInputElement};

use super::EditorPage;
use crate::document::{Document, Item, Tool, Viewport};
use crate::raster::{Repaint, Transform};
use crate::web::dom;
use crate::web::draw::{self, cosmetic};

/// Everything the offscreen layer depends on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct LayerKey {
    loads: u32,
    version: u64,
    zoom: f64,
    offset: [f64; 2],
    size: (u32, u32),
    image: bool,
    editing: Option<Option<usize>>,
}

/// How an item is drawn while a gesture is under way: faded under the eraser, shifted while
/// dragged.
fn look(erasing: &[Item], drag: Option<(Item, f64, f64)>, item: Item) -> (f64, [f64; 2]) {
    let alpha = if erasing.contains(&item) { 0.25 } else { 1.0 };
    let shift = drag
        .filter(|(d, _, _)| *d == item)
        .map_or([0.0, 0.0], |(_, dx, dy)| [dx, dy]);
    (alpha, shift)
}

impl EditorPage {
    /// Draws everything now. The committed document (image, strokes, labels) is rendered to an
    /// offscreen layer that is reused while only the gesture changes, so drawing a stroke over
    /// thousands of others costs one image copy per frame.
    pub fn draw(&mut self) {
        let start = dom::now_ms();
        let (w, h, dpr) = dom::fit_canvas(&self.canvas);
        if self.fit_pending && self.image_id.is_some() {
            self.view = Viewport::fit(self.editor.doc.width, self.editor.doc.height, w, h);
        }
        let live = !self.editor.erasing().is_empty() || self.editor.drag_offset().is_some();
        cosmetic(self.ctx.set_transform(1.0, 0.0, 0.0, 1.0, 0.0, 0.0));
        if live {
            // The drawing itself changes (faded or moving items): draw it directly.
            self.layer_key = None;
            if !self.paint_document(false, dpr, w, h, true) {
                self.redraw_when_zoom_rests();
            }
        } else {
            self.draw_from_layer(dpr, w, h);
        }
        self.draw_gesture(dpr);
        self.last_frame_ms = dom::now_ms() - start;
        self.sync_controls();
    }

    /// The committed document from the offscreen layer, repainted first if what it shows
    /// changed.
    fn draw_from_layer(&mut self, dpr: f64, w: f64, h: f64) {
        let v = self.view;
        let key = LayerKey {
            loads: self.loads,
            version: self.editor.doc.version(),
            zoom: v.zoom,
            offset: v.offset,
            size: (self.canvas.width(), self.canvas.height()),
            image: self.image.is_some(),
            editing: self.editor.text_prompt.as_ref().map(|p| p.index),
        };
        if self.layer_key != Some(key) {
            let (bw, bh) = (self.canvas.width(), self.canvas.height());
            if self.layer.width() != bw || self.layer.height() != bh {
                self.layer.set_width(bw);
                self.layer.set_height(bh);
            }
            if self.paint_document(true, dpr, w, h, false) {
                self.layer_key = Some(key);
            } else {
                self.layer_key = None;
                self.redraw_when_zoom_rests();
            }
        }
        cosmetic(self.ctx.set_transform(1.0, 0.0, 0.0, 1.0, 0.0, 0.0));
        cosmetic(
            self.ctx
                .draw_image_with_html_canvas_element(&self.layer, 0.0, 0.0),
        );
    }

    /// Over the document: the stroke being drawn, and the selection's dashed box (moved with
    /// the drag).
    fn draw_gesture(&self, dpr: f64) {
        let v = self.view;
        let ctx = &self.ctx;
        view_transform(ctx, dpr, v);
        let drag = self.editor.drag_offset();
        if let Some(preview) = self.editor.preview() {
            draw::stroke(ctx, &preview, 0.85);
        }
        if let Some(sel) = self.editor.selection {
            let (dx, dy) = drag.map(|(_, x, y)| (x, y)).unwrap_or((0.0, 0.0));
            if let Some([x0, y0, x1, y1]) = bounds(&self.editor.doc, sel) {
                let pad = 4.0 / v.zoom;
                ctx.set_stroke_style_str("#4fc3f7");
                ctx.set_line_width(1.5 / v.zoom);
                let dash = js_sys::Array::of2(&(6.0 / v.zoom).into(), &(4.0 / v.zoom).into());
                cosmetic(ctx.set_line_dash(&dash));
                ctx.stroke_rect(
                    x0 - pad + dx,
                    y0 - pad + dy,
                    x1 - x0 + 2.0 * pad,
                    y1 - y0 + 2.0 * pad,
                );
                cosmetic(ctx.set_line_dash(&js_sys::Array::new()));
            }
        }
    }

    /// Background, image, strokes and labels (with the eraser's and the drag's effects when
    /// `live`) onto the offscreen layer or straight onto the canvas.
    /// Returns false when the strokes were drawn from a scaled copy mid-zoom: not final.
    fn paint_document(&mut self, on_layer: bool, dpr: f64, w: f64, h: f64, live: bool) -> bool {
        let ctx = if on_layer {
            self.layer_ctx.clone()
        } else {
            self.ctx.clone()
        };
        self.paint_backdrop(&ctx, dpr, w, h);
        let raster_start = dom::now_ms();
        let complete = self.paint_strokes(&ctx, dpr, live);
        self.last_raster_ms = dom::now_ms() - raster_start;
        view_transform(&ctx, dpr, self.view);
        let (erasing, drag) = self.gesture_looks(live);
        let editing = self.editor.text_prompt.as_ref().and_then(|p| p.index);
        let labels = self
            .editor
            .doc
            .texts()
            .iter()
            .enumerate()
            .filter(|(i, _)| editing != Some(*i)) // the text field shows it
            .map(|(i, t)| {
                let (alpha, shift) = look(erasing, drag, Item::Text(i));
                (t, alpha, shift)
            });
        draw::labels(&ctx, labels);
        complete
    }

    /// The eraser's hits and the drag's offset to draw with (none unless `live`).
    fn gesture_looks(&self, live: bool) -> (&[Item], Option<(Item, f64, f64)>) {
        if live {
            (self.editor.erasing(), self.editor.drag_offset())
        } else {
            (&[], None)
        }
    }

    /// The canvas background, then the image (a grey box while it loads), in image pixels.
    fn paint_backdrop(&self, ctx: &CanvasRenderingContext2d, dpr: f64, w: f64, h: f64) {
        cosmetic(ctx.set_transform(dpr, 0.0, 0.0, dpr, 0.0, 0.0));
        ctx.set_fill_style_str("#2b2f36");
        ctx.fill_rect(0.0, 0.0, w, h);
        view_transform(ctx, dpr, self.view);
        let doc = &self.editor.doc;
        if let Some(img) = &self.image {
            cosmetic(ctx.draw_image_with_html_image_element_and_dw_and_dh(
                img, 0.0, 0.0, doc.width, doc.height,
            ));
        } else if self.image_id.is_some() {
            ctx.set_fill_style_str("#444");
            ctx.fill_rect(0.0, 0.0, doc.width, doc.height);
        }
    }

    /// The strokes: mid-zoom, the last sharp strokes image scaled to this view (returns false,
    /// not final); otherwise repainted in Rust where they changed, handed to the strokes layer
    /// and drawn from it.
    fn paint_strokes(&mut self, ctx: &CanvasRenderingContext2d, dpr: f64, live: bool) -> bool {
        let v = self.view;
        let (bw, bh) = (self.canvas.width(), self.canvas.height());
        let t = Transform {
            scale: dpr * v.zoom,
            offset: [dpr * v.offset[0], dpr * v.offset[1]],
        };
        if self.strokes_layer.width() != bw || self.strokes_layer.height() != bh {
            self.strokes_layer.set_width(bw);
            self.strokes_layer.set_height(bh);
            self.painter.invalidate(); // resizing cleared it
        }
        cosmetic(ctx.set_transform(1.0, 0.0, 0.0, 1.0, 0.0, 0.0));
        let zooming = dom::now_ms() < self.zoom_gesture_until;
        if let Some(painted) = self
            .painter
            .painted_at()
            .filter(|p| zooming && p.scale != t.scale)
        {
            // Mid-gesture: the last sharp strokes image, scaled from its view to this one.
            let k = t.scale / painted.scale;
            cosmetic(ctx.set_transform(
                k,
                0.0,
                0.0,
                k,
                t.offset[0] - painted.offset[0] * k,
                t.offset[1] - painted.offset[1] * k,
            ));
            cosmetic(ctx.draw_image_with_html_canvas_element(&self.strokes_layer, 0.0, 0.0));
            return false;
        }
        let (erasing, drag) = self.gesture_looks(live);
        let strokes: Vec<_> = self
            .editor
            .doc
            .strokes()
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let (alpha, shift) = look(erasing, drag, Item::Stroke(i));
                (s, alpha, shift)
            })
            .collect();
        let repaint = self.painter.update(t, bw as usize, bh as usize, &strokes);
        self.upload_strokes(repaint, bw, bh);
        // Only the box anything was ever painted in holds strokes.
        if let Some([x, y, w, h]) = self.painter.raster.painted() {
            let [x, y, w, h] = [x, y, w, h].map(f64::from);
            cosmetic(
                ctx.draw_image_with_html_canvas_element_and_sw_and_sh_and_dx_and_dy_and_dw_and_dh(
                    &self.strokes_layer,
                    x,
                    y,
                    w,
                    h,
                    x,
                    y,
                    w,
                    h,
                ),
            );
        }
        true
    }

    /// Copies what the raster repainted to the strokes layer: all of it (only the painted box
    /// transferred, the rest cleared) or just the repainted region.
    fn upload_strokes(&mut self, repaint: Repaint, bw: u32, bh: u32) {
        let raster = &self.painter.raster;
        if repaint == Repaint::Full
            && let Ok(img) = web_sys::ImageData::new_with_u8_clamped_array_and_sh(
                wasm_bindgen::Clamped(&raster.rgba),
                bw,
                bh,
            )
        {
            // The whole buffer as it is, no copy; only the painted box is transferred, the rest
            // cleared, so the layer stays an exact copy of the raster.
            let [x, y, w, h] = raster.painted().unwrap_or([0, 0, bw, bh]).map(f64::from);
            self.strokes_ctx
                .clear_rect(0.0, 0.0, f64::from(bw), f64::from(bh));
            cosmetic(
                self.strokes_ctx
                    .put_image_data_with_dirty_x_and_dirty_y_and_dirty_width_and_dirty_height(
                        &img, 0.0, 0.0, x, y, w, h,
                    ),
            );
        } else if let Repaint::Region(r) = repaint {
            raster.copy_region(r, &mut self.upload);
            let (w, h) = ((r[2] - r[0]) as u32, (r[3] - r[1]) as u32);
            if w > 0
                && h > 0
                && let Ok(img) = web_sys::ImageData::new_with_u8_clamped_array_and_sh(
                    wasm_bindgen::Clamped(&self.upload),
                    w,
                    h,
                )
            {
                cosmetic(
                    self.strokes_ctx
                        .put_image_data(&img, r[0] as f64, r[1] as f64),
                );
            }
        }
    }

    /// Toolbar state, test hooks and the text field's position.
    pub(super) fn sync_controls(&self) {
        self.sync_toolbar();
        self.sync_test_hooks();
        let has = self.image_id.is_some();
        dom::set_text(
            "editor-dirty",
            if self.is_dirty() {
                "Unsaved changes"
            } else {
                ""
            },
        );
        dom::set_hidden("editor-empty", has);
        for id in ["save", "duplicate", "delete-instruction"] {
            if let Some(b) = dom::by_id::<web_sys::HtmlButtonElement>(id) {
                let needs_saved = id != "save";
                b.set_disabled(!has || (needs_saved && self.instruction_id.is_none()));
            }
        }
        self.sync_text_field();
    }

    /// Undo and redo enabled as the history allows; the current tool pressed.
    fn sync_toolbar(&self) {
        let doc = &self.editor.doc;
        if let Some(b) = dom::by_id::<web_sys::HtmlButtonElement>("undo") {
            b.set_disabled(!doc.can_undo());
        }
        if let Some(b) = dom::by_id::<web_sys::HtmlButtonElement>("redo") {
            b.set_disabled(!doc.can_redo());
        }
        for tool in Tool::ALL {
            if let Some(b) = dom::by_id::<HtmlElement>(&format!("tool-{}", tool.name())) {
                let on = tool == self.editor.tool;
                dom::set_class(&b, "active", on);
                dom::set_attr(&b, "aria-pressed", if on { "true" } else { "false" });
            }
        }
    }

    /// What the browser tests read off the canvas: counts, tool, zoom and frame times.
    fn sync_test_hooks(&self) {
        let doc = &self.editor.doc;
        let c = &self.canvas;
        dom::set_attr(c, "data-strokes", &doc.strokes().len().to_string());
        dom::set_attr(c, "data-texts", &doc.texts().len().to_string());
        dom::set_attr(c, "data-tool", self.editor.tool.name());
        dom::set_attr(c, "data-zoom", &format!("{:.4}", self.view.zoom));
        dom::set_attr(c, "data-frame-ms", &format!("{:.2}", self.last_frame_ms));
        dom::set_attr(c, "data-raster-ms", &format!("{:.2}", self.last_raster_ms));
    }

    /// The label's text field: over the label being typed, in its size and colour, or hidden.
    fn sync_text_field(&self) {
        let Some(input) = dom::by_id::<HtmlInputElement>("text-input") else {
            return;
        };
        match &self.editor.text_prompt {
            Some(p) => {
                let s = self.view.to_screen(p.at);
                let size = p.size * self.view.zoom;
                dom::set_style(&input, "left", &format!("{}px", s[0]));
                dom::set_style(&input, "top", &format!("{}px", s[1] - size * 1.1));
                dom::set_style(&input, "font-size", &format!("{size}px"));
                dom::set_style(&input, "color", &p.color.to_string());
                if input.hidden() {
                    input.set_value(&p.text);
                    input.set_hidden(false);
                    dom::focus(&input);
                }
            }
            None => {
                if !input.hidden() {
                    input.set_hidden(true);
                }
            }
        }
    }
}

/// Bounding box of an item, image pixels.
fn bounds(doc: &Document, item: Item) -> Option<[f64; 4]> {
    match item {
        Item::Stroke(i) => {
            let s = doc.strokes().get(i)?;
            let mut b = [
                f64::INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
            ];
            for p in &s.points {
                b = [
                    b[0].min(p[0]),
                    b[1].min(p[1]),
                    b[2].max(p[0]),
                    b[3].max(p[1]),
                ];
            }
            b[0].is_finite().then_some(b)
        }
        Item::Text(i) => doc.texts().get(i).map(crate::document::text_bounds),
    }
}

/// Canvas pixels from image pixels: the device-pixel ratio times the view's zoom and offset.
fn view_transform(ctx: &CanvasRenderingContext2d, dpr: f64, v: Viewport) {
    cosmetic(ctx.set_transform(
        dpr * v.zoom,
        0.0,
        0.0,
        dpr * v.zoom,
        dpr * v.offset[0],
        dpr * v.offset[1],
    ));
}
