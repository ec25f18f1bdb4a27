//! Geometry of the small 3D views (plan review, scene overview), free of browser APIs: an orbit
//! camera looking at a target in the world frame (z up), its perspective projection to canvas
//! pixels, the projected 2σ ellipse of a waypoint's covariance, camera frusta from core's
//! [`Camera`], and orientation triads from quaternions. The web layer draws what these return.

use crossinstruct_core::camera::Camera;
use nalgebra::{Matrix2, Matrix3, Point2, Point3, Quaternion, UnitQuaternion, Vector3};

/// A camera orbiting `target`: `yaw` around world z, `pitch` above the xy plane, `distance` away.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Orbit {
    pub target: [f64; 3],
    pub yaw: f64,
    pub pitch: f64,
    pub distance: f64,
    /// Vertical field of view, radians.
    pub fov: f64,
}

impl Default for Orbit {
    fn default() -> Orbit {
        Orbit {
            target: [0.0, 0.0, 0.0],
            yaw: -0.9,
            pitch: 0.6,
            distance: 2.5,
            fov: 0.8,
        }
    }
}

/// A point projected to the canvas: pixel position and depth (metres along the view axis).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projected {
    pub x: f64,
    pub y: f64,
    pub depth: f64,
}

impl Orbit {
    /// Frames a set of world points: target at their bounding-box centre, distance so the box
    /// fits the field of view.
    pub fn framing(points: &[[f64; 3]]) -> Orbit {
        let mut o = Orbit::default();
        if points.is_empty() {
            return o;
        }
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in points.iter().filter(|p| p.iter().all(|c| c.is_finite())) {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        if !lo[0].is_finite() {
            return o;
        }
        o.target = [0, 1, 2].map(|a| 0.5 * (lo[a] + hi[a]));
        let radius = (0..3)
            .map(|a| (hi[a] - lo[a]).powi(2))
            .sum::<f64>()
            .sqrt()
            .max(0.05)
            / 2.0;
        o.distance = (radius / (o.fov / 2.0).sin()).clamp(0.1, 100.0);
        o
    }

    pub fn eye(&self) -> Vector3<f64> {
        let (cp, sp) = (self.pitch.cos(), self.pitch.sin());
        let (cy, sy) = (self.yaw.cos(), self.yaw.sin());
        Vector3::from(self.target) + self.distance * Vector3::new(cp * cy, cp * sy, sp)
    }

    /// Rows: the view's right, up and forward axes in the world frame.
    fn basis(&self) -> Matrix3<f64> {
        let forward = (Vector3::from(self.target) - self.eye()).normalize();
        let world_up = Vector3::z();
        let mut right = forward.cross(&world_up);
        if right.norm() < 1e-9 {
            right = Vector3::x();
        }
        let right = right.normalize();
        let up = right.cross(&forward);
        Matrix3::from_rows(&[right.transpose(), up.transpose(), forward.transpose()])
    }

    fn focal(&self, height: f64) -> f64 {
        height / 2.0 / (self.fov / 2.0).tan()
    }

    /// Projects a world point to a `width × height` canvas; `None` behind the eye.
    pub fn project(&self, p: [f64; 3], width: f64, height: f64) -> Option<Projected> {
        let v = self.basis() * (Vector3::from(p) - self.eye());
        if v.z <= 1e-6 {
            return None;
        }
        let f = self.focal(height);
        Some(Projected {
            x: width / 2.0 + f * v.x / v.z,
            y: height / 2.0 - f * v.y / v.z,
            depth: v.z,
        })
    }

    /// The canvas ellipse of the `sigmas`-σ region of N(mean, cov), by first-order propagation
    /// of the covariance through the projection: `(centre, semi-axes (a ≥ b), angle of a)`.
    pub fn ellipse(
        &self,
        mean: [f64; 3],
        cov: [[f64; 3]; 3],
        sigmas: f64,
        width: f64,
        height: f64,
    ) -> Option<ProjectedEllipse> {
        let r = self.basis();
        let v = r * (Vector3::from(mean) - self.eye());
        if v.z <= 1e-6 {
            return None;
        }
        let f = self.focal(height);
        // d(x, y)/d(view point), then through the rotation to world coordinates.
        let jv = nalgebra::Matrix2x3::new(
            f / v.z,
            0.0,
            -f * v.x / (v.z * v.z),
            0.0,
            -f / v.z,
            f * v.y / (v.z * v.z),
        );
        let j = jv * r;
        let c = Matrix3::from_row_slice(&cov.concat());
        let s: Matrix2<f64> = j * c * j.transpose();
        let (a, b, angle) = ellipse_axes(s)?;
        Some(ProjectedEllipse {
            centre: [width / 2.0 + f * v.x / v.z, height / 2.0 - f * v.y / v.z],
            semi_major: sigmas * a,
            semi_minor: sigmas * b,
            angle,
        })
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProjectedEllipse {
    pub centre: [f64; 2],
    pub semi_major: f64,
    pub semi_minor: f64,
    /// Angle of the major axis from the canvas x axis, radians.
    pub angle: f64,
}

/// Standard deviations along the principal axes of a 2×2 covariance, and the major axis angle.
pub fn ellipse_axes(s: Matrix2<f64>) -> Option<(f64, f64, f64)> {
    let (a, b, c) = (s[(0, 0)], s[(0, 1)], s[(1, 1)]);
    if ![a, b, c].iter().all(|x| x.is_finite()) {
        return None;
    }
    let mean = 0.5 * (a + c);
    let diff = (0.25 * (a - c).powi(2) + b * b).sqrt();
    let l1 = (mean + diff).max(0.0);
    let l2 = (mean - diff).max(0.0);
    let angle = 0.5 * (2.0 * b).atan2(a - c);
    Some((l1.sqrt(), l2.sqrt(), angle))
}

/// A camera's frustum in the world frame: its centre and the four image corners at `depth`
/// metres along the optical axis (top-left, top-right, bottom-right, bottom-left).
pub fn frustum(camera: &Camera, width: f64, height: f64, depth: f64) -> Option<Frustum> {
    let corners = [
        [0.0, 0.0],
        [width - 1.0, 0.0],
        [width - 1.0, height - 1.0],
        [0.0, height - 1.0],
    ];
    let centre = camera.centre();
    let axis = camera.optical_axis();
    let mut out = [[0.0; 3]; 4];
    for (slot, c) in out.iter_mut().zip(corners) {
        let ray = camera.unproject(Point2::new(c[0], c[1]))?;
        // Scale along the ray so the corner lies `depth` in front along the optical axis.
        let along = ray.direction.dot(&axis);
        if along <= 1e-9 {
            return None;
        }
        let p: Point3<f64> = ray.at(depth / along);
        *slot = [p.x, p.y, p.z];
    }
    Some(Frustum {
        centre: [centre.x, centre.y, centre.z],
        corners: out,
    })
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frustum {
    pub centre: [f64; 3],
    pub corners: [[f64; 3]; 4],
}

/// The tips of an orientation triad: the body x, y and z axes of `q = [x, y, z, w]`, scaled by
/// `length`, placed at `origin`.
pub fn triad(origin: [f64; 3], q: [f64; 4], length: f64) -> Option<[[f64; 3]; 3]> {
    let quat = Quaternion::new(q[3], q[0], q[1], q[2]);
    // NaN components fail this test too.
    if quat.norm().is_nan() || quat.norm() <= 1e-9 {
        return None;
    }
    let rot = UnitQuaternion::from_quaternion(quat);
    let o = Vector3::from(origin);
    let tip = |axis: Vector3<f64>| {
        let p = o + rot * axis * length;
        [p.x, p.y, p.z]
    };
    Some([tip(Vector3::x()), tip(Vector3::y()), tip(Vector3::z())])
}

/// Steps where the gripper changes state: `(step, closes)`.
pub fn gripper_events(gripper: &[f64]) -> Vec<(usize, bool)> {
    gripper
        .windows(2)
        .enumerate()
        .filter_map(|(i, w)| {
            let (a, b) = (w[0] >= 0.5, w[1] >= 0.5);
            (a != b).then_some((i + 1, b))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crossinstruct_core::camera::{CameraCalibration, Convention};

    #[test]
    fn the_target_projects_to_the_centre_and_up_is_up() {
        let o = Orbit {
            target: [0.5, 0.2, 0.1],
            ..Orbit::default()
        };
        let c = o.project(o.target, 400.0, 300.0).expect("in front");
        assert!((c.x - 200.0).abs() < 1e-9 && (c.y - 150.0).abs() < 1e-9);
        assert!((c.depth - o.distance).abs() < 1e-9);
        let above = o.project([0.5, 0.2, 0.3], 400.0, 300.0).expect("in front");
        assert!(above.y < c.y, "z up is up on the canvas");
        let behind = o.eye() * 2.0 - Vector3::from(o.target);
        assert!(
            o.project([behind.x, behind.y, behind.z], 400.0, 300.0)
                .is_none()
        );
    }

    #[test]
    fn framing_keeps_every_point_on_the_canvas() {
        let pts = [[0.0, 0.4, 0.0], [0.5, 1.0, 0.45], [-0.5, 0.6, 0.2]];
        let o = Orbit::framing(&pts);
        for p in pts {
            let q = o.project(p, 300.0, 300.0).expect("in front");
            assert!(
                (0.0..=300.0).contains(&q.x) && (0.0..=300.0).contains(&q.y),
                "{q:?}"
            );
        }
    }

    #[test]
    fn an_isotropic_covariance_projects_to_a_circle_of_the_right_size() {
        let o = Orbit::default();
        let sigma = 0.01;
        let cov = [
            [sigma * sigma, 0.0, 0.0],
            [0.0, sigma * sigma, 0.0],
            [0.0, 0.0, sigma * sigma],
        ];
        let e = o
            .ellipse(o.target, cov, 2.0, 400.0, 400.0)
            .expect("ellipse");
        let f = 200.0 / (o.fov / 2.0).tan();
        let expected = 2.0 * sigma * f / o.distance;
        assert!(
            (e.semi_major - expected).abs() < 1e-9,
            "{e:?} vs {expected}"
        );
        assert!((e.semi_minor - expected).abs() < 1e-9);
        assert!((e.centre[0] - 200.0).abs() < 1e-9);
    }

    #[test]
    fn ellipse_axes_of_a_rotated_covariance() {
        // Variances 4 and 1 along axes rotated by 30°.
        let t: f64 = 30f64.to_radians();
        let r = Matrix2::new(t.cos(), -t.sin(), t.sin(), t.cos());
        let s = r * Matrix2::new(4.0, 0.0, 0.0, 1.0) * r.transpose();
        let (a, b, angle) = ellipse_axes(s).expect("axes");
        assert!((a - 2.0).abs() < 1e-9 && (b - 1.0).abs() < 1e-9);
        assert!((angle - t).abs() < 1e-9);
    }

    #[test]
    fn frustum_corners_lie_on_the_image_corners_rays() {
        let calibration = CameraCalibration {
            width: 640,
            height: 480,
            fx: 500.0,
            fy: 500.0,
            cx: 319.5,
            cy: 239.5,
            distortion: None,
            world_from_camera: [
                [1.0, 0.0, 0.0, 0.1],
                [0.0, 1.0, 0.0, 0.2],
                [0.0, 0.0, 1.0, 0.3],
                [0.0, 0.0, 0.0, 1.0],
            ],
            convention: Convention::Opencv,
        };
        let cam = Camera::from_calibration(&calibration).expect("camera");
        let f = frustum(&cam, 640.0, 480.0, 0.5).expect("frustum");
        assert_eq!(f.centre, [0.1, 0.2, 0.3]);
        for (c, px) in
            f.corners
                .iter()
                .zip([[0.0, 0.0], [639.0, 0.0], [639.0, 479.0], [0.0, 479.0]])
        {
            assert!((c[2] - 0.8).abs() < 1e-9, "depth along +z");
            let back = cam.project(&Point3::from(*c)).expect("projects");
            assert!((back.x - px[0]).abs() < 1e-6 && (back.y - px[1]).abs() < 1e-6);
        }
    }

    #[test]
    fn triads_and_gripper_events() {
        let t = triad([0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], 0.1).expect("triad");
        assert_eq!(t[0], [0.1, 0.0, 0.0]);
        // 90° about z: body x points along world y.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let t = triad([0.0, 0.0, 0.0], [0.0, 0.0, h, h], 1.0).expect("triad");
        assert!((t[0][1] - 1.0).abs() < 1e-9 && t[0][0].abs() < 1e-9);
        assert!(triad([0.0; 3], [0.0; 4], 1.0).is_none());
        assert_eq!(
            gripper_events(&[0.0, 0.0, 1.0, 1.0, 0.0]),
            vec![(2, true), (4, false)]
        );
    }
}
