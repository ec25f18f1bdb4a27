//! Hand-made reference plans from a scene's ground truth: what a correct plan of each task looks
//! like. Tests use them to show that every success check passes a correct plan and fails one
//! that stops 2 cm short of its critical point (or never closes the gripper); eval prints their
//! score beside the planner's as a ceiling.

use crossinstruct_core::trajectory::Waypoint;
use nalgebra::{Point3, Vector3};

use crate::tasks::{Scene, Task};
use crate::world::{GRIPPER_HOME, Shape};

/// How to spoil a reference plan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spoil {
    /// Metres by which the critical approach (grasp point, push stroke, press, saw line) falls
    /// short of where it must be.
    pub shortfall: f64,
    /// Whether the gripper ever closes.
    pub gripper: bool,
}

impl Spoil {
    pub const NONE: Spoil = Spoil {
        shortfall: 0.0,
        gripper: true,
    };
}

struct Builder {
    points: Vec<([f64; 3], f64)>,
    gripper: bool,
    closed: bool,
}

impl Builder {
    fn go(&mut self, p: Point3<f64>) -> &mut Self {
        self.points
            .push((p.coords.into(), if self.closed { 1.0 } else { 0.0 }));
        self
    }
    fn close(&mut self) -> &mut Self {
        self.closed = self.gripper;
        if let Some(last) = self.points.last_mut() {
            last.1 = if self.closed { 1.0 } else { 0.0 };
        }
        self
    }
    fn open(&mut self) -> &mut Self {
        self.closed = false;
        if let Some(last) = self.points.last_mut() {
            last.1 = 0.0;
        }
        self
    }
    /// Pick `at` from above, coming `short` metres short horizontally along `from → at`.
    fn pick(&mut self, at: Point3<f64>, short: f64) -> &mut Self {
        let from = self
            .points
            .last()
            .map(|p| Point3::from(p.0))
            .unwrap_or(Point3::from(GRIPPER_HOME));
        let mut dir = Vector3::new(at.x - from.x, at.y - from.y, 0.0);
        if dir.norm() < 1e-9 {
            dir = Vector3::y();
        }
        let grasp = at - dir.normalize() * short;
        self.go(grasp + Vector3::new(0.0, 0.0, 0.1))
            .go(grasp)
            .close()
            .go(grasp + Vector3::new(0.0, 0.0, 0.12))
    }
    fn place(&mut self, above: Point3<f64>) -> &mut Self {
        self.go(above + Vector3::new(0.0, 0.0, 0.06))
            .go(above)
            .open()
            .go(above + Vector3::new(0.0, 0.0, 0.08))
    }
}

