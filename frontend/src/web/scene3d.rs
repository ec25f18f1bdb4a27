//! An orbitable, zoomable 3D canvas (drag to rotate, wheel to zoom) drawing camera frusta, the
//! workspace box, a ground grid and, for plan review, the waypoints with their 2σ ellipses,
//! orientation triads and gripper events. Geometry comes from [`crate::view3d`].

use std::cell::RefCell;
use std::rc::Rc;

use crossinstruct_core::camera::Camera;
use crossinstruct_core::domain::Workspace;
use crossinstruct_core::trajectory::Waypoint;
use web_sys::{CanvasRenderingContext2d, HtmlCanvasElement, PointerEvent, WheelEvent};

use super::dom;
use super::draw::cosmetic;
use crate::view3d::{Orbit, frustum, gripper_events, triad};

#[derive(Default)]
pub struct Content {
    pub cameras: Vec<Camera>,
    pub workspace: Option<Workspace>,
    pub waypoints: Vec<Waypoint>,
    pub keypoints: Vec<(String, [f64; 3])>,
    /// Highlighted step.
    pub step: Option<usize>,
}

pub struct View3d {
    canvas: HtmlCanvasElement,
    ctx: CanvasRenderingContext2d,
    pub orbit: Orbit,
    pub content: Content,
    drag: Option<(i32, f64, f64)>,
}

pub type Shared = Rc<RefCell<View3d>>;

const VIEW_COLORS: [&str; 6] = [
    "#4fc3f7", "#ffb74d", "#81c784", "#ba68c8", "#e57373", "#fff176",
];

pub fn view_color(i: usize) -> &'static str {
    VIEW_COLORS[i % VIEW_COLORS.len()]
}

impl View3d {
    pub fn attach(canvas_id: &str) -> Option<Shared> {
        let canvas: HtmlCanvasElement = dom::by_id(canvas_id)?;
        let ctx = dom::context2d(&canvas)?;
        let view = Rc::new(RefCell::new(View3d {
            canvas: canvas.clone(),
            ctx,
            orbit: Orbit::default(),
            content: Content::default(),
            drag: None,
        }));
        let v = view.clone();
        dom::on(&canvas, "pointerdown", move |e: PointerEvent| {
            if let Ok(mut v) = v.try_borrow_mut() {
                dom::capture_pointer(&v.canvas, e.pointer_id());
                v.drag = Some((
                    e.pointer_id(),
                    f64::from(e.client_x()),
                    f64::from(e.client_y()),
                ));
            }
        });
        let v = view.clone();
        dom::on(&canvas, "pointermove", move |e: PointerEvent| {
            if let Ok(mut v) = v.try_borrow_mut()
                && let Some((id, x, y)) = v.drag
                && id == e.pointer_id()
            {
                let (nx, ny) = (f64::from(e.client_x()), f64::from(e.client_y()));
                v.orbit.yaw -= (nx - x) * 0.01;
                v.orbit.pitch = (v.orbit.pitch + (ny - y) * 0.01).clamp(-1.5, 1.5);
                v.drag = Some((id, nx, ny));
                v.draw();
            }
        });
        for ev in ["pointerup", "pointercancel"] {
            let v = view.clone();
            dom::on(&canvas, ev, move |_: PointerEvent| {
                if let Ok(mut v) = v.try_borrow_mut() {
                    v.drag = None;
                }
            });
        }
        let v = view.clone();
        dom::on(&canvas, "wheel", move |e: WheelEvent| {
            e.prevent_default();
            if let Ok(mut v) = v.try_borrow_mut() {
                let factor = (e.delta_y() * 0.0015).exp().clamp(0.5, 2.0);
                v.orbit.distance = (v.orbit.distance * factor).clamp(0.05, 50.0);
                v.draw();
            }
        });
        Some(view)
    }

    /// Frames the content: the waypoints and keypoints when there are any (what a reviewer
    /// looks at; the cameras are a wheel-turn away), else the workspace and cameras.
    pub fn frame(&mut self) {
        let mut pts: Vec<[f64; 3]> = self.content.waypoints.iter().map(|w| w.mean).collect();
        pts.extend(self.content.keypoints.iter().map(|k| k.1));
        let focus_on_plan = !pts.is_empty();
        if !focus_on_plan {
            if let Some(ws) = &self.content.workspace {
                pts.push(ws.min);
                pts.push(ws.max);
            }
            pts.extend(self.content.cameras.iter().map(|c| {
                let p = c.centre();
                [p.x, p.y, p.z]
            }));
        }
        let keep = (self.orbit.yaw, self.orbit.pitch);
        self.orbit = Orbit::framing(&pts);
        (self.orbit.yaw, self.orbit.pitch) = keep;
        self.orbit.distance *= if focus_on_plan { 1.4 } else { 1.1 };
    }

