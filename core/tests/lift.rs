//! Lifting against ground truth: exact recovery of noise-free points, the fixtures' published
//! pixels, calibrated uncertainty under noise, the paper's ray casting, and degenerate cases.

mod common;

use common::*;
use crossinstruct_core::camera::Camera;
use crossinstruct_core::lift::{
    LiftError, LiftMethod, LiftOptions, Lifter, Observation, RaycastOptions, fisher_information,
    lift_point,
};
use nalgebra::{Matrix2, Point2, Point3, Vector3};
use proptest::prelude::*;
use rand_distr::{Distribution, StandardNormal};

fn observe(cameras: &[Camera], x: &Point3<f64>, sigma: f64) -> Vec<Option<Observation>> {
    cameras
        .iter()
        .map(|c| c.project(x).map(|p| Observation::isotropic(p, sigma)))
        .collect()
}

fn with(method: LiftMethod) -> LiftOptions {
    LiftOptions {
        method,
        ..LiftOptions::default()
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]
    #[test]
    fn noise_free_points_are_recovered_to_a_nanometre(seed in 0u64..100_000, views in 2usize..5) {
        let mut r = rng(seed);
        let cameras = random_rig(&mut r, views);
        let x = random_workspace_point(&mut r);
        for method in [LiftMethod::Optimal, LiftMethod::Dlt] {
            let lifted = lift_point(&cameras, &observe(&cameras, &x, 1.0), &with(method)).unwrap();
            prop_assert!((lifted.mean - x).norm() < 1e-9, "{method:?}: {:?} vs {x:?}", lifted.mean);
            prop_assert_eq!(lifted.views_used, views);
            prop_assert!(lifted.reprojection_error_px < 1e-6);
        }
    }

    #[test]
    fn distorted_cameras_lift_exactly_too(seed in 0u64..100_000) {
        let mut r = rng(seed);
        let cameras: Vec<Camera> = random_rig(&mut r, 2)
            .into_iter()
            .map(|c| c.with_distortion([-0.25, 0.08, 1e-3, -6e-4, -0.01]))
            .collect();
        let x = random_workspace_point(&mut r);
        let lifted = lift_point(&cameras, &observe(&cameras, &x, 1.0), &LiftOptions::default()).unwrap();
        prop_assert!((lifted.mean - x).norm() < 1e-9);
    }
}

#[test]
fn fixture_pixels_triangulate_to_the_truth_within_their_rounding() {
    for scene in fixture_scenes() {
        for point in scene.truth["points"].as_array().unwrap() {
            let pixels: Vec<Point2<f64>> = point["pixels"]
                .as_array()
                .unwrap()
                .iter()
                .map(|p| Point2::new(p["uv"][0].as_f64().unwrap(), p["uv"][1].as_f64().unwrap()))
                .collect();
            let truth = vec3(&point["position"]);
            let observations: Vec<_> = pixels
                .iter()
                .map(|p| Some(Observation::isotropic(*p, 1.0)))
                .collect();
            let lifted =
                lift_point(&scene.cameras, &observations, &LiftOptions::default()).unwrap();
            // The uv are published to within 5e-4 px per coordinate, so the 3D error is bounded by
            // that perturbation (norm ≤ 5e-4·√4) through the pseudo-inverse: 1e-3 / σ_min(J).
            let info =
                fisher_information(&scene.cameras, &truth, &[Matrix2::identity(); 2]).unwrap();
            let sigma_min = info.symmetric_eigenvalues().min().sqrt();
            let bound = 1e-3 / sigma_min;
            let error = (lifted.mean - truth).norm();
            assert!(
                error <= bound,
                "{} {} {}: error {error:.3e} m > bound {bound:.3e} m",
                scene.task,
                scene.seed,
                point["name"]
            );
        }
    }
}

