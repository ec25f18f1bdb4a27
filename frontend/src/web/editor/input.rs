//! The editor's input: pointer (pen, mouse and touch: one finger draws, two pinch-zoom and pan),
//! wheel zoom, double-click on a label, the toolbar, the label's text field and the keyboard
//! shortcuts, all forwarded to the pure [`Editor`](crate::document::Editor) or the
//! [`Viewport`](crate::document::Viewport).

use crossinstruct_core::domain::Color;
use wasm_bindgen::JsCast;
use web_sys::{
    HtmlCanvasElement, HtmlDialogElement, HtmlInputElement, KeyboardEvent, PointerEvent,
};

use super::{EditorPage, with};
use crate::document::{Command, Tool, command_for_key};
use crate::web::dom;

/// Wires the canvas, the toolbar, the text field and the keyboard, once.
pub(super) fn wire(canvas: &HtmlCanvasElement) {
    dom::on(canvas, "pointerdown", |e: PointerEvent| {
        with(|p| p.pointer_down(&e));
    });
    dom::on(canvas, "pointermove", |e: PointerEvent| {
        with(|p| p.pointer_move(&e));
    });
    let finish = |e: PointerEvent| {
        with(|p| p.pointer_finish(&e));
    };
    dom::on(canvas, "pointerup", finish);
    dom::on(canvas, "pointercancel", finish);
    dom::on(canvas, "dblclick", |e: web_sys::MouseEvent| {
        with(|p| {
            let (pt, tol) = (p.image_point(&e), p.tolerance());
            if p.editor.double_click(pt, tol) {
                p.request_draw();
            }
        });
    });
    dom::on(canvas, "wheel", |e: web_sys::WheelEvent| {
        e.prevent_default();
        with(|p| {
            let factor = (-e.delta_y() * 0.0015).exp().clamp(0.5, 2.0);
            p.view
                .zoom_at([f64::from(e.offset_x()), f64::from(e.offset_y())], factor);
            p.zoom_gesture();
            p.fit_pending = false;
            p.request_draw();
        });
    });
    wire_toolbar();
    wire_text_field();
    wire_shortcuts();
}

/// Where a pointer is on the canvas, in the screen coordinates of
/// [`Viewport`](crate::document::Viewport).
fn screen_point(e: &web_sys::MouseEvent) -> [f64; 2] {
    [f64::from(e.offset_x()), f64::from(e.offset_y())]
}

impl EditorPage {
    fn pointer_down(&mut self, e: &PointerEvent) {
        if self.image_id.is_none() {
            return;
        }
        e.prevent_default();
        if let Some(t) = e
            .target()
            .and_then(|t| t.dyn_into::<web_sys::Element>().ok())
        {
            dom::capture_pointer(&t, e.pointer_id());
        }
        // The canvas takes keyboard focus so shortcuts work after drawing.
        dom::focus(&self.canvas);
        if e.pointer_type() == "touch" && self.finger_down(e) {
            return;
        }
        if e.button() == 1 || self.space {
            self.panning = Some((
                e.pointer_id(),
                [f64::from(e.client_x()), f64::from(e.client_y())],
            ));
            return;
        }
        if e.button() != 0 || self.drawing_pointer.is_some() {
            return;
        }
        if self.editor.text_prompt.is_some() {
            commit_text_field(self);
        }
        self.drawing_pointer = Some(e.pointer_id());
        let (pt, tol) = (self.image_point(e), self.tolerance());
        self.editor.pointer_down(pt, tol, e.shift_key());
        self.request_draw();
    }

    /// A finger landed; true while two fingers pinch (then it must not draw).
    fn finger_down(&mut self, e: &PointerEvent) -> bool {
        if self.touches.len() < 2 {
            self.touches.push((e.pointer_id(), screen_point(e)));
        }
        if self.touches.len() == 2 {
            // A second finger means zoom and pan: the first one's stroke is dropped, never
            // added to the document or the undo history.
            if self.drawing_pointer.take().is_some() {
                self.editor.cancel_gesture();
            }
            self.pinching = true;
            self.request_draw();
        }
        self.pinching
    }

    fn pointer_move(&mut self, e: &PointerEvent) {
        if let Some(k) = self
            .touches
            .iter()
            .position(|(id, _)| *id == e.pointer_id())
        {
            let before = self.touches.iter().map(|t| t.1).collect::<Vec<_>>();
            self.touches[k].1 = screen_point(e);
            if self.pinching {
                if let ([a0, b0], [(_, a1), (_, b1)]) = (before.as_slice(), self.touches.as_slice())
                {
                    self.view.pinch([*a0, *b0], [*a1, *b1]);
                    self.zoom_gesture();
                    self.fit_pending = false;
                    self.request_draw();
                }
                return;
            }
        }
        if let Some((id, last)) = self.panning
            && id == e.pointer_id()
        {
            let now = [f64::from(e.client_x()), f64::from(e.client_y())];
            self.view.pan(now[0] - last[0], now[1] - last[1]);
            self.fit_pending = false;
            self.panning = Some((id, now));
            self.request_draw();
            return;
        }
        if self.drawing_pointer == Some(e.pointer_id()) {
            let (tol, shift) = (self.tolerance(), e.shift_key());
            // Coalesced events keep fast pen strokes smooth.
            let events = e.get_coalesced_events();
            if events.length() > 1 {
                for ev in events.iter() {
                    if let Ok(ev) = ev.dyn_into::<PointerEvent>() {
                        let pt = self.image_point(&ev);
                        self.editor.pointer_move(pt, tol, shift);
                    }
                }
            } else {
                let pt = self.image_point(e);
                self.editor.pointer_move(pt, tol, shift);
            }
            self.request_draw();
        }
    }

