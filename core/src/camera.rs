//! Calibrated pinhole cameras with optional OpenCV (Brown–Conrady) distortion.
//!
//! The calibration JSON of DESIGN §3 is parsed into [`CameraCalibration`] and turned into a
//! validated [`Camera`] once, at the boundary. Inside, every camera uses the `opencv` axes
//! (x right, y down, z forward); an `opengl` calibration (x right, y up, looking down −z) is
//! converted on the way in. Pixels follow OpenCV too: the centre of the top-left pixel is (0, 0).

use nalgebra::{
    Matrix2, Matrix2x3, Matrix3, Matrix4, Point2, Point3, Rotation3, Unit, Vector2, Vector3,
};
use serde::{Deserialize, Serialize};

/// Tolerance for `RᵀR = I` and `det R = +1` of a calibration's rotation.
pub const ROTATION_TOLERANCE: f64 = 1e-6;

/// How far outside the image the principal point may lie, as a fraction of the image size.
const PRINCIPAL_POINT_MARGIN: f64 = 0.5;

/// Points closer than this to the camera plane (metres along the optical axis) do not project.
pub const MIN_DEPTH: f64 = 1e-9;

/// Whether a camera-frame depth is in front of the camera (false for NaN).
pub fn in_front(z: f64) -> bool {
    z > MIN_DEPTH
}

/// The camera axes a calibration's `world_from_camera` is written in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Convention {
    /// x right, y down, z forward (OpenCV, ROS optical frames).
    #[default]
    Opencv,
    /// x right, y up, looking down −z (OpenGL, MuJoCo, Blender, three.js).
    Opengl,
}

/// A camera calibration exactly as it travels in JSON (DESIGN §3). Not yet checked: turn it into
/// a [`Camera`] with [`Camera::from_calibration`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraCalibration {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// OpenCV distortion coefficients `[k1, k2, p1, p2]` or `[k1, k2, p1, p2, k3]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distortion: Option<Vec<f64>>,
    /// 4×4 row-major rigid transform: `point_in_world = world_from_camera · point_in_camera`.
    pub world_from_camera: [[f64; 4]; 4],
    #[serde(default)]
    pub convention: Convention,
}

/// Why a calibration cannot be right. Each message names the field and the offending value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    #[error("`{field}` must be a finite number, got {value}")]
    NotFinite { field: &'static str, value: f64 },
    #[error("image size must be positive, got width {width} × height {height}")]
    EmptyImage { width: u32, height: u32 },
    #[error("focal length `{field}` must be positive, got {value}")]
    NonPositiveFocal { field: &'static str, value: f64 },
    #[error(
        "principal point `{field}` = {value} lies far outside the image (allowed {min} to {max})"
    )]
    PrincipalPointOutside {
        field: &'static str,
        value: f64,
        min: f64,
        max: f64,
    },
    #[error(
        "focal lengths fx = {fx} and fy = {fy} are not those of a camera: each must lie between \
         {min:.1} and {max:.0} px for a {width} px wide image (a field of view from 0.6° to 170°), \
         and fx/fy between 1/4 and 4"
    )]
    ImplausibleFocal {
        fx: f64,
        fy: f64,
        min: f64,
        max: f64,
        width: u32,
    },
    #[error("`distortion` needs 4 or 5 coefficients [k1, k2, p1, p2, k3?], got {0}")]
    DistortionLength(usize),
    #[error(
        "`distortion` is too strong to invert: the pixel at image corner ({u}, {v}) does not \
         come back after undistortion"
    )]
    DistortionNotInvertible { u: f64, v: f64 },
    #[error("`world_from_camera` last row must be [0, 0, 0, 1], got {0:?}")]
    NotRigidLastRow([f64; 4]),
    #[error(
        "`world_from_camera` rotation is not orthonormal: max |RᵀR − I| = {deviation:.3e} \
         (tolerance {ROTATION_TOLERANCE:.0e})"
    )]
    NotOrthonormal { deviation: f64 },
    #[error(
        "`world_from_camera` rotation has determinant {determinant:.9}, expected +1 (a reflection \
         or a singular matrix)"
    )]
    BadDeterminant { determinant: f64 },
}

/// Distortion coefficients in OpenCV's order.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Distortion {
    pub k1: f64,
    pub k2: f64,
    pub p1: f64,
    pub p2: f64,
    pub k3: f64,
}

impl Distortion {
    fn is_zero(&self) -> bool {
        self.k1 == 0.0 && self.k2 == 0.0 && self.p1 == 0.0 && self.p2 == 0.0 && self.k3 == 0.0
    }

