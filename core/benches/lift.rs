//! Lifting benchmark: accuracy, calibration of the covariance and speed of every method in one
//! run, on the protocol: 20 random two-camera rigs (640×480, f ≈ 600, cameras 0.6–1.5 m
//! from a 0.6 × 0.6 × 0.4 m workspace, 30–90° apart), 10,000 points per noise level, pixel noise
//! σ ∈ {0.5, 2, 5} px. Run with `cargo bench -p crossinstruct-core --bench lift`.
//!
//! Columns: mean and 95th-percentile 3D error; RMSE ÷ Cramér–Rao bound (√ of mean trace of the
//! inverse Fisher information σ⁻²ΣJᵀJ at the true point); fraction of true points inside the
//! method's 95% ellipsoid; failures (errors or non-finite output); points per second on one
//! thread, lifting one point per call and a rig's points in one `Lifter::lift_many` call (the
//! way a trajectory is lifted), and the batch speed as a ratio to the DLT baseline measured in
//! the same run.

use std::hint::black_box;
use std::time::{Duration, Instant};

use crossinstruct_core::camera::Camera;
use crossinstruct_core::lift::{LiftMethod, LiftOptions, Lifter, Observation, fisher_information};
use nalgebra::{Matrix2, Point3, Vector2, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

const RIGS: usize = 20;
const POINTS_PER_RIG: usize = 500;
const CHI2_3_95: f64 = 7.814727903251178;

struct Case {
    rig: usize,
    truth: Point3<f64>,
    observations: [Option<Observation>; 2],
    crlb_trace: f64,
}

fn rig(rng: &mut ChaCha8Rng) -> [Camera; 2] {
    let centre = Point3::new(0.0, 0.6, 0.2);
    let azimuth: f64 = rng.random_range(0.0..std::f64::consts::TAU);
    let separation = rng.random_range(30f64..90.0).to_radians();
    let camera = |rng: &mut ChaCha8Rng, azimuth: f64| {
        let elevation = rng.random_range(20f64..60.0).to_radians();
        // 0.6–1.5 m from the workspace: its half-extent (≈ 0.3 m) beyond that from its centre.
        let distance = rng.random_range(0.6..1.5) + 0.3;
        let offset = Vector3::new(
            azimuth.cos() * elevation.cos(),
            azimuth.sin() * elevation.cos(),
            elevation.sin(),
        );
        let focal = rng.random_range(580.0..620.0);
        Camera::look_at(
            640,
            480,
            focal,
            centre + offset * distance,
            centre,
            Vector3::z(),
        )
        .expect("valid rig")
    };
    [camera(rng, azimuth), camera(rng, azimuth + separation)]
}

fn cases(rigs: &[[Camera; 2]], sigma: f64, seed: u64) -> Vec<Case> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(RIGS * POINTS_PER_RIG);
    for (r, cameras) in rigs.iter().enumerate() {
        while out.len() < (r + 1) * POINTS_PER_RIG {
            let truth = Point3::new(
                rng.random_range(-0.3..0.3),
                rng.random_range(0.3..0.9),
                rng.random_range(0.0..0.4),
            );
            let pixels: Vec<_> = cameras.iter().filter_map(|c| c.project(&truth)).collect();
            if pixels.len() < 2
                || !cameras
                    .iter()
                    .zip(&pixels)
                    .all(|(c, p)| c.contains(*p, 0.0))
            {
                continue;
            }
            let mut noisy = |p: nalgebra::Point2<f64>| {
                let n = Vector2::new(
                    StandardNormal.sample(&mut rng),
                    StandardNormal.sample(&mut rng),
                );
                Some(Observation::isotropic(p + n * sigma, sigma))
            };
            let observations = [noisy(pixels[0]), noisy(pixels[1])];
            let info =
                fisher_information(cameras, &truth, &[Matrix2::identity() * sigma * sigma; 2])
                    .expect("visible");
            let crlb_trace = info.try_inverse().expect("well conditioned").trace();
            out.push(Case {
                rig: r,
                truth,
                observations,
                crlb_trace,
            });
        }
    }
    out
}

struct Row {
    mean_mm: f64,
    p95_mm: f64,
    rmse_over_crlb: f64,
    coverage: f64,
    failures: usize,
    points_per_second: f64,
    batch_points_per_second: f64,
}

