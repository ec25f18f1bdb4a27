//! Small DOM helpers: typed lookups by id, event listeners that live as long as the page, element
//! construction, timers, the browser's storage, and the status line.
//!
//! Where a DOM call can fail but the failure is nothing a user could see or act on, the helper
//! here drops it and its comment says why; every other failure is shown (see [`error`]).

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
    // `addEventListener` throws only when `target` is not an event target, which the type rules
    // out.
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
    // Throws only when `child` is an ancestor of `parent`; children here are built fresh.
    let _ = parent.append_child(child);
}

/// Puts `child` first in `parent` (a thumbnail's picture before its caption); throws only when
/// `child` is an ancestor of `parent`, and children here are copies made for it.
pub fn prepend(parent: &Element, child: &web_sys::Node) {
    let _ = parent.prepend_with_node_1(child);
}

/// Sets an attribute. `setAttribute` throws only for a name that is not an XML name, and every
/// name here is a literal that is one.
pub fn set_attr(el: &Element, name: &str, value: &str) {
    let _ = el.set_attribute(name, value);
}

/// Removes an attribute (see [`set_attr`]: the names are literals, so it cannot throw).
pub fn remove_attr(el: &Element, name: &str) {
    let _ = el.remove_attribute(name);
}

/// Sets one CSS property inline. Throws only on a read-only declaration block, and an element's
/// own `style` never is one.
pub fn set_style(el: &HtmlElement, property: &str, value: &str) {
    let _ = el.style().set_property(property, value);
}

/// Moves keyboard focus to `el`: a convenience (the user can click the field), so a browser
/// that refuses it is not worth a message.
pub fn focus(el: &HtmlElement) {
    let _ = el.focus();
}

/// Sends pointer `pointer`'s later events to `el` even when it leaves it. Throws only when the
/// pointer is no longer active (released already), when there is nothing left to capture.
pub fn capture_pointer(el: &Element, pointer: i32) {
    let _ = el.set_pointer_capture(pointer);
}

/// Opens a dialog of `index.html` as a modal. `showModal` throws only when the dialog is open
/// already (then it is on screen, as asked) or not in the document (ours always are).
pub fn open_modal(dialog: &web_sys::HtmlDialogElement) {
    let _ = dialog.show_modal();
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
    // `classList` throws only for an empty class or one with spaces; ours are literals.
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
    // Throws only when the callback is not a function, which `once_into_js` rules out.
    let _ = window().request_animation_frame(closure.unchecked_ref());
}

/// Runs `f` once, `ms` milliseconds from now.
pub fn after_ms(ms: f64, f: impl FnOnce() + 'static) {
    let closure = Closure::once_into_js(f);
    // As for `next_frame`: a function callback cannot be refused.
    let _ = window().set_timeout_with_callback_and_timeout_and_arguments_0(
        closure.unchecked_ref(),
        ms.ceil().clamp(0.0, f64::from(i32::MAX)) as i32,
    );
}

/// Waits `ms` milliseconds.
pub async fn sleep(ms: i32) {
    let promise = js_sys::Promise::new(&mut |resolve, _| {
        // Throws only when the callback is not a function, and `resolve` is one.
        let _ = window().set_timeout_with_callback_and_timeout_and_arguments_0(&resolve, ms);
    });
    // The promise only ever resolves.
    let _ = wasm_bindgen_futures::JsFuture::from(promise).await;
}

/// The value stored under `key` in the browser's local storage, if any (none when the browser
/// keeps no storage for the page).
pub fn recall(key: &str) -> Option<String> {
    window()
        .local_storage()
        .ok()
        .flatten()?
        .get_item(key)
        .ok()
        .flatten()
}

/// Keeps `value` under `key` for the next visit, where the browser allows it. For conveniences
/// only (a name to prefill): a browser that keeps nothing costs a retyped field, not a feature.
pub fn remember(key: &str, value: &str) {
    if let Some(storage) = window().local_storage().ok().flatten() {
        let _ = storage.set_item(key, value);
    }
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