    /// Maps undistorted normalised coordinates to distorted ones.
    pub fn distort(&self, n: Vector2<f64>) -> Vector2<f64> {
        let (x, y) = (n.x, n.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        Vector2::new(
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// ∂distort/∂n at `n`.
    pub fn jacobian(&self, n: Vector2<f64>) -> Matrix2<f64> {
        let (x, y) = (n.x, n.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        // d(radial)/d(r2)
        let dradial = self.k1 + r2 * (2.0 * self.k2 + 3.0 * r2 * self.k3);
        let dxx = radial + x * dradial * 2.0 * x + 2.0 * self.p1 * y + self.p2 * 6.0 * x;
        let dxy = x * dradial * 2.0 * y + 2.0 * self.p1 * x + self.p2 * 2.0 * y;
        let dyx = y * dradial * 2.0 * x + self.p1 * 2.0 * x + 2.0 * self.p2 * y;
        let dyy = radial + y * dradial * 2.0 * y + self.p1 * 6.0 * y + 2.0 * self.p2 * x;
        Matrix2::new(dxx, dxy, dyx, dyy)
    }

    /// Whether the model is one-to-one on the way from the image centre to the distorted point
    /// `d`: it must have an inverse there, and the Jacobian must stay orientation-preserving along
    /// the ray to it (otherwise the image folds over and pixels have two preimages).
    pub fn is_invertible_towards(&self, d: Vector2<f64>) -> bool {
        let Some(n) = self.undistort(d) else {
            return false;
        };
        (1..=64).all(|k| self.jacobian(n * (f64::from(k) / 64.0)).determinant() > 0.0)
            && (self.distort(n) - d).norm() <= 1e-9
    }

    /// Inverts [`Distortion::distort`] by Newton's method. Returns `None` when it does not
    /// converge (the model folds over itself there).
    pub fn undistort(&self, d: Vector2<f64>) -> Option<Vector2<f64>> {
        let mut n = d;
        for _ in 0..50 {
            let residual = self.distort(n) - d;
            if residual.norm() < 1e-15 * (1.0 + d.norm()) {
                return Some(n);
            }
            let step = self.jacobian(n).try_inverse()? * residual;
            n -= step;
            if !n.x.is_finite() || !n.y.is_finite() {
                return None;
            }
        }
        ((self.distort(n) - d).norm() < 1e-10 * (1.0 + d.norm())).then_some(n)
    }
}

/// A ray in the world frame: `origin + s · direction`, s ≥ 0, `direction` of unit length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ray {
    pub origin: Point3<f64>,
    pub direction: Unit<Vector3<f64>>,
}

impl Ray {
    pub fn at(&self, s: f64) -> Point3<f64> {
        self.origin + self.direction.into_inner() * s
    }

    /// Where the ray, ahead of its origin, crosses height `z` — when it is steep enough to
    /// cross it well: its direction's vertical component above `min_slope` (a grazing ray
    /// meets a level anywhere along a long stretch).
    pub fn at_height(&self, z: f64, min_slope: f64) -> Option<Point3<f64>> {
        let dz = self.direction.z;
        let s = (z - self.origin.z) / dz;
        (dz.abs() > min_slope && s > 0.0).then(|| self.at(s))
    }

    /// How far along this ray and along `other` (s, t) the two come closest to each other;
    /// `None` when they are parallel or nearly so. Either may be negative: the closest points
    /// may lie behind an origin.
    pub fn closest_approach(&self, other: &Ray) -> Option<(f64, f64)> {
        let (da, db) = (self.direction.into_inner(), other.direction.into_inner());
        let w = self.origin - other.origin;
        let (b, d, e) = (da.dot(&db), da.dot(&w), db.dot(&w));
        let denominator = 1.0 - b * b;
        (denominator >= 1e-9).then(|| ((b * e - d) / denominator, (e - b * d) / denominator))
    }
}

/// A validated camera, always in the `opencv` convention internally.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    distortion: Option<Distortion>,
    camera_from_world_rotation: Matrix3<f64>,
    /// Camera centre in the world frame.
    centre: Point3<f64>,
}

/// The rotation that takes OpenGL camera axes to OpenCV camera axes (and back: it is its own inverse).
fn flip_yz() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0))
}