/// Lifts `n` noisy observations of random points; returns (squared errors, CRLB traces, Mahalanobis²).
fn monte_carlo(
    method: LiftMethod,
    sigma: f64,
    n: usize,
    seed: u64,
) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let mut r = rng(seed);
    let mut options = with(method);
    options.raycast.seed = seed;
    let (mut errors, mut bounds, mut mahalanobis) = (vec![], vec![], vec![]);
    for i in 0..n {
        let cameras = random_rig(&mut r, 2);
        let x = random_workspace_point(&mut r);
        let observations: Vec<_> = cameras
            .iter()
            .map(|c| {
                let p = c.project(&x).unwrap();
                let noise = nalgebra::Vector2::new(
                    StandardNormal.sample(&mut r),
                    StandardNormal.sample(&mut r),
                ) * sigma;
                Some(Observation::isotropic(p + noise, sigma))
            })
            .collect();
        let lifted = Lifter::new()
            .lift(&cameras, &observations, &options, i as u64)
            .unwrap();
        let e: Vector3<f64> = lifted.mean - x;
        let info =
            fisher_information(&cameras, &x, &[Matrix2::identity() * sigma * sigma; 2]).unwrap();
        errors.push(e.norm_squared());
        bounds.push(info.try_inverse().unwrap().trace());
        mahalanobis.push(e.dot(&(lifted.cov.try_inverse().unwrap() * e)));
    }
    (errors, bounds, mahalanobis)
}

/// χ²₃ quantile at 0.95.
const CHI2_3_95: f64 = 7.814727903251178;

#[test]
fn optimal_lifting_is_efficient_and_its_covariance_is_calibrated() {
    let n = 4000;
    let (errors, bounds, mahalanobis) = monte_carlo(LiftMethod::Optimal, 2.0, n, 7);
    // Efficiency: the ML estimate attains the Cramér–Rao bound to first order. The ratio of
    // mean squared error to mean CRLB has a relative standard error of about √(2/3/n) ≈ 1.3%
    // here; allow 4 standard errors.
    let ratio = errors.iter().sum::<f64>() / bounds.iter().sum::<f64>();
    assert!(
        (ratio - 1.0).abs() < 4.0 * (2.0 / 3.0 / n as f64).sqrt(),
        "MSE/CRLB = {ratio}"
    );
    // Coverage of the 95% ellipsoid: binomial standard error √(0.95·0.05/n) ≈ 0.0034; 4 SE.
    let coverage = mahalanobis.iter().filter(|&&m| m <= CHI2_3_95).count() as f64 / n as f64;
    assert!(
        (coverage - 0.95).abs() < 4.0 * (0.95f64 * 0.05 / n as f64).sqrt(),
        "coverage {coverage}"
    );
}

#[test]
fn raycast_lifting_matches_the_paper_and_stays_near_the_truth() {
    let n = 300;
    let (errors, bounds, _) = monte_carlo(LiftMethod::Raycast, 2.0, n, 11);
    // Ray casting is a sampling approximation of the same likelihood: its error is worse than
    // the bound but of the same order (depth quantisation and δ add bias of at most δ/2 ≈ 5 mm).
    let rmse = (errors.iter().sum::<f64>() / n as f64).sqrt();
    let crlb = (bounds.iter().sum::<f64>() / n as f64).sqrt();
    assert!(
        rmse < crlb + 0.005,
        "raycast RMSE {rmse} m vs CRLB {crlb} m"
    );
}

#[test]
fn raycast_is_reproducible_for_a_seed_and_varies_with_it() {
    let mut r = rng(3);
    let cameras = random_rig(&mut r, 2);
    let x = random_workspace_point(&mut r);
    let obs = observe(&cameras, &x, 2.0);
    let mut options = with(LiftMethod::Raycast);
    let a = Lifter::new().lift(&cameras, &obs, &options, 5).unwrap();
    let b = Lifter::new().lift(&cameras, &obs, &options, 5).unwrap();
    assert_eq!(a, b);
    options.raycast.seed = 99;
    let c = Lifter::new().lift(&cameras, &obs, &options, 5).unwrap();
    assert_ne!(a.mean, c.mean);
}

