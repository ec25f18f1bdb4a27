//! The plan on screen: one canvas per view with its image, 2D trajectory and keypoints (pending
//! edits where they were dragged), the 3D view, the time slider that moves all of them, the
//! keypoint table and the transcript of model calls.

use std::f64::consts::TAU;

use crossinstruct_core::plan::Plan;
use wasm_bindgen::JsCast;
use wasm_bindgen::prelude::*;
use web_sys::{
    CanvasRenderingContext2d, HtmlCanvasElement, HtmlElement, HtmlImageElement, HtmlInputElement,
};

use super::{PAGE, apply, model, view3d};
use crate::api::Scene;
use crate::job_page::wording::{
    keypoint_row, plan_summary, step_info, step_label, transcript_title,
};
use crate::job_page::{Event, JobPageModel};
use crate::review::{Target, steps};
use crate::web::dom;
use crate::web::draw::cosmetic;
use crate::web::scene3d::view_color;

const TRAJECTORY: &str = "#00e5ff";
const KEYPOINT: &str = "#ff1744";
const EDITED: &str = "#ffd54f";

pub(super) fn init() {
    dom::on_id("time-slider", "input", |e: web_sys::Event| {
        let t = e
            .target()
            .and_then(|t| t.dyn_into::<HtmlInputElement>().ok())
            .and_then(|i| i.value().parse::<usize>().ok())
            .unwrap_or(0);
        apply(Event::StepChosen(t));
        draw_plan();
    });
    // The canvases follow the layout: redrawn sharp whenever the plan's section resizes.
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

/// One canvas per view of `scene`, in a figure captioned in the view's colour.
pub(super) fn build_views(scene: &Scene) {
    let Some(grid) = dom::by_id::<HtmlElement>("plan-views") else {
        return;
    };
    dom::clear(&grid);
    for (i, v) in scene.views.iter().enumerate() {
        let figure = dom::create("figure", "plan-view", "");
        let canvas: HtmlCanvasElement = dom::create("canvas", "", "").unchecked_into();
        canvas.set_id(&format!("plan-view-{i}"));
        dom::set_attr(&canvas, "data-view", &i.to_string());
        let aspect = f64::from(v.camera.height) / f64::from(v.camera.width.max(1));
        dom::set_style(&canvas, "aspect-ratio", &format!("{} / {}", 1.0, aspect));
        let caption = dom::create("figcaption", "", &format!("View {}", i + 1));
        dom::set_style(&caption, "border-color", view_color(i));
        dom::append(&figure, &canvas);
        dom::append(&figure, &caption);
        dom::append(&grid, &figure);
    }
}

/// Fills what depends only on the plan: the 3D view's waypoints and keypoints (framed when
/// `frame_3d`), the keypoint table, the transcript, the slider's range and the summary line.
pub(super) fn fill_plan(plan: &Plan, step: usize, frame_3d: bool) {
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
        if frame_3d {
            v.frame();
        }
    }
    fill_keypoints(plan);
    fill_transcript(plan);
    if let Some(slider) = dom::by_id::<HtmlInputElement>("time-slider") {
        slider.set_max(&steps(plan).saturating_sub(1).to_string());
        slider.set_value(&step.to_string());
    }
    for id in ["gripper-from", "gripper-to"] {
        if let Some(i) = dom::by_id::<HtmlInputElement>(id) {
            i.set_max(&steps(plan).to_string());
        }
    }
    dom::set_text("plan-summary", &plan_summary(plan));
}

/// Draws every view at the current step, the step's line and the 3D view.
pub(super) fn draw_plan() {
    PAGE.with(|p| {
        let p = p.borrow();
        let m = &p.model;
        let Some(plan) = m.plan() else {
            return;
        };
        let t = m.step();
        for (i, image) in p.images.iter().enumerate() {
            draw_view(m, i, image.as_ref(), plan, t);
        }
        dom::set_text("time-label", &step_label(plan, t));
        if let Some(info) = step_info(plan, m.edits(), t) {
            dom::set_text("step-info", &info);
        }
    });
    if let Some(v) = view3d()
        && let Ok(mut v) = v.try_borrow_mut()
    {
        // Pending gripper edits show in 3D at once; moved pixels wait for the server's lifting.
        model(|m| {
            if let Some(plan) = m.plan() {
                v.content.step = Some(m.step());
                for (t, w) in v.content.waypoints.iter_mut().enumerate() {
                    if let Some(g) = m.edits().gripper(plan, t) {
                        w.gripper = g;
                    }
                }
            }
        });
        v.draw();
    }
}

/// One view: image, 2D trajectory (step `t` ringed), keypoints with labels; pending edits where
/// they were dragged, the original spots as dashed rings; in edit mode every step as a dot.
fn draw_view(m: &JobPageModel, i: usize, image: Option<&HtmlImageElement>, plan: &Plan, t: usize) {
    let Some(canvas) = dom::by_id::<HtmlCanvasElement>(&format!("plan-view-{i}")) else {
        return;
    };
    let Some(ctx) = dom::context2d(&canvas) else {
        return;
    };
    let (w, h, dpr) = dom::fit_canvas(&canvas);
    let rect = canvas.get_bounding_client_rect();
    let fit = m.fit(i, rect.width(), rect.height());
    let scale = fit.scale;
    cosmetic(ctx.set_transform(dpr, 0.0, 0.0, dpr, 0.0, 0.0));
    ctx.set_fill_style_str("#111");
    ctx.fill_rect(0.0, 0.0, w, h);
    cosmetic(ctx.set_transform(dpr * scale, 0.0, 0.0, dpr * scale, 0.0, 0.0));
    if let Some(im) = image {
        cosmetic(ctx.draw_image_with_html_image_element_and_dw_and_dh(
            im,
            0.0,
            0.0,
            fit.image_width,
            fit.image_height,
        ));
    }
    let px = 1.0 / scale; // one screen pixel in image pixels
    let dragging = m.drag().filter(|d| d.view == i).map(|d| d.target);
    let traj = m.edits().trajectory(plan, i);
    draw_trajectory(&ctx, m, i, &traj, t, dragging, px);
    let keypoints = draw_keypoints(&ctx, m, i, plan, dragging, px);
    dom::set_attr(&canvas, "data-keypoints", &keypoints.to_string());
    dom::set_attr(&canvas, "data-trajectory", &traj.len().to_string());
}

