//! A small software rasteriser: triangle meshes in the world frame, a z-buffer, perspective-
//! correct depth, Lambert shading under one directional light with cast shadows, a procedural
//! wood texture for the table, and a little sensor noise, so the demo images are not trivially
//! clean. Pixels follow DESIGN §3: the centre of the top-left pixel is (0, 0), so triangles are
//! sampled at integer pixel coordinates and the calibration of a rendered view is exact.

use crossinstruct_core::camera::Camera;
use nalgebra::{Point3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// How a surface is coloured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Material {
    /// Linear RGB in 0..1.
    Solid([f32; 3]),
    /// The table top: wood grain around a base colour.
    Wood([f32; 3]),
}

#[derive(Debug, Clone, Default)]
pub struct Mesh {
    pub vertices: Vec<Point3<f64>>,
    pub triangles: Vec<[u32; 3]>,
}

impl Mesh {
    fn push_quad(&mut self, a: Point3<f64>, b: Point3<f64>, c: Point3<f64>, d: Point3<f64>) {
        let base = self.vertices.len() as u32;
        self.vertices.extend([a, b, c, d]);
        self.triangles.push([base, base + 1, base + 2]);
        self.triangles.push([base, base + 2, base + 3]);
    }

    /// A box centred at `centre` with half extents `half`, turned by `yaw` about z.
    pub fn cuboid(centre: Point3<f64>, half: Vector3<f64>, yaw: f64) -> Mesh {
        let (s, c) = yaw.sin_cos();
        let corner = |x: f64, y: f64, z: f64| {
            let (lx, ly, lz) = (x * half.x, y * half.y, z * half.z);
            Point3::new(
                centre.x + c * lx - s * ly,
                centre.y + s * lx + c * ly,
                centre.z + lz,
            )
        };
        let mut m = Mesh::default();
        let v = |i: usize| {
            let x = if i & 1 == 0 { -1.0 } else { 1.0 };
            let y = if i & 2 == 0 { -1.0 } else { 1.0 };
            let z = if i & 4 == 0 { -1.0 } else { 1.0 };
            corner(x, y, z)
        };
        for [a, b, cc, d] in [
            [0, 1, 3, 2], // bottom
            [4, 5, 7, 6], // top
            [0, 1, 5, 4], // −y
            [2, 3, 7, 6], // +y
            [0, 2, 6, 4], // −x
            [1, 3, 7, 5], // +x
        ] {
            m.push_quad(v(a), v(b), v(cc), v(d));
        }
        m
    }

    /// A vertical cylinder standing on `base` (centre of its bottom face).
    pub fn cylinder(base: Point3<f64>, radius: f64, height: f64, segments: usize) -> Mesh {
        let mut m = Mesh::default();
        let ring = |z: f64, k: usize| {
            let a = std::f64::consts::TAU * k as f64 / segments as f64;
            Point3::new(
                base.x + radius * a.cos(),
                base.y + radius * a.sin(),
                base.z + z,
            )
        };
        let top = Point3::new(base.x, base.y, base.z + height);
        for k in 0..segments {
            let (a0, a1) = (ring(0.0, k), ring(0.0, k + 1));
            let (b0, b1) = (ring(height, k), ring(height, k + 1));
            m.push_quad(a0, a1, b1, b0);
            let i = m.vertices.len() as u32;
            m.vertices.extend([top, b0, b1, base, a0, a1]);
            m.triangles.push([i, i + 1, i + 2]);
            m.triangles.push([i + 3, i + 4, i + 5]);
        }
        m
    }

    pub fn sphere(centre: Point3<f64>, radius: f64, rings: usize, segments: usize) -> Mesh {
        let mut m = Mesh::default();
        let at = |i: usize, k: usize| {
            let theta = std::f64::consts::PI * i as f64 / rings as f64;
            let phi = std::f64::consts::TAU * k as f64 / segments as f64;
            centre
                + Vector3::new(
                    theta.sin() * phi.cos(),
                    theta.sin() * phi.sin(),
                    theta.cos(),
                ) * radius
        };
        for i in 0..rings {
            for k in 0..segments {
                m.push_quad(at(i, k), at(i + 1, k), at(i + 1, k + 1), at(i, k + 1));
            }
        }
        m
    }

    /// A horizontal ring (torus) around `centre`.
    pub fn torus(centre: Point3<f64>, major: f64, minor: f64, segments: usize) -> Mesh {
        let mut m = Mesh::default();
        let tube = 10;
        let at = |k: usize, j: usize| {
            let a = std::f64::consts::TAU * k as f64 / segments as f64;
            let b = std::f64::consts::TAU * j as f64 / tube as f64;
            let r = major + minor * b.cos();
            Point3::new(
                centre.x + r * a.cos(),
                centre.y + r * a.sin(),
                centre.z + minor * b.sin(),
            )
        };
        for k in 0..segments {
            for j in 0..tube {
                m.push_quad(at(k, j), at(k + 1, j), at(k + 1, j + 1), at(k, j + 1));
            }
        }
        m
    }
}

