//! The instruction editor page: forwards pointer, wheel and key events to the pure
//! [`Editor`](crate::document::Editor), draws it, and loads/saves instructions through the API.

use std::cell::RefCell;
use std::rc::Rc;

use crossinstruct_core::domain::{Color, Sketch};
use wasm_bindgen::JsCast;
use wasm_bindgen::prelude::*;
use wasm_bindgen_futures::spawn_local;
use web_sys::{
    CanvasRenderingContext2d, HtmlCanvasElement, HtmlDialogElement, HtmlElement, HtmlImageElement,
    HtmlInputElement, KeyboardEvent, PointerEvent, WheelEvent,
};

use super::{dom, draw, http};
use crate::api::{Image, Instruction, Page};
use crate::document::{Command, Document, Editor, Item, Tool, Viewport, command_for_key};
use crate::raster::{Painter, Repaint, Transform};

/// Hit radius in screen pixels.
const HIT_PX: f64 = 6.0;

pub struct EditorPage {
    pub editor: Editor,
    view: Viewport,
    canvas: HtmlCanvasElement,
    ctx: CanvasRenderingContext2d,
    image: Option<HtmlImageElement>,
    image_id: Option<String>,
    /// The stored instruction being edited; `None` until first saved.
    pub instruction_id: Option<String>,
    saved_title: String,
    /// Panning with the middle button, or any button while Space is held.
    panning: Option<(i32, [f64; 2])>,
    space: bool,
    drawing_pointer: Option<i32>,
    /// Fingers on the canvas (the first two), by pointer id, at their last screen position.
    touches: Vec<(i32, [f64; 2])>,
    /// Set when a second finger lands, until every finger is up: two fingers zoom and pan, and
    /// the one left after a pinch must not start drawing.
    pinching: bool,
    frame_pending: bool,
    /// Keep the image fitted to the canvas (as it resizes) until the user zooms or pans.
    fit_pending: bool,
    /// Duration of the last redraw, ms (shown to tests as `data-frame-ms`).
    pub last_frame_ms: f64,
    /// Of the last document paint, the time spent on strokes: repainting in Rust what changed
    /// and handing it to the canvas.
    pub last_raster_ms: f64,
    /// Offscreen copy of the committed document, and what it was drawn for.
    layer: HtmlCanvasElement,
    layer_ctx: CanvasRenderingContext2d,
    layer_key: Option<LayerKey>,
    /// The strokes, painted in Rust (see [`crate::raster`]) and copied to `strokes_layer` to be
    /// drawn over the image in one call; only what changed is repainted and copied.
    painter: Painter,
    upload: Vec<u8>,
    /// Until when (`now_ms`) a wheel or pinch zoom is under way. Meanwhile frames scale the last
    /// crisp strokes image; the strokes are repainted sharp once the gesture rests.
    zoom_gesture_until: f64,
    rest_timer: bool,
    strokes_layer: HtmlCanvasElement,
    strokes_ctx: CanvasRenderingContext2d,
    /// Bumped by every load: a new document starts at version 0 again.
    loads: u32,
}

/// A zoom gesture rests when no wheel notch or pinch move came for this long (ms).
const ZOOM_RESTS_MS: f64 = 150.0;

/// Everything the offscreen layer depends on.
#[derive(Debug, Clone, Copy, PartialEq)]
struct LayerKey {
    loads: u32,
    version: u64,
    zoom: f64,
    offset: [f64; 2],
    size: (u32, u32),
    image: bool,
    editing: Option<Option<usize>>,
}

pub type Shared = Rc<RefCell<EditorPage>>;

thread_local! {
    static PAGE: RefCell<Option<Shared>> = const { RefCell::new(None) };
}

pub fn page() -> Option<Shared> {
    PAGE.with(|p| p.borrow().clone())
}

fn title_input() -> Option<HtmlInputElement> {
    dom::by_id("instruction-title")
}

impl EditorPage {
    /// Whether leaving would lose work.
    pub fn is_dirty(&self) -> bool {
        let title = title_input().map(|t| t.value()).unwrap_or_default();
        self.image_id.is_some() && (self.editor.doc.is_dirty() || title != self.saved_title)
    }

    fn tolerance(&self) -> f64 {
        HIT_PX / self.view.zoom
    }

    fn image_point(&self, e: &web_sys::MouseEvent) -> [f64; 2] {
        self.view
            .to_image([f64::from(e.offset_x()), f64::from(e.offset_y())])
    }