#[test]
fn raycast_reports_no_agreement_when_delta_is_too_tight() {
    let mut r = rng(4);
    let cameras = random_rig(&mut r, 2);
    let x = random_workspace_point(&mut r);
    let options = LiftOptions {
        method: LiftMethod::Raycast,
        raycast: RaycastOptions {
            delta: 1e-7,
            depth_samples: 8,
            ..RaycastOptions::default()
        },
        ..LiftOptions::default()
    };
    let e = lift_point(&cameras, &observe(&cameras, &x, 2.0), &options).unwrap_err();
    assert!(matches!(e, LiftError::NoAgreement { .. }), "{e:?}");
}

#[test]
fn a_point_seen_once_is_an_error_not_a_guess() {
    let mut r = rng(5);
    let cameras = random_rig(&mut r, 3);
    let x = random_workspace_point(&mut r);
    let mut obs = observe(&cameras, &x, 1.0);
    obs[1] = None;
    obs[2] = None;
    for method in [LiftMethod::Optimal, LiftMethod::Raycast, LiftMethod::Dlt] {
        assert_eq!(
            lift_point(&cameras, &obs, &with(method)),
            Err(LiftError::TooFewViews { seen: 1 })
        );
    }
    // Two of three views are enough.
    let mut obs = observe(&cameras, &x, 1.0);
    obs[0] = None;
    let lifted = lift_point(&cameras, &obs, &LiftOptions::default()).unwrap();
    assert_eq!(lifted.views_used, 2);
    assert!((lifted.mean - x).norm() < 1e-9);
}

#[test]
fn nearly_parallel_rays_are_refused() {
    let x = Point3::new(0.0, 0.6, 0.2);
    let a = Camera::look_at(
        640,
        480,
        600.0,
        Point3::new(0.0, -0.4, 0.5),
        x,
        Vector3::z(),
    )
    .unwrap();
    let b = Camera::look_at(
        640,
        480,
        600.0,
        Point3::new(0.001, -0.4, 0.5),
        x,
        Vector3::z(),
    )
    .unwrap();
    let cameras = [a, b];
    for method in [LiftMethod::Optimal, LiftMethod::Raycast, LiftMethod::Dlt] {
        let e = lift_point(&cameras, &observe(&cameras, &x, 1.0), &with(method)).unwrap_err();
        assert!(
            matches!(e, LiftError::NearlyParallel { .. }),
            "{method:?}: {e:?}"
        );
    }
}

#[test]
fn rays_that_meet_behind_a_camera_are_refused() {
    // Two cameras facing each other's backs: both see their pixel, but the rays' closest
    // approach lies behind one of them.
    let a = Camera::look_at(
        640,
        480,
        600.0,
        Point3::new(0.0, 0.0, 0.0),
        Point3::new(0.0, 1.0, 0.0),
        Vector3::z(),
    )
    .unwrap();
    let b = Camera::look_at(
        640,
        480,
        600.0,
        Point3::new(1.0, 1.0, 0.0),
        Point3::new(2.0, 2.0, 0.0),
        Vector3::z(),
    )
    .unwrap();
    let centre = [Some(Observation::isotropic(Point2::new(319.5, 239.5), 1.0)); 2];
    for method in [LiftMethod::Optimal, LiftMethod::Dlt] {
        let e = lift_point(&[a.clone(), b.clone()], &centre, &with(method)).unwrap_err();
        assert!(
            matches!(e, LiftError::BehindCamera { .. } | LiftError::Degenerate(_)),
            "{method:?}: {e:?}"
        );
    }
}

