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
//!   follow it. A path with no label
//!   of its own does what the nearest labelled path does (the operator wrote it once).
//! - **Implied.** What is released must have been held: a release at the end of a path that
//!   starts on a circled thing, with nothing held, grasps that thing first.

use serde::{Deserialize, Serialize};

use super::sketch::{Geometry, Path, Region, dist};
use super::vocabulary::{Meaning, ReadWord, read_label};
use crate::backend::{Exemplar, KeypointHints, KeypointSpec, Role};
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
) -> Result<(Program, Vec<KeypointSpec>), String> {
    if geometry.paths.is_empty() {
        let circles = geometry
            .regions
            .iter()
            .map(|r| format!("stroke {}", r.stroke + 1))
            .collect::<Vec<_>>()
            .join(", ");
        return Err(format!(
            "the sketch circles something ({circles}) but has no arrow: draw an arrow from it to where it should go"
        ));
    }
    let mut keypoints: Vec<KeypointSpec> = Vec::new();
    let mut region_keypoint: Vec<Option<usize>> = vec![None; geometry.regions.len()];
    let mut paths: Vec<PathPlan> = Vec::with_capacity(geometry.paths.len());
    for (n, path) in geometry.paths.iter().enumerate() {
        let mut stops = Vec::new();
        let mut acted_on: Option<f64> = None;
        let last = path.points.len() - 1;
        for (at, kind) in [(0, StopKind::Tail), (last, StopKind::Head)] {
            let p = path.points[at];
            let held_by = geometry
                .regions
                .iter()
                .enumerate()
                .filter(|(_, r)| r.holds(p))
                .min_by(|a, b| dist(a.1.centre, p).total_cmp(&dist(b.1.centre, p)));
            let anchor = match held_by {
                Some((r, region)) => {
                    if kind == StopKind::Tail || acted_on.is_none() {
                        acted_on = Some(region.radius);
                    }
                    region_anchor(
                        &mut keypoints,
                        &mut region_keypoint,
                        r,
                        region,
                        instruction,
                        n,
                        default_radius,
                    )
                }
                None => end_anchor(
                    &mut keypoints,
                    instruction,
                    n,
                    kind,
                    p,
                    default_radius,
                    paths.is_empty(),
                ),
            };
            stops.push(Stop {
                at,
                kind,
                anchor: Some(anchor),
            });
        }
        // Circles the path passes through between its ends (a press drawn through the lever's
        // end), and the joints of its chained strokes.
        for (r, region) in geometry.regions.iter().enumerate() {
            let (at, d) = path.nearest(region.centre);
            let is_end = stops
                .iter()
                .any(|s| s.anchor == region_keypoint[r] && region_keypoint[r].is_some());
            if is_end || d > region.radius || at == 0 || at == last {
                continue;
            }
            acted_on.get_or_insert(region.radius);
            let anchor = region_anchor(
                &mut keypoints,
                &mut region_keypoint,
                r,
                region,
                instruction,
                n,
                default_radius,
            );
            stops.push(Stop {
                at,
                kind: StopKind::Through,
                anchor: Some(anchor),
            });
        }
        // A joint is where one stroke ends and the next begins: on a thing (the block a pick
        // comes down onto before carrying it off) or in the air (the corner above a button);
        // what the pointer finds there decides, in drawing.
        for &at in &path.joints {
            if at > 0 && at < last && !stops.iter().any(|s| s.at == at) {
                let p = path.points[at];
                let held_by = geometry
                    .regions
                    .iter()
                    .enumerate()
                    .find(|(_, r)| r.holds(p));
                let anchor = match held_by {
                    Some((r, region)) => region_anchor(
                        &mut keypoints,
                        &mut region_keypoint,
                        r,
                        region,
                        instruction,
                        n,
                        default_radius,
                    ),
                    None => end_anchor(
                        &mut keypoints,
                        instruction,
                        n,
                        StopKind::Joint,
                        p,
                        default_radius,
                        false,
                    ),
                };
                stops.push(Stop {
                    at,
                    kind: StopKind::Joint,
                    anchor: Some(anchor),
                });
            }
        }
        stops.sort_by_key(|s| (s.at, s.kind != StopKind::Tail));
        paths.push(PathPlan {
            strokes: path.strokes.clone(),
            points: path.points.clone(),
            stops,
            action: Action::Follow,
            until_stopped: false,
            grasp_at: None,
            release_at: None,
            repeat: 1,
            has_head: path.has_head,
            region_radius_px: acted_on,
        });
    }

    // Words: each label to its nearest path.
    let mut labels = Vec::with_capacity(texts.len());
    let mut labelled = vec![false; paths.len()];
    for text in texts {
        let words = read_label(&text.text);
        let path = geometry
            .paths
            .iter()
            .enumerate()
            .map(|(i, p)| (i, p.distance_to(text.at)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i);
        if let Some(i) = path {
            labelled[i] = true;
            let circled: Vec<usize> = paths[i]
                .stops
                .iter()
                .filter(|s| {
                    s.anchor.is_some_and(|k| {
                        keypoints[k]
                            .hints
                            .exemplar
                            .as_ref()
                            .is_some_and(|e| e.outline.is_some())
                    })
                })
                .map(|s| s.at)
                .collect();
            apply_words(&mut paths[i], &geometry.paths[i], &words, text.at, &circled);
            // Colour words name the keypoint nearest the label.
            for w in &words {
                if let Meaning::Colour(c) = &w.meaning
                    && let Some(k) = nearest_keypoint(&keypoints, text.at)
                {
                    keypoints[k].hints.colour = Some(c.clone());
                    keypoints[k].label = format!("the {c} thing ({})", keypoints[k].label);
                }
            }
        }
        labels.push(LabelReading {
            text: text.text.clone(),
            path,
            words: words
                .iter()
                .map(|w| ReadWordNote {
                    word: w.word.clone(),
                    meaning: w.meaning.clone(),
                    read_as: format!("{} → {}", w.word, w.meaning.describe()),
                })
                .collect(),
        });
    }
    // Unlabelled paths do what the nearest labelled path does.
    for i in 0..paths.len() {
        if labelled[i] {
            continue;
        }
        let donor = (0..paths.len()).filter(|&j| labelled[j]).min_by(|&a, &b| {
            let d = |j: usize| dist(geometry.paths[j].tail(), geometry.paths[i].tail());
            d(a).total_cmp(&d(b))
        });
        if let Some(j) = donor {
            let (action, repeat, until_stopped) =
                (paths[j].action, paths[j].repeat, paths[j].until_stopped);
            let by_kind = |s: Option<usize>| s.map(|s| paths[j].stops[s].kind);
            let (grasp, release) = (by_kind(paths[j].grasp_at), by_kind(paths[j].release_at));
            let p = &mut paths[i];
            p.action = action;
            p.repeat = repeat;
            p.until_stopped = until_stopped;
            let find = |kind: Option<StopKind>, p: &PathPlan| {
                kind.and_then(|k| p.stops.iter().position(|s| s.kind == k))
            };
            p.grasp_at = find(grasp, p);
            p.release_at = find(release, p);
        }
    }
    // What is released must have been held.
    let mut holding = false;
    for p in &mut paths {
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
    Ok((
        Program {
            instruction,
            paths,
            labels,
        },
        keypoints,
    ))
}

fn apply_words(
    plan: &mut PathPlan,
    path: &Path,
    words: &[ReadWord],
    at: [f64; 2],
    circled: &[usize],
) {
    let nearest_stop = |among: &dyn Fn(&Stop) -> bool| {
        plan.stops
            .iter()
            .enumerate()
            .filter(|(_, s)| among(s))
            .min_by(|a, b| dist(path.points[a.1.at], at).total_cmp(&dist(path.points[b.1.at], at)))
            .map(|(i, _)| i)
    };
    let has = |m: &Meaning| words.iter().any(|w| &w.meaning == m);
    let (grasp, release) = (has(&Meaning::Grasp), has(&Meaning::Release));
    if grasp && release {
        plan.grasp_at = Some(0);
        plan.release_at = Some(plan.stops.len() - 1);
    } else if grasp {
        // What is grasped is a thing: a circled one when the path has one ("lift" written
        // halfway up the arrow still lifts what the arrow starts on).
        let on_circle = |s: &Stop| circled.contains(&s.at);
        plan.grasp_at = nearest_stop(&on_circle).or_else(|| nearest_stop(&|_| true));
    } else if release {
        plan.release_at = nearest_stop(&|_| true);
    }
    if has(&Meaning::Press) {
        plan.action = Action::Press;
    } else if (has(&Meaning::Move) || has(&Meaning::Shut)) && plan.action != Action::Press {
        plan.action = Action::Move;
        plan.until_stopped |= has(&Meaning::Shut);
    }
    for w in words {
        if let Meaning::Repeat(n) = w.meaning {
            plan.repeat = n;
        }
    }
}

fn nearest_keypoint(keypoints: &[KeypointSpec], p: [f64; 2]) -> Option<usize> {
    keypoints
        .iter()
        .enumerate()
        .filter_map(|(i, k)| Some((i, dist(k.hints.instruction_uv?, p))))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i)
}

fn region_anchor(
    keypoints: &mut Vec<KeypointSpec>,
    region_keypoint: &mut [Option<usize>],
    r: usize,
    region: &Region,
    instruction: usize,
    path: usize,
    default_radius: f64,
) -> usize {
    if let Some(k) = region_keypoint[r] {
        return k;
    }
    keypoints.push(KeypointSpec {
        label: format!("the thing circled by stroke {}", region.stroke + 1),
        hints: KeypointHints {
            role: Role::Object,
            instruction,
            instruction_uv: Some(region.centre),
            exemplar: Some(Exemplar {
                instruction,
                uv: region.centre,
                radius_px: region
                    .radius
                    .clamp(0.6 * default_radius, 2.5 * default_radius),
                outline: Some(region.outline.clone()),
            }),
            colour: None,
            point: true,
            path: Some(path),
        },
        metadata: Default::default(),
    });
    region_keypoint[r] = Some(keypoints.len() - 1);
    keypoints.len() - 1
}

/// The keypoint under a path's end that no circle holds: a keypoint already at that spot (the
/// end of the previous path), else a new one.
fn end_anchor(
    keypoints: &mut Vec<KeypointSpec>,
    instruction: usize,
    path: usize,
    kind: StopKind,
    p: [f64; 2],
    default_radius: f64,
    first_path: bool,
) -> usize {
    if let Some(k) = keypoints.iter().position(|k| {
        k.hints
            .exemplar
            .as_ref()
            .is_some_and(|e| e.outline.is_none())
            && k.hints
                .instruction_uv
                .is_some_and(|uv| dist(uv, p) < 0.5 * default_radius)
    }) {
        return k;
    }
    let (label, role) = match kind {
        StopKind::Tail if first_path => (
            format!(
                "what path {} starts at (the hand, if it is there)",
                path + 1
            ),
            Role::Start,
        ),
        StopKind::Tail => (format!("what path {} starts at", path + 1), Role::Object),
        StopKind::Joint | StopKind::Through => {
            (format!("what path {} turns at", path + 1), Role::Via)
        }
        StopKind::Head => (format!("what path {} ends at", path + 1), Role::Target),
    };
    keypoints.push(KeypointSpec {
        label,
        hints: KeypointHints {
            role,
            instruction,
            instruction_uv: Some(p),
            exemplar: Some(Exemplar {
                instruction,
                uv: p,
                radius_px: default_radius,
                outline: None,
            }),
            colour: None,
            point: true,
            path: Some(path),
        },
        metadata: Default::default(),
    });
    keypoints.len() - 1
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reasoning::sketch;
    use crossinstruct_core::domain::{Color, Sketch, Stroke, StrokeKind};

    fn stroke(kind: StrokeKind, points: Vec<[f64; 2]>) -> Stroke {
        Stroke {
            kind,
            points,
            color: Color([255, 212, 0]),
            width: 3.0,
        }
    }
    fn label(text: &str, at: [f64; 2]) -> TextLabel {
        TextLabel {
            text: text.into(),
            at,
            color: Color([255, 255, 255]),
            size: 18.0,
        }
    }
    fn circle(c: [f64; 2], r: f64) -> Stroke {
        let pts = (0..24)
            .map(|i| {
                let a = i as f64 / 24.0 * std::f64::consts::TAU;
                [c[0] + r * a.cos(), c[1] + r * a.sin()]
            })
            .collect();
        stroke(StrokeKind::Ellipse, pts)
    }
    fn program(strokes: Vec<Stroke>, texts: Vec<TextLabel>) -> (Program, Vec<KeypointSpec>) {
        let s = Sketch { strokes, texts };
        let g = sketch::read(&s).unwrap();
        build(0, &g, &s.texts, 14.0).unwrap()
    }

    #[test]
    fn an_unknown_word_leaves_the_arrow_to_be_followed() {
        let (p, k) = program(
            vec![stroke(StrokeKind::Arrow, vec![[10.0, 10.0], [100.0, 40.0]])],
            vec![label("reach", [105.0, 30.0]), label("wiggle", [60.0, 20.0])],
        );
        assert_eq!(p.paths[0].action, Action::Follow);
        assert_eq!(p.paths[0].grasp_at, None);
        assert_eq!(k.len(), 2);
        let notes: Vec<&str> = p
            .labels
            .iter()
            .flat_map(|l| l.words.iter().map(|w| w.read_as.as_str()))
            .collect();
        assert_eq!(
            notes,
            [
                "reach → follow the arrow",
                "wiggle → not in the vocabulary: follow the arrow as drawn"
            ]
        );
    }

    #[test]
    fn pick_and_place_on_separate_strokes_grasp_at_the_joint_and_release_at_the_head() {
        // Gripper → onto the block; block → up → the shelf (one chained path).
        let (p, k) = program(
            vec![
                stroke(
                    StrokeKind::Arrow,
                    vec![[10.0, 10.0], [60.0, 20.0], [100.0, 100.0]],
                ),
                stroke(
                    StrokeKind::Arrow,
                    vec![[102.0, 98.0], [150.0, 40.0], [200.0, 50.0]],
                ),
            ],
            vec![label("pick", [80.0, 110.0]), label("place", [210.0, 45.0])],
        );
        assert_eq!(p.paths.len(), 1);
        let path = &p.paths[0];
        let grasp = &path.stops[path.grasp_at.unwrap()];
        assert_eq!(grasp.kind, StopKind::Joint);
        assert_eq!(path.stops[path.release_at.unwrap()].kind, StopKind::Head);
        assert_eq!(k[path.tail().anchor.unwrap()].hints.role, Role::Start);
    }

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
    fn a_press_through_a_circle_is_anchored_there() {
        let (p, _) = program(
            vec![
                circle([100.0, 100.0], 15.0),
                stroke(
                    StrokeKind::Arrow,
                    vec![[100.0, 40.0], [100.0, 100.0], [100.0, 160.0]],
                ),
            ],
            vec![label("press", [120.0, 150.0])],
        );
        let path = &p.paths[0];
        assert_eq!(path.action, Action::Press);
        let kinds: Vec<StopKind> = path.stops.iter().map(|s| s.kind).collect();
        assert_eq!(kinds, [StopKind::Tail, StopKind::Through, StopKind::Head]);
        assert_eq!(path.region_radius_px, Some(15.0));
    }

    #[test]
    fn colour_words_name_the_nearest_keypoint() {
        let (_, k) = program(
            vec![
                circle([50.0, 50.0], 12.0),
                stroke(StrokeKind::Arrow, vec![[50.0, 50.0], [150.0, 50.0]]),
            ],
            vec![label("slide red", [45.0, 75.0])],
        );
        assert_eq!(k[0].hints.colour.as_deref(), Some("red"));
    }
}