    /// Draws everything now. The committed document (image, strokes, labels) is rendered to an
    /// offscreen layer that is reused while only the gesture changes, so drawing a stroke over
    /// thousands of others costs one image copy per frame.
    pub fn draw(&mut self) {
        let start = dom::now_ms();
        let (w, h, dpr) = dom::fit_canvas(&self.canvas);
        if self.fit_pending && self.image_id.is_some() {
            self.view = Viewport::fit(self.editor.doc.width, self.editor.doc.height, w, h);
        }
        let v = self.view;
        let live = !self.editor.erasing().is_empty() || self.editor.drag_offset().is_some();
        let key = LayerKey {
            loads: self.loads,
            version: self.editor.doc.version(),
            zoom: v.zoom,
            offset: v.offset,
            size: (self.canvas.width(), self.canvas.height()),
            image: self.image.is_some(),
            editing: self.editor.text_prompt.as_ref().map(|p| p.index),
        };
        let _ = self.ctx.set_transform(1.0, 0.0, 0.0, 1.0, 0.0, 0.0);
        if live {
            // The drawing itself changes (faded or moving items): draw it directly.
            self.layer_key = None;
            if !self.paint_document(false, dpr, w, h, true) {
                self.redraw_when_zoom_rests();
            }
        } else {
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
            let _ = self.ctx.set_transform(1.0, 0.0, 0.0, 1.0, 0.0, 0.0);
            let _ = self
                .ctx
                .draw_image_with_html_canvas_element(&self.layer, 0.0, 0.0);
        }
        let ctx = &self.ctx;
        view_transform(ctx, dpr, v);
        let doc = &self.editor.doc;
        let drag = self.editor.drag_offset();
        if let Some(preview) = self.editor.preview() {
            draw::stroke(ctx, &preview, 0.85);
        }
        if let Some(sel) = self.editor.selection {
            let (dx, dy) = drag.map(|(_, x, y)| (x, y)).unwrap_or((0.0, 0.0));
            if let Some([x0, y0, x1, y1]) = bounds(doc, sel) {
                let pad = 4.0 / v.zoom;
                ctx.set_stroke_style_str("#4fc3f7");
                ctx.set_line_width(1.5 / v.zoom);
                let dash = js_sys::Array::of2(&(6.0 / v.zoom).into(), &(4.0 / v.zoom).into());
                let _ = ctx.set_line_dash(&dash);
                ctx.stroke_rect(
                    x0 - pad + dx,
                    y0 - pad + dy,
                    x1 - x0 + 2.0 * pad,
                    y1 - y0 + 2.0 * pad,
                );
                let _ = ctx.set_line_dash(&js_sys::Array::new());
            }
        }
        self.last_frame_ms = dom::now_ms() - start;
        self.sync_controls();
    }

