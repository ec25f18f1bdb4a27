//! The demo tasks: the paper's eight simulated tasks and its two real-world ones, each with a
//! seeded scene layout, the ground-truth points a plan is judged against, and a sketched
//! instruction drawn over the demonstration seed's first view the way an operator would.

use crossinstruct_core::camera::Camera;
use crossinstruct_core::domain::{Color, Sketch, Stroke, StrokeKind, TextLabel};
use nalgebra::{Point2, Point3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::raster::{Frame, Item, encode_png, render};
use crate::world::{self, GRIPPER_HOME, Object, Shape};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Task {
    SlideBlock,
    PushButton,
    CloseDrawer,
    LiftBlock,
    RubbishInBin,
    BasketballInHoop,
    InsertOnPeg,
    Jenga,
    CupsOnPlates,
    Saw,
}

impl Task {
    pub const ALL: [Task; 10] = [
        Task::SlideBlock,
        Task::PushButton,
        Task::CloseDrawer,
        Task::LiftBlock,
        Task::RubbishInBin,
        Task::BasketballInHoop,
        Task::InsertOnPeg,
        Task::Jenga,
        Task::CupsOnPlates,
        Task::Saw,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Task::SlideBlock => "slide-block",
            Task::PushButton => "push-button",
            Task::CloseDrawer => "close-drawer",
            Task::LiftBlock => "lift-block",
            Task::RubbishInBin => "rubbish-in-bin",
            Task::BasketballInHoop => "basketball-in-hoop",
            Task::InsertOnPeg => "insert-on-peg",
            Task::Jenga => "jenga",
            Task::CupsOnPlates => "cups-on-plates",
            Task::Saw => "saw",
        }
    }

    pub fn parse(name: &str) -> Option<Task> {
        Task::ALL.into_iter().find(|t| t.name() == name)
    }

    /// What a person is asked to do, in words.
    pub fn description(self) -> &'static str {
        match self {
            Task::SlideBlock => "slide the block onto the target zone",
            Task::PushButton => "press the red button from above",
            Task::CloseDrawer => "push the open drawer shut",
            Task::LiftBlock => "lift the marked block",
            Task::RubbishInBin => "put the rubbish in the bin",
            Task::BasketballInHoop => "drop the ball through the hoop",
            Task::InsertOnPeg => "put the square block with a hole on the peg",
            Task::Jenga => "pull the marked block out of the tower",
            Task::CupsOnPlates => "place each cup on the plate of its colour",
            Task::Saw => "saw three strokes along the marked line",
        }
    }
}

/// A generated scene: objects, cameras and what the task needs to judge a plan.
#[derive(Debug, Clone)]
pub struct Scene {
    pub task: Task,
    pub seed: u64,
    pub objects: Vec<Object>,
    /// The cameras the views are rendered with.
    pub cameras: Vec<Camera>,
    pub look: Look,
}

/// How a scene departs from the nominal rig. The demonstration seed is shot as nominal (its
/// first view is the picture an instruction is drawn on); in the varied setting every other seed turns each camera up
/// to 20° about the table and moves it up to 20 cm, lights the table from another direction and
/// strength, misreports each calibration by 1–2 px, and repaints and resizes its objects, so a
/// planner meets what a new real scene would change.
#[derive(Debug, Clone, PartialEq)]
pub struct Look {
    /// Unit vector towards the light.
    pub towards_light: Vector3<f64>,
    pub ambient: f32,
    pub diffuse: f32,
    /// What each view's reported calibration gets wrong: its principal point, px (a camera
    /// turned by 0.1–0.2° from where its calibration says).
    pub calibration_error_px: Vec<[f64; 2]>,
}

impl Scene {
    pub fn object(&self, name: &str) -> Option<&Object> {
        self.objects.iter().find(|o| o.name == name)
    }

    /// Named ground-truth points (world frame): the tool centre point at start, and the
    /// task-relevant points of its objects.
    pub fn truth_points(&self) -> Vec<(String, [f64; 3])> {
        let mut out = vec![("gripper".to_string(), GRIPPER_HOME)];
        for o in &self.objects {
            let point = match o.shape {
                Shape::Drawer { .. } => o.drawer_handle().unwrap_or(o.centre()),
                Shape::Patch { .. } => o.base(),
                Shape::Cylinder { .. } if o.name.starts_with("plate") => o.top(),
                Shape::Cylinder { .. } if o.name == "button" => o.top(),
                _ => o.centre(),
            };
            out.push((o.name.clone(), point.coords.into()));
        }
        out
    }

