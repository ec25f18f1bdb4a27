//! Reading a sketch the way the built-in reasoner does: circled regions (ellipses and closed
//! freehand loops), paths (arrows and open strokes, chained when one starts where another ends),
//! and the documented text vocabulary (DESIGN §2):
//!
//! | words | meaning |
//! |---|---|
//! | pick, grasp, grab, take | grasp the circled object (and lift it) |
//! | place, put, drop, "on", "into" | carry what is grasped to the arrow's end and release it |
//! | push, slide, move, shove | move the circled object along the arrow, on the surface |
//! | press, push button, click | press down on the object at the arrow's end (or the circled one) |
//! | lift, raise | grasp and raise |
//! | pull, open, drag | grasp the handle and pull it along the arrow |
//! | close, shut | push the circled part along the arrow with a closed gripper |
//! | "N×", "Nx", "repeat N", "N times", "twice", "thrice" | do the motion N times |
//! | red, green, blue, yellow, orange, purple, pink, white, black, gray/grey, brown, cyan | colour of the nearest keypoint |
//! | "to" | (filler, accepted) |
//!
//! Anything else in a label is reported as not understood when no known word is found.

use crossinstruct_core::domain::{Sketch, StrokeKind};
use serde::{Deserialize, Serialize};

/// What the operator asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verb {
    Pick,
    Place,
    Push,
    Press,
    Lift,
    Pull,
    Close,
    /// No verb: follow the path.
    Move,
}

pub const COLOURS: [&str; 13] = [
    "red", "green", "blue", "yellow", "orange", "purple", "pink", "white", "black", "gray", "grey",
    "brown", "cyan",
];

/// A circled region.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Region {
    pub centre: [f64; 2],
    /// Mean distance of the outline from its centre, pixels.
    pub radius: f64,
    pub outline: Vec<[f64; 2]>,
}

/// A drawn path (one stroke or a chain of strokes), start to end.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Path {
    pub points: Vec<[f64; 2]>,
    /// Where one chained stroke meets the next: the path's corners, in order.
    pub joints: Vec<[f64; 2]>,
    pub has_head: bool,
}

impl Path {
    pub fn start(&self) -> [f64; 2] {
        self.points[0]
    }
    pub fn end(&self) -> [f64; 2] {
        self.points[self.points.len() - 1]
    }
    pub fn length(&self) -> f64 {
        self.points.windows(2).map(|w| dist(w[0], w[1])).sum()
    }
}

/// The whole reading of one sketch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reading {
    pub verb: Verb,
    pub repeat: usize,
    pub regions: Vec<Region>,
    pub paths: Vec<Path>,
    /// Colour words, each with the text's anchor.
    pub colours: Vec<(String, [f64; 2])>,
    /// Words that were read and understood.
    pub understood: Vec<String>,
    /// Words that were not.
    pub ignored: Vec<String>,
}

pub fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

fn centroid(points: &[[f64; 2]]) -> [f64; 2] {
    let n = points.len().max(1) as f64;
    let s = points
        .iter()
        .fold([0.0, 0.0], |a, p| [a[0] + p[0], a[1] + p[1]]);
    [s[0] / n, s[1] / n]
}

/// Whether a point lies inside a closed polygon (even–odd rule).
pub fn inside(poly: &[[f64; 2]], p: [f64; 2]) -> bool {
    let mut inside = false;
    let n = poly.len();
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
            if p[0] < x {
                inside = !inside;
            }
        }
    }
    inside
}

fn parse_number_word(w: &str) -> Option<usize> {
    match w {
        "once" => Some(1),
        "twice" => Some(2),
        "thrice" => Some(3),
        _ => None,
    }
}