impl Camera {
    /// Checks a calibration and converts it to the internal `opencv` convention.
    pub fn from_calibration(c: &CameraCalibration) -> Result<Self, CalibrationError> {
        for (field, value) in [("fx", c.fx), ("fy", c.fy), ("cx", c.cx), ("cy", c.cy)] {
            if !value.is_finite() {
                return Err(CalibrationError::NotFinite { field, value });
            }
        }
        if c.width == 0 || c.height == 0 {
            return Err(CalibrationError::EmptyImage {
                width: c.width,
                height: c.height,
            });
        }
        for (field, value) in [("fx", c.fx), ("fy", c.fy)] {
            if value <= 0.0 {
                return Err(CalibrationError::NonPositiveFocal { field, value });
            }
        }
        // A focal length outside these bounds is a unit or typing error (metres for pixels,
        // 1e300), never a lens: its rays are all parallel or all spread flat.
        let long_side = f64::from(c.width.max(c.height));
        let (min_focal, max_focal) = (
            long_side / (2.0 * 85f64.to_radians().tan()),
            100.0 * long_side,
        );
        let aspect = c.fx / c.fy;
        if [c.fx, c.fy]
            .iter()
            .any(|f| !(min_focal..=max_focal).contains(f))
            || !(0.25..=4.0).contains(&aspect)
        {
            return Err(CalibrationError::ImplausibleFocal {
                fx: c.fx,
                fy: c.fy,
                min: min_focal,
                max: max_focal,
                width: c.width.max(c.height),
            });
        }
        for (field, value, size) in [("cx", c.cx, c.width), ("cy", c.cy, c.height)] {
            let size = f64::from(size);
            let (min, max) = (
                -PRINCIPAL_POINT_MARGIN * size,
                (1.0 + PRINCIPAL_POINT_MARGIN) * size,
            );
            if value < min || value > max {
                return Err(CalibrationError::PrincipalPointOutside {
                    field,
                    value,
                    min,
                    max,
                });
            }
        }
        let distortion = match &c.distortion {
            None => None,
            Some(k) => {
                if k.len() != 4 && k.len() != 5 {
                    return Err(CalibrationError::DistortionLength(k.len()));
                }
                if let Some(&value) = k.iter().find(|v| !v.is_finite()) {
                    return Err(CalibrationError::NotFinite {
                        field: "distortion",
                        value,
                    });
                }
                let d = Distortion {
                    k1: k[0],
                    k2: k[1],
                    p1: k[2],
                    p2: k[3],
                    k3: k.get(4).copied().unwrap_or(0.0),
                };
                (!d.is_zero()).then_some(d)
            }
        };
        let m = Matrix4::from_fn(|r, col| c.world_from_camera[r][col]);
        if let Some(&value) = m.iter().find(|v| !v.is_finite()) {
            return Err(CalibrationError::NotFinite {
                field: "world_from_camera",
                value,
            });
        }
        let last = c.world_from_camera[3];
        if (last[0].abs() + last[1].abs() + last[2].abs() + (last[3] - 1.0).abs()) > 1e-9 {
            return Err(CalibrationError::NotRigidLastRow(last));
        }
        let mut world_from_camera_rotation: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
        let deviation = (world_from_camera_rotation.transpose() * world_from_camera_rotation
            - Matrix3::identity())
        .abs()
        .max();
        let determinant = world_from_camera_rotation.determinant();
        if determinant.abs() < 0.5 || (determinant < 0.0 && deviation <= ROTATION_TOLERANCE) {
            return Err(CalibrationError::BadDeterminant { determinant });
        }
        if deviation > ROTATION_TOLERANCE {
            return Err(CalibrationError::NotOrthonormal { deviation });
        }
        if (determinant - 1.0).abs() > ROTATION_TOLERANCE {
            return Err(CalibrationError::BadDeterminant { determinant });
        }
        if c.convention == Convention::Opengl {
            // camera_gl_from_camera_cv = diag(1, −1, −1), so world_from_cv = world_from_gl · flip.
            world_from_camera_rotation *= flip_yz();
        }
        let camera = Camera {
            width: c.width,
            height: c.height,
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
            distortion,
            camera_from_world_rotation: world_from_camera_rotation.transpose(),
            centre: Point3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
        };
        if let Some(d) = &camera.distortion {
            let (w, h) = (f64::from(c.width) - 1.0, f64::from(c.height) - 1.0);
            for (u, v) in [(0.0, 0.0), (w, 0.0), (0.0, h), (w, h)] {
                let distorted = camera.normalised_distorted(Point2::new(u, v));
                if !d.is_invertible_towards(distorted) {
                    return Err(CalibrationError::DistortionNotInvertible { u, v });
                }
            }
        }
        Ok(camera)
    }