    fn items(&self) -> Vec<Item> {
        let mut items = world::table_items();
        for o in &self.objects {
            items.extend(o.items());
        }
        items.extend(world::gripper_items(Point3::from(GRIPPER_HOME)));
        items
    }

    /// For each rendered item (in drawing order), the index of the object it belongs to.
    pub fn item_owners(&self) -> Vec<Option<usize>> {
        let mut owners = vec![None; world::table_items().len()];
        for (i, o) in self.objects.iter().enumerate() {
            owners.extend(std::iter::repeat_n(Some(i), o.items().len()));
        }
        owners.extend(std::iter::repeat_n(
            None,
            world::gripper_items(Point3::from(GRIPPER_HOME)).len(),
        ));
        owners
    }

    /// Renders every view.
    pub fn render(&self) -> Vec<Frame> {
        let items = self.items();
        self.cameras
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let light = world::lighting(
                    self.look.towards_light,
                    self.look.ambient,
                    self.look.diffuse,
                    self.seed * 31 + i as u64,
                );
                render(c, &items, &light)
            })
            .collect()
    }

    /// The calibrations a user of this scene is given: each camera as it is, misreported by
    /// the scene's calibration error.
    pub fn calibrations(&self) -> Vec<crossinstruct_core::camera::CameraCalibration> {
        self.cameras
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let mut calibration =
                    c.to_calibration(crossinstruct_core::camera::Convention::Opencv);
                let error = self
                    .look
                    .calibration_error_px
                    .get(i)
                    .copied()
                    .unwrap_or_default();
                calibration.cx += error[0];
                calibration.cy += error[1];
                calibration
            })
            .collect()
    }

    pub fn render_png(&self) -> Vec<Vec<u8>> {
        self.render().iter().map(encode_png).collect()
    }
}

/// The seed of each task's demonstration scene (the one its instruction is drawn on). Eval seeds
/// are drawn from 1.. and must differ from it.
pub const DEMO_SEED: u64 = 0;

/// Where a scene is shot: in the lab where the demonstration was (the same cameras, nudged by
/// up to 3 cm, the same light), or anywhere (see [`Look`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Setting {
    Lab,
    Varied,
}

/// Builds task `task`'s scene for `seed`, seen by `views` cameras (2 or 3), in the varied
/// setting: what a new scene is.
pub fn generate(task: Task, seed: u64, views: usize) -> Scene {
    generate_in(task, seed, views, Setting::Varied)
}

