//! Multi-view lifting: from one pixel per view (with a Gaussian pixel uncertainty) to a 3D
//! Gaussian in the world frame.
//!
//! Three methods share one interface:
//! - [`LiftMethod::Optimal`]: maximum-likelihood triangulation (linear start, Gauss–Newton on the
//!   covariance-weighted reprojection error) with the first-order covariance `(Σ Jᵀ Σ⁻¹ J)⁻¹`.
//! - [`LiftMethod::Raycast`]: the paper's "multi-view lifting via ray casting": pixels sampled from
//!   each view's Gaussian, depths sampled along each ray, cross-view pairs of 3D samples kept when
//!   within δ of each other, mean and empirical covariance fitted to the kept pairs.
//! - [`LiftMethod::Dlt`]: the textbook linear (DLT) triangulation, as a baseline; its covariance is
//!   the same first-order formula evaluated at the DLT estimate.
//!
//! Every failure is a [`LiftError`] for that point; nothing here returns NaN or panics on input.
//!
//! A point seen by exactly two pinhole views (every step of a two-camera rig) takes a shortcut
//! to the same optimum, in [`pair`]: an optimal two-view start, so one Gauss–Newton pass
//! suffices, run four points at a time by [`Lifter::lift_many`]. A [`Lifter`] keeps per-rig
//! terms (rotation rows, reciprocal focal lengths, essential matrices) between calls.

use nalgebra::{DMatrix, Matrix2, Matrix3, Point2, Point3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::camera::{Camera, in_front};
use lanes::V3;
use pair::{Measured, PairTerms};

mod lanes;
mod pair;
mod raycast;
mod solve;

use raycast::raycast;
use solve::{
    check_in_front, check_ray_angle, covariance_of, dlt, gauss_newton, linear_start,
    normal_equations, reprojection_error,
};

/// Which triangulation to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LiftMethod {
    #[default]
    Optimal,
    Raycast,
    Dlt,
}

/// Sampling parameters of the paper's ray-casting lift.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RaycastOptions {
    /// Pixel samples drawn from each view's Gaussian.
    pub pixel_samples: usize,
    /// Depth samples along each ray, evenly spaced over `depth_range`.
    pub depth_samples: usize,
    /// Depths (metres along each camera's optical axis) searched along each ray.
    pub depth_range: [f64; 2],
    /// Two 3D samples from different views form a kept pair when closer than this (metres).
    pub delta: f64,
    /// Seed of the sampler; each point mixes in its own index.
    pub seed: u64,
}

impl Default for RaycastOptions {
    fn default() -> Self {
        RaycastOptions {
            pixel_samples: 64,
            depth_samples: 256,
            depth_range: [0.2, 2.6],
            delta: 0.01,
            seed: 0,
        }
    }
}

/// Options for every lifting method.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LiftOptions {
    pub method: LiftMethod,
    /// Rays meeting at a smaller angle than this (degrees) are too close to parallel to lift.
    pub min_ray_angle_deg: f64,
    pub raycast: RaycastOptions,
}

impl Default for LiftOptions {
    fn default() -> Self {
        LiftOptions {
            method: LiftMethod::Optimal,
            min_ray_angle_deg: 0.5,
            raycast: RaycastOptions::default(),
        }
    }
}

/// One view's measurement of a point: a pixel and its 2×2 covariance (pixels²).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    pub pixel: Point2<f64>,
    pub cov: Matrix2<f64>,
}

impl Observation {
    pub fn isotropic(pixel: Point2<f64>, sigma: f64) -> Self {
        Observation {
            pixel,
            cov: Matrix2::identity() * (sigma * sigma),
        }
    }
}