    /// The calibration JSON for this camera in the requested convention.
    pub fn to_calibration(&self, convention: Convention) -> CameraCalibration {
        let mut rotation = self.world_from_camera_rotation();
        if convention == Convention::Opengl {
            rotation *= flip_yz();
        }
        let mut world_from_camera = [[0.0; 4]; 4];
        for (r, row) in world_from_camera.iter_mut().enumerate().take(3) {
            for (col, value) in row.iter_mut().enumerate().take(3) {
                *value = rotation[(r, col)];
            }
            row[3] = self.centre[r];
        }
        world_from_camera[3][3] = 1.0;
        CameraCalibration {
            width: self.width,
            height: self.height,
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
            distortion: self.distortion.map(|d| vec![d.k1, d.k2, d.p1, d.p2, d.k3]),
            world_from_camera,
            convention,
        }
    }

    pub fn distortion(&self) -> Option<&Distortion> {
        self.distortion.as_ref()
    }

    /// Camera centre in the world frame.
    pub fn centre(&self) -> Point3<f64> {
        self.centre
    }

    pub fn camera_from_world_rotation(&self) -> &Matrix3<f64> {
        &self.camera_from_world_rotation
    }

    pub fn world_from_camera_rotation(&self) -> Matrix3<f64> {
        self.camera_from_world_rotation.transpose()
    }

    /// Unit vector of the optical axis (+z of the camera) in the world frame.
    pub fn optical_axis(&self) -> Vector3<f64> {
        self.camera_from_world_rotation.row(2).transpose()
    }

    pub fn point_in_camera(&self, point_in_world: &Point3<f64>) -> Vector3<f64> {
        self.camera_from_world_rotation * (point_in_world - self.centre)
    }

