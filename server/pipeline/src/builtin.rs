//! The built-in backends, the default: deterministic, offline and fast.
//!
//! - [`BuiltinPointer`] finds each keypoint by its exemplar (the patch of the instruction image
//!   under the sketch) with multi-scale NCC, plus the colour named in the label, then picks one
//!   candidate per view that triangulates consistently (epipolar agreement, inside the workspace).
//!   A named colour also narrows the search to the connected regions of that colour: a region
//!   no appearance peak fell on (a cup half hidden by the arm) is a candidate too, a region
//!   shaped like the exemplar's own scores higher (a handle, not the gripper's black fingers),
//!   and an object is placed by its region rather than by the peak. A placed object and its
//!   destination are chosen together, never on one region (the standing yellow cup is not the
//!   flat yellow plate it goes on).
//! - [`BuiltinReasoner`] reads the sketch geometry and vocabulary ([`crate::sketch`]), names the
//!   keypoints, builds the motion in 3D around the lifted keypoints (approach, contact, carry,
//!   release) keeping the sketch's shape, and draws it into every view by projection, so the
//!   per-view trajectories agree by construction. Free-space points of the sketch (an arrow's end
//!   in the air, the corner of a chained arrow) are transferred to the view most like the
//!   instruction image and lifted with a plane constraint: horizontal motions keep their height,
//!   vertical ones stay on the vertical through their object. A place sketched as several
//!   circles with an arrow each is one pick-and-place per circle; an arrow drawn along a
//!   coloured mark with no circle (a line to saw along) follows the mark, whose ends the
//!   pointer finds by its colour in every view; a drop whose arrow ends in the air above a ring
//!   of a colour seen nowhere else (a hoop) goes through the ring's middle, found by colour.

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

use crossinstruct_core::camera::Camera;
use crossinstruct_core::domain::Workspace;
use crossinstruct_core::lift::{LiftOptions, Lifter, Observation};
use crossinstruct_core::plan::{Keypoint, PointedPixel, Stage};
use crossinstruct_core::trajectory::orientation_from_axes;
use futures::future::BoxFuture;
use nalgebra::{Point2, Point3, Vector3};
use serde_json::{Value, json};

use crate::PipelineError;
use crate::backend::{
    Context, DrawInput, DrawingOut, KeypointSpec, OrientInput, OrientingOut, Pointer, PointingOut,
    Reasoner, ReasoningOut,
};
use crate::imaging::Rgb;
use crate::matching::{self, Candidate, Choice, ColourRegions, Prepared, Query};
use crate::sketch::{self, Reading, Verb};

pub const POINTER_NAME: &str = "builtin-pointer";
pub const REASONER_NAME: &str = "builtin-reasoner";

/// Approach height above a contact point, metres.
const HOVER: f64 = 0.10;
/// How far a press goes past the pressed surface, metres (the controller stops when blocked).
const PRESS_DEPTH: f64 = 0.11;
/// A pushed object whose centre stands at least this high above the floor, and at most
/// `GRASP_MAX_HEIGHT`, is grasped and slid; lower (flat) ones are pushed from behind. Well
/// below the centre of a 5 cm block (2.5 cm), so that a few millimetres of lifting error do not
/// decide between the two (sliding a grasped block is exact; pushing from behind is not).
const GRASP_MIN_HEIGHT: f64 = 0.015;
const GRASP_MAX_HEIGHT: f64 = 0.12;
/// How far a close pushes past the arrow's end, metres (a closed drawer stops the hand, as a
/// pressed surface does).
const CLOSE_OVERTRAVEL: f64 = 0.03;

/// Search level for an exemplar of this radius: about 5 px at the coarse level (coarser loses
/// the weaker cross-view matches on the fixtures), refined at full resolution afterwards.
fn coarse_factor(radius: f64) -> usize {
    ((radius / 5.0).round() as usize).clamp(1, 4)
}

fn default_radius(ctx: &Context<'_>, instruction: usize) -> f64 {
    let img = &ctx.instructions[instruction];
    0.03 * img.width.max(img.height) as f64
}

#[derive(Default)]
pub struct BuiltinPointer;

struct Exemplar {
    instruction: usize,
    uv: [f64; 2],
    radius: f64,
}

fn exemplar_of(spec: &KeypointSpec) -> Option<Exemplar> {
    let e = spec.metadata.get("exemplar")?;
    let uv = e.get("uv")?.as_array()?;
    Some(Exemplar {
        instruction: e.get("instruction").and_then(Value::as_u64).unwrap_or(0) as usize,
        uv: [uv.first()?.as_f64()?, uv.get(1)?.as_f64()?],
        radius: e.get("radius_px").and_then(Value::as_f64).unwrap_or(14.0),
    })
}

fn colour_of(spec: &KeypointSpec) -> Option<String> {
    if let Some(c) = spec.metadata.get("colour").and_then(Value::as_str) {
        return Some(c.to_string());
    }
    let lower = spec.label.to_lowercase();
    sketch::COLOURS
        .iter()
        .find(|c| {
            lower
                .split(|ch: char| !ch.is_alphanumeric())
                .any(|w| w == **c)
        })
        .map(|c| c.to_string())
}

/// The images of one pointing round at the resolutions the search asks for, each prepared
/// (box-filtered, integral tables) once however many keypoints and exemplar sizes use it, and
/// their regions of each colour a keypoint names.
#[derive(Default)]
struct Levels {
    prepared: std::sync::Mutex<HashMap<(Source, usize, usize), Arc<Prepared>>>,
    regions: std::sync::Mutex<HashMap<RegionsKey, Option<Arc<ColourRegions>>>>,
}

/// An image (source and index) and a colour name.
type RegionsKey = (Source, usize, String);

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Source {
    View,
    Instruction,
}

impl Levels {
    fn get(&self, ctx: &Context<'_>, source: Source, index: usize, factor: usize) -> Arc<Prepared> {
        cached(&self.prepared, (source, index, factor), || {
            let image = match source {
                Source::View => &ctx.views[index],
                Source::Instruction => &ctx.instructions[index],
            };
            Arc::new(Prepared::new(image, factor))
        })
    }

    /// The regions of a named colour in an image, found once per pointing round; `None` for a
    /// name the colour table does not know.
    fn regions(
        &self,
        ctx: &Context<'_>,
        source: Source,
        index: usize,
        colour: &str,
    ) -> Option<Arc<ColourRegions>> {
        cached(&self.regions, (source, index, colour.to_string()), || {
            let range = matching::colour_range(colour)?;
            Some(Arc::new(ColourRegions::new(
                &self.get(ctx, source, index, 1),
                &range,
            )))
        })
    }
}

/// The value stored under `key`, made on a miss outside the lock, so the per-view threads do
/// not queue behind each other's work (if two make it at once, the first stored is kept).
fn cached<K: Eq + std::hash::Hash, V: Clone>(
    map: &std::sync::Mutex<HashMap<K, V>>,
    key: K,
    make: impl FnOnce() -> V,
) -> V {
    let lock = || map.lock().unwrap_or_else(|p| p.into_inner());
    let hit = lock().get(&key).cloned();
    if let Some(v) = hit {
        return v;
    }
    let made = make();
    lock().entry(key).or_insert(made).clone()
}

