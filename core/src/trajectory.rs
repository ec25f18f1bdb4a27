//! Trajectories: arc-length resampling of 2D/3D polylines, cross-view correspondence (by index
//! or along epipolar lines), the trajectory distribution p(τ) = Π N(μ_t, Σ_t) with orientation and
//! gripper per step, and seeded sampling from it (independent per step, or temporally correlated).

use nalgebra::{DMatrix, Matrix3, Point2, Point3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::camera::Camera;
use crate::domain::{Gripper, Quaternion};

/// Resamples a polyline to `h` points evenly spaced by arc length, keeping both ends.
/// A polyline of zero length (or a single point) gives `h` copies of its first point.
pub fn resample<const D: usize>(points: &[[f64; D]], h: usize) -> Vec<[f64; D]> {
    if points.is_empty() || h == 0 {
        return Vec::new();
    }
    let cumulative = arc_lengths(points);
    let total = *cumulative.last().unwrap_or(&0.0);
    if h == 1 || total <= 0.0 {
        return vec![points[0]; h];
    }
    let mut out = Vec::with_capacity(h);
    let mut seg = 0;
    for k in 0..h {
        let s = total * k as f64 / (h - 1) as f64;
        out.push(point_at(points, &cumulative, s, &mut seg));
    }
    out
}

/// Cumulative arc length at each vertex.
pub fn arc_lengths<const D: usize>(points: &[[f64; D]]) -> Vec<f64> {
    let mut cumulative = Vec::with_capacity(points.len());
    let mut total = 0.0;
    for (i, p) in points.iter().enumerate() {
        if i > 0 {
            total += distance(&points[i - 1], p);
        }
        cumulative.push(total);
    }
    cumulative
}

fn distance<const D: usize>(a: &[f64; D], b: &[f64; D]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

/// The point at arc length `s`; `seg` is a search hint for monotone queries.
fn point_at<const D: usize>(
    points: &[[f64; D]],
    cumulative: &[f64],
    s: f64,
    seg: &mut usize,
) -> [f64; D] {
    let last = points.len() - 1;
    while *seg + 1 < last && cumulative[*seg + 1] < s {
        *seg += 1;
    }
    while *seg > 0 && cumulative[*seg] > s {
        *seg -= 1;
    }
    let i = (*seg).min(last.saturating_sub(1));
    if last == 0 {
        return points[0];
    }
    let len = cumulative[i + 1] - cumulative[i];
    let f = if len > 0.0 {
        ((s - cumulative[i]) / len).clamp(0.0, 1.0)
    } else {
        0.0
    };
    std::array::from_fn(|d| points[i][d] + f * (points[i + 1][d] - points[i][d]))
}

/// The polyline point at arc length `s` (clamped to the curve).
pub fn point_at_arc_length<const D: usize>(points: &[[f64; D]], s: f64) -> Option<[f64; D]> {
    if points.is_empty() {
        return None;
    }
    let cumulative = arc_lengths(points);
    let mut seg = 0;
    Some(point_at(points, &cumulative, s, &mut seg))
}

/// The fundamental matrix `F` with `x_bᵀ F x_a = 0` for undistorted pixels (homogeneous).
pub fn fundamental_matrix(a: &Camera, b: &Camera) -> Matrix3<f64> {
    let k = |c: &Camera| Matrix3::new(c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0);
    // b_from_a = R_b R_aᵀ, t = R_b (c_a − c_b)
    let r = b.camera_from_world_rotation() * a.world_from_camera_rotation();
    let t = b.camera_from_world_rotation() * (a.centre() - b.centre());
    let tx = t.cross_matrix();
    let essential = tx * r;
    let ka_inv = k(a).try_inverse().unwrap_or_else(Matrix3::identity);
    let kb_inv = k(b).try_inverse().unwrap_or_else(Matrix3::identity);
    kb_inv.transpose() * essential * ka_inv
}

/// Undistorts a pixel to the camera's ideal pinhole pixel (same K, no distortion).
fn undistorted_pixel(camera: &Camera, p: [f64; 2]) -> Option<[f64; 2]> {
    let n = camera.normalised_from_pixel(Point2::new(p[0], p[1]))?;
    Some([camera.fx * n.x + camera.cx, camera.fy * n.y + camera.cy])
}

/// For each point of `curve_a` (view `a`), the arc length along `curve_b` (view `b`) of its match:
/// where the point's epipolar line crosses `curve_b`, chosen so that the matches run monotonically
/// along `curve_b`. Where a line misses the curve, the curve point nearest the line is used.
/// Returns the matched points of `curve_b`, one per point of `curve_a`.
pub fn epipolar_match(
    camera_a: &Camera,
    camera_b: &Camera,
    curve_a: &[[f64; 2]],
    curve_b: &[[f64; 2]],
) -> Vec<[f64; 2]> {
    if curve_a.is_empty() || curve_b.is_empty() {
        return Vec::new();
    }
    if curve_b.len() == 1 {
        return vec![curve_b[0]; curve_a.len()];
    }
    let f = fundamental_matrix(camera_a, camera_b);
    let b_ideal: Vec<[f64; 2]> = curve_b
        .iter()
        .map(|p| undistorted_pixel(camera_b, *p).unwrap_or(*p))
        .collect();
    let cumulative = arc_lengths(curve_b);
    let total = *cumulative.last().unwrap_or(&0.0);

    // Candidates per point of curve_a: (arc length on b, cost = distance of that point to the line).
    let mut candidates: Vec<Vec<(f64, f64)>> = Vec::with_capacity(curve_a.len());
    for pa in curve_a {
        let pa = undistorted_pixel(camera_a, *pa).unwrap_or(*pa);
        let line = f * Vector3::new(pa[0], pa[1], 1.0);
        let norm = (line.x * line.x + line.y * line.y).sqrt();
        let signed = |p: &[f64; 2]| {
            if norm > 0.0 {
                (line.x * p[0] + line.y * p[1] + line.z) / norm
            } else {
                0.0
            }
        };
        let mut list = Vec::new();
        let mut nearest = (0.0, f64::INFINITY);
        for i in 0..b_ideal.len() - 1 {
            let (da, db) = (signed(&b_ideal[i]), signed(&b_ideal[i + 1]));
            if da.abs() < nearest.1 {
                nearest = (cumulative[i], da.abs());
            }
            if (da <= 0.0 && db >= 0.0) || (da >= 0.0 && db <= 0.0) {
                let f = if da == db { 0.0 } else { da / (da - db) };
                list.push((cumulative[i] + f * (cumulative[i + 1] - cumulative[i]), 0.0));
            }
        }
        let last = b_ideal.len() - 1;
        let dl = signed(&b_ideal[last]).abs();
        if dl < nearest.1 {
            nearest = (cumulative[last], dl);
        }
        if list.is_empty() {
            list.push(nearest);
        }
        // Ends of the curve are always possible (a stroke can stop short of a line).
        list.push((0.0, signed(&b_ideal[0]).abs()));
        list.push((total, dl));
        candidates.push(list);
    }

    // Dynamic programming: a monotone (non-decreasing) choice of arc length minimising the sum of
    // line distances, with a small penalty on jumps so ties resolve to the smoothest path.
    let jump_weight = 1e-3;
    let mut cost: Vec<Vec<f64>> = Vec::with_capacity(candidates.len());
    let mut back: Vec<Vec<usize>> = Vec::with_capacity(candidates.len());
    for (k, list) in candidates.iter().enumerate() {
        let mut row_cost = Vec::with_capacity(list.len());
        let mut row_back = Vec::with_capacity(list.len());
        for &(s, c) in list {
            if k == 0 {
                row_cost.push(c + jump_weight * s);
                row_back.push(0);
                continue;
            }
            let mut best = (f64::INFINITY, 0);
            for (j, &(sp, _)) in candidates[k - 1].iter().enumerate() {
                if sp <= s + 1e-9 {
                    let total_cost = cost[k - 1][j] + jump_weight * (s - sp);
                    if total_cost < best.0 {
                        best = (total_cost, j);
                    }
                }
            }
            row_cost.push(best.0 + c);
            row_back.push(best.1);
        }
        cost.push(row_cost);
        back.push(row_back);
    }
    let last_row = cost.len() - 1;
    let mut choice = cost[last_row]
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .map(|(i, _)| i)
        .unwrap_or(0);
    let mut arc = vec![0.0; candidates.len()];
    for k in (0..candidates.len()).rev() {
        arc[k] = candidates[k][choice].0;
        choice = back[k][choice];
    }
    let mut seg = 0;
    arc.iter()
        .map(|&s| point_at(curve_b, &cumulative, s, &mut seg))
        .collect()
}

/// How points of different views' 2D trajectories are paired for lifting.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Correspondence {
    /// The i-th point of every view belongs together (the paper: equal-length ξ_m).
    #[default]
    Index,
    /// Resample the first view's curve; match every other view along epipolar lines.
    Epipolar,
}

/// Pairs per-view 2D trajectories into per-step tracks `tracks[t][view]` of length `h`.
pub fn correspond(
    cameras: &[Camera],
    curves: &[Vec<[f64; 2]>],
    h: usize,
    how: Correspondence,
) -> Vec<Vec<[f64; 2]>> {
    if curves.is_empty() || h == 0 {
        return Vec::new();
    }
    let reference = if how == Correspondence::Index && curves[0].len() == h {
        curves[0].clone()
    } else {
        resample(&curves[0], h)
    };
    let per_view: Vec<Vec<[f64; 2]>> = curves
        .iter()
        .enumerate()
        .map(|(view, curve)| match (view, how) {
            (0, _) => reference.clone(),
            // Already H points: pair them as drawn (resampling would change the pairing).
            (_, Correspondence::Index) if curve.len() == h => curve.clone(),
            (_, Correspondence::Index) => resample(curve, h),
            (_, Correspondence::Epipolar) => {
                epipolar_match(&cameras[0], &cameras[view], &reference, curve)
            }
        })
        .collect();
    (0..h)
        .map(|t| per_view.iter().map(|v| v[t]).collect())
        .collect()
}

/// One step of p(τ): position Gaussian, orientation, gripper.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Waypoint {
    /// Step index.
    #[cfg_attr(feature = "openapi", schema(value_type = u32))]
    pub t: usize,
    /// World position (m).
    #[cfg_attr(feature = "openapi", schema(value_type = Vec<f64>, min_items = 3, max_items = 3))]
    pub mean: [f64; 3],
    /// 3×3 position covariance, row-major (m²).
    #[cfg_attr(feature = "openapi", schema(value_type = Vec<Vec<f64>>, min_items = 3, max_items = 3))]
    pub cov: [[f64; 3]; 3],
    /// Unit quaternion `[x, y, z, w]`.
    #[cfg_attr(feature = "openapi", schema(value_type = Vec<f64>, min_items = 4, max_items = 4))]
    pub orientation: Quaternion,
    /// 0 open, 1 closed.
    #[cfg_attr(feature = "openapi", schema(value_type = f64, minimum = 0.0, maximum = 1.0))]
    pub gripper: Gripper,
}