/// A lifted point: a Gaussian in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LiftedPoint {
    pub mean: Point3<f64>,
    pub cov: Matrix3<f64>,
    pub views_used: usize,
    /// Root mean square over the views used of the distance between each view's pixel and the
    /// projection of `mean`.
    pub reprojection_error_px: f64,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LiftError {
    #[error(
        "{cameras} cameras but {observations} observations: give one entry (or null) per camera"
    )]
    ViewCountMismatch { cameras: usize, observations: usize },
    #[error("point is seen in {seen} view(s); lifting needs at least 2")]
    TooFewViews { seen: usize },
    #[error("pixel ({u}, {v}) of view {view} lies more than an image size outside the image")]
    PixelOutside { view: usize, u: f64, v: f64 },
    #[error("pixel covariance of view {view} is not positive definite")]
    BadCovariance { view: usize },
    #[error("pixel of view {view} cannot be undistorted (outside the distortion model's range)")]
    Undistortable { view: usize },
    #[error("rays meet at {angle_deg:.3}°, below the {min_deg}° needed to lift (nearly parallel)")]
    NearlyParallel { angle_deg: f64, min_deg: f64 },
    #[error("the lifted point lies behind camera {view}")]
    BehindCamera { view: usize },
    #[error("the geometry is degenerate: {0}")]
    Degenerate(&'static str),
    #[error(
        "ray casting kept {kept} sample pairs within δ = {delta} m; at least 4 are needed \
         (widen delta or depth_range, or add samples)"
    )]
    NoAgreement { kept: usize, delta: f64 },
}

/// What lifting reads of one camera, gathered once per rig so that the per-point work is
/// arithmetic on values at hand (no divisions by the focal length, no bounds recomputed).
#[derive(Clone, Copy)]
struct ViewTerms {
    /// Rows of the `camera_from_world` rotation.
    rows: [Vector3<f64>; 3],
    centre: Point3<f64>,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    inv_fx: f64,
    inv_fy: f64,
    /// Pixels outside `[u_min, u_max] × [v_min, v_max]` (an image size beyond the image) are refused.
    u_min: f64,
    u_max: f64,
    v_min: f64,
    v_max: f64,
    pinhole: bool,
}

impl ViewTerms {
    fn of(camera: &Camera) -> Self {
        let r = camera.camera_from_world_rotation();
        let margin = f64::from(camera.width.max(camera.height));
        ViewTerms {
            rows: [0, 1, 2].map(|i| Vector3::new(r[(i, 0)], r[(i, 1)], r[(i, 2)])),
            centre: camera.centre(),
            fx: camera.fx,
            fy: camera.fy,
            cx: camera.cx,
            cy: camera.cy,
            inv_fx: 1.0 / camera.fx,
            inv_fy: 1.0 / camera.fy,
            u_min: -0.5 - margin,
            u_max: f64::from(camera.width) - 0.5 + margin,
            v_min: -0.5 - margin,
            v_max: f64::from(camera.height) - 0.5 + margin,
            pinhole: camera.distortion().is_none(),
        }
    }
}

/// A measurement prepared for triangulation: undistorted normalised coordinates and the
/// information matrix (inverse covariance) in those coordinates.
#[derive(Clone, Copy)]
struct Prepared<'a> {
    view: usize,
    camera: &'a Camera,
    normalised: Vector2<f64>,
    /// The upper triangle `(w00, w01, w11)` of the symmetric information matrix.
    information: [f64; 3],
    /// Its inverse, the pixel covariance in normalised coordinates, by the same triangle.
    covariance: [f64; 3],
    /// The ray's direction in the world frame (not unit length): `Rᵀ (n, 1)`.
    direction: Vector3<f64>,
}

