//! The instruction editor's document model, free of any browser API so it is tested natively:
//! the sketch being drawn (core's [`Stroke`]s and [`TextLabel`]s, in image pixels), an undo stack
//! of reversible edits, hit testing, and the tool state machine that turns pointer gestures into
//! edits. The web layer (`web::editor`) only forwards pointer and key events here and draws
//! [`Editor::doc`] and [`Editor::preview`].

use crossinstruct_core::domain::{Color, Sketch, Stroke, StrokeKind, TextLabel};
use serde::Serialize;

/// Points along the outline of an ellipse drawn with the ellipse tool.
pub const ELLIPSE_SAMPLES: usize = 48;
/// Freehand samples closer than this (image pixels) to the previous one are dropped.
pub const MIN_SAMPLE_SPACING: f64 = 1.5;
/// Undo history kept; older edits are forgotten.
pub const MAX_UNDO: usize = 500;

/// A stroke or a label in the document, by index.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Item {
    Stroke(usize),
    Text(usize),
}

/// The editor's tools and their single-letter shortcuts (the common convention).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Tool {
    Select,
    #[default]
    Pen,
    Arrow,
    Line,
    Ellipse,
    Text,
    Eraser,
}

impl Tool {
    pub const ALL: [Tool; 7] = [
        Tool::Select,
        Tool::Pen,
        Tool::Arrow,
        Tool::Line,
        Tool::Ellipse,
        Tool::Text,
        Tool::Eraser,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Tool::Select => "select",
            Tool::Pen => "pen",
            Tool::Arrow => "arrow",
            Tool::Line => "line",
            Tool::Ellipse => "ellipse",
            Tool::Text => "text",
            Tool::Eraser => "eraser",
        }
    }

    pub fn from_name(name: &str) -> Option<Tool> {
        Tool::ALL.into_iter().find(|t| t.name() == name)
    }

    pub fn shortcut(self) -> char {
        match self {
            Tool::Select => 'v',
            Tool::Pen => 'p',
            Tool::Arrow => 'a',
            Tool::Line => 'l',
            Tool::Ellipse => 'o',
            Tool::Text => 't',
            Tool::Eraser => 'e',
        }
    }
}

/// What a key press asks for, decoded from the key and its modifiers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    Tool(Tool),
    Undo,
    Redo,
    DeleteSelection,
    Help,
    Cancel,
}

/// Maps a `KeyboardEvent.key` and modifiers to a command: V P A L O T E pick tools, Ctrl/⌘+Z
/// undoes, Ctrl/⌘+Shift+Z (or Ctrl+Y) redoes, Delete/Backspace deletes the selection, `?` opens
/// the help, Escape cancels the gesture in progress.
pub fn command_for_key(key: &str, ctrl: bool, shift: bool, alt: bool) -> Option<Command> {
    if alt {
        return None;
    }
    let lower = key.to_lowercase();
    if ctrl {
        return match lower.as_str() {
            "z" if shift => Some(Command::Redo),
            "z" => Some(Command::Undo),
            "y" => Some(Command::Redo),
            _ => None,
        };
    }
    match key {
        "Delete" | "Backspace" => return Some(Command::DeleteSelection),
        "?" => return Some(Command::Help),
        "Escape" => return Some(Command::Cancel),
        _ => {}
    }
    let mut chars = lower.chars();
    match (chars.next(), chars.next()) {
        (Some(c), None) => Tool::ALL
            .into_iter()
            .find(|t| t.shortcut() == c)
            .map(Command::Tool),
        _ => None,
    }
}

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

    fn clamp(&self, p: [f64; 2]) -> [f64; 2] {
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

/// Approximate text box `[x0, y0, x1, y1]`: the anchor is the left end of the baseline; a
/// glyph is about 0.6 em wide in the UI's sans-serif font.
pub fn text_bounds(text: &TextLabel) -> [f64; 4] {
    let width = 0.6 * text.size * text.text.chars().count().max(1) as f64;
    [
        text.at[0],
        text.at[1] - text.size,
        text.at[0] + width,
        text.at[1] + 0.25 * text.size,
    ]
}

fn distance_to_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (cx, cy) = (a[0] + t * dx, a[1] + t * dy);
    ((p[0] - cx).powi(2) + (p[1] - cy).powi(2)).sqrt()
}