/// Per-view candidates of one keypoint. Targets (what an arrow ends on) are searched with two
/// exemplar sizes: the arrow's tip may sit on a small marker or on part of a large object.
fn search(ctx: &Context<'_>, levels: &Levels, spec: &KeypointSpec) -> Option<Vec<Vec<Candidate>>> {
    let exemplar = exemplar_of(spec).filter(|e| e.instruction < ctx.instructions.len());
    let colour = colour_of(spec);
    if exemplar.is_none() && colour.is_none() {
        return None;
    }
    let role = spec.metadata.get("role").and_then(Value::as_str);
    let is_target = role == Some("target");
    // An object's circle is on the thing; where on its colour region, in the instruction image.
    let anchor = match (&exemplar, &colour) {
        (Some(e), Some(c)) if role == Some("object") => levels
            .regions(ctx, Source::Instruction, e.instruction, c)
            .and_then(|r| {
                let centre = r.centre(r.region_at(e.uv)?)?;
                Some([e.uv[0] - centre[0], e.uv[1] - centre[1]])
            }),
        _ => None,
    };
    // The shape of the thing's colour region in the instruction image, next to the sketch.
    let shape = match (&exemplar, &colour) {
        (Some(e), Some(c)) => levels
            .regions(ctx, Source::Instruction, e.instruction, c)
            .and_then(|r| r.shape(r.region_near(e.uv, 0.6 * e.radius)?)),
        _ => None,
    };
    let base = exemplar.as_ref().map(|e| e.radius).unwrap_or(10.0);
    let radii: Vec<f64> = if is_target && exemplar.is_some() {
        vec![base, 2.0 * base]
    } else {
        vec![base]
    };
    let mut per_view: Vec<Vec<Candidate>> = vec![Vec::new(); ctx.views.len()];
    for radius in radii {
        let factor = coarse_factor(radius);
        let ins = exemplar.as_ref().map(|e| {
            (
                levels.get(ctx, Source::Instruction, e.instruction, 1),
                levels.get(ctx, Source::Instruction, e.instruction, factor),
            )
        });
        // Views are searched on their own threads: the search is pure CPU work on shared,
        // read-only images.
        let found: Vec<Vec<Candidate>> = std::thread::scope(|scope| {
            let handles: Vec<_> = (0..ctx.views.len())
                .map(|v| {
                    let (ins, exemplar, colour) = (&ins, &exemplar, &colour);
                    scope.spawn(move || {
                        let full = levels.get(ctx, Source::View, v, 1);
                        let coarse = levels.get(ctx, Source::View, v, factor);
                        let regions = colour
                            .as_deref()
                            .filter(|_| exemplar.is_some())
                            .and_then(|c| levels.regions(ctx, Source::View, v, c));
                        let query = Query {
                            exemplar: match (ins, exemplar) {
                                (Some((f, c)), Some(e)) => Some((&**f, &**c, e.uv, radius)),
                                _ => None,
                            },
                            colour: colour.as_deref(),
                            regions: regions.as_deref(),
                            anchor,
                            shape,
                        };
                        matching::candidates(&query, &full, &coarse)
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().unwrap_or_default())
                .collect()
        });
        for (v, c) in found.into_iter().enumerate() {
            per_view[v].extend(c);
        }
    }
    for c in &mut per_view {
        c.sort_by(|a, b| b.score.total_cmp(&a.score));
    }
    Some(per_view)
}

/// A keypoint found by search: its candidates per view and the choice among them.
type Searched = (Vec<Vec<Candidate>>, Choice);

/// Points every keypoint; `consistent` adds the cross-view choice (off for the `vlm_only`
/// ablation, where the reasoner locates things on its own, view by view).
pub fn point_all(
    ctx: &Context<'_>,
    keypoints: &[KeypointSpec],
    consistent: bool,
) -> Result<PointingOut, PipelineError> {
    let sigma = ctx.input.options.pixel_sigma;
    let views = ctx.views.len();
    let levels = Levels::default();
    let marks = mark_ends_in_views(ctx, &levels, keypoints, consistent);
    let mut out = PointingOut {
        pixels: vec![vec![None; views]; keypoints.len()],
        scales: vec![vec![None; views]; keypoints.len()],
    };
    let mut searched: Vec<Option<Searched>> = vec![None; keypoints.len()];
    for (i, spec) in keypoints.iter().enumerate() {
        ctx.check_cancelled()?;
        if let Some(pixels) = marks.get(&i) {
            out.pixels[i] = pixels.clone();
            continue;
        }
        if let Some(range) = spec
            .metadata
            .get("colour_blob")
            .and_then(Value::as_str)
            .and_then(matching::colour_range)
        {
            out.pixels[i] = (0..views)
                .map(|v| {
                    matching::colour_blob_centre(&levels.get(ctx, Source::View, v, 1), &range).map(
                        |uv| PointedPixel {
                            uv,
                            confidence: 1.0,
                        },
                    )
                })
                .collect();
            continue;
        }
        if spec.metadata.get("point").and_then(Value::as_bool) == Some(false) {
            continue;
        }
        let Some(per_view) = search(ctx, &levels, spec) else {
            continue;
        };
        let choice = if consistent {
            matching::choose(
                &ctx.cameras,
                &per_view,
                ctx.input.scene.workspace.as_ref(),
                sigma,
            )
        } else {
            per_view
                .iter()
                .map(|c| {
                    c.first()
                        .copied()
                        .filter(|c| c.score >= matching::VISIBLE_THRESHOLD)
                })
                .collect()
        };
        searched[i] = Some((per_view, choice));
    }
    if consistent {
        for (object, spec) in keypoints.iter().enumerate() {
            let target = spec.metadata.get("goes_to").and_then(Value::as_u64);
            let Some(target) = target.map(|t| t as usize).filter(|&t| t < keypoints.len()) else {
                continue;
            };
            if let Some((o, t)) = choose_apart(ctx, &levels, keypoints, &searched, object, target) {
                for (i, choice) in [(object, o), (target, t)] {
                    if let Some(s) = searched[i].as_mut() {
                        s.1 = choice;
                    }
                }
            }
        }
    }
    for (i, found) in searched.iter().enumerate() {
        let Some((_, choice)) = found else { continue };
        // A score's best is 1, or more when a colour is named (its weight and the region's
        // shape): confidences on one scale, so the view that matched best stays the best (the
        // reasoner draws free space through it) instead of tying at 1.
        let best = if colour_of(&keypoints[i]).is_some() {
            1.0 + matching::COLOUR_WEIGHT + matching::SHAPE_WEIGHT
        } else {
            1.0
        };
        out.pixels[i] = choice
            .iter()
            .map(|c| {
                c.map(|c| PointedPixel {
                    uv: c.uv,
                    confidence: (c.score / best).clamp(0.0, 1.0),
                })
            })
            .collect();
        out.scales[i] = choice.iter().map(|c| c.map(|c| c.scale)).collect();
    }
    Ok(out)
}

/// How many cross-view choices of each keypoint [`choose_apart`] weighs against each other.
const APART_CHOICES: usize = 12;
/// The choices for a placed object of a named colour and its destination, made together when
/// their own choices share a region of the object's colour in some view (the pointer took the
/// yellow plate for the yellow cup, or the cup for the plate): of the pairs of each one's best
/// cross-view choices that are on different regions in every view, the one with the largest
/// summed value. `None` when there is no colour to go by, they are already apart, or no pair is.
fn choose_apart(
    ctx: &Context<'_>,
    levels: &Levels,
    keypoints: &[KeypointSpec],
    searched: &[Option<Searched>],
    object: usize,
    target: usize,
) -> Option<(Choice, Choice)> {
    let colour = colour_of(&keypoints[object])?;
    let ((object_views, object_choice), (target_views, target_choice)) =
        (searched[object].as_ref()?, searched[target].as_ref()?);
    let (object_exemplar, target_exemplar) = (
        exemplar_of(&keypoints[object])?,
        exemplar_of(&keypoints[target])?,
    );
    let regions: Vec<Option<Arc<ColourRegions>>> = (0..ctx.views.len())
        .map(|v| levels.regions(ctx, Source::View, v, &colour))
        .collect();
    let on = |r: &ColourRegions, c: &Candidate, e: &Exemplar| {
        r.region_near(c.uv, 0.6 * e.radius * c.scale)
    };
    let apart = |o: &Choice, t: &Choice| {
        o.iter()
            .zip(t)
            .zip(&regions)
            .all(|((a, b), r)| match (a, b, r) {
                (Some(a), Some(b), Some(r)) => {
                    let x = on(r, a, &object_exemplar);
                    x.is_none() || x != on(r, b, &target_exemplar)
                }
                _ => true,
            })
    };
    if apart(object_choice, target_choice) {
        return None;
    }
    let workspace = ctx.input.scene.workspace.as_ref();
    let sigma = ctx.input.options.pixel_sigma;
    let rank = |views| matching::ranked(&ctx.cameras, views, workspace, sigma, APART_CHOICES);
    let (objects, targets) = (rank(object_views), rank(target_views));
    objects
        .iter()
        .flat_map(|o| targets.iter().map(move |t| (o, t)))
        .filter(|(o, t)| apart(&o.1, &t.1))
        .max_by(|a, b| (a.0.0 + a.1.0).total_cmp(&(b.0.0 + b.1.0)))
        .map(|(o, t)| (o.1.clone(), t.1.clone()))
}

/// The pixels of keypoints that are the ends of a coloured mark (`mark_end` metadata), found
/// by the mark's colour in every view, by keypoint index. With `consistent`, the two ends are
/// told apart the same way in every view: each view's pairing with the first view is the one
/// that triangulates. Without it (the `vlm_only` ablation, no cross-view reasoning), each view
/// on its own calls the end further left the first.
fn mark_ends_in_views(
    ctx: &Context<'_>,
    levels: &Levels,
    keypoints: &[KeypointSpec],
    consistent: bool,
) -> HashMap<usize, Vec<Option<PointedPixel>>> {
    let mut found = HashMap::new();
    let mark = |i: usize| -> Option<(String, u64)> {
        let m = keypoints[i].metadata.get("mark_end")?;
        Some((
            m.get("colour")?.as_str()?.to_string(),
            m.get("end")?.as_u64()?,
        ))
    };
    for first in 0..keypoints.len() {
        let Some((colour, 0)) = mark(first) else {
            continue;
        };
        let Some(second) = (0..keypoints.len()).find(|&j| mark(j) == Some((colour.clone(), 1)))
        else {
            continue;
        };
        let Some(range) = matching::colour_range(&colour) else {
            continue;
        };
        let ends: Vec<Option<[[f64; 2]; 2]>> = (0..ctx.views.len())
            .map(|v| matching::mark_ends(&levels.get(ctx, Source::View, v, 1), &range))
            .collect();
        let Some(reference) = ends.iter().position(Option::is_some) else {
            continue;
        };
        let pixel = |uv: [f64; 2]| {
            Some(PointedPixel {
                uv,
                confidence: 1.0,
            })
        };
        let (mut a, mut b) = (vec![None; ctx.views.len()], vec![None; ctx.views.len()]);
        let [r0, r1] = ends[reference].unwrap_or_default();
        a[reference] = pixel(r0);
        b[reference] = pixel(r1);
        for (v, e) in ends.iter().enumerate() {
            let Some([e0, e1]) = *e else { continue };
            if v == reference {
                continue;
            }
            // Keep the pairing whose two ends both lift with the smaller reprojection error.
            let error = |x: [f64; 2], y: [f64; 2]| {
                let mut pair = vec![None; ctx.views.len()];
                pair[reference] = pixel(x);
                pair[v] = pixel(y);
                reprojection_px(ctx, &pair)
            };
            let straight = if consistent {
                error(r0, e0) + error(r1, e1) <= error(r0, e1) + error(r1, e0)
            } else {
                (e0[0] <= e1[0]) == (r0[0] <= r1[0])
            };
            let (x, y) = if straight { (e0, e1) } else { (e1, e0) };
            a[v] = pixel(x);
            b[v] = pixel(y);
        }
        found.insert(first, a);
        found.insert(second, b);
    }
    found
}

/// Reprojection error (px) of lifting one keypoint's pixels; infinite when they do not lift.
fn reprojection_px(ctx: &Context<'_>, pixels: &[Option<PointedPixel>]) -> f64 {
    let obs: Vec<Option<Observation>> = pixels
        .iter()
        .map(|p| p.map(|p| Observation::isotropic(Point2::new(p.uv[0], p.uv[1]), 1.0)))
        .collect();
    Lifter::new()
        .lift(&ctx.cameras, &obs, &LiftOptions::default(), 0)
        .map_or(f64::INFINITY, |p| p.reprojection_error_px)
}

impl Pointer for BuiltinPointer {
    fn name(&self) -> String {
        POINTER_NAME.into()
    }

    fn point<'a>(
        &'a self,
        ctx: &'a Context<'_>,
        keypoints: &'a [KeypointSpec],
    ) -> BoxFuture<'a, Result<PointingOut, PipelineError>> {
        Box::pin(async move {
            let started = Instant::now();
            let out = point_all(ctx, keypoints, true)?;
            ctx.record_builtin(
                Stage::Pointing,
                POINTER_NAME,
                json!({"keypoints": keypoints, "views": ctx.input.scene.views.iter().map(|v| &v.image.sha256).collect::<Vec<_>>()}),
                serde_json::to_value(&out).unwrap_or(Value::Null),
                started,
            );
            Ok(out)
        })
    }
}

#[derive(Default)]
pub struct BuiltinReasoner;

/// The roles of the keypoints the built-in reasoner names (indices into the keypoint list).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct Roles {
    verb: Verb,
    repeat: usize,
    instruction: usize,
    /// The circled object acted on.
    object: Option<usize>,
    /// The thing at the path's start when it is not the object (normally the gripper).
    start: Option<usize>,
    /// The path's end.
    target: Option<usize>,
    /// Corners of a chained path, in free space.
    vias: Vec<usize>,
    /// Radius of the circled region, instruction pixels.
    region_radius_px: Option<f64>,
    /// Further (object, target) pairs of a place instruction with one arrow per object ("put
    /// each cup on its plate"), done in turn after the first.
    #[serde(default)]
    more: Vec<(usize, usize)>,
    understood: Vec<String>,
}