    /// 3×4 projection matrix `K [R | −R c]` of the undistorted pinhole part.
    pub fn projection_matrix(&self) -> nalgebra::Matrix3x4<f64> {
        let k = Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0);
        let r = self.camera_from_world_rotation;
        let t = -(r * self.centre.coords);
        let mut rt = nalgebra::Matrix3x4::zeros();
        rt.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
        rt.set_column(3, &t);
        k * rt
    }

    /// Projects a world point to pixels; `None` when it is behind (or on) the camera plane.
    pub fn project(&self, point_in_world: &Point3<f64>) -> Option<Point2<f64>> {
        let p = self.point_in_camera(point_in_world);
        if !in_front(p.z) {
            return None;
        }
        Some(self.pixel_from_normalised(Vector2::new(p.x / p.z, p.y / p.z)))
    }

    /// Projects and returns ∂pixel/∂point_in_world (2×3) as well.
    pub fn project_with_jacobian(
        &self,
        point_in_world: &Point3<f64>,
    ) -> Option<(Point2<f64>, Matrix2x3<f64>)> {
        let p = self.point_in_camera(point_in_world);
        if !in_front(p.z) {
            return None;
        }
        let inv_z = 1.0 / p.z;
        let n = Vector2::new(p.x * inv_z, p.y * inv_z);
        // ∂n/∂p
        let dn_dp = Matrix2x3::new(inv_z, 0.0, -n.x * inv_z, 0.0, inv_z, -n.y * inv_z);
        let dd_dn = match &self.distortion {
            Some(d) => d.jacobian(n),
            None => Matrix2::identity(),
        };
        let k = Matrix2::new(self.fx, 0.0, 0.0, self.fy);
        let jacobian = k * dd_dn * dn_dp * self.camera_from_world_rotation;
        Some((self.pixel_from_normalised(n), jacobian))
    }

    /// Undistorted normalised image coordinates → pixel.
    pub fn pixel_from_normalised(&self, n: Vector2<f64>) -> Point2<f64> {
        let d = match &self.distortion {
            Some(d) => d.distort(n),
            None => n,
        };
        Point2::new(self.fx * d.x + self.cx, self.fy * d.y + self.cy)
    }

    fn normalised_distorted(&self, pixel: Point2<f64>) -> Vector2<f64> {
        Vector2::new((pixel.x - self.cx) / self.fx, (pixel.y - self.cy) / self.fy)
    }

    /// Pixel → undistorted normalised image coordinates (x/z, y/z in the camera frame).
    /// `None` only when the distortion model cannot be inverted at that pixel.
    pub fn normalised_from_pixel(&self, pixel: Point2<f64>) -> Option<Vector2<f64>> {
        let d = self.normalised_distorted(pixel);
        match &self.distortion {
            Some(dist) => dist.undistort(d),
            None => Some(d),
        }
    }

    /// ∂normalised/∂pixel at a pixel: maps pixel covariances into normalised coordinates.
    pub fn normalised_from_pixel_jacobian(&self, normalised: Vector2<f64>) -> Matrix2<f64> {
        let k_inv = Matrix2::new(1.0 / self.fx, 0.0, 0.0, 1.0 / self.fy);
        match &self.distortion {
            Some(d) => {
                d.jacobian(normalised)
                    .try_inverse()
                    .unwrap_or(Matrix2::zeros())
                    * k_inv
            }
            None => k_inv,
        }
    }

    /// The ray through a pixel, in the world frame.
    pub fn unproject(&self, pixel: Point2<f64>) -> Option<Ray> {
        let n = self.normalised_from_pixel(pixel)?;
        let direction_in_camera = Vector3::new(n.x, n.y, 1.0);
        let direction =
            Unit::new_normalize(self.world_from_camera_rotation() * direction_in_camera);
        Some(Ray {
            origin: self.centre,
            direction,
        })
    }

    /// Whether a pixel lies inside the image, with `margin` pixels of slack on every side.
    pub fn contains(&self, pixel: Point2<f64>, margin: f64) -> bool {
        pixel.x >= -0.5 - margin
            && pixel.y >= -0.5 - margin
            && pixel.x <= f64::from(self.width) - 0.5 + margin
            && pixel.y <= f64::from(self.height) - 0.5 + margin
    }

    /// Builds a camera at `centre` looking at `target`, with world `up` appearing up in the image.
    /// Used by the scene generator and tests.
    pub fn look_at(
        width: u32,
        height: u32,
        focal: f64,
        centre: Point3<f64>,
        target: Point3<f64>,
        up: Vector3<f64>,
    ) -> Option<Camera> {
        let z = (target - centre).try_normalize(1e-12)?;
        let x = z.cross(&up).try_normalize(1e-12)?; // right; image y (down) = z × x
        let y = z.cross(&x);
        let world_from_camera_rotation = Matrix3::from_columns(&[x, y, z]);
        let rotation = Rotation3::from_matrix_unchecked(world_from_camera_rotation);
        Some(Camera {
            width,
            height,
            fx: focal,
            fy: focal,
            cx: (f64::from(width) - 1.0) / 2.0,
            cy: (f64::from(height) - 1.0) / 2.0,
            distortion: None,
            camera_from_world_rotation: rotation.matrix().transpose(),
            centre,
        })
    }

    /// The same camera with distortion coefficients `[k1, k2, p1, p2, k3]` (tests, generator).
    pub fn with_distortion(mut self, k: [f64; 5]) -> Camera {
        let d = Distortion {
            k1: k[0],
            k2: k[1],
            p1: k[2],
            p2: k[3],
            k3: k[4],
        };
        self.distortion = (!d.is_zero()).then_some(d);
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A ray from 1 m up, 45° down along +x, meets the table (z = 0) 1 m ahead; looking up, it
    /// never does; grazing, it is not trusted to.
    #[test]
    fn a_ray_meets_a_level_ahead_of_it_only_when_steep_enough() {
        let down = Ray {
            origin: Point3::new(0.0, 0.0, 1.0),
            direction: Unit::new_normalize(Vector3::new(1.0, 0.0, -1.0)),
        };
        let p = down.at_height(0.0, 0.15).expect("meets the table");
        assert!((p - Point3::new(1.0, 0.0, 0.0)).norm() < 1e-12, "{p}");
        let up = Ray {
            direction: Unit::new_normalize(Vector3::new(1.0, 0.0, 1.0)),
            ..down
        };
        assert!(up.at_height(0.0, 0.15).is_none());
        let grazing = Ray {
            direction: Unit::new_normalize(Vector3::new(1.0, 0.0, -0.1)),
            ..down
        };
        assert!(grazing.at_height(0.0, 0.15).is_none());
    }

    /// A ray along +x from the origin and one along +y from (2, −3, 1) pass closest at (2, 0, 0)
    /// and (2, 0, 1): 2 m along the first, 3 m along the second. Parallel rays have no closest
    /// approach.
    #[test]
    fn two_skew_rays_come_closest_where_the_common_perpendicular_meets_them() {
        let a = Ray {
            origin: Point3::origin(),
            direction: Vector3::x_axis(),
        };
        let b = Ray {
            origin: Point3::new(2.0, -3.0, 1.0),
            direction: Vector3::y_axis(),
        };
        let (s, t) = a.closest_approach(&b).expect("not parallel");
        assert!(
            (s - 2.0).abs() < 1e-12 && (t - 3.0).abs() < 1e-12,
            "{s} {t}"
        );
        assert!((a.at(s) - Point3::new(2.0, 0.0, 0.0)).norm() < 1e-12);
        assert!((b.at(t) - Point3::new(2.0, 0.0, 1.0)).norm() < 1e-12);
        let beside = Ray {
            origin: Point3::new(0.0, 1.0, 0.0),
            ..a
        };
        assert!(a.closest_approach(&beside).is_none());
    }
}
