//! The geometry of a sketch, as the built-in reasoner reads it: circled regions (ellipses and
//! closed freehand loops) and paths (arrows and open strokes; a stroke that starts where
//! another ends continues it, so an arc to above a button and a short arrow down onto it are
//! one path with a joint). Paths are done in the order they were drawn.

use crossinstruct_core::domain::{Sketch, StrokeKind};
use serde::{Deserialize, Serialize};

/// Why a sketch cannot be read; the message says what to draw.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SketchError {
    #[error(
        "the sketch has no strokes: draw an arrow for the motion (and circle the thing to act on)"
    )]
    NoStrokes,
    #[error("no circle and no arrow could be read from the strokes")]
    Unreadable,
    /// Circles but no path to carry them along; `circles` are the circles' strokes (0-based).
    #[error(
        "the sketch circles something ({}) but has no arrow: draw an arrow from it to where it should go",
        stroke_names(.circles)
    )]
    NoArrow { circles: Vec<usize> },
}

/// "stroke 1, stroke 3": strokes as the operator numbers them.
fn stroke_names(strokes: &[usize]) -> String {
    strokes
        .iter()
        .map(|s| format!("stroke {}", s + 1))
        .collect::<Vec<_>>()
        .join(", ")
}

/// A circled region.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Region {
    /// Index of the stroke in the sketch.
    pub stroke: usize,
    pub centre: [f64; 2],
    /// Mean distance of the outline from its centre, pixels.
    pub radius: f64,
    pub outline: Vec<[f64; 2]>,
}

impl Region {
    /// Whether `p` lies inside the loop, or so close to its centre that it belongs to it.
    pub fn holds(&self, p: [f64; 2]) -> bool {
        inside(&self.outline, p) || dist(self.centre, p) < 1.3 * self.radius
    }
}

/// A drawn path (one stroke or a chain of strokes), from its tail to its head.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Path {
    pub points: Vec<[f64; 2]>,
    /// Indices into `points` where one chained stroke ends and the next begins.
    pub joints: Vec<usize>,
    /// The sketch's strokes this path is made of, in order.
    pub strokes: Vec<usize>,
    /// Whether it ends in an arrowhead (some stroke of it is an arrow).
    pub has_head: bool,
}

