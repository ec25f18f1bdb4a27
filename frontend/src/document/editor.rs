//! The tool state machine: the current tool and style, the selection, and the gesture under
//! way, turning pointer presses, moves and releases (and the label's text field) into one
//! [`Edit`] each on the [`Document`].

use crossinstruct_core::domain::{Color, Stroke, StrokeKind, TextLabel};

use super::Item;
use super::geometry::ellipse_outline;
use super::model::{Document, Edit};
use super::tools::{Command, Tool};

/// Freehand samples closer than this (image pixels) to the previous one are dropped.
pub const MIN_SAMPLE_SPACING: f64 = 1.5;

/// Colour, width and text size for new strokes and labels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Style {
    pub color: Color,
    pub width: f64,
    pub text_size: f64,
}

impl Default for Style {
    fn default() -> Style {
        Style {
            color: Color([0xff, 0x2d, 0x55]),
            width: 4.0,
            text_size: 22.0,
        }
    }
}

/// A gesture in progress.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum Gesture {
    #[default]
    Idle,
    /// Drawing a stroke; `points` so far (for line/arrow/ellipse: drag start and current point
    /// are what matters, the preview is built from them).
    Drawing {
        kind: StrokeKind,
        points: Vec<[f64; 2]>,
        circle: bool,
    },
    /// Dragging a selected item; `from` is where the drag started, `at` where it is now.
    Moving {
        item: Item,
        from: [f64; 2],
        at: [f64; 2],
    },
    /// Erasing: items touched so far.
    Erasing { hits: Vec<Item> },
}

/// A request to the web layer to show the text field for a label.
#[derive(Debug, Clone, PartialEq)]
pub struct TextPrompt {
    /// `None` for a new label.
    pub index: Option<usize>,
    pub at: [f64; 2],
    pub text: String,
    pub size: f64,
    pub color: Color,
}

/// The document, the current tool and style, the selection and the gesture in progress.
#[derive(Debug, Clone, Default)]
pub struct Editor {
    pub doc: Document,
    pub tool: Tool,
    pub style: Style,
    pub selection: Option<Item>,
    pub gesture: Gesture,
    /// The label being typed, while the web layer shows its text field.
    pub text_prompt: Option<TextPrompt>,
}

impl Editor {
    pub fn new(doc: Document) -> Editor {
        Editor {
            doc,
            ..Editor::default()
        }
    }

    pub fn set_tool(&mut self, tool: Tool) {
        self.cancel_gesture();
        if tool != Tool::Select {
            self.selection = None;
        }
        self.tool = tool;
    }

    pub fn cancel_gesture(&mut self) {
        self.gesture = Gesture::Idle;
    }

    /// Runs a keyboard command; returns whether the view must be redrawn. `Help` is the web
    /// layer's business and returns false.
    pub fn command(&mut self, command: Command) -> bool {
        match command {
            Command::Tool(tool) => {
                self.set_tool(tool);
                true
            }
            Command::Undo => {
                self.cancel_gesture();
                self.selection = None;
                self.doc.undo()
            }
            Command::Redo => {
                self.cancel_gesture();
                self.selection = None;
                self.doc.redo()
            }
            Command::DeleteSelection => match self.selection.take() {
                Some(item) => match self.doc.removal(&[item]) {
                    Some(edit) => {
                        self.doc.apply(edit);
                        true
                    }
                    None => false,
                },
                None => false,
            },
            Command::Cancel => {
                let busy = self.gesture != Gesture::Idle || self.selection.is_some();
                self.cancel_gesture();
                self.selection = None;
                busy
            }
            Command::Help => false,
        }
    }

    /// Pointer pressed at `p` (image pixels). `tolerance` is the hit radius in image pixels (a
    /// few screen pixels divided by the zoom). `shift` constrains ellipses to circles.
    pub fn pointer_down(&mut self, p: [f64; 2], tolerance: f64, shift: bool) {
        let p = self.doc.clamp(p);
        self.gesture = match self.tool {
            Tool::Pen => Gesture::Drawing {
                kind: StrokeKind::Freehand,
                points: vec![p],
                circle: false,
            },
            Tool::Arrow => Gesture::Drawing {
                kind: StrokeKind::Arrow,
                points: vec![p],
                circle: false,
            },
            Tool::Line => Gesture::Drawing {
                kind: StrokeKind::Line,
                points: vec![p, p],
                circle: false,
            },
            Tool::Ellipse => Gesture::Drawing {
                kind: StrokeKind::Ellipse,
                points: vec![p, p],
                circle: shift,
            },
            Tool::Select => match self.doc.hit(p, tolerance) {
                Some(item) => {
                    self.selection = Some(item);
                    Gesture::Moving {
                        item,
                        from: p,
                        at: p,
                    }
                }
                None => {
                    self.selection = None;
                    Gesture::Idle
                }
            },
            Tool::Eraser => Gesture::Erasing {
                hits: self.doc.hit(p, tolerance).into_iter().collect(),
            },
            Tool::Text => {
                // A click on an existing label edits it; elsewhere starts a new one.
                self.text_prompt = Some(match self.doc.hit(p, tolerance) {
                    Some(Item::Text(i)) => self.prompt_for(i),
                    _ => TextPrompt {
                        index: None,
                        at: p,
                        text: String::new(),
                        size: self.style.text_size,
                        color: self.style.color,
                    },
                });
                Gesture::Idle
            }
        };
    }