fn prepare<'a>(
    cameras: &'a [Camera],
    terms: &[ViewTerms],
    observations: &[Option<Observation>],
    out: &mut Vec<Prepared<'a>>,
) -> Result<(), LiftError> {
    if cameras.len() != observations.len() {
        return Err(LiftError::ViewCountMismatch {
            cameras: cameras.len(),
            observations: observations.len(),
        });
    }
    out.clear();
    for (view, ((camera, t), obs)) in cameras.iter().zip(terms).zip(observations).enumerate() {
        let Some(obs) = obs else { continue };
        let (u, v) = (obs.pixel.x, obs.pixel.y);
        if !(u.is_finite() && v.is_finite()) {
            continue;
        }
        if !(u >= t.u_min && u <= t.u_max && v >= t.v_min && v <= t.v_max) {
            return Err(LiftError::PixelOutside { view, u, v });
        }
        let distorted = Vector2::new((u - t.cx) * t.inv_fx, (v - t.cy) * t.inv_fy);
        let normalised = match camera.distortion() {
            None => distorted,
            Some(dist) => dist
                .undistort(distorted)
                .ok_or(LiftError::Undistortable { view })?,
        };
        // Information in pixels, Σ⁻¹, carried into normalised coordinates n = A·pixel as
        // A⁻ᵀ Σ⁻¹ A⁻¹ (A⁻¹ = K·∂distort/∂n).
        let (a, b, d) = (obs.cov[(0, 0)], obs.cov[(0, 1)], obs.cov[(1, 1)]);
        let det = a * d - b * b;
        let positive = a > 0.0 && det > 0.0 && det.is_finite();
        if !positive {
            return Err(LiftError::BadCovariance { view });
        }
        let inv_det = 1.0 / det;
        let (information, covariance) = match camera.distortion() {
            // Kᵀ Σ⁻¹ K and K⁻¹ Σ K⁻ᵀ with K = diag(fx, fy), written out: the common case.
            None => {
                let (fx, fy) = (t.fx, t.fy);
                let (ix, iy) = (t.inv_fx, t.inv_fy);
                (
                    [
                        d * inv_det * fx * fx,
                        -b * inv_det * fx * fy,
                        a * inv_det * fy * fy,
                    ],
                    [a * ix * ix, b * ix * iy, d * iy * iy],
                )
            }
            Some(dist) => {
                let info_px = Matrix2::new(d, -b, -b, a) * inv_det;
                let pixel_from_normalised =
                    Matrix2::new(t.fx, 0.0, 0.0, t.fy) * dist.jacobian(normalised);
                let w = pixel_from_normalised.transpose() * info_px * pixel_from_normalised;
                let c = w.try_inverse().ok_or(LiftError::BadCovariance { view })?;
                (
                    [w[(0, 0)], w[(0, 1)], w[(1, 1)]],
                    [c[(0, 0)], c[(0, 1)], c[(1, 1)]],
                )
            }
        };
        let [r0, r1, r2] = t.rows;
        let direction = r0 * normalised.x + r1 * normalised.y + r2;
        out.push(Prepared {
            view,
            camera,
            normalised,
            information,
            covariance,
            direction,
        });
    }
    if out.len() < 2 {
        return Err(LiftError::TooFewViews { seen: out.len() });
    }
    Ok(())
}

/// Reusable scratch space so that lifting many points allocates nothing per point.
pub struct Lifter<'a> {
    /// The rig of the last call and its terms. The rig is borrowed for `'a`, so while this
    /// lifter lives the same address always holds the same, unmodified cameras.
    rig: Option<&'a [Camera]>,
    terms: Vec<ViewTerms>,
    /// `essentials[a · n + b]`: the essential matrix of cameras a and b of the rig.
    essentials: Vec<Matrix3<f64>>,
    measurements: Vec<Prepared<'a>>,
    /// The last minimum ray angle (degrees) and its cosine.
    min_angle: (f64, f64),
}

impl Default for Lifter<'_> {
    fn default() -> Self {
        Lifter::new()
    }
}

impl<'a> Lifter<'a> {
    pub fn new() -> Self {
        Lifter {
            rig: None,
            terms: Vec::with_capacity(4),
            essentials: Vec::with_capacity(16),
            measurements: Vec::with_capacity(4),
            min_angle: (f64::NAN, f64::NAN),
        }
    }