/// Distance from `p` to a polyline (closed: also the segment from the last point to the first).
pub fn distance_to_polyline(p: [f64; 2], points: &[[f64; 2]], closed: bool) -> f64 {
    match points {
        [] => f64::INFINITY,
        [only] => distance_to_segment(p, *only, *only),
        _ => {
            let open = points
                .windows(2)
                .map(|w| distance_to_segment(p, w[0], w[1]))
                .fold(f64::INFINITY, f64::min);
            if closed {
                open.min(distance_to_segment(p, points[points.len() - 1], points[0]))
            } else {
                open
            }
        }
    }
}

/// The sampled outline of the ellipse inscribed in the box spanned by `a` and `b` (a circle
/// when `circle`, sized by the larger side), as a closed loop starting at angle 0.
pub fn ellipse_outline(a: [f64; 2], b: [f64; 2], circle: bool) -> Vec<[f64; 2]> {
    let (mut rx, mut ry) = ((b[0] - a[0]) / 2.0, (b[1] - a[1]) / 2.0);
    if circle {
        let r = rx.abs().max(ry.abs());
        rx = r.copysign(rx);
        ry = r.copysign(ry);
    }
    let (cx, cy) = (a[0] + rx, a[1] + ry);
    (0..ELLIPSE_SAMPLES)
        .map(|i| {
            let t = std::f64::consts::TAU * i as f64 / ELLIPSE_SAMPLES as f64;
            [cx + rx.abs() * t.cos(), cy + ry.abs() * t.sin()]
        })
        .collect()
}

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

/// The zoom and pan of the editor canvas: `screen = image * zoom + offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Viewport {
    pub zoom: f64,
    pub offset: [f64; 2],
}

impl Default for Viewport {
    fn default() -> Viewport {
        Viewport {
            zoom: 1.0,
            offset: [0.0, 0.0],
        }
    }
}

impl Viewport {
    pub const MIN_ZOOM: f64 = 0.05;
    pub const MAX_ZOOM: f64 = 32.0;

    /// Fits an image `w × h` centred in a canvas `cw × ch` with a small margin.
    pub fn fit(w: f64, h: f64, cw: f64, ch: f64) -> Viewport {
        if w <= 0.0 || h <= 0.0 || cw <= 0.0 || ch <= 0.0 {
            return Viewport::default();
        }
        let zoom = ((cw - 16.0) / w)
            .min((ch - 16.0) / h)
            .clamp(Self::MIN_ZOOM, Self::MAX_ZOOM);
        Viewport {
            zoom,
            offset: [(cw - w * zoom) / 2.0, (ch - h * zoom) / 2.0],
        }
    }

    pub fn to_image(&self, screen: [f64; 2]) -> [f64; 2] {
        [
            (screen[0] - self.offset[0]) / self.zoom,
            (screen[1] - self.offset[1]) / self.zoom,
        ]
    }

    pub fn to_screen(&self, image: [f64; 2]) -> [f64; 2] {
        [
            image[0] * self.zoom + self.offset[0],
            image[1] * self.zoom + self.offset[1],
        ]
    }

    /// Zooms by `factor` keeping the image point under `screen` in place.
    pub fn zoom_at(&mut self, screen: [f64; 2], factor: f64) {
        let anchor = self.to_image(screen);
        self.zoom = (self.zoom * factor).clamp(Self::MIN_ZOOM, Self::MAX_ZOOM);
        self.offset = [
            screen[0] - anchor[0] * self.zoom,
            screen[1] - anchor[1] * self.zoom,
        ];
    }

    pub fn pan(&mut self, dx: f64, dy: f64) {
        self.offset[0] += dx;
        self.offset[1] += dy;
    }