    pub fn pointer_move(&mut self, p: [f64; 2], tolerance: f64, shift: bool) {
        let p = self.doc.clamp(p);
        match &mut self.gesture {
            Gesture::Idle => {}
            Gesture::Drawing {
                kind,
                points,
                circle,
            } => match kind {
                StrokeKind::Freehand | StrokeKind::Arrow => {
                    let far = points.last().is_none_or(|q| {
                        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt() >= MIN_SAMPLE_SPACING
                    });
                    if far {
                        points.push(p);
                    }
                }
                StrokeKind::Line | StrokeKind::Ellipse => {
                    *circle = shift;
                    if let Some(last) = points.last_mut() {
                        *last = p;
                    }
                }
            },
            Gesture::Moving { at, .. } => *at = p,
            Gesture::Erasing { hits } => {
                if let Some(item) = self.doc.hit(p, tolerance)
                    && !hits.contains(&item)
                {
                    hits.push(item);
                }
            }
        }
    }

    /// Pointer released: finishes the gesture as one edit (if it amounts to anything).
    pub fn pointer_up(&mut self, p: [f64; 2], tolerance: f64, shift: bool) {
        self.pointer_move(p, tolerance, shift);
        match std::mem::take(&mut self.gesture) {
            Gesture::Idle => {}
            g @ Gesture::Drawing { .. } => {
                if let Some(stroke) = self.stroke_of(&g) {
                    self.doc.apply(Edit::AddStroke(stroke));
                }
            }
            Gesture::Moving { item, from, at } => {
                let (dx, dy) = (at[0] - from[0], at[1] - from[1]);
                if dx != 0.0 || dy != 0.0 {
                    self.doc.apply(Edit::Move { item, dx, dy });
                }
            }
            Gesture::Erasing { hits } => {
                if let Some(edit) = self.doc.removal(&hits) {
                    self.doc.apply(edit);
                }
            }
        }
    }

    /// Double-click: edits the label under the pointer (any tool).
    pub fn double_click(&mut self, p: [f64; 2], tolerance: f64) -> bool {
        if let Some(Item::Text(i)) = self.doc.hit(p, tolerance) {
            self.gesture = Gesture::Idle;
            self.text_prompt = Some(self.prompt_for(i));
            true
        } else {
            false
        }
    }

    fn prompt_for(&self, i: usize) -> TextPrompt {
        let t = &self.doc.texts()[i];
        TextPrompt {
            index: Some(i),
            at: t.at,
            text: t.text.clone(),
            size: t.size,
            color: t.color,
        }
    }

    /// The text field was confirmed (Enter) with `text`. An empty text deletes an edited label
    /// and adds nothing for a new one.
    pub fn finish_text(&mut self, text: &str) {
        let Some(prompt) = self.text_prompt.take() else {
            return;
        };
        let text = text.trim();
        match prompt.index {
            None if !text.is_empty() => self.doc.apply(Edit::AddText(TextLabel {
                text: text.to_string(),
                at: prompt.at,
                color: prompt.color,
                size: prompt.size,
            })),
            None => {}
            Some(i) if text.is_empty() => {
                if let Some(edit) = self.doc.removal(&[Item::Text(i)]) {
                    self.doc.apply(edit);
                }
            }
            Some(i) => {
                if let Some(before) = self.doc.texts().get(i).cloned()
                    && before.text != text
                {
                    let after = TextLabel {
                        text: text.to_string(),
                        ..before.clone()
                    };
                    self.doc.apply(Edit::ChangeText {
                        index: i,
                        before,
                        after,
                    });
                }
            }
        }
    }

    pub fn cancel_text(&mut self) {
        self.text_prompt = None;
    }