/// Builds task `task`'s scene for `seed` in `setting`. The demonstration seed is always shot
/// in the lab, as nominal.
pub fn generate_in(task: Task, seed: u64, views: usize, setting: Setting) -> Scene {
    let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x5851_F42D_4C95_7F2D) ^ task as u64);
    let mut r = |lo: f64, hi: f64| rng.random_range(lo..hi);
    let block = |half: f64| Shape::Block {
        half: [half, half, half],
    };
    let objects = match task {
        Task::SlideBlock => {
            let x = r(-0.2, 0.05);
            vec![
                Object::new(
                    "block",
                    "blue",
                    block(0.025),
                    [x, r(0.55, 0.65), 0.0],
                    r(-0.3, 0.3),
                ),
                Object::new(
                    "target",
                    "green",
                    Shape::Patch { half: [0.05, 0.05] },
                    [x + r(0.2, 0.28), r(0.55, 0.7), 0.0],
                    0.0,
                ),
            ]
        }
        Task::PushButton => vec![Object::new(
            "button-base",
            "white",
            Shape::Block {
                half: [0.05, 0.05, 0.02],
            },
            [r(-0.2, 0.2), r(0.6, 0.8), 0.0],
            0.0,
        )],
        Task::CloseDrawer => vec![Object::new(
            "drawer",
            "orange",
            Shape::Drawer {
                half: [0.12, 0.12, 0.08],
                opening: r(0.12, 0.16),
            },
            [r(-0.15, 0.15), r(0.78, 0.86), 0.0],
            0.0,
        )],
        Task::LiftBlock => {
            let mut xs = [-0.18, 0.0, 0.18];
            let shift = r(-0.05, 0.05);
            for x in &mut xs {
                *x += shift;
            }
            vec![
                Object::new(
                    "block-1",
                    "yellow",
                    block(0.025),
                    [xs[0], r(0.55, 0.7), 0.0],
                    r(-0.4, 0.4),
                ),
                Object::new(
                    "block-2",
                    "red",
                    block(0.025),
                    [xs[1], r(0.55, 0.7), 0.0],
                    r(-0.4, 0.4),
                ),
                Object::new(
                    "block-3",
                    "purple",
                    block(0.025),
                    [xs[2], r(0.55, 0.7), 0.0],
                    r(-0.4, 0.4),
                ),
            ]
        }
        Task::RubbishInBin => vec![
            Object::new(
                "rubbish",
                "white",
                Shape::Sphere { radius: 0.022 },
                [r(-0.25, -0.05), r(0.5, 0.65), 0.0],
                0.0,
            ),
            Object::new(
                "bin",
                "blue",
                Shape::Bin {
                    half: [0.08, 0.08, 0.07],
                    wall: 0.006,
                },
                [r(0.12, 0.25), r(0.62, 0.78), 0.0],
                0.0,
            ),
        ],
        Task::BasketballInHoop => vec![
            Object::new(
                "ball",
                "orange",
                Shape::Sphere { radius: 0.03 },
                [r(-0.25, -0.08), r(0.5, 0.62), 0.0],
                0.0,
            ),
            Object::new(
                "hoop",
                "red",
                Shape::Hoop {
                    ring_radius: 0.065,
                    tube: 0.006,
                    height: 0.25,
                },
                [r(0.1, 0.22), r(0.72, 0.85), 0.0],
                0.0,
            ),
        ],
        Task::InsertOnPeg => vec![
            Object::new(
                "square-block",
                "yellow",
                Shape::Block {
                    half: [0.03, 0.03, 0.02],
                },
                [r(-0.25, -0.08), r(0.52, 0.65), 0.0],
                r(-0.3, 0.3),
            ),
            Object::new(
                "peg",
                "green",
                Shape::Cylinder {
                    radius: 0.012,
                    height: 0.08,
                },
                [r(0.08, 0.22), r(0.6, 0.78), 0.0],
                0.0,
            ),
        ],
        Task::Jenga => jenga_tower(r(-0.12, 0.12), r(0.66, 0.76)),
        Task::CupsOnPlates => cups_and_plates(&mut rng),
        Task::Saw => {
            let (x, y) = (r(-0.15, 0.05), r(0.55, 0.72));
            let yaw = r(-0.35, 0.35);
            vec![Object::new(
                "line",
                "red",
                Shape::Patch {
                    half: [0.15, 0.006],
                },
                [x + 0.15 * yaw.cos(), y + 0.15 * yaw.sin(), 0.0],
                yaw,
            )]
        }
    };
    let objects = if task == Task::PushButton {
        let base = &objects[0];
        let mut out = objects.clone();
        out.push(Object::new(
            "button",
            "red",
            Shape::Cylinder {
                radius: 0.025,
                height: 0.025,
            },
            [base.position[0], base.position[1], 0.04],
            0.0,
        ));
        out
    } else {
        objects
    };
    let views = views.clamp(2, 3);
    // The look has its own random stream, so a seed's layout does not depend on it.
    let mut look_rng = ChaCha8Rng::seed_from_u64(seed ^ 0xCA3E_7A5C);
    let mut l = |lo: f64, hi: f64| look_rng.random_range(lo..hi);
    let (cameras, look, objects) = if seed == DEMO_SEED || setting == Setting::Lab {
        let (towards_light, ambient, diffuse) = world::nominal_light();
        let nudge = seed != DEMO_SEED;
        let cameras = (0..views)
            .map(|i| {
                let offset = [0, 1, 2].map(|_| if nudge { l(-0.03, 0.03) } else { 0.0 });
                world::camera(i, 0.0, offset)
            })
            .collect();
        let look = Look {
            towards_light,
            ambient,
            diffuse,
            calibration_error_px: vec![[0.0; 2]; views],
        };
        (cameras, look, objects)
    } else {
        let cameras = (0..views)
            .map(|i| {
                let orbit = l(-20.0, 20.0).to_radians();
                world::camera(
                    i,
                    orbit,
                    [l(-0.115, 0.115), l(-0.115, 0.115), l(-0.115, 0.115)],
                )
            })
            .collect();
        let azimuth = l(0.0, std::f64::consts::TAU);
        let elevation = l(35.0, 75.0).to_radians();
        let look = Look {
            towards_light: Vector3::new(
                elevation.cos() * azimuth.cos(),
                elevation.cos() * azimuth.sin(),
                elevation.sin(),
            ),
            ambient: l(0.3, 0.5) as f32,
            diffuse: l(0.45, 0.75) as f32,
            calibration_error_px: (0..views)
                .map(|_| {
                    let (size, angle) = (l(1.0, 2.0), l(0.0, std::f64::consts::TAU));
                    [size * angle.cos(), size * angle.sin()]
                })
                .collect(),
        };
        let scale = l(0.85, 1.15);
        let objects = objects
            .into_iter()
            .map(|mut o| {
                o.paint = [0, 1, 2].map(|_| l(0.85, 1.15) as f32);
                if resizable(task, &o) {
                    o.shape = scaled(o.shape, scale);
                }
                o
            })
            .collect();
        (cameras, look, objects)
    };
    Scene {
        task,
        seed,
        objects,
        cameras,
        look,
    }
}