/// Something that can cast a shadow, in analytic form (exact and cheap to test).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Occluder {
    Sphere {
        centre: Point3<f64>,
        radius: f64,
    },
    /// Axis-aligned after undoing `yaw` about the box centre.
    Cuboid {
        centre: Point3<f64>,
        half: Vector3<f64>,
        yaw: f64,
    },
    Cylinder {
        base: Point3<f64>,
        radius: f64,
        height: f64,
    },
}

impl Occluder {
    /// Whether the ray `origin + s·direction`, s > 0, hits this shape.
    fn blocks(&self, origin: &Point3<f64>, direction: &Vector3<f64>) -> bool {
        match *self {
            Occluder::Sphere { centre, radius } => {
                let oc = origin - centre;
                let b = oc.dot(direction);
                let c = oc.norm_squared() - radius * radius;
                let disc = b * b - c;
                disc > 0.0 && (-b + disc.sqrt()) > 1e-6
            }
            Occluder::Cuboid { centre, half, yaw } => {
                let (s, c) = (-yaw).sin_cos();
                let rot = |v: Vector3<f64>| Vector3::new(c * v.x - s * v.y, s * v.x + c * v.y, v.z);
                let o = rot(origin - centre);
                let d = rot(*direction);
                slab_hit(&o, &d, &half)
            }
            Occluder::Cylinder {
                base,
                radius,
                height,
            } => {
                // Side: solve |(o + s d)_xy − base_xy| = r; caps via the slab in z.
                let o = origin - base;
                let (a, b, cc) = (
                    direction.x * direction.x + direction.y * direction.y,
                    o.x * direction.x + o.y * direction.y,
                    o.x * o.x + o.y * o.y - radius * radius,
                );
                let (mut s0, mut s1) = if a < 1e-12 {
                    if cc > 0.0 {
                        return false;
                    }
                    (f64::NEG_INFINITY, f64::INFINITY)
                } else {
                    let disc = b * b - a * cc;
                    if disc <= 0.0 {
                        return false;
                    }
                    let r = disc.sqrt();
                    ((-b - r) / a, (-b + r) / a)
                };
                if direction.z.abs() > 1e-12 {
                    let (z0, z1) = ((0.0 - o.z) / direction.z, (height - o.z) / direction.z);
                    s0 = s0.max(z0.min(z1));
                    s1 = s1.min(z0.max(z1));
                } else if o.z < 0.0 || o.z > height {
                    return false;
                }
                s0 < s1 && s1 > 1e-6
            }
        }
    }
}

fn slab_hit(o: &Vector3<f64>, d: &Vector3<f64>, half: &Vector3<f64>) -> bool {
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    for axis in 0..3 {
        if d[axis].abs() < 1e-12 {
            if o[axis].abs() > half[axis] {
                return false;
            }
        } else {
            let (a, b) = (
                (-half[axis] - o[axis]) / d[axis],
                (half[axis] - o[axis]) / d[axis],
            );
            lo = lo.max(a.min(b));
            hi = hi.min(a.max(b));
        }
    }
    lo < hi && hi > 1e-6
}

/// One thing to draw: a mesh, its material, and the shadow it casts.
#[derive(Debug, Clone)]
pub struct Item {
    pub mesh: Mesh,
    pub material: Material,
    pub occluder: Option<Occluder>,
}

/// The light and the look of everything that is not an object.
#[derive(Debug, Clone, Copy)]
pub struct Lighting {
    /// Unit vector towards the light.
    pub towards_light: Vector3<f64>,
    pub ambient: f32,
    pub diffuse: f32,
    /// Standard deviation of per-pixel sensor noise, in 0..1 units.
    pub noise: f32,
    pub noise_seed: u64,
}

/// A rendered view: 8-bit sRGB-ish RGB, row-major.
pub struct Frame {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
    /// Index into the item list of what each pixel shows (`u16::MAX` for background).
    pub item_at: Vec<u16>,
}

const NEAR: f64 = 0.02;
const BACKGROUND: u16 = u16::MAX;