    /// The stroke a drawing gesture would add, if it is long enough to keep.
    fn stroke_of(&self, gesture: &Gesture) -> Option<Stroke> {
        let Gesture::Drawing {
            kind,
            points,
            circle,
        } = gesture
        else {
            return None;
        };
        let points = match kind {
            StrokeKind::Ellipse => {
                let (a, b) = (*points.first()?, *points.last()?);
                if (b[0] - a[0]).abs() < 2.0 && (b[1] - a[1]).abs() < 2.0 {
                    return None;
                }
                ellipse_outline(a, b, *circle)
                    .into_iter()
                    .map(|p| self.doc.clamp(p))
                    .collect()
            }
            _ => points.clone(),
        };
        let (a, b) = (*points.first()?, *points.last()?);
        let extent = points
            .iter()
            .map(|p| ((p[0] - a[0]).powi(2) + (p[1] - a[1]).powi(2)).sqrt())
            .fold(0.0, f64::max);
        // A click without a drag is not a stroke (the server needs 2 distinct points anyway).
        if points.len() < 2 || (extent < 2.0 && a == b) {
            return None;
        }
        Some(Stroke {
            kind: *kind,
            points,
            color: self.style.color,
            width: self.style.width,
        })
    }

    /// What to draw on top of the document for the gesture in progress: a stroke being drawn,
    /// or the moved item's offset.
    pub fn preview(&self) -> Option<Stroke> {
        self.stroke_of(&self.gesture)
    }

    /// The offset to draw the item being dragged with, until the drag ends.
    pub fn drag_offset(&self) -> Option<(Item, f64, f64)> {
        match &self.gesture {
            Gesture::Moving { item, from, at } => Some((*item, at[0] - from[0], at[1] - from[1])),
            _ => None,
        }
    }