/// The trajectory distribution p(τ) = Π_t N(μ_t, Σ_t), with orientation and gripper per step.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TrajectoryDistribution {
    pub waypoints: Vec<Waypoint>,
}

/// How noise is drawn across steps when sampling p(τ).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum SampleNoise {
    /// Independent per step: exactly p(τ) = Π N(μ_t, Σ_t) (the paper).
    Independent,
    /// The same marginals N(μ_t, Σ_t), but the standard-normal draws are correlated across
    /// steps by a squared-exponential kernel of this length scale (in steps): smooth samples.
    Correlated { length_scale: f64 },
}

/// One sampled trajectory: positions per step (orientation and gripper follow the plan).
pub type SampledTrajectory = Vec<[f64; 3]>;

impl TrajectoryDistribution {
    pub fn len(&self) -> usize {
        self.waypoints.len()
    }

    pub fn is_empty(&self) -> bool {
        self.waypoints.is_empty()
    }

    /// Draws `n` trajectories, reproducibly for a given `seed`.
    pub fn sample(&self, n: usize, noise: SampleNoise, seed: u64) -> Vec<SampledTrajectory> {
        let h = self.waypoints.len();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let factors: Vec<Matrix3<f64>> =
            self.waypoints.iter().map(|w| cov_factor(&w.cov)).collect();
        let temporal = match noise {
            SampleNoise::Independent => None,
            SampleNoise::Correlated { length_scale } => Some(temporal_factor(h, length_scale)),
        };
        let mut out = Vec::with_capacity(n);
        for _ in 0..n {
            // z[t] ∈ R³ standard normal; correlated across t by the temporal factor if any.
            let mut z = DMatrix::<f64>::from_fn(h, 3, |_, _| StandardNormal.sample(&mut rng));
            if let Some(l) = &temporal {
                z = l * z;
            }
            let sample = self
                .waypoints
                .iter()
                .enumerate()
                .map(|(t, w)| {
                    let noise = factors[t] * Vector3::new(z[(t, 0)], z[(t, 1)], z[(t, 2)]);
                    [
                        w.mean[0] + noise.x,
                        w.mean[1] + noise.y,
                        w.mean[2] + noise.z,
                    ]
                })
                .collect();
            out.push(sample);
        }
        out
    }
}

