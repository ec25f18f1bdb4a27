//! The pointing stage (DESIGN §2): every keypoint the reasoner named, found in pixels in every
//! view — or "not visible". Backends: Molmo over HTTP ([`crate::molmo`]) or the built-in
//! pointer here, which needs no model:
//!
//! 1. **Exemplar.** The instruction-image patch under the sketch's anchor (inside its loop when
//!    it was circled), masked to what moved when the instruction is registered to a view
//!    ([`crate::registration`]), so the robot's gripper and arm — which did not move — never
//!    stand in for the thing. Unregistered, a circled thing of its own colour is that region
//!    and a rim around it, not all its loop holds (the fingertips above a cup).
//! 2. **Candidates** in each view by masked NCC over scales ([`exemplar`]); in a registered
//!    view, only where the scene changed (or where the thing was, if it did not move). A colour
//!    word in the label adds the share of that colour under a candidate ([`colour`]). An
//!    anchor drawn at an end of a thin bar of one colour (a stroke along a line on the table)
//!    is that end: a patch there matches anywhere along the bar, so in each view the ends of
//!    the bars of that colour ([`region::bars`]) stand in for the matches along them, and a
//!    find with none of the colour near it is something else. Across views, a bar's ends are
//!    paired together (the other ends must meet too), and not by their size: a bar's length
//!    depends on which way it points from each camera. A thing with its own region of a
//!    colour also has each view's regions of that colour, of a size the scales allow, offered
//!    at their centroids ([`regions_like`]): a small thing on a texture the patch around it
//!    holds too (a ball on wood) can be matched less well than the texture. What an arrow ends
//!    in is a thing however large its region, if the region ends inside the picture (a bin;
//!    the table runs out of it: [`region::within_picture`]). A circled ring (a hoop) is the
//!    ring, not what its hole shows behind it ([`region::ring_around`]): its region is the
//!    ring's pieces, whose centroid lies in the hole, and in a view it is placed and judged
//!    by the ring of its colour around a find ([`region::ring_of`]).
//! 3. **Joint choice** ([`choice`]): each candidate of the primary view (the registered one,
//!    else every view in turn) is followed along its epipolar segment inside the workspace in
//!    the other views, at the size its depth predicts — from where it matched and from its own
//!    region's centroid, since a match a few pixels off a small thing has a line that misses
//!    it; the best total wins. A few best candidates of each view are followed, and every one
//!    that another view's own search found too where the calibrations put it. A find whose
//!    colour runs on far beyond the size of the thing's own region is part of something larger
//!    of that colour (the red arm, for a red lever), and a find with none of a coloured thing's
//!    colour near it is something the patch merely resembles (wood grain beside a brown block):
//!    both lose to the next peak on the line; and so does a find with none around it of the
//!    one colour a thing is set in in the instruction ([`region::surround`]: a handle in a
//!    drawer's front is seen in it from anywhere; the gripper's dark fingers, in the air, are
//!    not). So does a find in an unregistered view that the
//!    registered view explains as something that stood still since the instruction (see
//!    [`still_lookalikes`]): the gripper's white fingers in the second view, for a white mug
//!    whose epipolar line crosses them there. A thing the instruction shows standing (a cup,
//!    longer along the world's vertical than across) is not a choice whose regions every view
//!    sees lying (a plate of its colour, foreshortened), nor the other way round
//!    ([`region::stand_otherwise`]; a thing much longer than wide, lying with its length
//!    towards a camera, looks standing from there: a bar is not judged so).
//!    A patch drawn on no thing (an arrow's end in the air, over bare table) that the
//!    instruction image matches as well away from it is a texture, and a find no better than
//!    that is the texture again, wherever the views show it (grain, wherever they show wood):
//!    the end is not found, and the drawing stage carries it with the path's things. ("No
//!    better" allows for chance: a find must close half the gap from that level to a perfect
//!    match, since a view holding more of the texture holds a slightly better match of it.)
//!    An arrow's end drawn beside a thing, on the surface around it (a pen's point just above
//!    a peg's top, [`region::other_thing`]), is a point in the air: its patch, matched in each
//!    view on its own, lands it at heights the views disagree on, and a joint choice of such
//!    finds slides one along its epipolar line to the thing's side. So the thing itself is
//!    found jointly, as if the anchor were on it, and in each view the end lies off it as the
//!    instruction drew it: along the world's vertical as far in metres (the instruction's
//!    camera, or the view standing in for it, says how many pixels a centimetre of height is
//!    there, and each view's calibration says it for that view), across it at the thing's size
//!    there ([`point_beside`]). Where that cannot be done (no thing found, no vertical), or
//!    where views are read each on its own: when the whole patch is found, in some view, with
//!    none of the thing's colour near (wood at the table's far edge, matched where the
//!    gripper's fingers stand behind the peg), the end is read again on the thing and a rim of
//!    the surface, with the thing's own colours, counting only the view's pixels of those two
//!    colours: what is of neither stands in front of or behind the thing there.
//! 4. **Apart.** Two keypoints drawn at different places of the instruction are different
//!    things: if they land on one spot (within 5 cm, or one inside the other's patch in every
//!    view: a cup found on the far rim of a plate; or, drawn at ends of bars, at one end in
//!    any view), one takes its next candidate: the one whose find is not as large as the
//!    instruction shows its thing, from where the instruction camera saw it (its depth times
//!    its matched scale, against where the instruction's ray passes at the find's height:
//!    [`choice::Size`]), else the less sure. (Only then: a thing partly hidden looks smaller,
//!    and a loose loop's patch can be matched at half its size.)
//!
//! Each find is placed at the centroid of the thing's own region in the view — grown from
//! where the find puts the instruction region's centroid, with the thing's own shade there
//! (paint and light differ from scene to scene: [`region::shade_near`]), as far as the thing
//! can reach: for a circled thing, however cut short the instruction shows it (a cup behind
//! the fingers), as far as its loop is wide. A thing hidden in part in a view (a block behind
//! the gripper's fingers) looks smaller there than another view's find of it says it would at
//! the depth the two meet at, and what shows of it is off its middle: its whole outline from
//! the instruction, at the size it would be, is placed where it covers what shows and none of
//! the surface seen around it ([`region::completed`]) — only for a thing whose rim in the
//! instruction is all that surface, so that the instruction shows its whole outline. A find is
//! reported with the size ratio (view pixels per instruction pixel) of its region where it
//! has one, else with the patch's matched scale; the drawing stage's stand-in camera scales
//! instruction pixels by it.

pub mod choice;
pub mod colour;
pub mod exemplar;
pub mod region;

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

use crossinstruct_core::plan::{PointedPixel, Stage};
use futures::future::BoxFuture;
use serde_json::{Value, json};

use crate::PipelineError;
use crate::backend::{Context, KeypointSpec, Pointer, PointingOut, Role};
use crate::reasoning::sketch::{dist, loop_slack, within_loop};
use colour::{COLOUR_WEIGHT, ColourRegions, colour_fraction, colour_range};
use exemplar::{Candidate, Exemplar, Mask, Prepared};

pub const POINTER_NAME: &str = "builtin-pointer";

/// Below this score a view's own best candidate is "not visible" (no cross-view choice).
pub const VISIBLE_THRESHOLD: f64 = 0.35;
/// Candidates of a primary view followed into the other views.
const PER_PRIMARY: usize = 4;
/// Share of changed pixels under a candidate in a registered view for it to be something that
/// moved there.
const MOVED: f64 = 0.15;
/// How far (times the square root of its area) the region of a thing's colour may run from a
/// find before the find is part of something larger: a thing seen from another side may look
/// longer, not three times its size.
const LARGER: f64 = 3.0;
/// How far (times the exemplar's radius, at the find's scale) from where a find puts the
/// thing's region a pixel of its colour must be: a match may sit off the thing's centre by
/// about half the patch.
const LACKING_REACH: f64 = 0.5;
/// How far (times the exemplar's radius) a bar an anchor is drawn at the end of may run in the
/// instruction, and how long it must be for the patch not to hold it whole.
const BAR_REACH: f64 = 10.0;
const BAR_LENGTH: f64 = 3.0;
/// The scales (view pixels per instruction pixel) a bar is looked for at.
const BAR_SCALES: [f64; 2] = [0.4, 2.5];
/// How far (pixels) from a thin thing a pen's point drawn on it may be: the wobble of a hand.
const BAR_PEN_PX: f64 = 5.0;
/// How close (metres) two keypoints' positions may be before they count as one spot.
const SAME_SPOT: f64 = 0.05;
/// How much of the gap between a texture's best match elsewhere in its own picture and a
/// perfect match a find of it must close to be a place rather than the texture again.
const TEXTURE_MARGIN: f64 = 0.5;

