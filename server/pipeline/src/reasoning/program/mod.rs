//! What the built-in reasoner makes of one instruction: the keypoints the sketch is anchored to
//! and, per path, where it is anchored and what happens along it (the [`Program`] the drawing
//! stage carries into the new scene).
//!
//! - **Anchors.** A path is anchored at its tail and its head — to the circle that holds the
//!   end, else to whatever lies under the end — and at every circle it passes through. Each
//!   distinct anchor is one keypoint, with the instruction-image patch under it as the
//!   exemplar the pointer looks for. A joint of chained strokes is anchored to what lies under
//!   it too; whether that is a thing there (a block picked up on the way) or the background
//!   behind a corner in the air is for the drawing stage to judge from where it was found.
//! - **Words.** Each label belongs to the path nearest to it. A grasp or release word happens
//!   at the stop of that path nearest the label (its tail, a joint, a circle it passes, its
//!   head); one label with both ("pick and place") grasps at the tail and releases at the head.
//!   Move and press words say what the path does ("close" moves on until stopped); none says
//!   follow it. A path with no label of its own does what the nearest labelled path does (the
//!   operator wrote it once).
//! - **Implied.** What is released must have been held: a release at the end of a path that
//!   starts on a circled thing, with nothing held, grasps that thing first.
//!
//! The anchors are set in `anchors.rs`, the words read in `words.rs`; what is implied is here.

mod anchors;
mod words;

use serde::{Deserialize, Serialize};

use super::sketch::{Geometry, SketchError};
use super::vocabulary::Meaning;
use crate::backend::KeypointSpec;
use crossinstruct_core::domain::TextLabel;

/// What a path does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Action {
    /// The hand follows the path (carrying what it holds).
    Follow,
    /// What the path starts on moves along it: held when the hand can hold it, pushed from
    /// behind otherwise.
    Move,
    /// The hand presses along the arrow, past where it meets the surface.
    Press,
}

/// Where along a path something is anchored or happens.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopKind {
    Tail,
    /// Where one chained stroke meets the next.
    Joint,
    /// Where the path passes through a circle.
    Through,
    Head,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stop {
    /// Index into the path's points.
    pub at: usize,
    pub kind: StopKind,
    /// The keypoint this stop is anchored to.
    pub anchor: Option<usize>,
}

/// One path of the instruction and what happens along it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PathPlan {
    /// The sketch's strokes it is made of (0-based), for messages.
    pub strokes: Vec<usize>,
    /// Instruction-image pixels, tail to head.
    pub points: Vec<[f64; 2]>,
    /// Ordered along the path; the first is the tail, the last the head.
    pub stops: Vec<Stop>,
    pub action: Action,
    /// Whether the motion goes on past the head until what it moves stops it ("close").
    #[serde(default)]
    pub until_stopped: bool,
    /// Index into `stops` where the gripper closes.
    pub grasp_at: Option<usize>,
    /// Index into `stops` where the gripper opens.
    pub release_at: Option<usize>,
    pub repeat: usize,
    pub has_head: bool,
    /// Radius of the circle around what the path acts on, instruction pixels.
    pub region_radius_px: Option<f64>,
}

impl PathPlan {
    /// "stroke 2" or "strokes 1–2", as the operator numbers them.
    pub fn name(&self) -> String {
        match self.strokes.as_slice() {
            [one] => format!("stroke {}", one + 1),
            [first, .., last] => format!("strokes {}–{}", first + 1, last + 1),
            [] => "a stroke".into(),
        }
    }
    pub fn tail(&self) -> &Stop {
        &self.stops[0]
    }
    pub fn head(&self) -> &Stop {
        &self.stops[self.stops.len() - 1]
    }
}

/// How one label was read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LabelReading {
    pub text: String,
    /// The path it belongs to (index into `Program::paths`).
    pub path: Option<usize>,
    pub words: Vec<ReadWordNote>,
}

/// A word and what it was read as, in words ("reach → follow the arrow").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReadWordNote {
    pub word: String,
    pub meaning: Meaning,
    pub read_as: String,
}

/// The built-in reasoner's reading of one instruction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Program {
    /// Which instruction (index into the job's instructions).
    pub instruction: usize,
    pub paths: Vec<PathPlan>,
    pub labels: Vec<LabelReading>,
}