fn spec(
    label: String,
    role: &str,
    instruction: usize,
    uv: [f64; 2],
    radius: f64,
    point: bool,
    colour: Option<&str>,
) -> KeypointSpec {
    let mut metadata = serde_json::Map::new();
    metadata.insert("role".into(), json!(role));
    metadata.insert("instruction_uv".into(), json!(uv));
    if point {
        metadata.insert(
            "exemplar".into(),
            json!({"instruction": instruction, "uv": uv, "radius_px": radius}),
        );
    } else {
        metadata.insert("point".into(), json!(false));
    }
    if let Some(c) = colour {
        metadata.insert("colour".into(), json!(c));
    }
    KeypointSpec { label, metadata }
}

/// Colours an object can be told apart by. White and gray are backgrounds, tables and walls;
/// black is a thing's colour too (a drawer's handle) where it covers little of the image.
const OBJECT_COLOURS: [&str; 10] = [
    "red", "green", "blue", "yellow", "orange", "purple", "pink", "brown", "cyan", "black",
];

/// An instruction image's colours, as the reasoner reads them: the image prepared once, and how
/// many of its pixels have each object colour. A colour covering a good part of the whole image
/// is the table or the floor, never an object's.
struct Palette {
    image: Prepared,
    /// `(name, range, pixels of it in the whole image)` for the colours that are not background.
    objects: Vec<(&'static str, matching::ColourRange, usize)>,
}

impl Palette {
    fn of(image: &Rgb) -> Palette {
        let image = Prepared::new(image, 1);
        let named: Vec<(&'static str, matching::ColourRange)> = OBJECT_COLOURS
            .iter()
            .filter_map(|name| Some((*name, matching::colour_range(name)?)))
            .collect();
        let ranges: Vec<matching::ColourRange> = named.iter().map(|(_, r)| *r).collect();
        let counts = matching::colour_counts(&image, &ranges);
        let background = 0.15 * (image.w * image.h) as f64;
        let objects = named
            .into_iter()
            .zip(counts)
            .filter(|(_, count)| (*count as f64) < background)
            .map(|((name, range), count)| (name, range, count))
            .collect();
        Palette { image, objects }
    }

    /// The colour at the centre of a sketched keypoint, when one object colour clearly
    /// dominates there: the reasoner names what it sees ("the red object"), so the pointer can
    /// tell apart objects of one shape (four cups, four plates).
    fn seen(&self, uv: [f64; 2], radius: f64) -> Option<&'static str> {
        let mut fractions: Vec<(f64, &str)> = self
            .objects
            .iter()
            .map(|(name, range, _)| {
                (
                    matching::colour_fraction(&self.image, uv, radius, range),
                    *name,
                )
            })
            .collect();
        fractions.sort_by(|a, b| b.0.total_cmp(&a.0));
        match fractions.as_slice() {
            [(best, name), (second, _), ..] if *best >= 0.25 && *best >= 2.0 * second => Some(name),
            _ => None,
        }
    }

