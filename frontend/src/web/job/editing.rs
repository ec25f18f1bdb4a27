//! Edit mode: dragging a keypoint or trajectory step in any view, the gripper form, the panel of
//! pending edits, and saving them as a new revision.

use wasm_bindgen::JsCast;
use wasm_bindgen_futures::spawn_local;
use web_sys::{HtmlCanvasElement, HtmlElement, HtmlInputElement, HtmlSelectElement, PointerEvent};

use super::{apply, current, exports, input_value, job_path, model, plan_view, reviews, revisions};
use crate::api::{Revision, RevisionBody};
use crate::job_page::{Event, Outcome, Pointer};
use crate::review::{Fit, describe};
use crate::web::{dom, http};

pub(super) fn init() {
    dom::on_id("edit-toggle", "click", |_: web_sys::Event| {
        if let Some(question) = model(|m| m.confirm_stop_editing())
            && !dom::confirm(&question)
        {
            return;
        }
        apply(Event::EditingToggled);
        dom::set_text("edit-message", "");
        revisions::render_bar();
        render_panel();
        plan_view::draw_plan();
    });
    dom::on_id("edit-discard", "click", |_: web_sys::Event| {
        apply(Event::EditsDiscarded);
        dom::set_text("edit-message", "");
        render_panel();
        plan_view::draw_plan();
    });
    dom::on_id(
        "edit-save",
        "click",
        |_: web_sys::Event| spawn_local(save()),
    );
    dom::on_id("edit-list", "click", |e: web_sys::Event| {
        let index = e
            .target()
            .and_then(|t| t.dyn_into::<web_sys::Element>().ok())
            .and_then(|el| el.get_attribute("data-remove"))
            .and_then(|i| i.parse::<usize>().ok());
        if let Some(i) = index {
            apply(Event::EditRemoved(i));
            render_panel();
            plan_view::draw_plan();
        }
    });
    dom::on_id("gripper-form", "submit", |e: web_sys::Event| {
        e.prevent_default();
        let closed = dom::by_id::<HtmlSelectElement>("gripper-state")
            .map(|s| s.value() == "closed")
            .unwrap_or(true);
        let (from, to) = (input_value("gripper-from"), input_value("gripper-to"));
        match apply(Event::GripperSet { from, to, closed }) {
            Outcome::Refused(message) => dom::set_text("edit-message", &message),
            _ => dom::set_text("edit-message", ""),
        }
        render_panel();
        plan_view::draw_plan();
    });
    let Some(views) = dom::by_id::<HtmlElement>("plan-views") else {
        return;
    };
    // One set of listeners on the grid for every view's canvas (the canvases are rebuilt per
    // job); pointer capture keeps a drag's moves on its canvas, and they bubble here.
    dom::on(&views, "pointerdown", pointer_down);
    dom::on(&views, "pointermove", pointer_move);
    dom::on(&views, "pointerup", |e: PointerEvent| pointer_up(e, false));
    dom::on(&views, "pointercancel", |e: PointerEvent| {
        pointer_up(e, true)
    });
}

/// The canvas an event is on, its view index, the pointer's spot on it (CSS pixels) and the fit
/// of the view's image on it.
fn canvas_at(e: &PointerEvent) -> Option<(HtmlCanvasElement, usize, [f64; 2], Fit)> {
    let canvas: HtmlCanvasElement = e.target()?.dyn_into().ok()?;
    let view = canvas.get_attribute("data-view")?.parse().ok()?;
    let rect = canvas.get_bounding_client_rect();
    let at = [
        f64::from(e.client_x()) - rect.left(),
        f64::from(e.client_y()) - rect.top(),
    ];
    let fit = model(|m| m.fit(view, rect.width(), rect.height()));
    Some((canvas, view, at, fit))
}

/// How many steps on either side follow a moved trajectory step (the edit panel's field).
fn spread() -> usize {
    input_value("edit-spread").trim().parse().unwrap_or(0)
}

fn pointer_down(e: PointerEvent) {
    if e.button() != 0 {
        return;
    }
    let Some((canvas, view, at, fit)) = canvas_at(&e) else {
        return;
    };
    let pointer = e.pointer_id();
    let outcome = apply(Event::PointerDown(Pointer {
        view,
        id: pointer,
        at,
        fit,
        spread: spread(),
    }));
    if let Outcome::Refused(message) = outcome {
        dom::set_text("edit-message", &message);
        return;
    }
    if model(|m| m.drag().is_some()) {
        e.prevent_default();
        dom::capture_pointer(&canvas, pointer);
        dom::set_class(&canvas, "dragging", true);
        plan_view::draw_plan();
    }
}