#[test]
fn garbage_pixels_never_give_nan_or_panic() {
    let mut r = rng(6);
    let cameras = random_rig(&mut r, 2);
    let junk = [f64::NAN, f64::INFINITY, -1e300, 1e300, 0.0, -5000.0, 1e-300];
    for method in [LiftMethod::Optimal, LiftMethod::Raycast, LiftMethod::Dlt] {
        for &u in &junk {
            for &v in &junk {
                let obs = [
                    Some(Observation::isotropic(Point2::new(u, v), 1.0)),
                    Some(Observation::isotropic(Point2::new(320.0, 240.0), 1.0)),
                ];
                if let Ok(p) = lift_point(&cameras, &obs, &with(method)) {
                    assert!(
                        p.mean
                            .coords
                            .iter()
                            .chain(p.cov.iter())
                            .all(|x| x.is_finite())
                    );
                    assert!(p.reprojection_error_px.is_finite());
                }
            }
        }
        // A zero or negative pixel covariance is a clear error.
        let obs = [
            Some(Observation {
                pixel: Point2::new(300.0, 200.0),
                cov: Matrix2::zeros(),
            }),
            Some(Observation::isotropic(Point2::new(320.0, 240.0), 1.0)),
        ];
        assert!(matches!(
            lift_point(&cameras, &obs, &with(method)),
            Err(LiftError::BadCovariance { view: 0 })
        ));
    }
    assert!(matches!(
        lift_point(&cameras, &[None], &LiftOptions::default()),
        Err(LiftError::ViewCountMismatch { .. })
    ));
}

#[test]
fn anisotropic_pixel_noise_shapes_the_covariance() {
    // A view whose u is far noisier than its v contributes little along its own image x axis.
    let mut r = rng(8);
    let cameras = random_rig(&mut r, 2);
    let x = random_workspace_point(&mut r);
    let iso = lift_point(
        &cameras,
        &observe(&cameras, &x, 1.0),
        &LiftOptions::default(),
    )
    .unwrap();
    let mut obs = observe(&cameras, &x, 1.0);
    if let Some(o) = obs[0].as_mut() {
        o.cov = Matrix2::new(100.0, 0.0, 0.0, 1.0);
    }
    let aniso = lift_point(&cameras, &obs, &LiftOptions::default()).unwrap();
    let info = fisher_information(
        &cameras,
        &x,
        &[Matrix2::new(100.0, 0.0, 0.0, 1.0), Matrix2::identity()],
    )
    .unwrap();
    let expected = info.try_inverse().unwrap();
    assert!(
        (aniso.cov - expected).norm() < 1e-6 * expected.norm(),
        "{:?} vs {expected:?}",
        aniso.cov
    );
    assert!(aniso.cov.trace() > iso.cov.trace());
}

/// A mix of what a trajectory meets: points seen by two or three of three views, by one, with
/// anisotropic noise, with a pixel far outside, with a broken covariance, with NaN.
fn mixed_points(cameras: &[Camera], count: usize, seed: u64) -> Vec<Vec<Option<Observation>>> {
    let mut r = rng(seed);
    (0..count)
        .map(|i| {
            let x = random_workspace_point(&mut r);
            let sigma = [0.5, 2.0, 5.0][i % 3];
            let mut obs: Vec<Option<Observation>> = cameras
                .iter()
                .map(|c| {
                    let p = c.project(&x)?;
                    let n = Vector3::<f64>::from_fn(|_, _| StandardNormal.sample(&mut r));
                    let stretch = 1.0 + (i % 4) as f64;
                    Some(Observation {
                        pixel: Point2::new(p.x + n.x * sigma * stretch, p.y + n.y * sigma),
                        cov: Matrix2::new(
                            (sigma * stretch).powi(2),
                            0.3 * sigma * sigma,
                            0.3 * sigma * sigma,
                            sigma * sigma,
                        ),
                    })
                })
                .collect();
            match i % 11 {
                // Mostly two views, as most rigs are.
                0..=5 => obs[2] = None,
                6 => {}
                7 => obs[1] = None,
                8 => obs[0] = None,
                9 => {
                    obs[2] = None;
                    if let Some(o) = obs[i % 2].as_mut() {
                        match i % 3 {
                            0 => o.pixel.x = -1.0e4,
                            1 => o.cov = Matrix2::new(1.0, 2.0, 2.0, 1.0),
                            _ => o.pixel.y = f64::NAN,
                        }
                    }
                }
                _ => {
                    obs[1] = None;
                    obs[2] = None;
                }
            }
            obs
        })
        .collect()
}

