//! The common case of optimal lifting, written out: a point seen in exactly two views of pinhole
//! cameras (no distortion). Every trajectory step of a two-camera rig takes this path.
//!
//! The kernel is generic over [`Lane`]: it runs on one point (`f64`) or four side by side
//! ([`F4`]) with the same operations, so batches and single calls agree bit for bit. It is
//! branch-free: every check becomes a lane mask, and a lane whose checks do not all pass is
//! lifted again by the general path in the parent module, which gives the right error (or, for
//! the rare geometry the shortcut does not cover, the right answer). What makes the shortcut
//! cheap:
//! - Lindstrom's optimal two-view correction (`niter2`) puts the start on the optimum, so a
//!   single Gauss–Newton pass both confirms convergence and gives the information there; a lane
//!   whose step is not already below 10⁻² σ goes to the general path;
//! - that pass also yields the reprojection error, to first order in its sub-σ step.

use nalgebra::{Matrix3, Point3, Vector3};

use super::lanes::{F4, Lane, V3};
use super::solve::CONVERGED_CHI2;
use super::{LiftedPoint, Observation, ViewTerms};
use crate::camera::MIN_DEPTH;

/// The two cameras of a pair and their essential matrix (`(n_a,1)ᵀ E (n_b,1) = 0`).
pub(super) struct PairTerms<'t> {
    pub a: &'t ViewTerms,
    pub b: &'t ViewTerms,
    pub essential: &'t Matrix3<f64>,
    /// Squared cosine of the minimum ray angle.
    pub cos2_min: f64,
}

/// One view's measurement: pixel and pixel covariance `(c00, c01, c11)`.
#[derive(Clone, Copy)]
pub(super) struct Measured<L> {
    pub u: L,
    pub v: L,
    pub cov: [L; 3],
}

impl Measured<f64> {
    pub fn of(obs: &Observation) -> Self {
        Measured {
            u: obs.pixel.x,
            v: obs.pixel.y,
            cov: [obs.cov[(0, 0)], obs.cov[(0, 1)], obs.cov[(1, 1)]],
        }
    }
}

impl Measured<F4> {
    /// Four measurements in lanes.
    pub fn gather(each: [Measured<f64>; 4]) -> Self {
        Measured {
            u: F4(each.map(|m| m.u)),
            v: F4(each.map(|m| m.v)),
            cov: std::array::from_fn(|k| F4(each.map(|m| m.cov[k]))),
        }
    }
}

/// The kernel's answer: mean, covariance (upper triangle), reprojection error, and whether every
/// check passed.
pub(super) struct Lifted<L: Lane> {
    pub mean: V3<L>,
    pub cov: [L; 6],
    pub reprojection_error_px: L,
    pub ok: L::Mask,
}

impl Lifted<f64> {
    pub fn point(&self) -> Option<LiftedPoint> {
        self.ok
            .then(|| to_point(&self.mean, &self.cov, self.reprojection_error_px))
    }
}

impl Lifted<F4> {
    pub fn lane(&self, i: usize) -> Option<LiftedPoint> {
        let m = &self.mean;
        self.ok.0[i].then(|| {
            to_point(
                &V3 {
                    x: m.x.0[i],
                    y: m.y.0[i],
                    z: m.z.0[i],
                },
                &self.cov.map(|c| c.0[i]),
                self.reprojection_error_px.0[i],
            )
        })
    }
}

fn to_point(mean: &V3<f64>, cov: &[f64; 6], reprojection_error_px: f64) -> LiftedPoint {
    let [c00, c01, c02, c11, c12, c22] = *cov;
    LiftedPoint {
        mean: Point3::new(mean.x, mean.y, mean.z),
        cov: Matrix3::new(c00, c01, c02, c01, c11, c12, c02, c12, c22),
        views_used: 2,
        reprojection_error_px,
    }
}