    /// Lifts one point. `index` only seeds the ray-casting sampler, so that each point of a
    /// trajectory gets its own reproducible samples.
    pub fn lift(
        &mut self,
        cameras: &'a [Camera],
        observations: &[Option<Observation>],
        options: &LiftOptions,
        index: u64,
    ) -> Result<LiftedPoint, LiftError> {
        self.prepare_rig(cameras, options);
        if options.method == LiftMethod::Optimal
            && let Some([(a, obs_a), (b, obs_b)]) = two_pinhole_views(&self.terms, observations)
        {
            let lifted = pair::kernel(
                &self.pair_terms(a, b),
                &Measured::of(obs_a),
                &Measured::of(obs_b),
            );
            if let Some(point) = lifted.point() {
                return Ok(point);
            }
        }
        self.lift_general(cameras, observations, options, index)
    }

    /// Lifts a run of points seen by the same cameras, appending one result per point to `out`
    /// in order: the answers [`Lifter::lift`] gives point by point (bit for bit), computed four
    /// at a time where consecutive points are seen by the same two pinhole cameras. `index` of
    /// point `i` is `first_index + i`.
    pub fn lift_many<O: AsRef<[Option<Observation>]>>(
        &mut self,
        cameras: &'a [Camera],
        points: &[O],
        options: &LiftOptions,
        first_index: u64,
        out: &mut Vec<Result<LiftedPoint, LiftError>>,
    ) {
        self.prepare_rig(cameras, options);
        out.reserve(points.len());
        fn pair_of<'o>(
            terms: &[ViewTerms],
            options: &LiftOptions,
            point: &'o [Option<Observation>],
        ) -> Option<[(usize, &'o Observation); 2]> {
            (options.method == LiftMethod::Optimal)
                .then(|| two_pinhole_views(terms, point))
                .flatten()
        }
        let mut i = 0;
        while i < points.len() {
            let Some([(a, first_a), (b, first_b)]) =
                pair_of(&self.terms, options, points[i].as_ref())
            else {
                out.push(self.lift(cameras, points[i].as_ref(), options, first_index + i as u64));
                i += 1;
                continue;
            };
            // Up to four consecutive points seen by exactly this pair; idle lanes repeat the first.
            let mut lanes_a = [Measured::of(first_a); 4];
            let mut lanes_b = [Measured::of(first_b); 4];
            let mut lanes = 1;
            while lanes < 4 && i + lanes < points.len() {
                match pair_of(&self.terms, options, points[i + lanes].as_ref()) {
                    Some([(a2, obs_a), (b2, obs_b)]) if (a2, b2) == (a, b) => {
                        lanes_a[lanes] = Measured::of(obs_a);
                        lanes_b[lanes] = Measured::of(obs_b);
                        lanes += 1;
                    }
                    _ => break,
                }
            }
            let lifted = pair::kernel4(
                &self.pair_terms(a, b),
                &Measured::gather(lanes_a),
                &Measured::gather(lanes_b),
            );
            for lane in 0..lanes {
                let k = i + lane;
                out.push(match lifted.lane(lane) {
                    Some(point) => Ok(point),
                    None => self.lift_general(
                        cameras,
                        points[k].as_ref(),
                        options,
                        first_index + k as u64,
                    ),
                });
            }
            i += lanes;
        }
    }

    /// Gathers the rig's per-camera terms and pairwise essential matrices when the rig changes,
    /// and the minimum ray angle's cosine when the option changes.
    fn prepare_rig(&mut self, cameras: &'a [Camera], options: &LiftOptions) {
        if !self.rig.is_some_and(|rig| std::ptr::eq(rig, cameras)) {
            self.terms.clear();
            self.terms.extend(cameras.iter().map(ViewTerms::of));
            self.essentials.clear();
            for a in &self.terms {
                for b in &self.terms {
                    self.essentials.push(pair::essential(a, b));
                }
            }
            self.rig = Some(cameras);
        }
        if self.min_angle.0 != options.min_ray_angle_deg {
            self.min_angle = (
                options.min_ray_angle_deg,
                options.min_ray_angle_deg.to_radians().cos(),
            );
        }
    }