fn evaluate(rigs: &[[Camera; 2]], cases: &[Case], options: &LiftOptions) -> Row {
    let mut lifter = Lifter::new();
    let (mut errors, mut sq, mut bound, mut inside, mut failures) =
        (vec![], 0.0, 0.0, 0usize, 0usize);
    for (i, case) in cases.iter().enumerate() {
        match lifter.lift(&rigs[case.rig], &case.observations, options, i as u64) {
            Ok(p)
                if p.mean
                    .coords
                    .iter()
                    .chain(p.cov.iter())
                    .all(|v| v.is_finite()) =>
            {
                let e = p.mean - case.truth;
                errors.push(e.norm() * 1000.0);
                sq += e.norm_squared();
                bound += case.crlb_trace;
                if let Some(inv) = p.cov.try_inverse()
                    && e.dot(&(inv * e)) <= CHI2_3_95
                {
                    inside += 1;
                }
            }
            _ => failures += 1,
        }
    }
    errors.sort_by(f64::total_cmp);
    let n = errors.len().max(1) as f64;
    let p95 = errors
        .get(((errors.len() as f64) * 0.95) as usize)
        .copied()
        .unwrap_or(f64::NAN);

    // Speed: lift every case repeatedly for at least a second of this thread's CPU time. CPU
    // time, not wall time, so that other work on the machine does not count against the method.
    // Once one call per point, once a rig's points in one `lift_many` call (as a trajectory is).
    let speed = |lift_all: &mut dyn FnMut()| {
        let mut lifted = 0usize;
        let start = thread_cpu_seconds();
        let wall = Instant::now();
        while thread_cpu_seconds() - start < 1.0 && wall.elapsed() < Duration::from_secs(30) {
            lift_all();
            lifted += cases.len();
        }
        lifted as f64 / (thread_cpu_seconds() - start)
    };
    let points_per_second = speed(&mut || {
        for (i, case) in cases.iter().enumerate() {
            black_box(
                lifter
                    .lift(
                        &rigs[case.rig],
                        black_box(&case.observations),
                        options,
                        i as u64,
                    )
                    .ok(),
            );
        }
    });
    let per_rig: Vec<(usize, Vec<[Option<Observation>; 2]>)> = cases
        .chunk_by(|a, b| a.rig == b.rig)
        .map(|run| (run[0].rig, run.iter().map(|c| c.observations).collect()))
        .collect();
    let mut out = Vec::with_capacity(POINTS_PER_RIG);
    let batch_points_per_second = speed(&mut || {
        for (rig, points) in &per_rig {
            out.clear();
            lifter.lift_many(&rigs[*rig], black_box(points), options, 0, &mut out);
            black_box(&out);
        }
    });
    Row {
        mean_mm: errors.iter().sum::<f64>() / n,
        p95_mm: p95,
        rmse_over_crlb: (sq / bound).sqrt(),
        coverage: inside as f64 / cases.len() as f64,
        failures,
        points_per_second,
        batch_points_per_second,
    }
}

/// This thread's user + system CPU time from /proc (clock ticks of 10 ms; over ≥ 1 s that is
/// 1% resolution). Falls back to 0 off Linux, which makes the loop run on wall time alone.
fn thread_cpu_seconds() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/thread-self/stat") else {
        return 0.0;
    };
    // Fields after the parenthesised command name; utime and stime are the 14th and 15th fields.
    let rest = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| {
        fields
            .get(i)
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(0.0)
    };
    (ticks(11) + ticks(12)) / 100.0
}

fn main() {
    let mut rng = ChaCha8Rng::seed_from_u64(2509_21107);
    let rigs: Vec<[Camera; 2]> = (0..RIGS).map(|_| rig(&mut rng)).collect();
    // LIFT_BENCH_METHODS=optimal,dlt limits the run (for profiling); the default is all three.
    let only = std::env::var("LIFT_BENCH_METHODS").unwrap_or_default();
    let methods: Vec<(&str, LiftMethod)> = [
        ("optimal", LiftMethod::Optimal),
        ("raycast (paper)", LiftMethod::Raycast),
        ("dlt (baseline)", LiftMethod::Dlt),
    ]
    .into_iter()
    .filter(|(name, _)| only.is_empty() || only.split(',').any(|m| name.starts_with(m.trim())))
    .collect();
    println!(
        "lifting benchmark: {RIGS} two-camera rigs, {} points per σ, one thread",
        RIGS * POINTS_PER_RIG
    );
    println!("raycast: {:?}\n", LiftOptions::default().raycast);
    println!(
        "| σ px | method | mean mm | p95 mm | RMSE/CRLB | in 95% ellipsoid | failures | points/s, per call | points/s, batch | batch ÷ DLT |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for (k, sigma) in [0.5, 2.0, 5.0].into_iter().enumerate() {
        let cases = cases(&rigs, sigma, 100 + k as u64);
        let rows: Vec<(&str, Row)> = methods
            .iter()
            .map(|(name, method)| {
                (
                    *name,
                    evaluate(
                        &rigs,
                        &cases,
                        &LiftOptions {
                            method: *method,
                            ..LiftOptions::default()
                        },
                    ),
                )
            })
            .collect();
        let baseline = rows
            .iter()
            .find(|(n, _)| n.starts_with("dlt"))
            .map(|(_, r)| r.batch_points_per_second)
            .unwrap_or(1.0);
        for (name, r) in &rows {
            println!(
                "| {sigma} | {name} | {:.3} | {:.3} | {:.4} | {:.4} | {} | {:.3e} | {:.3e} | {:.3} |",
                r.mean_mm,
                r.p95_mm,
                r.rmse_over_crlb,
                r.coverage,
                r.failures,
                r.points_per_second,
                r.batch_points_per_second,
                r.batch_points_per_second / baseline
            );
        }
    }
}
