//! From carried paths to the hand's motion: the sparse waypoints (position and gripper) that
//! the words of each path ask for along its drawn geometry, then spread over the plan's steps.
//!
//! - **follow**: the path as carried, gripper as it is; "N×" runs it back and forth N times.
//! - **grasp / release** at a stop: the gripper closes or opens there. A release on a thing the
//!   pointer found there (a plate, a peg, a bin) lets go of what is held just above its top
//!   ([`super::height`]): the hand stays as high above the top as it held what it holds above
//!   the floor. A grasp at a place the hand did not arrive at along a drawn path comes down
//!   onto it from [`HOVER`] above (the hand points down); after a release at a path's end the
//!   hand rises by [`HOVER`]. What the hand comes down onto and closes on it closes on below the
//!   thing's lifted centre, by twice the standard deviation of that centre's height
//!   ([`grasp_depth`]; pads closing above a thing's middle push it out of the hand, below it
//!   they hold it), and holds it that much below the path while it holds it.
//! - **move**: what the path starts on goes along it ("close": on past the path's end in the
//!   direction of its last stretch, as far again as the path is long, until what is closed
//!   stops it: a drawer open further than the sketched one shuts too). A thing standing at least
//!   [`FINGER_CLEARANCE`] above the workspace floor can be held (the fingertips close that far
//!   above what supports it), and is: grasped, carried along, released at the end. A flatter
//!   one is pushed from behind with the closed hand, starting clear of its circle against the
//!   direction of motion and stopping with the thing (ahead of the hand by its size) on the
//!   path's end.
//! - **press**: with the closed hand, along the path to its head and on in the arrow's last
//!   direction as far again as that arrow is long (the operator draws a longer arrow for a
//!   deeper press); what is pressed stops the hand, and nothing goes below the workspace floor.
//!
//! Every waypoint stays inside the workspace box.

use crossinstruct_core::domain::Workspace;
use serde::Serialize;

use crate::reasoning::{Action, PathPlan};

/// Height above a place the hand comes down from to grasp it, and rises to after a release.
pub const HOVER: f64 = 0.10;
/// How far above its support the centre of a thing must stand for the fingertips (which stop
/// at the support) to close around it.
pub const FINGER_CLEARANCE: f64 = 0.015;
/// How far above a surface a held thing is let go of.
const PLACE_CLEARANCE: f64 = 0.01;
/// Extra room behind a pushed thing's circle where the closed hand starts.
const PUSH_CLEARANCE: f64 = 0.015;
/// Points of a carried path closer than this (metres) to the line through their neighbours
/// are dropped: the densified plan passes through them anyway.
const SIMPLIFY: f64 = 0.004;

/// A sparse waypoint of the motion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Sparse {
    pub p: [f64; 3],
    pub gripper: f64,
}

/// One path ready to become motion.
pub struct Carried<'a> {
    pub plan: &'a PathPlan,
    /// The carried 3D point of every instruction point of the path.
    pub points: Vec<[f64; 3]>,
    /// Radius of the thing it acts on, metres.
    pub object_radius: f64,
    /// The points (indices) that lie on a thing the pointer found there (an anchored stop), with
    /// where the thing was found.
    pub on_things: Vec<(usize, [f64; 3])>,
    /// How high the top of the thing the path lets go on stands (metres, world z), when the
    /// views tell.
    pub release_top: Option<f64>,
    /// How far (metres) below the lifted centre of the thing it grasps from above the hand
    /// closes ([`grasp_depth`]); zero when no such grasp or no uncertainty is known.
    pub grasp_depth: f64,
}

/// Standard deviations of the lifted height of a thing grasped from above that the fingers
/// close below it: pads closing above a thing's middle squeeze it up and out of the hand, below
/// it (down to where the fingertips meet the support) they hold it; so the hand aims low enough
/// to close at or below the middle in 98 of 100 draws of the thing's height.
pub const GRASP_SIGMAS: f64 = 2.0;

/// How far below the lifted centre of a grasped thing (at `centre_z`, its height known to
/// `sigma_z`, metres) the hand closes: [`GRASP_SIGMAS`] standard deviations, but never so low
/// that the fingertips would meet the floor (`floor`) before the pads close
/// ([`FINGER_CLEARANCE`]).
pub fn grasp_depth(centre_z: f64, sigma_z: f64, floor: f64) -> f64 {
    (GRASP_SIGMAS * sigma_z)
        .min(centre_z - floor - FINGER_CLEARANCE)
        .max(0.0)
}

