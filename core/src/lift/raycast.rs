//! The paper's "multi-view lifting via ray casting" ([`LiftMethod::Raycast`]): pixels sampled
//! from each view's Gaussian, depths sampled along each ray, cross-view pairs of 3D samples kept
//! when within δ of each other, and a Gaussian fitted to the kept pairs.

use nalgebra::{Matrix3, Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::*;

/// A point along view `a`'s ray at depth `d`: `c + d · v` with `v = Rᵀ (x, y, 1)`.
struct SampledRay {
    origin: Vector3<f64>,
    direction: Vector3<f64>,
}

pub(super) fn raycast(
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
