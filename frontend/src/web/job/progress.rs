//! The job's progress: followed live through its Server-Sent Events (or by polling when a token
//! is needed, since `EventSource` cannot send headers), drawn as a status badge, a stage list
//! and a progress bar; cancel; and, once the job succeeded, loading its plan: the scene and its
//! images, the revisions, the revision asked for and the review history.

use crossinstruct_core::camera::Camera;
use wasm_bindgen::JsCast;
use wasm_bindgen_futures::spawn_local;
use web_sys::{Element, EventSource, HtmlElement, MessageEvent};

use super::{PAGE, apply, current, job_path, model, plan_view, reviews, revisions, view3d};
use crate::api::{Job, JobEvent, Scene};
use crate::job_page::wording::{job_error, progress, stage_rows};
use crate::job_page::{Event, Outcome};
use crate::review::encode;
use crate::web::{dom, http};

pub(super) fn init() {
    dom::on_id("review-cancel", "click", |_: web_sys::Event| {
        spawn_local(cancel())
    });
}

/// Follows a running job: the SSE stream when possible, else polling.
pub(super) fn follow(job_id: String, generation: u32) {
    if http::token().is_none()
        && let Ok(es) = EventSource::new(&format!("/api/jobs/{}/events", encode(&job_id)))
    {
        for kind in ["status", "progress"] {
            dom::on(&es, kind, move |e: MessageEvent| {
                on_stream_event(&e, generation)
            });
        }
        // When the stream ends or breaks, the job's own state decides what to show.
        let on_error = wasm_bindgen::closure::Closure::<dyn FnMut()>::new(move || {
            let id = job_id.clone();
            super::close_events();
            spawn_local(async move { poll(id, generation).await });
        });
        es.set_onerror(Some(on_error.as_ref().unchecked_ref()));
        on_error.forget();
        PAGE.with(|p| p.borrow_mut().events = Some(es));
    } else {
        spawn_local(poll(job_id, generation));
    }
}

fn on_stream_event(e: &MessageEvent, generation: u32) {
    let data = e.data().as_string().unwrap_or_default();
    let Ok(event) = serde_json::from_str::<JobEvent>(&data) else {
        return;
    };
    let status = e.type_() == "status";
    if apply(Event::Progress { event, status }) == Outcome::Unchanged {
        return;
    }
    let Some(job) = model(|m| m.job().cloned()) else {
        return;
    };
    render_job(&job);
    if job.is_finished() {
        super::close_events();
        spawn_local(async move {
            // Re-read the job: the final record has the server's full wording.
            let job = http::get::<Job>(&format!("/api/jobs/{}", encode(&job.id)))
                .await
                .unwrap_or(job);
            show_job(&job);
            finish(job, None, generation).await;
        });
    }
}

async fn poll(job_id: String, generation: u32) {
    loop {
        if !current(generation) {
            return;
        }
        match http::get::<Job>(&format!("/api/jobs/{}", encode(&job_id))).await {
            Ok(job) => {
                show_job(&job);
                if job.is_finished() {
                    finish(job, None, generation).await;
                    return;
                }
            }
            Err(e) => dom::set_text("review-error", &e.message),
        }
        dom::sleep(700).await;
    }
}

/// Keeps `job` as the page's and shows its status, its stages and progress.
pub(super) fn show_job(job: &Job) {
    apply(Event::JobRead(job.clone()));
    render_job(job);
}