/// One view in normalised coordinates.
struct View<L> {
    normalised: [L; 2],
    /// Information (inverse covariance) in normalised coordinates, `(w00, w01, w11)`.
    information: [L; 3],
    /// Covariance in normalised coordinates, `(c00, c01, c11)`.
    covariance: [L; 3],
    /// `Rᵀ (n, 1)`: the ray's direction in the world frame.
    direction: V3<L>,
}

#[inline(always)]
fn view<L: Lane>(t: &ViewTerms, m: &Measured<L>, ok: &mut L::Mask) -> View<L> {
    let s = L::splat;
    let (u, v) = (m.u, m.v);
    *ok = *ok & u.ge(s(t.u_min)) & u.le(s(t.u_max)) & v.ge(s(t.v_min)) & v.le(s(t.v_max));
    let [a, b, d] = m.cov;
    let det = a * d - b * b;
    *ok = *ok & a.gt(s(0.0)) & det.gt(s(0.0)) & det.lt(s(f64::INFINITY));
    let inv_det = s(1.0) / det;
    let (fx, fy, ix, iy) = (s(t.fx), s(t.fy), s(t.inv_fx), s(t.inv_fy));
    let normalised = [(u - s(t.cx)) * ix, (v - s(t.cy)) * iy];
    let [r0, r1, r2] = t.rows.map(|r| V3::<L>::splat(&r));
    View {
        normalised,
        information: [
            d * inv_det * fx * fx,
            -b * inv_det * fx * fy,
            a * inv_det * fy * fy,
        ],
        covariance: [a * ix * ix, b * ix * iy, d * iy * iy],
        direction: r0
            .scale(normalised[0])
            .plus(r1.scale(normalised[1]))
            .plus(r2),
    }
}

/// Lifts one point per lane from its pixels in the pair's two views.
#[inline(always)]
pub(super) fn kernel<L: Lane>(p: &PairTerms<'_>, a: &Measured<L>, b: &Measured<L>) -> Lifted<L> {
    let s = L::splat;
    let mut ok = s(0.0).le(s(0.0));
    let va = view(p.a, a, &mut ok);
    let vb = view(p.b, b, &mut ok);

    // The widest ray angle must exceed the minimum: (a·b)² < cos²·|a|²|b|².
    let ab = va.direction.dot(vb.direction);
    let aabb = va.direction.dot(va.direction) * vb.direction.dot(vb.direction);
    ok = ok & (ab * ab).lt(s(p.cos2_min) * aabb);

    let [na, nb] = epipolar_correction(
        p.essential,
        va.normalised,
        &va.covariance,
        vb.normalised,
        &vb.covariance,
        &mut ok,
    );
    let direction = |t: &ViewTerms, n: [L; 2]| {
        let [r0, r1, r2] = t.rows.map(|r| V3::<L>::splat(&r));
        r0.scale(n[0]).plus(r1.scale(n[1])).plus(r2)
    };
    let (oa, ob) = (V3::splat(&p.a.centre.coords), V3::splat(&p.b.centre.coords));
    let x = closest_approach(oa, direction(p.a, na), ob, direction(p.b, nb), &mut ok);

    // One Gauss–Newton pass at the corrected point.
    let pass = Pass::at(p.a, &va, x, &mut ok).plus(&Pass::at(p.b, &vb, x, &mut ok));
    let (cov, positive) = inverse_of_information(&pass.h);
    ok = ok & positive;
    let g = pass.gradient;
    let [c00, c01, c02, c11, c12, c22] = cov;
    let step = V3 {
        x: c00 * g.x + c01 * g.y + c02 * g.z,
        y: c01 * g.x + c11 * g.y + c12 * g.z,
        z: c02 * g.x + c12 * g.y + c22 * g.z,
    };
    ok = ok & step.dot(g).le(s(CONVERGED_CHI2));
    let mean = x.minus(step);
    ok = ok & mean.x.finite() & mean.y.finite() & mean.z.finite();
    for t in [p.a, p.b] {
        let d = mean.minus(V3::splat(&t.centre.coords));
        ok = ok & V3::splat(&t.rows[2]).dot(d).gt(s(MIN_DEPTH));
    }
    Lifted {
        mean,
        cov,
        reprojection_error_px: pass.reprojection_rms(step),
        ok,
    }
}

