//! The job page: live progress per stage (Server-Sent Events, or polling when a token is needed,
//! since `EventSource` cannot send headers), cancel, and — once the plan exists — its review:
//! every view with keypoints and 2D trajectory, the 3D view, one time slider for all of them,
//! the transcript, and the approve/reject form with the review history.

use std::cell::RefCell;

use crossinstruct_core::camera::Camera;
use crossinstruct_core::plan::{Plan, Stage};
use wasm_bindgen::JsCast;
use wasm_bindgen::prelude::*;
use wasm_bindgen_futures::spawn_local;
use web_sys::{
    EventSource, HtmlCanvasElement, HtmlElement, HtmlImageElement, HtmlInputElement,
    HtmlSelectElement, HtmlTextAreaElement, MessageEvent,
};

use super::scene3d::{View3d, view_color};
use super::{dom, http};
use crate::api::{Job, JobEvent, ReviewBody, Scene, StageState, parse_reviews, stage_states};

const TRAJECTORY: &str = "#00e5ff";
const KEYPOINT: &str = "#ff1744";
const REVIEWER_KEY: &str = "crossinstruct.reviewer";

#[derive(Default)]
struct State {
    job_id: String,
    job: Option<Job>,
    plan: Option<Plan>,
    images: Vec<Option<HtmlImageElement>>,
    step: usize,
    events: Option<EventSource>,
    /// Bumped on every page entry, so a stale poll loop stops.
    generation: u32,
}

thread_local! {
    static STATE: RefCell<State> = RefCell::new(State::default());
    static VIEW3D: RefCell<Option<super::scene3d::Shared>> = const { RefCell::new(None) };
}

