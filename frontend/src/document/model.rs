//! The sketch and its undo history: every user action is one reversible [`Edit`], so one undo
//! step; what is unsaved; which item a point hits; the API body of the sketch.

use crossinstruct_core::domain::{Sketch, Stroke, StrokeKind, TextLabel};
use serde::Serialize;

use super::Item;
use super::geometry::{distance_to_polyline, text_bounds};

/// Undo history kept; older edits are forgotten.
pub const MAX_UNDO: usize = 500;

/// A reversible change to the sketch. Every user action is one edit, so one undo step.
#[derive(Debug, Clone, PartialEq)]
pub enum Edit {
    AddStroke(Stroke),
    AddText(TextLabel),
    /// Removes the given items (kept here so undo can put them back at their indices).
    Remove {
        strokes: Vec<(usize, Stroke)>,
        texts: Vec<(usize, TextLabel)>,
    },
    Move {
        item: Item,
        dx: f64,
        dy: f64,
    },
    ChangeText {
        index: usize,
        before: TextLabel,
        after: TextLabel,
    },
}

/// The sketch plus its undo history.
#[derive(Debug, Clone, Default)]
pub struct Document {
    pub width: f64,
    pub height: f64,
    sketch: Sketch,
    undo: Vec<Edit>,
    redo: Vec<Edit>,
    /// Increases with every applied, undone or redone edit; compared with `saved_version`.
    version: u64,
    /// `version` at the last save or load, so "unsaved changes" survives undo back to it.
    saved_stack_depth: Option<usize>,
}

impl Document {
    pub fn new(width: f64, height: f64) -> Document {
        Document {
            width,
            height,
            saved_stack_depth: Some(0),
            ..Document::default()
        }
    }

    /// A document showing a stored sketch, with no history and nothing unsaved.
    pub fn from_sketch(width: f64, height: f64, sketch: Sketch) -> Document {
        Document {
            sketch,
            ..Document::new(width, height)
        }
    }

    pub fn sketch(&self) -> &Sketch {
        &self.sketch
    }

    pub fn strokes(&self) -> &[Stroke] {
        &self.sketch.strokes
    }

    pub fn texts(&self) -> &[TextLabel] {
        &self.sketch.texts
    }

    pub fn version(&self) -> u64 {
        self.version
    }

    pub fn can_undo(&self) -> bool {
        !self.undo.is_empty()
    }

    pub fn can_redo(&self) -> bool {
        !self.redo.is_empty()
    }

    /// Whether the sketch differs from what was last saved (or loaded).
    pub fn is_dirty(&self) -> bool {
        self.saved_stack_depth != Some(self.undo.len())
    }

    pub fn mark_saved(&mut self) {
        self.saved_stack_depth = Some(self.undo.len());
    }

    /// Applies an edit as a new user action: it can be undone, and the redo history is dropped.
    pub fn apply(&mut self, edit: Edit) {
        if self.saved_stack_depth.is_some_and(|d| d > self.undo.len()) {
            // The saved state was in the redo history, which is now gone for good.
            self.saved_stack_depth = None;
        }
        self.redo.clear();
        self.forward(&edit);
        self.undo.push(edit);
        if self.undo.len() > MAX_UNDO {
            self.undo.remove(0);
            self.saved_stack_depth = self.saved_stack_depth.and_then(|d| d.checked_sub(1));
        }
        self.version += 1;
    }

    pub fn undo(&mut self) -> bool {
        let Some(edit) = self.undo.pop() else {
            return false;
        };
        self.backward(&edit);
        self.redo.push(edit);
        self.version += 1;
        true
    }

    pub fn redo(&mut self) -> bool {
        let Some(edit) = self.redo.pop() else {
            return false;
        };
        self.forward(&edit);
        self.undo.push(edit);
        self.version += 1;
        true
    }

    fn forward(&mut self, edit: &Edit) {
        let s = &mut self.sketch;
        match edit {
            Edit::AddStroke(stroke) => s.strokes.push(stroke.clone()),
            Edit::AddText(text) => s.texts.push(text.clone()),
            Edit::Remove { strokes, texts } => {
                // Highest index first, so the lower indices stay valid.
                for (i, _) in strokes.iter().rev() {
                    if *i < s.strokes.len() {
                        s.strokes.remove(*i);
                    }
                }
                for (i, _) in texts.iter().rev() {
                    if *i < s.texts.len() {
                        s.texts.remove(*i);
                    }
                }
            }
            Edit::Move { item, dx, dy } => self.translate(*item, *dx, *dy),
            Edit::ChangeText { index, after, .. } => {
                if let Some(t) = s.texts.get_mut(*index) {
                    *t = after.clone();
                }
            }
        }
    }

    fn backward(&mut self, edit: &Edit) {
        let s = &mut self.sketch;
        match edit {
            Edit::AddStroke(_) => {
                s.strokes.pop();
            }
            Edit::AddText(_) => {
                s.texts.pop();
            }
            Edit::Remove { strokes, texts } => {
                for (i, stroke) in strokes {
                    s.strokes.insert((*i).min(s.strokes.len()), stroke.clone());
                }
                for (i, text) in texts {
                    s.texts.insert((*i).min(s.texts.len()), text.clone());
                }
            }
            Edit::Move { item, dx, dy } => self.translate(*item, -dx, -dy),
            Edit::ChangeText { index, before, .. } => {
                if let Some(t) = s.texts.get_mut(*index) {
                    *t = before.clone();
                }
            }
        }
    }

