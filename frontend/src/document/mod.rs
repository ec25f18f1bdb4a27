//! The instruction editor's document model, free of any browser API so it is tested natively:
//! the sketch being drawn (core's [`Stroke`](crossinstruct_core::domain::Stroke)s and
//! [`TextLabel`](crossinstruct_core::domain::TextLabel)s, in image pixels) with an undo stack of
//! reversible edits and hit testing ([`model`]), the tools and their keyboard shortcuts
//! ([`tools`]), the tool state machine that turns pointer gestures into edits ([`editor`]), and
//! the geometry they share with the view: outlines, arrowheads, zoom and pan ([`geometry`]).
//! The web layer (`web::editor`) only forwards pointer and key events here and draws
//! [`Editor::doc`] and [`Editor::preview`].

pub mod editor;
pub mod geometry;
pub mod model;
pub mod tools;

pub use editor::{Editor, Gesture, MIN_SAMPLE_SPACING, Style, TextPrompt};
pub use geometry::{
    ELLIPSE_SAMPLES, Viewport, arrow_base, arrowhead, distance_to_polyline, ellipse_outline,
    text_bounds,
};
pub use model::{Document, Edit, InstructionBody, MAX_UNDO};
pub use tools::{Command, Tool, command_for_key};

/// A stroke or a label in the document, by index.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Item {
    Stroke(usize),
    Text(usize),
}