fn pointer_move(e: PointerEvent) {
    let Some((canvas, view, at, fit)) = canvas_at(&e) else {
        return;
    };
    let outcome = apply(Event::PointerMoved(Pointer {
        view,
        id: e.pointer_id(),
        at,
        fit,
        spread: spread(),
    }));
    match outcome {
        Outcome::Hover(over) => dom::set_class(&canvas, "grab", over),
        Outcome::Changed => plan_view::draw_plan(),
        _ => {}
    }
}

fn pointer_up(e: PointerEvent, cancelled: bool) {
    let outcome = apply(Event::PointerUp {
        pointer: e.pointer_id(),
        cancelled,
    });
    if outcome == Outcome::Changed {
        if let Some((canvas, ..)) = canvas_at(&e) {
            dom::set_class(&canvas, "dragging", false);
        }
        render_panel();
        plan_view::draw_plan();
    }
}

/// The edit panel: shown in edit mode, with the pending edits and what can be saved.
pub(super) fn render_panel() {
    let (editing, edits, plan) = model(|m| (m.editing(), m.edits().clone(), m.plan().cloned()));
    dom::set_hidden("edit-panel", !editing);
    if let Some(views) = dom::by_id::<HtmlElement>("plan-views") {
        if editing {
            dom::set_attr(&views, "data-editing", "true");
        } else {
            dom::remove_attr(&views, "data-editing");
        }
    }
    if let Some(list) = dom::by_id::<HtmlElement>("edit-list") {
        dom::clear(&list);
        if edits.is_empty() {
            dom::append(&list, &dom::create("li", "muted none-yet", "No edits yet."));
        }
        for (i, edit) in edits.list().iter().enumerate() {
            let li = dom::create("li", "", &describe(edit, plan.as_ref()));
            let remove = dom::create("button", "", "×");
            dom::set_attr(&remove, "type", "button");
            dom::set_attr(&remove, "data-remove", &i.to_string());
            dom::set_attr(&remove, "aria-label", "Remove this edit");
            dom::set_attr(&remove, "title", "Remove this edit");
            dom::append(&li, &remove);
            dom::append(&list, &li);
        }
        dom::set_attr(&list, "data-count", &edits.len().to_string());
    }
    for id in ["edit-save", "edit-discard"] {
        if let Some(b) = dom::by_id::<web_sys::HtmlButtonElement>(id) {
            b.set_disabled(edits.is_empty());
        }
    }
}

async fn save() {
    let Some(author) = reviews::reviewer_name() else {
        dom::set_text(
            "edit-message",
            "Enter your name as the reviewer first: it is recorded as the revision's author.",
        );
        return;
    };
    let (parent, edits, generation) = model(|m| {
        (
            m.shown().map(|r| r.revision),
            m.edits().list().to_vec(),
            m.generation(),
        )
    });
    let Some(parent) = parent else {
        return;
    };
    if edits.is_empty() {
        dom::set_text(
            "edit-message",
            "Drag a marker or add a gripper change first.",
        );
        return;
    }
    let comment = input_value("edit-comment").trim().to_string();
    let body = RevisionBody {
        parent,
        author,
        comment: (!comment.is_empty()).then_some(comment),
        edits,
    };
    if let Some(b) = dom::by_id::<web_sys::HtmlButtonElement>("edit-save") {
        b.set_disabled(true);
    }
    dom::set_text("edit-message", "Saving…");
    match http::post::<Revision, _>(&job_path("/revisions"), &body).await {
        Ok(revision) => {
            if !current(generation) {
                return;
            }
            let n = revision.summary.revision;
            if let Some(c) = dom::by_id::<HtmlInputElement>("edit-comment") {
                c.set_value("");
            }
            revisions::show(revision);
            revisions::set_route(n);
            // The list also gets any revision someone else saved meanwhile.
            if let Err(e) = revisions::load().await {
                dom::error(&format!("The revision list could not be refreshed: {e}"));
            }
            dom::set_text(
                "edit-message",
                &format!("Saved as revision {n}: the server re-lifted what moved."),
            );
        }
        Err(e) => {
            dom::set_text("edit-message", &format!("Not saved: {e}"));
            // A conflict means the revision changed under us (someone approved it): show its
            // status as it is now. The edits stay listed, so nothing typed is lost.
            if e.status == 409 {
                if let Err(e) = revisions::load().await {
                    dom::error(&format!("The revision list could not be refreshed: {e}"));
                }
                exports::render();
            }
            render_panel();
        }
    }
}
