//! The plan's revisions: the picker (and the route `#/jobs/{id}/revisions/{n}` it keeps), reading
//! the list and one revision, and putting a revision on screen with its status badge, its note
//! and whether it can be edited.

use wasm_bindgen::JsCast;
use wasm_bindgen_futures::spawn_local;
use web_sys::{HtmlElement, HtmlInputElement, HtmlSelectElement};

use super::{apply, current, editing, exports, job_path, model, plan_view, reviews};
use crate::api::{Page, Revision, RevisionSummary};
use crate::job_page::wording::revision_note;
use crate::job_page::{Event, Outcome};
use crate::review::{edit_blocked, encode, revision_label};
use crate::web::{dom, http};

pub(super) fn init() {
    dom::on_id("revision-select", "change", |_: web_sys::Event| {
        let Some(select) = dom::by_id::<HtmlSelectElement>("revision-select") else {
            return;
        };
        let Ok(n) = select.value().parse::<u32>() else {
            return;
        };
        let (shown, question, generation) = model(|m| {
            (
                m.shown().map(|r| r.revision),
                m.confirm_switch(n),
                m.generation(),
            )
        });
        if Some(n) == shown {
            return;
        }
        if let Some(question) = question
            && !dom::confirm(&question)
        {
            if let Some(r) = shown {
                select.set_value(&r.to_string());
            }
            return;
        }
        spawn_local(async move {
            match open(n, generation).await {
                Ok(()) => set_route(n),
                Err(e) => dom::error(&format!("Revision {n} could not be loaded: {e}")),
            }
        });
    });
}

/// Keeps the revision on screen in the URL, without reloading the page.
pub(super) fn set_route(n: u32) {
    let id = model(|m| m.job_id().to_string());
    crate::web::set_route_quietly(&format!("#/jobs/{}/revisions/{n}", encode(&id)));
}

/// Reads every revision of the job (newest first) and updates the one on screen's status.
pub(super) async fn load() -> http::ApiResult<()> {
    let mut all: Vec<RevisionSummary> = Vec::new();
    let mut cursor: Option<String> = None;
    // The list is short (one entry per save); the cap only guards against a looping cursor.
    for _ in 0..50 {
        let path = match &cursor {
            None => job_path("/revisions"),
            Some(c) => job_path(&format!("/revisions?cursor={}", encode(c))),
        };
        let page: Page<RevisionSummary> = http::get(&path).await?;
        all.extend(page.items);
        cursor = page.next_cursor;
        if cursor.is_none() {
            break;
        }
    }
    apply(Event::RevisionsListed(all));
    render_bar();
    Ok(())
}

/// Loads revision `n` and shows it.
pub(super) async fn open(n: u32, generation: u32) -> http::ApiResult<()> {
    let revision: Revision = http::get(&job_path(&format!("/revisions/{n}"))).await?;
    if current(generation) {
        show(revision);
    }
    Ok(())
}

/// Puts `revision` on screen: every view, the 3D view, tables, the review and export panels.
/// Pending edits belong to the revision they were made on, so they go.
pub(super) fn show(revision: Revision) {
    let Outcome::Shown { frame_3d } = apply(Event::RevisionRead(revision)) else {
        return;
    };
    if let Some(c) = dom::by_id::<HtmlInputElement>("export-anyway") {
        c.set_checked(false);
    }
    model(|m| {
        if let Some(plan) = m.plan() {
            plan_view::fill_plan(plan, m.step(), frame_3d);
        }
    });
    dom::set_text("edit-message", "");
    dom::set_text("export-message", "");
    render_bar();
    editing::render_panel();
    exports::render();
    reviews::render_history();
    dom::set_hidden("plan-section", false);
    plan_view::draw_plan();
}

/// The picker, the status badge of the revision on screen, and whether it can be edited.
pub(super) fn render_bar() {
    let (revisions, shown, editing) =
        model(|m| (m.revisions().to_vec(), m.shown().cloned(), m.editing()));
    if let Some(select) = dom::by_id::<HtmlSelectElement>("revision-select") {
        dom::clear(&select);
        for r in &revisions {
            let option: web_sys::HtmlOptionElement =
                dom::create("option", "", &revision_label(r)).unchecked_into();
            option.set_value(&r.revision.to_string());
            dom::append(&select, &option);
        }
        if let Some(r) = &shown {
            select.set_value(&r.revision.to_string());
        }
    }
    let Some(r) = shown else {
        return;
    };
    if let Some(badge) = dom::by_id::<HtmlElement>("revision-status") {
        badge.set_text_content(Some(&r.status));
        badge.set_class_name(&format!("badge badge-{}", r.status));
        dom::set_attr(&badge, "data-status", &r.status);
        dom::set_attr(&badge, "data-revision", &r.revision.to_string());
    }
    dom::set_text("revision-note", &revision_note(&r));
    dom::set_text(
        "review-target",
        &format!("Your decision applies to revision {}.", r.revision),
    );
    let blocked = edit_blocked(&r);
    if let Some(b) = dom::by_id::<web_sys::HtmlButtonElement>("edit-toggle") {
        b.set_disabled(blocked.is_some());
        b.set_text_content(Some(if editing { "Stop editing" } else { "Edit" }));
        dom::set_attr(&b, "aria-pressed", if editing { "true" } else { "false" });
    }
    dom::set_text("edit-reason", blocked.as_deref().unwrap_or(""));
    dom::set_hidden("edit-reason", blocked.is_none());
}
