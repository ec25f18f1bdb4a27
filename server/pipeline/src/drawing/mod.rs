//! The drawing stage (DESIGN §2): one 2D trajectory per view, all of the plan's length. The
//! OpenAI reasoner draws them itself ([`crate::openai`]); the built-in reasoner carries the
//! operator's sketch into the new scene — the drawn path is the demonstration:
//!
//! 1. **The instruction's camera** ([`camera`]): the view that took the instruction image when
//!    it is registered to one, else the best-matched view standing in for it.
//! 2. **Anchors.** Each path's anchors (its tail, head, joints and the circles it passes
//!    through) as the pointer found them, lifted. A circled thing is trusted; what lies under an
//!    end that no circle holds is trusted only where the path can be: for a thing moved along
//!    its support, at about the thing's height (a "destination" far above or below is the floor
//!    or a wall seen past the arrow's end — unless every other view sees the end hidden behind
//!    the thing: then it is where the instruction's own view sees it, at the thing's height);
//!    for the free hand, where it is drawn on a thing bounded in the instruction image, else at
//!    a depth in the instruction's scene near the path's other anchors (a corner drawn in the
//!    air, where the pointer can only find the background behind it, is not); and an end drawn
//!    within two loop radii of a circled thing only where that thing's move takes it (a
//!    press's end just below a lever).
//! 3. **Transfer** ([`transfer`]): the path through 3D, carried with its anchors.
//! 4. **Motion** ([`motion`]): the words' events along the carried geometry; densified to the
//!    plan's steps and projected into every view, so every view draws the same 3D path.

pub mod camera;
pub mod height;
pub mod motion;
pub mod transfer;

use std::time::Instant;

use crossinstruct_core::camera::Camera;
use crossinstruct_core::plan::{Keypoint, PointedPixel, Stage};
use nalgebra::{Point2, Point3, Vector3};
use serde_json::{Value, json};

use crate::PipelineError;
use crate::backend::{Context, DrawInput, DrawingOut, KeypointSpec, Motion as MotionHints};
use crate::reasoning::sketch::dist;
use crate::reasoning::{Action, PathPlan, Program, StopKind};
use camera::{InstructionCamera, MatchedAnchor};
use motion::{Carried, Motion, densify};
use transfer::{Anchored, Surface, carry, in_sketch_scene};

/// How far (metres) an end that no circle holds may lie above or below the thing moved along
/// its support (at least; the thing's own radius when larger).
const SUPPORT_HEIGHT_SLACK: f64 = 0.05;
/// Pixels within which a keypoint found in the registered view is where it was in the
/// instruction image.
const UNMOVED_PX: f64 = 5.0;
/// How much nearer or further (metres) from the instruction's camera than the path's other
/// anchors an end that no circle holds may lie on a free motion.
const FREE_DEPTH_SLACK: f64 = 0.35;
/// Loop radii within which an end drawn beside a circled thing goes with it.
const BESIDE_LOOPS: f64 = 2.0;
/// Pixels within which a path that starts where the previous one ended goes on from it (a pen
/// lifted and put down again).
const CONTINUES_PX: f64 = 40.0;

/// What became of one anchor of a path, for the transcript.
#[derive(Debug, Clone, serde::Serialize)]
struct AnchorNote {
    keypoint: usize,
    stop: StopKind,
    used: bool,
    why: String,
}