    /// Background, image, strokes and labels (with the eraser's and the drag's effects when
    /// `live`) onto the offscreen layer or straight onto the canvas.
    /// Returns false when the strokes were drawn from a scaled copy mid-zoom: not final.
    fn paint_document(&mut self, on_layer: bool, dpr: f64, w: f64, h: f64, live: bool) -> bool {
        let mut complete = true;
        let ctx = if on_layer { &self.layer_ctx } else { &self.ctx };
        let _ = ctx.set_transform(dpr, 0.0, 0.0, dpr, 0.0, 0.0);
        ctx.set_fill_style_str("#2b2f36");
        ctx.fill_rect(0.0, 0.0, w, h);
        let v = self.view;
        view_transform(ctx, dpr, v);
        let doc = &self.editor.doc;
        if let Some(img) = &self.image {
            let _ = ctx.draw_image_with_html_image_element_and_dw_and_dh(
                img, 0.0, 0.0, doc.width, doc.height,
            );
        } else if self.image_id.is_some() {
            ctx.set_fill_style_str("#444");
            ctx.fill_rect(0.0, 0.0, doc.width, doc.height);
        }
        let erasing = if live { self.editor.erasing() } else { &[] };
        let drag = if live {
            self.editor.drag_offset()
        } else {
            None
        };
        let look = |item: Item| {
            let alpha = if erasing.contains(&item) { 0.25 } else { 1.0 };
            let shift = drag
                .filter(|(d, _, _)| *d == item)
                .map_or([0.0, 0.0], |(_, dx, dy)| [dx, dy]);
            (alpha, shift)
        };
        let (bw, bh) = (self.canvas.width(), self.canvas.height());
        let raster_start = dom::now_ms();
        let t = Transform {
            scale: dpr * v.zoom,
            offset: [dpr * v.offset[0], dpr * v.offset[1]],
        };
        let layer = &self.strokes_layer;
        if layer.width() != bw || layer.height() != bh {
            layer.set_width(bw);
            layer.set_height(bh);
            self.painter.invalidate(); // resizing cleared it
        }
        let _ = ctx.set_transform(1.0, 0.0, 0.0, 1.0, 0.0, 0.0);
        let zooming = dom::now_ms() < self.zoom_gesture_until;
        match self
            .painter
            .painted_at()
            .filter(|p| zooming && p.scale != t.scale)
        {
            Some(painted) => {
                // Mid-gesture: the last sharp strokes image, scaled from its view to this one.
                let k = t.scale / painted.scale;
                let _ = ctx.set_transform(
                    k,
                    0.0,
                    0.0,
                    k,
                    t.offset[0] - painted.offset[0] * k,
                    t.offset[1] - painted.offset[1] * k,
                );
                let _ = ctx.draw_image_with_html_canvas_element(layer, 0.0, 0.0);
                complete = false;
            }
            None => {
                let strokes: Vec<_> = doc
                    .strokes()
                    .iter()
                    .enumerate()
                    .map(|(i, s)| {
                        let (alpha, shift) = look(Item::Stroke(i));
                        (s, alpha, shift)
                    })
                    .collect();
                let repaint = self.painter.update(t, bw as usize, bh as usize, &strokes);
                let raster = &self.painter.raster;
                if repaint == Repaint::Full
                    && let Ok(img) = web_sys::ImageData::new_with_u8_clamped_array_and_sh(
                        wasm_bindgen::Clamped(&raster.rgba),
                        bw,
                        bh,
                    )
                {
                    // The whole buffer as it is, no copy; only the painted box is transferred,
                    // the rest cleared, so the layer stays an exact copy of the raster.
                    let [x, y, w, h] = raster.painted().unwrap_or([0, 0, bw, bh]).map(f64::from);
                    self.strokes_ctx
                        .clear_rect(0.0, 0.0, f64::from(bw), f64::from(bh));
                    self.strokes_ctx
                        .put_image_data_with_dirty_x_and_dirty_y_and_dirty_width_and_dirty_height(
                            &img, 0.0, 0.0, x, y, w, h,
                        )
                        .ok();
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
                        self.strokes_ctx
                            .put_image_data(&img, r[0] as f64, r[1] as f64)
                            .ok();
                    }
                }
                // Only the box anything was ever painted in holds strokes.
                if let Some([x, y, w, h]) = raster.painted() {
                    let [x, y, w, h] = [x, y, w, h].map(f64::from);
                    let _ = ctx
                        .draw_image_with_html_canvas_element_and_sw_and_sh_and_dx_and_dy_and_dw_and_dh(
                            layer, x, y, w, h, x, y, w, h,
                        );
                }
            }
        }
        self.last_raster_ms = dom::now_ms() - raster_start;
        view_transform(ctx, dpr, v);
        let editing = self.editor.text_prompt.as_ref().and_then(|p| p.index);
        let labels = doc
            .texts()
            .iter()
            .enumerate()
            .filter(|(i, _)| editing != Some(*i)) // the text field shows it
            .map(|(i, t)| {
                let (alpha, shift) = look(Item::Text(i));
                (t, alpha, shift)
            });
        draw::labels(ctx, labels);
        complete
    }

    /// Toolbar state, test hooks and the text field's position.
    fn sync_controls(&self) {
        let doc = &self.editor.doc;
        if let Some(b) = dom::by_id::<web_sys::HtmlButtonElement>("undo") {
            b.set_disabled(!doc.can_undo());
        }
        if let Some(b) = dom::by_id::<web_sys::HtmlButtonElement>("redo") {
            b.set_disabled(!doc.can_redo());
        }
        for tool in Tool::ALL {
            if let Some(b) = dom::by_id::<HtmlElement>(&format!("tool-{}", tool.name())) {
                dom::set_class(&b, "active", tool == self.editor.tool);
                let _ = b.set_attribute(
                    "aria-pressed",
                    if tool == self.editor.tool {
                        "true"
                    } else {
                        "false"
                    },
                );
            }
        }
        let c = &self.canvas;
        let _ = c.set_attribute("data-strokes", &doc.strokes().len().to_string());
        let _ = c.set_attribute("data-texts", &doc.texts().len().to_string());
        let _ = c.set_attribute("data-tool", self.editor.tool.name());
        let _ = c.set_attribute("data-zoom", &format!("{:.4}", self.view.zoom));
        let _ = c.set_attribute("data-frame-ms", &format!("{:.2}", self.last_frame_ms));
        let _ = c.set_attribute("data-raster-ms", &format!("{:.2}", self.last_raster_ms));
        let dirty = self.is_dirty();
        dom::set_text("editor-dirty", if dirty { "Unsaved changes" } else { "" });
        dom::set_hidden("editor-empty", self.image_id.is_some());
        let has = self.image_id.is_some();
        for id in ["save", "duplicate", "delete-instruction"] {
            if let Some(b) = dom::by_id::<web_sys::HtmlButtonElement>(id) {
                let needs_saved = id != "save";
                b.set_disabled(!has || (needs_saved && self.instruction_id.is_none()));
            }
        }
        if let Some(input) = dom::by_id::<HtmlInputElement>("text-input") {
            match &self.editor.text_prompt {
                Some(p) => {
                    let s = self.view.to_screen(p.at);
                    let size = p.size * self.view.zoom;
                    let style = input.style();
                    let _ = style.set_property("left", &format!("{}px", s[0]));
                    let _ = style.set_property("top", &format!("{}px", s[1] - size * 1.1));
                    let _ = style.set_property("font-size", &format!("{size}px"));
                    let _ = style.set_property("color", &p.color.to_string());
                    if input.hidden() {
                        input.set_value(&p.text);
                        input.set_hidden(false);
                        let _ = input.focus();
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

    /// Shows `doc` over the image `image_id`.
    fn load(&mut self, doc: Document, image_id: String, instruction: Option<(String, String)>) {
        let (id, title) = instruction.unzip();
        self.editor = Editor {
            tool: self.editor.tool,
            style: self.editor.style,
            ..Editor::new(doc)
        };
        self.instruction_id = id;
        self.saved_title = title.clone().unwrap_or_default();
        if let Some(input) = title_input() {
            input.set_value(&title.unwrap_or_else(|| "Untitled instruction".into()));
        }
        if self.instruction_id.is_none() {
            self.saved_title = String::new(); // a new instruction is unsaved until saved
        }
        self.image = None;
        self.image_id = Some(image_id.clone());
        self.fit_pending = true;
        self.loads += 1;
        spawn_local(async move {
            match http::image(&image_id).await {
                Ok(img) => {
                    with(|p| {
                        if p.image_id.as_deref() == Some(&image_id) {
                            p.image = Some(img);
                            p.request_draw();
                        }
                    });
                }
                Err(e) => dom::error(&format!("The image could not be loaded: {e}")),
            }
        });
        self.request_draw();
    }

    /// Marks a zoom gesture as under way (a wheel notch, a pinch move): until it rests, frames
    /// scale the last sharp strokes image instead of repainting every stroke.
    fn zoom_gesture(&mut self) {
        self.zoom_gesture_until = dom::now_ms() + ZOOM_RESTS_MS;
    }

    /// One frame after the zoom gesture rests, with the strokes repainted sharp.
    fn redraw_when_zoom_rests(&mut self) {
        if self.rest_timer {
            return;
        }
        self.rest_timer = true;
        let wait = (self.zoom_gesture_until - dom::now_ms()).max(0.0) + 1.0;
        dom::after_ms(wait, || {
            with(|p| {
                p.rest_timer = false;
                p.request_draw();
            });
        });
    }

    pub fn request_draw(&mut self) {
        if self.frame_pending {
            return;
        }
        self.frame_pending = true;
        dom::next_frame(|| {
            with(|p| {
                p.frame_pending = false;
                p.draw();
            });
        });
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

/// Runs `f` on the page, if it exists and is not already borrowed (re-entrant events are
/// dropped rather than panicking).
pub fn with<R>(f: impl FnOnce(&mut EditorPage) -> R) -> Option<R> {
    let page = page()?;
    let mut p = page.try_borrow_mut().ok()?;
    Some(f(&mut p))
}

/// Wires the page's elements once, at start-up.
pub fn init() -> Option<()> {
    let canvas: HtmlCanvasElement = dom::by_id("editor-canvas")?;
    let ctx = dom::context2d(&canvas)?;
    let layer: HtmlCanvasElement = dom::document()
        .create_element("canvas")
        .ok()?
        .dyn_into()
        .ok()?;
    let layer_ctx = dom::context2d(&layer)?;
    let strokes_layer: HtmlCanvasElement = dom::document()
        .create_element("canvas")
        .ok()?
        .dyn_into()
        .ok()?;
    let strokes_ctx = dom::context2d(&strokes_layer)?;
    let page = Rc::new(RefCell::new(EditorPage {
        editor: Editor::default(),
        view: Viewport::default(),
        canvas: canvas.clone(),
        ctx,
        image: None,
        image_id: None,
        instruction_id: None,
        saved_title: String::new(),
        panning: None,
        space: false,
        drawing_pointer: None,
        touches: Vec::new(),
        pinching: false,
        frame_pending: false,
        fit_pending: false,
        last_frame_ms: 0.0,
        last_raster_ms: 0.0,
        layer,
        layer_ctx,
        layer_key: None,
        painter: Painter::default(),
        upload: Vec::new(),
        zoom_gesture_until: 0.0,
        rest_timer: false,
        strokes_layer,
        strokes_ctx,
        loads: 0,
    }));
    PAGE.with(|p| *p.borrow_mut() = Some(page));

    dom::on(&canvas, "pointerdown", |e: PointerEvent| {
        with(|p| {
            if p.image_id.is_none() {
                return;
            }
            e.prevent_default();
            if let Some(t) = e
                .target()
                .and_then(|t| t.dyn_into::<web_sys::Element>().ok())
            {
                let _ = t.set_pointer_capture(e.pointer_id());
            }
            // The canvas takes keyboard focus so shortcuts work after drawing.
            let _ = p.canvas.focus();
            if e.pointer_type() == "touch" {
                if p.touches.len() < 2 {
                    p.touches.push((e.pointer_id(), screen_point(&e)));
                }
                if p.touches.len() == 2 {
                    // A second finger means zoom and pan: the first one's stroke is dropped,
                    // never added to the document or the undo history.
                    if p.drawing_pointer.take().is_some() {
                        p.editor.cancel_gesture();
                    }
                    p.pinching = true;
                    p.request_draw();
                }
                if p.pinching {
                    return;
                }
            }
            if e.button() == 1 || p.space {
                p.panning = Some((
                    e.pointer_id(),
                    [f64::from(e.client_x()), f64::from(e.client_y())],
                ));
                return;
            }
            if e.button() != 0 || p.drawing_pointer.is_some() {
                return;
            }
            if p.editor.text_prompt.is_some() {
                commit_text_field(p);
            }
            p.drawing_pointer = Some(e.pointer_id());
            let (pt, tol) = (p.image_point(&e), p.tolerance());
            p.editor.pointer_down(pt, tol, e.shift_key());
            p.request_draw();
        });
    });
    dom::on(&canvas, "pointermove", |e: PointerEvent| {
        with(|p| {
            if let Some(k) = p.touches.iter().position(|(id, _)| *id == e.pointer_id()) {
                let before = p.touches.iter().map(|t| t.1).collect::<Vec<_>>();
                p.touches[k].1 = screen_point(&e);
                if p.pinching {
                    if let ([a0, b0], [(_, a1), (_, b1)]) =
                        (before.as_slice(), p.touches.as_slice())
                    {
                        p.view.pinch([*a0, *b0], [*a1, *b1]);
                        p.zoom_gesture();
                        p.fit_pending = false;
                        p.request_draw();
                    }
                    return;
                }
            }
            if let Some((id, last)) = p.panning
                && id == e.pointer_id()
            {
                let now = [f64::from(e.client_x()), f64::from(e.client_y())];
                p.view.pan(now[0] - last[0], now[1] - last[1]);
                p.fit_pending = false;
                p.panning = Some((id, now));
                p.request_draw();
                return;
            }
            if p.drawing_pointer == Some(e.pointer_id()) {
                let (tol, shift) = (p.tolerance(), e.shift_key());
                // Coalesced events keep fast pen strokes smooth.
                let events = e.get_coalesced_events();
                if events.length() > 1 {
                    for ev in events.iter() {
                        if let Ok(ev) = ev.dyn_into::<PointerEvent>() {
                            let pt = p.image_point(&ev);
                            p.editor.pointer_move(pt, tol, shift);
                        }
                    }
                } else {
                    let pt = p.image_point(&e);
                    p.editor.pointer_move(pt, tol, shift);
                }
                p.request_draw();
            }
        });
    });
    let finish = |e: PointerEvent| {
        with(|p| {
            p.touches.retain(|(id, _)| *id != e.pointer_id());
            if p.touches.is_empty() {
                p.pinching = false;
            }
            if p.panning.is_some_and(|(id, _)| id == e.pointer_id()) {
                p.panning = None;
                return;
            }
            if p.drawing_pointer == Some(e.pointer_id()) {
                p.drawing_pointer = None;
                let (pt, tol) = (p.image_point(&e), p.tolerance());
                if e.type_() == "pointercancel" {
                    p.editor.cancel_gesture();
                } else {
                    p.editor.pointer_up(pt, tol, e.shift_key());
                }
                p.request_draw();
            }
        });
    };
    dom::on(&canvas, "pointerup", finish);
    dom::on(&canvas, "pointercancel", finish);
    dom::on(&canvas, "dblclick", |e: web_sys::MouseEvent| {
        with(|p| {
            let (pt, tol) = (p.image_point(&e), p.tolerance());
            if p.editor.double_click(pt, tol) {
                p.request_draw();
            }
        });
    });
    dom::on(&canvas, "wheel", |e: WheelEvent| {
        e.prevent_default();
        with(|p| {
            let factor = (-e.delta_y() * 0.0015).exp().clamp(0.5, 2.0);
            p.view
                .zoom_at([f64::from(e.offset_x()), f64::from(e.offset_y())], factor);
            p.zoom_gesture();
            p.fit_pending = false;
            p.request_draw();
        });
    });

    // Tools and style.
    for tool in Tool::ALL {
        dom::on_id(
            &format!("tool-{}", tool.name()),
            "click",
            move |_: web_sys::Event| {
                with(|p| {
                    p.editor.set_tool(tool);
                    p.request_draw();
                });
            },
        );
    }
    dom::on_id("color", "input", |e: web_sys::Event| {
        let value = e
            .target()
            .and_then(|t| t.dyn_into::<HtmlInputElement>().ok())
            .map(|i| i.value());
        if let Some(c) = value.as_deref().and_then(Color::parse) {
            with(|p| p.editor.style.color = c);
        }
    });
    dom::on_id("width", "input", |e: web_sys::Event| {
        let value = e
            .target()
            .and_then(|t| t.dyn_into::<HtmlInputElement>().ok())
            .and_then(|i| i.value().parse::<f64>().ok());
        if let Some(w) = value.filter(|w| w.is_finite() && *w > 0.0) {
            with(|p| {
                p.editor.style.width = w;
                // Labels grow with the pen so one control sets both.
                p.editor.style.text_size = 14.0 + 2.0 * w;
            });
            dom::set_text("width-value", &format!("{w}"));
        }
    });
    let command = |c: Command| {
        move |_: web_sys::Event| {
            with(|p| {
                if p.editor.command(c) {
                    p.request_draw();
                }
            });
        }
    };
    dom::on_id("undo", "click", command(Command::Undo));
    dom::on_id("redo", "click", command(Command::Redo));
    dom::on_id("zoom-in", "click", |_: web_sys::Event| zoom(1.25));
    dom::on_id("zoom-out", "click", |_: web_sys::Event| zoom(0.8));
    dom::on_id("zoom-fit", "click", |_: web_sys::Event| {
        with(|p| {
            p.fit_pending = true;
            p.request_draw();
        });
    });
    dom::on_id("help", "click", |_: web_sys::Event| show_help());
    dom::on_id("help-close", "click", |_: web_sys::Event| {
        if let Some(d) = dom::by_id::<HtmlDialogElement>("help-dialog") {
            d.close();
        }
    });

    // The text field for labels.
    dom::on_id("text-input", "keydown", |e: KeyboardEvent| {
        e.stop_propagation();
        match e.key().as_str() {
            "Enter" => {
                e.prevent_default();
                with(commit_text_field);
            }
            "Escape" => {
                e.prevent_default();
                with(|p| {
                    p.editor.cancel_text();
                    p.request_draw();
                });
            }
            _ => {}
        }
    });
    dom::on_id("text-input", "blur", |_: web_sys::Event| {
        with(commit_text_field);
    });

    // Keyboard shortcuts, while the editor page is shown and no field has focus.
    dom::on(&dom::document(), "keydown", |e: KeyboardEvent| {
        if !super::current_page_is("editor") || typing_in_a_field(&e) {
            return;
        }
        if e.key() == " " {
            with(|p| p.space = true);
            e.prevent_default();
            return;
        }
        let Some(c) = command_for_key(
            &e.key(),
            e.ctrl_key() || e.meta_key(),
            e.shift_key(),
            e.alt_key(),
        ) else {
            return;
        };
        e.prevent_default();
        if c == Command::Help {
            show_help();
            return;
        }
        with(|p| {
            if p.editor.command(c) {
                p.request_draw();
            }
        });
    });
    dom::on(&dom::document(), "keyup", |e: KeyboardEvent| {
        if e.key() == " " {
            with(|p| p.space = false);
        }
    });

    // Instruction management.
    dom::on_id("new-instruction", "click", |_: web_sys::Event| {
        open_image_dialog()
    });
    dom::on_id("editor-empty", "click", |_: web_sys::Event| {
        open_image_dialog()
    });
    dom::on_id("save", "click", |_: web_sys::Event| {
        spawn_local(save(false))
    });
    dom::on_id("duplicate", "click", |_: web_sys::Event| {
        spawn_local(save(true))
    });
    dom::on_id("delete-instruction", "click", |_: web_sys::Event| {
        spawn_local(delete_current())
    });
    dom::on_id("instruction-title", "input", |_: web_sys::Event| {
        with(|p| p.sync_controls());
    });
    dom::on_id("image-dialog-close", "click", |_: web_sys::Event| {
        if let Some(d) = dom::by_id::<HtmlDialogElement>("image-dialog") {
            d.close();
        }
    });
    dom::on_id("image-upload", "change", |e: web_sys::Event| {
        let file = e
            .target()
            .and_then(|t| t.dyn_into::<HtmlInputElement>().ok())
            .and_then(|i| i.files())
            .and_then(|f| f.get(0));
        if let Some(file) = file {
            spawn_local(upload_and_start(file));
        }
    });
    // Drag-and-drop an image onto the canvas (or the picker) to start an instruction.
    for id in ["editor-wrap", "image-dialog"] {
        dom::on_id(id, "dragover", |e: web_sys::DragEvent| {
            e.prevent_default();
        });
        dom::on_id(id, "drop", |e: web_sys::DragEvent| {
            e.prevent_default();
            let file = e
                .data_transfer()
                .and_then(|d| d.files())
                .and_then(|f| f.get(0));
            if let Some(file) = file {
                spawn_local(upload_and_start(file));
            }
        });
    }
    // The resize observer keeps the canvas sharp when the layout changes.
    let observer_cb = Closure::<dyn FnMut()>::new(|| {
        with(|p| p.request_draw());
    });
    if let Ok(observer) = web_sys::ResizeObserver::new(observer_cb.as_ref().unchecked_ref()) {
        observer.observe(&canvas);
        std::mem::forget(observer);
    }
    observer_cb.forget();
    Some(())
}

/// Where a pointer is on the canvas, in the screen coordinates of [`Viewport`].
fn screen_point(e: &web_sys::MouseEvent) -> [f64; 2] {
    [f64::from(e.offset_x()), f64::from(e.offset_y())]
}

fn typing_in_a_field(e: &KeyboardEvent) -> bool {
    e.target()
        .and_then(|t| t.dyn_into::<web_sys::Element>().ok())
        .is_some_and(|el| matches!(el.tag_name().as_str(), "INPUT" | "TEXTAREA" | "SELECT"))
}

fn commit_text_field(p: &mut EditorPage) {
    if p.editor.text_prompt.is_none() {
        return;
    }
    let text = dom::by_id::<HtmlInputElement>("text-input")
        .map(|i| i.value())
        .unwrap_or_default();
    p.editor.finish_text(&text);
    if let Some(i) = dom::by_id::<HtmlInputElement>("text-input") {
        i.set_hidden(true);
        i.set_value("");
    }
    let _ = p.canvas.focus();
    p.request_draw();
}

fn zoom(factor: f64) {
    with(|p| {
        let rect = p.canvas.get_bounding_client_rect();
        p.view
            .zoom_at([rect.width() / 2.0, rect.height() / 2.0], factor);
        p.fit_pending = false;
        p.request_draw();
    });
}

fn show_help() {
    if let Some(d) = dom::by_id::<HtmlDialogElement>("help-dialog")
        && !d.open()
    {
        let _ = d.show_modal();
    }
}

/// Shown when the page is entered: `#/editor` or `#/editor/{id}`.
pub fn show(id: Option<String>) {
    spawn_local(refresh_list());
    let current = with(|p| p.instruction_id.clone()).flatten();
    match id {
        Some(id) if current.as_deref() != Some(id.as_str()) => spawn_local(open(id)),
        _ => {
            with(|p| p.request_draw());
        }
    }
}

async fn open(id: String) {
    match http::get::<Instruction>(&format!("/api/instructions/{id}")).await {
        Ok(ins) => {
            let (w, h) = match http::image(&ins.image_id).await {
                Ok(img) => (img.natural_width(), img.natural_height()),
                Err(e) => {
                    dom::error(&format!("The instruction's image could not be loaded: {e}"));
                    return;
                }
            };
            let doc = Document::from_sketch(
                f64::from(w),
                f64::from(h),
                Sketch {
                    strokes: ins.strokes,
                    texts: ins.texts,
                },
            );
            with(|p| p.load(doc, ins.image_id, Some((ins.id, ins.title))));
            dom::status("", "info");
        }
        Err(e) => dom::error(&format!("The instruction could not be opened: {e}")),
    }
}

pub async fn refresh_list() {
    let Some(list) = dom::by_id::<HtmlElement>("instruction-list") else {
        return;
    };
    match http::get::<Page<Instruction>>("/api/instructions?limit=100").await {
        Ok(page) => {
            dom::clear(&list);
            if page.items.is_empty() {
                dom::append(&list, &dom::create("li", "muted", "No instructions yet."));
            }
            let current = with(|p| p.instruction_id.clone()).flatten();
            for ins in page.items {
                let li = dom::create("li", "", "");
                let a: HtmlElement = dom::create("a", "", &ins.title);
                let _ = a.set_attribute("href", &format!("#/editor/{}", ins.id));
                let _ = a.set_attribute("data-id", &ins.id);
                if current.as_deref() == Some(ins.id.as_str()) {
                    dom::set_class(&a, "current", true);
                }
                let meta = dom::create(
                    "span",
                    "muted small",
                    &format!("{} strokes · {} labels", ins.strokes.len(), ins.texts.len()),
                );
                dom::append(&li, &a);
                dom::append(&li, &meta);
                dom::append(&list, &li);
            }
        }
        Err(e) => dom::error(&format!("Instructions could not be listed: {e}")),
    }
}

fn plural(n: usize, word: &str) -> String {
    if n == 1 {
        format!("1 {word}")
    } else {
        format!("{n} {word}s")
    }
}

fn open_image_dialog() {
    if !confirm_discard() {
        return;
    }
    let Some(dialog) = dom::by_id::<HtmlDialogElement>("image-dialog") else {
        return;
    };
    let _ = dialog.show_modal();
    spawn_local(async {
        let Some(grid) = dom::by_id::<HtmlElement>("image-grid") else {
            return;
        };
        dom::clear(&grid);
        match http::get::<Page<Image>>("/api/images?limit=50").await {
            Ok(page) => {
                if page.items.is_empty() {
                    dom::append(
                        &grid,
                        &dom::create("p", "muted", "No stored images yet: upload one."),
                    );
                }
                for img in page.items {
                    let button = dom::create("button", "thumb", "");
                    let _ = button.set_attribute("type", "button");
                    let _ = button.set_attribute("data-image-id", &img.id);
                    let _ = button.set_attribute("title", &format!("{}×{}", img.width, img.height));
                    let caption =
                        dom::create("span", "small", &format!("{}×{}", img.width, img.height));
                    dom::append(&grid, &button);
                    let (id, w, h) = (img.id.clone(), img.width, img.height);
                    dom::on(&button, "click", move |_: web_sys::Event| {
                        start_new(id.clone(), w, h);
                    });
                    let b2 = button.clone();
                    spawn_local(async move {
                        if let Ok(el) = http::image(&img.id).await
                            && let Ok(copy) = el.clone_node()
                        {
                            let _ = b2.prepend_with_node_1(&copy);
                        }
                    });
                    dom::append(&button, &caption);
                }
            }
            Err(e) => dom::append(&grid, &dom::create("p", "error", &e.message)),
        }
    });
}

fn start_new(image_id: String, width: u32, height: u32) {
    if let Some(d) = dom::by_id::<HtmlDialogElement>("image-dialog") {
        d.close();
    }
    with(|p| {
        p.load(
            Document::new(f64::from(width), f64::from(height)),
            image_id,
            None,
        )
    });
    super::set_route_quietly("#/editor");
}

async fn upload_and_start(file: web_sys::File) {
    if !confirm_discard() {
        return;
    }
    dom::status("Uploading the image…", "info");
    match http::upload_image(&file).await {
        Ok(img) => {
            dom::status("Image uploaded. Draw on it, then save.", "ok");
            start_new(img.id, img.width, img.height);
        }
        Err(e) => dom::error(&format!("The image was not accepted: {e}")),
    }
}

/// Asks before throwing away unsaved work; true when there is none or the user agrees.
pub fn confirm_discard() -> bool {
    let dirty = with(|p| p.is_dirty()).unwrap_or(false);
    !dirty || dom::confirm("This instruction has unsaved changes. Discard them?")
}

async fn save(as_copy: bool) {
    let Some((body, id)) = with(|p| {
        let image_id = p.image_id.clone()?;
        let mut title = title_input().map(|t| t.value()).unwrap_or_default();
        if title.trim().is_empty() {
            title = "Untitled instruction".into();
        }
        if as_copy {
            title = format!("{title} (copy)");
        }
        Some((
            p.editor.doc.to_body(title.trim(), &image_id),
            p.instruction_id.clone(),
        ))
    })
    .flatten() else {
        return;
    };
    if as_copy && !confirm_discard() {
        return;
    }
    let result = match (&id, as_copy) {
        (Some(id), false) => {
            http::put::<Instruction, _>(&format!("/api/instructions/{id}"), &body).await
        }
        _ => http::post::<Instruction, _>("/api/instructions", &body).await,
    };
    match result {
        Ok(saved) => {
            with(|p| {
                p.editor.doc.mark_saved();
                p.saved_title = saved.title.clone();
                p.instruction_id = Some(saved.id.clone());
                if let Some(t) = title_input() {
                    t.set_value(&saved.title);
                }
                p.request_draw();
            });
            dom::status(
                &format!(
                    "Saved “{}” ({}, {}).",
                    saved.title,
                    plural(saved.strokes.len(), "stroke"),
                    plural(saved.texts.len(), "label")
                ),
                "ok",
            );
            super::set_route_quietly(&format!("#/editor/{}", saved.id));
            refresh_list().await;
        }
        Err(e) => dom::error(&format!("Not saved: {e}")),
    }
}

async fn delete_current() {
    let Some(id) = with(|p| p.instruction_id.clone()).flatten() else {
        return;
    };
    if !dom::confirm("Delete this instruction? This cannot be undone.") {
        return;
    }
    match http::call(
        "DELETE",
        &format!("/api/instructions/{id}"),
        http::Body::None,
    )
    .await
    {
        Ok(_) => {
            with(|p| {
                p.editor = Editor {
                    tool: p.editor.tool,
                    style: p.editor.style,
                    ..Editor::default()
                };
                p.image = None;
                p.image_id = None;
                p.instruction_id = None;
                p.request_draw();
            });
            dom::status("Instruction deleted.", "ok");
            super::set_route_quietly("#/editor");
            refresh_list().await;
        }
        Err(e) => dom::error(&format!("Not deleted: {e}")),
    }
}

/// Benchmark hook: loads `strokes` synthetic strokes and draws `frames` frames of `mode` (see
/// `bench_editor_frame`) through the editor's real draw path on its real canvas; returns the
/// mean frame time in ms.
pub fn bench(strokes: usize, frames: usize, mode: &str) -> f64 {
    use crossinstruct_core::domain::{Stroke, StrokeKind};
    const MODES: [&str; 6] = ["full", "drawing", "drag", "undo", "pan", "zoom"];
    if !MODES.contains(&mode) {
        dom::error(&format!(
            "bench_editor_frame: unknown mode {mode:?}; one of {}",
            MODES.join(", ")
        ));
        return f64::NAN;
    }
    with(|p| {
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
                    let _ = if f % 2 == 0 {
                        p.editor.doc.undo()
                    } else {
                        p.editor.doc.redo()
                    };
                }
                "pan" => p.view.pan(3.0, -2.0),
                "zoom" => {
                    p.zoom_gesture();
                    p.view.zoom_at([640.0, 400.0], 1.02);
                }
                // "full" (the modes are checked above): everything repainted, as after a zoom
                // comes to rest.
                _ => {
                    p.layer_key = None;
                    p.painter.invalidate();
                }
            }
            // Reading a pixel back forces the canvas to rasterise what was recorded, so the
            // time includes the painting, not only the recording of draw calls.
            let start = dom::now_ms();
            p.draw();
            let _ = p.ctx.get_image_data(0.0, 0.0, 1.0, 1.0);
            total += dom::now_ms() - start;
        }
        p.editor.cancel_gesture();
        total / frames.max(1) as f64
    })
    .unwrap_or(f64::NAN)
}

/// Canvas pixels from image pixels: the device-pixel ratio times the view's zoom and offset.
fn view_transform(ctx: &web_sys::CanvasRenderingContext2d, dpr: f64, v: Viewport) {
    let _ = ctx.set_transform(
        dpr * v.zoom,
        0.0,
        0.0,
        dpr * v.zoom,
        dpr * v.offset[0],
        dpr * v.offset[1],
    );
}