    /// The colour of a ring (a hoop) just below `tip` (within three radii, straight down the
    /// image) when nothing coloured is at the tip itself, that colour is seen only there (nearly
    /// all the image's pixels of it lie within three radii of where it was met) and the thing is
    /// hollow (its centre is not of its colour): dropping "into" it means through its middle. A
    /// solid thing under the tip (a peg) keeps the arrow's end as the target, released above its
    /// top.
    fn ring_below(&self, tip: [f64; 2], radius: f64) -> Option<&'static str> {
        if self.seen(tip, 0.5 * radius).is_some() {
            return None;
        }
        let step = (radius / 4.0).max(1.0);
        let (met, name) = (1..=12).find_map(|k| {
            let p = [tip[0], tip[1] + step * k as f64];
            self.seen(p, 0.3 * radius).map(|c| (p, c))
        })?;
        let (_, range, total) = self.objects.iter().find(|(n, _, _)| *n == name)?;
        let (near, _) = matching::colour_pixels(&self.image, met, 3.0 * radius, range);
        let centre = matching::colour_blob_centre(&self.image, range)?;
        let (at_centre, _) =
            matching::colour_pixels(&self.image, centre, (0.15 * radius).max(2.0), range);
        (*total > 0 && near as f64 >= 0.8 * *total as f64 && at_centre == 0).then_some(name)
    }

    /// The colour of a mark a drawn path runs along, if one object colour lies within a few
    /// pixels of nearly all of the path.
    fn traced(&self, path: &[[f64; 2]]) -> Option<&'static str> {
        // Samples every 2 px along the path.
        let mut samples = Vec::new();
        for w in path.windows(2) {
            let n = (sketch::dist(w[0], w[1]) / 2.0).ceil().max(1.0) as usize;
            for k in 0..n {
                let f = k as f64 / n as f64;
                samples.push([
                    w[0][0] + (w[1][0] - w[0][0]) * f,
                    w[0][1] + (w[1][1] - w[0][1]) * f,
                ]);
            }
        }
        if samples.len() < 5 {
            return None;
        }
        self.objects
            .iter()
            .map(|(name, range, _)| {
                let near = samples
                    .iter()
                    .filter(|p| matching::colour_pixels(&self.image, **p, 4.0, range).0 > 0)
                    .count();
                (near as f64 / samples.len() as f64, *name)
            })
            .filter(|(f, _)| *f >= 0.8)
            .max_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, name)| name)
    }
}