/// Reads a sketch. Errors say what could not be understood.
pub fn read(sketch: &Sketch) -> Result<Reading, String> {
    if sketch.strokes.is_empty() {
        return Err("the sketch has no strokes: draw an arrow for the motion (and circle the object to act on)".into());
    }
    let mut regions = Vec::new();
    let mut open: Vec<(Vec<[f64; 2]>, bool)> = Vec::new();
    for stroke in &sketch.strokes {
        let pts = &stroke.points;
        let len: f64 = pts.windows(2).map(|w| dist(w[0], w[1])).sum();
        let closed_freehand = stroke.kind == StrokeKind::Freehand
            && pts.len() >= 6
            && len > 0.0
            && dist(pts[0], pts[pts.len() - 1]) < 0.2 * len;
        if stroke.kind == StrokeKind::Ellipse || closed_freehand {
            let c = centroid(pts);
            let radius = pts.iter().map(|p| dist(*p, c)).sum::<f64>() / pts.len().max(1) as f64;
            regions.push(Region {
                centre: c,
                radius,
                outline: pts.clone(),
            });
        } else {
            open.push((pts.clone(), stroke.kind == StrokeKind::Arrow));
        }
    }
    // Chain paths: a stroke that starts near where another ends continues it (e.g. an arc to
    // above a button, then a short arrow down onto it).
    let mut paths: Vec<Path> = Vec::new();
    let mut used = vec![false; open.len()];
    for i in 0..open.len() {
        if used[i] {
            continue;
        }
        // Only start chains at strokes nothing else feeds into.
        let fed = (0..open.len()).any(|j| j != i && !used[j] && chain_gap(&open[j].0, &open[i].0));
        if fed {
            continue;
        }
        used[i] = true;
        let mut path = Path {
            points: open[i].0.clone(),
            joints: Vec::new(),
            has_head: open[i].1,
        };
        loop {
            let end = path.points.clone();
            let next = (0..open.len()).find(|&j| !used[j] && chain_gap(&end, &open[j].0));
            let Some(j) = next else { break };
            used[j] = true;
            path.joints.push(path.end());
            path.points.extend(open[j].0.iter().copied());
            path.has_head |= open[j].1;
        }
        paths.push(path);
    }
    // Strokes left over (cycles of chains) become paths of their own.
    for i in 0..open.len() {
        if !used[i] {
            paths.push(Path {
                points: open[i].0.clone(),
                joints: Vec::new(),
                has_head: open[i].1,
            });
        }
    }
    // The main path first: the longest.
    paths.sort_by(|a, b| b.length().total_cmp(&a.length()));

    // Words.
    let mut verbs: Vec<Verb> = Vec::new();
    let mut repeat = 1usize;
    let mut colours = Vec::new();
    let mut understood = Vec::new();
    let mut ignored = Vec::new();
    for label in &sketch.texts {
        let lower = label.text.to_lowercase();
        let words: Vec<String> = lower
            .split(|c: char| !(c.is_alphanumeric() || c == '×'))
            .filter(|w| !w.is_empty())
            .map(str::to_string)
            .collect();
        let mut i = 0;
        while i < words.len() {
            let w = words[i].as_str();
            let next = words.get(i + 1).map(String::as_str);
            let verb = match w {
                "pick" | "grasp" | "grab" | "take" => Some(Verb::Pick),
                "place" | "put" | "drop" | "on" | "into" | "onto" | "in" => Some(Verb::Place),
                "push" if next == Some("button") => {
                    i += 1;
                    Some(Verb::Press)
                }
                "push" | "slide" | "shove" | "move" => Some(Verb::Push),
                "press" | "click" | "button" => Some(Verb::Press),
                "lift" | "raise" => Some(Verb::Lift),
                "pull" | "open" | "drag" => Some(Verb::Pull),
                "close" | "shut" => Some(Verb::Close),
                _ => None,
            };
            if let Some(v) = verb {
                verbs.push(v);
                understood.push(words[i].clone());
            } else if let Some(n) = repeat_count(w, next) {
                repeat = n.clamp(1, 20);
                understood.push(w.to_string());
                if matches!(next, Some("times" | "x" | "×")) || w == "repeat" {
                    i += 1;
                }
            } else if COLOURS.contains(&w) {
                let name = if w == "grey" { "gray" } else { w };
                colours.push((name.to_string(), label.at));
                understood.push(w.to_string());
            } else if matches!(
                w,
                "to" | "the"
                    | "a"
                    | "it"
                    | "up"
                    | "down"
                    | "and"
                    | "then"
                    | "here"
                    | "there"
                    | "times"
                    | "x"
            ) {
                understood.push(w.to_string());
            } else {
                ignored.push(w.to_string());
            }
            i += 1;
        }
    }
    // Pick + place (in either order) is a place; otherwise the first verb wins.
    let verb = if verbs.contains(&Verb::Pick) && verbs.contains(&Verb::Place) {
        Verb::Place
    } else if let Some(v) = verbs.iter().find(|v| **v != Verb::Place) {
        *v
    } else if !verbs.is_empty() {
        Verb::Place
    } else if paths.is_empty() {
        // A circle alone, with no verb: nothing says what to do with it.
        return Err(describe_failure(
            &ignored,
            "a circled region but no arrow and no verb",
        ));
    } else if !ignored.is_empty() {
        return Err(describe_failure(
            &ignored,
            "an arrow whose label has no known verb",
        ));
    } else {
        Verb::Move
    };
    if paths.is_empty()
        && matches!(
            verb,
            Verb::Place | Verb::Push | Verb::Pull | Verb::Close | Verb::Move
        )
    {
        return Err(format!(
            "the label says {verb:?} but there is no arrow saying where to: draw an arrow from the object to its destination"
        ));
    }
    if regions.is_empty() && paths.is_empty() {
        return Err("no circle and no arrow could be read from the strokes".into());
    }
    Ok(Reading {
        verb,
        repeat,
        regions,
        paths,
        colours,
        understood,
        ignored,
    })
}