    /// A two-finger gesture: the fingers moved from `before` to `after` (screen points). Zooms
    /// by the ratio of their distances and keeps the image point under their midpoint under the
    /// new midpoint, so the picture follows the fingers (pinch and pan at once).
    pub fn pinch(&mut self, before: [[f64; 2]; 2], after: [[f64; 2]; 2]) {
        let mid = |p: [[f64; 2]; 2]| [(p[0][0] + p[1][0]) / 2.0, (p[0][1] + p[1][1]) / 2.0];
        let dist = |p: [[f64; 2]; 2]| (p[1][0] - p[0][0]).hypot(p[1][1] - p[0][1]);
        let (m0, m1) = (mid(before), mid(after));
        let (d0, d1) = (dist(before), dist(after));
        // Fingers (nearly) on top of each other give no usable ratio: pan only.
        let factor = if d0 > 1.0 && d1 > 1.0 { d1 / d0 } else { 1.0 };
        if !(factor.is_finite() && m0.iter().chain(&m1).all(|v| v.is_finite())) {
            return;
        }
        let anchor = self.to_image(m0);
        self.zoom = (self.zoom * factor).clamp(Self::MIN_ZOOM, Self::MAX_ZOOM);
        self.offset = [m1[0] - anchor[0] * self.zoom, m1[1] - anchor[1] * self.zoom];
    }
}

/// The two points of an arrowhead for a stroke ending at `tip` coming from `from`.
pub fn arrowhead(from: [f64; 2], tip: [f64; 2], width: f64) -> Option<[[f64; 2]; 2]> {
    let (dx, dy) = (tip[0] - from[0], tip[1] - from[1]);
    let len = (dx * dx + dy * dy).sqrt();
    if len < 1e-9 {
        return None;
    }
    let (ux, uy) = (dx / len, dy / len);
    let size = (4.0 * width).max(10.0);
    let back = [tip[0] - ux * size, tip[1] - uy * size];
    let (nx, ny) = (-uy * size * 0.5, ux * size * 0.5);
    Some([[back[0] + nx, back[1] + ny], [back[0] - nx, back[1] - ny]])
}

/// Where an arrowhead's direction is taken from: a point some distance back along the stroke,
/// so the jitter of the last few freehand samples does not swing it around.
pub fn arrow_base(points: &[[f64; 2]], width: f64) -> Option<[f64; 2]> {
    let tip = *points.last()?;
    let want = (4.0 * width).max(10.0);
    points
        .iter()
        .rev()
        .find(|p| ((p[0] - tip[0]).powi(2) + (p[1] - tip[1]).powi(2)).sqrt() >= want)
        .or_else(|| points.first())
        .copied()
}

