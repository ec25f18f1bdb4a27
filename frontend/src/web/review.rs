//! The job page: live progress per stage (Server-Sent Events, or polling when a token is needed,
//! since `EventSource` cannot send headers), cancel, and — once the plan exists — its review:
//! a revision picker, every view with keypoints and 2D trajectory (draggable in edit mode), the
//! 3D view, one time slider for all of them, the transcript, the approve/reject form with the
//! review history of every revision, and the export links of the revision on screen.
//!
//! The decisions (what a pointer grabs, how pending edits show, which export is allowed) are
//! `crate::review`'s; this module reads the DOM, calls the API and draws.

use std::cell::RefCell;

use crossinstruct_core::camera::Camera;
use crossinstruct_core::plan::{Plan, Stage};
use wasm_bindgen::JsCast;
use wasm_bindgen::prelude::*;
use wasm_bindgen_futures::spawn_local;
use web_sys::{
    EventSource, HtmlCanvasElement, HtmlElement, HtmlImageElement, HtmlInputElement,
    HtmlSelectElement, HtmlTextAreaElement, MessageEvent, PointerEvent,
};

use super::scene3d::{View3d, view_color};
use super::{dom, http};
use crate::api::{
    Edit, Job, JobEvent, Page, Review, ReviewBody, Revision, RevisionBody, RevisionSummary, Scene,
    StageState, stage_states,
};
use crate::review::{
    Edits, ExportOptions, Fit, HIT_RADIUS_PX, Target, describe, edit_blocked, encode, export_links,
    gripper_edit, hit_test, newest_first, parse_samples, revision_label, steps, when,
};

const TRAJECTORY: &str = "#00e5ff";
const KEYPOINT: &str = "#ff1744";
const EDITED: &str = "#ffd54f";
const REVIEWER_KEY: &str = "crossinstruct.reviewer";
/// A pointer that moved less than this (CSS pixels) between press and release clicked; it did
/// not drag, so nothing changes.
const CLICK_SLOP_PX: f64 = 3.0;

/// A marker being dragged.
struct Drag {
    view: usize,
    target: Target,
    pointer: i32,
    /// Where the pointer went down (CSS pixels on the canvas).
    start: [f64; 2],
    /// Where the grabbed marker was then (image pixels).
    origin: [f64; 2],
    /// The edits before the drag: each move rebuilds from them, and a click restores them.
    before: Edits,
    moved: bool,
}

#[derive(Default)]
struct State {
    job_id: String,
    job: Option<Job>,
    scene: Option<Scene>,
    /// Revision `shown`'s plan.
    plan: Option<Plan>,
    /// Every revision, newest first.
    revisions: Vec<RevisionSummary>,
    /// The revision on screen.
    shown: Option<RevisionSummary>,
    reviews: Vec<Review>,
    images: Vec<Option<HtmlImageElement>>,
    /// Each view's image size in pixels (the space keypoints and trajectories live in).
    sizes: Vec<(f64, f64)>,
    step: usize,
    editing: bool,
    edits: Edits,
    drag: Option<Drag>,
    export: ExportOptions,
    samples_error: Option<String>,
    /// Whether the 3D view was framed for this job (switching revisions keeps the camera).
    framed: bool,
    events: Option<EventSource>,
    /// Bumped on every page entry, so a stale poll loop or load stops.
    generation: u32,
}

thread_local! {
    static STATE: RefCell<State> = RefCell::new(State::default());
    static VIEW3D: RefCell<Option<super::scene3d::Shared>> = const { RefCell::new(None) };
}

fn view3d() -> Option<super::scene3d::Shared> {
    VIEW3D.with(|v| v.borrow().clone())
}

fn input_value(id: &str) -> String {
    dom::by_id::<HtmlInputElement>(id)
        .map(|i| i.value())
        .unwrap_or_default()
}

pub fn init() {
    if let Some(v) = View3d::attach("plan-3d") {
        VIEW3D.with(|slot| *slot.borrow_mut() = Some(v));
    }
    dom::on_id("time-slider", "input", |e: web_sys::Event| {
        let t = e
            .target()
            .and_then(|t| t.dyn_into::<HtmlInputElement>().ok())
            .and_then(|i| i.value().parse::<usize>().ok())
            .unwrap_or(0);
        STATE.with(|s| s.borrow_mut().step = t);
        draw_plan();
    });
    dom::on_id("review-cancel", "click", |_: web_sys::Event| {
        spawn_local(cancel())
    });
    dom::on_id("review-form", "submit", |e: web_sys::Event| {
        e.prevent_default();
        spawn_local(submit_review());
    });
    if let Some(input) = dom::by_id::<HtmlInputElement>("reviewer")
        && let Some(name) = dom::window()
            .local_storage()
            .ok()
            .flatten()
            .and_then(|s| s.get_item(REVIEWER_KEY).ok().flatten())
    {
        input.set_value(&name);
    }
    init_revisions();
    init_editing();
    init_exports();
    let redraw = Closure::<dyn FnMut()>::new(draw_plan);
    if let (Ok(observer), Some(el)) = (
        web_sys::ResizeObserver::new(redraw.as_ref().unchecked_ref()),
        dom::by_id::<web_sys::Element>("plan-section"),
    ) {
        observer.observe(&el);
        std::mem::forget(observer);
    }
    redraw.forget();
}

/// Leaving the page: stop listening; unsaved edits go (the router asked first).
pub fn leave() {
    STATE.with(|s| {
        let mut s = s.borrow_mut();
        if let Some(es) = s.events.take() {
            es.close();
        }
        s.generation += 1;
        s.edits.clear();
        s.drag = None;
    });
}

/// Whether leaving would lose edits not saved as a revision.
pub fn has_pending_edits() -> bool {
    STATE.with(|s| !s.borrow().edits.is_empty())
}