/// The loose things a task moves come in sizes: what is grasped, pushed or dropped. Structures
/// (a button, a drawer, a tower, a bin, a hoop, a peg) and marks keep theirs, since their sizes
/// are what the task's check is made of.
fn resizable(task: Task, o: &Object) -> bool {
    match task {
        Task::SlideBlock => o.name == "block",
        Task::LiftBlock => o.name.starts_with("block"),
        Task::RubbishInBin => o.name == "rubbish",
        Task::BasketballInHoop => o.name == "ball",
        Task::CupsOnPlates => o.name.starts_with("cup"),
        _ => false,
    }
}

fn scaled(shape: Shape, s: f64) -> Shape {
    match shape {
        Shape::Block { half } => Shape::Block {
            half: half.map(|h| h * s),
        },
        Shape::Cylinder { radius, height } => Shape::Cylinder {
            radius: radius * s,
            height: height * s,
        },
        Shape::Sphere { radius } => Shape::Sphere { radius: radius * s },
        other => other,
    }
}

fn jenga_tower(x: f64, y: f64) -> Vec<Object> {
    // Six layers of three 11 × 3.6 × 2 cm blocks, alternating direction. The marked block is the
    // middle one of layer 4 (running along y), already pushed 2.5 cm out towards the robot, as a
    // player would start, so both front cameras see it.
    let (length, width, height) = (0.11, 0.036, 0.02);
    let mut out = Vec::new();
    for layer in 0..6 {
        let along_y = layer % 2 == 0;
        for k in 0..3 {
            let offset = (k as f64 - 1.0) * width;
            let marked = layer == 4 && k == 1;
            let push = if marked { -0.025 } else { 0.0 };
            let (px, py) = if along_y {
                (x + offset, y + push)
            } else {
                (x, y + offset)
            };
            let half = if along_y {
                [width / 2.0 - 0.0005, length / 2.0, height / 2.0]
            } else {
                [length / 2.0, width / 2.0 - 0.0005, height / 2.0]
            };
            out.push(Object::new(
                &if marked {
                    "marked-block".to_string()
                } else {
                    format!("tower-{layer}-{k}")
                },
                if marked { "blue" } else { "white" },
                Shape::Block { half },
                [px, py, layer as f64 * height],
                0.0,
            ));
        }
    }
    out
}

fn cups_and_plates(rng: &mut ChaCha8Rng) -> Vec<Object> {
    let colours = ["red", "green", "blue", "yellow"];
    // Cups in a row at the front, plates in a row at the back, in shuffled orders.
    let mut plate_order = [0usize, 1, 2, 3];
    for i in (1..4).rev() {
        let j = rng.random_range(0..=i);
        plate_order.swap(i, j);
    }
    let mut cup_order = [0usize, 1, 2, 3];
    for i in (1..4).rev() {
        let j = rng.random_range(0..=i);
        cup_order.swap(i, j);
    }
    let mut out = Vec::new();
    for (slot, &c) in cup_order.iter().enumerate() {
        let x = -0.27 + 0.18 * slot as f64 + rng.random_range(-0.02..0.02);
        out.push(Object::new(
            &format!("cup-{}", colours[c]),
            colours[c],
            Shape::Cylinder {
                radius: 0.022,
                height: 0.06,
            },
            [x, 0.52 + rng.random_range(-0.02..0.02), 0.0],
            0.0,
        ));
    }
    for (slot, &p) in plate_order.iter().enumerate() {
        let x = -0.27 + 0.18 * slot as f64 + rng.random_range(-0.02..0.02);
        out.push(Object::new(
            &format!("plate-{}", colours[p]),
            colours[p],
            Shape::Cylinder {
                radius: 0.05,
                height: 0.008,
            },
            [x, 0.76 + rng.random_range(-0.02..0.02), 0.0],
            0.0,
        ));
    }
    out
}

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