#[derive(Default)]
pub struct BuiltinPointer;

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
            let registered: Vec<Value> = ctx
                .registration()
                .instructions
                .iter()
                .map(|r| match r {
                    Some(r) => {
                        json!({"view": r.view, "shift_px": r.shift, "agreement": r.agreement})
                    }
                    None => Value::Null,
                })
                .collect();
            ctx.record_builtin(
                Stage::Pointing,
                POINTER_NAME,
                json!({"keypoints": keypoints, "views": ctx.input.scene.views.iter().map(|v| &v.image.sha256).collect::<Vec<_>>()}),
                json!({"pixels": out.pixels, "scales": out.scales, "exemplar_uv": out.exemplar_uv, "on_thing": out.on_thing, "instructions_registered_to": registered}),
                started,
            );
            Ok(out)
        })
    }
}

/// A view's regions of one colour, or `None` for a colour name the table does not know.
type RegionsOfColour = Option<Arc<ColourRegions>>;

/// The images of one pointing round at the resolutions the search asks for, each prepared
/// once however many keypoints use it.
#[derive(Default)]
struct Levels {
    prepared: std::sync::Mutex<HashMap<(bool, usize, usize), Arc<Prepared>>>,
    regions: std::sync::Mutex<HashMap<(usize, String), RegionsOfColour>>,
}

impl Levels {
    fn get(&self, ctx: &Context<'_>, view: bool, index: usize, factor: usize) -> Arc<Prepared> {
        if view && factor == 1 {
            return ctx.full_view(index);
        }
        cached(&self.prepared, (view, index, factor), || {
            let image = if view {
                &ctx.views[index]
            } else {
                &ctx.instructions[index]
            };
            Arc::new(Prepared::new(image, factor))
        })
    }