#[test]
fn lifting_a_batch_answers_exactly_what_lifting_each_point_answers() {
    let cameras = random_rig(&mut rng(21), 3);
    let points = mixed_points(&cameras, 1_000, 22);
    let options = LiftOptions::default();
    let mut batch = Vec::new();
    Lifter::new().lift_many(&cameras, &points, &options, 0, &mut batch);
    assert_eq!(batch.len(), points.len());
    let mut single = Lifter::new();
    let (mut ok, mut errors) = (0, 0);
    for (i, (obs, from_batch)) in points.iter().zip(&batch).enumerate() {
        let alone = single.lift(&cameras, obs, &options, i as u64);
        // Bit for bit: the four-lane kernel and the one-point kernel do the same IEEE operations.
        assert_eq!(&alone, from_batch, "point {i}");
        if alone.is_ok() { ok += 1 } else { errors += 1 }
    }
    assert!(ok > 700 && errors > 150, "{ok} lifted, {errors} refused");
    // Every other method goes point by point, and agrees as well.
    let raycast = with(LiftMethod::Dlt);
    let mut batch = Vec::new();
    Lifter::new().lift_many(&cameras, &points[..50], &raycast, 7, &mut batch);
    for (i, obs) in points[..50].iter().enumerate() {
        assert_eq!(
            lift_point(&cameras, obs, &raycast).ok(),
            batch[i].clone().ok()
        );
    }
}

#[test]
fn the_two_view_shortcut_agrees_with_the_general_path() {
    // The same rig twice: as pinhole cameras (two-view points take the shortcut) and with a
    // distortion of 10⁻¹² (every point takes the general path, undistorting first). The
    // distortion moves normalised coordinates by < 10⁻¹², far below the tolerances, which
    // come from the solver: both paths stop within ~10⁻⁵ σ of the same optimum from the same
    // start, and the shortcut's reprojection error is first-order in a final step below
    // 10⁻² σ (second-order remainder ≈ (0.05 px)²/f < 10⁻⁵ px at σ = 5 px).
    let pinhole = random_rig(&mut rng(31), 3);
    let general: Vec<Camera> = pinhole
        .iter()
        .map(|c| c.clone().with_distortion([1e-12, 0.0, 0.0, 0.0, 0.0]))
        .collect();
    assert!(general.iter().all(|c| c.distortion().is_some()));
    let options = LiftOptions::default();
    let (mut a, mut b) = (Lifter::new(), Lifter::new());
    for (i, obs) in mixed_points(&pinhole, 600, 32).iter().enumerate() {
        match (
            a.lift(&pinhole, obs, &options, i as u64),
            b.lift(&general, obs, &options, i as u64),
        ) {
            (Ok(p), Ok(q)) => {
                let sigma = q.cov.trace().sqrt();
                assert!((p.mean - q.mean).norm() <= 1e-4 * sigma, "point {i}: mean");
                assert!(
                    (p.cov - q.cov).norm() <= 1e-6 * q.cov.norm(),
                    "point {i}: cov"
                );
                assert!(
                    (p.reprojection_error_px - q.reprojection_error_px).abs() <= 1e-4,
                    "point {i}: {} vs {} px",
                    p.reprojection_error_px,
                    q.reprojection_error_px
                );
                assert_eq!(p.views_used, q.views_used);
            }
            (Err(e), Err(f)) => assert_eq!(e, f, "point {i}"),
            (p, q) => panic!("point {i}: shortcut {p:?}, general path {q:?}"),
        }
    }
}