/// View `view`'s trajectory `traj` as a haloed line, every step as a dot in edit mode (edited
/// and grabbed ones larger), and step `t` ringed in white.
fn draw_trajectory(
    ctx: &CanvasRenderingContext2d,
    m: &JobPageModel,
    view: usize,
    traj: &[[f64; 2]],
    t: usize,
    dragging: Option<Target>,
    px: f64,
) {
    let Some(first) = traj.first() else {
        return;
    };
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
    if m.editing() {
        let moved = m.edits().moved_steps(view);
        for (step, p) in traj.iter().enumerate() {
            let edited = moved.contains(&step);
            let grabbed = dragging == Some(Target::Step(step));
            let r = if grabbed || edited { 4.5 } else { 2.5 };
            ctx.set_fill_style_str(if edited { EDITED } else { TRAJECTORY });
            ctx.set_stroke_style_str("#000000");
            ctx.set_line_width(1.0 * px);
            ctx.begin_path();
            cosmetic(ctx.arc(p[0], p[1], r * px, 0.0, TAU));
            ctx.fill();
            ctx.stroke();
        }
    }
    if let Some(p) = traj.get(t) {
        ctx.set_fill_style_str("#ffffff");
        ctx.begin_path();
        cosmetic(ctx.arc(p[0], p[1], 5.0 * px, 0.0, TAU));
        ctx.fill();
        ctx.set_stroke_style_str("#000000");
        ctx.set_line_width(1.5 * px);
        ctx.stroke();
    }
}

/// The keypoints seen in `view` with their labels (a moved one also as a dashed ring where it
/// was); returns how many were drawn.
fn draw_keypoints(
    ctx: &CanvasRenderingContext2d,
    m: &JobPageModel,
    view: usize,
    plan: &Plan,
    dragging: Option<Target>,
    px: f64,
) -> usize {
    let mut drawn = 0;
    ctx.set_font(&format!("600 {}px system-ui, sans-serif", 13.0 * px));
    for (k, kp) in plan.keypoints.iter().enumerate() {
        let Some([u, v]) = m.edits().keypoint_uv(plan, k, view) else {
            continue;
        };
        let moved = m.edits().moves_keypoint(k, view);
        if moved && let Some(Some(orig)) = kp.pixels.get(view) {
            // Where it was: a dashed ring, so the reviewer sees how far it moved.
            cosmetic(ctx.set_line_dash(&js_sys::Array::of2(
                &JsValue::from_f64(3.0 * px),
                &JsValue::from_f64(3.0 * px),
            )));
            ctx.set_stroke_style_str("#ffffff");
            ctx.set_line_width(1.5 * px);
            ctx.begin_path();
            cosmetic(ctx.arc(orig.uv[0], orig.uv[1], 6.0 * px, 0.0, TAU));
            ctx.stroke();
            cosmetic(ctx.set_line_dash(&js_sys::Array::new()));
        }
        let grabbed = dragging == Some(Target::Keypoint(k));
        ctx.set_fill_style_str(KEYPOINT);
        ctx.set_stroke_style_str(if moved || grabbed { EDITED } else { "#ffffff" });
        ctx.set_line_width(2.0 * px);
        ctx.begin_path();
        let r = if grabbed { 8.0 } else { 6.0 };
        cosmetic(ctx.arc(u, v, r * px, 0.0, TAU));
        ctx.fill();
        ctx.stroke();
        let text = format!("{} {}", k + 1, kp.label);
        ctx.set_line_width(3.0 * px);
        ctx.set_stroke_style_str("rgba(0,0,0,0.8)");
        cosmetic(ctx.stroke_text(&text, u + 9.0 * px, v - 7.0 * px));
        ctx.set_fill_style_str("#ffffff");
        cosmetic(ctx.fill_text(&text, u + 9.0 * px, v - 7.0 * px));
        drawn += 1;
    }
    drawn
}

fn fill_keypoints(plan: &Plan) {
    let Some(body) = dom::by_id::<HtmlElement>("keypoint-rows") else {
        return;
    };
    dom::clear(&body);
    for (k, kp) in plan.keypoints.iter().enumerate() {
        let tr = dom::create("tr", "", "");
        let [name, seen, position] = keypoint_row(k, kp);
        dom::append(&tr, &dom::create("td", "", &name));
        dom::append(&tr, &dom::create("td", "small", &seen));
        dom::append(&tr, &dom::create("td", "small", &position));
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
        dom::append(
            &details,
            &dom::create("summary", "", &transcript_title(entry)),
        );
        for (title, value) in [("Request", &entry.request), ("Response", &entry.response)] {
            dom::append(&details, &dom::create("h4", "", title));
            dom::append(&details, &dom::create("pre", "", &pretty(value)));
        }
        dom::append(&list, &details);
    }
}