    fn regions(&self, ctx: &Context<'_>, view: usize, colour: &str) -> Option<Arc<ColourRegions>> {
        cached(&self.regions, (view, colour.to_string()), || {
            let range = colour_range(colour)?;
            Some(Arc::new(ColourRegions::new(
                &self.get(ctx, true, view, 1),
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
    if let Some(v) = lock().get(&key).cloned() {
        return v;
    }
    let made = make();
    lock().entry(key).or_insert(made).clone()
}

/// Search level for an exemplar of this radius: about 5 px at the coarse level, refined at
/// full resolution afterwards.
fn coarse_factor(radius: f64) -> usize {
    ((radius / 5.0).round() as usize).clamp(1, 4)
}

/// A keypoint's search result: where its exemplar is centred in the instruction image and the
/// chosen place per view.
struct Found {
    exemplar_uv: [f64; 2],
    /// Whether the anchor's point lies on a thing bounded in the instruction image.
    on_thing: bool,
    choice: Vec<Option<Candidate>>,
    /// Per view, the size ratio the thing's own region measured there (see `placed_sized`).
    sizes: Vec<Option<f64>>,
    /// Whether the anchor is drawn at an end of a bar (and found at bars' ends).
    bar_end: bool,
    /// Whether the choice is of the size the instruction shows the thing (see
    /// [`choice::Size`]); a thing partly hidden looks smaller, so this decides only which of
    /// two keypoints on one spot is mistaken.
    sized: bool,
    /// Whether the anchor, drawn beside a thing, was found in some view where none of that
    /// thing is near (see [`Reading::Beside`]).
    beside_lacking: bool,
    /// Read as [`Reading::Anchor`], an arrow's end drawn beside a thing: that thing's centroid
    /// (instruction pixels), and nothing searched for.
    beside_thing: Option<[f64; 2]>,
}

/// The exemplar actually searched for: its instruction, centre and radius.
struct Exemplar_ {
    instruction: usize,
    uv: [f64; 2],
    radius_px: f64,
}

/// Points every keypoint; `consistent` chooses jointly across views (off for the `vlm_only`
/// ablation, where each view is read on its own).
pub fn point_all(
    ctx: &Context<'_>,
    keypoints: &[KeypointSpec],
    consistent: bool,
) -> Result<PointingOut, PipelineError> {
    let views = ctx.views.len();
    let levels = Levels::default();
    ctx.check_cancelled()?;
    // Each keypoint on its own (until they are kept apart below), so they are found side by
    // side on the processor's cores: much of finding one is work a single thread does.
    let mut found: Vec<Option<Found>> = choice::in_parallel(keypoints, |spec| {
        spec.hints
            .point
            .then(|| point_one(ctx, &levels, spec, consistent, &[]))
            .flatten()
    });
    ctx.check_cancelled()?;
    if consistent {
        keep_apart(ctx, &levels, keypoints, &mut found);
    }
    let mut out = PointingOut {
        pixels: vec![vec![None; views]; keypoints.len()],
        scales: vec![vec![None; views]; keypoints.len()],
        exemplar_uv: vec![None; keypoints.len()],
        on_thing: vec![false; keypoints.len()],
    };
    for (i, f) in found.iter().enumerate() {
        let Some(f) = f else { continue };
        let best = if keypoints[i].hints.colour.is_some() {
            1.0 + COLOUR_WEIGHT
        } else {
            1.0
        };
        out.pixels[i] = f
            .choice
            .iter()
            .map(|c| {
                c.map(|c| PointedPixel {
                    uv: c.uv,
                    confidence: (c.score / best).clamp(0.0, 1.0),
                })
            })
            .collect();
        out.scales[i] = f
            .choice
            .iter()
            .zip(&f.sizes)
            .map(|(c, size)| c.map(|c| size.unwrap_or(c.scale)))
            .collect();
        out.exemplar_uv[i] = Some(f.exemplar_uv);
        out.on_thing[i] = f.on_thing;
    }
    Ok(out)
}

fn point_one(
    ctx: &Context<'_>,
    levels: &Levels,
    spec: &KeypointSpec,
    consistent: bool,
    avoid: &[Spot],
) -> Option<Found> {
    let first = if consistent {
        Reading::Anchor
    } else {
        Reading::Patch
    };
    let mut found = point_with(ctx, levels, spec, consistent, avoid, first)?;
    if let Some(at) = found.beside_thing {
        if let Some(f) = point_beside(ctx, levels, spec, avoid, at) {
            return Some(f);
        }
        found = point_with(ctx, levels, spec, consistent, avoid, Reading::Patch)?;
    }
    if found.beside_lacking {
        return point_with(ctx, levels, spec, consistent, avoid, Reading::Beside);
    }
    Some(found)
}

/// How an anchor's patch is compared with the views.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Reading {
    /// As [`Reading::Patch`], but an arrow's end drawn beside a thing is not searched for: it
    /// is placed beside the thing ([`point_beside`]), and the find says only where that thing
    /// is in the instruction (`beside_thing`).
    Anchor,
    /// The whole patch (or the thing it holds, circled).
    Patch,
    /// An arrow's end drawn beside a thing: that thing and a rim of what is around it, with the
    /// thing's own colours.
    Beside,
}

fn point_with(
    ctx: &Context<'_>,
    levels: &Levels,
    spec: &KeypointSpec,
    consistent: bool,
    avoid: &[Spot],
    reading: Reading,
) -> Option<Found> {
    let e = spec
        .hints
        .exemplar
        .as_ref()
        .filter(|e| e.instruction < ctx.instructions.len())?;
    let registered = ctx.registration().get(e.instruction).cloned();
    // The thing's pixels: inside its loop when it was circled; and, when the instruction is
    // registered, what moved, with a rim — a thing's outline against what is around it tells it
    // from a larger thing of its colour (the arm), which its inside alone does not. An anchor
    // drawn beside a small thing that moved (an arrow ending just above a marker) is that thing:
    // the exemplar is centred on it.
    let slack = loop_slack(e.radius_px);
    let in_loop = |x: i64, y: i64| {
        e.outline
            .as_ref()
            .is_none_or(|o| within_loop(o, [x as f64, y as f64], slack))
    };
    let circled = e.outline.is_some();
    let mut centre = e.uv;
    let mut radius = e.radius_px;
    let plain = Mask::new(centre, radius, in_loop);
    // (with a rim, for the other views; without, for the registered view)
    let rim = (0.2 * e.radius_px).round().max(2.0) as i64;
    let mut masks: Option<(Mask, Mask)> = None;
    if let Some(r) = &registered {
        if circled {
            let with_rim = Mask::new(centre, radius, |x, y| {
                in_loop(x, y) && r.changed_near_instruction(x, y, rim)
            });
            let own = Mask::new(centre, radius, |x, y| {
                in_loop(x, y) && r.changed_at_instruction(x, y)
            });
            if own.count >= exemplar::MIN_PIXELS {
                masks = Some((with_rim, own));
            }
        } else if let Some(thing) = r.moved_near(e.uv, e.radius_px) {
            let outline = region::Outline::new(thing.pixels.iter().copied(), rim);
            let c = thing.centroid;
            let rad = (thing.extent + rim as f64).max(4.0);
            let own = Mask::new(c, rad, |x, y| outline.holds(x, y));
            if own.count >= exemplar::MIN_PIXELS {
                centre = c;
                radius = rad;
                masks = Some((Mask::new(c, rad, |x, y| outline.near(x, y)), own));
            }
        }
    }
    let e = &Exemplar_ {
        instruction: e.instruction,
        uv: centre,
        radius_px: radius,
    };
    let factor = coarse_factor(e.radius_px);
    let (full, coarse) = (
        levels.get(ctx, false, e.instruction, 1),
        levels.get(ctx, false, e.instruction, factor),
    );
    // An anchor drawn at an end of a bar of one colour (a stroke along a line, from one end of
    // it to the other) is that end. A patch there matches anywhere along the bar in a view,
    // so each view offers the ends of its bars of that colour instead (see `bar_ends`). How far
    // in from the end the anchor was drawn comes along. (The colour is what the pen's point
    // lies on: a line is thinner than the patch.)
    let bar_end = region::coloured_near(&full, e.uv, BAR_PEN_PX).and_then(|colour| {
        let b = region::bar(&full, e.uv, colour, BAR_PEN_PX, BAR_REACH * e.radius_px)?;
        let t = b.offset_of(e.uv);
        let [lo, hi] = b.along;
        // (a bar the patch holds whole is matched whole)
        if b.length() < BAR_LENGTH * e.radius_px {
            return None;
        }
        let inset = if hi - t <= e.radius_px {
            hi - t
        } else if t - lo <= e.radius_px {
            t - lo
        } else {
            return None;
        };
        Some((colour, b.length(), inset.max(0.0)))
    });
    // The thing's own region in the instruction image: a thing is placed by it, not by the
    // patch around it (see `region`).
    // (how far the loop, if circled, reaches from its centre)
    let loop_reach = spec
        .hints
        .exemplar
        .as_ref()
        .and_then(|x| x.outline.as_deref())
        .map(|o| o.iter().map(|&p| dist(p, e.uv)).fold(0.0, f64::max));
    // A circled thing is bounded by its loop, so its region reaches no farther from the loop's
    // centre than the loop does (an oval loop farther along its length than its mean radius);
    // what an arrow's end lies on may be larger than the patch (a mat), but not much (the
    // table).
    let region_limit = loop_reach.map_or(3.0 * e.radius_px, |l| l.max(1.2 * e.radius_px));
    // (with the pixels of a region grown in the loop, which a circled thing's exemplar outlines)
    let mut thing_pixels = None;
    let thing = region::colour_at(&full, e.uv, 0.35 * e.radius_px).and_then(|colour| {
        let reach = 0.35 * e.radius_px;
        // What an arrow ends in may be larger still (a bin): a region that ends inside the
        // picture is a thing, where the table runs out of it. (Not at a bar's end: there the
        // thing is the end, not the whole bar.)
        let into = !circled && spec.hints.role == Role::Target && bar_end.is_none();
        let r = match region::grow_pixels(&full, e.uv, colour, reach, region_limit, &in_loop) {
            Some(pixels) => {
                let r = region::region_of(&pixels);
                thing_pixels = Some(pixels);
                r
            }
            None if into => region::within_picture(&full, e.uv, colour, reach)?,
            None => return None,
        };
        (r.area >= exemplar::MIN_PIXELS).then_some((colour, r))
    });
    // A circled ring (a hoop) is the thing, not what its hole shows behind it: its region is
    // the ring's, whose centroid lies in the hole, and its colour lies as far from that
    // centroid as the hole is wide (`hole`, instruction pixels; none for a solid thing).
    let ring = loop_reach.and_then(|l| {
        let reach = l.max(e.radius_px);
        region::ring_around(&full, e.uv, reach, 2.0 * reach)
            .filter(|(_, r, _)| r.area >= exemplar::MIN_PIXELS)
    });
    let is_ring = ring.is_some();
    let (thing, hole) = match ring {
        Some((colour, r, hole)) => (Some((colour, r)), hole),
        None => (thing, 0.0),
    };
    let exemplar_uv = thing.map_or(e.uv, |(_, r)| r.centroid);
    // A circled thing of its own colour is that region and its outline against a rim of what is
    // around it, not all its loop holds: a loop round a cup under the gripper holds the
    // gripper's fingertips too, which would be matched wherever fingers are. (As the exemplar
    // of a registered instruction is what moved, with a rim.)
    // (the thing's own pixels with that rim, for its outline and for the surface it is set in)
    let thing_outline = thing_pixels.map(|pixels| region::Outline::new(pixels, rim));
    let outlined = thing
        .filter(|(colour, _)| circled && !is_ring && region::is_coloured(*colour))
        .and_then(|_| {
            let outline = thing_outline.as_ref()?;
            let mask = Mask::new(e.uv, e.radius_px, |x, y| {
                in_loop(x, y) && outline.near(x, y)
            });
            (mask.count >= exemplar::MIN_PIXELS).then_some(mask)
        });
    // An anchor on no thing drawn beside one, on the surface around it (a pen's point just
    // above a peg's top): the surface's colour, and the thing's colour and pixels.
    let beside = (!circled && thing.is_none() && bar_end.is_none())
        .then(|| {
            let surface = region::colour_at(&full, e.uv, 0.35 * e.radius_px)?;
            let (colour, pixels) =
                region::other_thing(&full, e.uv, e.radius_px, surface, 3.0 * e.radius_px)?;
            Some((surface, colour, pixels))
        })
        .flatten();
    // Read again beside its thing, only an arrow's end (where the motion goes: a tail drawn at
    // the hand is beside the hand's own parts, which move with it) of a coloured thing the
    // patch holds enough of; not where what moved is the exemplar already.
    let beside_coloured = beside
        .as_ref()
        .filter(|(_, colour, pixels)| {
            let in_patch = pixels
                .iter()
                .filter(|&&(x, y)| {
                    (x as f64 - e.uv[0]).powi(2) + (y as f64 - e.uv[1]).powi(2)
                        <= e.radius_px * e.radius_px
                })
                .count();
            spec.hints.role == Role::Target
                && masks.is_none()
                && region::is_coloured(*colour)
                && in_patch >= exemplar::MIN_PIXELS
        })
        .map(|(surface, colour, pixels)| (*surface, *colour, pixels));
    if let Some((_, _, pixels)) = beside_coloured.filter(|_| reading == Reading::Anchor) {
        return Some(Found {
            exemplar_uv: e.uv,
            on_thing: false,
            choice: Vec::new(),
            sizes: Vec::new(),
            bar_end: false,
            sized: true,
            beside_lacking: false,
            beside_thing: Some(region::region_of(pixels).centroid),
        });
    }
    // In the view the instruction is registered to, the thing is compared on what moved only,
    // and only on the view pixels that changed: what did not change there is something static
    // in front of or behind it (the gripper's fingers before a handle).
    let (exemplar, own_exemplar, own_pixels) = match (masks, &registered) {
        (Some((with_rim, own)), Some(r)) => {
            let r = Arc::clone(r);
            let keep: Arc<exemplar::ViewFilter> = Arc::new(move |_, x, y| r.changed_at_view(x, y));
            (
                Exemplar::new(&full, &coarse, e.uv, e.radius_px, with_rim).with_own_pixels(&own),
                Some(
                    Exemplar::new(&full, &coarse, e.uv, e.radius_px, own.clone())
                        .with_view_filter(keep),
                ),
                Some(own),
            )
        }
        _ => (
            // Read beside a thing, the patch is compared on that thing and a rim of what is
            // around it, with the thing's own colours: the rest of the patch shows whatever lies
            // beyond the thing from where the instruction was drawn, which another view sees
            // elsewhere (the gripper's fingers behind the peg, where the sketch shows wood).
            match beside_coloured.filter(|_| reading == Reading::Beside) {
                Some((surface, colour, pixels)) => {
                    let outline = region::Outline::new(pixels.iter().copied(), rim);
                    let own = Mask::new(e.uv, e.radius_px, |x, y| outline.holds(x, y));
                    let near = Mask::new(e.uv, e.radius_px, |x, y| outline.near(x, y));
                    let colours = [colour, surface];
                    let keep: Arc<exemplar::ViewFilter> =
                        Arc::new(move |view, x, y| region::is_one_of(view, x, y, &colours));
                    Exemplar::new(&full, &coarse, e.uv, e.radius_px, near)
                        .with_own_pixels(&own)
                        .with_view_filter(keep)
                }
                None => Exemplar::new(
                    &full,
                    &coarse,
                    e.uv,
                    e.radius_px,
                    outlined.unwrap_or_else(|| plain.clone()),
                ),
            },
            None,
            None,
        ),
    };
    // A thing that hardly moved changed little: in the registered view it is also looked for,
    // whole, where it was.
    let unmoved = own_exemplar
        .as_ref()
        .map(|_| Exemplar::new(&full, &coarse, e.uv, e.radius_px, plain.clone()));
    // Found so, it is followed whole into the other views. A circled thing is read there both
    // as it looks whole and as its finds of what moved are — with its own colours, in the
    // amount it needs — and the better reading counts: a find of what moved is judged with
    // those colours, so an unmoved find judged without them loses to it where they say more
    // than the look (seen end on, a bar a little moved lost to its own far end, matched small);
    // where the look says more (a window's handle seen from its other side), it keeps that.
    // (Only a circled thing: its loop bounds what moved to the thing; what moved nearest an
    // anchor not circled may be more than the anchor's place.)
    let circled_unmoved = own_pixels
        .filter(|_| circled && unmoved.is_some())
        .map(|own| Exemplar::new(&full, &coarse, e.uv, e.radius_px, plain).with_own_pixels(&own));
    let followed_whole: Vec<&Exemplar> = unmoved.iter().chain(&circled_unmoved).collect();
    let colour = spec
        .hints
        .colour
        .as_deref()
        .and_then(|c| colour_range(c).map(|r| (c, r)));
    let view_full: Vec<Arc<Prepared>> = (0..ctx.views.len())
        .map(|v| levels.get(ctx, true, v, 1))
        .collect();
    let bonus = |v: usize, uv: [f64; 2], radius: f64| match &colour {
        Some((_, range)) => COLOUR_WEIGHT * colour_fraction(&view_full[v], uv, 0.6 * radius, range),
        None => 0.0,
    };
    // Candidates per view, each view on its own thread: pure CPU work on shared images.
    // (with each view's bars of the colour of the bar an anchor is drawn at the end of)
    let (candidates, bars_in): (Vec<Vec<Candidate>>, Vec<Bars>) = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..ctx.views.len())
            .map(|v| {
                let (registered, colour, view_full, bonus, unmoved) =
                    (&registered, &colour, &view_full, &bonus, &unmoved);
                let exemplar = match (&own_exemplar, registered) {
                    (Some(own), Some(r)) if r.view == v => own,
                    _ => &exemplar,
                };
                scope.spawn(move || {
                    let coarse = levels.get(ctx, true, v, factor);
                    let regions = colour.as_ref().and_then(|(c, _)| levels.regions(ctx, v, c));
                    let own = registered
                        .as_ref()
                        .filter(|r| r.view == v)
                        .map(|r| r.to_view(e.uv));
                    let allowed = |uv: [f64; 2], radius: f64| {
                        let moved_here = match (registered, own) {
                            (Some(r), Some(own)) if r.view == v => {
                                crate::reasoning::sketch::dist(uv, own) <= 0.5 * e.radius_px
                                    || r.changed_fraction_in_view(uv, 0.6 * radius) >= MOVED
                            }
                            _ => true,
                        };
                        // A place showing none of a named colour is not the thing.
                        let coloured = regions
                            .as_ref()
                            .is_none_or(|r| r.any_within(uv, (0.6 * radius).max(2.0)));
                        moved_here && coloured
                    };
                    let mut found = exemplar.search(&view_full[v], &coarse, &allowed);
                    if let (Some(unmoved), Some(own)) = (&unmoved, own) {
                        let reach = (0.5 * e.radius_px).ceil() as i64;
                        if let Some((uv, score, scale)) =
                            unmoved.refine(&view_full[v], own, 1.0, reach)
                        {
                            found.push(Candidate {
                                uv,
                                score,
                                scale,
                                unmoved: true,
                                centred: false,
                                foreshortened: false,
                            });
                        }
                    }
                    let bars = bar_end.map_or_else(Vec::new, |(colour, length, _)| {
                        bars_like(&view_full[v], colour, length)
                    });
                    if let Some((_, _, inset)) = bar_end {
                        bar_ends(exemplar, &view_full[v], &mut found, &bars, inset, &allowed);
                    }
                    if let Some((colour, r)) = thing.filter(|(c, _)| region::is_coloured(*c))
                        && bar_end.is_none()
                    {
                        regions_like(
                            exemplar,
                            &view_full[v],
                            &mut found,
                            colour,
                            r,
                            e.uv,
                            &allowed,
                        );
                    }
                    for c in &mut found {
                        c.score += bonus(v, c.uv, exemplar.radius * c.scale);
                    }
                    found.sort_by(|a, b| b.score.total_cmp(&a.score));
                    (found, bars)
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_default())
            .unzip()
    });
    // A ring's pieces are one thing, around its hole: in a view, the ring of its colour around
    // a place, met within the hole's width at the find's scale (and a little more: a ring seen
    // from nearer its axis is rounder), no wider across than twice that.
    let ring_in = |v: usize, at: [f64; 2], colour: region::Hsv, s: f64| {
        let reach = (0.35 * e.radius_px + 1.5 * hole) * s;
        region::ring_of(
            &view_full[v],
            at,
            colour,
            reach,
            2.5 * reach,
            region::RING_MET / 2,
        )
        .map(|(r, _)| r)
    };
    // Each view's place: the centroid of the thing's own region there, where one of about its
    // colour and size is at the match.
    // With it, the size ratio that region measures (view pixels per instruction pixel), which
    // the patch's matched scale is not for a loose loop: a patch holding the table around a
    // block matches best at half the block's size.
    // (where a find puts the thing's region, and the region of its colour there when it is of
    // the thing's size; with its pixels, none for a ring, and also when it is smaller)
    let grown_at = |v: usize, c: &Candidate| -> Option<([f64; 2], Option<Grown>)> {
        let (colour, r) = thing?;
        let s = c.scale;
        // (a centred candidate is at its region's centroid already: there it is measured)
        let expected = if c.centred {
            c.uv
        } else {
            region_under(c, r.centroid, e.uv)
        };
        let size = r.area as f64 * s * s;
        // The matched scale can be short of the thing's (a patch that holds less of the table
        // around it can match better): the region is measured at the instruction's scale at
        // least. Seeded at its rim (a find at a plate's edge), it reaches across the whole
        // thing, and a flat thing seen at a slant is long for its area (a plate seen from 25°
        // above, 1.8 times the root of its area), longer still where a view sees it nearer
        // than the instruction did: three times the root of the thing's area.
        let limit = (r.area as f64).sqrt() * s.max(1.0) * 3.0;
        // (and its area is bounded at that scale too: a block matched at half its size, whose
        // region is 1.5 times the instruction's, is the block)
        let most = 5.0 * r.area as f64 * s.max(1.0).powi(2);
        let reach = (0.35 * e.radius_px + hole) * s;
        let limit = limit.max(1.5 * e.radius_px * s);
        // A circled thing may be cut short in the instruction by what is in front of it (the
        // fingers over a cup), but its loop was drawn round all of it: a region seeded anywhere
        // in it reaches no farther than the loop is wide (at the find's scale, which again may
        // be short of the thing's).
        let limit = loop_reach
            .filter(|_| circled)
            .map_or(limit, |l| limit.max(2.0 * l * s.max(1.0)));
        // Where nothing of the colour is where the centroid would lie (a large thing matched
        // off its middle, a bin by one rim), the region under the match itself is the thing's.
        // (grown with the thing's own shade in the view, seen where it is grown from)
        let grow = |at: [f64; 2]| {
            let shade = region::shade_near(&view_full[v], at, colour, reach).unwrap_or(colour);
            region::grow_pixels(&view_full[v], at, shade, reach, limit, &|_, _| true)
                .map(|pixels| (region::region_of(&pixels), pixels))
        };
        let grown = if is_ring {
            ring_in(v, expected, colour, s).map(|r| (r, Vec::new()))
        } else {
            grow(expected)
        };
        let grown = grown.or_else(|| {
            region::lacks(&view_full[v], expected, colour, reach)
                .then(|| grow(c.uv))
                .flatten()
        });
        let grown = grown
            .filter(|(found, _)| found.area as f64 <= most)
            .map(|(region, pixels)| Grown {
                whole: region.area as f64 >= 0.2 * size,
                region,
                pixels,
            });
        Some((expected, grown))
    };
    // (a find placed, with the thing's region there: of its size, or smaller)
    let placed_sized = |v: usize, mut c: Candidate| -> (Candidate, Option<Grown>) {
        let (Some(_), Some((expected, grown))) = (thing, grown_at(v, &c)) else {
            return (c, None);
        };
        c.uv = match &grown {
            Some(g) if g.whole => g.region.centroid,
            _ => expected,
        };
        (c, grown)
    };
    let placed = |v: usize, c: Candidate| placed_sized(v, c).0;
    // A thing seen standing in the instruction (a cup) is not a thing seen lying in the views (a
    // plate of its colour), nor the other way round: a choice that every view showing a region
    // of the thing's colour and size at its find sees the other way is something else. (Its
    // picture is upright; a view's vertical is where its calibration puts the world's. A ring's
    // region is not a thing's outline, and a bar's length may point along a view's vertical or
    // across it.)
    // (A tight loop cuts a thing's outline: its shape is its whole region's, where the loop is
    // all that bounds it.)
    let upright = thing
        .filter(|(colour, _)| {
            !is_ring
                && bar_end.is_none()
                && region::bar(&full, e.uv, *colour, BAR_PEN_PX, BAR_REACH * e.radius_px).is_none()
        })
        .and_then(|(colour, r)| {
            let reach = 0.35 * e.radius_px;
            let whole = circled
                .then(|| region::grow(&full, e.uv, colour, reach, region_limit, &|_, _| true))
                .flatten()
                .unwrap_or(r);
            whole.uprightness([0.0, 1.0])
        });
    let other_way = |choice: &[Option<Candidate>]| {
        upright.is_some_and(|want| {
            let mut seen = choice.iter().enumerate().filter_map(|(v, c)| {
                let (_, grown) = grown_at(v, c.as_ref()?)?;
                let r = grown.filter(|g| g.whole)?.region;
                r.uprightness(vertical_at(&ctx.cameras[v], r.centroid)?)
            });
            let first = seen.next();
            first.is_some_and(|f| {
                region::stand_otherwise(want, f) && seen.all(|u| region::stand_otherwise(want, u))
            })
        })
    };
    // A find whose colour runs on far beyond the thing's own region (at the find's scale) is
    // part of something larger of that colour — the arm, for a red handle — not the thing.
    // (A circled thing's colour may fill its loop, up to where the loop was drawn: there, its
    // region is what of its colour the loop holds.)
    let extent = thing.or_else(|| {
        let colour = region::colour_at(&full, e.uv, 0.35 * e.radius_px)?;
        let limit = 3.0 * e.radius_px;
        let r = region::grow(&full, e.uv, colour, 0.35 * e.radius_px, limit, &in_loop)?;
        (circled && r.area >= exemplar::MIN_PIXELS).then_some((colour, r))
    });
    // The test holds only for a thing whose colour ends within that reach in the instruction
    // too (a bar the loop cuts across goes on beyond it: its size is not known).
    let extent = extent.filter(|(colour, r)| {
        let limit = LARGER * (r.area as f64).sqrt();
        let reach = 0.35 * e.radius_px + hole;
        !region::runs_beyond(&full, r.centroid, *colour, reach, limit)
    });
    let larger = |v: usize, c: &Candidate| {
        extent.is_some_and(|(colour, r)| {
            let s = c.scale;
            let at = region_under(c, r.centroid, e.uv);
            let limit = LARGER * (r.area as f64).sqrt() * s.max(1.0);
            let reach = (0.35 * e.radius_px + hole) * s;
            region::runs_beyond(&view_full[v], at, colour, reach, limit)
        })
    };
    // A coloured thing keeps its hue and saturation in every view, whatever the shading: a
    // find with none of the thing's colour near where its region would lie is something
    // else that the patch around it resembles (the wood grain beside a brown cube).
    // So is a find with none of the colour of the bar an anchor is drawn at the end of.
    let lacking = |v: usize, c: &Candidate| {
        let reach = LACKING_REACH * e.radius_px * c.scale;
        thing.is_some_and(|(colour, r)| {
            let at = region_under(c, r.centroid, e.uv);
            region::is_coloured(colour)
                && if is_ring {
                    ring_in(v, at, colour, c.scale).is_none()
                } else {
                    region::lacks(&view_full[v], at, colour, reach)
                }
        }) || bar_end.is_some_and(|(colour, ..)| region::lacks(&view_full[v], c.uv, colour, reach))
    };
    // A thing set in a surface of one colour in the instruction — a handle in a drawer's front,
    // a block on a wooden table — has that surface around it seen from anywhere: a find with
    // none of it near is something else of the thing's look (the gripper's dark fingers in
    // the air, for a dark handle). (Not a thing among several colours, none covering most of
    // the ring around it; nor a ring, whose region was grown from what its hole shows.)
    let set_in = thing
        .zip(thing_outline.as_ref())
        .filter(|_| !is_ring)
        .and_then(|((colour, r), outline)| {
            region::surround(&full, outline, colour, r.centroid, SURROUND * e.radius_px)
        });
    let unset = |v: usize, c: &Candidate| {
        set_in.zip(thing).is_some_and(|(surface, (_, r))| {
            let at = region_under(c, r.centroid, e.uv);
            region::lacks(&view_full[v], at, surface, SURROUND * e.radius_px * c.scale)
        })
    };
    let penalty = |v: usize, c: &Candidate| {
        if larger(v, c) || lacking(v, c) || unset(v, c) {
            choice::PLATEAU_PENALTY
        } else {
            0.0
        }
    };
    let choice = if consistent && ctx.views.len() >= 2 {
        let primaries: Vec<usize> = match &registered {
            Some(r) if !candidates[r.view].is_empty() => vec![r.view],
            _ => (0..ctx.views.len()).collect(),
        };
        let refs: Vec<&Prepared> = view_full.iter().map(|p| &**p).collect();
        // A primary match may sit a few pixels off the thing, and its epipolar line then misses
        // the thing in a view that sees it small (a cube on wood of its colour). So each is
        // followed also from its own region's centroid, where the thing is placed in the end —
        // when that region is the thing's own: of a size the instruction bounds (`extent`), and
        // not part of something larger.
        // A candidate that another view's own search found too, where the calibrations put it,
        // is followed whatever its rank: two searches agreeing say more than either's score (a
        // ball matched whole in both views, ranked in each below wood grain matched at a third
        // of its size).
        let workspace = ctx.input.scene.workspace.as_ref();
        // A bar's ends are paired across views together: a choice of one end in each view pairs
        // the bars' other ends too, and those must meet where the calibrations put one point in
        // the workspace. (A line seen from two sides has one end's sight lines cross the other
        // end's in the air: either pairing meets, but only one pairs both ends.)
        let other_end = |v: usize, c: &Candidate| {
            let (b, _) = bars_in
                .get(v)?
                .iter()
                .find(|(b, s)| on_bar(b, exemplar.radius * s, c.uv))?;
            let t = b.offset_of(c.uv);
            let [lo, hi] = b.along;
            Some(Candidate {
                uv: b.at(if t - lo < hi - t { hi } else { lo }),
                foreshortened: true,
                ..*c
            })
        };
        let ends_crossed = |choice: &[Option<Candidate>]| {
            let mut found = choice
                .iter()
                .enumerate()
                .filter_map(|(v, c)| Some((v, other_end(v, c.as_ref()?)?)));
            let Some((p, first)) = found.next() else {
                return false;
            };
            found.any(|(v, o)| !choice::consistent(&ctx.cameras, p, &first, v, &o, workspace))
        };
        let mut followed = vec![Vec::new(); candidates.len()];
        for &p in &primaries {
            // (a partner among the few best of a view that is followed too is met from there)
            let agreed = |c: &Candidate| {
                (0..candidates.len()).filter(|&v| v != p).any(|v| {
                    let met_from_there = if primaries.contains(&v) {
                        PER_PRIMARY
                    } else {
                        0
                    };
                    candidates[v]
                        .iter()
                        .skip(met_from_there)
                        .any(|o| choice::consistent(&ctx.cameras, p, c, v, o, workspace))
                })
            };
            followed[p] = candidates[p]
                .iter()
                .enumerate()
                .filter(|&(i, c)| i < PER_PRIMARY || agreed(c))
                .flat_map(|(_, c)| {
                    let centred = (extent.is_some() && !larger(p, c))
                        .then(|| Candidate {
                            centred: true,
                            ..placed(p, *c)
                        })
                        .filter(|centred| centred.uv != c.uv);
                    std::iter::once(*c).chain(centred)
                })
                .collect();
            // A bar's ends are what an anchor drawn at one is; they are few, and all followed.
            followed[p].extend(
                candidates[p]
                    .iter()
                    .skip(PER_PRIMARY)
                    .filter(|c| c.centred && !agreed(c)),
            );
        }
        // The searches along epipolar lines do not depend on what is passed over: made once.
        let lines = choice::line_searches(
            &exemplar,
            &followed_whole,
            &ctx.cameras,
            &refs,
            &followed,
            &primaries,
            ctx.input.scene.workspace.as_ref(),
            &bonus,
        );
        // `passed_over`: places (view, pixel, radius) that show something else.
        let choose = |passed_over: &[(usize, [f64; 2], f64)], strict: bool| {
            let penalty = |v: usize, c: &Candidate| {
                let elsewhere = passed_over
                    .iter()
                    .any(|&(w, uv, r)| w == v && dist(c.uv, uv) <= r);
                if elsewhere {
                    choice::PLATEAU_PENALTY
                } else {
                    penalty(v, c)
                }
            };
            choice::choose(
                &ctx.cameras,
                &candidates,
                &followed,
                &primaries,
                ctx.input.scene.workspace.as_ref(),
                &lines,
                &penalty,
                &|choice: &[Option<Candidate>]| {
                    (!strict || (!other_way(choice) && !ends_crossed(choice)))
                        && (avoid.is_empty() || {
                            // (judged where the find is placed in the end, as the spot avoided was)
                            let placed: Vec<Option<Candidate>> = choice
                                .iter()
                                .enumerate()
                                .map(|(v, c)| c.map(|c| placed(v, c)))
                                .collect();
                            let mine = Spot::of(ctx, &placed, e.radius_px, bar_end.is_some());
                            avoid.iter().all(|q| !mine.same_as(q))
                        })
                },
            )
        };
        // (judged by posture and by a bar's other ends where any choice passes: a thing seen
        // another way in every view, or a bar with an end hidden, is better placed than not)
        let choose = |passed_over: &[(usize, [f64; 2], f64)]| {
            let choice = choose(passed_over, true);
            if (upright.is_some() || bar_end.is_some()) && choice.iter().all(Option::is_none) {
                choose(passed_over, false)
            } else {
                choice
            }
        };
        // A find explained as something that stood still is passed over, and so is the next one
        // (a look-alike as large as the gripper offers several finds), a few times at most; only
        // for a circled thing known by what of it moved (what an arrow ends at may be a place
        // beside a thing, whose look-alikes say nothing).
        let mut choice = choose(&[]);
        let mut passed_over = Vec::new();
        if let Some(r) = registered
            .as_ref()
            .filter(|_| circled && own_exemplar.is_some())
        {
            for _ in 0..STILL_ROUNDS {
                let still = still_lookalikes(
                    ctx,
                    r,
                    &exemplar,
                    &refs,
                    &choice,
                    &bonus,
                    &penalty,
                    (e.uv, e.radius_px),
                );
                if still.is_empty() {
                    break;
                }
                passed_over.extend(still);
                choice = choose(&passed_over);
            }
        }
        choice
    } else {
        candidates
            .iter()
            .map(|c| c.first().copied().filter(|c| c.score >= VISIBLE_THRESHOLD))
            .collect()
    };
    // A patch drawn on no thing (an arrow's end in the air or on bare table) that its own
    // picture shows as well elsewhere is a texture, not a place: a find matched no better than
    // that is the texture again wherever the views show it (wood grain), and says nothing of
    // where the end is. The anchor is then not found, and the path carries it with its things.
    let beside_thing = || {
        beside
            .as_ref()
            .is_some_and(|(_, _, pixels)| pixels.len() >= exemplar::MIN_PIXELS)
    };
    // (the instruction image is searched only when there is a find to judge)
    let on_thing = thing.is_some() || bar_end.is_some();
    let choice = if choice.iter().all(Option::is_none)
        || circled
        || on_thing
        || own_exemplar.is_some()
        || beside_thing()
    {
        choice
    } else {
        // (the background is the best of one picture's matches; another picture of the same
        // texture, more of it or at other scales, holds a match a little better by chance: a
        // find must close at least half the gap from there to a perfect match to say more)
        let background = exemplar.background_level();
        let level = background + TEXTURE_MARGIN * (1.0 - background);
        if choice.iter().flatten().all(|c| c.score <= level) {
            vec![None; choice.len()]
        } else {
            choice
        }
    };
    // Whether what was found is as large as the instruction shows the thing, from where the
    // instruction camera saw it (the registered view's, or the view standing in for it, read
    // at the same place of its picture). Only for a thing circled or of its own region, whose
    // patch shows the thing at one depth; the patch at an arrow's end in the air holds
    // whatever lies beyond it. (Only where keypoints are kept apart: the views read jointly.)
    let sized = ctx
        .input
        .scene
        .workspace
        .as_ref()
        .filter(|_| consistent && (circled || thing.is_some()))
        .and_then(|ws| {
            let (v, uv, px_per_px) = instruction_camera(ctx, e.instruction, e.uv)?;
            choice::Size::from_instruction(&ctx.cameras[v], uv, px_per_px, ws)
        })
        .is_none_or(|size| size.admits(&ctx.cameras, &choice));
    let (choice, grown): (Vec<Option<Candidate>>, Vec<_>) = choice
        .into_iter()
        .enumerate()
        .map(|(v, c)| match c.map(|c| placed_sized(v, c)) {
            Some((c, grown)) => (Some(c), grown),
            None => (None, None),
        })
        .unzip();
    // A thing hidden in part in a view (a block behind the gripper's fingers) is seen there
    // smaller than another view's find of it says it would be at the depths the two meet at,
    // and what is seen of it is off its middle: its whole outline, at the size it would be, is
    // placed where it covers what is seen of it and none of the surface seen around it.
    // (Only for a thing set in a surface, whose whole outline the instruction shows: one the
    // gripper stands in front of there is itself cut short. Occlusion only makes a thing look
    // smaller, so the largest other view's size is the one to trust. Only where the views are
    // read jointly.)
    let shape: Option<Vec<(i64, i64)>> = thing_outline
        .as_ref()
        .filter(|_| consistent && !is_ring && bar_end.is_none())
        .filter(|o| set_in.is_some_and(|s| o.rim_share(&full, s) >= WHOLE_RIM))
        .map(|o| o.pixels().copied().collect());
    let whole_at = |v: usize, c: &Candidate| -> Option<[f64; 2]> {
        let (shape, surface) = (shape.as_ref()?, set_in?);
        let (_, r) = thing?;
        let size_of = |g: &Grown| g.size(&r);
        let seen = grown[v].as_ref()?;
        let expected = (0..choice.len())
            .filter(|&w| w != v)
            .filter_map(|w| {
                let o = choice[w]?;
                let size_w = grown[w].as_ref().filter(|g| g.whole).map(size_of)?;
                let (x, _, _) = choice::meet(&ctx.cameras, (v, c.uv), (w, o.uv))?;
                let (zv, zw) = (
                    ctx.cameras[v].point_in_camera(&x).z,
                    ctx.cameras[w].point_in_camera(&x).z,
                );
                (zv > 0.0 && zw > 0.0)
                    .then(|| size_w * (ctx.cameras[v].fx / zv) / (ctx.cameras[w].fx / zw))
            })
            .fold(None, |a: Option<f64>, s| Some(a.map_or(s, |a| a.max(s))))?;
        if size_of(seen) >= HIDDEN_IN_PART * expected {
            return None;
        }
        let around = 2.0 * expected * (shape.len() as f64).sqrt();
        let surface = region::shade_near(&view_full[v], c.uv, surface, around).unwrap_or(surface);
        region::completed(&view_full[v], shape, expected, &seen.pixels, surface)
    };
    let choice: Vec<Option<Candidate>> = choice
        .iter()
        .enumerate()
        .map(|(v, c)| {
            c.map(|mut c| {
                if let Some(uv) = whole_at(v, &c) {
                    c.uv = uv;
                }
                c
            })
        })
        .collect();
    let sizes: Vec<Option<f64>> = grown
        .iter()
        .map(|g| Some(g.as_ref().filter(|g| g.whole)?.size(&thing?.1)))
        .collect();
    // What is drawn beside a thing has that thing beside it wherever it is seen: a find of the
    // whole patch with none of the thing's colour near is the surface around it matched
    // elsewhere (wood at the table's edge), and the anchor is read again on the thing itself.
    let beside_lacking = reading != Reading::Beside
        && beside_coloured.is_some_and(|(_, colour, _)| {
            choice.iter().enumerate().any(|(v, c)| {
                c.is_some_and(|c| {
                    let reach = e.radius_px * c.scale;
                    region::lacks(&view_full[v], c.uv, colour, reach)
                })
            })
        });
    Some(Found {
        exemplar_uv,
        on_thing,
        choice,
        sizes,
        bar_end: bar_end.is_some(),
        sized,
        beside_lacking,
        beside_thing: None,
    })
}

/// An arrow's end drawn beside a thing (a pen's point just above a peg) placed beside where the
/// thing is found: the thing is pointed at as if the anchor were on it, jointly across views,
/// and in each view the anchor lies off it as far and as the instruction drew it — along the
/// world's vertical as far in metres (what lies above a thing lies above it from anywhere),
/// across it at the thing's size there. The end itself, a point in the air, is not something
/// two views see alike: its patch matched in each lands it at heights the views disagree on,
/// and a joint choice of such finds slides one along its epipolar line off the thing.
/// `None` where the thing, or the instruction's vertical, is not found.
fn point_beside(
    ctx: &Context<'_>,
    levels: &Levels,
    spec: &KeypointSpec,
    avoid: &[Spot],
    thing_uv: [f64; 2],
) -> Option<Found> {
    let e = spec.hints.exemplar.as_ref()?;
    let mut on_thing = spec.clone();
    if let Some(x) = on_thing.hints.exemplar.as_mut() {
        x.uv = thing_uv;
    }
    let thing = point_with(ctx, levels, &on_thing, true, avoid, Reading::Patch)?;
    let (v, thing_in_camera, k) = instruction_camera(ctx, e.instruction, thing_uv)?;
    let camera = &ctx.cameras[v];
    let frame = |vertical: [f64; 2]| {
        let n = vertical[0].hypot(vertical[1]);
        (n > 1e-9).then(|| ([vertical[0] / n, vertical[1] / n], n))
    };
    let (up, up_px) = frame(vertical_at(camera, thing_in_camera)?)?;
    let across = [-up[1], up[0]];
    let d = [e.uv[0] - thing_uv[0], e.uv[1] - thing_uv[1]];
    // (the end's offset from the thing in instruction pixels, along the vertical and across it;
    // `up_px` is how many span 2 cm of height there)
    let (along_px, across_px) = (
        d[0] * up[0] + d[1] * up[1],
        d[0] * across[0] + d[1] * across[1],
    );
    let up_px = up_px / k;
    let choice = thing
        .choice
        .iter()
        .enumerate()
        .map(|(v, c)| {
            let mut c = (*c)?;
            let size = thing.sizes[v].unwrap_or(c.scale);
            let (up_v, up_v_px) = frame(vertical_at(&ctx.cameras[v], c.uv)?)?;
            let across_v = [-up_v[1], up_v[0]];
            let along = along_px / up_px * up_v_px;
            let side = across_px * size;
            c.uv = [
                c.uv[0] + along * up_v[0] + side * across_v[0],
                c.uv[1] + along * up_v[1] + side * across_v[1],
            ];
            Some(c)
        })
        .collect();
    Some(Found {
        exemplar_uv: e.uv,
        on_thing: false,
        choice,
        sizes: thing.sizes,
        bar_end: false,
        sized: thing.sized,
        beside_lacking: false,
        beside_thing: None,
    })
}

/// The camera that took instruction image `instruction` — the view it is registered to, or the
/// view standing in for it, read at the same place of its picture — with where instruction
/// pixel `uv` lies in that view and how many of its pixels one instruction pixel spans.
fn instruction_camera(
    ctx: &Context<'_>,
    instruction: usize,
    uv: [f64; 2],
) -> Option<(usize, [f64; 2], f64)> {
    match ctx.registration().get(instruction) {
        Some(r) => Some((r.view, r.to_view(uv), 1.0)),
        None => {
            let v = ctx.registration().most_alike(instruction)?;
            let w = ctx.instructions.get(instruction)?.width;
            let k = f64::from(ctx.cameras[v].width) / w as f64;
            Some((v, [uv[0] * k, uv[1] * k], k))
        }
    }
}

/// The share of a thing's rim in the instruction that is the surface it is set in when the
/// instruction shows it whole, with nothing against or in front of it (the rest: its shadow's
/// edge, pixels blended at its border).
const WHOLE_RIM: f64 = 0.9;

/// How much smaller (in size, the root of area) than another view says a thing may look in a
/// view before it is taken to be hidden in part there: a cube's outline varies by less from
/// any two viewpoints above it.
const HIDDEN_IN_PART: f64 = 0.7;

/// A thing's region in a view (see `grown_at` in [`point_with`]).
struct Grown {
    region: region::Region,
    /// Its pixels (none for a ring's).
    pixels: Vec<(i64, i64)>,
    /// Whether it is about as large as the thing is at the find's scale: smaller, it is a speck
    /// of the colour, or the thing hidden in part.
    whole: bool,
}

impl Grown {
    /// Its size ratio to the thing's region `r` in the instruction (view pixels per
    /// instruction pixel).
    fn size(&self, r: &region::Region) -> f64 {
        (self.region.area as f64 / r.area as f64).sqrt()
    }
}

/// How far from a thing's region (in patch radii) the surface it is set in is looked for.
const SURROUND: f64 = 1.5;

/// How much less alike than a view's find a look-alike that stood still (in the registered
/// view) may be and still be what that view sees there.
const STILL_MARGIN: f64 = 0.1;
/// How many times over finds explained as something that stood still are passed over.
const STILL_ROUNDS: usize = 3;

/// The finds of `choice` in the views the instruction is not registered to that are better
/// explained as something that stood still since the instruction: along the find's epipolar
/// line, the registered view shows, where nothing changed, one look-alike that stands out on
/// the line, about as alike as the find, away from where the thing is and was, and *nearer* to
/// the find's camera than the thing would be, so that this view would see it there in front of
/// the thing; and like the thing in the ways the joint choice asks of a find (not part of
/// something larger of its colour, such as the red arm for a red lever, whose every pixel is on
/// some line). The instruction says that look-alike is not the thing (the thing is what moved),
/// and what stands still in one view stands still in all: the gripper's white fingers, for a
/// white mug, are the same fingers from either side. Returned as (view, pixel, radius) to pass
/// over; none when the thing itself was found where it was (`unmoved`). `instruction_uv` and
/// `radius_px` are the thing's patch in the instruction.
#[allow(clippy::too_many_arguments)]
fn still_lookalikes(
    ctx: &Context<'_>,
    registered: &crate::registration::Registered,
    exemplar: &Exemplar,
    views: &[&Prepared],
    choice: &[Option<Candidate>],
    bonus: &(dyn Fn(usize, [f64; 2], f64) -> f64 + Sync),
    penalty: &dyn Fn(usize, &Candidate) -> f64,
    (instruction_uv, radius_px): ([f64; 2], f64),
) -> Vec<(usize, [f64; 2], f64)> {
    // Where the instruction showed the thing: a look-alike there is the thing itself, moved
    // less than its size (a door handle that overlaps where it was).
    let was_here = registered.to_view(instruction_uv);
    let p = registered.view;
    let Some(primary) = choice.get(p).copied().flatten().filter(|c| !c.unmoved) else {
        return Vec::new();
    };
    // Only the places of the registered view where nothing changed.
    let still = |v: usize, uv: [f64; 2], radius: f64| {
        if v == p && registered.changed_fraction_in_view(uv, 0.6 * radius) >= MOVED {
            -10.0
        } else {
            bonus(v, uv, radius)
        }
    };
    let mut passed_over = Vec::new();
    for (v, find) in choice.iter().enumerate() {
        let Some(find) = find.filter(|_| v != p) else {
            continue;
        };
        let lookalike = choice::along_line(
            exemplar,
            &ctx.cameras,
            views,
            v,
            &find,
            p,
            ctx.input.scene.workspace.as_ref(),
            &still,
        );
        // One thing stands out along the line; a look-alike matched as well elsewhere on it is
        // the texture of what is behind (wood grain, for a brown cube), not one thing.
        let runner_up = lookalike.get(1).map_or(f64::NEG_INFINITY, |n| n.score);
        let lookalike = lookalike
            .into_iter()
            .next()
            .filter(|l| l.score - runner_up >= STILL_MARGIN);
        // How far along the find's ray the thing (met by the primary's ray) and the look-alike
        // (met by its own) would stand: the view sees the nearer of the two there, so a
        // look-alike behind the thing explains nothing (the wood behind a brown cube), and one
        // less than the thing's size in front of it may be a part of it or of what holds it.
        let along =
            |uv: [f64; 2]| depth_where_rays_meet(&ctx.cameras[v], find.uv, &ctx.cameras[p], uv);
        if let Some(l) = lookalike
            && penalty(p, &l) <= 0.0
            && l.score >= choice::SEEN
            && l.score >= find.score - STILL_MARGIN
            && dist(l.uv, primary.uv) > radius_px
            && dist(l.uv, was_here) > radius_px
            && let (Some(thing), Some(still)) = (along(primary.uv), along(l.uv))
            && still < thing - 2.0 * exemplar.radius * find.scale * thing / ctx.cameras[v].fx
        {
            passed_over.push((v, find.uv, 0.5 * exemplar.radius * find.scale));
        }
    }
    passed_over
}

/// How far along the ray of view pixel `uv_a` of camera `a` it comes closest to the ray of
/// pixel `uv_b` of camera `b` (`None` for parallel rays or a pixel with no ray).
fn depth_where_rays_meet(
    a: &crossinstruct_core::camera::Camera,
    uv_a: [f64; 2],
    b: &crossinstruct_core::camera::Camera,
    uv_b: [f64; 2],
) -> Option<f64> {
    let ra = a.unproject(nalgebra::Point2::new(uv_a[0], uv_a[1]))?;
    let rb = b.unproject(nalgebra::Point2::new(uv_b[0], uv_b[1]))?;
    ra.closest_approach(&rb).map(|(s, _)| s)
}

/// The ends of the view's `bars` (see [`bars_like`]), each a candidate scored where it is, in
/// place of the candidates along those bars (what the anchor is drawn at is an end, not the
/// middle): a bar's scale is its length against the instruction's, its end `inset` pixels in
/// as the anchor was drawn.
fn bar_ends(
    exemplar: &Exemplar,
    view: &Prepared,
    found: &mut Vec<Candidate>,
    bars: &[(region::Bar, f64)],
    inset: f64,
    allowed: &dyn Fn([f64; 2], f64) -> bool,
) {
    found.retain(|c| {
        !bars
            .iter()
            .any(|(b, s)| on_bar(b, exemplar.radius * s, c.uv))
    });
    for &(b, s) in bars {
        let radius = exemplar.radius * s;
        for offset in [b.along[0] + inset * s, b.along[1] - inset * s] {
            let uv = b.at(offset);
            if !allowed(uv, radius) {
                continue;
            }
            if let Some(score) = exemplar.score_at(view, uv, s) {
                found.push(Candidate {
                    uv,
                    score,
                    scale: s,
                    unmoved: false,
                    centred: true,
                    foreshortened: true,
                });
            }
        }
    }
}

/// A view's bars, each with its size ratio (view pixels per instruction pixel).
type Bars = Vec<(region::Bar, f64)>;

/// A view's bars of `colour` as long as one of `length` (instruction pixels) may look.
fn bars_like(view: &Prepared, colour: region::Hsv, length: f64) -> Bars {
    region::bars(view, colour, BAR_SCALES[0] * length)
        .into_iter()
        .map(|b| {
            let s = b.length() / length;
            (b, s)
        })
        .filter(|(_, s)| *s <= BAR_SCALES[1])
        .collect()
}

/// How many of a view's regions of a thing's colour are offered as candidates, the best scored.
const REGIONS_OFFERED: usize = 4;

/// The view's regions of the colour of a thing with its own region (`region`, instruction
/// pixels, around the patch at `patch_uv`), each a candidate at its centroid scored by the patch
/// at the scale its size says, besides the patch's own matches: a small thing on a textured
/// surface (an orange ball on wood) can be matched less well than the texture, whose grain
/// the patch around the thing holds too, so the search alone may not reach it. A region is
/// offered at sizes [`BAR_SCALES`] allows (view pixels per instruction pixel); the
/// [`REGIONS_OFFERED`] best are kept.
fn regions_like(
    exemplar: &Exemplar,
    view: &Prepared,
    found: &mut Vec<Candidate>,
    colour: region::Hsv,
    region: region::Region,
    patch_uv: [f64; 2],
    allowed: &dyn Fn([f64; 2], f64) -> bool,
) {
    let area = region.area as f64;
    let areas = BAR_SCALES[0].powi(2) * area..=BAR_SCALES[1].powi(2) * area;
    let mut offered: Vec<Candidate> = region::regions_of(view, colour, areas)
        .into_iter()
        .filter_map(|r| {
            let s = (r.area as f64 / area).sqrt();
            let uv = r.centroid;
            if !allowed(uv, exemplar.radius * s) {
                return None;
            }
            // (the patch is centred where it was drawn, the region's centroid is the thing's)
            let at = [
                uv[0] + (patch_uv[0] - region.centroid[0]) * s,
                uv[1] + (patch_uv[1] - region.centroid[1]) * s,
            ];
            let score = exemplar.score_at(view, at, s)?;
            Some(Candidate {
                uv,
                score,
                scale: s,
                unmoved: false,
                centred: true,
                foreshortened: false,
            })
        })
        .collect();
    offered.sort_by(|a, b| b.score.total_cmp(&a.score));
    found.extend(offered.into_iter().take(REGIONS_OFFERED));
}

/// Whether `p` lies on bar `b` as a match of a patch of `radius` on it would: within the
/// patch's radius of its axis, between its ends.
fn on_bar(b: &region::Bar, radius: f64, p: [f64; 2]) -> bool {
    let t = b.offset_of(p);
    let q = b.at(t);
    dist(p, q) <= radius && t >= b.along[0] - radius && t <= b.along[1] + radius
}

/// The image direction of the world's vertical at pixel `uv` of `camera`'s picture (the
/// vertical through any point on the pixel's ray runs through it that way).
fn vertical_at(camera: &crossinstruct_core::camera::Camera, uv: [f64; 2]) -> Option<[f64; 2]> {
    let ray = camera.unproject(nalgebra::Point2::new(uv[0], uv[1]))?;
    let p = ray.at_height(0.0, 0.05).unwrap_or_else(|| ray.at(1.0));
    let (a, b) = (
        camera.project(&p)?,
        camera.project(&(p + nalgebra::Vector3::new(0.0, 0.0, 0.02)))?,
    );
    Some([b.x - a.x, b.y - a.y])
}

/// Where a match `c` of the exemplar centred at `exemplar_uv` puts the thing's region whose
/// centroid is `centroid` in the instruction image: the same offset, at the match's scale (none
/// for a match already moved onto its region).
fn region_under(c: &Candidate, centroid: [f64; 2], exemplar_uv: [f64; 2]) -> [f64; 2] {
    if c.centred {
        return c.uv;
    }
    [
        c.uv[0] + c.scale * (centroid[0] - exemplar_uv[0]),
        c.uv[1] + c.scale * (centroid[1] - exemplar_uv[1]),
    ]
}

/// Where a view sees a find, and the radius of its patch there (pixels).
type Seen = Option<([f64; 2], f64)>;

/// Where a keypoint was found: its lifted position and, per view, its pixel and the radius
/// (view pixels) of the patch that matched there.
struct Spot {
    position: Option<[f64; 3]>,
    pixels: Vec<Seen>,
    /// Found at an end of a bar (see [`bar_ends`]).
    bar_end: bool,
}

impl Spot {
    fn of(ctx: &Context<'_>, choice: &[Option<Candidate>], radius_px: f64, bar_end: bool) -> Spot {
        Spot {
            position: crate::lifting::lift_pixels(ctx, &pixels(choice)),
            pixels: choice
                .iter()
                .map(|c| c.map(|c| (c.uv, radius_px * c.scale)))
                .collect(),
            bar_end,
        }
    }

    /// One spot: within [`SAME_SPOT`] of each other, or — for a thing larger than that (a
    /// plate, and the cup drawn beside it found on its far rim) — one within the other's patch
    /// in every view that sees both, two views at least. Two ends of bars are one end if one
    /// view finds them at one end (the two ends of a line an arrow runs along, one view pairing
    /// the wrong ends, whose rays then meet in the air).
    fn same_as(&self, other: &Spot) -> bool {
        if let (Some(p), Some(q)) = (self.position, other.position)
            && (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f64>().sqrt() < SAME_SPOT
        {
            return true;
        }
        let one_end = |(a, b): (&Seen, &Seen)| {
            a.zip(*b)
                .is_some_and(|((a, ra), (b, rb))| dist(a, b) <= 0.5 * ra.min(rb))
        };
        if self.bar_end && other.bar_end && self.pixels.iter().zip(&other.pixels).any(one_end) {
            return true;
        }
        let both: Vec<bool> = self
            .pixels
            .iter()
            .zip(&other.pixels)
            .filter_map(|(a, b)| {
                let ((a, ra), (b, rb)) = ((*a)?, (*b)?);
                Some(dist(a, b) <= ra.max(rb))
            })
            .collect();
        both.len() >= 2 && both.iter().all(|&within| within)
    }
}

/// Two keypoints drawn at different places are different things: when two land on one spot,
/// the one whose find there is not of its thing's size, else the one whose choice scored less,
/// is looked for again, anywhere but there.
fn keep_apart(
    ctx: &Context<'_>,
    levels: &Levels,
    keypoints: &[KeypointSpec],
    found: &mut [Option<Found>],
) {
    let radius = |k: usize| {
        keypoints[k]
            .hints
            .exemplar
            .as_ref()
            .map_or(0.0, |e| e.radius_px)
    };
    let spot = |k: usize, f: &Found| Spot::of(ctx, &f.choice, radius(k), f.bar_end);
    let mut avoided: Vec<Vec<Spot>> = (0..found.len()).map(|_| Vec::new()).collect();
    for _ in 0..keypoints.len() {
        // (each keypoint's spot lifted once per round, not once per pair)
        let mut spots: Vec<Option<Spot>> = found
            .iter()
            .enumerate()
            .map(|(k, f)| f.as_ref().map(|f| spot(k, f)))
            .collect();
        let mut clash = None;
        'outer: for i in 0..found.len() {
            for j in i + 1..found.len() {
                let (Some(a), Some(b), Some(p), Some(q)) =
                    (&found[i], &found[j], &spots[i], &spots[j])
                else {
                    continue;
                };
                let apart_in_sketch =
                    match (&keypoints[i].hints.exemplar, &keypoints[j].hints.exemplar) {
                        (Some(x), Some(y)) => {
                            x.instruction != y.instruction
                                || crate::reasoning::sketch::dist(x.uv, y.uv)
                                    > x.radius_px.max(y.radius_px)
                        }
                        _ => false,
                    };
                if !apart_in_sketch {
                    continue;
                }
                if p.same_as(q) {
                    // The one whose find is not of its thing's size is mistaken (a plate's patch
                    // matched on a cup's top, at half the plate's size); else the less sure.
                    let total = |f: &Found| f.choice.iter().flatten().map(|c| c.score).sum::<f64>();
                    let first_yields = match (a.sized, b.sized) {
                        (false, true) => true,
                        (true, false) => false,
                        _ => total(a) < total(b),
                    };
                    clash = Some(if first_yields { (i, j) } else { (j, i) });
                    break 'outer;
                }
            }
        }
        let Some((k, other)) = clash else { return };
        avoided[k].extend(spots[other].take());
        found[k] = point_one(ctx, levels, &keypoints[k], true, &avoided[k]);
    }
}

fn pixels(choice: &[Option<Candidate>]) -> Vec<Option<PointedPixel>> {
    choice
        .iter()
        .map(|c| {
            c.map(|c| PointedPixel {
                uv: c.uv,
                confidence: 1.0,
            })
        })
        .collect()
}