/// The motion being built: sparse waypoints, the gripper's state, the direction of a push.
pub struct Motion {
    pub sparse: Vec<Sparse>,
    pub gripper: f64,
    pub push_direction: Option<[f64; 3]>,
    pub workspace: Option<Workspace>,
    pub floor: f64,
    /// How far above the floor the hand held what it holds, when it holds something.
    held_height: Option<f64>,
    /// What was done on each path, in words (for the transcript).
    pub strategies: Vec<String>,
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    a.map(|v| v * s)
}
fn norm(a: [f64; 3]) -> f64 {
    a.iter().map(|v| v * v).sum::<f64>().sqrt()
}
fn up(a: [f64; 3], h: f64) -> [f64; 3] {
    [a[0], a[1], a[2] + h]
}
fn horizontal_dir(from: [f64; 3], to: [f64; 3]) -> Option<[f64; 3]> {
    let (dx, dy) = (to[0] - from[0], to[1] - from[1]);
    let n = (dx * dx + dy * dy).sqrt();
    (n > 1e-3).then(|| [dx / n, dy / n, 0.0])
}

/// Distance of `p` from the segment `a`–`b`.
fn off_segment(p: [f64; 3], a: [f64; 3], b: [f64; 3]) -> f64 {
    let ab = sub(b, a);
    let l2 = ab.iter().map(|v| v * v).sum::<f64>();
    let t = if l2 > 0.0 {
        (sub(p, a).iter().zip(&ab).map(|(x, y)| x * y).sum::<f64>() / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    norm(sub(p, add(a, scale(ab, t))))
}

/// Indices of the points kept by Douglas–Peucker at [`SIMPLIFY`], always keeping `fixed`.
fn simplify(points: &[[f64; 3]], fixed: &[usize]) -> Vec<usize> {
    simplify_at(points, fixed, SIMPLIFY)
}

/// Douglas–Peucker at `tolerance` (metres), always keeping `fixed`.
fn simplify_at(points: &[[f64; 3]], fixed: &[usize], tolerance: f64) -> Vec<usize> {
    let n = points.len();
    if n <= 2 {
        return (0..n).collect();
    }
    let mut keep = vec![false; n];
    keep[0] = true;
    keep[n - 1] = true;
    for &f in fixed {
        if f < n {
            keep[f] = true;
        }
    }
    let mut stack = Vec::new();
    let mut anchors: Vec<usize> = (0..n).filter(|&i| keep[i]).collect();
    anchors.dedup();
    for w in anchors.windows(2) {
        stack.push((w[0], w[1]));
    }
    while let Some((a, b)) = stack.pop() {
        if b <= a + 1 {
            continue;
        }
        let (i, d) = (a + 1..b)
            .map(|i| (i, off_segment(points[i], points[a], points[b])))
            .max_by(|x, y| x.1.total_cmp(&y.1))
            .unwrap_or((a, 0.0));
        if d > tolerance {
            keep[i] = true;
            stack.push((a, i));
            stack.push((i, b));
        }
    }
    (0..n).filter(|&i| keep[i]).collect()
}

impl Motion {
    pub fn new(workspace: Option<Workspace>) -> Motion {
        Motion {
            sparse: Vec::new(),
            gripper: 0.0,
            push_direction: None,
            floor: workspace.as_ref().map_or(f64::NEG_INFINITY, |w| w.min[2]),
            workspace,
            held_height: None,
            strategies: Vec::new(),
        }
    }

    fn clamp(&self, p: [f64; 3]) -> [f64; 3] {
        match &self.workspace {
            Some(w) => [0, 1, 2].map(|k| p[k].clamp(w.min[k], w.max[k])),
            None => p,
        }
    }

    fn go(&mut self, p: [f64; 3]) {
        let p = self.clamp(p);
        self.sparse.push(Sparse {
            p,
            gripper: self.gripper,
        });
    }

    /// Changes the gripper where the hand is (a waypoint of its own, so the change happens
    /// exactly there).
    fn set_gripper(&mut self, g: f64) {
        if self.gripper == g {
            return;
        }
        self.gripper = g;
        self.held_height = match (g >= 0.5, self.sparse.last()) {
            (true, Some(s)) => Some(s.p[2] - self.floor),
            _ => None,
        };
        if let Some(last) = self.sparse.last().copied() {
            self.sparse.push(Sparse {
                p: last.p,
                gripper: g,
            });
        }
    }

    fn at(&self, p: [f64; 3]) -> bool {
        self.sparse
            .last()
            .is_some_and(|s| norm(sub(s.p, self.clamp(p))) < 0.01)
    }

    /// Comes down onto `p` from above (open), unless the hand is already there.
    fn approach(&mut self, p: [f64; 3]) {
        if !self.at(p) {
            self.go(up(p, HOVER));
        }
    }

    /// Appends the motion of one carried path.
    pub fn add_path(&mut self, c: &Carried<'_>) {
        let plan = c.plan;
        let extended;
        let c = if plan.until_stopped && c.points.len() >= 2 {
            // On past the head, in the direction of the path's last stretch, as far again as the
            // path is long (horizontally: what is closed is moved on its support). The arrow was
            // drawn for the sketched drawer; one open further needs a longer push, and only what
            // is closed stops the hand.
            // The last stretch is measured back to a kept corner at least a quarter of the
            // path's length away: a quick hand's hook at the arrow's end is not its direction.
            let keep = simplify(&c.points, &[]);
            let head = c.points[c.points.len() - 1];
            let horizontal = |a: [f64; 3], b: [f64; 3]| (a[0] - b[0]).hypot(a[1] - b[1]);
            let length: f64 = c.points.windows(2).map(|w| horizontal(w[0], w[1])).sum();
            let back = keep
                .iter()
                .rev()
                .map(|&i| c.points[i])
                .find(|&p| horizontal(p, head) >= 0.25 * length)
                .unwrap_or(c.points[0]);
            let mut points = c.points.clone();
            let by = length / horizontal(head, back).max(1e-9);
            points.push([
                head[0] + by * (head[0] - back[0]),
                head[1] + by * (head[1] - back[1]),
                head[2],
            ]);
            extended = Carried {
                plan,
                points,
                object_radius: c.object_radius,
                on_things: c.on_things.clone(),
                release_top: c.release_top,
                grasp_depth: c.grasp_depth,
            };
            &extended
        } else {
            c
        };
        let stop_at: Vec<usize> = plan.stops.iter().map(|s| s.at).collect();
        let keep = simplify(&c.points, &stop_at);
        let grasp_at = plan.grasp_at.map(|s| plan.stops[s].at);
        let release_at = plan.release_at.map(|s| plan.stops[s].at);
        let head = c.points.len() - 1;
        match plan.action {
            Action::Follow => {
                let forward: Vec<usize> = keep.clone();
                // While it holds what it grasped from above, the hand is that much below the
                // path, which is the thing's.
                let mut held_low = 0.0;
                for r in 0..plan.repeat.max(1) {
                    let leg: Vec<usize> = if r % 2 == 0 {
                        forward.clone()
                    } else {
                        forward.iter().rev().copied().collect()
                    };
                    for (j, &i) in leg.iter().enumerate() {
                        if r > 0 && j == 0 {
                            continue;
                        }
                        let mut p = c.points[i];
                        // Released onto a thing found there: what is held comes down onto its
                        // top (not its middle, where the pointer places it: a bin's rim is
                        // above that), so the hand stays above the top by how high it held it.
                        let thing = c.on_things.iter().find(|t| t.0 == i).map(|t| t.1);
                        if r == 0
                            && Some(i) == release_at
                            && thing.is_some()
                            && let Some(h) = self.held_height
                        {
                            p[2] = p[2].max(c.release_top.unwrap_or(p[2])) + h + PLACE_CLEARANCE;
                        } else {
                            p[2] -= held_low;
                        }
                        if r == 0 && Some(i) == grasp_at {
                            // A grasp closes on the thing itself, where it was found, not where
                            // the pen stopped near it.
                            if let Some(t) = thing {
                                p = t;
                            }
                            self.set_gripper(0.0);
                            if i == 0 {
                                held_low = c.grasp_depth;
                                p[2] -= held_low;
                                self.approach(p);
                            }
                            self.go(p);
                            self.set_gripper(1.0);
                        } else {
                            self.go(p);
                        }
                        if r == 0 && Some(i) == release_at {
                            self.set_gripper(0.0);
                            held_low = 0.0;
                            if i == head {
                                self.go(up(p, HOVER));
                            }
                        }
                    }
                }
                self.strategies.push(format!(
                    "{}: follow the drawn path{}{}{}",
                    plan.name(),
                    if grasp_at.is_some() {
                        ", grasping on the way"
                    } else {
                        ""
                    },
                    if release_at.is_some() {
                        ", releasing on the way"
                    } else {
                        ""
                    },
                    if plan.repeat > 1 {
                        format!(", {} times back and forth", plan.repeat)
                    } else {
                        String::new()
                    }
                ));
            }
            Action::Move => {
                // What is moved is taken where it was found, not where the pen started near it;
                // then it goes along the path as carried.
                let start = c
                    .on_things
                    .iter()
                    .find(|t| t.0 == 0)
                    .map_or(c.points[0], |t| t.1);
                let height = start[2] - self.floor;
                let towards = keep.iter().skip(1).find_map(|&i| {
                    horizontal_dir(start, c.points[i])
                        .filter(|_| norm(sub(c.points[i], start)) > 0.015)
                });
                let d0 = towards.unwrap_or([1.0, 0.0, 0.0]);
                self.push_direction.get_or_insert(d0);
                if height >= FINGER_CLEARANCE {
                    let low = |p: [f64; 3]| [p[0], p[1], p[2] - c.grasp_depth];
                    self.set_gripper(0.0);
                    self.approach(low(start));
                    self.go(low(start));
                    self.set_gripper(1.0);
                    for r in 0..plan.repeat.max(1) {
                        let leg: Vec<usize> = if r % 2 == 0 {
                            keep.clone()
                        } else {
                            keep.iter().rev().copied().collect()
                        };
                        for &i in leg.iter().skip(1) {
                            self.go(low(c.points[i]));
                        }
                    }
                    self.set_gripper(0.0);
                    let end = self.sparse.last().map_or(start, |s| s.p);
                    self.go(up(end, HOVER));
                    self.strategies.push(format!(
                        "{}: grasp what it starts on and move it along the path, then let go",
                        plan.name()
                    ));
                } else {
                    // Behind the thing, against the motion; along the path, the hand trails the
                    // thing by its size, so that the thing ends on the path's end.
                    let end_dir = keep
                        .iter()
                        .rev()
                        .skip(1)
                        .find_map(|&i| {
                            horizontal_dir(c.points[i], c.points[head])
                                .filter(|_| norm(sub(c.points[head], c.points[i])) > 0.015)
                        })
                        .unwrap_or(d0);
                    let total = keep.len().max(2) - 1;
                    let offset = |j: usize| {
                        let f = j as f64 / total as f64;
                        let at_start = scale(d0, -(c.object_radius + PUSH_CLEARANCE));
                        let at_end = scale(end_dir, -0.7 * c.object_radius);
                        add(scale(at_start, 1.0 - f), scale(at_end, f))
                    };
                    self.set_gripper(1.0);
                    let behind = add(start, offset(0));
                    self.approach(behind);
                    self.go(behind);
                    for r in 0..plan.repeat.max(1) {
                        let leg: Vec<(usize, usize)> = if r % 2 == 0 {
                            keep.iter().copied().enumerate().collect()
                        } else {
                            keep.iter().copied().enumerate().rev().collect()
                        };
                        for &(j, i) in leg.iter().skip(1) {
                            self.go(add(c.points[i], offset(j)));
                        }
                    }
                    let end = self.sparse.last().map_or(start, |s| s.p);
                    self.go(up(end, HOVER));
                    self.strategies.push(format!("{}: push what it starts on from behind along the path with the closed hand", plan.name()));
                }
            }
            Action::Press => {
                self.set_gripper(1.0);
                for &i in &keep {
                    self.go(c.points[i]);
                }
                // The arrow: the last stroke of a chain (from the last joint), else the last
                // straight stretch of the path (its last corner, at four times the tolerance the
                // motion keeps, so a hand's wobble is not a corner).
                let back = plan
                    .stops
                    .iter()
                    .rev()
                    .find(|s| s.kind == crate::reasoning::StopKind::Joint && s.at < head)
                    .map(|s| s.at)
                    .unwrap_or_else(|| {
                        let coarse = simplify_at(&c.points, &[], 4.0 * SIMPLIFY);
                        coarse.iter().rev().nth(1).copied().unwrap_or(0)
                    });
                let arrow = sub(c.points[head], c.points[back]);
                let length = norm(arrow);
                let mut end = c.points[head];
                if length > 1e-3 {
                    end = add(end, arrow);
                }
                end[2] = end[2].max(self.floor);
                for _ in 0..plan.repeat.max(1) {
                    self.go(end);
                    self.go(c.points[head]);
                }
                self.go(up(c.points[head], HOVER.min(length.max(0.03))));
                self.strategies.push(format!(
                    "{}: press along the arrow with the closed hand, as far again as it is long",
                    plan.name()
                ));
            }
        }
    }
}

/// Distributes `h` steps along a sparse path, every sparse waypoint on a step, so that gripper
/// changes happen exactly where planned. Returns positions and gripper per step.
pub fn densify(sparse: &[Sparse], h: usize) -> (Vec<[f64; 3]>, Vec<f64>) {
    if sparse.is_empty() || h == 0 {
        return (Vec::new(), Vec::new());
    }
    // More waypoints than steps: keep the gripper changes and spread the rest.
    let sparse: Vec<Sparse> = if sparse.len() > h {
        let changes: Vec<usize> = (0..sparse.len())
            .filter(|&i| {
                i == 0 || i + 1 == sparse.len() || sparse[i].gripper != sparse[i - 1].gripper
            })
            .collect();
        if changes.len() >= h {
            return (
                vec![sparse[sparse.len() - 1].p; h],
                vec![sparse[sparse.len() - 1].gripper; h],
            );
        }
        let others: Vec<usize> = (0..sparse.len()).filter(|i| !changes.contains(i)).collect();
        let room = h - changes.len();
        let mut picked: Vec<usize> = changes.clone();
        for k in 0..room.min(others.len()) {
            picked.push(others[k * others.len() / room.max(1)]);
        }
        picked.sort_unstable();
        picked.dedup();
        picked.into_iter().map(|i| sparse[i]).collect()
    } else {
        sparse.to_vec()
    };
    if sparse.len() == 1 {
        return (vec![sparse[0].p; h], vec![sparse[0].gripper; h]);
    }
    let seg: Vec<f64> = sparse
        .windows(2)
        .map(|w| norm(sub(w[1].p, w[0].p)))
        .collect();
    let total: f64 = seg.iter().sum();
    let free = h - sparse.len();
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

#[cfg(test)]
mod tests {
    use super::*;

    fn s(p: [f64; 3], g: f64) -> Sparse {
        Sparse { p, gripper: g }
    }

    #[test]
    fn densify_puts_every_waypoint_on_a_step_and_keeps_gripper_changes_in_place() {
        let sparse = [
            s([0.0, 0.0, 0.0], 0.0),
            s([0.1, 0.0, 0.0], 0.0),
            s([0.1, 0.0, 0.0], 1.0),
            s([0.1, 0.3, 0.0], 1.0),
        ];
        let (pos, grip) = densify(&sparse, 20);
        assert_eq!(pos.len(), 20);
        let close = grip.iter().position(|g| *g == 1.0).unwrap();
        assert_eq!(pos[close], [0.1, 0.0, 0.0]);
        assert!(grip[..close].iter().all(|g| *g == 0.0));
        assert_eq!(pos[19], [0.1, 0.3, 0.0]);
    }

    #[test]
    fn densify_with_fewer_steps_than_waypoints_keeps_the_changes() {
        let sparse: Vec<Sparse> = (0..30)
            .map(|i| s([i as f64 * 0.01, 0.0, 0.0], if i >= 20 { 1.0 } else { 0.0 }))
            .collect();
        let (pos, grip) = densify(&sparse, 10);
        assert_eq!(pos.len(), 10);
        let close = grip.iter().position(|g| *g == 1.0).unwrap();
        assert!((pos[close][0] - 0.20).abs() < 1e-12, "{:?}", pos[close]);
        assert_eq!(pos[9][0], 0.29);
    }

    /// A path from a thing to a place, grasped at its tail and let go at its head.
    fn grasp_and_carry(action: Action) -> PathPlan {
        use crate::reasoning::{Stop, StopKind};
        PathPlan {
            strokes: vec![0],
            points: vec![[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]],
            stops: vec![
                Stop {
                    at: 0,
                    kind: StopKind::Tail,
                    anchor: Some(0),
                },
                Stop {
                    at: 2,
                    kind: StopKind::Head,
                    anchor: None,
                },
            ],
            action,
            until_stopped: false,
            grasp_at: Some(0),
            release_at: Some(1),
            repeat: 1,
            has_head: true,
            region_radius_px: Some(10.0),
        }
    }

    /// The motion of one path carried as `points`, grasping the 3 cm thing at its tail, over a
    /// floor at 0.
    fn carried_motion(
        plan: &PathPlan,
        points: Vec<[f64; 3]>,
        thing: [f64; 3],
        grasp_depth: f64,
    ) -> Motion {
        let mut motion = Motion::new(None);
        motion.floor = 0.0;
        motion.add_path(&Carried {
            plan,
            points,
            object_radius: 0.03,
            on_things: vec![(0, thing)],
            release_top: None,
            grasp_depth,
        });
        motion
    }

    /// The hand closes `grasp_depth` below the thing's centre and carries it along the path that
    /// much lower (the path is the thing's), to where it lets go.
    #[test]
    fn a_grasp_from_above_closes_below_the_centre_and_holds_the_path_that_much_lower() {
        let thing = [0.0, 0.5, 0.15];
        let points = vec![thing, [0.1, 0.5, 0.15], [0.2, 0.5, 0.15]];
        for action in [Action::Follow, Action::Move] {
            let plan = grasp_and_carry(action);
            let motion = carried_motion(&plan, points.clone(), thing, 0.01);
            let close = motion
                .sparse
                .iter()
                .position(|w| w.gripper == 1.0)
                .expect("the gripper closes");
            let at = motion.sparse[close].p;
            assert!((at[2] - 0.14).abs() < 1e-12, "{action:?} closes at {at:?}");
            // It comes down onto that place from above.
            let above = motion.sparse[close - 2].p;
            assert!(
                (above[2] - (0.14 + HOVER)).abs() < 1e-12 && above[..2] == [0.0, 0.5],
                "{action:?} comes down from {above:?}"
            );
            for w in &motion.sparse[close..] {
                if w.gripper == 1.0 {
                    assert!(
                        (w.p[2] - 0.14).abs() < 1e-12,
                        "{action:?} holds at {:?}",
                        w.p
                    );
                }
            }
        }
    }

    /// Close above the floor the fingertips meet it first: the hand goes no lower than
    /// [`FINGER_CLEARANCE`] above it, and never higher than the centre.
    #[test]
    fn the_grasp_depth_stops_where_the_fingertips_meet_the_floor() {
        assert!((grasp_depth(0.15, 0.005, 0.0) - 0.01).abs() < 1e-12);
        assert!((grasp_depth(0.02, 0.005, 0.0) - (0.02 - FINGER_CLEARANCE)).abs() < 1e-12);
        assert_eq!(grasp_depth(0.01, 0.005, 0.0), 0.0);
    }

    /// "close": the hand takes the handle and goes on past the arrow's head, in the direction of
    /// its last stretch (not of the hook at its very end), by as far again as the whole arrow is
    /// long, level, before letting go: a drawer open twice as far as the sketched one shuts too.
    #[test]
    fn closing_goes_on_past_the_head_by_the_arrows_length_in_its_last_direction() {
        let handle = [0.0, 0.5, 0.05];
        // 20 cm along +y, then a 1 cm hook to the side at the head.
        let mut points: Vec<[f64; 3]> = (0..=10)
            .map(|i| [0.0, 0.5 + 0.02 * i as f64, 0.05])
            .collect();
        points.push([0.01, 0.7, 0.05]);
        let mut plan = grasp_and_carry(Action::Move);
        plan.until_stopped = true;
        plan.stops[1].at = points.len() - 1;
        let motion = carried_motion(&plan, points, handle, 0.0);
        let held: Vec<[f64; 3]> = motion
            .sparse
            .iter()
            .filter(|w| w.gripper == 1.0)
            .map(|w| w.p)
            .collect();
        let last = *held.last().expect("the hand holds the handle");
        let length = 0.2 + 0.01;
        // The last stretch is measured back past the hook (the corner before it is nearer the
        // head than a quarter of the length): from the tail, about +y.
        let (back, head): ([f64; 2], [f64; 2]) = ([0.0, 0.5], [0.01, 0.7]);
        let d = [head[0] - back[0], head[1] - back[1]];
        let n = d[0].hypot(d[1]);
        let expected = [head[0] + length * d[0] / n, head[1] + length * d[1] / n];
        assert!(
            (last[0] - expected[0]).abs() < 1e-9 && (last[1] - expected[1]).abs() < 1e-9,
            "ends at {last:?}, not {expected:?}"
        );
        assert!(
            held.iter().all(|p| (p[2] - 0.05).abs() < 1e-12),
            "level: {held:?}"
        );
    }

    #[test]
    fn simplify_keeps_corners_and_stops() {
        let mut pts: Vec<[f64; 3]> = (0..=10).map(|i| [i as f64 * 0.01, 0.0, 0.0]).collect();
        pts.extend((1..=10).map(|i| [0.1, i as f64 * 0.01, 0.0]));
        let keep = simplify(&pts, &[3]);
        assert_eq!(keep, vec![0, 3, 10, 20]);
    }
}