fn view3d() -> Option<super::scene3d::Shared> {
    VIEW3D.with(|v| v.borrow().clone())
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

/// Leaving the page: stop listening.
pub fn leave() {
    STATE.with(|s| {
        let mut s = s.borrow_mut();
        if let Some(es) = s.events.take() {
            es.close();
        }
        s.generation += 1;
    });
}

pub fn show(job_id: String) {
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
    if let Some(h) = dom::by_id::<HtmlElement>("review-history") {
        dom::clear(&h);
    }
    spawn_local(async move {
        match http::get::<Job>(&format!("/api/jobs/{job_id}")).await {
            Ok(job) => {
                let finished = job.is_finished();
                show_job(&job);
                if finished {
                    finish(job).await;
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

/// Follows a running job: the SSE stream when possible, else polling.
fn follow(job_id: String, generation: u32) {
    if http::token().is_none()
        && let Ok(es) = EventSource::new(&format!("/api/jobs/{job_id}/events"))
    {
        let on_event = Closure::<dyn FnMut(MessageEvent)>::new(move |e: MessageEvent| {
            let data = e.data().as_string().unwrap_or_default();
            let Ok(event) = serde_json::from_str::<JobEvent>(&data) else {
                return;
            };
            apply_event(&event, e.type_() == "status");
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

fn apply_event(event: &JobEvent, is_status: bool) {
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
                let job = http::get::<Job>(&format!("/api/jobs/{}", job.id))
                    .await
                    .unwrap_or(job);
                show_job(&job);
                finish(job).await;
            });
        }
    }
}

async fn poll(job_id: String, generation: u32) {
    loop {
        if !current(generation) {
            return;
        }
        match http::get::<Job>(&format!("/api/jobs/{job_id}")).await {
            Ok(job) => {
                show_job(&job);
                if job.is_finished() {
                    finish(job).await;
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
    let id = STATE.with(|s| s.borrow().job_id.clone());
    match http::call("POST", &format!("/api/jobs/{id}/cancel"), http::Body::None).await {
        Ok(text) => {
            if let Ok(job) = serde_json::from_str::<Job>(&text) {
                show_job(&job);
            }
            dom::status("Cancellation requested.", "ok");
        }
        Err(e) => dom::error(&format!("Not cancelled: {e}")),
    }
}

/// A finished job: on success, fetch and draw its plan.
async fn finish(job: Job) {
    if job.status != "succeeded" {
        return;
    }
    let id = job.id.clone();
    let (plan, scene) = (
        http::get::<Plan>(&format!("/api/jobs/{id}/plan")).await,
        http::get::<Scene>(&format!("/api/scenes/{}", job.scene_id)).await,
    );
    let (plan, scene) = match (plan, scene) {
        (Ok(p), Ok(s)) => (p, s),
        (Err(e), _) | (_, Err(e)) => {
            dom::set_text(
                "review-error",
                &format!("The plan could not be loaded: {e}"),
            );
            return;
        }
    };
    let mut images = Vec::new();
    for v in &scene.views {
        images.push(http::image(&v.image_id).await.ok());
    }
    let cameras: Vec<Camera> = scene
        .views
        .iter()
        .filter_map(|v| Camera::from_calibration(&v.camera).ok())
        .collect();
    if let Some(v) = view3d()
        && let Ok(mut v) = v.try_borrow_mut()
    {
        v.content = super::scene3d::Content {
            cameras,
            workspace: scene.workspace,
            waypoints: plan.waypoints.clone(),
            keypoints: plan
                .keypoints
                .iter()
                .filter_map(|k| Some((k.label.clone(), k.position?)))
                .collect(),
            step: Some(0),
        };
        v.frame();
    }
    build_views(&plan, &scene);
    fill_keypoints(&plan);
    fill_transcript(&plan);
    if let Some(slider) = dom::by_id::<HtmlInputElement>("time-slider") {
        slider.set_max(
            &plan
                .waypoints
                .len()
                .saturating_sub(1)
                .max(plan.horizon.saturating_sub(1))
                .to_string(),
        );
        slider.set_value("0");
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
    STATE.with(|s| {
        let mut s = s.borrow_mut();
        s.plan = Some(plan);
        s.images = images;
        s.step = 0;
    });
    dom::set_hidden("plan-section", false);
    draw_plan();
    refresh_reviews(id).await;
}

fn build_views(plan: &Plan, scene: &Scene) {
    let Some(grid) = dom::by_id::<HtmlElement>("plan-views") else {
        return;
    };
    dom::clear(&grid);
    let n = scene.views.len().max(plan.trajectories_2d.len());
    for i in 0..n {
        let figure = dom::create("figure", "plan-view", "");
        let canvas: HtmlCanvasElement = dom::create("canvas", "", "").unchecked_into();
        canvas.set_id(&format!("plan-view-{i}"));
        let _ = canvas.set_attribute("data-view", &i.to_string());
        if let Some(v) = scene.views.get(i) {
            let aspect = f64::from(v.camera.height) / f64::from(v.camera.width.max(1));
            let _ = canvas
                .style()
                .set_property("aspect-ratio", &format!("{} / {}", 1.0, aspect));
        }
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
            draw_view(i, image.as_ref(), plan, t);
        }
        dom::set_text(
            "time-label",
            &format!(
                "step {} of {}",
                t + 1,
                plan.waypoints.len().max(plan.horizon)
            ),
        );
        if let Some(wp) = plan.waypoints.get(t) {
            let sd = |k: usize| wp.cov[k][k].max(0.0).sqrt() * 100.0;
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
                    if wp.gripper >= 0.5 { "closed" } else { "open" }
                ),
            );
        }
    });
    if let Some(v) = view3d()
        && let Ok(mut v) = v.try_borrow_mut()
    {
        v.content.step = Some(STATE.with(|s| s.borrow().step));
        v.draw();
    }
}

/// One view: image, 2D trajectory (step `t` ringed), keypoints with labels.
fn draw_view(i: usize, image: Option<&HtmlImageElement>, plan: &Plan, t: usize) {
    let Some(canvas) = dom::by_id::<HtmlCanvasElement>(&format!("plan-view-{i}")) else {
        return;
    };
    let Some(ctx) = dom::context2d(&canvas) else {
        return;
    };
    let (w, h, dpr) = dom::fit_canvas(&canvas);
    let (iw, ih) = image
        .map(|im| {
            (
                f64::from(im.natural_width()),
                f64::from(im.natural_height()),
            )
        })
        .unwrap_or((w, h));
    let scale = (w / iw.max(1.0)).min(h / ih.max(1.0));
    let _ = ctx.set_transform(dpr, 0.0, 0.0, dpr, 0.0, 0.0);
    ctx.set_fill_style_str("#111");
    ctx.fill_rect(0.0, 0.0, w, h);
    let _ = ctx.set_transform(dpr * scale, 0.0, 0.0, dpr * scale, 0.0, 0.0);
    if let Some(im) = image {
        let _ = ctx.draw_image_with_html_image_element_and_dw_and_dh(im, 0.0, 0.0, iw, ih);
    }
    let px = 1.0 / scale; // one screen pixel in image pixels
    let mut traj_points = 0;
    if let Some(traj) = plan.trajectories_2d.get(i)
        && let Some(first) = traj.first()
    {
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
        traj_points = traj.len();
        if let Some(p) = traj.get(t) {
            ctx.set_fill_style_str("#ffffff");
            ctx.begin_path();
            let _ = ctx.arc(p[0], p[1], 5.0 * px, 0.0, std::f64::consts::TAU);
            ctx.fill();
            ctx.set_stroke_style_str("#000000");
            ctx.set_line_width(1.5 * px);
            ctx.stroke();
        }
    }
    let mut keypoints = 0;
    ctx.set_font(&format!("600 {}px system-ui, sans-serif", 13.0 * px));
    for (k, kp) in plan.keypoints.iter().enumerate() {
        let Some(Some(pix)) = kp.pixels.get(i) else {
            continue;
        };
        let [u, v] = pix.uv;
        ctx.set_fill_style_str(KEYPOINT);
        ctx.set_stroke_style_str("#ffffff");
        ctx.set_line_width(2.0 * px);
        ctx.begin_path();
        let _ = ctx.arc(u, v, 6.0 * px, 0.0, std::f64::consts::TAU);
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
    let _ = canvas.set_attribute("data-trajectory", &traj_points.to_string());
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

async fn submit_review() {
    let id = STATE.with(|s| s.borrow().job_id.clone());
    let decision = dom::by_id::<HtmlSelectElement>("decision")
        .map(|s| s.value())
        .unwrap_or_else(|| "approve".into());
    let reviewer = dom::by_id::<HtmlInputElement>("reviewer")
        .map(|i| i.value().trim().to_string())
        .unwrap_or_default();
    let comment = dom::by_id::<HtmlTextAreaElement>("comment")
        .map(|t| t.value())
        .unwrap_or_default();
    if reviewer.is_empty() {
        dom::set_text("review-form-message", "Enter your name as the reviewer.");
        return;
    }
    if let Some(storage) = dom::window().local_storage().ok().flatten() {
        let _ = storage.set_item(REVIEWER_KEY, &reviewer);
    }
    let body = ReviewBody {
        decision: decision.clone(),
        reviewer,
        comment,
    };
    let json = serde_json::to_string(&body).unwrap_or_default();
    match http::call(
        "POST",
        &format!("/api/jobs/{id}/reviews"),
        http::Body::Json(json),
    )
    .await
    {
        Ok(_) => {
            let done = if decision == "approve" {
                "Approved"
            } else {
                "Rejected"
            };
            dom::set_text(
                "review-form-message",
                &format!("{done}. The review is recorded."),
            );
            if let Some(c) = dom::by_id::<HtmlTextAreaElement>("comment") {
                c.set_value("");
            }
            refresh_reviews(id).await;
        }
        Err(e) if e.status == 404 || e.status == 405 => {
            dom::set_text(
                "review-form-message",
                "This server does not record reviews yet; nothing was saved.",
            );
        }
        Err(e) => dom::set_text("review-form-message", &format!("Not recorded: {e}")),
    }
}

async fn refresh_reviews(id: String) {
    let Some(list) = dom::by_id::<HtmlElement>("review-history") else {
        return;
    };
    match http::call("GET", &format!("/api/jobs/{id}/reviews"), http::Body::None).await {
        Ok(text) => {
            dom::clear(&list);
            let reviews = parse_reviews(&text).unwrap_or_default();
            if reviews.is_empty() {
                dom::append(&list, &dom::create("li", "muted", "Not reviewed yet."));
            }
            for r in reviews.iter().rev() {
                let li = dom::create("li", &format!("review review-{}", r.decision), "");
                dom::append(&li, &dom::create("strong", "", &r.decision));
                dom::append(
                    &li,
                    &dom::create("span", "", &format!(" by {} ", r.reviewer)),
                );
                dom::append(&li, &dom::create("span", "muted small", &r.created_at));
                if !r.comment.is_empty() {
                    dom::append(&li, &dom::create("p", "", &r.comment));
                }
                dom::append(&list, &li);
            }
            let _ = list.set_attribute("data-count", &reviews.len().to_string());
        }
        Err(e) if e.status == 404 || e.status == 405 => {
            dom::clear(&list);
            dom::append(
                &list,
                &dom::create(
                    "li",
                    "muted",
                    "Review history is not available on this server yet.",
                ),
            );
        }
        Err(e) => {
            dom::clear(&list);
            dom::append(&list, &dom::create("li", "error", &e.message));
        }
    }
}

/// Exposed for a later issue (exports): the job shown, if any.
#[allow(dead_code)]
pub fn current_job_id() -> Option<String> {
    STATE.with(|s| {
        let s = s.borrow();
        (!s.job_id.is_empty()).then(|| s.job_id.clone())
    })
}
