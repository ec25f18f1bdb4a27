//! Trajectories: arc-length resampling, epipolar correspondence of curves drawn at different
//! speeds, sampling from p(τ), and orientation interpolation.

mod common;

use common::*;
use crossinstruct_core::lift::{LiftOptions, Observation, lift_track};
use crossinstruct_core::trajectory::{
    Correspondence, SampleNoise, TrajectoryDistribution, Waypoint, correspond, fundamental_matrix,
    interpolate_orientations, orientation_from_axes, resample, slerp,
};
use nalgebra::{Point3, UnitQuaternion, Vector3};

#[test]
fn resampling_spaces_points_evenly_by_arc_length_and_keeps_the_ends() {
    // An L: 3 units along x then 1 along y, unevenly sampled.
    let l = [[0.0, 0.0], [0.5, 0.0], [3.0, 0.0], [3.0, 0.2], [3.0, 1.0]];
    let out = resample(&l, 5);
    let expected = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [3.0, 1.0]];
    for (a, b) in out.iter().zip(expected) {
        assert!(
            (a[0] - b[0]).abs() < 1e-12 && (a[1] - b[1]).abs() < 1e-12,
            "{out:?}"
        );
    }
    assert_eq!(resample(&[[1.0, 2.0]], 3), vec![[1.0, 2.0]; 3]);
    assert_eq!(resample(&[[1.0, 2.0], [1.0, 2.0]], 2), vec![[1.0, 2.0]; 2]);
    assert!(resample::<2>(&[], 4).is_empty());
}

fn curve_3d(s: f64) -> Point3<f64> {
    // A carry motion: forward, up and over, down again; 0 ≤ s ≤ 1.
    Point3::new(
        -0.2 + 0.4 * s,
        0.5 + 0.2 * s,
        0.05 + 0.25 * (std::f64::consts::PI * s).sin(),
    )
}

