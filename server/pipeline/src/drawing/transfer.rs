//! Carrying a drawn path into the new scene through 3D.
//!
//! 1. **The sketch's own scene.** Each anchor of the path (what its tail, head, joints or a
//!    circle it passes through were found to be in the new scene) was somewhere in the
//!    instruction image's scene too: on the instruction camera's ray through its pixel, at the
//!    height it has now (things are moved about on their supports, not up and down). For an
//!    anchor that did not move this is exactly where it is.
//! 2. **The path in that scene.** Every point of the path is on its own ray; its depth comes
//!    from the anchors by the surface the motion keeps to. A motion that moves a thing along
//!    its support keeps the thing's height (its first anchor's): the path, and every other
//!    anchor (a marker it must end on), are read on that level, and the result stays on it. A
//!    free motion of the hand (reaching, carrying, pressing) stays in the vertical surface
//!    through the chord between its first and last anchors (through one anchor: facing the
//!    camera), which is how an arc drawn up and over something is read as going over it. Where
//!    a ray meets that surface at a grazing angle the depth is instead interpolated between the
//!    anchors' along the path.
//! 3. **Carried.** Each point moves with its anchors. Across the support, first by the turn
//!    about the vertical and the shift that best take the anchors from the sketch's scene to
//!    the new one (none for a single anchor), so a path drawn along a rod whose ends turned
//!    stays along it; then by what is left of each anchor's move (and by its move up or down),
//!    weighted by how near the point is to each (inverse square distance in the sketch's
//!    scene). So the path's ends land on their anchors, a point drawn just above a button goes
//!    with the button, and the shape between — the approach drawn before a contact, the arc
//!    over a wall, the swing of a door — comes along.
//!
//! The result is one 3D path, which projects into every view the same way, so the views agree
//! by construction.

use nalgebra::{Point3, Vector3};

use super::camera::InstructionCamera;
use crate::reasoning::sketch::dist;

/// The surface a motion keeps to between its anchors.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Surface {
    /// Moving a thing along what it stands on.
    Support,
    /// The hand moving freely.
    Free,
}

/// An anchor of a path: where along it (index into its points), its own instruction pixel,
/// and where it is in the new scene.
#[derive(Debug, Clone, Copy)]
pub struct Anchored {
    pub at: usize,
    pub instruction_uv: [f64; 2],
    pub scene: [f64; 3],
}

fn p3(a: [f64; 3]) -> Point3<f64> {
    Point3::new(a[0], a[1], a[2])
}

/// Below this |sin| of the angle between a ray and the surface, the depth comes from the
/// anchors instead; above twice it, from the surface; blended between.
const GRAZING: f64 = 0.12;

/// Where an anchor was in the instruction's scene: on its instruction ray at its present
/// height, or — for a ray close to horizontal — the point of the ray nearest to where it is.
pub fn in_sketch_scene(
    camera: &InstructionCamera,
    uv: [f64; 2],
    scene: [f64; 3],
) -> Option<[f64; 3]> {
    let ray = camera.ray(uv)?;
    let d = ray.direction.into_inner();
    let t = if d.z.abs() > 0.15 {
        (scene[2] - ray.origin.z) / d.z
    } else {
        (p3(scene) - ray.origin).dot(&d)
    };
    let t = if t > 0.0 {
        t
    } else {
        (p3(scene) - ray.origin).dot(&d).max(0.05)
    };
    let p = ray.at(t);
    Some([p.x, p.y, p.z])
}

/// Arc length along the polyline at every point.
fn arc_lengths(points: &[[f64; 2]]) -> Vec<f64> {
    let mut s = vec![0.0; points.len()];
    for i in 1..points.len() {
        s[i] = s[i - 1] + dist(points[i - 1], points[i]);
    }
    s
}

/// Linear interpolation of per-anchor values over arc length, constant beyond the ends.
fn interpolate(s: f64, at: &[(f64, [f64; 3])]) -> [f64; 3] {
    match at {
        [] => [0.0; 3],
        [only] => only.1,
        _ => {
            if s <= at[0].0 {
                return at[0].1;
            }
            for w in at.windows(2) {
                if s <= w[1].0 {
                    let f = if w[1].0 > w[0].0 {
                        (s - w[0].0) / (w[1].0 - w[0].0)
                    } else {
                        1.0
                    };
                    return [0, 1, 2].map(|k| w[0].1[k] + f * (w[1].1[k] - w[0].1[k]));
                }
            }
            at[at.len() - 1].1
        }
    }
}