    fn line(&self, a: [f64; 3], b: [f64; 3], w: f64, h: f64) -> bool {
        let (Some(p), Some(q)) = (self.orbit.project(a, w, h), self.orbit.project(b, w, h)) else {
            return false;
        };
        self.ctx.begin_path();
        self.ctx.move_to(p.x, p.y);
        self.ctx.line_to(q.x, q.y);
        self.ctx.stroke();
        true
    }

    /// Draws the scene; returns how many waypoints were drawn (a test hook, as `data-drawn`).
    pub fn draw(&mut self) -> usize {
        let (w, h, dpr) = dom::fit_canvas(&self.canvas);
        let ctx = &self.ctx;
        cosmetic(ctx.set_transform(dpr, 0.0, 0.0, dpr, 0.0, 0.0));
        ctx.set_fill_style_str("#1d2026");
        ctx.fill_rect(0.0, 0.0, w, h);
        self.draw_ground(w, h);
        self.draw_workspace(w, h);
        self.draw_cameras(w, h);
        let drawn = self.draw_path(w, h);
        self.draw_triads(w, h);
        self.draw_gripper_events(w, h);
        self.draw_keypoints(w, h);
        self.draw_step(w, h);
        dom::set_attr(&self.canvas, "data-drawn", &drawn.to_string());
        dom::set_attr(
            &self.canvas,
            "data-cameras",
            &self.content.cameras.len().to_string(),
        );
        drawn
    }

    /// The ground grid on z = 0 around the target (10 cm spacing) and the world axes.
    fn draw_ground(&self, w: f64, h: f64) {
        let (ctx, o) = (&self.ctx, self.orbit);
        // Ground grid on z = 0 around the target, 10 cm spacing.
        ctx.set_line_width(1.0);
        ctx.set_stroke_style_str("rgba(255,255,255,0.08)");
        let span = (o.distance * 0.8).clamp(0.3, 5.0);
        let (cx, cy) = (
            (o.target[0] * 10.0).round() / 10.0,
            (o.target[1] * 10.0).round() / 10.0,
        );
        let n = (span / 0.1).ceil() as i32;
        for i in -n..=n {
            let d = f64::from(i) * 0.1;
            self.line([cx + d, cy - span, 0.0], [cx + d, cy + span, 0.0], w, h);
            self.line([cx - span, cy + d, 0.0], [cx + span, cy + d, 0.0], w, h);
        }
        // World axes at the origin, 10 cm.
        ctx.set_line_width(2.0);
        for (axis, color) in [
            ([0.1, 0.0, 0.0], "#e53935"),
            ([0.0, 0.1, 0.0], "#43a047"),
            ([0.0, 0.0, 0.1], "#1e88e5"),
        ] {
            ctx.set_stroke_style_str(color);
            self.line([0.0; 3], axis, w, h);
        }
    }

    /// The workspace box's edges.
    fn draw_workspace(&self, w: f64, h: f64) {
        let ctx = &self.ctx;
        if let Some(ws) = &self.content.workspace {
            ctx.set_stroke_style_str("rgba(255,255,255,0.35)");
            ctx.set_line_width(1.0);
            let (a, b) = (ws.min, ws.max);
            let c = |i: usize| {
                [
                    if i & 1 == 0 { a[0] } else { b[0] },
                    if i & 2 == 0 { a[1] } else { b[1] },
                    if i & 4 == 0 { a[2] } else { b[2] },
                ]
            };
            for i in 0..8usize {
                for bit in [1usize, 2, 4] {
                    if i & bit == 0 {
                        self.line(c(i), c(i | bit), w, h);
                    }
                }
            }
        }
    }

    fn draw_cameras(&self, w: f64, h: f64) {
        let (ctx, o) = (&self.ctx, self.orbit);
        // Camera frusta, each in its view's colour and numbered like the view.
        let depth = (o.distance * 0.08).clamp(0.03, 0.3);
        for (i, cam) in self.content.cameras.iter().enumerate() {
            let Some(f) = frustum(cam, f64::from(cam.width), f64::from(cam.height), depth) else {
                continue;
            };
            ctx.set_stroke_style_str(view_color(i));
            ctx.set_line_width(1.5);
            for k in 0..4 {
                self.line(f.centre, f.corners[k], w, h);
                self.line(f.corners[k], f.corners[(k + 1) % 4], w, h);
            }
            if let Some(p) = o.project(f.centre, w, h) {
                ctx.set_fill_style_str(view_color(i));
                ctx.set_font("12px system-ui, sans-serif");
                cosmetic(ctx.fill_text(&format!("view {}", i + 1), p.x + 6.0, p.y - 6.0));
            }
            // Mark the top edge so an upside-down pose is visible.
            ctx.set_line_width(3.0);
            self.line(f.corners[0], f.corners[1], w, h);
        }
    }

