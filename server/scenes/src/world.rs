//! The tabletop world: primitive objects with poses in the robot frame (metres, z up, the table
//! surface at z = 0, the robot base at the origin and the table in front of it along +y), the
//! cameras that look at it, and how each object turns into meshes and shadow casters.

use crossinstruct_core::camera::Camera;
use crossinstruct_core::domain::Workspace;
use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::raster::{Item, Lighting, Material, Mesh, Occluder};

/// Named colours, chosen to be far apart in hue so that a person (and the built-in pointer) can
/// tell them apart under shading.
pub const COLOURS: [(&str, [f32; 3]); 8] = [
    ("red", [0.85, 0.12, 0.10]),
    ("green", [0.15, 0.65, 0.20]),
    ("blue", [0.12, 0.28, 0.85]),
    ("yellow", [0.95, 0.82, 0.10]),
    ("orange", [0.98, 0.50, 0.08]),
    ("purple", [0.55, 0.20, 0.70]),
    ("white", [0.92, 0.92, 0.90]),
    ("black", [0.08, 0.08, 0.09]),
];

pub fn colour(name: &str) -> [f32; 3] {
    COLOURS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, c)| *c)
        .unwrap_or([0.5, 0.5, 0.5])
}

/// What an object is; sizes in metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "shape", rename_all = "snake_case")]
pub enum Shape {
    /// A box; `half` extents before `yaw`.
    Block {
        half: [f64; 3],
    },
    /// A vertical cylinder (cups, pegs, button caps, plates as short ones).
    Cylinder {
        radius: f64,
        height: f64,
    },
    Sphere {
        radius: f64,
    },
    /// A horizontal ring on a post (the basketball hoop), centre at `position` + height.
    Hoop {
        ring_radius: f64,
        tube: f64,
        height: f64,
    },
    /// An open-topped box (the bin), outer half extents.
    Bin {
        half: [f64; 3],
        wall: f64,
    },
    /// A cabinet with a drawer sliding along −y to close; `opening` is how far it is out.
    Drawer {
        half: [f64; 3],
        opening: f64,
    },
    /// A flat patch on the table (target zones, marked lines).
    Patch {
        half: [f64; 2],
    },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Object {
    pub name: String,
    pub colour: String,
    pub shape: Shape,
    /// Centre of the object's base (on the surface it stands on).
    pub position: [f64; 3],
    /// Rotation about z, radians.
    pub yaw: f64,
    /// Per-channel factor on the named colour's paint: the same "red" is not the same red in
    /// every scene.
    #[serde(default = "unit_paint")]
    pub paint: [f32; 3],
}

fn unit_paint() -> [f32; 3] {
    [1.0; 3]
}

impl Object {
    pub fn new(name: &str, colour: &str, shape: Shape, position: [f64; 3], yaw: f64) -> Object {
        Object {
            name: name.into(),
            colour: colour.into(),
            shape,
            position,
            yaw,
            paint: unit_paint(),
        }
    }

    /// The object's paint: its named colour under this scene's variation of it.
    fn paint_colour(&self) -> [f32; 3] {
        let c = colour(&self.colour);
        [0, 1, 2].map(|i| (c[i] * self.paint[i]).clamp(0.0, 1.0))
    }

    pub fn base(&self) -> Point3<f64> {
        Point3::from(self.position)
    }

    /// Height of the object's top above its base.
    pub fn height(&self) -> f64 {
        match self.shape {
            Shape::Block { half } => 2.0 * half[2],
            Shape::Cylinder { height, .. } => height,
            Shape::Sphere { radius } => 2.0 * radius,
            Shape::Hoop {
                height,
                ring_radius: _,
                tube,
            } => height + tube,
            Shape::Bin { half, .. } | Shape::Drawer { half, .. } => 2.0 * half[2],
            Shape::Patch { .. } => 0.002,
        }
    }

    /// The point a person means by "the object": the centre of its body.
    pub fn centre(&self) -> Point3<f64> {
        match self.shape {
            Shape::Hoop { height, .. } => self.base() + Vector3::new(0.0, 0.0, height),
            _ => self.base() + Vector3::new(0.0, 0.0, 0.5 * self.height()),
        }
    }

    pub fn top(&self) -> Point3<f64> {
        self.base() + Vector3::new(0.0, 0.0, self.height())
    }

    /// Horizontal half extents (after yaw, in the object's own axes) used for contact.
    pub fn footprint(&self) -> [f64; 2] {
        match self.shape {
            Shape::Block { half } | Shape::Bin { half, .. } => [half[0], half[1]],
            Shape::Drawer { half, .. } => [half[0], half[1]],
            Shape::Cylinder { radius, .. } | Shape::Sphere { radius } => [radius, radius],
            Shape::Hoop { ring_radius, .. } => [ring_radius, ring_radius],
            Shape::Patch { half } => half,
        }
    }

