//! The export panel: one download link per format for the revision on screen, its options (npz
//! samples, correlated, "export unapproved anyway"), and downloads that carry the token.

use wasm_bindgen::JsCast;
use wasm_bindgen_futures::spawn_local;
use web_sys::{HtmlElement, HtmlInputElement};

use super::{apply, input_value, model};
use crate::job_page::Event;
use crate::job_page::wording::export_note;
use crate::web::{dom, http};

pub(super) fn init() {
    dom::on_id("export-anyway", "change", |e: web_sys::Event| {
        apply(Event::ExportAnyway(checked(&e)));
        render();
    });
    dom::on_id("export-correlated", "change", |e: web_sys::Event| {
        apply(Event::ExportCorrelated(checked(&e)));
        render();
    });
    dom::on_id("export-samples", "input", |_: web_sys::Event| {
        apply(Event::ExportSamples(input_value("export-samples")));
        render();
    });
    dom::on_id("export-links", "click", on_link_click);
}

/// Whether the checkbox an event came from is ticked.
fn checked(e: &web_sys::Event) -> bool {
    e.target()
        .and_then(|t| t.dyn_into::<HtmlInputElement>().ok())
        .is_some_and(|i| i.checked())
}

fn on_link_click(e: web_sys::Event) {
    let Some(a) = e
        .target()
        .and_then(|t| t.dyn_into::<web_sys::Element>().ok())
        .and_then(|el| el.closest("a").ok().flatten())
    else {
        return;
    };
    if a.get_attribute("aria-disabled").as_deref() == Some("true") {
        e.prevent_default();
        return;
    }
    // A plain link cannot carry the bearer token; with one, fetch and save the bytes.
    if http::token().is_some()
        && let Some(href) = a.get_attribute("href")
    {
        e.prevent_default();
        let fallback = a
            .get_attribute("data-file")
            .unwrap_or_else(|| "export".into());
        spawn_local(async move {
            dom::set_text("export-message", "Downloading…");
            match http::download(&href, &fallback).await {
                Ok(name) => dom::set_text("export-message", &format!("Downloaded {name}.")),
                Err(e) => dom::set_text("export-message", &format!("Not exported: {e}")),
            }
        });
    }
}

/// One link per format for the revision on screen; robot-facing ones wait for approval unless
/// the reviewer ticks "export unapproved anyway".
pub(super) fn render() {
    let (Some(list), Some((shown, rows))) = (
        dom::by_id::<HtmlElement>("export-links"),
        model(|m| Some((m.shown()?.clone(), m.export_rows()))),
    ) else {
        return;
    };
    dom::set_text("export-note", &export_note(&shown));
    dom::set_hidden("export-anyway-label", shown.is_approved());
    dom::clear(&list);
    for row in rows {
        let li = dom::create("li", "", "");
        let a: web_sys::HtmlAnchorElement = dom::create("a", "", row.link.label).unchecked_into();
        a.set_id(&format!("export-{}", row.link.key));
        dom::set_attr(&a, "download", "");
        dom::set_attr(&a, "data-href", &row.link.href);
        dom::set_attr(&a, "data-file", &row.file);
        match &row.why_not {
            None => {
                a.set_href(&row.link.href);
                dom::remove_attr(&a, "aria-disabled");
            }
            Some(_) => {
                // No href: a disabled link must not download by any route (keyboard, middle
                // click, "save link as").
                dom::set_attr(&a, "aria-disabled", "true");
            }
        }
        dom::append(&li, &a);
        if let Some(note) = row.why_not.as_deref().or(row.note) {
            dom::append(&li, &dom::create("span", "export-note", note));
        }
        dom::append(&list, &li);
    }
}