/// Draws the built-in plan: the program's paths carried into the scene, as trajectories.
pub fn draw_builtin(
    ctx: &Context<'_>,
    input: &DrawInput<'_>,
    vlm_only: bool,
) -> Result<DrawingOut, PipelineError> {
    let program: &Program = input.reasoning.program.as_ref().ok_or_else(|| {
        PipelineError::Permanent(
            "built-in drawing needs the built-in reasoner's reading of the sketch".into(),
        )
    })?;
    let h = input.horizon;
    // In vlm_only the reasoner locates the keypoints itself, view by view, without the
    // pointer's cross-view consistency (the paper's ablation).
    let mut keypoints: Vec<Keypoint> = input.keypoints.to_vec();
    let located = if vlm_only {
        let located = crate::pointing::point_all(ctx, &input.reasoning.keypoints, false)?;
        for (k, px) in keypoints.iter_mut().zip(&located.pixels) {
            k.pixels = px.clone();
            k.position = crate::lifting::lift_pixels(ctx, px);
        }
        Some(located)
    } else {
        None
    };
    let pointing = located.as_ref().or(input.pointing);
    let scales: Vec<Vec<Option<f64>>> = pointing.map(|p| p.scales.clone()).unwrap_or_default();
    let specs: &[KeypointSpec] = &input.reasoning.keypoints;
    // Where each keypoint is in the instruction image: where the pointer centred what it
    // found, else where the reasoner put it.
    let found_at: Vec<Option<[f64; 2]>> =
        pointing.map(|p| p.exemplar_uv.clone()).unwrap_or_default();
    // Whether the pointer saw each anchor drawn on a thing bounded in the instruction image.
    let on_thing: Vec<bool> = pointing.map(|p| p.on_thing.clone()).unwrap_or_default();
    let on_thing = |k: usize| on_thing.get(k).copied().unwrap_or(false);
    let instruction_uv = |k: usize| {
        found_at
            .get(k)
            .copied()
            .flatten()
            .or(specs[k].hints.instruction_uv)
    };
    let matched: Vec<MatchedAnchor> = specs
        .iter()
        .enumerate()
        .filter(|(_, s)| s.hints.instruction == program.instruction)
        .filter_map(|(i, _)| {
            let uv = instruction_uv(i)?;
            let per_view = keypoints[i]
                .pixels
                .iter()
                .enumerate()
                .map(|(v, p)| {
                    let scale = scales
                        .get(i)
                        .and_then(|s| s.get(v).copied().flatten())
                        .unwrap_or(1.0);
                    p.map(|p| (p.uv, p.confidence, scale))
                })
                .collect();
            keypoints[i].position.map(|_| MatchedAnchor {
                instruction_uv: uv,
                per_view,
            })
        })
        .collect();
    let camera = InstructionCamera::new(ctx, program.instruction, &matched).ok_or_else(|| {
        let names = specs.iter().map(|s| s.label.as_str()).collect::<Vec<_>>().join("; ");
        // Found in two views yet not lifted: the views' rays do not meet, which is the
        // calibrations' fault, not the pointing's.
        let seen_twice_unlifted = keypoints
            .iter()
            .any(|k| k.position.is_none() && k.pixels.iter().flatten().count() >= 2);
        PipelineError::Permanent(if seen_twice_unlifted {
            format!(
                "the things the sketch is anchored to ({names}) were found in two or more views, but \
                 their rays do not meet in front of the cameras: check the views' calibrations"
            )
        } else {
            format!(
                "could not find any of the things the sketch is anchored to ({names}) in at least two views; take views where they are visible, or circle them more tightly"
            )
        })
    })?;
    let mut motion = Motion::new(ctx.input.scene.workspace);
    let mut notes = Vec::new();
    let mut carried_ends: Vec<Option<[f64; 3]>> = Vec::new();
    let mut placed: Vec<Option<[f64; 3]>> = vec![None; keypoints.len()];
    for (n, path) in program.paths.iter().enumerate() {
        let surface = surface_of(path);
        let (mut anchors, fixed, anchor_notes) = accept_anchors(
            &camera,
            &ctx.cameras,
            path,
            specs,
            &keypoints,
            &instruction_uv,
            &on_thing,
            surface,
            n == 0,
        );
        // A path starting where the previous one ended starts from where that one got to.
        if anchors.iter().all(|a| a.at != 0)
            && let (Some(Some(prev_end)), Some(prev)) = (
                carried_ends.last(),
                n.checked_sub(1).map(|p| &program.paths[p]),
            )
            && dist(prev.points[prev.points.len() - 1], path.points[0]) < CONTINUES_PX
        {
            anchors.push(Anchored {
                at: 0,
                instruction_uv: path.points[0],
                scene: *prev_end,
            });
        }
        if anchors.is_empty() {
            let what: Vec<String> = path
                .stops
                .iter()
                .filter_map(|s| s.anchor)
                .map(|k| specs[k].label.clone())
                .collect();
            return Err(PipelineError::Permanent(format!(
                "{} cannot be anchored: could not find {} in at least two views; take views where it is visible, or circle it",
                path.name(),
                if what.is_empty() {
                    "anything under it".to_string()
                } else {
                    what.join(" or ")
                }
            )));
        }
        let points = carry(&camera, &path.points, &anchors, &fixed, surface).ok_or_else(|| {
            PipelineError::Permanent(format!(
                "{} could not be carried into the scene (a point's ray misses it)",
                path.name()
            ))
        })?;
        let object_radius = path
            .region_radius_px
            .and_then(|r| metres_per_pixel(&camera, &anchors).map(|m| r * m))
            .unwrap_or(0.05)
            .clamp(0.02, 0.10);
        for s in &path.stops {
            if let Some(k) = s.anchor {
                placed[k] = Some(points[s.at]);
            }
        }
        carried_ends.push(points.last().copied());
        let on_things: Vec<(usize, [f64; 3])> = path
            .stops
            .iter()
            .filter(|s| {
                anchor_notes
                    .iter()
                    .any(|a| a.used && Some(a.keypoint) == s.anchor && a.stop == s.kind)
            })
            .filter_map(|s| Some((s.at, keypoints[s.anchor?].position?)))
            .collect();
        // What is let go onto a thing found there comes down onto its top.
        let release_top = path
            .release_at
            .map(|r| &path.stops[r])
            .filter(|s| on_things.iter().any(|t| t.0 == s.at))
            .and_then(|s| {
                let k = s.anchor?;
                height::top_of(ctx, &keypoints[k].pixels, keypoints[k].position?)
            });
        // What the hand comes down onto from above and closes on (what a move starts on, or a
        // grasp at a path's start, found there) is closed on below its lifted centre, by how
        // well its height is known.
        let grasp_depth = match path.action {
            Action::Move => Some(0),
            Action::Follow => path.grasp_at.filter(|&g| path.stops[g].at == 0),
            Action::Press => None,
        }
        .map(|g| &path.stops[g])
        .filter(|s| on_things.iter().any(|t| t.0 == s.at))
        .and_then(|s| {
            let k = s.anchor?;
            let centre = keypoints[k].position?;
            let (_, cov) = crate::lifting::lift_pixels_gaussian(ctx, &keypoints[k].pixels)?;
            Some(motion::grasp_depth(
                centre[2],
                cov[2][2].max(0.0).sqrt(),
                motion.floor,
            ))
        })
        .unwrap_or(0.0);
        motion.add_path(&Carried {
            plan: path,
            points,
            object_radius,
            on_things,
            release_top,
            grasp_depth,
        });
        notes.push(json!({
            "path": path.name(),
            "action": path.action,
            "surface": surface,
            "anchors": anchor_notes,
            "object_radius_m": object_radius,
        }));
    }
    let (positions, gripper) = densify(&motion.sparse, h);
    let mut trajectories = vec![Vec::with_capacity(h); ctx.cameras.len()];
    for (t, p) in positions.iter().enumerate() {
        for (v, cam) in ctx.cameras.iter().enumerate() {
            let px = cam.project(&Point3::from(*p)).ok_or_else(|| {
                PipelineError::Permanent(format!(
                    "step {t} of the planned motion lies behind camera {v}"
                ))
            })?;
            trajectories[v].push([px.x, px.y]);
        }
    }
    // Keypoints that were not found (or not trusted) get the projection of where the plan put
    // them; in vlm_only, every keypoint gets the reasoner's own view-by-view pixels.
    let project_all = |p: [f64; 3]| -> Vec<Option<PointedPixel>> {
        ctx.cameras
            .iter()
            .map(|c| {
                c.project(&Point3::from(p))
                    .filter(|q| c.contains(*q, 0.0))
                    .map(|q| PointedPixel {
                        uv: [q.x, q.y],
                        confidence: 0.5,
                    })
            })
            .collect()
    };
    let keypoint_pixels: Vec<Option<Vec<Option<PointedPixel>>>> = keypoints
        .iter()
        .enumerate()
        .map(|(i, k)| {
            if vlm_only && k.position.is_some() {
                Some(k.pixels.clone())
            } else if k.position.is_none() || !trusted_somewhere(&notes, i) {
                placed[i].map(project_all)
            } else {
                None
            }
        })
        .collect();
    let notes = json!({
        "instruction_camera": {
            "view": camera.view,
            "how": if camera.registered { "registered: the instruction image was taken by this view's camera" } else { "stand-in: the view that looks most like the instruction image" },
        },
        "paths": notes,
        "strategies": motion.strategies,
        "sparse_waypoints": motion.sparse,
    });
    Ok(DrawingOut {
        trajectories_2d: trajectories,
        keypoint_pixels,
        motion: Some(MotionHints {
            gripper,
            push_direction: motion.push_direction,
        }),
        notes,
    })
}