impl Path {
    pub fn tail(&self) -> [f64; 2] {
        self.points[0]
    }
    pub fn head(&self) -> [f64; 2] {
        self.points[self.points.len() - 1]
    }
    pub fn length(&self) -> f64 {
        polyline_length(&self.points)
    }
    /// Index of the point of the path nearest to `p`, and its distance.
    pub fn nearest(&self, p: [f64; 2]) -> (usize, f64) {
        self.points
            .iter()
            .enumerate()
            .map(|(i, q)| (i, dist(*q, p)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or((0, f64::INFINITY))
    }
    /// Distance from `p` to the polyline.
    pub fn distance_to(&self, p: [f64; 2]) -> f64 {
        if self.points.len() == 1 {
            return dist(self.points[0], p);
        }
        self.points
            .windows(2)
            .map(|w| segment_distance(w[0], w[1], p))
            .fold(f64::INFINITY, f64::min)
    }
}

/// The geometry of one sketch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Geometry {
    pub regions: Vec<Region>,
    pub paths: Vec<Path>,
}

pub fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

pub fn polyline_length(points: &[[f64; 2]]) -> f64 {
    points.windows(2).map(|w| dist(w[0], w[1])).sum()
}

fn segment_distance(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    dist([a[0] + t * dx, a[1] + t * dy], p)
}

fn centroid(points: &[[f64; 2]]) -> [f64; 2] {
    let n = points.len().max(1) as f64;
    let s = points
        .iter()
        .fold([0.0, 0.0], |a, p| [a[0] + p[0], a[1] + p[1]]);
    [s[0] / n, s[1] / n]
}

/// Whether a point lies inside a hand-drawn loop, or within `slack` pixels of its line: a loop
/// is no outline, and what it circles may cross it by as much as the hand swayed.
pub fn within_loop(poly: &[[f64; 2]], p: [f64; 2], slack: f64) -> bool {
    inside(poly, p)
        || (0..poly.len())
            .any(|i| segment_distance(poly[i], poly[(i + 1) % poly.len()], p) <= slack)
}

/// How far what a loop circles may stick out of it: by as much as a hand sways, a few pixels
/// whatever the loop's size (a larger slack takes in the background round a thin thing).
pub fn loop_slack(radius: f64) -> f64 {
    (0.2 * radius).min(5.0)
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

/// Whether stroke `b` continues stroke `a`: it starts near where `a` ends, relative to their
/// lengths (a hand lifting the pen between two strokes of one motion).
fn continues(a: &[[f64; 2]], b: &[[f64; 2]]) -> bool {
    let (Some(end), Some(start)) = (a.last(), b.first()) else {
        return false;
    };
    let shorter = polyline_length(a).min(polyline_length(b));
    dist(*end, *start) <= (0.35 * shorter).clamp(6.0, 30.0)
}

/// Reads the regions and paths of a sketch. Errors say what to draw.
pub fn read(sketch: &Sketch) -> Result<Geometry, SketchError> {
    if sketch.strokes.is_empty() {
        return Err(SketchError::NoStrokes);
    }
    let mut regions = Vec::new();
    let mut open: Vec<(usize, Vec<[f64; 2]>, bool)> = Vec::new();
    for (index, stroke) in sketch.strokes.iter().enumerate() {
        let pts = &stroke.points;
        let len = polyline_length(pts);
        let closed_freehand = stroke.kind == StrokeKind::Freehand
            && pts.len() >= 6
            && len > 0.0
            && dist(pts[0], pts[pts.len() - 1]) < 0.2 * len;
        if stroke.kind == StrokeKind::Ellipse || closed_freehand {
            let c = centroid(pts);
            let radius = pts.iter().map(|p| dist(*p, c)).sum::<f64>() / pts.len().max(1) as f64;
            regions.push(Region {
                stroke: index,
                centre: c,
                radius,
                outline: pts.clone(),
            });
        } else if pts.len() >= 2 && len > 0.0 {
            open.push((index, pts.clone(), stroke.kind == StrokeKind::Arrow));
        }
    }
    // Chains: each starts at a stroke nothing continues into, and takes the strokes that
    // continue it in turn.
    let mut used = vec![false; open.len()];
    let mut chains: Vec<Path> = Vec::new();
    let start_chain = |i: usize, used: &mut Vec<bool>| {
        used[i] = true;
        let mut path = Path {
            points: open[i].1.clone(),
            joints: Vec::new(),
            strokes: vec![open[i].0],
            has_head: open[i].2,
        };
        while let Some(j) =
            (0..open.len()).find(|&j| !used[j] && continues(&path.points, &open[j].1))
        {
            used[j] = true;
            path.joints.push(path.points.len() - 1);
            path.points.extend(open[j].1.iter().copied());
            path.strokes.push(open[j].0);
            path.has_head |= open[j].2;
        }
        path
    };
    for i in 0..open.len() {
        let fed = (0..open.len()).any(|j| j != i && continues(&open[j].1, &open[i].1));
        if !used[i] && !fed {
            let p = start_chain(i, &mut used);
            chains.push(p);
        }
    }
    // Strokes left over (a cycle of continuations) make chains of their own.
    for i in 0..open.len() {
        if !used[i] {
            let p = start_chain(i, &mut used);
            chains.push(p);
        }
    }
    if regions.is_empty() && chains.is_empty() {
        return Err(SketchError::Unreadable);
    }
    // Paths are done in the order they were drawn (one that continues another is already part
    // of it).
    chains.sort_by_key(|c| c.strokes[0]);
    let paths = chains;
    Ok(Geometry { regions, paths })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crossinstruct_core::domain::{Color, Stroke};

    #[test]
    fn a_loop_holds_what_sticks_out_of_it_by_its_slack_and_no_more() {
        // A loop of radius 20 px round (100, 100): its slack is 4 px.
        let circle: Vec<[f64; 2]> = (0..36)
            .map(|k| {
                let a = std::f64::consts::TAU * k as f64 / 36.0;
                [100.0 + 20.0 * a.cos(), 100.0 + 20.0 * a.sin()]
            })
            .collect();
        let slack = loop_slack(20.0);
        assert_eq!(slack, 4.0);
        assert!(within_loop(&circle, [100.0, 100.0], slack));
        // 3 px outside the line (the chords sit at most 0.08 px inside the circle).
        assert!(within_loop(&circle, [123.0, 100.0], slack));
        assert!(!within_loop(&circle, [125.0, 100.0], slack));
        // However large the loop, no more than a hand's sway.
        assert_eq!(loop_slack(200.0), 5.0);
    }

    fn stroke(kind: StrokeKind, points: Vec<[f64; 2]>) -> Stroke {
        Stroke {
            kind,
            points,
            color: Color([255, 0, 0]),
            width: 3.0,
        }
    }

    fn sketch(strokes: Vec<Stroke>) -> Sketch {
        Sketch {
            strokes,
            texts: Vec::new(),
        }
    }

    #[test]
    fn a_stroke_starting_where_another_ends_continues_it() {
        let g = read(&sketch(vec![
            stroke(
                StrokeKind::Arrow,
                vec![[0.0, 100.0], [50.0, 50.0], [100.0, 0.0]],
            ),
            stroke(StrokeKind::Arrow, vec![[98.0, 5.0], [98.0, 40.0]]),
        ]))
        .unwrap();
        assert_eq!(g.paths.len(), 1);
        assert_eq!(g.paths[0].joints, vec![2]);
        assert_eq!(g.paths[0].head(), [98.0, 40.0]);
        assert_eq!(g.paths[0].strokes, vec![0, 1]);
    }

    #[test]
    fn paths_are_done_in_the_order_drawn() {
        let g = read(&sketch(vec![
            stroke(StrokeKind::Arrow, vec![[0.0, 0.0], [100.0, 0.0]]),
            stroke(StrokeKind::Arrow, vec![[300.0, 300.0], [400.0, 300.0]]),
            stroke(
                StrokeKind::Ellipse,
                vec![[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]],
            ),
            stroke(StrokeKind::Arrow, vec![[0.0, 200.0], [0.0, 300.0]]),
        ]))
        .unwrap();
        let strokes: Vec<usize> = g.paths.iter().map(|p| p.strokes[0]).collect();
        assert_eq!(strokes, vec![0, 1, 3]);
        assert_eq!(g.regions[0].stroke, 2);
    }

    #[test]
    fn closed_freehand_is_a_region_and_holds_its_inside() {
        let pts: Vec<[f64; 2]> = (0..20)
            .map(|i| {
                let a = i as f64 / 19.0 * std::f64::consts::TAU;
                [50.0 + 10.0 * a.cos(), 50.0 + 10.0 * a.sin()]
            })
            .collect();
        let g = read(&sketch(vec![
            stroke(StrokeKind::Freehand, pts),
            stroke(StrokeKind::Arrow, vec![[50.0, 50.0], [90.0, 50.0]]),
        ]))
        .unwrap();
        assert_eq!(g.regions.len(), 1);
        assert!((g.regions[0].radius - 10.0).abs() < 0.5);
        assert!(g.regions[0].holds([50.0, 50.0]));
        assert!(!g.regions[0].holds([80.0, 50.0]));
    }

    #[test]
    fn an_empty_sketch_says_what_to_draw() {
        let e = read(&sketch(Vec::new())).unwrap_err().to_string();
        assert!(e.contains("draw an arrow"), "{e}");
    }
}