fn reason_builtin(ctx: &Context<'_>) -> Result<(ReasoningOut, Reading), PipelineError> {
    let mut errors = Vec::new();
    for (index, instruction) in ctx.input.instructions.iter().enumerate() {
        let reading = match sketch::read(&instruction.sketch) {
            Ok(r) => r,
            Err(e) => {
                errors.push(format!(
                    "instruction {index} ({:?}): {e}",
                    instruction.title
                ));
                continue;
            }
        };
        let default_r = default_radius(ctx, index);
        let colour_near = |p: [f64; 2]| -> Option<String> {
            reading
                .colours
                .iter()
                .min_by(|a, b| sketch::dist(a.1, p).total_cmp(&sketch::dist(b.1, p)))
                .map(|c| c.0.clone())
        };
        // Read once per instruction image, and only when a reading below needs it.
        let palette = std::cell::OnceCell::new();
        let palette = || {
            palette
                .get_or_init(|| ctx.instructions.get(index).map(Palette::of))
                .as_ref()
        };
        // With no colour words at all, a circled object is named by the colour seen under its
        // circle, and a target by the colour under its arrow's end, as a person describing the
        // sketch would ("the black handle", "the yellow plate").
        let names_by_sight = reading.colours.is_empty();
        let seen = |uv: [f64; 2]| {
            names_by_sight
                .then(palette)
                .flatten()
                .and_then(|p| p.seen(uv, 0.5 * default_r))
                .map(str::to_string)
        };
        // The object a circle marks, named by its colour (from the labels, else as seen) when
        // there is one, else `unnamed`.
        let circled = |r: &sketch::Region, unnamed: String| {
            let colour = colour_near(r.centre).or_else(|| seen(r.centre));
            spec(
                colour
                    .as_ref()
                    .map_or(unnamed, |c| format!("the {c} object")),
                "object",
                index,
                r.centre,
                r.radius.clamp(0.6 * default_r, 2.0 * default_r),
                true,
                colour.as_deref(),
            )
        };
        let mut keypoints = Vec::new();
        let mut roles = Roles {
            verb: reading.verb,
            repeat: reading.repeat,
            instruction: index,
            object: None,
            start: None,
            target: None,
            vias: Vec::new(),
            region_radius_px: None,
            more: Vec::new(),
            understood: reading.understood.clone(),
        };
        let path = reading.paths.first();
        // The region the path starts in, or else the one nearest the path's start.
        let region = match path {
            Some(p) => reading
                .regions
                .iter()
                .filter(|r| {
                    sketch::inside(&r.outline, p.start())
                        || sketch::dist(r.centre, p.start()) < 1.3 * r.radius
                })
                .min_by(|a, b| {
                    sketch::dist(a.centre, p.start()).total_cmp(&sketch::dist(b.centre, p.start()))
                })
                .or_else(|| reading.regions.first()),
            None => reading.regions.first(),
        };
        let path_starts_in_region = match (path, region) {
            (Some(p), Some(r)) => {
                sketch::inside(&r.outline, p.start())
                    || sketch::dist(r.centre, p.start()) < 1.3 * r.radius
            }
            _ => false,
        };
        if let Some(r) = region {
            roles.object = Some(keypoints.len());
            roles.region_radius_px = Some(r.radius);
            keypoints.push(circled(r, "the circled object".into()));
        }
        // A path drawn along a coloured mark (a line on the table) with no circle and no verb
        // means: along that mark. Its ends are found by colour in every view.
        let traced = match (path, region, reading.verb) {
            (Some(p), None, Verb::Move) => palette().and_then(|pal| pal.traced(&p.points)),
            _ => None,
        };
        if let (Some(p), Some(colour)) = (path, traced) {
            roles.start = Some(keypoints.len());
            for (end, (label, role, uv)) in [
                (format!("one end of the {colour} mark"), "start", p.start()),
                (
                    format!("the other end of the {colour} mark"),
                    "target",
                    p.end(),
                ),
            ]
            .into_iter()
            .enumerate()
            {
                let mut k = spec(label, role, index, uv, default_r, true, Some(colour));
                k.metadata
                    .insert("mark_end".into(), json!({"colour": colour, "end": end}));
                keypoints.push(k);
            }
            roles.target = Some(keypoints.len() - 1);
        } else if let Some(p) = path {
            if !path_starts_in_region {
                // A path from outside any circle starts at the robot's hand, unless there is no
                // circle and the verb acts on an object: then the path starts on that object.
                let acts_on_start = region.is_none()
                    && matches!(
                        reading.verb,
                        Verb::Pick | Verb::Place | Verb::Push | Verb::Pull | Verb::Lift
                    );
                if acts_on_start {
                    roles.object = Some(keypoints.len());
                    let colour = colour_near(p.start());
                    keypoints.push(spec(
                        colour
                            .as_ref()
                            .map(|c| format!("the {c} object"))
                            .unwrap_or_else(|| "the object at the arrow's start".into()),
                        "object",
                        index,
                        p.start(),
                        default_r,
                        true,
                        colour.as_deref(),
                    ));
                } else {
                    roles.start = Some(keypoints.len());
                    keypoints.push(spec(
                        "the gripper".into(),
                        "start",
                        index,
                        p.start(),
                        default_r * 1.2,
                        true,
                        None,
                    ));
                }
            }
            for (j, joint) in p.joints.iter().enumerate() {
                roles.vias.push(keypoints.len());
                keypoints.push(spec(
                    format!("waypoint {} of the drawn path (free space)", j + 1),
                    "via",
                    index,
                    *joint,
                    default_r,
                    false,
                    None,
                ));
            }
            roles.target = Some(keypoints.len());
            let on_object = reading.verb == Verb::Press && region.is_none();
            let colour = if region.is_some() {
                seen(p.end())
            } else {
                colour_near(p.end())
            };
            let label = if on_object {
                colour
                    .as_ref()
                    .map(|c| format!("the {c} button"))
                    .unwrap_or_else(|| "the object at the arrow's end".into())
            } else {
                "the place at the arrow's end".into()
            };
            let mut target = spec(
                label,
                if on_object { "object" } else { "target" },
                index,
                p.end(),
                default_r,
                true,
                colour.as_deref(),
            );
            // A drop whose arrow ends in the air above something of a colour seen nowhere else
            // (a hoop): the target is that thing, found by its colour.
            if reading.verb == Verb::Place
                && colour.is_none()
                && let Some(blob) = palette().and_then(|pal| pal.ring_below(p.end(), default_r))
            {
                target.label = format!("the {blob} thing under the arrow's end");
                target.metadata.insert("colour_blob".into(), json!(blob));
            }
            keypoints.push(target);
            if on_object && roles.object.is_none() {
                roles.object = roles.target;
            }
        }
        // A place with more arrows, each from its own circle: every circled object goes to its
        // arrow's end, the longest arrow first.
        if reading.verb == Verb::Place && path_starts_in_region {
            let mut used: Vec<[f64; 2]> = region.iter().map(|r| r.centre).collect();
            for (n, p) in reading.paths.iter().enumerate().skip(1) {
                let Some(r) = reading
                    .regions
                    .iter()
                    .filter(|r| !used.contains(&r.centre))
                    .filter(|r| {
                        sketch::inside(&r.outline, p.start())
                            || sketch::dist(r.centre, p.start()) < 1.3 * r.radius
                    })
                    .min_by(|a, b| {
                        sketch::dist(a.centre, p.start())
                            .total_cmp(&sketch::dist(b.centre, p.start()))
                    })
                else {
                    continue;
                };
                used.push(r.centre);
                let object = keypoints.len();
                keypoints.push(circled(r, format!("circled object {}", n + 1)));
                let target_colour = seen(p.end());
                keypoints.push(spec(
                    match &target_colour {
                        Some(c) => format!("the {c} place at arrow {}'s end", n + 1),
                        None => format!("the place at arrow {}'s end", n + 1),
                    },
                    "target",
                    index,
                    p.end(),
                    default_r,
                    true,
                    target_colour.as_deref(),
                ));
                roles.more.push((object, object + 1));
            }
        }
        if roles.object.is_none() && roles.target.is_none() {
            errors.push(format!(
                "instruction {index}: found neither a circled object nor an arrow"
            ));
            continue;
        }
        // What is placed is never where it goes: the pointer keeps each placed object and its
        // destination on different things (a cup is not its own plate).
        if reading.verb == Verb::Place {
            let first = roles.object.zip(roles.target);
            for (object, target) in first.into_iter().chain(roles.more.iter().copied()) {
                let is_target = keypoints[target]
                    .metadata
                    .get("role")
                    .and_then(Value::as_str)
                    == Some("target");
                if object != target && is_target {
                    keypoints[object]
                        .metadata
                        .insert("goes_to".into(), json!(target));
                }
            }
        }
        let notes = serde_json::to_value(&roles).unwrap_or(Value::Null);
        return Ok((ReasoningOut { keypoints, notes }, reading));
    }
    Err(PipelineError::Permanent(format!(
        "the built-in reasoner could not understand the instruction: {}",
        errors.join("; ")
    )))
}

/// 3D helpers.
fn p3(a: [f64; 3]) -> Point3<f64> {
    Point3::new(a[0], a[1], a[2])
}

/// Where the ray through `uv` meets the horizontal plane at height `z`.
fn plane_hit(camera: &Camera, uv: [f64; 2], z: f64) -> Option<[f64; 3]> {
    let ray = camera.unproject(Point2::new(uv[0], uv[1]))?;
    let d = ray.direction.into_inner();
    if d.z.abs() < 1e-6 {
        return None;
    }
    let s = (z - ray.origin.z) / d.z;
    (s > 0.0).then(|| {
        let p = ray.origin + d * s;
        [p.x, p.y, p.z]
    })
}

/// The point of the vertical line through `base` closest to the ray through `uv`.
fn vertical_hit(camera: &Camera, uv: [f64; 2], base: [f64; 3]) -> Option<[f64; 3]> {
    let ray = camera.unproject(Point2::new(uv[0], uv[1]))?;
    let d = ray.direction.into_inner();
    let u = Vector3::z();
    let w0 = ray.origin - p3(base);
    let (aa, bb, cc) = (d.dot(&d), d.dot(&u), u.dot(&u));
    let (dd, ee) = (d.dot(&w0), u.dot(&w0));
    let den = aa * cc - bb * bb;
    if den.abs() < 1e-9 {
        return None;
    }
    let t = (aa * ee - bb * dd) / den;
    Some([base[0], base[1], base[2] + t])
}

/// Where the instruction pixel `uv` (a free-space point of the sketch) lies in 3D, given an
/// anchor keypoint seen in the views. The view most like the instruction image (highest
/// matching confidence) stands in for the instruction's camera. When it matched at about the
/// same scale (the same camera, as for a fixed rig), the sketch's displacement from the anchor
/// is measured in the world through that camera — on the horizontal plane through the anchor
/// (horizontal motions keep their height) or along the vertical through it (press, lift) — and
/// added to the anchor's position in the new scene. Otherwise the pixel offset, scaled by the
/// matched scale, is carried to that view around the anchor's pixel and lifted the same way.
fn transfer(
    ctx: &Context<'_>,
    anchor: &Keypoint,
    anchor_uv_instr: [f64; 2],
    uv: [f64; 2],
    scales: Option<&Vec<Option<f64>>>,
    vertical: bool,
) -> Option<[f64; 3]> {
    let pos = anchor.position?;
    let (view, pix) = anchor
        .pixels
        .iter()
        .enumerate()
        .filter_map(|(i, p)| p.map(|p| (i, p)))
        .max_by(|a, b| a.1.confidence.total_cmp(&b.1.confidence))?;
    let camera = ctx.cameras.get(view)?;
    let scale = scales
        .and_then(|s| s.get(view).copied().flatten())
        .unwrap_or(1.0);
    let same_camera = (0.8..=1.25).contains(&scale)
        && ctx.instructions.first().is_some_and(|i| {
            i.width == camera.width as usize && i.height == camera.height as usize
        });
    if same_camera {
        let p0 = plane_hit(camera, anchor_uv_instr, pos[2])?;
        let q = if vertical {
            vertical_hit(camera, uv, p0)?
        } else {
            plane_hit(camera, uv, pos[2])?
        };
        let delta = [q[0] - p0[0], q[1] - p0[1], q[2] - p0[2]];
        if delta.iter().map(|v| v * v).sum::<f64>().sqrt() < 1.0 {
            return Some(add(pos, delta));
        }
    }
    let target = [
        pix.uv[0] + (uv[0] - anchor_uv_instr[0]) * scale,
        pix.uv[1] + (uv[1] - anchor_uv_instr[1]) * scale,
    ];
    if vertical {
        vertical_hit(camera, target, pos)
    } else {
        plane_hit(camera, target, pos[2])
    }
}

