//! Reviews: the approve/reject form for the revision on screen (the reviewer's name is kept in
//! the browser for next time) and the review history of every revision.

use wasm_bindgen_futures::spawn_local;
use web_sys::{HtmlElement, HtmlInputElement, HtmlSelectElement, HtmlTextAreaElement};

use super::{apply, editing, exports, input_value, job_path, model, plan_view, revisions};
use crate::api::{Page, Review, ReviewBody};
use crate::job_page::Event;
use crate::job_page::wording::{decision_word, review_class};
use crate::review::{encode, when};
use crate::web::{dom, http};

const REVIEWER_KEY: &str = "crossinstruct.reviewer";

pub(super) fn init() {
    dom::on_id("review-form", "submit", |e: web_sys::Event| {
        e.prevent_default();
        spawn_local(submit());
    });
    if let Some(input) = dom::by_id::<HtmlInputElement>("reviewer")
        && let Some(name) = dom::recall(REVIEWER_KEY)
    {
        input.set_value(&name);
    }
}

/// The reviewer's name from the form (remembered for next time), or `None` (the field focused)
/// when it is empty.
pub(super) fn reviewer_name() -> Option<String> {
    let name = input_value("reviewer").trim().to_string();
    if name.is_empty() {
        if let Some(i) = dom::by_id::<HtmlInputElement>("reviewer") {
            dom::focus(&i);
        }
        return None;
    }
    dom::remember(REVIEWER_KEY, &name);
    Some(name)
}

async fn submit() {
    let decision = dom::by_id::<HtmlSelectElement>("decision")
        .map(|s| s.value())
        .unwrap_or_else(|| "approve".into());
    let comment = dom::by_id::<HtmlTextAreaElement>("comment")
        .map(|t| t.value().trim().to_string())
        .unwrap_or_default();
    let Some(reviewer) = reviewer_name() else {
        dom::set_text("review-form-message", "Enter your name as the reviewer.");
        return;
    };
    let Some(revision) = model(|m| m.shown().map(|r| r.revision)) else {
        dom::set_text("review-form-message", "No revision is on screen yet.");
        return;
    };
    // An approved revision cannot be edited, so unsaved edits of it would be stranded.
    if let Some(question) = model(|m| m.confirm_approve(&decision, revision))
        && !dom::confirm(&question)
    {
        return;
    }
    let body = ReviewBody {
        decision: decision.clone(),
        reviewer,
        comment: (!comment.is_empty()).then_some(comment),
        revision,
    };
    match http::post::<Review, _>(&job_path("/reviews"), &body).await {
        Ok(review) => {
            let done = if review.decision == "reject" || decision == "reject" {
                "Rejected"
            } else {
                "Approved"
            };
            dom::set_text(
                "review-form-message",
                &format!("{done} revision {revision}. The review is recorded."),
            );
            if let Some(c) = dom::by_id::<HtmlTextAreaElement>("comment") {
                c.set_value("");
            }
            if let Err(e) = revisions::load().await {
                dom::error(&format!("The revision list could not be refreshed: {e}"));
            }
            // Approval ends editing of this revision.
            apply(Event::ReviewRecorded);
            revisions::render_bar();
            editing::render_panel();
            exports::render();
            plan_view::draw_plan();
            refresh().await;
        }
        Err(e) => dom::set_text("review-form-message", &format!("Not recorded: {e}")),
    }
}

/// Reads the whole review history (every revision, newest first) and shows it.
pub(super) async fn refresh() {
    let mut all: Vec<Review> = Vec::new();
    let mut cursor: Option<String> = None;
    for _ in 0..50 {
        let path = match &cursor {
            None => job_path("/reviews?limit=100"),
            Some(c) => job_path(&format!("/reviews?limit=100&cursor={}", encode(c))),
        };
        match http::get::<Page<Review>>(&path).await {
            Ok(page) => {
                all.extend(page.items);
                cursor = page.next_cursor;
            }
            Err(e) => {
                if let Some(list) = dom::by_id::<HtmlElement>("review-history") {
                    dom::clear(&list);
                    dom::append(&list, &dom::create("li", "error", &e.message));
                }
                return;
            }
        }
        if cursor.is_none() {
            break;
        }
    }
    apply(Event::ReviewsListed(all));
    render_history();
}

pub(super) fn render_history() {
    let Some(list) = dom::by_id::<HtmlElement>("review-history") else {
        return;
    };
    let (reviews, shown) = model(|m| (m.reviews().to_vec(), m.shown().map(|r| r.revision)));
    dom::clear(&list);
    if reviews.is_empty() {
        dom::append(&list, &dom::create("li", "muted", "Not reviewed yet."));
    }
    for r in &reviews {
        let li = dom::create("li", &review_class(r, shown), "");
        dom::append(&li, &dom::create("strong", "", decision_word(&r.decision)));
        if let Some(n) = r.revision {
            let rev = dom::create("span", "review-revision", &format!(" revision {n}"));
            dom::append(&li, &rev);
            dom::set_attr(&li, "data-revision", &n.to_string());
        }
        dom::append(
            &li,
            &dom::create("span", "", &format!(" by {} · ", r.reviewer)),
        );
        dom::append(
            &li,
            &dom::create("span", "muted small", &when(&r.created_at)),
        );
        if let Some(c) = r.comment.as_deref().filter(|c| !c.is_empty()) {
            dom::append(&li, &dom::create("p", "", c));
        }
        dom::set_attr(&li, "data-decision", &r.decision);
        dom::append(&list, &li);
    }
    dom::set_attr(&list, "data-count", &reviews.len().to_string());
}