/// The reference plan for `scene`, optionally spoiled.
pub fn plan(scene: &Scene, spoil: Spoil) -> Vec<Waypoint> {
    let mut b = Builder {
        points: Vec::new(),
        gripper: spoil.gripper,
        closed: false,
    };
    let s = spoil.shortfall;
    let obj = |name: &str| scene.object(name).cloned();
    let up = |p: Point3<f64>, dz: f64| p + Vector3::new(0.0, 0.0, dz);
    b.go(Point3::from(GRIPPER_HOME));
    match scene.task {
        Task::SlideBlock => {
            if let (Some(block), Some(target)) = (obj("block"), obj("target")) {
                let d = Vector3::new(
                    target.position[0] - block.position[0],
                    target.position[1] - block.position[1],
                    0.0,
                );
                let dir = d.normalize();
                let behind = block.base() - dir * 0.06 + Vector3::new(0.0, 0.0, 0.02);
                let end = target.base() - dir * (0.025 + 0.015 + s) + Vector3::new(0.0, 0.0, 0.02);
                b.go(up(behind, 0.1)).go(behind).go(end).go(up(end, 0.1));
            }
        }
        Task::PushButton => {
            if let Some(button) = obj("button") {
                b.go(up(button.top(), 0.1))
                    .go(up(button.top(), -0.02 + s))
                    .go(up(button.top(), 0.1));
            }
        }
        Task::CloseDrawer => {
            if let Some(drawer) = obj("drawer") {
                let handle = drawer.drawer_handle().unwrap_or(drawer.centre());
                let opening = match drawer.shape {
                    Shape::Drawer { opening, .. } => opening,
                    _ => 0.0,
                };
                let start = handle - Vector3::new(0.0, 0.03, 0.0);
                let end = handle + Vector3::new(0.0, opening - s + 0.005, 0.0);
                b.go(up(start, 0.08))
                    .go(start)
                    .go(end)
                    .go(end - Vector3::new(0.0, 0.05, 0.0));
            }
        }
        Task::LiftBlock => {
            if let Some(block) = obj("block-2") {
                b.pick(block.centre(), s).go(up(block.centre(), 0.15));
            }
        }
        Task::RubbishInBin => {
            if let (Some(r), Some(bin)) = (obj("rubbish"), obj("bin")) {
                b.pick(r.centre(), s)
                    .go(up(bin.top(), 0.1))
                    .place(up(bin.top(), 0.03));
            }
        }
        Task::BasketballInHoop => {
            if let (Some(ball), Some(hoop)) = (obj("ball"), obj("hoop")) {
                b.pick(ball.centre(), s)
                    .go(up(ball.centre(), 0.3))
                    .place(up(hoop.centre(), 0.06));
            }
        }
        Task::InsertOnPeg => {
            if let (Some(block), Some(peg)) = (obj("square-block"), obj("peg")) {
                b.pick(block.centre(), s)
                    .go(up(peg.top(), 0.1))
                    .place(up(peg.top(), 0.025));
            }
        }
        Task::Jenga => {
            if let Some(block) = obj("marked-block") {
                let end = block.centre() - Vector3::new(0.0, 0.04, 0.0);
                let grasp = end - Vector3::new(0.0, s, 0.0);
                b.go(grasp - Vector3::new(0.0, 0.06, 0.0)).go(grasp).close();
                b.go(grasp - Vector3::new(0.0, 0.12, 0.0))
                    .open()
                    .go(grasp - Vector3::new(0.0, 0.16, 0.05));
            }
        }
        Task::CupsOnPlates => {
            for c in ["red", "green", "blue", "yellow"] {
                if let (Some(cup), Some(plate)) =
                    (obj(&format!("cup-{c}")), obj(&format!("plate-{c}")))
                {
                    b.pick(cup.centre(), s)
                        .go(up(plate.top(), 0.15))
                        .place(up(plate.top(), 0.035));
                }
            }
        }
        Task::Saw => {
            if let Some(line) = obj("line") {
                let (sn, cs) = line.yaw.sin_cos();
                let along = Vector3::new(cs, sn, 0.0) * 0.13;
                let aside = Vector3::new(-sn, cs, 0.0) * s;
                let (a, z) = (line.base() + aside - along, line.base() + aside + along);
                b.go(up(a, 0.1)).close();
                for k in 0..4 {
                    b.go(up(if k % 2 == 0 { a } else { z }, 0.01));
                }
                b.go(up(a, 0.1));
            }
        }
    }
    b.points
        .iter()
        .enumerate()
        .map(|(t, (mean, gripper))| Waypoint {
            t,
            mean: *mean,
            cov: [[1e-6, 0.0, 0.0], [0.0, 1e-6, 0.0], [0.0, 0.0, 1e-6]],
            orientation: [1.0, 0.0, 0.0, 0.0],
            gripper: *gripper,
        })
        .collect()
}

/// Whether a task's success depends on the gripper closing.
pub fn needs_gripper(task: Task) -> bool {
    !matches!(
        task,
        Task::SlideBlock | Task::PushButton | Task::CloseDrawer | Task::Saw
    )
}
