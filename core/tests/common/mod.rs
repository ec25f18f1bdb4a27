//! Shared helpers for the core's tests: synthetic rigs and the Meta-World fixtures.

#![allow(dead_code)]

use std::path::PathBuf;

use crossinstruct_core::camera::{Camera, CameraCalibration};
use nalgebra::{Point3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// `../shared/fixtures/metaworld` beside the repository (a CI clone has `shared/` beside it too).
pub fn fixtures() -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/fixtures/metaworld");
    assert!(
        dir.join("MANIFEST.json").exists(),
        "Meta-World fixtures not found at {}: the repository must be checked out beside shared/",
        dir.display()
    );
    dir
}

pub fn read_json(path: &std::path::Path) -> serde_json::Value {
    let text =
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("parsing {}: {e}", path.display()))
}

pub struct FixtureScene {
    pub task: String,
    pub seed: String,
    pub calibrations: Vec<CameraCalibration>,
    pub cameras: Vec<Camera>,
    pub truth: serde_json::Value,
}

pub const TASKS: [&str; 4] = [
    "button-press-topdown-v3",
    "coffee-push-v3",
    "plate-slide-v3",
    "window-close-v3",
];
pub const SEEDS: [&str; 3] = ["seed101", "seed102", "seed103"];

pub fn fixture_scenes() -> Vec<FixtureScene> {
    let root = fixtures();
    let mut out = Vec::new();
    for task in TASKS {
        for seed in SEEDS {
            let dir = root.join(task).join(seed);
            let scene = read_json(&dir.join("scene.json"));
            let calibrations: Vec<CameraCalibration> = scene["views"]
                .as_array()
                .expect("views")
                .iter()
                .map(|v| serde_json::from_value(v["camera"].clone()).expect("calibration parses"))
                .collect();
            let cameras = calibrations
                .iter()
                .map(|c| Camera::from_calibration(c).expect("fixture calibration is valid"))
                .collect();
            out.push(FixtureScene {
                task: task.into(),
                seed: seed.into(),
                calibrations,
                cameras,
                truth: read_json(&dir.join("truth.json")),
            });
        }
    }
    out
}

pub fn vec3(v: &serde_json::Value) -> Point3<f64> {
    Point3::new(
        v[0].as_f64().unwrap(),
        v[1].as_f64().unwrap(),
        v[2].as_f64().unwrap(),
    )
}

/// A random two-or-more-camera rig looking at a 0.6 × 0.6 × 0.4 m workspace centred at
/// (0, 0.6, 0.2), cameras 0.6–1.5 m from the workspace centre, 640×480, f ≈ 600.
pub fn random_rig(rng: &mut ChaCha8Rng, views: usize) -> Vec<Camera> {
    let centre = Point3::new(0.0, 0.6, 0.2);
    let first_azimuth: f64 = rng.random_range(0.0..std::f64::consts::TAU);
    let separation = rng.random_range(30f64..90.0).to_radians();
    (0..views)
        .map(|k| {
            let azimuth = first_azimuth + separation * k as f64;
            let elevation = rng.random_range(20f64..60.0).to_radians();
            let distance = rng.random_range(0.6..1.5) + 0.3;
            let offset = Vector3::new(
                azimuth.cos() * elevation.cos(),
                azimuth.sin() * elevation.cos(),
                elevation.sin(),
            ) * distance;
            let focal = rng.random_range(560.0..640.0);
            let look = centre
                + Vector3::new(
                    rng.random_range(-0.05..0.05),
                    rng.random_range(-0.05..0.05),
                    rng.random_range(-0.05..0.05),
                );
            Camera::look_at(640, 480, focal, centre + offset, look, Vector3::z()).expect("rig")
        })
        .collect()
}

pub fn random_workspace_point(rng: &mut ChaCha8Rng) -> Point3<f64> {
    Point3::new(
        rng.random_range(-0.3..0.3),
        rng.random_range(0.3..0.9),
        rng.random_range(0.0..0.4),
    )
}

pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}
