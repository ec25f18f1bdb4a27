//! The instruction editor page (`#/editor/{id}`): forwards pointer, wheel and key events to the
//! pure [`Editor`](crate::document::Editor) ([`input`]), draws it ([`paint`]), and loads and
//! saves instructions through the API ([`persistence`]); [`bench`] times its frames for the
//! browser benchmark.
//!
//! [`EditorPage`] is the page's one object: the editor model, the view's zoom and pan, the
//! canvas and its offscreen layers, and the state of the gesture under way.

mod bench;
mod input;
mod paint;
mod persistence;

use std::cell::RefCell;
use std::rc::Rc;

use wasm_bindgen::JsCast;
use wasm_bindgen::prelude::*;
use wasm_bindgen_futures::spawn_local;
use web_sys::{CanvasRenderingContext2d, HtmlCanvasElement, HtmlImageElement, HtmlInputElement};

use super::dom;
use crate::document::{Editor, Viewport};
use crate::raster::Painter;

pub use bench::bench;
pub use persistence::confirm_discard;

/// Hit radius in screen pixels.
const HIT_PX: f64 = 6.0;

/// A zoom gesture rests when no wheel notch or pinch move came for this long (ms).
const ZOOM_RESTS_MS: f64 = 150.0;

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
    layer_key: Option<paint::LayerKey>,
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

pub type Shared = Rc<RefCell<EditorPage>>;

thread_local! {
    static PAGE: RefCell<Option<Shared>> = const { RefCell::new(None) };
}

pub fn page() -> Option<Shared> {
    PAGE.with(|p| p.borrow().clone())
}

/// Runs `f` on the page, if it exists and is not already borrowed (re-entrant events are
/// dropped rather than panicking).
pub fn with<R>(f: impl FnOnce(&mut EditorPage) -> R) -> Option<R> {
    let page = page()?;
    let mut p = page.try_borrow_mut().ok()?;
    Some(f(&mut p))
}

fn title_input() -> Option<HtmlInputElement> {
    dom::by_id("instruction-title")
}

impl EditorPage {
    /// The page over the canvas `canvas`, with nothing loaded; `None` when a canvas gives no 2D
    /// context.
    fn new(canvas: HtmlCanvasElement) -> Option<EditorPage> {
        let offscreen = || -> Option<(HtmlCanvasElement, CanvasRenderingContext2d)> {
            let c: HtmlCanvasElement = dom::document()
                .create_element("canvas")
                .ok()?
                .dyn_into()
                .ok()?;
            let ctx = dom::context2d(&c)?;
            Some((c, ctx))
        };
        let ctx = dom::context2d(&canvas)?;
        let (layer, layer_ctx) = offscreen()?;
        let (strokes_layer, strokes_ctx) = offscreen()?;
        Some(EditorPage {
            editor: Editor::default(),
            view: Viewport::default(),
            canvas,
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
        })
    }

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

/// Wires the page's elements once, at start-up; `None` when the page has no editor canvas (or
/// no 2D context for it).
pub fn init() -> Option<()> {
    let canvas: HtmlCanvasElement = dom::by_id("editor-canvas")?;
    let page = Rc::new(RefCell::new(EditorPage::new(canvas.clone())?));
    PAGE.with(|p| *p.borrow_mut() = Some(page));
    input::wire(&canvas);
    persistence::wire();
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

/// Shown when the page is entered: `#/editor` or `#/editor/{id}`.
pub fn show(id: Option<String>) {
    spawn_local(persistence::refresh_list());
    let current = with(|p| p.instruction_id.clone()).flatten();
    match id {
        Some(id) if current.as_deref() != Some(id.as_str()) => spawn_local(persistence::open(id)),
        _ => {
            with(|p| p.request_draw());
        }
    }
}