    /// The waypoints' 2σ ellipses and their mean path; returns how many waypoints it drew.
    fn draw_path(&self, w: f64, h: f64) -> usize {
        let (ctx, o) = (&self.ctx, self.orbit);
        let wps = &self.content.waypoints;
        let mut drawn = 0;
        // 2σ ellipses (light), then the mean path.
        ctx.set_line_width(1.0);
        for wp in wps {
            if let Some(e) = o.ellipse(wp.mean, wp.cov, 2.0, w, h) {
                ctx.set_stroke_style_str("rgba(255, 213, 79, 0.35)");
                ctx.begin_path();
                cosmetic(ctx.ellipse(
                    e.centre[0],
                    e.centre[1],
                    e.semi_major.min(2000.0),
                    e.semi_minor.min(2000.0),
                    e.angle,
                    0.0,
                    std::f64::consts::TAU,
                ));
                ctx.stroke();
            }
        }
        ctx.set_stroke_style_str("#ffd54f");
        ctx.set_line_width(2.5);
        ctx.begin_path();
        let mut started = false;
        for wp in wps {
            if let Some(p) = o.project(wp.mean, w, h) {
                if started {
                    ctx.line_to(p.x, p.y);
                } else {
                    ctx.move_to(p.x, p.y);
                    started = true;
                }
                drawn += 1;
            }
        }
        ctx.stroke();
        drawn
    }

    fn draw_triads(&self, w: f64, h: f64) {
        let (ctx, o) = (&self.ctx, self.orbit);
        let wps = &self.content.waypoints;
        // Orientation triads every few steps (about ten along the path).
        let every = (wps.len() / 10).max(1);
        let len = (o.distance * 0.04).clamp(0.01, 0.1);
        for (i, wp) in wps.iter().enumerate() {
            if i % every != 0 && i + 1 != wps.len() {
                continue;
            }
            if let Some(tips) = triad(wp.mean, wp.orientation, len) {
                ctx.set_line_width(1.5);
                for (tip, color) in tips.iter().zip(["#ef5350", "#66bb6a", "#42a5f5"]) {
                    ctx.set_stroke_style_str(color);
                    self.line(wp.mean, *tip, w, h);
                }
            }
        }
    }

    fn draw_gripper_events(&self, w: f64, h: f64) {
        let (ctx, o) = (&self.ctx, self.orbit);
        let wps = &self.content.waypoints;
        // Gripper events: filled square = closes, hollow = opens.
        let gripper: Vec<f64> = wps.iter().map(|w| w.gripper).collect();
        for (step, closes) in gripper_events(&gripper) {
            if let Some(p) = wps.get(step).and_then(|wp| o.project(wp.mean, w, h)) {
                ctx.set_stroke_style_str("#ffffff");
                ctx.set_fill_style_str("#ff7043");
                ctx.set_line_width(2.0);
                if closes {
                    ctx.fill_rect(p.x - 6.0, p.y - 6.0, 12.0, 12.0);
                }
                ctx.stroke_rect(p.x - 6.0, p.y - 6.0, 12.0, 12.0);
                ctx.set_fill_style_str("#ffffff");
                ctx.set_font("12px system-ui, sans-serif");
                cosmetic(ctx.fill_text(
                    if closes { "close" } else { "open" },
                    p.x + 9.0,
                    p.y + 4.0,
                ));
            }
        }
    }

    /// Each keypoint's 3D position, labelled.
    fn draw_keypoints(&self, w: f64, h: f64) {
        let (ctx, o) = (&self.ctx, self.orbit);
        for (label, pos) in &self.content.keypoints {
            if let Some(p) = o.project(*pos, w, h) {
                ctx.set_fill_style_str("#ff1744");
                ctx.begin_path();
                cosmetic(ctx.arc(p.x, p.y, 4.0, 0.0, std::f64::consts::TAU));
                ctx.fill();
                ctx.set_fill_style_str("#ffffff");
                ctx.set_font("11px system-ui, sans-serif");
                cosmetic(ctx.fill_text(label, p.x + 6.0, p.y + 4.0));
            }
        }
    }

    /// The step on the time slider: its ellipse and its mean, in white.
    fn draw_step(&self, w: f64, h: f64) {
        let (ctx, o) = (&self.ctx, self.orbit);
        let wps = &self.content.waypoints;
        if let Some(wp) = self.content.step.and_then(|t| wps.get(t)) {
            if let Some(e) = o.ellipse(wp.mean, wp.cov, 2.0, w, h) {
                ctx.set_stroke_style_str("#ffffff");
                ctx.set_line_width(2.0);
                ctx.begin_path();
                cosmetic(ctx.ellipse(
                    e.centre[0],
                    e.centre[1],
                    e.semi_major.clamp(4.0, 2000.0),
                    e.semi_minor.clamp(4.0, 2000.0),
                    e.angle,
                    0.0,
                    std::f64::consts::TAU,
                ));
                ctx.stroke();
            }
            if let Some(p) = o.project(wp.mean, w, h) {
                ctx.set_fill_style_str("#ffffff");
                ctx.begin_path();
                cosmetic(ctx.arc(p.x, p.y, 5.0, 0.0, std::f64::consts::TAU));
                ctx.fill();
            }
        }
    }
}