/// Shows job `job_id`, at revision `revision` (default: the latest) once its plan exists.
pub fn show(job_id: String, revision: Option<u32>) {
    leave();
    let generation = STATE.with(|s| {
        let mut s = s.borrow_mut();
        let generation = s.generation;
        *s = State {
            job_id: job_id.clone(),
            generation,
            ..State::default()
        };
        generation
    });
    dom::set_hidden("plan-section", true);
    dom::set_text("review-title", &format!("Job {}", short(&job_id)));
    dom::set_text("review-error", "");
    dom::set_text("review-message", "");
    dom::set_text("review-form-message", "");
    dom::set_text("edit-message", "");
    dom::set_text("export-message", "");
    if let Some(h) = dom::by_id::<HtmlElement>("review-history") {
        dom::clear(&h);
    }
    if let Some(c) = dom::by_id::<HtmlInputElement>("export-anyway") {
        c.set_checked(false);
    }
    spawn_local(async move {
        match http::get::<Job>(&format!("/api/jobs/{}", encode(&job_id))).await {
            Ok(job) => {
                let finished = job.is_finished();
                show_job(&job);
                if finished {
                    finish(job, revision, generation).await;
                } else {
                    follow(job_id, generation);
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

fn short(id: &str) -> String {
    id.chars().take(8).collect()
}

fn current(generation: u32) -> bool {
    STATE.with(|s| s.borrow().generation == generation)
}

fn job_path(rest: &str) -> String {
    let id = STATE.with(|s| s.borrow().job_id.clone());
    format!("/api/jobs/{}{rest}", encode(&id))
}

/// Follows a running job: the SSE stream when possible, else polling.
fn follow(job_id: String, generation: u32) {
    if http::token().is_none()
        && let Ok(es) = EventSource::new(&format!("/api/jobs/{}/events", encode(&job_id)))
    {
        let on_event = Closure::<dyn FnMut(MessageEvent)>::new(move |e: MessageEvent| {
            let data = e.data().as_string().unwrap_or_default();
            let Ok(event) = serde_json::from_str::<JobEvent>(&data) else {
                return;
            };
            apply_event(&event, e.type_() == "status", generation);
        });
        for kind in ["status", "progress"] {
            let _ = es.add_event_listener_with_callback(kind, on_event.as_ref().unchecked_ref());
        }
        on_event.forget();
        // When the stream ends or breaks, the job's own state decides what to show.
        let id = job_id.clone();
        let on_error = Closure::<dyn FnMut()>::new(move || {
            let id = id.clone();
            STATE.with(|s| {
                if let Some(es) = s.borrow_mut().events.take() {
                    es.close();
                }
            });
            spawn_local(async move { poll(id, generation).await });
        });
        es.set_onerror(Some(on_error.as_ref().unchecked_ref()));
        on_error.forget();
        STATE.with(|s| s.borrow_mut().events = Some(es));
    } else {
        spawn_local(poll(job_id, generation));
    }
}

fn apply_event(event: &JobEvent, is_status: bool, generation: u32) {
    let job = STATE.with(|s| {
        let mut s = s.borrow_mut();
        let job = s.job.as_mut()?;
        if let Some(status) = &event.status {
            job.status = status.clone();
        }
        if event.stage.is_some() {
            job.stage = event.stage.clone();
        }
        if let Some(p) = event.progress {
            job.progress = p;
        }
        if event.message.is_some() {
            job.message = event.message.clone();
        }
        if is_status {
            job.error = event.error.clone();
        }
        Some(job.clone())
    });
    if let Some(job) = job {
        show_job(&job);
        if job.is_finished() {
            STATE.with(|s| {
                if let Some(es) = s.borrow_mut().events.take() {
                    es.close();
                }
            });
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
        sleep(700).await;
    }
}

async fn sleep(ms: i32) {
    let promise = js_sys::Promise::new(&mut |resolve, _| {
        let _ = dom::window().set_timeout_with_callback_and_timeout_and_arguments_0(&resolve, ms);
    });
    let _ = wasm_bindgen_futures::JsFuture::from(promise).await;
}

/// Shows the job's status, its stages and progress.
fn show_job(job: &Job) {
    STATE.with(|s| s.borrow_mut().job = Some(job.clone()));
    if let Some(badge) = dom::by_id::<HtmlElement>("review-status") {
        badge.set_text_content(Some(&job.status));
        badge.set_class_name(&format!("badge badge-{}", job.status));
    }
    let _ = dom::by_id::<HtmlElement>("page-review")
        .map(|p| p.set_attribute("data-status", &job.status));
    if let Some(b) = dom::by_id::<web_sys::HtmlButtonElement>("review-cancel") {
        b.set_hidden(job.is_finished());
    }
    let stages: Vec<&str> = Stage::for_mode(job.mode)
        .iter()
        .map(|s| s.as_str())
        .collect();
    let states = stage_states(&stages, &job.status, job.stage.as_deref());
    if let Some(list) = dom::by_id::<HtmlElement>("review-stages") {
        dom::clear(&list);
        for (name, state) in stages.iter().zip(states) {
            let (class, mark) = match state {
                StageState::Waiting => ("waiting", "○"),
                StageState::Running => ("running", "◐"),
                StageState::Done => ("done", "●"),
                StageState::Failed => ("failed", "✕"),
            };
            let li = dom::create(
                "li",
                &format!("stage stage-{class}"),
                &format!("{mark} {name}"),
            );
            let _ = li.set_attribute("data-stage", name);
            let _ = li.set_attribute("data-state", class);
            dom::append(&list, &li);
        }
    }
    if let Some(bar) = dom::by_id::<HtmlElement>("review-progress-bar") {
        let _ = bar.style().set_property(
            "width",
            &format!("{:.1}%", (job.progress * 100.0).clamp(0.0, 100.0)),
        );
    }
    dom::set_text("review-percent", &format!("{:.0}%", job.progress * 100.0));
    dom::set_text("review-message", job.message.as_deref().unwrap_or(""));
    let error = match (job.status.as_str(), &job.error) {
        ("failed", Some(e)) => format!("The job failed: {e}"),
        ("failed", None) => "The job failed.".into(),
        ("cancelled", _) => "The job was cancelled.".into(),
        ("queued" | "running", Some(e)) => {
            format!("The last attempt failed and will be retried: {e}")
        }
        _ => String::new(),
    };
    dom::set_text("review-error", &error);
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
async fn finish(job: Job, wanted: Option<u32>, generation: u32) {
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
    for v in &scene.views {
        images.push(http::image(&v.image_id).await.ok());
    }
    if !current(generation) {
        return;
    }
    let sizes = scene
        .views
        .iter()
        .zip(&images)
        .map(|(v, im)| match im {
            Some(im) if im.natural_width() > 0 => (
                f64::from(im.natural_width()),
                f64::from(im.natural_height()),
            ),
            _ => (f64::from(v.camera.width), f64::from(v.camera.height)),
        })
        .collect();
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
    build_views(&scene);
    STATE.with(|s| {
        let mut s = s.borrow_mut();
        s.scene = Some(scene);
        s.images = images;
        s.sizes = sizes;
    });
    if let Err(e) = load_revisions().await {
        dom::set_text(
            "review-error",
            &format!("The plan's revisions could not be loaded: {e}"),
        );
        return;
    }
    let latest = STATE.with(|s| s.borrow().revisions.first().map(|r| r.revision));
    let Some(n) = wanted.or(latest).or(job.revision) else {
        dom::set_text("review-error", "The server lists no revision of this plan.");
        return;
    };
    if let Err(e) = open_revision(n, generation).await {
        dom::set_text(
            "review-error",
            &format!("Revision {n} could not be loaded: {e}"),
        );
        return;
    }
    refresh_reviews().await;
}

/// Reads every revision of the job (newest first) and updates the one on screen's status.
async fn load_revisions() -> http::ApiResult<()> {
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
    newest_first(&mut all);
    STATE.with(|s| {
        let mut s = s.borrow_mut();
        if let Some(shown) = &s.shown
            && let Some(fresh) = all.iter().find(|r| r.revision == shown.revision)
        {
            s.shown = Some(fresh.clone());
        }
        s.revisions = all;
    });
    render_revision_bar();
    Ok(())
}

/// Loads revision `n` and shows it.
async fn open_revision(n: u32, generation: u32) -> http::ApiResult<()> {
    let revision: Revision = http::get(&job_path(&format!("/revisions/{n}"))).await?;
    if current(generation) {
        show_revision(revision);
    }
    Ok(())
}

/// Puts `revision` on screen: every view, the 3D view, tables, the review and export panels.
/// Pending edits belong to the revision they were made on, so they go.
fn show_revision(revision: Revision) {
    let Revision { summary, plan } = revision;
    STATE.with(|s| {
        let mut s = s.borrow_mut();
        if let Some(r) = s
            .revisions
            .iter_mut()
            .find(|r| r.revision == summary.revision)
        {
            *r = summary.clone();
        } else {
            s.revisions.push(summary.clone());
            newest_first(&mut s.revisions);
        }
        s.step = s.step.min(steps(&plan).saturating_sub(1));
        s.edits.clear();
        s.drag = None;
        if edit_blocked(&summary).is_some() {
            s.editing = false;
        }
        // "Export unapproved anyway" was said of the revision it was ticked on.
        s.export.allow_unapproved = false;
        s.shown = Some(summary);
        s.plan = Some(plan.clone());
    });
    if let Some(c) = dom::by_id::<HtmlInputElement>("export-anyway") {
        c.set_checked(false);
    }
    let framed = STATE.with(|s| std::mem::replace(&mut s.borrow_mut().framed, true));
    if let Some(v) = view3d()
        && let Ok(mut v) = v.try_borrow_mut()
    {
        v.content.waypoints = plan.waypoints.clone();
        v.content.keypoints = plan
            .keypoints
            .iter()
            .filter_map(|k| Some((k.label.clone(), k.position?)))
            .collect();
        v.content.step = Some(0);
        if !framed {
            v.frame();
        }
    }
    fill_keypoints(&plan);
    fill_transcript(&plan);
    let step = STATE.with(|s| s.borrow().step);
    if let Some(slider) = dom::by_id::<HtmlInputElement>("time-slider") {
        slider.set_max(&steps(&plan).saturating_sub(1).to_string());
        slider.set_value(&step.to_string());
    }
    for id in ["gripper-from", "gripper-to"] {
        if let Some(i) = dom::by_id::<HtmlInputElement>(id) {
            i.set_max(&steps(&plan).to_string());
        }
    }
    dom::set_text(
        "plan-summary",
        &format!(
            "{} steps · {} keypoints · reasoner {} · pointer {}",
            plan.horizon,
            plan.keypoints.len(),
            plan.backends.reasoner,
            plan.backends.pointer
        ),
    );
    dom::set_text("edit-message", "");
    dom::set_text("export-message", "");
    render_revision_bar();
    render_edit_panel();
    render_exports();
    render_history();
    dom::set_hidden("plan-section", false);
    draw_plan();
}

fn build_views(scene: &Scene) {
    let Some(grid) = dom::by_id::<HtmlElement>("plan-views") else {
        return;
    };
    dom::clear(&grid);
    for (i, v) in scene.views.iter().enumerate() {
        let figure = dom::create("figure", "plan-view", "");
        let canvas: HtmlCanvasElement = dom::create("canvas", "", "").unchecked_into();
        canvas.set_id(&format!("plan-view-{i}"));
        let _ = canvas.set_attribute("data-view", &i.to_string());
        let aspect = f64::from(v.camera.height) / f64::from(v.camera.width.max(1));
        let _ = canvas
            .style()
            .set_property("aspect-ratio", &format!("{} / {}", 1.0, aspect));
        let caption = dom::create("figcaption", "", &format!("View {}", i + 1));
        let _ = caption.style().set_property("border-color", view_color(i));
        dom::append(&figure, &canvas);
        dom::append(&figure, &caption);
        dom::append(&grid, &figure);
    }
}

fn draw_plan() {
    STATE.with(|s| {
        let s = s.borrow();
        let Some(plan) = &s.plan else {
            return;
        };
        let t = s.step;
        for (i, image) in s.images.iter().enumerate() {
            draw_view(&s, i, image.as_ref(), plan, t);
        }
        dom::set_text("time-label", &format!("step {} of {}", t + 1, steps(plan)));
        if let Some(wp) = plan.waypoints.get(t) {
            let sd = |k: usize| wp.cov[k][k].max(0.0).sqrt() * 100.0;
            let gripper = s.edits.gripper(plan, t).unwrap_or(wp.gripper);
            dom::set_text(
                "step-info",
                &format!(
                    "x {:.3} m, y {:.3} m, z {:.3} m · σ {:.1} / {:.1} / {:.1} cm · gripper {}",
                    wp.mean[0],
                    wp.mean[1],
                    wp.mean[2],
                    sd(0),
                    sd(1),
                    sd(2),
                    if gripper >= 0.5 { "closed" } else { "open" }
                ),
            );
        }
    });
    if let Some(v) = view3d()
        && let Ok(mut v) = v.try_borrow_mut()
    {
        // Pending gripper edits show in 3D at once; moved pixels wait for the server's lifting.
        STATE.with(|s| {
            let s = s.borrow();
            if let Some(plan) = &s.plan {
                v.content.step = Some(s.step);
                for (t, w) in v.content.waypoints.iter_mut().enumerate() {
                    if let Some(g) = s.edits.gripper(plan, t) {
                        w.gripper = g;
                    }
                }
            }
        });
        v.draw();
    }
}

/// The fit of view `i`'s image on its canvas as laid out now.
fn fit_of(s: &State, i: usize, canvas: &HtmlCanvasElement) -> Fit {
    let rect = canvas.get_bounding_client_rect();
    let (iw, ih) = s
        .sizes
        .get(i)
        .copied()
        .unwrap_or((rect.width(), rect.height()));
    Fit::new(rect.width(), rect.height(), iw, ih)
}

/// One view: image, 2D trajectory (step `t` ringed), keypoints with labels; pending edits where
/// they were dragged, the original spots as dashed rings; in edit mode every step as a dot.
fn draw_view(s: &State, i: usize, image: Option<&HtmlImageElement>, plan: &Plan, t: usize) {
    use std::f64::consts::TAU;
    let Some(canvas) = dom::by_id::<HtmlCanvasElement>(&format!("plan-view-{i}")) else {
        return;
    };
    let Some(ctx) = dom::context2d(&canvas) else {
        return;
    };
    let (w, h, dpr) = dom::fit_canvas(&canvas);
    let fit = fit_of(s, i, &canvas);
    let scale = fit.scale;
    let _ = ctx.set_transform(dpr, 0.0, 0.0, dpr, 0.0, 0.0);
    ctx.set_fill_style_str("#111");
    ctx.fill_rect(0.0, 0.0, w, h);
    let _ = ctx.set_transform(dpr * scale, 0.0, 0.0, dpr * scale, 0.0, 0.0);
    if let Some(im) = image {
        let _ = ctx.draw_image_with_html_image_element_and_dw_and_dh(
            im,
            0.0,
            0.0,
            fit.image_width,
            fit.image_height,
        );
    }
    let px = 1.0 / scale; // one screen pixel in image pixels
    let dragging = s.drag.as_ref().filter(|d| d.view == i).map(|d| d.target);
    let traj = s.edits.trajectory(plan, i);
    if let Some(first) = traj.first() {
        for (width, color) in [(5.0, "rgba(0,0,0,0.6)"), (3.0, TRAJECTORY)] {
            ctx.set_line_width(width * px);
            ctx.set_stroke_style_str(color);
            ctx.set_line_join("round");
            ctx.begin_path();
            ctx.move_to(first[0], first[1]);
            for p in &traj[1..] {
                ctx.line_to(p[0], p[1]);
            }
            ctx.stroke();
        }
        if s.editing {
            let moved = s.edits.moved_steps(i);
            for (step, p) in traj.iter().enumerate() {
                let edited = moved.contains(&step);
                let grabbed = dragging == Some(Target::Step(step));
                let r = if grabbed || edited { 4.5 } else { 2.5 };
                ctx.set_fill_style_str(if edited { EDITED } else { TRAJECTORY });
                ctx.set_stroke_style_str("#000000");
                ctx.set_line_width(1.0 * px);
                ctx.begin_path();
                let _ = ctx.arc(p[0], p[1], r * px, 0.0, TAU);
                ctx.fill();
                ctx.stroke();
            }
        }
        if let Some(p) = traj.get(t) {
            ctx.set_fill_style_str("#ffffff");
            ctx.begin_path();
            let _ = ctx.arc(p[0], p[1], 5.0 * px, 0.0, TAU);
            ctx.fill();
            ctx.set_stroke_style_str("#000000");
            ctx.set_line_width(1.5 * px);
            ctx.stroke();
        }
    }
    let mut keypoints = 0;
    ctx.set_font(&format!("600 {}px system-ui, sans-serif", 13.0 * px));
    for (k, kp) in plan.keypoints.iter().enumerate() {
        let Some([u, v]) = s.edits.keypoint_uv(plan, k, i) else {
            continue;
        };
        let moved = s.edits.moves_keypoint(k, i);
        if moved && let Some(Some(orig)) = kp.pixels.get(i) {
            // Where it was: a dashed ring, so the reviewer sees how far it moved.
            let _ = ctx.set_line_dash(&js_sys::Array::of2(
                &JsValue::from_f64(3.0 * px),
                &JsValue::from_f64(3.0 * px),
            ));
            ctx.set_stroke_style_str("#ffffff");
            ctx.set_line_width(1.5 * px);
            ctx.begin_path();
            let _ = ctx.arc(orig.uv[0], orig.uv[1], 6.0 * px, 0.0, TAU);
            ctx.stroke();
            let _ = ctx.set_line_dash(&js_sys::Array::new());
        }
        let grabbed = dragging == Some(Target::Keypoint(k));
        ctx.set_fill_style_str(KEYPOINT);
        ctx.set_stroke_style_str(if moved || grabbed { EDITED } else { "#ffffff" });
        ctx.set_line_width(2.0 * px);
        ctx.begin_path();
        let r = if grabbed { 8.0 } else { 6.0 };
        let _ = ctx.arc(u, v, r * px, 0.0, TAU);
        ctx.fill();
        ctx.stroke();
        let text = format!("{} {}", k + 1, kp.label);
        ctx.set_line_width(3.0 * px);
        ctx.set_stroke_style_str("rgba(0,0,0,0.8)");
        let _ = ctx.stroke_text(&text, u + 9.0 * px, v - 7.0 * px);
        ctx.set_fill_style_str("#ffffff");
        let _ = ctx.fill_text(&text, u + 9.0 * px, v - 7.0 * px);
        keypoints += 1;
    }
    let _ = canvas.set_attribute("data-keypoints", &keypoints.to_string());
    let _ = canvas.set_attribute("data-trajectory", &traj.len().to_string());
}

fn fill_keypoints(plan: &Plan) {
    let Some(body) = dom::by_id::<HtmlElement>("keypoint-rows") else {
        return;
    };
    dom::clear(&body);
    for (k, kp) in plan.keypoints.iter().enumerate() {
        let tr = dom::create("tr", "", "");
        dom::append(
            &tr,
            &dom::create("td", "", &format!("{} {}", k + 1, kp.label)),
        );
        let seen: Vec<String> = kp
            .pixels
            .iter()
            .enumerate()
            .map(|(v, p)| match p {
                Some(p) => format!(
                    "view {}: ({:.0}, {:.0}) {:.0}%",
                    v + 1,
                    p.uv[0],
                    p.uv[1],
                    p.confidence * 100.0
                ),
                None => format!("view {}: not visible", v + 1),
            })
            .collect();
        dom::append(&tr, &dom::create("td", "small", &seen.join(" · ")));
        let pos = kp
            .position
            .map(|p| format!("({:.3}, {:.3}, {:.3}) m", p[0], p[1], p[2]))
            .unwrap_or_else(|| "—".into());
        dom::append(&tr, &dom::create("td", "small", &pos));
        dom::append(&body, &tr);
    }
}

fn pretty(v: &serde_json::Value) -> String {
    serde_json::to_string_pretty(v).unwrap_or_default()
}

fn fill_transcript(plan: &Plan) {
    let Some(list) = dom::by_id::<HtmlElement>("transcript") else {
        return;
    };
    dom::clear(&list);
    if plan.transcript.is_empty() {
        dom::append(
            &list,
            &dom::create("p", "muted", "No backend calls were recorded."),
        );
    }
    for entry in &plan.transcript {
        let details = dom::create("details", "transcript-entry", "");
        let summary = dom::create(
            "summary",
            "",
            &format!(
                "{} · {} · {:.0} ms{}",
                entry.stage.as_str(),
                entry.backend,
                entry.duration_ms,
                if entry.cached { " · cached" } else { "" }
            ),
        );
        dom::append(&details, &summary);
        for (title, value) in [("Request", &entry.request), ("Response", &entry.response)] {
            dom::append(&details, &dom::create("h4", "", title));
            dom::append(&details, &dom::create("pre", "", &pretty(value)));
        }
        dom::append(&list, &details);
    }
}

// ---- Revisions ----

fn init_revisions() {
    dom::on_id("revision-select", "change", |_: web_sys::Event| {
        let Some(select) = dom::by_id::<HtmlSelectElement>("revision-select") else {
            return;
        };
        let (shown, pending, generation) = STATE.with(|s| {
            let s = s.borrow();
            (
                s.shown.as_ref().map(|r| r.revision),
                s.edits.len(),
                s.generation,
            )
        });
        let Ok(n) = select.value().parse::<u32>() else {
            return;
        };
        if Some(n) == shown {
            return;
        }
        if pending > 0
            && !dom::confirm(&format!(
                "Discard your {pending} unsaved edit(s) and show revision {n}?"
            ))
        {
            if let Some(r) = shown {
                select.set_value(&r.to_string());
            }
            return;
        }
        spawn_local(async move {
            match open_revision(n, generation).await {
                Ok(()) => set_revision_route(n),
                Err(e) => dom::error(&format!("Revision {n} could not be loaded: {e}")),
            }
        });
    });
}

fn set_revision_route(n: u32) {
    let id = STATE.with(|s| s.borrow().job_id.clone());
    super::set_route_quietly(&format!("#/jobs/{}/revisions/{n}", encode(&id)));
}

/// The picker, the status badge of the revision on screen, and whether it can be edited.
fn render_revision_bar() {
    let (revisions, shown, editing) = STATE.with(|s| {
        let s = s.borrow();
        (s.revisions.clone(), s.shown.clone(), s.editing)
    });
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
        let _ = badge.set_attribute("data-status", &r.status);
        let _ = badge.set_attribute("data-revision", &r.revision.to_string());
    }
    let mut note = Vec::new();
    if let Some(a) = r.author.as_deref().filter(|a| !a.is_empty()) {
        note.push(format!("by {a}"));
    }
    if !r.created_at.is_empty() {
        note.push(when(&r.created_at));
    }
    if !r.edits.is_empty() {
        let edits: Vec<String> = r.edits.iter().map(|e| describe(e, None)).collect();
        note.push(format!("edits: {}", edits.join("; ")));
    }
    if let Some(c) = r.comment.as_deref().filter(|c| !c.is_empty()) {
        note.push(format!("“{c}”"));
    }
    dom::set_text("revision-note", &note.join(" · "));
    dom::set_text(
        "review-target",
        &format!("Your decision applies to revision {}.", r.revision),
    );
    let blocked = edit_blocked(&r);
    if let Some(b) = dom::by_id::<web_sys::HtmlButtonElement>("edit-toggle") {
        b.set_disabled(blocked.is_some());
        b.set_text_content(Some(if editing { "Stop editing" } else { "Edit" }));
        let _ = b.set_attribute("aria-pressed", if editing { "true" } else { "false" });
    }
    dom::set_text("edit-reason", blocked.as_deref().unwrap_or(""));
    dom::set_hidden("edit-reason", blocked.is_none());
}

// ---- Editing ----

fn init_editing() {
    dom::on_id("edit-toggle", "click", |_: web_sys::Event| {
        let (editing, pending) = STATE.with(|s| {
            let s = s.borrow();
            (s.editing, s.edits.len())
        });
        if editing
            && pending > 0
            && !dom::confirm(&format!(
                "Stop editing and discard {pending} unsaved edit(s)?"
            ))
        {
            return;
        }
        STATE.with(|s| {
            let mut s = s.borrow_mut();
            let blocked = s.shown.as_ref().and_then(edit_blocked).is_some();
            s.editing = !editing && !blocked;
            s.edits.clear();
            s.drag = None;
        });
        dom::set_text("edit-message", "");
        render_revision_bar();
        render_edit_panel();
        draw_plan();
    });
    dom::on_id("edit-discard", "click", |_: web_sys::Event| {
        STATE.with(|s| s.borrow_mut().edits.clear());
        dom::set_text("edit-message", "");
        render_edit_panel();
        draw_plan();
    });
    dom::on_id("edit-save", "click", |_: web_sys::Event| {
        spawn_local(save_revision())
    });
    dom::on_id("edit-list", "click", |e: web_sys::Event| {
        let index = e
            .target()
            .and_then(|t| t.dyn_into::<web_sys::Element>().ok())
            .and_then(|el| el.get_attribute("data-remove"))
            .and_then(|i| i.parse::<usize>().ok());
        if let Some(i) = index {
            STATE.with(|s| s.borrow_mut().edits.remove(i));
            render_edit_panel();
            draw_plan();
        }
    });
    dom::on_id("gripper-form", "submit", |e: web_sys::Event| {
        e.prevent_default();
        let closed = dom::by_id::<HtmlSelectElement>("gripper-state")
            .map(|s| s.value() == "closed")
            .unwrap_or(true);
        let (from, to) = (input_value("gripper-from"), input_value("gripper-to"));
        let result = STATE.with(|s| {
            let mut s = s.borrow_mut();
            let n = s.plan.as_ref().map(steps).unwrap_or(0);
            let edit = gripper_edit(&from, &to, closed, n)?;
            s.edits.push(edit)
        });
        match result {
            Ok(()) => dom::set_text("edit-message", ""),
            Err(message) => dom::set_text("edit-message", &message),
        }
        render_edit_panel();
        draw_plan();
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

/// The canvas an event is on, its view index, and the pointer's spot on it (CSS pixels).
fn canvas_at(e: &PointerEvent) -> Option<(HtmlCanvasElement, usize, [f64; 2])> {
    let canvas: HtmlCanvasElement = e.target()?.dyn_into().ok()?;
    let view = canvas.get_attribute("data-view")?.parse().ok()?;
    let rect = canvas.get_bounding_client_rect();
    let at = [
        f64::from(e.client_x()) - rect.left(),
        f64::from(e.client_y()) - rect.top(),
    ];
    Some((canvas, view, at))
}

/// The marker of `view` under `at` (CSS pixels), where markers are drawn now.
fn grab(s: &State, view: usize, canvas: &HtmlCanvasElement, at: [f64; 2]) -> Option<Target> {
    let plan = s.plan.as_ref()?;
    let fit = fit_of(s, view, canvas);
    hit_test(
        &s.edits.keypoints_in(plan, view),
        &s.edits.trajectory(plan, view),
        fit.to_image(at),
        fit.image_radius(HIT_RADIUS_PX),
    )
}

/// The edit that puts `target` of `view` at image pixel `uv`.
fn edit_for(target: Target, view: usize, uv: [f64; 2]) -> Edit {
    match target {
        Target::Keypoint(keypoint) => Edit::Keypoint { keypoint, view, uv },
        Target::Step(step) => Edit::TrajectoryPoint {
            view,
            step,
            uv,
            spread: input_value("edit-spread").trim().parse().unwrap_or(0),
        },
    }
}

fn pointer_down(e: PointerEvent) {
    if e.button() != 0 {
        return;
    }
    let Some((canvas, view, at)) = canvas_at(&e) else {
        return;
    };
    let refused = STATE.with(|s| {
        let mut s = s.borrow_mut();
        if !s.editing || s.drag.is_some() {
            return None;
        }
        let target = grab(&s, view, &canvas, at)?;
        let plan = s.plan.as_ref()?;
        let origin = match target {
            Target::Keypoint(k) => s.edits.keypoint_uv(plan, k, view)?,
            Target::Step(t) => *s.edits.trajectory(plan, view).get(t)?,
        };
        // Would the drag's edit fit? (Checked now, not mid-drag.)
        let mut probe = s.edits.clone();
        if let Err(message) = probe.push(edit_for(target, view, [0.0, 0.0])) {
            return Some(message);
        }
        s.drag = Some(Drag {
            view,
            target,
            pointer: e.pointer_id(),
            start: at,
            origin,
            before: s.edits.clone(),
            moved: false,
        });
        None
    });
    if let Some(message) = refused {
        dom::set_text("edit-message", &message);
        return;
    }
    if STATE.with(|s| s.borrow().drag.is_some()) {
        e.prevent_default();
        let _ = canvas.set_pointer_capture(e.pointer_id());
        dom::set_class(&canvas, "dragging", true);
        draw_plan();
    }
}

fn pointer_move(e: PointerEvent) {
    let Some((canvas, view, at)) = canvas_at(&e) else {
        return;
    };
    let changed = STATE.with(|s| {
        let mut s = s.borrow_mut();
        if !s.editing {
            return false;
        }
        let Some(drag) = s.drag.as_ref().filter(|d| d.pointer == e.pointer_id()) else {
            // Hovering: show what a press would grab.
            let over = grab(&s, view, &canvas, at).is_some();
            dom::set_class(&canvas, "grab", over);
            return false;
        };
        let (target, drag_view, origin, start) = (drag.target, drag.view, drag.origin, drag.start);
        let moved =
            drag.moved || (at[0] - drag.start[0]).hypot(at[1] - drag.start[1]) >= CLICK_SLOP_PX;
        if !moved || drag_view != view {
            return false;
        }
        let fit = fit_of(&s, view, &canvas);
        let uv = fit.dragged(origin, start, at);
        let mut edits = drag.before.clone();
        // Fits: checked when the drag began.
        let _ = edits.push(edit_for(target, view, uv));
        s.edits = edits;
        if let Some(d) = s.drag.as_mut() {
            d.moved = true;
        }
        true
    });
    if changed {
        draw_plan();
    }
}

fn pointer_up(e: PointerEvent, cancelled: bool) {
    let ended = STATE.with(|s| {
        let mut s = s.borrow_mut();
        let drag = s.drag.take_if(|d| d.pointer == e.pointer_id())?;
        if cancelled || !drag.moved {
            s.edits = drag.before;
        }
        Some(())
    });
    if ended.is_some() {
        if let Some((canvas, _, _)) = canvas_at(&e) {
            dom::set_class(&canvas, "dragging", false);
        }
        render_edit_panel();
        draw_plan();
    }
}

/// The edit panel: shown in edit mode, with the pending edits and what can be saved.
fn render_edit_panel() {
    let (editing, edits, plan) = STATE.with(|s| {
        let s = s.borrow();
        (s.editing, s.edits.clone(), s.plan.clone())
    });
    dom::set_hidden("edit-panel", !editing);
    if let Some(views) = dom::by_id::<HtmlElement>("plan-views") {
        let _ = if editing {
            views.set_attribute("data-editing", "true")
        } else {
            views.remove_attribute("data-editing")
        };
    }
    if let Some(list) = dom::by_id::<HtmlElement>("edit-list") {
        dom::clear(&list);
        if edits.is_empty() {
            dom::append(&list, &dom::create("li", "muted none-yet", "No edits yet."));
        }
        for (i, edit) in edits.list().iter().enumerate() {
            let li = dom::create("li", "", &describe(edit, plan.as_ref()));
            let remove = dom::create("button", "", "×");
            let _ = remove.set_attribute("type", "button");
            let _ = remove.set_attribute("data-remove", &i.to_string());
            let _ = remove.set_attribute("aria-label", "Remove this edit");
            let _ = remove.set_attribute("title", "Remove this edit");
            dom::append(&li, &remove);
            dom::append(&list, &li);
        }
        let _ = list.set_attribute("data-count", &edits.len().to_string());
    }
    if let Some(b) = dom::by_id::<web_sys::HtmlButtonElement>("edit-save") {
        b.set_disabled(edits.is_empty());
    }
    if let Some(b) = dom::by_id::<web_sys::HtmlButtonElement>("edit-discard") {
        b.set_disabled(edits.is_empty());
    }
}

fn reviewer_name() -> Option<String> {
    let name = input_value("reviewer").trim().to_string();
    if name.is_empty() {
        if let Some(i) = dom::by_id::<HtmlInputElement>("reviewer") {
            let _ = i.focus();
        }
        return None;
    }
    if let Some(storage) = dom::window().local_storage().ok().flatten() {
        let _ = storage.set_item(REVIEWER_KEY, &name);
    }
    Some(name)
}

async fn save_revision() {
    let Some(author) = reviewer_name() else {
        dom::set_text(
            "edit-message",
            "Enter your name as the reviewer first: it is recorded as the revision's author.",
        );
        return;
    };
    let (parent, edits, generation) = STATE.with(|s| {
        let s = s.borrow();
        (
            s.shown.as_ref().map(|r| r.revision),
            s.edits.list().to_vec(),
            s.generation,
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
            show_revision(revision);
            set_revision_route(n);
            // The list also gets any revision someone else saved meanwhile.
            if let Err(e) = load_revisions().await {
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
                let _ = load_revisions().await;
                render_exports();
            }
            render_edit_panel();
        }
    }
}

// ---- Reviews ----

async fn submit_review() {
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
    let (revision, pending) = STATE.with(|s| {
        let s = s.borrow();
        (s.shown.as_ref().map(|r| r.revision), s.edits.len())
    });
    let Some(revision) = revision else {
        dom::set_text("review-form-message", "No revision is on screen yet.");
        return;
    };
    // An approved revision cannot be edited, so unsaved edits of it would be stranded.
    if decision == "approve"
        && pending > 0
        && !dom::confirm(&format!(
            "Approve revision {revision} without your {pending} unsaved edit(s)? They will be \
             discarded; save them as a new revision to keep them."
        ))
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
            if let Err(e) = load_revisions().await {
                dom::error(&format!("The revision list could not be refreshed: {e}"));
            }
            // Approval ends editing of this revision.
            STATE.with(|s| {
                let mut s = s.borrow_mut();
                if s.shown.as_ref().and_then(edit_blocked).is_some() {
                    s.editing = false;
                    s.edits.clear();
                    s.drag = None;
                }
            });
            render_revision_bar();
            render_edit_panel();
            render_exports();
            draw_plan();
            refresh_reviews().await;
        }
        Err(e) => dom::set_text("review-form-message", &format!("Not recorded: {e}")),
    }
}

/// Reads the whole review history (every revision, newest first) and shows it.
async fn refresh_reviews() {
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
    STATE.with(|s| s.borrow_mut().reviews = crate::review::history(all));
    render_history();
}

fn render_history() {
    let Some(list) = dom::by_id::<HtmlElement>("review-history") else {
        return;
    };
    let (reviews, shown) = STATE.with(|s| {
        let s = s.borrow();
        (s.reviews.clone(), s.shown.as_ref().map(|r| r.revision))
    });
    dom::clear(&list);
    if reviews.is_empty() {
        dom::append(&list, &dom::create("li", "muted", "Not reviewed yet."));
    }
    for r in &reviews {
        let on_screen = r.revision.is_some() && r.revision == shown;
        let class = format!(
            "review review-{}{}",
            r.decision,
            if on_screen { " on-screen" } else { "" }
        );
        let li = dom::create("li", &class, "");
        let word = match r.decision.as_str() {
            "approve" => "Approved",
            "reject" => "Rejected",
            other => other,
        };
        dom::append(&li, &dom::create("strong", "", word));
        if let Some(n) = r.revision {
            let rev = dom::create("span", "review-revision", &format!(" revision {n}"));
            dom::append(&li, &rev);
            let _ = li.set_attribute("data-revision", &n.to_string());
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
        let _ = li.set_attribute("data-decision", &r.decision);
        dom::append(&list, &li);
    }
    let _ = list.set_attribute("data-count", &reviews.len().to_string());
}

// ---- Exports ----

fn init_exports() {
    dom::on_id("export-anyway", "change", |e: web_sys::Event| {
        let on = e
            .target()
            .and_then(|t| t.dyn_into::<HtmlInputElement>().ok())
            .is_some_and(|i| i.checked());
        STATE.with(|s| s.borrow_mut().export.allow_unapproved = on);
        render_exports();
    });
    dom::on_id("export-correlated", "change", |e: web_sys::Event| {
        let on = e
            .target()
            .and_then(|t| t.dyn_into::<HtmlInputElement>().ok())
            .is_some_and(|i| i.checked());
        STATE.with(|s| s.borrow_mut().export.correlated = on);
        render_exports();
    });
    dom::on_id("export-samples", "input", |_: web_sys::Event| {
        let parsed = parse_samples(&input_value("export-samples"));
        STATE.with(|s| {
            let mut s = s.borrow_mut();
            match parsed {
                Ok(n) => {
                    s.export.samples = n;
                    s.samples_error = None;
                }
                Err(e) => s.samples_error = Some(e),
            }
        });
        render_exports();
    });
    dom::on_id("export-links", "click", |e: web_sys::Event| {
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
    });
}

/// One link per format for the revision on screen; robot-facing ones wait for approval unless
/// the reviewer ticks "export unapproved anyway".
fn render_exports() {
    let (job_id, shown, options, samples_error) = STATE.with(|s| {
        let s = s.borrow();
        (
            s.job_id.clone(),
            s.shown.clone(),
            s.export,
            s.samples_error.clone(),
        )
    });
    let (Some(list), Some(r)) = (dom::by_id::<HtmlElement>("export-links"), shown) else {
        return;
    };
    let approved = r.is_approved();
    dom::set_text(
        "export-note",
        &if approved {
            format!(
                "Revision {} is approved: every format is available.",
                r.revision
            )
        } else {
            format!(
                "Revision {} is not approved: CSV, ROS 2 and RLBench, which go to a robot, \
                 wait for approval.",
                r.revision
            )
        },
    );
    dom::set_hidden("export-anyway-label", approved);
    dom::clear(&list);
    for link in export_links(&job_id, r.revision, approved, options) {
        let li = dom::create("li", "", "");
        let a: web_sys::HtmlAnchorElement = dom::create("a", "", link.label).unchecked_into();
        a.set_id(&format!("export-{}", link.key));
        let _ = a.set_attribute("download", "");
        let _ = a.set_attribute("data-href", &link.href);
        let _ = a.set_attribute(
            "data-file",
            &format!("{}-r{}-{}", short(&job_id), r.revision, link.key),
        );
        let why_not = if !link.enabled {
            Some("approve this revision first".to_string())
        } else if link.key == "npz" {
            samples_error.clone()
        } else {
            None
        };
        match &why_not {
            None => {
                a.set_href(&link.href);
                let _ = a.remove_attribute("aria-disabled");
            }
            Some(_) => {
                // No href: a disabled link must not download by any route (keyboard, middle
                // click, "save link as").
                let _ = a.set_attribute("aria-disabled", "true");
            }
        }
        dom::append(&li, &a);
        if let Some(note) = why_not {
            dom::append(&li, &dom::create("span", "export-note", &note));
        } else if link.robot_facing && !approved {
            dom::append(&li, &dom::create("span", "export-note", "not approved"));
        }
        dom::append(&list, &li);
    }
}
