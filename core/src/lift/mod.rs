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
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::camera::{Camera, in_front};
use lanes::V3;
use pair::{Measured, PairTerms};

mod lanes;
mod pair;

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

fn check_ray_angle(
    measurements: &[Prepared<'_>],
    min_deg: f64,
    cos_min: f64,
) -> Result<(), LiftError> {
    // The widest pair of rays decides. Squared cosines, (a·b)² < cos²·|a|²|b|², so the common
    // case needs no division, square root or acos.
    let cos2_min = cos_min * cos_min;
    let mut best_cos2: f64 = 1.0;
    for (i, a) in measurements.iter().enumerate() {
        let aa = a.direction.norm_squared();
        for b in &measurements[i + 1..] {
            let ab = a.direction.dot(&b.direction);
            let aabb = aa * b.direction.norm_squared();
            if ab * ab < cos2_min * aabb {
                return Ok(());
            }
            best_cos2 = best_cos2.min(ab * ab / aabb);
        }
    }
    Err(LiftError::NearlyParallel {
        angle_deg: best_cos2.clamp(0.0, 1.0).sqrt().acos().to_degrees(),
        min_deg,
    })
}

/// The midpoint of two rays' closest approach, `None` when they are parallel.
fn closest_approach(
    oa: Vector3<f64>,
    da: Vector3<f64>,
    ob: Vector3<f64>,
    db: Vector3<f64>,
) -> Option<Point3<f64>> {
    let v = |v: Vector3<f64>| V3 {
        x: v.x,
        y: v.y,
        z: v.z,
    };
    let mut ok = true;
    let x = pair::closest_approach(v(oa), v(da), v(ob), v(db), &mut ok);
    ok.then(|| Point3::new(x.x, x.y, x.z))
}

/// Starting point for Gauss–Newton. For two views, the optimal two-view correction of the
/// measurements onto their epipolar constraint, then the point where the corrected rays meet:
/// usually the optimum itself, so one Gauss–Newton pass confirms it and gives the information
/// there. For more views, the linear least-squares point.
fn linear_start(
    terms: &[ViewTerms],
    essentials: &[Matrix3<f64>],
    measurements: &[Prepared<'_>],
) -> Option<Point3<f64>> {
    if let [a, b] = measurements {
        let (ta, tb) = (&terms[a.view], &terms[b.view]);
        let essential = &essentials[a.view * terms.len() + b.view];
        let (oa, ob) = (ta.centre.coords, tb.centre.coords);
        let mut ok = true;
        let [na, nb] = pair::epipolar_correction(
            essential,
            [a.normalised.x, a.normalised.y],
            &a.covariance,
            [b.normalised.x, b.normalised.y],
            &b.covariance,
            &mut ok,
        );
        if ok {
            let (na, nb) = (Vector2::new(na[0], na[1]), Vector2::new(nb[0], nb[1]));
            let direction =
                |t: &ViewTerms, n: Vector2<f64>| t.rows[0] * n.x + t.rows[1] * n.y + t.rows[2];
            if let Some(x) = closest_approach(oa, direction(ta, na), ob, direction(tb, nb)) {
                return Some(x);
            }
        }
        return closest_approach(oa, a.direction, ob, b.direction);
    }
    linear_least_squares(terms, measurements)
}

/// Each view's two equations `(n r₃ − r₁,₂)·(X − c) = 0`, solved in the least-squares sense.
fn linear_least_squares(terms: &[ViewTerms], measurements: &[Prepared<'_>]) -> Option<Point3<f64>> {
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    for m in measurements {
        let t = &terms[m.view];
        let c = t.centre.coords;
        let [r1, r2, r3] = t.rows;
        for a in [m.normalised.x * r3 - r1, m.normalised.y * r3 - r2] {
            ata += a * a.transpose();
            atb += a * a.dot(&c);
        }
    }
    let x = ata.cholesky()?.solve(&atb);
    x.iter().all(|v| v.is_finite()).then(|| Point3::from(x))
}

/// Normal equations `H = Σ JᵀWJ`, `g = Σ JᵀWr` in normalised coordinates at `x`.
fn normal_equations(
    terms: &[ViewTerms],
    measurements: &[Prepared<'_>],
    x: &Point3<f64>,
) -> Result<(Matrix3<f64>, Vector3<f64>, f64), LiftError> {
    // Written out by rows: the hot loop of every lift, and nalgebra's generic small-matrix
    // products cost several times these few dozen multiply-adds.
    let (mut h00, mut h01, mut h02, mut h11, mut h12, mut h22) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    let mut g = Vector3::zeros();
    let mut chi2 = 0.0;
    for m in measurements {
        let t = &terms[m.view];
        let d = x - t.centre;
        let [r0, r1, r2] = t.rows;
        let z = r2.dot(&d);
        if !in_front(z) {
            return Err(LiftError::BehindCamera { view: m.view });
        }
        let inv_z = 1.0 / z;
        let (nx, ny) = (r0.dot(&d) * inv_z, r1.dot(&d) * inv_z);
        let (ex, ey) = (nx - m.normalised.x, ny - m.normalised.y);
        // Rows of J = ∂n/∂x: (r₀ − n_x r₂)/z and (r₁ − n_y r₂)/z.
        let j0 = (r0 - r2 * nx) * inv_z;
        let j1 = (r1 - r2 * ny) * inv_z;
        let [w00, w01, w11] = m.information;
        let wj0 = j0 * w00 + j1 * w01;
        let wj1 = j0 * w01 + j1 * w11;
        h00 += j0.x * wj0.x + j1.x * wj1.x;
        h01 += j0.x * wj0.y + j1.x * wj1.y;
        h02 += j0.x * wj0.z + j1.x * wj1.z;
        h11 += j0.y * wj0.y + j1.y * wj1.y;
        h12 += j0.y * wj0.z + j1.y * wj1.z;
        h22 += j0.z * wj0.z + j1.z * wj1.z;
        g += wj0 * ex + wj1 * ey;
        chi2 += ex * (w00 * ex + w01 * ey) + ey * (w01 * ex + w11 * ey);
    }
    let h = Matrix3::new(h00, h01, h02, h01, h11, h12, h02, h12, h22);
    Ok((h, g, chi2))
}

fn gauss_newton(
    terms: &[ViewTerms],
    measurements: &[Prepared<'_>],
    start: Point3<f64>,
) -> Result<(Point3<f64>, Matrix3<f64>), LiftError> {
    let mut x = start;
    for _ in 0..MAX_ITERATIONS {
        let (h, g, _) = normal_equations(terms, measurements, &x)?;
        let cov = inverse_of_information(&h)?;
        let step = cov * g;
        x -= step;
        if !x.coords.iter().all(|v| v.is_finite()) {
            return Err(LiftError::Degenerate("triangulation diverged"));
        }
        // stepᵀ H step is the step's length in standard deviations, squared. Gauss–Newton
        // converges quadratically here: the projection bends on the scale of the depth (~1 m)
        // while steps are millimetres, so after a step of δ the error left is about δ·(δ/depth).
        // Once a step is below 10⁻² σ the estimate is within ~10⁻⁵ σ of the optimum, and H, taken
        // that small step ago, is the information at the estimate to the same order.
        if step.dot(&g) <= CONVERGED_CHI2 {
            return Ok((x, cov));
        }
    }
    // Not converged to machine precision within the budget: still the best estimate found.
    let (h, _, _) = normal_equations(terms, measurements, &x)?;
    Ok((x, inverse_of_information(&h)?))
}

const MAX_ITERATIONS: usize = 20;
/// In units of χ² (squared standard deviations): a step of 10⁻² σ.
const CONVERGED_CHI2: f64 = 1e-4;

/// Inverse of a symmetric 3×3 information matrix by its adjugate, refusing matrices that are not
/// positive definite (Sylvester's criterion) or too ill-conditioned to invert (the test lives
/// with the two-view kernel, which runs it on lanes).
fn inverse_of_information(h: &Matrix3<f64>) -> Result<Matrix3<f64>, LiftError> {
    let upper = [
        h[(0, 0)],
        h[(0, 1)],
        h[(0, 2)],
        h[(1, 1)],
        h[(1, 2)],
        h[(2, 2)],
    ];
    let ([c00, c01, c02, c11, c12, c22], positive) = pair::inverse_of_information(&upper);
    if !positive {
        return Err(LiftError::Degenerate("singular information matrix"));
    }
    Ok(Matrix3::new(c00, c01, c02, c01, c11, c12, c02, c12, c22))
}

fn covariance_of(h: Matrix3<f64>) -> Result<Matrix3<f64>, LiftError> {
    let cov = inverse_of_information(&h)?;
    if cov.iter().all(|v| v.is_finite()) {
        Ok(cov)
    } else {
        Err(LiftError::Degenerate("covariance is not finite"))
    }
}

fn reprojection_error(
    terms: &[ViewTerms],
    measurements: &[Prepared<'_>],
    observations: &[Option<Observation>],
    x: &Point3<f64>,
) -> Result<f64, LiftError> {
    let mut sum = 0.0;
    for m in measurements {
        let t = &terms[m.view];
        let projected = if t.pinhole {
            // The pinhole projection, from the terms already at hand.
            let d = x - t.centre;
            let z = t.rows[2].dot(&d);
            if !in_front(z) {
                return Err(LiftError::BehindCamera { view: m.view });
            }
            let inv_z = 1.0 / z;
            Point2::new(
                t.fx * t.rows[0].dot(&d) * inv_z + t.cx,
                t.fy * t.rows[1].dot(&d) * inv_z + t.cy,
            )
        } else {
            m.camera
                .project(x)
                .ok_or(LiftError::BehindCamera { view: m.view })?
        };
        let measured = observations[m.view].map(|o| o.pixel).unwrap_or(projected);
        sum += (projected - measured).norm_squared();
    }
    Ok((sum / measurements.len() as f64).sqrt())
}

fn check_in_front(measurements: &[Prepared<'_>], x: &Point3<f64>) -> Result<(), LiftError> {
    for m in measurements {
        if !in_front(m.camera.point_in_camera(x).z) {
            return Err(LiftError::BehindCamera { view: m.view });
        }
    }
    Ok(())
}

/// Classic homogeneous DLT on undistorted pixels, solved by SVD.
fn dlt(measurements: &[Prepared<'_>]) -> Result<Point3<f64>, LiftError> {
    let mut a = DMatrix::<f64>::zeros(2 * measurements.len(), 4);
    for (i, m) in measurements.iter().enumerate() {
        let p = m.camera.projection_matrix();
        let u = m.camera.fx * m.normalised.x + m.camera.cx;
        let v = m.camera.fy * m.normalised.y + m.camera.cy;
        for col in 0..4 {
            a[(2 * i, col)] = u * p[(2, col)] - p[(0, col)];
            a[(2 * i + 1, col)] = v * p[(2, col)] - p[(1, col)];
        }
    }
    let svd = a.svd(false, true);
    let v_t = svd.v_t.ok_or(LiftError::Degenerate("SVD failed"))?;
    let (smallest, _) = svd
        .singular_values
        .iter()
        .enumerate()
        .min_by(|x, y| x.1.total_cmp(y.1))
        .ok_or(LiftError::Degenerate("SVD failed"))?;
    let h = v_t.row(smallest);
    if h[3].abs() < 1e-300 {
        return Err(LiftError::Degenerate("point at infinity"));
    }
    let x = Point3::new(h[0] / h[3], h[1] / h[3], h[2] / h[3]);
    if x.coords.iter().all(|v| v.is_finite()) {
        Ok(x)
    } else {
        Err(LiftError::Degenerate("point at infinity"))
    }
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

/// A point along view `a`'s ray at depth `d`: `c + d · v` with `v = Rᵀ (x, y, 1)`.
struct SampledRay {
    origin: Vector3<f64>,
    direction: Vector3<f64>,
}

fn raycast(
    measurements: &[Prepared<'_>],
    observations: &[Option<Observation>],
    params: &RaycastOptions,
    index: u64,
) -> Result<(Point3<f64>, Matrix3<f64>), LiftError> {
    let [d_near, d_far] = params.depth_range;
    if !(d_near.is_finite() && d_far.is_finite() && 0.0 < d_near && d_near < d_far)
        || params.depth_samples < 2
        || params.pixel_samples == 0
        || params.delta.is_nan()
        || params.delta <= 0.0
    {
        return Err(LiftError::Degenerate(
            "raycast needs 0 < depth_range[0] < depth_range[1], depth_samples ≥ 2, \
             pixel_samples ≥ 1 and delta > 0",
        ));
    }
    let step = (d_far - d_near) / (params.depth_samples - 1) as f64;
    let mut rng = ChaCha8Rng::seed_from_u64(
        params.seed ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15).rotate_left(17),
    );

    // Pixel samples from each view's Gaussian, turned into rays.
    let mut rays: Vec<Vec<SampledRay>> = Vec::with_capacity(measurements.len());
    for m in measurements {
        let obs = observations[m.view].ok_or(LiftError::Degenerate("missing observation"))?;
        let l = obs
            .cov
            .cholesky()
            .ok_or(LiftError::BadCovariance { view: m.view })?
            .l();
        let r = m.camera.camera_from_world_rotation();
        let mut view_rays = Vec::with_capacity(params.pixel_samples);
        for _ in 0..params.pixel_samples {
            let z = Vector2::new(
                StandardNormal.sample(&mut rng),
                StandardNormal.sample(&mut rng),
            );
            let pixel = obs.pixel + l * z;
            let Some(n) = m.camera.normalised_from_pixel(pixel) else {
                continue;
            };
            view_rays.push(SampledRay {
                origin: m.camera.centre().coords,
                direction: r.tr_mul(&Vector3::new(n.x, n.y, 1.0)),
            });
        }
        rays.push(view_rays);
    }

    // Every cross-view pair of depth samples closer than δ. Rather than comparing all
    // (pixel_samples · depth_samples)² pairs, solve for the depth-index window where two rays are
    // within δ: the kept set is exactly the brute-force one.
    let delta2 = params.delta * params.delta;
    let mut count = 0usize;
    let mut sum = Vector3::zeros();
    let mut sum_outer = Matrix3::zeros();
    let reference = measurements[0].camera.centre().coords;
    for a in 0..rays.len() {
        for b in a + 1..rays.len() {
            for ray_a in &rays[a] {
                for ray_b in &rays[b] {
                    for_each_close_pair(
                        ray_a,
                        ray_b,
                        d_near,
                        step,
                        params.depth_samples,
                        delta2,
                        |p| {
                            let q = p - reference;
                            count += 1;
                            sum += q;
                            sum_outer += q * q.transpose();
                        },
                    );
                }
            }
        }
    }
    if count < 4 {
        return Err(LiftError::NoAgreement {
            kept: count,
            delta: params.delta,
        });
    }
    let n = count as f64;
    let mean_offset = sum / n;
    let cov = (sum_outer - mean_offset * sum.transpose()) / (n - 1.0);
    let cov = (cov + cov.transpose()) * 0.5;
    let mean = Point3::from(mean_offset + reference);
    if !(mean.coords.iter().chain(cov.iter()).all(|v| v.is_finite())) {
        return Err(LiftError::Degenerate(
            "ray-casting statistics are not finite",
        ));
    }
    Ok((mean, cov))
}

/// Depth sample indices `i` in `[lo, hi]` (inclusive) for which `f(i) < 0`, where `f` is a convex
/// quadratic in depth `d = d0 + i·step`: `alpha·d² + 2·beta·d + gamma`.
fn index_window(
    alpha: f64,
    beta: f64,
    gamma: f64,
    d0: f64,
    step: f64,
    count: usize,
) -> Option<(usize, usize)> {
    let disc = beta * beta - alpha * gamma;
    // Written so that NaN from overflowing input fails every test.
    let solvable = alpha > 0.0 && disc > 0.0 && alpha.is_finite() && disc.is_finite();
    if !solvable {
        return None;
    }
    let root = disc.sqrt();
    let (d_lo, d_hi) = ((-beta - root) / alpha, (-beta + root) / alpha);
    let lo = ((d_lo - d0) / step).ceil().max(0.0);
    let hi = ((d_hi - d0) / step).floor().min((count - 1) as f64);
    (lo <= hi && lo.is_finite() && hi.is_finite()).then_some((lo as usize, hi as usize))
}

fn for_each_close_pair(
    a: &SampledRay,
    b: &SampledRay,
    d0: f64,
    step: f64,
    count: usize,
    delta2: f64,
    mut keep: impl FnMut(Vector3<f64>),
) {
    // |w + s·u − t·v|² with w = oa − ob, u = da, v = db.
    let w = a.origin - b.origin;
    let (uu, vv, uv) = (
        a.direction.dot(&a.direction),
        b.direction.dot(&b.direction),
        a.direction.dot(&b.direction),
    );
    let (wu, wv, ww) = (w.dot(&a.direction), w.dot(&b.direction), w.dot(&w));
    // Minimised over t, the squared distance from ray a's point at s to ray b is
    // s²(uu − uv²/vv) + 2s(wu − wv·uv/vv) + (ww − wv²/vv): the window of s where it is below δ².
    let Some((i_lo, i_hi)) = index_window(
        uu - uv * uv / vv,
        wu - wv * uv / vv,
        ww - wv * wv / vv - delta2,
        d0,
        step,
        count,
    ) else {
        return;
    };
    for i in i_lo..=i_hi {
        let s = d0 + i as f64 * step;
        let pa = a.origin + a.direction * s;
        let e = pa - b.origin; // |e − t·v|² = t²vv − 2t(e·v) + ee
        let ev = e.dot(&b.direction);
        let Some((j_lo, j_hi)) = index_window(vv, -ev, e.dot(&e) - delta2, d0, step, count) else {
            continue;
        };
        for j in j_lo..=j_hi {
            let pb = b.origin + b.direction * (d0 + j as f64 * step);
            keep((pa + pb) * 0.5);
        }
    }
}