/// How far the point `q` of the sketch's scene moves: the anchors' moves weighted by the
/// inverse square of their distance from it, so a point just above a button goes with the
/// button and the top of an arc between two things with both.
fn carried_move(q: Point3<f64>, sketched: &[[f64; 3]], moves: &[(f64, [f64; 3])]) -> [f64; 3] {
    let mut total = 0.0;
    let mut m = [0.0; 3];
    for (p, (_, d)) in sketched.iter().zip(moves) {
        // (Shepard's weights: exact at an anchor, where the distance is 0.)
        let w = 1.0 / ((q - p3(*p)).norm_squared() + 1e-12);
        total += w;
        for k in 0..3 {
            m[k] += w * d[k];
        }
    }
    m.map(|v| v / total.max(f64::MIN_POSITIVE))
}

/// The path's points in the new scene (world frame), one per instruction point; `None` when
/// it has no anchor or a point's ray cannot be formed.
pub fn carry(
    camera: &InstructionCamera,
    points: &[[f64; 2]],
    anchors: &[Anchored],
    fixed: &[usize],
    surface: Surface,
) -> Option<Vec<[f64; 3]>> {
    if anchors.is_empty() || points.is_empty() {
        return None;
    }
    let mut anchors = anchors.to_vec();
    anchors.sort_by_key(|a| a.at);
    let s = arc_lengths(points);
    let origin = camera.ray(points[0])?.origin;
    // What is moved along its support keeps the height of the thing (the first anchor): the
    // path and every anchor's place in the sketch's scene are read on that level, and only
    // where the anchors are across it (a marker the thing must end on) carries over.
    let level = (surface == Surface::Support).then_some(anchors[0].scene[2]);
    let on_level = |uv: [f64; 2], z: f64| -> Option<[f64; 3]> {
        let p = camera.ray(uv)?.at_height(z, 0.15)?;
        Some([p.x, p.y, p.z])
    };
    let sketched: Vec<[f64; 3]> = anchors
        .iter()
        .map(|a| match level {
            Some(z) => on_level(a.instruction_uv, z)
                .or_else(|| in_sketch_scene(camera, a.instruction_uv, a.scene)),
            None => in_sketch_scene(camera, a.instruction_uv, a.scene),
        })
        .collect::<Option<_>>()?;
    let (first, last) = (p3(sketched[0]), p3(sketched[sketched.len() - 1]));
    let chord = last - first;
    let horizontal = |v: Vector3<f64>| Vector3::new(v.x, v.y, 0.0);
    let facing = horizontal(first - origin)
        .try_normalize(1e-9)
        .unwrap_or_else(Vector3::y);
    let normal = match surface {
        Surface::Free => chord
            .cross(&Vector3::z())
            .try_normalize(1e-3)
            .unwrap_or(facing),
        Surface::Support => Vector3::z(),
    };
    let normal = if normal.z < 0.0 || (normal.z == 0.0 && normal.dot(&facing) < 0.0) {
        -normal
    } else {
        normal
    };
    // Depth (distance from the camera centre) of each anchor, to interpolate where the surface
    // does not say.
    let depths: Vec<(f64, [f64; 3])> = anchors
        .iter()
        .zip(&sketched)
        .map(|(a, p)| (s[a.at], [(p3(*p) - origin).norm(), 0.0, 0.0]))
        .collect();
    let moves: Vec<(f64, [f64; 3])> = anchors
        .iter()
        .zip(&sketched)
        .map(|(a, p)| (s[a.at], [0, 1, 2].map(|k| a.scene[k] - p[k])))
        .collect();
    // Every point in the sketch's scene first, then moved: a point that did not move (the hand
    // where the motion starts, seen where it was) is an anchor too, one that moved by nothing.
    let mut in_sketch = Vec::with_capacity(points.len());
    for (i, &p) in points.iter().enumerate() {
        let ray = camera.ray(p)?;
        let d = ray.direction.into_inner();
        let interpolated = interpolate(s[i], &depths)[0];
        let cos = normal.dot(&d);
        let on_surface = if cos.abs() > 1e-9 {
            normal.dot(&(first - ray.origin)) / cos
        } else {
            -1.0
        };
        let w = ((cos.abs() - GRAZING) / GRAZING).clamp(0.0, 1.0);
        let t = if on_surface > 0.0 {
            w * on_surface + (1.0 - w) * interpolated
        } else {
            interpolated
        };
        in_sketch.push(ray.at(t.max(0.05)));
    }
    let mut sketched = sketched;
    let mut moves = moves;
    for &f in fixed.iter().filter(|&&f| f < points.len()) {
        let q = in_sketch[f];
        sketched.push([q.x, q.y, q.z]);
        moves.push((s[f], [0.0; 3]));
    }
    // Across the support, the anchors' moves are a turn and a shift of the whole path (what
    // the anchors' moves share, fitted), plus what is left of each anchor's own move, spread
    // by nearness: two ends of a rod that turned carry the path drawn along it along the rod,
    // not across it in an S.
    let targets: Vec<[f64; 3]> = sketched
        .iter()
        .zip(&moves)
        .map(|(p, (_, d))| [p[0] + d[0], p[1] + d[1], p[2] + d[2]])
        .collect();
    let turn = Turn::fit(&sketched, &targets);
    let left: Vec<(f64, [f64; 3])> = sketched
        .iter()
        .zip(&targets)
        .zip(&moves)
        .map(|((p, t), (at, d))| {
            let [x, y] = turn.apply([p[0], p[1]]);
            (*at, [t[0] - x, t[1] - y, d[2]])
        })
        .collect();
    let mut out = Vec::with_capacity(points.len());
    for q in in_sketch {
        let m = carried_move(q, &sketched, &left);
        let [x, y] = turn.apply([q.x, q.y]);
        out.push([x + m[0], y + m[1], level.unwrap_or(q.z + m[2])]);
    }
    Some(out)
}