fn trusted_somewhere(notes: &[Value], keypoint: usize) -> bool {
    notes.iter().any(|n| {
        n["anchors"].as_array().is_some_and(|a| {
            a.iter().any(|x| {
                x["keypoint"].as_u64() == Some(keypoint as u64) && x["used"].as_bool() == Some(true)
            })
        })
    })
}

/// The surface a path's motion keeps to: along its support when it moves a thing it does not
/// lift; free otherwise.
fn surface_of(path: &PathPlan) -> Surface {
    if path.action == Action::Move && path.grasp_at.is_none() {
        Surface::Support
    } else {
        Surface::Free
    }
}

/// The path's anchors that were found and can be trusted, and a note on each.
#[allow(clippy::too_many_arguments)]
fn accept_anchors(
    camera: &InstructionCamera,
    cameras: &[Camera],
    path: &PathPlan,
    specs: &[KeypointSpec],
    keypoints: &[Keypoint],
    instruction_uv: &dyn Fn(usize) -> Option<[f64; 2]>,
    on_thing: &dyn Fn(usize) -> bool,
    surface: Surface,
    first_path: bool,
) -> (Vec<Anchored>, Vec<usize>, Vec<AnchorNote>) {
    let circled = |k: usize| {
        specs[k]
            .hints
            .exemplar
            .as_ref()
            .is_some_and(|e| e.outline.is_some())
    };
    // Whether the view that took the instruction sees the anchor's find within `px` of where
    // it was drawn.
    let found_where_drawn = |k: usize, px: f64| {
        camera.registered
            && instruction_uv(k)
                .zip(keypoints[k].pixels.get(camera.view).copied().flatten())
                .is_some_and(|(uv, p)| {
                    let q = camera.to_view(uv);
                    (q[0] - p.uv[0]).hypot(q[1] - p.uv[1]) <= px
                })
    };
    let mut trusted: Vec<Anchored> = Vec::new();
    let mut fixed = Vec::new();
    let mut notes = Vec::new();
    let mut pending = Vec::new();
    // Trusted circled anchors and their loops' radii (instruction pixels).
    let mut circles: Vec<(Anchored, f64)> = Vec::new();
    for s in &path.stops {
        let Some(k) = s.anchor else { continue };
        // Where the motion starts, in a picture registered to a view where it is seen where it
        // was: it did not move, and moves the path by nothing there. Its lift is not used: the
        // point between the hand's fingers is air, which the other view finds only by chance.
        if first_path && s.kind == StopKind::Tail && !circled(k) && found_where_drawn(k, UNMOVED_PX)
        {
            fixed.push(s.at);
            notes.push(AnchorNote {
                keypoint: k,
                stop: s.kind,
                used: true,
                why: "where the motion starts; seen where it was, so it did not move".into(),
            });
            continue;
        }
        let (Some(uv), Some(scene)) = (instruction_uv(k), keypoints[k].position) else {
            notes.push(AnchorNote {
                keypoint: k,
                stop: s.kind,
                used: false,
                why: "not found in two views".into(),
            });
            continue;
        };
        let a = Anchored {
            at: s.at,
            instruction_uv: uv,
            scene,
        };
        if circled(k) || (first_path && s.kind == StopKind::Tail) {
            if let Some(e) = specs[k].hints.exemplar.as_ref().filter(|_| circled(k)) {
                circles.push((a, e.radius_px));
            }
            trusted.push(a);
            notes.push(AnchorNote {
                keypoint: k,
                stop: s.kind,
                used: true,
                why: if circled(k) {
                    "circled".into()
                } else {
                    "where the motion starts".into()
                },
            });
        } else {
            pending.push((k, s.kind, a));
        }
    }
    let slack = path
        .region_radius_px
        .and_then(|r| metres_per_pixel(camera, &trusted).map(|m| r * m))
        .unwrap_or(0.0)
        .max(SUPPORT_HEIGHT_SLACK);
    // A point drawn within a loop's size of a circled thing is part of that thing's
    // neighbourhood (a press's end just below the handle): whatever moved the thing moved it
    // too, by about as much — the loop's radius covers a turn of the thing. How far it is from
    // there, and how far from the loop in the sketch.
    let beside_circle = |a: &Anchored| -> Option<(f64, f64)> {
        let moved = |a: &Anchored| {
            in_sketch_scene(camera, a.instruction_uv, a.scene)
                .map(|p| Vector3::from(a.scene) - Vector3::from(p))
        };
        let mine = moved(a)?;
        circles
            .iter()
            .filter_map(|(c, r)| {
                let by = dist(c.instruction_uv, a.instruction_uv);
                (by <= BESIDE_LOOPS * r).then_some(())?;
                Some(((moved(c)? - mine).norm(), by))
            })
            .min_by(|x, y| x.0.total_cmp(&y.0))
    };
    for (k, kind, mut a) in pending {
        // A turn drawn in the air (above a button) that the view which took the instruction
        // finds where it was drawn shows what is behind it, which stayed where it was; how the
        // path gets to its things goes with those things, and is carried with them. (An end
        // drawn in the air is a place to go to, which may well have stayed: a spot on a shelf.)
        let drawn_to_things = || {
            path.stops
                .iter()
                .any(|t| t.anchor.is_some_and(|j| j != k && on_thing(j)))
        };
        // (within the reach the pointer looks for a thing where it was: half its patch)
        let reach = specs[k]
            .hints
            .exemplar
            .as_ref()
            .map_or(UNMOVED_PX, |e| 0.5 * e.radius_px);
        if surface == Surface::Free
            && matches!(kind, StopKind::Joint | StopKind::Through)
            && !on_thing(k)
            && found_where_drawn(k, reach)
            && drawn_to_things()
        {
            notes.push(AnchorNote {
                keypoint: k,
                stop: kind,
                used: false,
                why: "drawn in the air and found where it was drawn: the background behind it, which did not move with the things the path is drawn to".into(),
            });
            continue;
        }
        let (used, why) = match (surface, trusted.first(), beside_circle(&a)) {
            (_, None, _) => (true, "the path's only anchor".to_string()),
            (Surface::Support, Some(thing), _) => {
                let dz = (a.scene[2] - thing.scene[2]).abs();
                // Where the view that took the instruction sees the end, at the height of
                // what is moved — used when that explains why the find is off: every other
                // view sees the end just behind the thing, hidden by it, and so matched
                // something else on its line.
                let own_view = camera
                    .registered
                    .then(|| keypoints[k].pixels.get(camera.view).copied().flatten())
                    .flatten()
                    .and_then(|p| camera.camera.unproject(Point2::new(p.uv[0], p.uv[1])))
                    .filter(|_| dz > slack)
                    .filter(|r| {
                        // (at some height within the slack the end would be accepted at)
                        (-4..=4).any(|i| {
                            r.at_height(thing.scene[2] + slack * f64::from(i) / 4.0, 0.15)
                                .is_some_and(|p| {
                                    let behind = Point3::from(thing.scene);
                                    hidden_behind(cameras, camera.view, &p, &behind, slack)
                                })
                        })
                    })
                    .and_then(|r| r.at_height(thing.scene[2], 0.15));
                if dz <= slack {
                    (
                        true,
                        format!("{:.0} mm from the height of what is moved", dz * 1e3),
                    )
                } else if let Some(p) = own_view {
                    a.scene = [p.x, p.y, p.z];
                    (
                        true,
                        format!(
                            "found {:.0} mm above or below what is moved along its support, where the other views see it hidden behind that thing: placed where the instruction's own view sees it, at that height",
                            dz * 1e3
                        ),
                    )
                } else {
                    (
                        false,
                        format!(
                            "{:.0} mm above or below what is moved along its support: something seen past the arrow's end",
                            dz * 1e3
                        ),
                    )
                }
            }
            (Surface::Free, Some(_), Some((off, by))) => {
                if off <= slack {
                    (
                        true,
                        format!(
                            "moved with the circled thing beside it ({:.0} mm apart)",
                            off * 1e3
                        ),
                    )
                } else {
                    (
                        false,
                        format!(
                            "drawn {by:.0} px from a circled thing, but found {:.0} mm from where that thing's move takes it: something else seen there",
                            off * 1e3
                        ),
                    )
                }
            }
            // An end drawn on a thing is that thing, however far it is from the other anchors
            // (a plate in the row behind the cups); only a point drawn in the air, where the
            // pointer finds whatever is behind it, is judged by its depth.
            (Surface::Free, Some(_), None) if on_thing(k) => {
                (true, "drawn on a thing, found there".to_string())
            }
            (Surface::Free, Some(_), None) => {
                let depth = |a: &Anchored| {
                    let origin = camera.ray(a.instruction_uv).map(|r| r.origin)?;
                    let p = in_sketch_scene(camera, a.instruction_uv, a.scene)?;
                    Some((Point3::from(p) - origin).norm())
                };
                let range = trusted
                    .iter()
                    .filter_map(depth)
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |r, d| {
                        (r.0.min(d), r.1.max(d))
                    });
                match depth(&a) {
                    Some(d)
                        if d >= range.0 - FREE_DEPTH_SLACK && d <= range.1 + FREE_DEPTH_SLACK =>
                    {
                        (true, "near the path's other anchors".to_string())
                    }
                    Some(d) => (
                        false,
                        format!(
                            "{d:.2} m from the instruction's camera, the path's other anchors {:.2}–{:.2} m: the background past a point drawn in the air",
                            range.0, range.1
                        ),
                    ),
                    None => (false, "its ray misses the scene".to_string()),
                }
            }
        };
        if used {
            trusted.push(a);
        }
        notes.push(AnchorNote {
            keypoint: k,
            stop: kind,
            used,
            why,
        });
    }
    (trusted, fixed, notes)
}

