//! The browser layer (wasm32 only): start-up, the hash router between pages, and the pages
//! themselves: [`editor`] (`#/editor/{id}`), [`scenes`] (`#/scenes`), [`jobs`] (`#/jobs`) and
//! [`job`] (`#/jobs/{id}`, the `page-review` section). Each page module wires its elements of
//! `static/index.html` once and draws the pure models of the crate's other modules; [`dom`],
//! [`http`] and [`draw`] are the helpers they share.

mod dom;
mod draw;
mod editor;
mod http;
mod job;
mod jobs;
mod scene3d;
mod scenes;

use std::cell::{Cell, RefCell};

use wasm_bindgen::JsCast;
use wasm_bindgen::prelude::*;

thread_local! {
    static CURRENT: RefCell<Vec<String>> = const { RefCell::new(Vec::new()) };
    /// Set while the app itself rewrites the hash, so the change is not treated as navigation.
    static QUIET: Cell<bool> = const { Cell::new(false) };
}

const PAGES: [&str; 4] = ["editor", "scenes", "jobs", "review"];

#[wasm_bindgen(start)]
pub fn start() {
    if editor::init().is_none() {
        dom::error("The editor could not start: this page has no drawing canvas for it.");
    }
    jobs::init();
    job::init();
    scenes::init();
    wire_shell();
    route();
}

fn wire_shell() {
    let window = dom::window();
    dom::on(&window, "hashchange", |_: web_sys::Event| {
        if QUIET.with(|q| q.replace(false)) {
            return;
        }
        route();
    });
    dom::on(&window, "beforeunload", |e: web_sys::BeforeUnloadEvent| {
        if editor::with(|p| p.is_dirty()).unwrap_or(false) || job::has_pending_edits() {
            e.prevent_default();
            e.set_return_value("unsaved");
        }
    });
    dom::on_id("token-form", "submit", |e: web_sys::Event| {
        e.prevent_default();
        if let Some(input) = dom::by_id::<web_sys::HtmlInputElement>("token-input") {
            if let Err(message) = http::set_token(&input.value()) {
                // The dialog stays open: reloading the page's data would only ask again.
                dom::error(&message);
                return;
            }
            input.set_value("");
        }
        if let Some(d) = dom::by_id::<web_sys::HtmlDialogElement>("token-dialog") {
            d.close();
        }
        CURRENT.with(|c| c.borrow_mut().clear());
        route();
    });
}

/// Changes the URL hash without reloading the page's data.
pub fn set_route_quietly(hash: &str) {
    let current = dom::window().location().hash().unwrap_or_default();
    if current != hash {
        QUIET.with(|q| q.set(true));
        dom::go(hash);
        CURRENT.with(|c| *c.borrow_mut() = dom::route());
    }
}

pub fn current_page_is(name: &str) -> bool {
    CURRENT.with(|c| {
        let c = c.borrow();
        let page = page_of(&c);
        page == name
    })
}

fn page_of(route: &[String]) -> &'static str {
    match route.first().map(String::as_str) {
        Some("scenes") => "scenes",
        Some("jobs") if route.len() > 1 => "review",
        Some("jobs") => "jobs",
        _ => "editor",
    }
}

fn route() {
    let next = dom::route();
    let previous = CURRENT.with(|c| c.borrow().clone());
    // Leaving the instruction being edited (to another page or another instruction) asks first.
    let leaving_editor = page_of(&previous) == "editor"
        && !previous.is_empty()
        && (page_of(&next) != "editor" || next.get(1) != previous.get(1));
    if leaving_editor && page_of(&next) == "editor" && !editor::confirm_discard() {
        let back = format!("#/{}", previous.join("/"));
        set_route_quietly(&back);
        return;
    }
    // So does leaving a plan with edits not saved as a revision (another page, job or revision).
    if page_of(&previous) == "review"
        && next != previous
        && job::has_pending_edits()
        && !dom::confirm("Discard your unsaved edits of this plan?")
    {
        let back = format!("#/{}", previous.join("/"));
        set_route_quietly(&back);
        return;
    }
    CURRENT.with(|c| *c.borrow_mut() = next.clone());
    let page = page_of(&next);
    for name in PAGES {
        dom::set_hidden(&format!("page-{name}"), name != page);
    }
    let nav = if page == "review" { "jobs" } else { page };
    if let Ok(links) = dom::document().query_selector_all("[data-nav]") {
        for i in 0..links.length() {
            if let Some(el) = links
                .item(i)
                .and_then(|n| n.dyn_into::<web_sys::Element>().ok())
            {
                let on = el.get_attribute("data-nav").as_deref() == Some(nav);
                dom::set_class(&el, "current", on);
            }
        }
    }
    if page != "review" {
        job::leave();
    }
    match page {
        "scenes" => scenes::show(),
        "jobs" => jobs::show(),
        "review" => job::show(
            next.get(1).cloned().unwrap_or_default(),
            crate::review::revision_in_route(&next),
        ),
        _ => editor::show(next.get(1).cloned()),
    }
}

/// Frame time of the editor with `strokes` strokes on screen, mean over `frames` frames (ms),
/// by `mode`: `full` (every stroke repainted, as when a zoom comes to rest), `drawing` (a pen
/// stroke drawn over them), `drag` (one moved), `undo` (undo and redo in turn), `pan` (by whole
/// pixels), `zoom` (frames of a wheel or pinch gesture). Called by the browser benchmark test.
#[wasm_bindgen]
pub fn bench_editor_frame(strokes: usize, frames: usize, mode: &str) -> f64 {
    editor::bench(strokes, frames, mode)
}