/// Anchors closer together than this (metres, from their centre) say nothing of a turn.
const TURN_SPAN: f64 = 0.02;

/// A turn about the vertical and a shift, on the horizontal plane: the rigid move that best
/// takes the anchors from where they were to where they are (least squares).
struct Turn {
    from: [f64; 2],
    to: [f64; 2],
    cos: f64,
    sin: f64,
}

impl Turn {
    fn fit(from: &[[f64; 3]], to: &[[f64; 3]]) -> Turn {
        let n = from.len().max(1) as f64;
        let centre = |ps: &[[f64; 3]]| {
            let (x, y) = ps.iter().fold((0.0, 0.0), |a, p| (a.0 + p[0], a.1 + p[1]));
            [x / n, y / n]
        };
        let (cf, ct) = (centre(from), centre(to));
        let span = |ps: &[[f64; 3]], c: [f64; 2]| {
            ps.iter()
                .map(|p| (p[0] - c[0]).hypot(p[1] - c[1]))
                .fold(0.0, f64::max)
        };
        // The angle that best turns the one set onto the other (2D Procrustes).
        let (mut dot, mut cross) = (0.0, 0.0);
        for (f, t) in from.iter().zip(to) {
            let (a, b) = ([f[0] - cf[0], f[1] - cf[1]], [t[0] - ct[0], t[1] - ct[1]]);
            dot += a[0] * b[0] + a[1] * b[1];
            cross += a[0] * b[1] - a[1] * b[0];
        }
        let angle = if span(from, cf) >= TURN_SPAN && span(to, ct) >= TURN_SPAN {
            cross.atan2(dot)
        } else {
            0.0
        };
        Turn {
            from: cf,
            to: ct,
            cos: angle.cos(),
            sin: angle.sin(),
        }
    }

    fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        let (x, y) = (p[0] - self.from[0], p[1] - self.from[1]);
        [
            self.to[0] + self.cos * x - self.sin * y,
            self.to[1] + self.sin * x + self.cos * y,
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crossinstruct_core::camera::Camera;

    fn camera() -> Camera {
        Camera::look_at(
            640,
            480,
            560.0,
            Point3::new(0.7, 0.0, 0.7),
            Point3::new(0.0, 0.6, 0.05),
            Vector3::z(),
        )
        .unwrap()
    }

    fn view(c: &Camera) -> InstructionCamera<'_> {
        InstructionCamera::registered(c, 0)
    }

    fn pixel(c: &Camera, p: [f64; 3]) -> [f64; 2] {
        let q = c.project(&p3(p)).unwrap();
        [q.x, q.y]
    }

    fn close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
        (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt() <= tol
    }