/// Whether every view but `own` sees point `p` behind the thing at `thing`, within `radius`
/// metres of its centre across the line of sight: hidden by it.
fn hidden_behind(
    cameras: &[Camera],
    own: usize,
    p: &Point3<f64>,
    thing: &Point3<f64>,
    radius: f64,
) -> bool {
    let mut others = (0..cameras.len())
        .filter(|&v| v != own)
        .map(|v| &cameras[v])
        .peekable();
    others.peek().is_some()
        && others.all(|cam| {
            let (pc, tc) = (cam.point_in_camera(p), cam.point_in_camera(thing));
            if pc.z <= tc.z || tc.z <= 0.0 {
                return false;
            }
            // The point's line of sight passes the thing's centre at this distance.
            let ray = pc.normalize();
            let across = (tc - ray * tc.dot(&ray)).norm();
            across <= radius
        })
}

/// Metres per instruction pixel at the first anchor, through the instruction's camera.
fn metres_per_pixel(camera: &InstructionCamera, anchors: &[Anchored]) -> Option<f64> {
    let a = anchors.first()?;
    let p = in_sketch_scene(camera, a.instruction_uv, a.scene)?;
    let depth = camera.camera.point_in_camera(&Point3::from(p)).z;
    let scale = {
        let q0 = camera.to_view(a.instruction_uv);
        let q1 = camera.to_view([a.instruction_uv[0] + 1.0, a.instruction_uv[1]]);
        ((q1[0] - q0[0]).powi(2) + (q1[1] - q0[1]).powi(2)).sqrt()
    };
    (depth > 0.0).then(|| depth / camera.camera.fx * scale)
}

/// Built-in drawing as a stage call: runs [`draw_builtin`] and records it.
pub fn run_builtin(
    ctx: &Context<'_>,
    input: &DrawInput<'_>,
    name: &str,
) -> Result<DrawingOut, PipelineError> {
    let started = Instant::now();
    let vlm_only = input.pointing.is_none();
    let out = draw_builtin(ctx, input, vlm_only)?;
    ctx.record_builtin(
        Stage::Drawing,
        name,
        json!({"keypoints": input.keypoints, "horizon": input.horizon, "mode": if vlm_only {"vlm_only"} else {"crossinstruct"}}),
        json!({"notes": out.notes, "keypoint_pixels": out.keypoint_pixels}),
        started,
    );
    Ok(out)
}