/// [`kernel`] on four points, with the widest vector instructions this processor has: the
/// element-wise `[f64; 4]` loops become single AVX instructions where the processor has AVX
/// (checked at run time; the build targets the baseline), two SSE2 instructions otherwise. The
/// same IEEE operations either way, so the answers do not depend on the processor.
pub(super) fn kernel4(p: &PairTerms<'_>, a: &Measured<F4>, b: &Measured<F4>) -> Lifted<F4> {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        // SAFETY: `kernel4_avx` only requires AVX, which the processor was just found to have.
        return unsafe { kernel4_avx(p, a, b) };
    }
    kernel(p, a, b)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
fn kernel4_avx(p: &PairTerms<'_>, a: &Measured<F4>, b: &Measured<F4>) -> Lifted<F4> {
    kernel(p, a, b)
}

/// Lindstrom's `niter2` ("Triangulation made easy", CVPR 2010) for per-view covariances: the
/// smallest Mahalanobis correction of both measurements onto the epipolar constraint, after its
/// two iterations. The isotropic algorithm runs in whitened coordinates `n = L w` (`C = L Lᵀ`);
/// each whitened quantity is written with `C` itself, so no Cholesky factor is needed.
/// `n_a`, `n_b` are normalised coordinates, `cov_a`, `cov_b` their covariances `(c00, c01, c11)`.
#[inline(always)]
pub(super) fn epipolar_correction<L: Lane>(
    e: &Matrix3<f64>,
    n_a: [L; 2],
    cov_a: &[L; 3],
    n_b: [L; 2],
    cov_b: &[L; 3],
    ok: &mut L::Mask,
) -> [[L; 2]; 2] {
    let s = L::splat;
    let k = |i: usize, j: usize| s(e[(i, j)]);
    let [xa, ya] = n_a;
    let [xb, yb] = n_b;
    // E (xb, yb, 1) and Eᵀ (xa, ya, 1).
    let e_hb = [0, 1, 2].map(|i| k(i, 0) * xb + k(i, 1) * yb + k(i, 2));
    let et_ha = [0, 1, 2].map(|j| k(0, j) * xa + k(1, j) * ya + k(2, j));
    let c = xa * e_hb[0] + ya * e_hb[1] + e_hb[2];
    let times = |c: &[L; 3], n: [L; 2]| [c[0] * n[0] + c[1] * n[1], c[1] * n[0] + c[2] * n[1]];
    let dot = |p: [L; 2], q: [L; 2]| p[0] * q[0] + p[1] * q[1];
    let (mut na, mut nb) = ([e_hb[0], e_hb[1]], [et_ha[0], et_ha[1]]);
    let (mut pa, mut pb) = (times(cov_a, na), times(cov_b, nb));
    let alpha =
        pa[0] * (k(0, 0) * pb[0] + k(0, 1) * pb[1]) + pa[1] * (k(1, 0) * pb[0] + k(1, 1) * pb[1]);
    let beta = s(0.5) * (dot(na, pa) + dot(nb, pb));
    let disc = beta * beta - alpha * c;
    *ok = *ok & disc.ge(s(0.0));
    let d = disc.sqrt();
    let denom = beta + d;
    *ok = *ok & denom.gt(s(0.0));
    let mut lambda = c / denom;
    let (dxa, dxb) = (pa.map(|v| v * lambda), pb.map(|v| v * lambda));
    na = [
        na[0] - (k(0, 0) * dxb[0] + k(0, 1) * dxb[1]),
        na[1] - (k(1, 0) * dxb[0] + k(1, 1) * dxb[1]),
    ];
    nb = [
        nb[0] - (k(0, 0) * dxa[0] + k(1, 0) * dxa[1]),
        nb[1] - (k(0, 1) * dxa[0] + k(1, 1) * dxa[1]),
    ];
    pa = times(cov_a, na);
    pb = times(cov_b, nb);
    let norm = dot(na, pa) + dot(nb, pb);
    *ok = *ok & norm.gt(s(0.0));
    lambda = lambda * (s(2.0) * d / norm);
    let corrected = [
        [xa - pa[0] * lambda, ya - pa[1] * lambda],
        [xb - pb[0] * lambda, yb - pb[1] * lambda],
    ];
    for v in corrected.iter().flatten() {
        *ok = *ok & v.finite();
    }
    corrected
}

