//! The estimators behind [`LiftMethod::Optimal`] and [`LiftMethod::Dlt`]: a linear start, Gauss–
//! Newton on the covariance-weighted reprojection error, the first-order covariance, and the
//! textbook DLT; plus the checks (ray angle, cheirality) every method runs first.

use super::*;

pub(super) fn check_ray_angle(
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
pub(super) fn closest_approach(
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
pub(super) fn linear_start(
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
pub(super) fn linear_least_squares(
    terms: &[ViewTerms],
    measurements: &[Prepared<'_>],
) -> Option<Point3<f64>> {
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
pub(super) fn normal_equations(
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

pub(super) fn gauss_newton(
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
pub(super) const CONVERGED_CHI2: f64 = 1e-4;

/// Inverse of a symmetric 3×3 information matrix by its adjugate, refusing matrices that are not
/// positive definite (Sylvester's criterion) or too ill-conditioned to invert (the test lives
/// with the two-view kernel, which runs it on lanes).
pub(super) fn inverse_of_information(h: &Matrix3<f64>) -> Result<Matrix3<f64>, LiftError> {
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

pub(super) fn covariance_of(h: Matrix3<f64>) -> Result<Matrix3<f64>, LiftError> {
    let cov = inverse_of_information(&h)?;
    if cov.iter().all(|v| v.is_finite()) {
        Ok(cov)
    } else {
        Err(LiftError::Degenerate("covariance is not finite"))
    }
}

pub(super) fn reprojection_error(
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

pub(super) fn check_in_front(
    measurements: &[Prepared<'_>],
    x: &Point3<f64>,
) -> Result<(), LiftError> {
    for m in measurements {
        if !in_front(m.camera.point_in_camera(x).z) {
            return Err(LiftError::BehindCamera { view: m.view });
        }
    }
    Ok(())
}

/// Classic homogeneous DLT on undistorted pixels, solved by SVD.
pub(super) fn dlt(measurements: &[Prepared<'_>]) -> Result<Point3<f64>, LiftError> {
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