/// The symmetric square root `L = V √Λ Vᵀ` (so `L Lᵀ = Σ`) of a symmetric positive semi-definite
/// `Σ`. Eigen-based, so rank-deficient covariances (a fixed start point) work too; symmetric
/// rather than `V √Λ` because it is unique and continuous in `Σ`: an eigenvector basis may flip
/// sign or order between neighbouring steps, which would turn smooth correlated noise rough.
pub fn cov_factor(cov: &[[f64; 3]; 3]) -> Matrix3<f64> {
    let m = Matrix3::from_fn(|r, c| 0.5 * (cov[r][c] + cov[c][r]));
    if !m.iter().all(|v| v.is_finite()) {
        return Matrix3::zeros();
    }
    let eig = m.symmetric_eigen();
    let sqrt_values = eig.eigenvalues.map(|v| v.max(0.0).sqrt());
    eig.eigenvectors * Matrix3::from_diagonal(&sqrt_values) * eig.eigenvectors.transpose()
}

/// Lower Cholesky factor of the H×H squared-exponential correlation matrix (unit diagonal, so
/// each step's marginal stays standard normal).
fn temporal_factor(h: usize, length_scale: f64) -> DMatrix<f64> {
    let ell = length_scale.max(1e-6);
    let mut jitter = 1e-10;
    loop {
        let k = DMatrix::<f64>::from_fn(h, h, |i, j| {
            let d = (i as f64 - j as f64) / ell;
            (-0.5 * d * d).exp() + if i == j { jitter } else { 0.0 }
        });
        if let Some(chol) = k.cholesky() {
            // Rescale rows so the diagonal of L Lᵀ is exactly 1 despite the jitter.
            let mut l = chol.l();
            for i in 0..h {
                let norm = l.row(i).norm();
                if norm > 0.0 {
                    l.row_mut(i).scale_mut(1.0 / norm);
                }
            }
            return l;
        }
        jitter *= 10.0;
        if jitter > 1.0 {
            return DMatrix::identity(h, h);
        }
    }
}