/// Metres per instruction pixel near an anchor, through its best view.
fn metres_per_instruction_px(
    ctx: &Context<'_>,
    anchor: &Keypoint,
    scales: Option<&Vec<Option<f64>>>,
) -> Option<f64> {
    let pos = anchor.position?;
    let (view, _) = anchor
        .pixels
        .iter()
        .enumerate()
        .filter_map(|(i, p)| p.map(|p| (i, p)))
        .max_by(|a, b| a.1.confidence.total_cmp(&b.1.confidence))?;
    let camera: &Camera = ctx.cameras.get(view)?;
    let depth = camera.point_in_camera(&p3(pos)).z;
    if depth <= 0.0 {
        return None;
    }
    let scale = scales
        .and_then(|s| s.get(view).copied().flatten())
        .unwrap_or(1.0);
    Some(depth / camera.fx / scale.max(1e-3))
}

/// A sparse waypoint of the built-in motion.
#[derive(Debug, Clone, Copy, serde::Serialize)]
struct Sparse {
    p: [f64; 3],
    gripper: f64,
}

fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn up(a: [f64; 3], h: f64) -> [f64; 3] {
    [a[0], a[1], a[2] + h]
}
fn horizontal_dir(from: [f64; 3], to: [f64; 3]) -> Option<[f64; 3]> {
    let (dx, dy) = (to[0] - from[0], to[1] - from[1]);
    let n = (dx * dx + dy * dy).sqrt();
    (n > 1e-3).then(|| [dx / n, dy / n, 0.0])
}

