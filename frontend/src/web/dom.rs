//! Small DOM helpers: typed lookups by id, event listeners that live as long as the page, element
//! construction, and the status line.

use wasm_bindgen::JsCast;
use wasm_bindgen::prelude::*;
use web_sys::{Document, Element, EventTarget, HtmlElement, Window};

pub fn window() -> Window {
    web_sys::window().expect_throw("no window")
}

pub fn document() -> Document {
    window().document().expect_throw("no document")
}

/// The element with `id`, as type `T` (None if missing or of another type).
pub fn by_id<T: JsCast>(id: &str) -> Option<T> {
    document().get_element_by_id(id)?.dyn_into::<T>().ok()
}

/// Adds a listener for the page's lifetime (the closure is deliberately leaked: the elements
/// of this single-page app are never removed).
pub fn on<E: JsCast + 'static>(target: &EventTarget, event: &str, f: impl FnMut(E) + 'static) {
    let mut f = f;
    let closure = Closure::<dyn FnMut(web_sys::Event)>::new(move |e: web_sys::Event| {
        if let Ok(e) = e.dyn_into::<E>() {
            f(e);
        }
    });
    let _ = target.add_event_listener_with_callback(event, closure.as_ref().unchecked_ref());
    closure.forget();
}

/// `on` for the element with `id`, if it exists.
pub fn on_id<E: JsCast + 'static>(id: &str, event: &str, f: impl FnMut(E) + 'static) {
    if let Some(el) = document().get_element_by_id(id) {
        on(&el, event, f);
    }
}

/// A new element with a class and text.
pub fn create(tag: &str, class: &str, text: &str) -> HtmlElement {
    let el: HtmlElement = document()
        .create_element(tag)
        .expect_throw("create_element")
        .unchecked_into();
    if !class.is_empty() {
        el.set_class_name(class);
    }
    if !text.is_empty() {
        el.set_text_content(Some(text));
    }
    el
}

pub fn append(parent: &Element, child: &Element) {
    let _ = parent.append_child(child);
}

pub fn clear(el: &Element) {
    el.set_inner_html("");
}

pub fn set_text(id: &str, text: &str) {
    if let Some(el) = document().get_element_by_id(id) {
        el.set_text_content(Some(text));
    }
}

pub fn set_hidden(id: &str, hidden: bool) {
    if let Some(el) = by_id::<HtmlElement>(id) {
        el.set_hidden(hidden);
    }
}

pub fn set_class(el: &Element, class: &str, on: bool) {
    let list = el.class_list();
    let _ = if on {
        list.add_1(class)
    } else {
        list.remove_1(class)
    };
}

/// Shows a message in the status line: `kind` is "info", "ok" or "error".
pub fn status(message: &str, kind: &str) {
    if let Some(el) = by_id::<HtmlElement>("status") {
        el.set_text_content(Some(message));
        el.set_class_name(&format!("status-{kind}"));
    }
}

pub fn error(message: &str) {
    status(message, "error");
}

/// Runs `f` on the next animation frame.
pub fn next_frame(f: impl FnOnce() + 'static) {
    let closure = Closure::once_into_js(f);
    let _ = window().request_animation_frame(closure.unchecked_ref());
}

/// Runs `f` once, `ms` milliseconds from now.
pub fn after_ms(ms: f64, f: impl FnOnce() + 'static) {
    let closure = Closure::once_into_js(f);
    let _ = window().set_timeout_with_callback_and_timeout_and_arguments_0(
        closure.unchecked_ref(),
        ms.ceil().clamp(0.0, f64::from(i32::MAX)) as i32,
    );
}

pub fn now_ms() -> f64 {
    window().performance().map(|p| p.now()).unwrap_or(0.0)
}

/// The current route, from the URL hash: `#/jobs/abc` → ["jobs", "abc"].
pub fn route() -> Vec<String> {
    let hash = window().location().hash().unwrap_or_default();
    hash.trim_start_matches('#')
        .split('/')
        .filter(|s| !s.is_empty())
        .map(|s| {
            js_sys::decode_uri_component(s)
                .map(String::from)
                .unwrap_or_else(|_| s.to_string())
        })
        .collect()
}

pub fn go(hash: &str) {
    window().location().set_hash(hash).unwrap_or_default();
}

pub fn confirm(message: &str) -> bool {
    window().confirm_with_message(message).unwrap_or(false)
}

/// Sizes a canvas's backing store to its CSS size times the device pixel ratio; returns the CSS
/// size and the ratio.
pub fn fit_canvas(canvas: &web_sys::HtmlCanvasElement) -> (f64, f64, f64) {
    let dpr = window().device_pixel_ratio().max(1.0);
    let rect = canvas.get_bounding_client_rect();
    let (w, h) = (rect.width().max(1.0), rect.height().max(1.0));
    let (bw, bh) = ((w * dpr).round() as u32, (h * dpr).round() as u32);
    if canvas.width() != bw || canvas.height() != bh {
        canvas.set_width(bw);
        canvas.set_height(bh);
    }
    (w, h, dpr)
}

pub fn context2d(canvas: &web_sys::HtmlCanvasElement) -> Option<web_sys::CanvasRenderingContext2d> {
    canvas.get_context("2d").ok()??.dyn_into().ok()
}