/// The midpoint of two rays' closest approach (parallel rays fail the mask).
#[inline(always)]
pub(super) fn closest_approach<L: Lane>(
    oa: V3<L>,
    da: V3<L>,
    ob: V3<L>,
    db: V3<L>,
    ok: &mut L::Mask,
) -> V3<L> {
    let w = oa.minus(ob);
    let (aa, ab, bb) = (da.dot(da), da.dot(db), db.dot(db));
    let (aw, bw) = (da.dot(w), db.dot(w));
    let denom = aa * bb - ab * ab;
    *ok = *ok & denom.gt(L::splat(1e-12) * aa * bb);
    let inv_denom = L::splat(1.0) / denom;
    let s = (ab * bw - bb * aw) * inv_denom;
    let t = (aa * bw - ab * aw) * inv_denom;
    let x = oa
        .plus(da.scale(s))
        .plus(ob.plus(db.scale(t)))
        .scale(L::splat(0.5));
    *ok = *ok & x.x.finite() & x.y.finite() & x.z.finite();
    x
}

/// Inverse of a symmetric 3×3 information matrix (upper triangle) by its adjugate, and whether
/// it is positive definite (Sylvester) and well enough conditioned: the same test as the
/// general path's.
#[inline(always)]
pub(super) fn inverse_of_information<L: Lane>(h: &[L; 6]) -> ([L; 6], L::Mask) {
    let [a, b, c, d, e, f] = *h;
    let co_a = d * f - e * e;
    let co_b = c * e - b * f;
    let co_c = b * e - c * d;
    let det = a * co_a + b * co_b + c * co_c;
    let minor2 = a * d - b * b;
    let scale = a.abs().max(d.abs()).max(f.abs());
    let zero = L::splat(0.0);
    let positive = a.gt(zero)
        & minor2.gt(zero)
        & det.gt(L::splat(1e-15) * scale * scale * scale)
        & det.finite();
    let inv_det = L::splat(1.0) / det;
    let co_d = a * f - c * c;
    let co_e = b * c - a * e;
    (
        [co_a, co_b, co_c, co_d, co_e, minor2].map(|v| v * inv_det),
        positive,
    )
}

/// The normal equations of a Gauss–Newton pass, plus what the reprojection error needs.
struct Pass<L> {
    /// Upper triangle of `Σ JᵀWJ`: h00, h01, h02, h11, h12, h22.
    h: [L; 6],
    gradient: V3<L>,
    /// Pixel-space residual as a function of a step `s` taken by the estimate (to `x − s`):
    /// `Σ |K (e − J s)|² = c − 2 bᵀs + sᵀ A s`, `A` by its upper triangle.
    a: [L; 6],
    b: V3<L>,
    c: L,
}

/// `[u·v for the upper triangle]` of `Σ_rows j_r (k_r · j_r)ᵀ` with rows `j`, weighted rows `k`.
#[inline(always)]
fn upper<L: Lane>(j0: V3<L>, j1: V3<L>, k0: V3<L>, k1: V3<L>) -> [L; 6] {
    [
        j0.x * k0.x + j1.x * k1.x,
        j0.x * k0.y + j1.x * k1.y,
        j0.x * k0.z + j1.x * k1.z,
        j0.y * k0.y + j1.y * k1.y,
        j0.y * k0.z + j1.y * k1.z,
        j0.z * k0.z + j1.z * k1.z,
    ]
}