    fn translate(&mut self, item: Item, dx: f64, dy: f64) {
        match item {
            Item::Stroke(i) => {
                if let Some(stroke) = self.sketch.strokes.get_mut(i) {
                    for p in &mut stroke.points {
                        p[0] += dx;
                        p[1] += dy;
                    }
                }
            }
            Item::Text(i) => {
                if let Some(text) = self.sketch.texts.get_mut(i) {
                    text.at[0] += dx;
                    text.at[1] += dy;
                }
            }
        }
    }

    /// An edit removing `items` (in any order, duplicates ignored), or `None` if none exist.
    pub fn removal(&self, items: &[Item]) -> Option<Edit> {
        let mut strokes: Vec<(usize, Stroke)> = Vec::new();
        let mut texts: Vec<(usize, TextLabel)> = Vec::new();
        let mut sorted = items.to_vec();
        sorted.sort();
        sorted.dedup();
        for item in sorted {
            match item {
                Item::Stroke(i) => {
                    if let Some(s) = self.sketch.strokes.get(i) {
                        strokes.push((i, s.clone()));
                    }
                }
                Item::Text(i) => {
                    if let Some(t) = self.sketch.texts.get(i) {
                        texts.push((i, t.clone()));
                    }
                }
            }
        }
        (!strokes.is_empty() || !texts.is_empty()).then_some(Edit::Remove { strokes, texts })
    }

    /// The topmost item within `tolerance` image pixels of `p`: labels above strokes, later
    /// above earlier (the drawing order).
    pub fn hit(&self, p: [f64; 2], tolerance: f64) -> Option<Item> {
        for (i, text) in self.sketch.texts.iter().enumerate().rev() {
            let [x0, y0, x1, y1] = text_bounds(text);
            if p[0] >= x0 - tolerance
                && p[0] <= x1 + tolerance
                && p[1] >= y0 - tolerance
                && p[1] <= y1 + tolerance
            {
                return Some(Item::Text(i));
            }
        }
        for (i, stroke) in self.sketch.strokes.iter().enumerate().rev() {
            let reach = stroke.width / 2.0 + tolerance;
            if distance_to_polyline(p, &stroke.points, stroke.kind == StrokeKind::Ellipse) <= reach
            {
                return Some(Item::Stroke(i));
            }
        }
        None
    }

    /// The API body of `POST /api/instructions` / `PUT /api/instructions/{id}`.
    pub fn to_body(&self, title: &str, image_id: &str) -> InstructionBody {
        InstructionBody {
            title: title.to_string(),
            image_id: image_id.to_string(),
            strokes: self.sketch.strokes.clone(),
            texts: self.sketch.texts.clone(),
        }
    }

    pub(super) fn clamp(&self, p: [f64; 2]) -> [f64; 2] {
        // The server accepts a small margin outside the image; staying inside is simplest.
        [
            p[0].clamp(0.0, self.width.max(0.0)),
            p[1].clamp(0.0, self.height.max(0.0)),
        ]
    }
}

/// `POST /api/instructions` body (DESIGN §5).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct InstructionBody {
    pub title: String,
    pub image_id: String,
    pub strokes: Vec<Stroke>,
    pub texts: Vec<TextLabel>,
}
#[cfg(test)]
mod tests {
    use super::*;
    use crossinstruct_core::domain::Color;

    #[test]
    fn hit_testing_prefers_the_topmost_item() {
        let mut doc = Document::new(640.0, 480.0);
        let line = |y: f64, width: f64| Stroke {
            kind: StrokeKind::Line,
            points: vec![[0.0, y], [100.0, y]],
            color: Color([0, 0, 0]),
            width,
        };
        doc.apply(Edit::AddStroke(line(50.0, 4.0)));
        doc.apply(Edit::AddStroke(line(52.0, 4.0)));
        assert_eq!(doc.hit([50.0, 51.0], 1.0), Some(Item::Stroke(1)));
        assert_eq!(doc.hit([50.0, 47.0], 1.0), Some(Item::Stroke(0)));
        assert_eq!(doc.hit([50.0, 60.0], 1.0), None);
        assert_eq!(
            doc.hit([110.0, 50.0], 1.0),
            None,
            "past the end of the line"
        );
        doc.apply(Edit::AddText(TextLabel {
            text: "here".into(),
            at: [40.0, 55.0],
            color: Color([0, 0, 0]),
            size: 20.0,
        }));
        assert_eq!(doc.hit([50.0, 51.0], 1.0), Some(Item::Text(0)));
    }

    #[test]
    fn the_undo_history_is_bounded() {
        let mut doc = Document::new(100.0, 100.0);
        for i in 0..(MAX_UNDO + 10) {
            doc.apply(Edit::AddText(TextLabel {
                text: format!("{i}"),
                at: [1.0, 1.0],
                color: Color([0, 0, 0]),
                size: 10.0,
            }));
        }
        let mut undone = 0;
        while doc.undo() {
            undone += 1;
        }
        assert_eq!(undone, MAX_UNDO);
        assert_eq!(doc.texts().len(), 10);
        assert!(doc.is_dirty());
    }
}
