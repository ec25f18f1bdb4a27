//! Where the paths of a sketch are anchored: each at its tail and its head — to the circle
//! that holds the end, else to whatever lies under the end — at every circle it passes
//! through, and at the joints of its chained strokes. Each distinct anchor is one keypoint,
//! with the instruction-image patch under it as the exemplar the pointer looks for.

use super::{Action, PathPlan, Stop, StopKind};
use crate::backend::{Exemplar, KeypointHints, KeypointSpec, Role};
use crate::reasoning::sketch::{Geometry, Region, dist};

/// Every path of `geometry` with its stops anchored, and the keypoints they are anchored to.
/// Each path follows its stroke once, holding nothing, until its words are read.
pub(super) fn anchor(
    instruction: usize,
    geometry: &Geometry,
    default_radius: f64,
) -> (Vec<PathPlan>, Vec<KeypointSpec>) {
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
    (paths, keypoints)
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
    use super::super::testing::{circle, label, program, stroke};
    use super::*;
    use crossinstruct_core::domain::StrokeKind;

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
}