impl<L: Lane> Pass<L> {
    #[inline(always)]
    fn at(t: &ViewTerms, v: &View<L>, x: V3<L>, ok: &mut L::Mask) -> Self {
        let s = L::splat;
        let d = x.minus(V3::splat(&t.centre.coords));
        let [r0, r1, r2] = t.rows.map(|r| V3::<L>::splat(&r));
        let z = r2.dot(d);
        *ok = *ok & z.gt(s(MIN_DEPTH));
        let inv_z = s(1.0) / z;
        let (nx, ny) = (r0.dot(d) * inv_z, r1.dot(d) * inv_z);
        let (ex, ey) = (nx - v.normalised[0], ny - v.normalised[1]);
        // Rows of J = ∂n/∂x: (r₀ − n_x r₂)/z and (r₁ − n_y r₂)/z.
        let j0 = r0.minus(r2.scale(nx)).scale(inv_z);
        let j1 = r1.minus(r2.scale(ny)).scale(inv_z);
        let [w00, w01, w11] = v.information;
        let wj0 = j0.scale(w00).plus(j1.scale(w01));
        let wj1 = j0.scale(w01).plus(j1.scale(w11));
        // In pixels the residual is K e and its Jacobian K J, K = diag(fx, fy).
        let (fx2, fy2) = (s(t.fx * t.fx), s(t.fy * t.fy));
        let (kj0, kj1) = (j0.scale(fx2), j1.scale(fy2));
        Pass {
            h: upper(j0, j1, wj0, wj1),
            gradient: wj0.scale(ex).plus(wj1.scale(ey)),
            a: upper(j0, j1, kj0, kj1),
            b: kj0.scale(ex).plus(kj1.scale(ey)),
            c: ex * ex * fx2 + ey * ey * fy2,
        }
    }

    #[inline(always)]
    fn plus(&self, o: &Self) -> Self {
        Pass {
            h: std::array::from_fn(|i| self.h[i] + o.h[i]),
            gradient: self.gradient.plus(o.gradient),
            a: std::array::from_fn(|i| self.a[i] + o.a[i]),
            b: self.b.plus(o.b),
            c: self.c + o.c,
        }
    }

    /// RMS pixel residual over the two views once the estimate has moved to `x − step`, to first
    /// order in the step (below 10⁻² σ whenever the answer is used).
    #[inline(always)]
    fn reprojection_rms(&self, step: V3<L>) -> L {
        let [a00, a01, a02, a11, a12, a22] = self.a;
        let two = L::splat(2.0);
        let st = step;
        let quad = st.x * (a00 * st.x + two * (a01 * st.y + a02 * st.z))
            + st.y * (a11 * st.y + two * a12 * st.z)
            + a22 * st.z * st.z;
        let sum = self.c - two * self.b.dot(st) + quad;
        (sum.max(L::splat(0.0)) * L::splat(0.5)).sqrt()
    }
}

/// Essential matrix `E` with `(n_a, 1)ᵀ E (n_b, 1) = 0` for the normalised coordinates of one
/// world point in cameras a and b: `E = ([t]ₓ R)ᵀ` for the motion `x_b = R x_a + t` from a's
/// camera frame to b's.
pub(super) fn essential(a: &ViewTerms, b: &ViewTerms) -> Matrix3<f64> {
    let rot = |t: &ViewTerms| Matrix3::from_rows(&t.rows.map(|r| r.transpose()));
    let b_from_a = rot(b) * rot(a).transpose();
    let t: Vector3<f64> = rot(b) * (a.centre - b.centre);
    (t.cross_matrix() * b_from_a).transpose()
}