    /// The drawer's front handle, where a person would push or pull it.
    pub fn drawer_handle(&self) -> Option<Point3<f64>> {
        match self.shape {
            Shape::Drawer { half, opening } => Some(Point3::new(
                self.position[0],
                self.position[1] - half[1] - opening - 0.02,
                self.position[2] + half[2],
            )),
            _ => None,
        }
    }

    /// Meshes and shadow casters that draw this object.
    pub fn items(&self) -> Vec<Item> {
        let c = self.paint_colour();
        let solid = Material::Solid(c);
        let base = self.base();
        let z = |dz: f64| base + Vector3::new(0.0, 0.0, dz);
        match self.shape {
            Shape::Block { half } => {
                let centre = z(half[2]);
                let half = Vector3::from(half);
                vec![Item {
                    mesh: Mesh::cuboid(centre, half, self.yaw),
                    material: solid,
                    occluder: Some(Occluder::Cuboid {
                        centre,
                        half,
                        yaw: self.yaw,
                    }),
                }]
            }
            Shape::Cylinder { radius, height } => vec![Item {
                mesh: Mesh::cylinder(base, radius, height, 40),
                material: solid,
                occluder: Some(Occluder::Cylinder {
                    base,
                    radius,
                    height,
                }),
            }],
            Shape::Sphere { radius } => {
                let centre = z(radius);
                vec![Item {
                    mesh: Mesh::sphere(centre, radius, 16, 24),
                    material: solid,
                    occluder: Some(Occluder::Sphere { centre, radius }),
                }]
            }
            Shape::Hoop {
                ring_radius,
                tube,
                height,
            } => {
                let post = Point3::new(base.x, base.y + ring_radius + 0.015, base.z);
                vec![
                    Item {
                        mesh: Mesh::torus(z(height), ring_radius, tube, 48),
                        material: solid,
                        occluder: None,
                    },
                    Item {
                        mesh: Mesh::cylinder(post, 0.012, height + 0.05, 16),
                        material: Material::Solid(colour("white")),
                        occluder: Some(Occluder::Cylinder {
                            base: post,
                            radius: 0.012,
                            height: height + 0.05,
                        }),
                    },
                    Item {
                        mesh: Mesh::cuboid(
                            post + Vector3::new(0.0, 0.01, height + 0.06),
                            Vector3::new(0.12, 0.005, 0.08),
                            0.0,
                        ),
                        material: Material::Solid(colour("white")),
                        occluder: None,
                    },
                ]
            }
            Shape::Bin { half, wall } => {
                let h = half[2];
                let mut items = Vec::new();
                let mut wall_item = |centre: Point3<f64>, hx: f64, hy: f64| {
                    let half = Vector3::new(hx, hy, h);
                    items.push(Item {
                        mesh: Mesh::cuboid(centre, half, 0.0),
                        material: solid,
                        occluder: Some(Occluder::Cuboid {
                            centre,
                            half,
                            yaw: 0.0,
                        }),
                    });
                };
                let c = z(h);
                wall_item(c + Vector3::new(half[0] - wall, 0.0, 0.0), wall, half[1]);
                wall_item(c - Vector3::new(half[0] - wall, 0.0, 0.0), wall, half[1]);
                wall_item(c + Vector3::new(0.0, half[1] - wall, 0.0), half[0], wall);
                wall_item(c - Vector3::new(0.0, half[1] - wall, 0.0), half[0], wall);
                items.push(Item {
                    mesh: Mesh::cuboid(z(0.003), Vector3::new(half[0], half[1], 0.003), 0.0),
                    material: Material::Solid(c_scale(self.paint_colour(), 0.6)),
                    occluder: None,
                });
                items
            }
            Shape::Drawer { half, opening } => {
                let body = z(half[2]);
                let front = Point3::new(
                    base.x,
                    base.y - half[1] - opening + 0.5 * half[1],
                    base.z + half[2],
                );
                let mut items = vec![Item {
                    mesh: Mesh::cuboid(body, Vector3::from(half), 0.0),
                    material: Material::Solid(colour("white")),
                    occluder: Some(Occluder::Cuboid {
                        centre: body,
                        half: Vector3::from(half),
                        yaw: 0.0,
                    }),
                }];
                let drawer_half = Vector3::new(half[0] * 0.9, half[1] * 0.5, half[2] * 0.7);
                items.push(Item {
                    mesh: Mesh::cuboid(front, drawer_half, 0.0),
                    material: solid,
                    occluder: Some(Occluder::Cuboid {
                        centre: front,
                        half: drawer_half,
                        yaw: 0.0,
                    }),
                });
                if let Some(handle) = self.drawer_handle() {
                    let handle_half = Vector3::new(0.04, 0.01, 0.012);
                    items.push(Item {
                        mesh: Mesh::cuboid(handle, handle_half, 0.0),
                        material: Material::Solid(colour("black")),
                        occluder: Some(Occluder::Cuboid {
                            centre: handle,
                            half: handle_half,
                            yaw: 0.0,
                        }),
                    });
                }
                items
            }
            Shape::Patch { half } => vec![Item {
                mesh: Mesh::cuboid(z(0.001), Vector3::new(half[0], half[1], 0.001), self.yaw),
                material: solid,
                occluder: None,
            }],
        }
    }
}

fn c_scale(c: [f32; 3], f: f32) -> [f32; 3] {
    c.map(|v| v * f)
}

/// The tool centre point's start pose: above the front of the table, fingers down.
pub const GRIPPER_HOME: [f64; 3] = [0.0, 0.38, 0.25];

/// The parallel gripper at its home pose, drawn so that it is in view like a real arm's.
pub fn gripper_items(tcp: Point3<f64>) -> Vec<Item> {
    let grey = Material::Solid([0.35, 0.36, 0.38]);
    let dark = Material::Solid([0.12, 0.12, 0.13]);
    let palm = tcp + Vector3::new(0.0, 0.0, 0.06);
    let mut items = vec![
        Item {
            mesh: Mesh::cuboid(palm, Vector3::new(0.05, 0.02, 0.015), 0.0),
            material: grey,
            occluder: None,
        },
        Item {
            mesh: Mesh::cylinder(palm + Vector3::new(0.0, 0.0, 0.015), 0.025, 0.25, 20),
            material: grey,
            occluder: None,
        },
    ];
    for side in [-1.0, 1.0] {
        items.push(Item {
            mesh: Mesh::cuboid(
                tcp + Vector3::new(side * 0.03, 0.0, 0.02),
                Vector3::new(0.006, 0.012, 0.03),
                0.0,
            ),
            material: dark,
            occluder: None,
        });
    }
    items
}

/// The table top (wood) and the floor far below it.
pub fn table_items() -> Vec<Item> {
    vec![
        Item {
            mesh: Mesh::cuboid(
                Point3::new(0.0, 0.65, -0.02),
                Vector3::new(0.9, 0.55, 0.02),
                0.0,
            ),
            material: Material::Wood([0.72, 0.52, 0.32]),
            occluder: None,
        },
        Item {
            mesh: Mesh::cuboid(
                Point3::new(0.0, 0.6, -0.76),
                Vector3::new(4.0, 4.0, 0.01),
                0.0,
            ),
            material: Material::Solid([0.30, 0.31, 0.33]),
            occluder: None,
        },
    ]
}

/// The reachable box for the tool centre point.
pub fn workspace() -> Workspace {
    Workspace {
        min: [-0.5, 0.25, 0.0],
        max: [0.5, 1.05, 0.55],
    }
}

/// The light of one view: the scene's light with that view's sensor noise.
pub fn lighting(towards_light: Vector3<f64>, ambient: f32, diffuse: f32, seed: u64) -> Lighting {
    Lighting {
        towards_light,
        ambient,
        diffuse,
        noise: 0.012,
        noise_seed: seed,
    }
}

/// The nominal light: high, from the front right.
pub fn nominal_light() -> (Vector3<f64>, f32, f32) {
    (Vector3::new(0.35, -0.25, 1.0).normalize(), 0.42, 0.62)
}

/// Camera `index` of a scene: front-right, front-left and (third) overhead, turned `orbit`
/// radians about the vertical through the table's centre, then moved by `offset` metres.
pub fn camera(index: usize, orbit: f64, offset: [f64; 3]) -> Camera {
    let target = Point3::new(0.0, 0.62, 0.05);
    let nominal = match index {
        0 => Point3::new(0.72, 0.02, 0.72),
        1 => Point3::new(-0.70, 0.08, 0.70),
        _ => Point3::new(0.05, 0.12, 1.15),
    };
    let (s, c) = orbit.sin_cos();
    let r = nominal - target;
    let turned = Vector3::new(c * r.x - s * r.y, s * r.x + c * r.y, r.z);
    let centre = target + turned + Vector3::from(offset);
    let focal = if index == 2 { 520.0 } else { 560.0 };
    // Only a degenerate pose (target straight below) could fail; these poses never are.
    Camera::look_at(640, 480, focal, centre, target, Vector3::z()).expect("camera pose")
}