fn distance_to_curve(p: &Point3<f64>) -> f64 {
    (0..=20_000)
        .map(|i| (curve_3d(i as f64 / 20_000.0) - p).norm())
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn epipolar_matching_recovers_a_curve_drawn_at_different_speeds() {
    let mut r = rng(21);
    let cameras = random_rig(&mut r, 2);
    // Both views draw the same 3D path with 200 points, view 0 at constant speed, view 1 slowly
    // at first and fast at the end (s = τ³).
    let h = 200;
    let drawn =
        |camera: &crossinstruct_core::camera::Camera, pace: &dyn Fn(f64) -> f64| -> Vec<[f64; 2]> {
            (0..h)
                .map(|i| {
                    let p = camera
                        .project(&curve_3d(pace(i as f64 / (h - 1) as f64)))
                        .unwrap();
                    [p.x, p.y]
                })
                .collect()
        };
    let curves = vec![
        drawn(&cameras[0], &|t| t),
        drawn(&cameras[1], &|t| t * t * t),
    ];
    let lift = |how: Correspondence| {
        let tracks = correspond(&cameras, &curves, h, how);
        let obs: Vec<Vec<Option<Observation>>> = tracks
            .iter()
            .map(|t| {
                t.iter()
                    .map(|p| Some(Observation::isotropic((*p).into(), 1.0)))
                    .collect()
            })
            .collect();
        lift_track(&cameras, &obs, &LiftOptions::default())
            .into_iter()
            .map(|p| {
                p.map(|p| distance_to_curve(&p.mean))
                    .unwrap_or(f64::INFINITY)
            })
            .fold(0.0f64, f64::max)
    };
    let index_error = lift(Correspondence::Index);
    let epipolar_error = lift(Correspondence::Epipolar);
    // Matched along epipolar lines, every lifted point lies on the true curve, to the precision of
    // view 1's polyline: its longest chord (≈ 3/200 of a 0.6 m path) has a sagitta c²/8R ≈ 0.05 mm.
    assert!(
        epipolar_error < 1e-3,
        "epipolar max distance to curve {epipolar_error} m"
    );
    // Paired by index, the mismatched pace puts points centimetres off the curve.
    assert!(
        index_error > 0.02,
        "index max distance to curve {index_error} m"
    );
}

#[test]
fn the_fundamental_matrix_satisfies_the_epipolar_constraint() {
    let mut r = rng(22);
    let cameras = random_rig(&mut r, 2);
    let f = fundamental_matrix(&cameras[0], &cameras[1]);
    for _ in 0..50 {
        let x = random_workspace_point(&mut r);
        let a = cameras[0].project(&x).unwrap();
        let b = cameras[1].project(&x).unwrap();
        let line = f * Vector3::new(a.x, a.y, 1.0);
        let distance = (line.x * b.x + line.y * b.y + line.z) / (line.x.hypot(line.y));
        assert!(
            distance.abs() < 1e-8,
            "point-to-epipolar-line distance {distance} px"
        );
    }
}

fn distribution(h: usize) -> TrajectoryDistribution {
    TrajectoryDistribution {
        waypoints: (0..h)
            .map(|t| {
                let s = t as f64 / (h - 1) as f64;
                Waypoint {
                    t,
                    mean: [s, 0.5, 0.1 + 0.1 * s],
                    cov: [[4e-4, 1e-4, 0.0], [1e-4, 1e-4, 0.0], [0.0, 0.0, 2.5e-5]],
                    orientation: [1.0, 0.0, 0.0, 0.0],
                    gripper: if t > h / 2 { 1.0 } else { 0.0 },
                }
            })
            .collect(),
    }
}

#[test]
fn samples_have_the_plans_mean_and_covariance() {
    let d = distribution(10);
    for noise in [
        SampleNoise::Independent,
        SampleNoise::Correlated { length_scale: 3.0 },
    ] {
        let n = 20_000;
        let samples = d.sample(n, noise, 1);
        for t in [0, 4, 9] {
            let mean: Vector3<f64> = samples
                .iter()
                .map(|s| Vector3::from(s[t]))
                .sum::<Vector3<f64>>()
                / n as f64;
            let cov = samples
                .iter()
                .map(|s| {
                    let e = Vector3::from(s[t]) - mean;
                    e * e.transpose()
                })
                .sum::<nalgebra::Matrix3<f64>>()
                / (n - 1) as f64;
            let target = nalgebra::Matrix3::from_fn(|r, c| d.waypoints[t].cov[r][c]);
            // Standard error of a sample mean: σ/√n; of a sample covariance entry: ≈ σ²√(2/n).
            for axis in 0..3 {
                let sigma = target[(axis, axis)].sqrt();
                assert!(
                    (mean[axis] - d.waypoints[t].mean[axis]).abs()
                        < 5.0 * sigma / (n as f64).sqrt()
                );
            }
            assert!(
                (cov - target).abs().max() < 5.0 * 4e-4 * (2.0 / n as f64).sqrt(),
                "{noise:?} t={t}: {cov:?}"
            );
        }
    }
}

#[test]
fn correlated_samples_are_smoother_than_independent_ones() {
    let d = distribution(50);
    let roughness = |noise| {
        // Mean squared second difference of the deviation from the mean path.
        let samples = d.sample(500, noise, 2);
        let mut total = 0.0;
        for s in &samples {
            for t in 1..49 {
                let dev = |k: usize| Vector3::from(s[k]) - Vector3::from(d.waypoints[k].mean);
                total += (dev(t + 1) - 2.0 * dev(t) + dev(t - 1)).norm_squared();
            }
        }
        total / (500.0 * 48.0)
    };
    let independent = roughness(SampleNoise::Independent);
    let correlated = roughness(SampleNoise::Correlated { length_scale: 5.0 });
    // For a squared-exponential kernel of length ℓ the second difference has variance
    // 6 − 8e^(−1/2ℓ²) + 2e^(−2/ℓ²) ≈ 3/ℓ⁴ per unit variance, against 6 for white noise: at ℓ = 5,
    // about 400× smoother. Ask for 50×.
    assert!(
        correlated * 50.0 < independent,
        "correlated {correlated} vs independent {independent}"
    );
}

/// Real plans' covariances change along the trajectory: here the ellipsoid turns by 90° about z
/// and its two horizontal axes swap length half-way. Correlated samples must stay smooth; a
/// per-step square root that is not continuous in Σ (an eigenvector basis flipping sign or order)
/// would make them as rough as white noise.
#[test]
fn correlated_samples_stay_smooth_when_the_covariance_turns() {
    let h = 50;
    let d = TrajectoryDistribution {
        waypoints: (0..h)
            .map(|t| {
                let s = t as f64 / (h - 1) as f64;
                let r = nalgebra::Rotation3::from_axis_angle(
                    &Vector3::z_axis(),
                    s * std::f64::consts::FRAC_PI_2,
                );
                let c = (std::f64::consts::PI * s).cos();
                let diag = nalgebra::Matrix3::from_diagonal(&Vector3::new(
                    2e-4 + 1e-4 * c,
                    2e-4 - 1e-4 * c,
                    2.5e-5,
                ));
                let cov = r.matrix() * diag * r.matrix().transpose();
                Waypoint {
                    t,
                    mean: [s, 0.5, 0.1],
                    cov: [0, 1, 2].map(|i| [0, 1, 2].map(|j| cov[(i, j)])),
                    orientation: [0.0, 0.0, 0.0, 1.0],
                    gripper: 0.0,
                }
            })
            .collect(),
    };
    let ratio = |noise| {
        // Mean squared second difference of the deviation over its mean square: 6 for white
        // noise; ≈ 3/ℓ⁴ plus the covariance's own change for correlated noise.
        let samples = d.sample(400, noise, 5);
        let (mut second, mut total) = (0.0, 0.0);
        for s in &samples {
            let dev = |k: usize| Vector3::from(s[k]) - Vector3::from(d.waypoints[k].mean);
            for t in 1..h - 1 {
                second += (dev(t + 1) - 2.0 * dev(t) + dev(t - 1)).norm_squared();
                total += dev(t).norm_squared();
            }
        }
        second / total
    };
    let independent = ratio(SampleNoise::Independent);
    let correlated = ratio(SampleNoise::Correlated { length_scale: 5.0 });
    assert!(
        (5.0..7.0).contains(&independent),
        "white noise: {independent}"
    );
    assert!(
        correlated < 0.05,
        "correlated: {correlated} (white noise {independent})"
    );
}

#[test]
fn sampling_is_reproducible_for_a_seed() {
    let d = distribution(20);
    let noise = SampleNoise::Correlated { length_scale: 4.0 };
    assert_eq!(d.sample(3, noise, 9), d.sample(3, noise, 9));
    assert_ne!(d.sample(3, noise, 9), d.sample(3, noise, 10));
}

#[test]
fn slerp_interpolates_on_the_shorter_arc() {
    let a = [0.0, 0.0, 0.0, 1.0];
    let b = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 1.0);
    let b = [b.i, b.j, b.k, b.w];
    let mid = slerp(a, b, 0.5);
    let expected = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.5);
    assert!((mid[2] - expected.k).abs() < 1e-12 && (mid[3] - expected.w).abs() < 1e-12);
    // −b is the same rotation; slerp must not take the long way round.
    let neg_b = b.map(|v| -v);
    let mid2 = slerp(a, neg_b, 0.5);
    let angle = 2.0 * mid2[3].abs().min(1.0).acos();
    assert!((angle - 0.5).abs() < 1e-12, "angle {angle}");

    let keyed = interpolate_orientations(&[(0.0, a), (10.0, b)], 11);
    assert_eq!(keyed.len(), 11);
    let q5 = keyed[5];
    assert!((q5[2] - expected.k).abs() < 1e-12);
}

#[test]
fn orientation_from_axes_points_the_gripper_as_asked() {
    // Top-down grasp, fingers along world x.
    let q = orientation_from_axes(-Vector3::z(), Vector3::x());
    let r = UnitQuaternion::new_normalize(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]));
    assert!((r * Vector3::z() - (-Vector3::z())).norm() < 1e-12);
    assert!((r * Vector3::x() - Vector3::x()).norm() < 1e-12);
    // A degenerate "along" still gives a valid rotation.
    let q = orientation_from_axes(Vector3::x(), Vector3::x());
    assert!((q.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-12);
}