/// Distributes `h` steps along a sparse path, every sparse waypoint on a step, so that gripper
/// changes happen exactly where planned. Returns positions and gripper per step.
fn densify(sparse: &[Sparse], h: usize) -> (Vec<[f64; 3]>, Vec<f64>) {
    if sparse.is_empty() || h == 0 {
        return (Vec::new(), Vec::new());
    }
    if sparse.len() == 1 || h < sparse.len() {
        let s = sparse[sparse.len() - 1];
        return (vec![s.p; h], vec![s.gripper; h]);
    }
    let seg: Vec<f64> = sparse
        .windows(2)
        .map(|w| {
            (0..3)
                .map(|k| (w[1].p[k] - w[0].p[k]).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .collect();
    let total: f64 = seg.iter().sum();
    let free = h - sparse.len();
    // Interior steps per segment, by length (largest remainders).
    let raw: Vec<f64> = seg
        .iter()
        .map(|l| {
            if total > 0.0 {
                l / total * free as f64
            } else {
                free as f64 / seg.len() as f64
            }
        })
        .collect();
    let mut n: Vec<usize> = raw.iter().map(|r| r.floor() as usize).collect();
    let left = free - n.iter().sum::<usize>();
    let mut order: Vec<usize> = (0..n.len()).collect();
    order.sort_by(|&a, &b| (raw[b] - raw[b].floor()).total_cmp(&(raw[a] - raw[a].floor())));
    for &i in order.iter().cycle().take(left) {
        n[i] += 1;
    }
    let (mut pos, mut grip) = (Vec::with_capacity(h), Vec::with_capacity(h));
    for (i, w) in sparse.windows(2).enumerate() {
        pos.push(w[0].p);
        grip.push(w[0].gripper);
        for j in 1..=n[i] {
            let f = j as f64 / (n[i] + 1) as f64;
            pos.push([0, 1, 2].map(|k| w[0].p[k] + (w[1].p[k] - w[0].p[k]) * f));
            // Between two waypoints the gripper keeps the state it had on leaving the first.
            grip.push(w[0].gripper);
        }
    }
    let last = sparse[sparse.len() - 1];
    pos.push(last.p);
    grip.push(last.gripper);
    (pos, grip)
}

fn clamp_to(ws: Option<&Workspace>, p: [f64; 3]) -> [f64; 3] {
    match ws {
        Some(w) => [0, 1, 2].map(|k| p[k].clamp(w.min[k], w.max[k])),
        None => p,
    }
}

fn draw_builtin(
    ctx: &Context<'_>,
    input: &DrawInput<'_>,
    vlm_only: bool,
) -> Result<DrawingOut, PipelineError> {
    let roles: Roles = serde_json::from_value(input.reasoning.notes.clone()).map_err(|e| {
        PipelineError::Permanent(format!(
            "built-in drawing needs the built-in reasoning notes: {e}"
        ))
    })?;
    let h = input.horizon;
    // In vlm_only the reasoner locates the keypoints itself, view by view, without the
    // pointer's cross-view consistency (the paper's ablation).
    let mut keypoints: Vec<Keypoint> = input.keypoints.to_vec();
    let located;
    let scales_all: Option<&Vec<Vec<Option<f64>>>> = if vlm_only {
        let specs: Vec<KeypointSpec> = keypoints
            .iter()
            .map(|k| KeypointSpec {
                label: k.label.clone(),
                metadata: k.metadata.clone(),
            })
            .collect();
        located = point_all(ctx, &specs, false)?;
        for (k, px) in keypoints.iter_mut().zip(&located.pixels) {
            k.pixels = px.clone();
            k.position = lift_keypoint(ctx, px);
        }
        Some(&located.scales)
    } else {
        input.pointing.map(|p| &p.scales)
    };
    let scales = |i: usize| scales_all.and_then(|s| s.get(i));
    let instr_uv = |i: usize| -> Option<[f64; 2]> {
        let v = keypoints
            .get(i)?
            .metadata
            .get("instruction_uv")?
            .as_array()?;
        Some([v.first()?.as_f64()?, v.get(1)?.as_f64()?])
    };
    let ws = ctx.input.scene.workspace.as_ref();
    let floor = ws.map(|w| w.min[2]).unwrap_or(0.0);
    let need = |i: Option<usize>, what: &str| -> Result<(usize, [f64; 3]), PipelineError> {
        let i = i.ok_or_else(|| PipelineError::Permanent(format!("the sketch names no {what}")))?;
        let p = keypoints[i].position.ok_or_else(|| {
            let seen = keypoints[i].pixels.iter().filter(|p| p.is_some()).count();
            PipelineError::Permanent(format!(
                "could not find {} ({what}) in at least two views (found in {seen} of {}); take views where it is visible, or circle it more tightly",
                keypoints[i].label,
                ctx.views.len()
            ))
        })?;
        Ok((i, p))
    };
    // The anchor for transfers: the object, else the start.
    let (anchor_i, anchor) = match roles.object.filter(|&i| keypoints[i].position.is_some()) {
        Some(i) => need(Some(i), "object")?,
        None => need(roles.start.or(roles.object), "object or starting point")?,
    };
    let anchor_uv = instr_uv(anchor_i).unwrap_or([0.0, 0.0]);
    let vertical = matches!(roles.verb, Verb::Press | Verb::Lift);
    // Target: pointed and consistent with the sketch, else transferred from the sketch.
    let target = roles.target.map(|t| {
        let transferred = instr_uv(t).and_then(|uv| {
            transfer(
                ctx,
                &keypoints[anchor_i],
                anchor_uv,
                uv,
                scales(anchor_i),
                vertical,
            )
        });
        let pointed = keypoints[t].position;
        // Found consistently in the views: trust the pointer; else the sketch, transferred.
        // A horizontal motion keeps its height: a "destination" found far above or below the
        // object is something else seen through the empty space at the arrow's end.
        // A place target is a surface or opening at any height (a bin, a hoop, a peg).
        // Nothing the robot is asked to reach lies beside its workspace (the pointer allows a
        // margin there for calibration error; a destination gets none). Heights are judged
        // below: a destination on the table may lift to a hair under it.
        let plausible = |p: &[f64; 3]| {
            let reachable = ws.is_none_or(|w| (0..2).all(|a| p[a] >= w.min[a] && p[a] <= w.max[a]));
            reachable && (vertical || roles.verb == Verb::Place || (p[2] - anchor[2]).abs() <= 0.05)
        };
        let chosen = match (pointed.filter(plausible), transferred) {
            (Some(p), _) => Some((p, "pointed")),
            (None, Some(q)) => Some((q, "transferred")),
            (None, None) => None,
        };
        (t, chosen)
    });
    let vias: Vec<[f64; 3]> = roles
        .vias
        .iter()
        .filter_map(|&v| {
            let uv = instr_uv(v)?;
            transfer(
                ctx,
                &keypoints[anchor_i],
                anchor_uv,
                uv,
                scales(anchor_i),
                roles.verb == Verb::Press,
            )
        })
        .collect();
    let start = roles
        .start
        .and_then(|s| keypoints[s].position)
        .filter(|_| roles.start != Some(anchor_i));
    let region_m = roles
        .region_radius_px
        .and_then(|r| {
            metres_per_instruction_px(ctx, &keypoints[anchor_i], scales(anchor_i)).map(|m| r * m)
        })
        .unwrap_or(0.05)
        .clamp(0.03, 0.10);

    let target_p = |what: &str| -> Result<[f64; 3], PipelineError> {
        match &target {
            Some((_, Some((p, _)))) => Ok(*p),
            _ => Err(PipelineError::Permanent(format!(
                "could not place the arrow's end ({what}) in the scene"
            ))),
        }
    };
    // A further pair's target: where the pointer found it, else its arrow's end transferred
    // from its own object.
    let more_target = |oi: usize, ti: usize| -> Option<[f64; 3]> {
        keypoints[ti].position.or_else(|| {
            transfer(
                ctx,
                &keypoints[oi],
                instr_uv(oi)?,
                instr_uv(ti)?,
                scales(oi),
                false,
            )
        })
    };
    let mut sparse: Vec<Sparse> = Vec::new();
    let mut motion_dir: Option<[f64; 3]> = None;
    let s = |p: [f64; 3], g: f64| Sparse { p, gripper: g };
    let o = anchor;
    let strategy;
    match roles.verb {
        Verb::Press => {
            let (_, obj) = need(roles.object.or(roles.target), "thing to press")?;
            let above = vias
                .last()
                .copied()
                .filter(|v| v[2] > obj[2] + 0.02)
                .unwrap_or(up(obj, HOVER));
            if let Some(st) = start {
                sparse.push(s(st, 1.0));
            }
            for _ in 0..roles.repeat {
                sparse.push(s([obj[0], obj[1], above[2]], 1.0));
                sparse.push(s(obj, 1.0));
                sparse.push(s(up(obj, -PRESS_DEPTH), 1.0));
            }
            strategy = "press from above with a closed gripper";
        }
        Verb::Pick | Verb::Lift => {
            let raise = match (&target, roles.verb) {
                (Some((_, Some((p, _)))), Verb::Lift) => (p[2] - o[2]).max(0.05),
                _ => HOVER,
            };
            if let Some(st) = start {
                sparse.push(s(st, 0.0));
            }
            sparse.push(s(up(o, HOVER), 0.0));
            sparse.push(s(o, 0.0));
            sparse.push(s(o, 1.0));
            sparse.push(s(up(o, raise), 1.0));
            strategy = "grasp from above and lift";
        }
        Verb::Place => {
            let t = target_p("place")?;
            if let Some(st) = start {
                sparse.push(s(st, 0.0));
            }
            // Grasp `o` from above, carry it above `t`, lower it onto `t` and release.
            let pick_and_place = |sparse: &mut Vec<Sparse>, o: [f64; 3], t: [f64; 3]| {
                let t_top = [t[0], t[1], t[2].max(o[2]) + 0.01];
                sparse.extend([
                    s(up(o, HOVER), 0.0),
                    s(o, 0.0),
                    s(o, 1.0),
                    s(up(o, HOVER), 1.0),
                    s(up(t_top, HOVER), 1.0),
                    s(t_top, 1.0),
                    s(t_top, 0.0),
                    s(up(t_top, HOVER), 0.0),
                ]);
            };
            pick_and_place(&mut sparse, o, t);
            for &(oi, ti) in &roles.more {
                let (_, o) = need(Some(oi), "object")?;
                let t = more_target(oi, ti).ok_or_else(|| {
                    PipelineError::Permanent(format!(
                        "could not place {} ({}) in the scene",
                        keypoints[ti].label, keypoints[oi].label
                    ))
                })?;
                pick_and_place(&mut sparse, o, t);
            }
            strategy = if roles.more.is_empty() {
                "pick, carry above the target, lower and release"
            } else {
                "for each circled object in turn: pick, carry above its target, lower and release"
            };
        }
        Verb::Push | Verb::Close | Verb::Pull | Verb::Move => {
            let t = target_p("destination")?;
            let t = [
                t[0],
                t[1],
                if roles.verb == Verb::Move { t[2] } else { o[2] },
            ];
            let d = horizontal_dir(o, t).ok_or_else(|| {
                PipelineError::Permanent("the arrow is too short to say which way to move".into())
            })?;
            motion_dir = Some(d);
            let height = o[2] - floor;
            let grasp = match roles.verb {
                Verb::Pull => true,
                Verb::Push => (GRASP_MIN_HEIGHT..=GRASP_MAX_HEIGHT).contains(&height),
                _ => false,
            };
            if let Some(st) = start {
                sparse.push(s(st, if grasp { 0.0 } else { 1.0 }));
            }
            if roles.verb == Verb::Move {
                // The drawn path from where it starts; "N×" runs it N times, back and forth
                // (a saw stroke, a wipe).
                let mut forward = Vec::with_capacity(vias.len() + 2);
                if start.is_none() {
                    forward.push(o);
                }
                forward.extend(vias.iter().copied());
                forward.push(t);
                for r in 0..roles.repeat.max(1) {
                    let leg: Vec<[f64; 3]> = if r % 2 == 0 {
                        forward.clone()
                    } else {
                        forward.iter().rev().copied().collect()
                    };
                    // Each later leg starts where the previous one ended.
                    let skip = usize::from(r > 0);
                    sparse.extend(leg.into_iter().skip(skip).map(|p| s(p, 0.0)));
                }
                strategy = "follow the drawn path";
            } else if grasp {
                let carry = up(t, 0.01);
                sparse.push(s(up(o, HOVER), 0.0));
                sparse.push(s(o, 0.0));
                sparse.push(s(o, 1.0));
                for r in 0..roles.repeat {
                    sparse.push(s(if r % 2 == 0 { carry } else { up(o, 0.01) }, 1.0));
                }
                strategy = "grasp and slide it along the surface";
            } else {
                // Start behind the object, opposite the motion, clear of the circled region; stop
                // when the object (ahead of the gripper by about its extent) is at the target.
                // A hand-drawn circle is looser than the object, hence the 0.7.
                let behind = add(o, d.map(|v| -v * (region_m + 0.015)));
                // Closing pushes on the circled part itself (a drawer's handle): it goes all
                // the way to the arrow's end and a little past it, since how far this drawer
                // is open is not what the sketch showed; what it closes stops it.
                let end = if roles.verb == Verb::Close {
                    add(t, d.map(|v| v * CLOSE_OVERTRAVEL))
                } else {
                    add(t, d.map(|v| -v * 0.7 * region_m))
                };
                sparse.push(s(up(behind, HOVER), 1.0));
                sparse.push(s(behind, 1.0));
                for r in 0..roles.repeat {
                    sparse.push(s(if r % 2 == 0 { end } else { behind }, 1.0));
                }
                strategy = "push from behind with a closed gripper";
            }
        }
    }
    let sparse: Vec<Sparse> = sparse
        .into_iter()
        .map(|w| Sparse {
            p: clamp_to(ws, w.p),
            ..w
        })
        .collect();
    let (positions, gripper) = densify(&sparse, h);
    let mut trajectories = vec![Vec::with_capacity(h); ctx.cameras.len()];
    for (t, p) in positions.iter().enumerate() {
        for (v, cam) in ctx.cameras.iter().enumerate() {
            let px = cam.project(&p3(*p)).ok_or_else(|| {
                PipelineError::Permanent(format!(
                    "step {t} of the planned motion lies behind camera {v}"
                ))
            })?;
            trajectories[v].push([px.x, px.y]);
        }
    }
    // Keypoints the pointer did not place get the projection of where the plan put them.
    let mut keypoint_pixels: Vec<Option<Vec<Option<PointedPixel>>>> = vec![None; keypoints.len()];
    let project_all = |p: [f64; 3], conf: f64| -> Vec<Option<PointedPixel>> {
        ctx.cameras
            .iter()
            .map(|c| {
                c.project(&p3(p))
                    .filter(|q| c.contains(*q, 0.0))
                    .map(|q| PointedPixel {
                        uv: [q.x, q.y],
                        confidence: conf,
                    })
            })
            .collect()
    };
    if let Some((t, Some((p, how)))) = &target
        && (*how == "transferred" || vlm_only)
    {
        keypoint_pixels[*t] = Some(project_all(*p, 0.5));
    }
    for (&v, p) in roles.vias.iter().zip(&vias) {
        keypoint_pixels[v] = Some(project_all(*p, 0.5));
    }
    if vlm_only {
        for (i, k) in keypoints.iter().enumerate() {
            if keypoint_pixels[i].is_none() {
                keypoint_pixels[i] = Some(k.pixels.clone());
            }
        }
    }
    let notes = json!({
        "verb": roles.verb,
        "strategy": strategy,
        "sparse_waypoints": sparse,
        "gripper": gripper,
        "motion_direction": motion_dir,
        "target_source": target.as_ref().and_then(|t| t.1.map(|c| c.1)),
        "region_radius_m": region_m,
    });
    Ok(DrawingOut {
        trajectories_2d: trajectories,
        keypoint_pixels,
        notes,
    })
}

/// Lifts one keypoint's pixels (two or more views).
pub fn lift_keypoint(ctx: &Context<'_>, pixels: &[Option<PointedPixel>]) -> Option<[f64; 3]> {
    let obs: Vec<Option<Observation>> = pixels
        .iter()
        .map(|p| {
            p.map(|p| {
                Observation::isotropic(
                    Point2::new(p.uv[0], p.uv[1]),
                    ctx.input.options.pixel_sigma.max(1e-3),
                )
            })
        })
        .collect();
    if obs.iter().flatten().count() < 2 || obs.len() != ctx.cameras.len() {
        return None;
    }
    // Only a consistent lift counts: pixels far from each other's epipolar lines, or a point
    // well outside the workspace, mean the views found different things.
    let sigma = ctx.input.options.pixel_sigma;
    let p = Lifter::new()
        .lift(&ctx.cameras, &obs, &LiftOptions::default(), 0)
        .ok()?;
    let mean = [p.mean.x, p.mean.y, p.mean.z];
    let consistent = p.reprojection_error_px <= 3.0 * sigma + 4.0
        && ctx
            .input
            .scene
            .workspace
            .as_ref()
            .is_none_or(|w| w.contains(mean, 0.05));
    consistent.then_some(mean)
}

impl Reasoner for BuiltinReasoner {
    fn name(&self) -> String {
        REASONER_NAME.into()
    }

    fn reason<'a>(
        &'a self,
        ctx: &'a Context<'_>,
    ) -> BoxFuture<'a, Result<ReasoningOut, PipelineError>> {
        Box::pin(async move {
            let started = Instant::now();
            let (out, reading) = reason_builtin(ctx)?;
            ctx.record_builtin(
                Stage::Reasoning,
                REASONER_NAME,
                json!({"instructions": ctx.input.instructions.iter().map(|i| json!({"title": i.title, "image_sha256": i.image.sha256, "sketch": i.sketch})).collect::<Vec<_>>()}),
                json!({"reading": reading, "keypoints": out.keypoints, "notes": out.notes}),
                started,
            );
            Ok(out)
        })
    }

    fn draw<'a>(
        &'a self,
        ctx: &'a Context<'_>,
        input: DrawInput<'a>,
    ) -> BoxFuture<'a, Result<DrawingOut, PipelineError>> {
        Box::pin(async move {
            let started = Instant::now();
            let vlm_only = input.pointing.is_none();
            let out = draw_builtin(ctx, &input, vlm_only)?;
            ctx.record_builtin(
                Stage::Drawing,
                REASONER_NAME,
                json!({"keypoints": input.keypoints, "horizon": input.horizon, "mode": if vlm_only {"vlm_only"} else {"crossinstruct"}}),
                json!({"notes": out.notes, "keypoint_pixels": out.keypoint_pixels}),
                started,
            );
            Ok(out)
        })
    }

    fn orient<'a>(
        &'a self,
        ctx: &'a Context<'_>,
        input: OrientInput<'a>,
    ) -> BoxFuture<'a, Result<OrientingOut, PipelineError>> {
        Box::pin(async move {
            let started = Instant::now();
            let h = input.means.len();
            let gripper: Vec<f64> = input
                .drawing
                .notes
                .get("gripper")
                .and_then(Value::as_array)
                .map(|g| g.iter().map(|v| v.as_f64().unwrap_or(0.0)).collect())
                .filter(|g: &Vec<f64>| g.len() == h)
                .unwrap_or_else(|| vec![0.0; h]);
            // Top-down by default; pushes, pulls and slides turn the gripper's x axis along the
            // motion, so the fingers' flat face meets the object square on.
            let along = input
                .drawing
                .notes
                .get("motion_direction")
                .and_then(Value::as_array)
                .and_then(|a| {
                    Some(Vector3::new(
                        a.first()?.as_f64()?,
                        a.get(1)?.as_f64()?,
                        a.get(2)?.as_f64()?,
                    ))
                })
                .unwrap_or_else(Vector3::x);
            let q = orientation_from_axes(-Vector3::z(), along);
            let out = OrientingOut {
                orientations: vec![q; h],
                gripper,
            };
            ctx.record_builtin(
                Stage::Orienting,
                REASONER_NAME,
                json!({"steps": h, "motion_direction": input.drawing.notes.get("motion_direction")}),
                json!({"orientation": q, "gripper_changes": out.gripper.windows(2).enumerate().filter(|(_, w)| w[0] != w[1]).map(|(t, w)| json!({"t": t + 1, "gripper": w[1]})).collect::<Vec<_>>()}),
                started,
            );
            Ok(out)
        })
    }
}