pub fn render(camera: &Camera, items: &[Item], lighting: &Lighting) -> Frame {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let mut depth = vec![f64::INFINITY; w * h];
    let mut item_at = vec![BACKGROUND; w * h];
    let mut normal_at = vec![Vector3::zeros(); w * h];
    let r = camera.camera_from_world_rotation();
    let centre = camera.centre();
    for (index, item) in items.iter().enumerate() {
        let projected: Vec<Option<(f64, f64, f64)>> = item
            .mesh
            .vertices
            .iter()
            .map(|v| {
                let p = r * (v - centre);
                (p.z > NEAR).then(|| {
                    (
                        camera.fx * p.x / p.z + camera.cx,
                        camera.fy * p.y / p.z + camera.cy,
                        p.z,
                    )
                })
            })
            .collect();
        for tri in &item.mesh.triangles {
            let [a, b, c] = tri.map(|i| projected[i as usize]);
            let (Some(a), Some(b), Some(c)) = (a, b, c) else {
                continue;
            };
            let [wa, wb, wc] = tri.map(|i| item.mesh.vertices[i as usize]);
            let mut normal = (wb - wa).cross(&(wc - wa));
            if normal.norm() < 1e-15 {
                continue;
            }
            normal.normalize_mut();
            if normal.dot(&(centre - wa)) < 0.0 {
                normal = -normal; // double-sided: face the camera
            }
            let area = (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0);
            if area.abs() < 1e-12 {
                continue;
            }
            let min_u = a.0.min(b.0).min(c.0).ceil().max(0.0) as usize;
            let max_u = a.0.max(b.0).max(c.0).floor().min((w - 1) as f64);
            let min_v = a.1.min(b.1).min(c.1).ceil().max(0.0) as usize;
            let max_v = a.1.max(b.1).max(c.1).floor().min((h - 1) as f64);
            if max_u < 0.0 || max_v < 0.0 {
                continue;
            }
            for v in min_v..=max_v as usize {
                let py = v as f64;
                for u in min_u..=max_u as usize {
                    let px = u as f64;
                    let l0 = ((b.0 - px) * (c.1 - py) - (b.1 - py) * (c.0 - px)) / area;
                    let l1 = ((c.0 - px) * (a.1 - py) - (c.1 - py) * (a.0 - px)) / area;
                    let l2 = 1.0 - l0 - l1;
                    if l0 < 0.0 || l1 < 0.0 || l2 < 0.0 {
                        continue;
                    }
                    // Perspective-correct depth: 1/z interpolates linearly in the image.
                    let z = 1.0 / (l0 / a.2 + l1 / b.2 + l2 / c.2);
                    let k = v * w + u;
                    if z < depth[k] {
                        depth[k] = z;
                        item_at[k] = index as u16;
                        normal_at[k] = normal;
                    }
                }
            }
        }
    }

    let mut rng = ChaCha8Rng::seed_from_u64(lighting.noise_seed);
    let mut rgb = Vec::with_capacity(w * h * 3);
    let rt = camera.world_from_camera_rotation();
    for v in 0..h {
        for u in 0..w {
            let k = v * w + u;
            let mut colour = if item_at[k] == BACKGROUND {
                // A wall that darkens towards the top.
                let f = v as f32 / h as f32;
                [0.55 + 0.2 * f, 0.58 + 0.2 * f, 0.62 + 0.18 * f]
            } else {
                let item = &items[item_at[k] as usize];
                let n = camera
                    .normalised_from_pixel(nalgebra::Point2::new(u as f64, v as f64))
                    .unwrap_or_default();
                let world = centre + rt * Vector3::new(n.x, n.y, 1.0) * depth[k];
                let base = match item.material {
                    Material::Solid(c) => c,
                    Material::Wood(c) => wood(&world, c),
                };
                let normal = normal_at[k];
                let lambert = normal.dot(&lighting.towards_light).max(0.0) as f32;
                let lit = lambert > 0.0 && {
                    let origin = world + normal * 1e-4;
                    !items.iter().enumerate().any(|(j, other)| {
                        j != item_at[k] as usize
                            && other
                                .occluder
                                .is_some_and(|o| o.blocks(&origin, &lighting.towards_light))
                    })
                };
                let shade = lighting.ambient + if lit { lighting.diffuse * lambert } else { 0.0 };
                base.map(|c| c * shade)
            };
            if lighting.noise > 0.0 {
                for c in &mut colour {
                    let g: f32 = rng.random_range(-1.0f32..1.0) + rng.random_range(-1.0f32..1.0);
                    *c += g * lighting.noise;
                }
            }
            rgb.extend(colour.map(|c| (c.clamp(0.0, 1.0) * 255.0).round() as u8));
        }
    }
    Frame {
        width: camera.width,
        height: camera.height,
        rgb,
        item_at,
    }
}

/// Wood grain: rings around an axis along y, with a little fine noise.
fn wood(p: &Point3<f64>, base: [f32; 3]) -> [f32; 3] {
    let x = p.x * 14.0 + 0.5 * (p.y * 2.3).sin() + 0.3 * (p.y * 11.0 + p.x * 3.0).sin();
    let ring = ((x * std::f64::consts::TAU).sin() * 0.5 + 0.5).powf(3.0) as f32;
    let fine = (hash(p.x * 400.0, p.y * 40.0) - 0.5) * 0.06;
    let f = 1.0 - 0.12 * ring + fine;
    base.map(|c| c * f)
}

fn hash(x: f64, y: f64) -> f32 {
    let n =
        (x.floor() as i64).wrapping_mul(73_856_093) ^ (y.floor() as i64).wrapping_mul(19_349_663);
    let n = (n ^ (n >> 13)).wrapping_mul(1_274_126_177);
    ((n >> 8) & 0xffff) as f32 / 65_535.0
}

/// PNG bytes of a frame.
pub fn encode_png(frame: &Frame) -> Vec<u8> {
    let mut out = Vec::new();
    let encoder = image::codecs::png::PngEncoder::new(&mut out);
    use image::ImageEncoder;
    // Encoding an in-memory RGB buffer of the right size cannot fail.
    encoder
        .write_image(
            &frame.rgb,
            frame.width,
            frame.height,
            image::ExtendedColorType::Rgb8,
        )
        .expect("in-memory PNG encoding");
    out
}