    /// A pointer went up or was cancelled: ends its pinch, pan or stroke.
    fn pointer_finish(&mut self, e: &PointerEvent) {
        self.touches.retain(|(id, _)| *id != e.pointer_id());
        if self.touches.is_empty() {
            self.pinching = false;
        }
        if self.panning.is_some_and(|(id, _)| id == e.pointer_id()) {
            self.panning = None;
            return;
        }
        if self.drawing_pointer == Some(e.pointer_id()) {
            self.drawing_pointer = None;
            let (pt, tol) = (self.image_point(e), self.tolerance());
            if e.type_() == "pointercancel" {
                self.editor.cancel_gesture();
            } else {
                self.editor.pointer_up(pt, tol, e.shift_key());
            }
            self.request_draw();
        }
    }
}

/// Tools, colour and width, undo/redo, zoom and help.
fn wire_toolbar() {
    for tool in Tool::ALL {
        dom::on_id(
            &format!("tool-{}", tool.name()),
            "click",
            move |_: web_sys::Event| {
                with(|p| {
                    p.editor.set_tool(tool);
                    p.request_draw();
                });
            },
        );
    }
    dom::on_id("color", "input", |e: web_sys::Event| {
        let value = e
            .target()
            .and_then(|t| t.dyn_into::<HtmlInputElement>().ok())
            .map(|i| i.value());
        if let Some(c) = value.as_deref().and_then(Color::parse) {
            with(|p| p.editor.style.color = c);
        }
    });
    dom::on_id("width", "input", |e: web_sys::Event| {
        let value = e
            .target()
            .and_then(|t| t.dyn_into::<HtmlInputElement>().ok())
            .and_then(|i| i.value().parse::<f64>().ok());
        if let Some(w) = value.filter(|w| w.is_finite() && *w > 0.0) {
            with(|p| {
                p.editor.style.width = w;
                // Labels grow with the pen so one control sets both.
                p.editor.style.text_size = 14.0 + 2.0 * w;
            });
            dom::set_text("width-value", &format!("{w}"));
        }
    });
    let command = |c: Command| {
        move |_: web_sys::Event| {
            with(|p| {
                if p.editor.command(c) {
                    p.request_draw();
                }
            });
        }
    };
    dom::on_id("undo", "click", command(Command::Undo));
    dom::on_id("redo", "click", command(Command::Redo));
    dom::on_id("zoom-in", "click", |_: web_sys::Event| zoom(1.25));
    dom::on_id("zoom-out", "click", |_: web_sys::Event| zoom(0.8));
    dom::on_id("zoom-fit", "click", |_: web_sys::Event| {
        with(|p| {
            p.fit_pending = true;
            p.request_draw();
        });
    });
    dom::on_id("help", "click", |_: web_sys::Event| show_help());
    dom::on_id("help-close", "click", |_: web_sys::Event| {
        if let Some(d) = dom::by_id::<HtmlDialogElement>("help-dialog") {
            d.close();
        }
    });
}

/// The text field for labels: Enter (or leaving it) keeps the text, Escape drops it.
fn wire_text_field() {
    dom::on_id("text-input", "keydown", |e: KeyboardEvent| {
        e.stop_propagation();
        match e.key().as_str() {
            "Enter" => {
                e.prevent_default();
                with(commit_text_field);
            }
            "Escape" => {
                e.prevent_default();
                with(|p| {
                    p.editor.cancel_text();
                    p.request_draw();
                });
            }
            _ => {}
        }
    });
    dom::on_id("text-input", "blur", |_: web_sys::Event| {
        with(commit_text_field);
    });
}

/// Keyboard shortcuts, while the editor page is shown and no field has focus; Space held pans.
fn wire_shortcuts() {
    dom::on(&dom::document(), "keydown", |e: KeyboardEvent| {
        if !crate::web::current_page_is("editor") || typing_in_a_field(&e) {
            return;
        }
        if e.key() == " " {
            with(|p| p.space = true);
            e.prevent_default();
            return;
        }
        let Some(c) = command_for_key(
            &e.key(),
            e.ctrl_key() || e.meta_key(),
            e.shift_key(),
            e.alt_key(),
        ) else {
            return;
        };
        e.prevent_default();
        if c == Command::Help {
            show_help();
            return;
        }
        with(|p| {
            if p.editor.command(c) {
                p.request_draw();
            }
        });
    });
    dom::on(&dom::document(), "keyup", |e: KeyboardEvent| {
        if e.key() == " " {
            with(|p| p.space = false);
        }
    });
}

fn typing_in_a_field(e: &KeyboardEvent) -> bool {
    e.target()
        .and_then(|t| t.dyn_into::<web_sys::Element>().ok())
        .is_some_and(|el| matches!(el.tag_name().as_str(), "INPUT" | "TEXTAREA" | "SELECT"))
}

fn commit_text_field(p: &mut EditorPage) {
    if p.editor.text_prompt.is_none() {
        return;
    }
    let text = dom::by_id::<HtmlInputElement>("text-input")
        .map(|i| i.value())
        .unwrap_or_default();
    p.editor.finish_text(&text);
    if let Some(i) = dom::by_id::<HtmlInputElement>("text-input") {
        i.set_hidden(true);
        i.set_value("");
    }
    dom::focus(&p.canvas);
    p.request_draw();
}

fn zoom(factor: f64) {
    with(|p| {
        let rect = p.canvas.get_bounding_client_rect();
        p.view
            .zoom_at([rect.width() / 2.0, rect.height() / 2.0], factor);
        p.fit_pending = false;
        p.request_draw();
    });
}

fn show_help() {
    if let Some(d) = dom::by_id::<HtmlDialogElement>("help-dialog")
        && !d.open()
    {
        dom::open_modal(&d);
    }
}