    fn pair_terms(&self, a: usize, b: usize) -> PairTerms<'_> {
        PairTerms {
            a: &self.terms[a],
            b: &self.terms[b],
            essential: &self.essentials[a * self.terms.len() + b],
            cos2_min: self.min_angle.1 * self.min_angle.1,
        }
    }

    /// Every method, any number of views: the path for whatever the two-view kernel does not take.
    fn lift_general(
        &mut self,
        cameras: &'a [Camera],
        observations: &[Option<Observation>],
        options: &LiftOptions,
        index: u64,
    ) -> Result<LiftedPoint, LiftError> {
        let terms = &self.terms[..];
        prepare(cameras, terms, observations, &mut self.measurements)?;
        let measurements = &self.measurements[..];
        check_ray_angle(measurements, self.min_angle.0, self.min_angle.1)?;
        let (mean, cov) = match options.method {
            LiftMethod::Optimal => {
                let start = linear_start(terms, &self.essentials, measurements)
                    .ok_or(LiftError::Degenerate("rays do not meet"))?;
                gauss_newton(terms, measurements, start)?
            }
            LiftMethod::Dlt => {
                let x = dlt(measurements)?;
                check_in_front(measurements, &x)?;
                let (h, _, _) = normal_equations(terms, measurements, &x)?;
                (x, covariance_of(h)?)
            }
            LiftMethod::Raycast => raycast(measurements, observations, &options.raycast, index)?,
        };
        // Projecting into every view also refuses a point behind any camera.
        let reprojection_error_px = reprojection_error(terms, measurements, observations, &mean)?;
        Ok(LiftedPoint {
            mean,
            cov,
            views_used: measurements.len(),
            reprojection_error_px,
        })
    }
}

/// The two views of a point seen (with a finite pixel) by exactly two cameras, both without
/// distortion: the case [`pair::lift_pair`] handles.
fn two_pinhole_views<'o>(
    terms: &[ViewTerms],
    observations: &'o [Option<Observation>],
) -> Option<[(usize, &'o Observation); 2]> {
    if terms.len() != observations.len() {
        return None;
    }
    let mut found = [None, None];
    let mut count = 0;
    for (view, obs) in observations.iter().enumerate() {
        let Some(obs) = obs else { continue };
        if !(obs.pixel.x.is_finite() && obs.pixel.y.is_finite()) {
            continue;
        }
        if count == 2 || !terms[view].pinhole {
            return None;
        }
        found[count] = Some((view, obs));
        count += 1;
    }
    Some([found[0]?, found[1]?])
}

/// Lifts one point (see [`Lifter::lift`]).
pub fn lift_point(
    cameras: &[Camera],
    observations: &[Option<Observation>],
    options: &LiftOptions,
) -> Result<LiftedPoint, LiftError> {
    Lifter::new().lift(cameras, observations, options, 0)
}

/// Lifts a whole track: `tracks[t][view]` (see [`Lifter::lift_many`]).
pub fn lift_track(
    cameras: &[Camera],
    tracks: &[Vec<Option<Observation>>],
    options: &LiftOptions,
) -> Vec<Result<LiftedPoint, LiftError>> {
    let mut out = Vec::with_capacity(tracks.len());
    Lifter::new().lift_many(cameras, tracks, options, 0, &mut out);
    out
}

/// The Fisher information `Σ Jᵀ Σ⁻¹ J` (in pixels) of a world point seen by `cameras` with
/// per-view pixel covariances; `None` when the point is behind a camera. Its inverse is the
/// Cramér–Rao bound on the covariance of any unbiased estimate.
pub fn fisher_information(
    cameras: &[Camera],
    point: &Point3<f64>,
    pixel_covs: &[Matrix2<f64>],
) -> Option<Matrix3<f64>> {
    let mut info = Matrix3::zeros();
    for (camera, cov) in cameras.iter().zip(pixel_covs) {
        let (_, j) = camera.project_with_jacobian(point)?;
        info += j.transpose() * cov.try_inverse()? * j;
    }
    Some(info)
}
