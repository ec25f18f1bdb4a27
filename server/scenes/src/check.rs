//! Kinematic success checks. This is not a physics simulation: the end effector (a 1.5 cm
//! sphere around the tool centre point) follows the plan's mean waypoints in 4 mm steps; an object
//! is *grasped* when the gripper closes with the tool centre point within 1.5 cm (horizontally) of
//! it and between its base and its top, and then moves rigidly with it until the gripper opens;
//! it is then dropped onto whatever lies under it. An object marked pushable is *pushed* along by
//! the horizontal motion of the end effector while they touch. Each task then tests the final
//! object poses (or the end-effector path) against its goal within the tolerances stated in
//! [`Tolerances`].

use crossinstruct_core::trajectory::Waypoint;
use nalgebra::{Point3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::tasks::{Scene, Task};
use crate::world::{GRIPPER_HOME, Object, Shape};

/// The stated tolerances of every check, in metres.
pub struct Tolerances;

impl Tolerances {
    pub const EE_RADIUS: f64 = 0.015;
    pub const GRASP_XY: f64 = 0.015;
    pub const STEP: f64 = 0.004;
    /// Slide: block centre to target centre.
    pub const SLIDE: f64 = 0.015;
    /// Button: how far the cap must go down.
    pub const PRESS_DEPTH: f64 = 0.012;
    /// Drawer: the most it may still be open.
    pub const DRAWER_OPEN: f64 = 0.01;
    /// Lift: height of the block's base above the table at the end.
    pub const LIFT_HEIGHT: f64 = 0.08;
    /// Peg: released this close to the peg's axis.
    pub const PEG_XY: f64 = 0.01;
    /// Jenga: how far the marked block must come out along its axis.
    pub const JENGA_PULL: f64 = 0.06;
    /// Saw: how close the path must stay to the line, and how far above the table.
    pub const SAW_XY: f64 = 0.015;
    pub const SAW_Z: f64 = 0.04;
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Outcome {
    pub success: bool,
    /// Why it failed (a short, countable phrase), or empty.
    pub reason: String,
}

impl Outcome {
    fn pass() -> Outcome {
        Outcome {
            success: true,
            reason: String::new(),
        }
    }
    fn fail(reason: impl Into<String>) -> Outcome {
        Outcome {
            success: false,
            reason: reason.into(),
        }
    }
}

struct Body {
    object: Object,
    pushable: bool,
    graspable: bool,
    /// Times this body was grasped.
    grasps: usize,
    /// Lowest point the end effector pressed it to (buttons).
    pressed: f64,
    released_above: Option<Point3<f64>>,
}

struct World {
    bodies: Vec<Body>,
    ee: Point3<f64>,
    closed: bool,
    attached: Option<usize>,
    closures: usize,
    path: Vec<Point3<f64>>,
}

fn pushable(task: Task, o: &Object) -> bool {
    matches!(
        (task, o.name.as_str()),
        (Task::SlideBlock, "block") | (Task::CloseDrawer, "drawer")
    )
}

fn graspable(o: &Object) -> bool {
    matches!(
        o.name.as_str(),
        "rubbish" | "ball" | "square-block" | "marked-block"
    ) || o.name.starts_with("block")
        || o.name.starts_with("cup-")
}

/// Horizontal distance from `p` to a body's footprint (0 inside).
fn footprint_distance(o: &Object, p: &Point3<f64>) -> f64 {
    let d = Vector2::new(p.x - o.position[0], p.y - o.position[1]);
    match o.shape {
        Shape::Cylinder { radius, .. } | Shape::Sphere { radius } => (d.norm() - radius).max(0.0),
        _ => {
            let (s, c) = (-o.yaw).sin_cos();
            let local = Vector2::new(c * d.x - s * d.y, s * d.x + c * d.y);
            let [hx, hy] = o.footprint();
            let (dy_offset, hy_eff) = match o.shape {
                // The drawer's front sticks out by its opening.
                Shape::Drawer { opening, .. } => (-opening / 2.0, hy + opening / 2.0),
                _ => (0.0, hy),
            };
            let qx = (local.x.abs() - hx).max(0.0);
            let qy = ((local.y - dy_offset).abs() - hy_eff).max(0.0);
            qx.hypot(qy)
        }
    }
}

impl World {
    fn new(scene: &Scene) -> World {
        World {
            bodies: scene
                .objects
                .iter()
                .map(|o| Body {
                    object: o.clone(),
                    pushable: pushable(scene.task, o),
                    graspable: graspable(o),
                    grasps: 0,
                    pressed: o.top().z,
                    released_above: None,
                })
                .collect(),
            ee: Point3::from(GRIPPER_HOME),
            closed: false,
            attached: None,
            closures: 0,
            path: vec![Point3::from(GRIPPER_HOME)],
        }
    }

    fn body(&self, name: &str) -> Option<&Body> {
        self.bodies.iter().find(|b| b.object.name == name)
    }

    fn move_to(&mut self, target: Point3<f64>) {
        let delta = target - self.ee;
        let steps = (delta.norm() / Tolerances::STEP).ceil().max(1.0) as usize;
        for _ in 0..steps {
            let step = delta / steps as f64;
            let next = self.ee + step;
            if let Some(i) = self.attached {
                let o = &mut self.bodies[i].object;
                for a in 0..3 {
                    o.position[a] += step[a];
                }
            } else {
                for b in &mut self.bodies {
                    let top = b.object.top().z;
                    let near = footprint_distance(&b.object, &next);
                    if b.object.name == "button" && near < 0.005 && next.z < top {
                        b.pressed = b.pressed.min(next.z);
                    }
                    if !b.pushable || near > Tolerances::EE_RADIUS {
                        continue;
                    }
                    let below_top = next.z < top + 0.005 && next.z > b.object.position[2] - 0.01;
                    let towards = Vector2::new(
                        b.object.position[0] - self.ee.x,
                        b.object.position[1] - self.ee.y,
                    )
                    .dot(&Vector2::new(step.x, step.y))
                        > 0.0;
                    if below_top && towards {
                        match &mut b.object.shape {
                            Shape::Drawer { opening, .. } => {
                                // Sliding along y only; pushing +y closes it.
                                *opening = (*opening - step.y).max(0.0);
                            }
                            _ => {
                                b.object.position[0] += step.x;
                                b.object.position[1] += step.y;
                            }
                        }
                    }
                }
            }
            self.ee = next;
            self.path.push(next);
        }
    }

    fn set_gripper(&mut self, closed: bool) {
        if closed && !self.closed {
            self.closures += 1;
            let ee = self.ee;
            let candidate = self
                .bodies
                .iter()
                .enumerate()
                .filter(|(_, b)| b.graspable)
                .filter(|(_, b)| {
                    let centre = b.object.centre();
                    let xy = Vector2::new(centre.x - ee.x, centre.y - ee.y).norm();
                    let reach = match b.object.shape {
                        // A long block can be gripped anywhere along its length.
                        Shape::Block { half } => {
                            Tolerances::GRASP_XY + half[0].max(half[1]) - half[0].min(half[1])
                        }
                        _ => Tolerances::GRASP_XY,
                    };
                    xy <= reach
                        && ee.z >= b.object.position[2] - 0.005
                        && ee.z <= b.object.top().z + 0.005
                })
                .min_by(|a, b| {
                    let da = (a.1.object.centre() - ee).norm();
                    let db = (b.1.object.centre() - ee).norm();
                    da.total_cmp(&db)
                })
                .map(|(i, _)| i);
            if let Some(i) = candidate {
                self.bodies[i].grasps += 1;
                self.attached = Some(i);
            }
        }
        if !closed
            && self.closed
            && let Some(i) = self.attached.take()
        {
            let released = self.bodies[i].object.base();
            self.bodies[i].released_above = Some(released);
            let support = self.support_under(i);
            self.bodies[i].object.position[2] = support;
        }
        self.closed = closed;
    }

    /// Height the released body `i` comes to rest at: the highest top under its centre.
    fn support_under(&self, i: usize) -> f64 {
        let p = self.bodies[i].object.base();
        let mut z: f64 = 0.0;
        for (j, b) in self.bodies.iter().enumerate() {
            if j == i || b.object.top().z > p.z + 0.01 {
                continue;
            }
            let inside = footprint_distance(&b.object, &p) == 0.0;
            let top = match b.object.shape {
                Shape::Bin { wall, .. } => wall,
                Shape::Patch { .. } => 0.0,
                _ => b.object.top().z,
            };
            if inside {
                z = z.max(top);
            }
        }
        z
    }
}

/// Runs a plan's mean waypoints (with their gripper states) through the kinematic model and
/// judges the result against `scene`'s task.
pub fn check(scene: &Scene, waypoints: &[Waypoint]) -> Outcome {
    if waypoints.is_empty() {
        return Outcome::fail("empty plan");
    }
    let mut world = World::new(scene);
    for w in waypoints {
        if !w.mean.iter().all(|v| v.is_finite()) {
            return Outcome::fail("non-finite waypoint");
        }
        world.move_to(Point3::from(w.mean));
        world.set_gripper(w.gripper >= 0.5);
    }
    judge(scene, &world)
}

fn needs_grasp(world: &World, name: &str) -> Option<Outcome> {
    let body = world.body(name)?;
    if body.grasps > 0 {
        return None;
    }
    Some(if world.closures == 0 {
        Outcome::fail("gripper never closed")
    } else {
        Outcome::fail(format!("gripper closed away from the {name}"))
    })
}

fn xy_distance(a: &Point3<f64>, b: &Point3<f64>) -> f64 {
    Vector2::new(a.x - b.x, a.y - b.y).norm()
}

fn judge(scene: &Scene, world: &World) -> Outcome {
    let start = |name: &str| scene.object(name).cloned();
    let now = |name: &str| world.body(name).map(|b| b.object.clone());
    let missing = || Outcome::fail("scene lacks the task's objects");
    match scene.task {
        Task::SlideBlock => {
            let (Some(block), Some(target)) = (now("block"), now("target")) else {
                return missing();
            };
            let d = xy_distance(&block.base(), &target.base());
            if d <= Tolerances::SLIDE {
                Outcome::pass()
            } else if block.base() == start("block").map(|b| b.base()).unwrap_or(block.base()) {
                Outcome::fail("never touched the block")
            } else {
                Outcome::fail(format!("block {:.0} cm from the target", d * 100.0))
            }
        }
        Task::PushButton => {
            let Some(button) = world.body("button") else {
                return missing();
            };
            let depth = button.object.top().z - button.pressed;
            let from_above = world.path.windows(2).any(|w| {
                footprint_distance(&button.object, &w[0]) < 0.01
                    && w[0].z > button.object.top().z + 0.02
            });
            if depth < Tolerances::PRESS_DEPTH {
                Outcome::fail(format!(
                    "button pressed {:.0} mm, needs {:.0}",
                    depth.max(0.0) * 1000.0,
                    Tolerances::PRESS_DEPTH * 1000.0
                ))
            } else if !from_above {
                Outcome::fail("button not approached from above")
            } else {
                Outcome::pass()
            }
        }
        Task::CloseDrawer => match now("drawer").map(|d| d.shape) {
            Some(Shape::Drawer { opening, .. }) if opening <= Tolerances::DRAWER_OPEN => {
                Outcome::pass()
            }
            Some(Shape::Drawer { opening, .. }) => {
                Outcome::fail(format!("drawer still {:.0} cm open", opening * 100.0))
            }
            _ => missing(),
        },
        Task::LiftBlock => {
            if let Some(f) = needs_grasp(world, "block-2") {
                return f;
            }
            let Some(block) = now("block-2") else {
                return missing();
            };
            if block.position[2] >= Tolerances::LIFT_HEIGHT {
                Outcome::pass()
            } else {
                Outcome::fail(format!(
                    "block lifted only {:.0} cm",
                    block.position[2] * 100.0
                ))
            }
        }
        Task::RubbishInBin => {
            if let Some(f) = needs_grasp(world, "rubbish") {
                return f;
            }
            let (Some(rubbish), Some(bin)) = (now("rubbish"), now("bin")) else {
                return missing();
            };
            let inside = footprint_distance(&bin, &rubbish.base()) == 0.0
                && world
                    .body("rubbish")
                    .is_some_and(|b| b.released_above.is_some_and(|p| p.z >= bin.height() - 0.01));
            if inside {
                Outcome::pass()
            } else {
                Outcome::fail("rubbish not released over the bin")
            }
        }
        Task::BasketballInHoop => {
            if let Some(f) = needs_grasp(world, "ball") {
                return f;
            }
            let (Some(ball), Some(hoop)) = (world.body("ball"), now("hoop")) else {
                return missing();
            };
            let Shape::Hoop {
                ring_radius,
                height,
                ..
            } = hoop.shape
            else {
                return missing();
            };
            let Some(released) = ball.released_above else {
                return Outcome::fail("ball never released");
            };
            let ring = hoop.centre();
            if xy_distance(&released, &ring) <= ring_radius - 0.01 && released.z >= height - 0.03 {
                Outcome::pass()
            } else {
                Outcome::fail(format!(
                    "ball released {:.0} cm from the hoop",
                    (released - ring).norm() * 100.0
                ))
            }
        }
        Task::InsertOnPeg => {
            if let Some(f) = needs_grasp(world, "square-block") {
                return f;
            }
            let (Some(block), Some(peg)) = (world.body("square-block"), now("peg")) else {
                return missing();
            };
            let Some(released) = block.released_above else {
                return Outcome::fail("block never released");
            };
            let d = xy_distance(&released, &peg.base());
            if d <= Tolerances::PEG_XY && released.z >= peg.top().z - 0.02 {
                Outcome::pass()
            } else {
                Outcome::fail(if d <= Tolerances::PEG_XY {
                    format!(
                        "block released over the peg but {:.0} cm below its top",
                        (peg.top().z - released.z) * 100.0
                    )
                } else {
                    format!("block released {:.0} mm off the peg", d * 1000.0)
                })
            }
        }
        Task::Jenga => {
            if let Some(f) = needs_grasp(world, "marked-block") {
                return f;
            }
            let (Some(before), Some(after)) = (start("marked-block"), now("marked-block")) else {
                return missing();
            };
            // The marked block runs along y and comes out towards −y (the robot).
            let pulled = before.position[1] - after.position[1];
            if pulled >= Tolerances::JENGA_PULL {
                Outcome::pass()
            } else {
                Outcome::fail(format!(
                    "marked block pulled {:.0} cm",
                    pulled.max(0.0) * 100.0
                ))
            }
        }
        Task::CupsOnPlates => {
            let mut placed = 0;
            let mut missed = Vec::new();
            for c in ["red", "green", "blue", "yellow"] {
                let (Some(cup), Some(plate)) =
                    (now(&format!("cup-{c}")), now(&format!("plate-{c}")))
                else {
                    return missing();
                };
                let Shape::Cylinder { radius, .. } = plate.shape else {
                    return missing();
                };
                if xy_distance(&cup.base(), &plate.base()) <= radius - 0.01 {
                    placed += 1;
                } else {
                    missed.push(c);
                }
            }
            if placed == 4 {
                Outcome::pass()
            } else if world.closures == 0 {
                Outcome::fail("gripper never closed")
            } else {
                Outcome::fail(format!(
                    "{placed} of 4 cups on their plates (not: {})",
                    missed.join(", ")
                ))
            }
        }
        Task::Saw => {
            let Some(line) = now("line") else {
                return missing();
            };
            let Shape::Patch { half } = line.shape else {
                return missing();
            };
            let (s, c) = line.yaw.sin_cos();
            let axis = Vector3::new(c, s, 0.0);
            let normal = Vector3::new(-s, c, 0.0);
            // Strokes: maximal runs of the path along the line, on it and near the table, that
            // cover at least half its length in one direction.
            let mut strokes = 0;
            let mut run_start: Option<f64> = None;
            let mut last: Option<f64> = None;
            let mut direction = 0.0;
            for p in &world.path {
                let d = p - line.base();
                let on = d.dot(&normal).abs() <= Tolerances::SAW_XY
                    && p.z <= Tolerances::SAW_Z
                    && d.dot(&axis).abs() <= half[0] + 0.02;
                let along = d.dot(&axis);
                if !on {
                    if let (Some(s0), Some(l)) = (run_start, last)
                        && (l - s0).abs() >= half[0]
                    {
                        strokes += 1;
                    }
                    run_start = None;
                    last = None;
                    direction = 0.0;
                    continue;
                }
                match (run_start, last) {
                    (Some(s0), Some(l)) => {
                        let step = along - l;
                        if step.abs() > 1e-6 {
                            if direction != 0.0 && step.signum() != direction {
                                if (l - s0).abs() >= half[0] {
                                    strokes += 1;
                                }
                                run_start = Some(l);
                            }
                            direction = step.signum();
                        }
                        last = Some(along);
                    }
                    _ => {
                        run_start = Some(along);
                        last = Some(along);
                    }
                }
            }
            if let (Some(s0), Some(l)) = (run_start, last)
                && (l - s0).abs() >= half[0]
            {
                strokes += 1;
            }
            if strokes >= 3 {
                Outcome::pass()
            } else {
                Outcome::fail(format!("{strokes} saw strokes along the line, needs 3"))
            }
        }
    }
}