#[cfg(test)]
mod tests {
    use super::*;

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
    fn closed_outlines_are_hit_on_their_closing_segment() {
        let square = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]];
        assert!(distance_to_polyline([0.0, 5.0], &square, false) > 4.0);
        assert!(distance_to_polyline([0.0, 5.0], &square, true) < 1e-9);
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
    fn shortcuts_follow_the_common_convention() {
        let k = |key, ctrl, shift| command_for_key(key, ctrl, shift, false);
        assert_eq!(k("v", false, false), Some(Command::Tool(Tool::Select)));
        assert_eq!(k("P", false, true), Some(Command::Tool(Tool::Pen)));
        assert_eq!(k("a", false, false), Some(Command::Tool(Tool::Arrow)));
        assert_eq!(k("l", false, false), Some(Command::Tool(Tool::Line)));
        assert_eq!(k("o", false, false), Some(Command::Tool(Tool::Ellipse)));
        assert_eq!(k("t", false, false), Some(Command::Tool(Tool::Text)));
        assert_eq!(k("e", false, false), Some(Command::Tool(Tool::Eraser)));
        assert_eq!(k("z", true, false), Some(Command::Undo));
        assert_eq!(k("Z", true, true), Some(Command::Redo));
        assert_eq!(k("y", true, false), Some(Command::Redo));
        assert_eq!(k("Delete", false, false), Some(Command::DeleteSelection));
        assert_eq!(k("?", false, true), Some(Command::Help));
        assert_eq!(k("x", false, false), None);
        assert_eq!(k("p", true, false), None, "Ctrl+P is the browser's");
        assert_eq!(command_for_key("p", false, false, true), None);
        assert_eq!(k("Enter", false, false), None);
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

    #[test]
    fn zoom_keeps_the_point_under_the_cursor() {
        let mut v = Viewport::fit(640.0, 480.0, 1000.0, 600.0);
        let under = v.to_image([300.0, 200.0]);
        v.zoom_at([300.0, 200.0], 2.5);
        let after = v.to_image([300.0, 200.0]);
        assert!((under[0] - after[0]).abs() < 1e-9 && (under[1] - after[1]).abs() < 1e-9);
        let s = v.to_screen(after);
        assert!((s[0] - 300.0).abs() < 1e-9);
        v.zoom_at([0.0, 0.0], 1e9);
        assert_eq!(v.zoom, Viewport::MAX_ZOOM);
    }

    #[test]
    fn pinching_zooms_by_the_finger_spread_about_their_midpoint() {
        let mut v = Viewport::fit(640.0, 480.0, 1000.0, 600.0);
        let z = v.zoom;
        let under = v.to_image([500.0, 300.0]);
        // Fingers 100 px apart around (500, 300) spread to 200 px apart.
        v.pinch(
            [[450.0, 300.0], [550.0, 300.0]],
            [[400.0, 300.0], [600.0, 300.0]],
        );
        assert!((v.zoom - 2.0 * z).abs() < 1e-9);
        let s = v.to_screen(under);
        assert!((s[0] - 500.0).abs() < 1e-9 && (s[1] - 300.0).abs() < 1e-9);
        // Moving both fingers by the same amount pans by it.
        let before = v;
        v.pinch(
            [[400.0, 300.0], [600.0, 300.0]],
            [[430.0, 280.0], [630.0, 280.0]],
        );
        assert_eq!(v.zoom, before.zoom);
        assert!((v.offset[0] - before.offset[0] - 30.0).abs() < 1e-9);
        assert!((v.offset[1] - before.offset[1] + 20.0).abs() < 1e-9);
        // Pinch and pan together: the point under the first midpoint ends under the second.
        let under = v.to_image([500.0, 280.0]);
        v.pinch(
            [[430.0, 280.0], [570.0, 280.0]],
            [[300.0, 100.0], [300.0, 170.0]],
        );
        let s = v.to_screen(under);
        assert!((s[0] - 300.0).abs() < 1e-9 && (s[1] - 135.0).abs() < 1e-9);
        assert!((v.zoom - before.zoom / 2.0).abs() < 1e-9);
    }

    #[test]
    fn pinching_stays_within_the_zoom_limits_and_ignores_touching_fingers() {
        let mut v = Viewport::default();
        v.pinch([[0.0, 0.0], [10.0, 0.0]], [[0.0, 0.0], [10_000.0, 0.0]]);
        assert_eq!(v.zoom, Viewport::MAX_ZOOM);
        let mut v = Viewport::default();
        v.pinch([[5.0, 5.0], [5.0, 5.0]], [[15.0, 5.0], [15.0, 5.0]]);
        assert_eq!(v.zoom, 1.0);
        assert_eq!(v.offset, [10.0, 0.0]);
        v.pinch([[0.0, 0.0], [1.0, 0.0]], [[f64::NAN, 0.0], [1.0, 0.0]]);
        assert_eq!(v.offset, [10.0, 0.0]);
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

    #[test]
    fn arrowheads_point_along_the_stroke() {
        let [l, r] = arrowhead([0.0, 0.0], [100.0, 0.0], 2.0).expect("head");
        assert!(l[0] < 100.0 && r[0] < 100.0);
        assert!((l[1] + r[1]).abs() < 1e-9 && l[1] != r[1]);
        assert!(arrowhead([5.0, 5.0], [5.0, 5.0], 2.0).is_none());
        let pts = [[0.0, 0.0], [50.0, 0.0], [99.0, 0.0], [100.0, 0.5]];
        assert_eq!(arrow_base(&pts, 2.0), Some([50.0, 0.0]));
    }
}
