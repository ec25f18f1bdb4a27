//! Each task's sketched instruction, drawn over a scene's first view the way an operator
//! would: loops around what to act on, arrows for where it goes, a short word or two, with a
//! slightly unsteady hand.

use crossinstruct_core::camera::Camera;
use crossinstruct_core::domain::{Color, Sketch, Stroke, StrokeKind, TextLabel};
use nalgebra::{Point2, Point3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{DEMO_SEED, Task, generate};
use crate::raster::encode_png;
use crate::world::{GRIPPER_HOME, Shape};

/// The task's instruction: its sketch over the demonstration scene's first view, and that image.
pub struct Instruction {
    pub title: String,
    pub sketch: Sketch,
    pub image_png: Vec<u8>,
    pub width: u32,
    pub height: u32,
}

/// Draws the instruction for `task` on its demonstration scene, as an operator would: loops
/// around what to act on, arrows for where it goes, a short word or two.
pub fn instruction(task: Task) -> Instruction {
    instruction_on(task, DEMO_SEED)
}

/// The instruction for `task` drawn on the scene of `seed`.
pub fn instruction_on(task: Task, seed: u64) -> Instruction {
    let scene = generate(task, seed, 2);
    let camera = &scene.cameras[0];
    let mut pen = Pen::new(camera, task as u64);
    let obj = |name: &str| {
        scene
            .object(name)
            .unwrap_or_else(|| panic!("{name} in {task:?}"))
            .clone()
    };
    let up = |p: Point3<f64>, dz: f64| p + Vector3::new(0.0, 0.0, dz);
    match task {
        Task::SlideBlock => {
            let (block, target) = (obj("block"), obj("target"));
            pen.circle(block.centre(), 0.05);
            pen.arrow(&[block.centre(), target.base()]);
            pen.text("slide", block.centre(), [-10.0, 40.0]);
        }
        Task::PushButton => {
            let button = obj("button");
            pen.arrow(&[
                Point3::from(GRIPPER_HOME),
                up(button.top(), 0.12),
                button.top(),
            ]);
            pen.text("press", button.top(), [25.0, 5.0]);
        }
        Task::CloseDrawer => {
            let drawer = obj("drawer");
            let handle = drawer.drawer_handle().unwrap_or(drawer.centre());
            let opening = match drawer.shape {
                Shape::Drawer { opening, .. } => opening,
                _ => 0.0,
            };
            pen.circle(handle, 0.04);
            pen.arrow(&[handle, handle + Vector3::new(0.0, opening, 0.0)]);
            pen.text("close", handle, [30.0, 30.0]);
        }
        Task::LiftBlock => {
            let block = obj("block-2");
            pen.circle(block.centre(), 0.045);
            pen.arrow(&[block.centre(), up(block.centre(), 0.15)]);
            pen.text("lift", up(block.centre(), 0.08), [20.0, 0.0]);
        }
        Task::RubbishInBin => {
            let (rubbish, bin) = (obj("rubbish"), obj("bin"));
            pen.circle(rubbish.centre(), 0.04);
            pen.arrow(&[
                rubbish.centre(),
                up(rubbish.centre(), 0.15),
                up(bin.top(), 0.08),
                up(bin.top(), 0.02),
            ]);
            pen.text("pick", rubbish.centre(), [-30.0, 40.0]);
            pen.text("drop", bin.top(), [20.0, -40.0]);
        }
        Task::BasketballInHoop => {
            let (ball, hoop) = (obj("ball"), obj("hoop"));
            pen.circle(ball.centre(), 0.05);
            pen.circle(hoop.centre(), 0.09);
            pen.arrow(&[
                ball.centre(),
                up(ball.centre(), 0.25),
                up(hoop.centre(), 0.08),
            ]);
            pen.text("pick", ball.centre(), [-30.0, 45.0]);
            pen.text("drop", up(hoop.centre(), 0.08), [20.0, -30.0]);
        }
        Task::InsertOnPeg => {
            let (block, peg) = (obj("square-block"), obj("peg"));
            pen.circle(block.centre(), 0.05);
            pen.arrow(&[
                block.centre(),
                up(block.centre(), 0.14),
                up(peg.top(), 0.06),
                up(peg.top(), 0.02),
            ]);
            pen.text("pick", block.centre(), [-30.0, 45.0]);
            pen.text("place", peg.top(), [20.0, -35.0]);
        }
        Task::Jenga => {
            let block = obj("marked-block");
            let end = block.centre() - Vector3::new(0.0, 0.045, 0.0);
            pen.circle(end, 0.03);
            pen.arrow(&[end, end - Vector3::new(0.0, 0.12, 0.0)]);
            pen.text("pull", end, [25.0, 30.0]);
        }
        Task::CupsOnPlates => {
            for c in ["red", "green", "blue", "yellow"] {
                let (cup, plate) = (obj(&format!("cup-{c}")), obj(&format!("plate-{c}")));
                pen.circle(cup.centre(), 0.04);
                pen.arrow(&[
                    cup.centre(),
                    up(cup.centre(), 0.12),
                    up(plate.top(), 0.1),
                    plate.top(),
                ]);
            }
            let first = obj("cup-red");
            pen.text(
                "pick each cup, place on its colour",
                first.centre(),
                [-60.0, 60.0],
            );
        }
        Task::Saw => {
            let line = obj("line");
            let (s, c) = line.yaw.sin_cos();
            let along = Vector3::new(c, s, 0.0) * 0.15;
            let (a, b) = (line.base() - along * 0.9, line.base() + along * 0.9);
            pen.arrow(&[up(a, 0.01), up(b, 0.01)]);
            pen.text("3×", line.base(), [0.0, 40.0]);
        }
    }
    let frame = &scene.render()[0];
    Instruction {
        // Neutral, like a title a person would give a picture: the task is for the sketch to say.
        title: format!("instruction (seed {seed})"),
        sketch: pen.sketch,
        image_png: encode_png(frame),
        width: frame.width,
        height: frame.height,
    }
}

/// Draws strokes over a view with a slightly unsteady hand (deterministic per task).
struct Pen<'a> {
    camera: &'a Camera,
    rng: ChaCha8Rng,
    sketch: Sketch,
}