fn repeat_count(w: &str, next: Option<&str>) -> Option<usize> {
    if let Some(n) = parse_number_word(w) {
        return Some(n);
    }
    if w == "repeat" {
        return next.and_then(|n| n.parse().ok().or_else(|| parse_number_word(n)));
    }
    let digits = w.trim_end_matches(['x', '×']);
    if digits != w && !digits.is_empty() {
        return digits.parse().ok();
    }
    if let Ok(n) = w.parse::<usize>()
        && matches!(next, Some("times" | "x" | "×"))
    {
        return Some(n);
    }
    None
}

fn describe_failure(ignored: &[String], what: &str) -> String {
    if ignored.is_empty() {
        format!(
            "the sketch has {what}; add a label such as \"pick\", \"place\", \"push\", \"press\", \"lift\", \"pull\" or \"close\""
        )
    } else {
        format!(
            "the sketch has {what}: the words {:?} are not in the built-in vocabulary (pick/grasp/grab, place/put/drop, push/slide, press, lift/raise, pull/open, close, N×, colour names, on/into/to)",
            ignored
        )
    }
}

fn chain_gap(a: &[[f64; 2]], b: &[[f64; 2]]) -> bool {
    let (Some(end), Some(start)) = (a.last(), b.first()) else {
        return false;
    };
    let la: f64 = a.windows(2).map(|w| dist(w[0], w[1])).sum();
    let lb: f64 = b.windows(2).map(|w| dist(w[0], w[1])).sum();
    dist(*end, *start) <= (0.35 * la.min(lb)).clamp(6.0, 30.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crossinstruct_core::domain::{Color, Stroke, TextLabel};

    fn stroke(kind: StrokeKind, points: Vec<[f64; 2]>) -> Stroke {
        Stroke {
            kind,
            points,
            color: Color([255, 0, 0]),
            width: 3.0,
        }
    }

    fn text(t: &str) -> TextLabel {
        TextLabel {
            text: t.into(),
            at: [0.0, 0.0],
            color: Color([255, 255, 255]),
            size: 18.0,
        }
    }

    #[test]
    fn chains_arrows_and_reads_verbs() {
        let sketch = Sketch {
            strokes: vec![
                stroke(
                    StrokeKind::Arrow,
                    vec![[0.0, 100.0], [50.0, 50.0], [100.0, 0.0]],
                ),
                stroke(StrokeKind::Arrow, vec![[98.0, 5.0], [98.0, 40.0]]),
            ],
            texts: vec![text("press 2x")],
        };
        let r = read(&sketch).unwrap();
        assert_eq!(r.verb, Verb::Press);
        assert_eq!(r.repeat, 2);
        assert_eq!(r.paths.len(), 1);
        assert_eq!(r.paths[0].joints.len(), 1);
        assert_eq!(r.paths[0].end(), [98.0, 40.0]);
    }

    #[test]
    fn unknown_words_fail_with_them_named() {
        let sketch = Sketch {
            strokes: vec![stroke(StrokeKind::Arrow, vec![[0.0, 0.0], [10.0, 10.0]])],
            texts: vec![text("juggle")],
        };
        let e = read(&sketch).unwrap_err();
        assert!(e.contains("juggle"), "{e}");
    }

    #[test]
    fn closed_freehand_is_a_region() {
        let pts: Vec<[f64; 2]> = (0..20)
            .map(|i| {
                let a = i as f64 / 19.0 * std::f64::consts::TAU;
                [50.0 + 10.0 * a.cos(), 50.0 + 10.0 * a.sin()]
            })
            .collect();
        let sketch = Sketch {
            strokes: vec![
                stroke(StrokeKind::Freehand, pts),
                stroke(StrokeKind::Arrow, vec![[50.0, 50.0], [90.0, 50.0]]),
            ],
            texts: vec![text("Pick it and place")],
        };
        let r = read(&sketch).unwrap();
        assert_eq!(r.regions.len(), 1);
        assert!((r.regions[0].radius - 10.0).abs() < 0.5);
        assert_eq!(r.verb, Verb::Place);
        assert!(inside(&r.regions[0].outline, [50.0, 50.0]));
    }
}