    /// Items the eraser has touched in the current drag (drawn faded until release).
    pub fn erasing(&self) -> &[Item] {
        match &self.gesture {
            Gesture::Erasing { hits } => hits,
            _ => &[],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::document::ELLIPSE_SAMPLES;
    use crossinstruct_core::domain::Sketch;

    fn editor() -> Editor {
        Editor::new(Document::new(640.0, 480.0))
    }

    fn drag(e: &mut Editor, from: [f64; 2], to: [f64; 2]) {
        e.pointer_down(from, 4.0, false);
        for i in 1..=10 {
            let t = i as f64 / 10.0;
            e.pointer_move(
                [
                    from[0] + t * (to[0] - from[0]),
                    from[1] + t * (to[1] - from[1]),
                ],
                4.0,
                false,
            );
        }
        e.pointer_up(to, 4.0, false);
    }

    #[test]
    fn each_tool_draws_its_kind_of_stroke() {
        let mut e = editor();
        for (tool, kind) in [
            (Tool::Pen, StrokeKind::Freehand),
            (Tool::Arrow, StrokeKind::Arrow),
            (Tool::Line, StrokeKind::Line),
            (Tool::Ellipse, StrokeKind::Ellipse),
        ] {
            e.set_tool(tool);
            drag(&mut e, [100.0, 100.0], [200.0, 150.0]);
            assert_eq!(e.doc.strokes().last().map(|s| s.kind), Some(kind));
        }
        let s = e.doc.strokes();
        assert_eq!(s.len(), 4);
        assert_eq!(s[0].points.len(), 11, "freehand keeps its samples");
        assert_eq!(s[1].points.first(), Some(&[100.0, 100.0]));
        assert_eq!(
            s[1].points.last(),
            Some(&[200.0, 150.0]),
            "arrow ends at the tip"
        );
        assert_eq!(s[2].points, vec![[100.0, 100.0], [200.0, 150.0]]);
        assert_eq!(s[3].points.len(), ELLIPSE_SAMPLES);
        // The outline touches the box's sides: centre (150, 125), radii 50 and 25.
        assert!((s[3].points[0][0] - 200.0).abs() < 1e-9);
        assert!((s[3].points[0][1] - 125.0).abs() < 1e-9);
        // Every stroke is valid for the server.
        e.doc.sketch().validate(640, 480).expect("valid sketch");
    }

    #[test]
    fn a_click_without_a_drag_adds_nothing() {
        let mut e = editor();
        for tool in [Tool::Pen, Tool::Arrow, Tool::Line, Tool::Ellipse] {
            e.set_tool(tool);
            e.pointer_down([50.0, 50.0], 4.0, false);
            e.pointer_up([50.0, 50.0], 4.0, false);
        }
        assert!(e.doc.strokes().is_empty());
        assert!(!e.doc.can_undo());
        assert!(!e.doc.is_dirty());
    }

    #[test]
    fn points_are_clamped_to_the_image() {
        let mut e = editor();
        e.set_tool(Tool::Line);
        drag(&mut e, [-50.0, 10.0], [900.0, 700.0]);
        assert_eq!(e.doc.strokes()[0].points, vec![[0.0, 10.0], [640.0, 480.0]]);
    }

    #[test]
    fn undo_and_redo_every_kind_of_edit() {
        let mut e = editor();
        e.set_tool(Tool::Arrow);
        drag(&mut e, [10.0, 10.0], [100.0, 10.0]);
        e.set_tool(Tool::Text);
        e.pointer_down([200.0, 200.0], 4.0, false);
        e.pointer_up([200.0, 200.0], 4.0, false);
        assert!(e.text_prompt.is_some());
        e.finish_text("  push the mug  ");
        assert_eq!(e.doc.texts()[0].text, "push the mug");
        // Move the arrow.
        e.set_tool(Tool::Select);
        drag(&mut e, [50.0, 10.0], [50.0, 60.0]);
        assert_eq!(e.doc.strokes()[0].points[0], [10.0, 60.0]);
        // Edit the label by double-click.
        assert!(e.double_click([210.0, 195.0], 4.0));
        e.finish_text("press");
        assert_eq!(e.doc.texts()[0].text, "press");
        // Erase the arrow.
        e.set_tool(Tool::Eraser);
        drag(&mut e, [40.0, 55.0], [60.0, 65.0]);
        assert!(e.doc.strokes().is_empty());

        let states: Vec<Sketch> = {
            let mut s = vec![e.doc.sketch().clone()];
            while e.doc.undo() {
                s.push(e.doc.sketch().clone());
            }
            s
        };
        assert_eq!(states.len(), 6, "five edits, five undo steps");
        assert_eq!(e.doc.sketch(), &Sketch::default());
        assert!(!e.doc.is_dirty(), "back at the loaded state");
        for expected in states.iter().rev().skip(1) {
            assert!(e.doc.redo());
            assert_eq!(e.doc.sketch(), expected);
        }
        assert!(!e.doc.redo());
        assert!(e.doc.is_dirty());
    }

    #[test]
    fn a_new_edit_drops_the_redo_history() {
        let mut e = editor();
        e.set_tool(Tool::Line);
        drag(&mut e, [10.0, 10.0], [100.0, 10.0]);
        e.doc.mark_saved();
        e.command(Command::Undo);
        assert!(e.doc.can_redo());
        assert!(e.doc.is_dirty());
        drag(&mut e, [10.0, 20.0], [100.0, 20.0]);
        assert!(!e.doc.can_redo());
        assert!(e.doc.is_dirty());
        // The saved state is gone from the history, so no undo/redo reaches "clean" again.
        e.command(Command::Undo);
        assert!(e.doc.is_dirty());
    }

    #[test]
    fn delete_removes_the_selection_and_undo_restores_its_place() {
        let mut e = editor();
        e.set_tool(Tool::Line);
        for y in [10.0, 20.0, 30.0] {
            drag(&mut e, [10.0, y], [100.0, y]);
        }
        e.set_tool(Tool::Select);
        e.pointer_down([50.0, 20.0], 2.0, false);
        e.pointer_up([50.0, 20.0], 2.0, false);
        assert_eq!(e.selection, Some(Item::Stroke(1)));
        assert!(e.command(Command::DeleteSelection));
        assert_eq!(e.doc.strokes().len(), 2);
        assert_eq!(e.doc.strokes()[1].points[0], [10.0, 30.0]);
        e.command(Command::Undo);
        assert_eq!(e.doc.strokes()[1].points[0], [10.0, 20.0]);
        assert!(!e.command(Command::DeleteSelection), "nothing selected now");
    }

    #[test]
    fn empty_text_adds_nothing_and_empties_an_edited_label_away() {
        let mut e = editor();
        e.set_tool(Tool::Text);
        e.pointer_down([20.0, 40.0], 4.0, false);
        e.finish_text("   ");
        assert!(e.doc.texts().is_empty());
        e.pointer_down([20.0, 40.0], 4.0, false);
        e.finish_text("grasp");
        // A text-tool click on the label edits it rather than starting another.
        e.pointer_down([25.0, 35.0], 4.0, false);
        assert_eq!(e.text_prompt.as_ref().and_then(|p| p.index), Some(0));
        e.finish_text("");
        assert!(e.doc.texts().is_empty());
        e.command(Command::Undo);
        assert_eq!(e.doc.texts()[0].text, "grasp");
    }

    #[test]
    fn the_body_is_what_the_server_parses() {
        let mut e = editor();
        e.set_tool(Tool::Arrow);
        drag(&mut e, [10.0, 10.0], [100.0, 40.0]);
        let body = serde_json::to_value(e.doc.to_body("Push", "img1")).expect("json");
        assert_eq!(body["title"], "Push");
        assert_eq!(body["image_id"], "img1");
        assert_eq!(body["strokes"][0]["kind"], "arrow");
        assert_eq!(body["strokes"][0]["color"], "#ff2d55");
        let strokes: Vec<Stroke> =
            serde_json::from_value(body["strokes"].clone()).expect("core parses it back");
        assert_eq!(strokes, e.doc.strokes());
    }
}
