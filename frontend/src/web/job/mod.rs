//! The job page (route `#/jobs/{id}`, the `page-review` section): live progress per stage
//! ([`progress`]), and once the plan exists its review: every view with keypoints and 2D
//! trajectory, the 3D view and one time slider for all of them ([`plan_view`]), the revision
//! picker ([`revisions`]), edit mode with its draggable markers ([`editing`]), the approve/reject
//! form with the history of every revision ([`reviews`]), the export links ([`exports`]) and the
//! refinement panel: runs in the simulator with their learning curves ([`refinement`]).
//!
//! The page's state and every decision about it live in the pure
//! [`JobPageModel`](crate::job_page::JobPageModel): these modules hold only DOM handles (the
//! loaded images, the event stream, the 3D view), turn what happens into
//! [`Event`](crate::job_page::Event)s, call the API and draw what the model holds.

mod editing;
mod exports;
mod plan_view;
mod progress;
mod refinement;
mod reviews;
mod revisions;

use std::cell::RefCell;

use wasm_bindgen_futures::spawn_local;
use web_sys::{EventSource, HtmlElement, HtmlImageElement, HtmlInputElement};

use super::scene3d::{Shared, View3d};
use super::{dom, http};
use crate::api::Job;
use crate::job_page::wording::short;
use crate::job_page::{Event, JobPageModel, Outcome};
use crate::review::encode;

/// The page: its model and the browser objects it needs besides the elements of index.html.
#[derive(Default)]
struct Page {
    model: JobPageModel,
    /// Each view's image, where it loaded.
    images: Vec<Option<HtmlImageElement>>,
    /// The job's event stream while it runs (when no token is needed).
    events: Option<EventSource>,
}

thread_local! {
    static PAGE: RefCell<Page> = RefCell::new(Page::default());
    static VIEW3D: RefCell<Option<Shared>> = const { RefCell::new(None) };
}

/// Applies `event` to the page's model.
fn apply(event: Event) -> Outcome {
    PAGE.with(|p| p.borrow_mut().model.apply(event))
}

/// Reads the page's model.
fn model<R>(f: impl FnOnce(&JobPageModel) -> R) -> R {
    PAGE.with(|p| f(&p.borrow().model))
}

/// Whether a load started at `generation` still belongs to the page on screen.
fn current(generation: u32) -> bool {
    model(|m| m.is_current(generation))
}

fn view3d() -> Option<Shared> {
    VIEW3D.with(|v| v.borrow().clone())
}

fn input_value(id: &str) -> String {
    dom::by_id::<HtmlInputElement>(id)
        .map(|i| i.value())
        .unwrap_or_default()
}

/// The API path of the job on screen, followed by `rest`.
fn job_path(rest: &str) -> String {
    model(|m| format!("/api/jobs/{}{rest}", encode(m.job_id())))
}

/// Closes the job's event stream, if it is open.
fn close_events() {
    PAGE.with(|p| {
        if let Some(es) = p.borrow_mut().events.take() {
            es.close();
        }
    });
}

/// Wires the page's elements once, at start-up.
pub fn init() {
    if let Some(v) = View3d::attach("plan-3d") {
        VIEW3D.with(|slot| *slot.borrow_mut() = Some(v));
    }
    plan_view::init();
    progress::init();
    reviews::init();
    revisions::init();
    editing::init();
    exports::init();
    refinement::init();
}

/// Leaving the page: stop listening; unsaved edits go (the router asked first).
pub fn leave() {
    close_events();
    apply(Event::Left);
}

/// Whether leaving would lose edits not saved as a revision.
pub fn has_pending_edits() -> bool {
    model(JobPageModel::has_pending_edits)
}

/// Shows job `job_id`, at revision `revision` (default: the latest) once its plan exists.
pub fn show(job_id: String, revision: Option<u32>) {
    leave();
    apply(Event::Opened {
        job_id: job_id.clone(),
    });
    PAGE.with(|p| p.borrow_mut().images.clear());
    let generation = model(JobPageModel::generation);
    dom::set_hidden("plan-section", true);
    dom::set_text("review-title", &format!("Job {}", short(&job_id)));
    for id in [
        "review-error",
        "review-message",
        "review-form-message",
        "edit-message",
        "export-message",
    ] {
        dom::set_text(id, "");
    }
    if let Some(h) = dom::by_id::<HtmlElement>("review-history") {
        dom::clear(&h);
    }
    if let Some(c) = dom::by_id::<HtmlInputElement>("export-anyway") {
        c.set_checked(false);
    }
    refinement::reset();
    spawn_local(async move {
        match http::get::<Job>(&format!("/api/jobs/{}", encode(&job_id))).await {
            Ok(job) => {
                let finished = job.is_finished();
                progress::show_job(&job);
                if finished {
                    progress::finish(job, revision, generation).await;
                } else {
                    progress::follow(job_id, generation);
                }
            }
            Err(e) => {
                dom::set_text(
                    "review-error",
                    &format!("This job could not be loaded: {e}"),
                );
            }
        }
    });
}