/// Normalises a quaternion `[x, y, z, w]`; the identity when it has no length.
pub fn normalize_quaternion(q: Quaternion) -> Quaternion {
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if n > 0.0 && n.is_finite() {
        q.map(|v| v / n)
    } else {
        [0.0, 0.0, 0.0, 1.0]
    }
}

fn to_unit(q: Quaternion) -> UnitQuaternion<f64> {
    let q = normalize_quaternion(q);
    UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]))
}

fn from_unit(q: &UnitQuaternion<f64>) -> Quaternion {
    [q.i, q.j, q.k, q.w]
}

/// Spherical linear interpolation along the shorter arc.
pub fn slerp(a: Quaternion, b: Quaternion, f: f64) -> Quaternion {
    let (qa, mut qb) = (to_unit(a), to_unit(b));
    if qa.coords.dot(&qb.coords) < 0.0 {
        qb = UnitQuaternion::new_unchecked(-qb.into_inner());
    }
    let q = qa.try_slerp(&qb, f.clamp(0.0, 1.0), 1e-12).unwrap_or(qa);
    from_unit(&q)
}

/// Interpolates keyed orientations (at fractional steps) to every one of `h` steps by slerp.
pub fn interpolate_orientations(keys: &[(f64, Quaternion)], h: usize) -> Vec<Quaternion> {
    if keys.is_empty() {
        return vec![[0.0, 0.0, 0.0, 1.0]; h];
    }
    (0..h)
        .map(|t| {
            let t = t as f64;
            match keys.iter().position(|(k, _)| *k >= t) {
                None => normalize_quaternion(keys[keys.len() - 1].1),
                Some(0) => normalize_quaternion(keys[0].1),
                Some(i) => {
                    let (t0, q0) = keys[i - 1];
                    let (t1, q1) = keys[i];
                    slerp(q0, q1, if t1 > t0 { (t - t0) / (t1 - t0) } else { 1.0 })
                }
            }
        })
        .collect()
}

/// The rotation taking the world frame to a gripper frame whose z axis points along `approach`
/// and whose x axis is as close as possible to `along` (e.g. a motion direction).
pub fn orientation_from_axes(approach: Vector3<f64>, along: Vector3<f64>) -> Quaternion {
    let Some(z) = approach.try_normalize(1e-12) else {
        return [0.0, 0.0, 0.0, 1.0];
    };
    let x = (along - z * along.dot(&z))
        .try_normalize(1e-9)
        .or_else(|| {
            let fallback = if z.x.abs() < 0.9 {
                Vector3::x()
            } else {
                Vector3::y()
            };
            (fallback - z * fallback.dot(&z)).try_normalize(1e-9)
        })
        .unwrap_or_else(Vector3::x);
    let y = z.cross(&x);
    let rotation = nalgebra::Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    from_unit(&UnitQuaternion::from_rotation_matrix(&rotation))
}

/// The positions of a distribution's means, as points.
pub fn means(distribution: &TrajectoryDistribution) -> Vec<Point3<f64>> {
    distribution
        .waypoints
        .iter()
        .map(|w| Point3::from(w.mean))
        .collect()
}