const INK: Color = Color([255, 212, 0]);

impl<'a> Pen<'a> {
    fn new(camera: &'a Camera, seed: u64) -> Self {
        Pen {
            camera,
            rng: ChaCha8Rng::seed_from_u64(seed + 7),
            sketch: Sketch::default(),
        }
    }

    fn pixel(&self, p: Point3<f64>) -> Point2<f64> {
        // Instruction points are all in front of the demo camera by construction.
        self.camera.project(&p).unwrap_or(Point2::new(0.0, 0.0))
    }

    /// A hand's drift over one stroke, as a function of how far along it the pen is (0..1):
    /// a slow sway of 3–5 px, and a little tremor.
    fn sway(&mut self) -> impl FnMut(f64) -> [f64; 2] + use<> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.rng.random());
        let amplitude = rng.random_range(3.0..5.0);
        let cycles = [rng.random_range(0.5..1.5), rng.random_range(0.5..1.5)];
        let phase = [
            rng.random_range(0.0..std::f64::consts::TAU),
            rng.random_range(0.0..std::f64::consts::TAU),
        ];
        move |t: f64| {
            [0, 1].map(|i| {
                amplitude * (std::f64::consts::TAU * cycles[i] * t + phase[i]).sin()
                    + rng.random_range(-0.8..0.8)
            })
        }
    }

    /// A loop around a world point, of world radius `radius` (drawn as an image ellipse).
    fn circle(&mut self, centre: Point3<f64>, radius: f64) {
        let c = self.pixel(centre);
        let right = self.pixel(centre + Vector3::new(radius, 0.0, 0.0)) - c;
        let depth_axis = self.pixel(centre + Vector3::new(0.0, radius, 0.0)) - c;
        let up = self.pixel(centre + Vector3::new(0.0, 0.0, radius)) - c;
        let rx = right.norm().max(depth_axis.norm()).max(12.0);
        let ry = up.norm().max(depth_axis.norm() * 0.8).max(10.0);
        let mut sway = self.sway();
        let points = (0..=36)
            .map(|k| {
                let a = std::f64::consts::TAU * k as f64 / 36.0;
                let d = sway(k as f64 / 36.0);
                [c.x + rx * a.cos() + d[0], c.y + ry * a.sin() + d[1]]
            })
            .collect();
        self.sketch.strokes.push(Stroke {
            kind: StrokeKind::Ellipse,
            points,
            color: INK,
            width: 4.0,
        });
    }

    /// An arrow through world points, densely sampled like a pen trace, swaying and running a
    /// few pixels past its end, as a quick hand does.
    fn arrow(&mut self, through: &[Point3<f64>]) {
        let mut sway = self.sway();
        let steps = 12 * through.len().saturating_sub(1);
        let mut points = Vec::new();
        for (j, w) in through.windows(2).enumerate() {
            for k in 0..12 {
                let p = w[0] + (w[1] - w[0]) * (k as f64 / 12.0);
                let q = self.pixel(p);
                let d = sway((12 * j + k) as f64 / steps.max(1) as f64);
                points.push([q.x + d[0], q.y + d[1]]);
            }
        }
        if let Some(last) = through.last() {
            let q = self.pixel(*last);
            // The overshoot: 3–5 px on along the last stretch's direction.
            let from = points.last().copied().unwrap_or([q.x, q.y]);
            let (dx, dy) = (q.x - from[0], q.y - from[1]);
            let n = dx.hypot(dy).max(1e-9);
            let past = self.rng.random_range(3.0..5.0);
            points.push([q.x, q.y]);
            points.push([q.x + past * dx / n, q.y + past * dy / n]);
        }
        self.sketch.strokes.push(Stroke {
            kind: StrokeKind::Arrow,
            points,
            color: INK,
            width: 4.0,
        });
    }

    fn text(&mut self, text: &str, near: Point3<f64>, offset: [f64; 2]) {
        let p = self.pixel(near);
        let at = [
            (p.x + offset[0]).clamp(4.0, f64::from(self.camera.width) - 40.0),
            (p.y + offset[1]).clamp(20.0, f64::from(self.camera.height) - 4.0),
        ];
        self.sketch.texts.push(TextLabel {
            text: text.into(),
            at,
            color: Color([255, 255, 255]),
            size: 18.0,
        });
    }
}