    #[test]
    fn an_arc_over_a_wall_stays_in_the_vertical_plane_of_its_ends_and_moves_with_them() {
        let c = camera();
        // Drawn in the sketch's scene: from the hand over a wall (apex 15 cm up) to a sphere.
        let (hand, sphere) = ([0.0, 0.45, 0.15], [-0.1, 0.8, 0.05]);
        let path: Vec<[f64; 3]> = (0..=20)
            .map(|i| {
                let f = i as f64 / 20.0;
                let up = 0.15 * 4.0 * f * (1.0 - f);
                [0, 1, 2]
                    .map(|k| hand[k] + f * (sphere[k] - hand[k]) + if k == 2 { up } else { 0.0 })
            })
            .collect();
        let pixels: Vec<[f64; 2]> = path.iter().map(|p| pixel(&c, *p)).collect();
        // In the new scene the sphere is 10 cm further along x; the hand has not moved.
        let moved = [sphere[0] + 0.1, sphere[1], sphere[2]];
        let anchors = [
            Anchored {
                at: 0,
                instruction_uv: pixels[0],
                scene: hand,
            },
            Anchored {
                at: 20,
                instruction_uv: pixels[20],
                scene: moved,
            },
        ];
        let out = carry(&view(&c), &pixels, &anchors, &[], Surface::Free).unwrap();
        assert!(close(out[0], hand, 1e-6), "{:?}", out[0]);
        assert!(close(out[20], moved, 1e-6), "{:?}", out[20]);
        // Between, every point keeps its drawn height, stays in the vertical plane through
        // the hand and the sphere's new place, and goes on from the hand towards the sphere.
        let chord = Vector3::new(moved[0] - hand[0], moved[1] - hand[1], 0.0);
        let across = Vector3::new(-chord.y, chord.x, 0.0).normalize();
        let mut along = 0.0;
        for (i, p) in path.iter().enumerate() {
            let d = Vector3::new(out[i][0] - hand[0], out[i][1] - hand[1], 0.0);
            assert!(
                (out[i][2] - p[2]).abs() < 1e-6 && d.dot(&across).abs() < 1e-6,
                "{i}: {:?} vs {p:?}",
                out[i]
            );
            let a = d.dot(&chord) / chord.norm_squared();
            assert!(
                (-1e-9..=1.0 + 1e-9).contains(&a) && a >= along - 1e-9,
                "{i}: {a} along after {along}"
            );
            along = a;
        }
    }

    #[test]
    fn a_path_drawn_along_a_rod_turns_with_its_ends() {
        let c = camera();
        // Drawn from one end of a 30 cm line on the table to the other; in the new scene the
        // line has turned 40° about its centre and moved 5 cm.
        let (centre, half) = ([0.0, 0.6, 0.0], 0.15);
        let along = |yaw: f64, shift: [f64; 2], f: f64| {
            let (s, co) = yaw.sin_cos();
            let t = half * (2.0 * f - 1.0);
            [
                centre[0] + shift[0] + co * t,
                centre[1] + shift[1] + s * t,
                0.0,
            ]
        };
        let pixels: Vec<[f64; 2]> = (0..=10)
            .map(|i| pixel(&c, along(0.0, [0.0, 0.0], i as f64 / 10.0)))
            .collect();
        let (yaw, shift) = (40f64.to_radians(), [0.05, -0.02]);
        let anchors = [
            Anchored {
                at: 0,
                instruction_uv: pixels[0],
                scene: along(yaw, shift, 0.0),
            },
            Anchored {
                at: 10,
                instruction_uv: pixels[10],
                scene: along(yaw, shift, 1.0),
            },
        ];
        let out = carry(&view(&c), &pixels, &anchors, &[], Surface::Free).unwrap();
        // A rigid move: every point is where the same point of the turned line is (the
        // depth of a point between anchors on the table is read on the vertical plane of
        // the chord, which holds the line, so exactly).
        for (i, q) in out.iter().enumerate() {
            let expected = along(yaw, shift, i as f64 / 10.0);
            assert!(close(*q, expected, 1e-6), "{i}: {q:?} vs {expected:?}");
        }
    }

    #[test]
    fn a_slide_keeps_to_the_support_and_a_free_end_moves_with_its_one_anchor() {
        let c = camera();
        // A swing round a hinge at 15 cm height, drawn from a handle; only the handle is anchored.
        let (hinge, r) = ([0.1, 0.7, 0.15], 0.2);
        let path: Vec<[f64; 3]> = (0..=16)
            .map(|i| {
                let a = -1.4 * i as f64 / 16.0;
                [hinge[0] + r * a.cos(), hinge[1] + r * a.sin(), hinge[2]]
            })
            .collect();
        let pixels: Vec<[f64; 2]> = path.iter().map(|p| pixel(&c, *p)).collect();
        let shift = [-0.05, 0.03, 0.0];
        let handle = [path[0][0] + shift[0], path[0][1] + shift[1], path[0][2]];
        let anchors = [Anchored {
            at: 0,
            instruction_uv: pixels[0],
            scene: handle,
        }];
        let out = carry(&view(&c), &pixels, &anchors, &[], Surface::Support).unwrap();
        for (p, q) in path.iter().zip(&out) {
            let expected = [p[0] + shift[0], p[1] + shift[1], p[2]];
            assert!(close(*q, expected, 1e-6), "{q:?} vs {expected:?}");
        }
    }
}