fn render_job(job: &Job) {
    if let Some(badge) = dom::by_id::<HtmlElement>("review-status") {
        badge.set_text_content(Some(&job.status));
        badge.set_class_name(&format!("badge badge-{}", job.status));
    }
    if let Some(page) = dom::by_id::<Element>("page-review") {
        dom::set_attr(&page, "data-status", &job.status);
    }
    if let Some(b) = dom::by_id::<web_sys::HtmlButtonElement>("review-cancel") {
        b.set_hidden(job.is_finished());
    }
    if let Some(list) = dom::by_id::<HtmlElement>("review-stages") {
        dom::clear(&list);
        for row in stage_rows(job) {
            let li = dom::create(
                "li",
                &format!("stage stage-{}", row.state),
                &format!("{} {}", row.mark, row.name),
            );
            dom::set_attr(&li, "data-stage", row.name);
            dom::set_attr(&li, "data-state", row.state);
            dom::append(&list, &li);
        }
    }
    let (width, percent) = progress(job);
    if let Some(bar) = dom::by_id::<HtmlElement>("review-progress-bar") {
        dom::set_style(&bar, "width", &width);
    }
    dom::set_text("review-percent", &percent);
    dom::set_text("review-message", job.message.as_deref().unwrap_or(""));
    dom::set_text("review-error", &job_error(job));
}

async fn cancel() {
    match http::call("POST", &job_path("/cancel"), http::Body::None).await {
        Ok(text) => {
            if let Ok(job) = serde_json::from_str::<Job>(&text) {
                show_job(&job);
            }
            dom::status("Cancellation requested.", "ok");
        }
        Err(e) => dom::error(&format!("Not cancelled: {e}")),
    }
}

/// A finished job: on success, load its scene and revisions and show revision `wanted` (or the
/// latest).
pub(super) async fn finish(job: Job, wanted: Option<u32>, generation: u32) {
    if job.status != "succeeded" {
        return;
    }
    let scene = match http::get::<Scene>(&format!("/api/scenes/{}", encode(&job.scene_id))).await {
        Ok(s) => s,
        Err(e) => {
            dom::set_text(
                "review-error",
                &format!("The plan's scene could not be loaded: {e}"),
            );
            return;
        }
    };
    let mut images = Vec::new();
    let mut missing = Vec::new();
    for (i, v) in scene.views.iter().enumerate() {
        match http::image(&v.image_id).await {
            Ok(image) => images.push(Some(image)),
            Err(e) => {
                missing.push(format!("View {}'s image could not be loaded: {e}", i + 1));
                images.push(None);
            }
        }
    }
    if !current(generation) {
        return;
    }
    // The view is still drawn (its markers over a dark canvas), so say why it is bare; on this
    // page's own error line, which leaving the page clears.
    if !missing.is_empty() {
        dom::set_text("review-error", &missing.join(" "));
    }
    let scene_name = scene.name.clone();
    show_scene(scene, images);
    if let Err(e) = revisions::load().await {
        dom::set_text(
            "review-error",
            &format!("The plan's revisions could not be loaded: {e}"),
        );
        return;
    }
    let latest = model(|m| m.latest_revision());
    let Some(n) = wanted.or(latest).or(job.revision) else {
        dom::set_text("review-error", "The server lists no revision of this plan.");
        return;
    };
    if let Err(e) = revisions::open(n, generation).await {
        dom::set_text(
            "review-error",
            &format!("Revision {n} could not be loaded: {e}"),
        );
        return;
    }
    reviews::refresh().await;
    super::refinement::load(&scene_name, generation).await;
}

/// The plan's scene: its cameras (and workspace) in the 3D view, a canvas per view, and each
/// view's image with its size.
fn show_scene(scene: Scene, images: Vec<Option<web_sys::HtmlImageElement>>) {
    let cameras: Vec<Camera> = scene
        .views
        .iter()
        .filter_map(|v| Camera::from_calibration(&v.camera).ok())
        .collect();
    if let Some(v) = view3d()
        && let Ok(mut v) = v.try_borrow_mut()
    {
        v.content.cameras = cameras;
        v.content.workspace = scene.workspace;
    }
    plan_view::build_views(&scene);
    let image_sizes = images
        .iter()
        .map(|im| {
            im.as_ref()
                .map(|im| (im.natural_width(), im.natural_height()))
        })
        .collect();
    apply(Event::SceneRead { scene, image_sizes });
    PAGE.with(|p| p.borrow_mut().images = images);
}