/// Builds the program and its keypoints from a sketch's geometry and labels.
/// `default_radius` is the exemplar radius of an end not inside a circle (instruction pixels).
pub fn build(
    instruction: usize,
    geometry: &Geometry,
    texts: &[TextLabel],
    default_radius: f64,
) -> Result<(Program, Vec<KeypointSpec>), SketchError> {
    if geometry.paths.is_empty() {
        return Err(SketchError::NoArrow {
            circles: geometry.regions.iter().map(|r| r.stroke).collect(),
        });
    }
    let (mut paths, mut keypoints) = anchors::anchor(instruction, geometry, default_radius);
    let labels = words::read(geometry, texts, &mut paths, &mut keypoints);
    hold_before_release(&mut paths, geometry);
    Ok((
        Program {
            instruction,
            paths,
            labels,
        },
        keypoints,
    ))
}

/// What is released must have been held: a release at the end of a path that starts on a
/// circled thing, with nothing held, grasps that thing first.
fn hold_before_release(paths: &mut [PathPlan], geometry: &Geometry) {
    let mut holding = false;
    for p in paths.iter_mut() {
        let starts_on_circle =
            p.region_radius_px.is_some() && geometry.regions.iter().any(|r| r.holds(p.points[0]));
        if let Some(r) = p.release_at
            && !holding
            && p.grasp_at.is_none_or(|g| g > r)
            && starts_on_circle
        {
            p.grasp_at = Some(0);
        }
        if p.grasp_at.is_some() {
            holding = true;
        }
        if p.release_at
            .is_some_and(|r| p.grasp_at.is_none_or(|g| g <= r))
        {
            holding = false;
        }
    }
}

/// Sketches for the tests: strokes in the operator's ink, labels, circles, and what they build.
#[cfg(test)]
mod testing {
    use super::*;
    use crate::reasoning::sketch;
    use crossinstruct_core::domain::{Color, Sketch, Stroke, StrokeKind};

    pub(super) fn stroke(kind: StrokeKind, points: Vec<[f64; 2]>) -> Stroke {
        Stroke {
            kind,
            points,
            color: Color([255, 212, 0]),
            width: 3.0,
        }
    }
    pub(super) fn label(text: &str, at: [f64; 2]) -> TextLabel {
        TextLabel {
            text: text.into(),
            at,
            color: Color([255, 255, 255]),
            size: 18.0,
        }
    }
    pub(super) fn circle(c: [f64; 2], r: f64) -> Stroke {
        let pts = (0..24)
            .map(|i| {
                let a = i as f64 / 24.0 * std::f64::consts::TAU;
                [c[0] + r * a.cos(), c[1] + r * a.sin()]
            })
            .collect();
        stroke(StrokeKind::Ellipse, pts)
    }
    pub(super) fn program(
        strokes: Vec<Stroke>,
        texts: Vec<TextLabel>,
    ) -> (Program, Vec<KeypointSpec>) {
        let s = Sketch { strokes, texts };
        let g = sketch::read(&s).unwrap();
        build(0, &g, &s.texts, 14.0).unwrap()
    }
}

#[cfg(test)]
mod tests {
    use super::testing::{circle, label, program, stroke};
    use super::*;
    use crate::backend::Role;
    use crate::reasoning::sketch;
    use crossinstruct_core::domain::{Sketch, StrokeKind};

    #[test]
    fn a_place_from_a_circled_thing_grasps_it_first_and_unlabelled_paths_copy_the_words() {
        let (p, k) = program(
            vec![
                circle([50.0, 50.0], 12.0),
                stroke(
                    StrokeKind::Arrow,
                    vec![[50.0, 50.0], [50.0, 0.0], [150.0, 10.0]],
                ),
                circle([250.0, 50.0], 12.0),
                stroke(
                    StrokeKind::Arrow,
                    vec![[250.0, 50.0], [250.0, 0.0], [350.0, 10.0]],
                ),
            ],
            vec![label("put it there", [160.0, 0.0])],
        );
        for path in &p.paths {
            assert_eq!(path.grasp_at, Some(0));
            assert_eq!(path.stops[path.release_at.unwrap()].kind, StopKind::Head);
            assert_eq!(k[path.tail().anchor.unwrap()].hints.role, Role::Object);
            assert!(
                k[path.tail().anchor.unwrap()]
                    .hints
                    .exemplar
                    .as_ref()
                    .unwrap()
                    .outline
                    .is_some()
            );
        }
        assert_ne!(p.paths[0].tail().anchor, p.paths[1].tail().anchor);
    }

    #[test]
    fn circles_with_no_arrow_say_which_strokes_to_carry() {
        let s = Sketch {
            strokes: vec![circle([50.0, 50.0], 12.0), circle([150.0, 50.0], 12.0)],
            texts: Vec::new(),
        };
        let g = sketch::read(&s).unwrap();
        assert_eq!(
            build(0, &g, &s.texts, 14.0).unwrap_err().to_string(),
            "the sketch circles something (stroke 1, stroke 2) but has no arrow: draw an arrow from it to where it should go"
        );
    }
}
