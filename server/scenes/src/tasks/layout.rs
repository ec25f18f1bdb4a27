//! A task's scene for a seed: where its objects stand (each task's own random layout, from a
//! stream seeded by task and seed), and — outside the lab — how the cameras, the light, the
//! calibrations and the objects' paint and sizes depart from the nominal rig ([`super::Look`]).

use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{DEMO_SEED, Look, Scene, Setting, Task};
use crate::world::{self, Object, Shape};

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
