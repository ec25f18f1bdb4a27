//! Shared helpers for the pipeline's tests: the Meta-World fixtures, truth, and a progress sink.
#![allow(dead_code)]

pub mod mock;

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use crossinstruct_core::plan::Mode;
use crossinstruct_pipeline::{JobInput, PlanOptions, Progress, ProgressSink, load_job_input};
use serde_json::Value;

pub const TASKS: [&str; 4] = [
    "button-press-topdown-v3",
    "coffee-push-v3",
    "plate-slide-v3",
    "window-close-v3",
];
pub const SEEDS: [&str; 3] = ["seed101", "seed102", "seed103"];

/// `shared/fixtures/metaworld` beside the repository, or `$CROSSINSTRUCT_FIXTURES`.
pub fn fixtures() -> PathBuf {
    let dir = std::env::var_os("CROSSINSTRUCT_FIXTURES")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/fixtures/metaworld")
        });
    assert!(
        dir.join("MANIFEST.json").exists(),
        "Meta-World fixtures not found at {}: the repository must be checked out beside shared/",
        dir.display()
    );
    dir
}

pub fn job(task: &str, seed: &str, mode: Mode) -> JobInput {
    let root = fixtures();
    load_job_input(
        &[root.join(task).join("demo/instruction.json")],
        &root.join(task).join(seed).join("scene.json"),
        mode,
        PlanOptions::default(),
    )
    .expect("fixture loads")
}

pub fn json(path: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(path).expect("read")).expect("json")
}

pub fn truth_point(task: &str, seed: &str, name: &str) -> [f64; 3] {
    point_of(&fixtures().join(task).join(seed).join("truth.json"), name)
}

/// The position of the truth point `name` in a `truth.json`.
fn point_of(truth: &Path, name: &str) -> [f64; 3] {
    let t = json(truth);
    let p = t["points"]
        .as_array()
        .and_then(|ps| ps.iter().find(|p| p["name"] == name))
        .unwrap_or_else(|| panic!("{} has no truth point {name}", truth.display()));
    let v: Vec<f64> = p["position"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    [v[0], v[1], v[2]]
}

/// (label, pixel, radius) targets for one image of a task.
pub fn pointing_targets(task: &str, image: &str) -> Vec<(String, [f64; 2], f64)> {
    let p = json(&fixtures().join(task).join("pointing.json"));
    let im = p["images"]
        .as_array()
        .unwrap()
        .iter()
        .find(|i| i["image"] == image)
        .unwrap();
    im["targets"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            (
                t["label"].as_str().unwrap().to_string(),
                [
                    t["pixel"][0].as_f64().unwrap(),
                    t["pixel"][1].as_f64().unwrap(),
                ],
                t["radius_px"].as_f64().unwrap(),
            )
        })
        .collect()
}

/// Records progress; cancels after `cancel_after` reports when set.
#[derive(Default)]
pub struct Sink {
    pub reports: Mutex<Vec<Progress>>,
    pub cancel_after: Option<usize>,
}

impl ProgressSink for Sink {
    fn report(&self, p: Progress) {
        self.reports.lock().unwrap().push(p);
    }
    fn is_cancelled(&self) -> bool {
        self.cancel_after
            .is_some_and(|n| self.reports.lock().unwrap().len() >= n)
    }
}

pub fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt()
}

pub fn dist2(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// The repository's own simulator fixtures (`fixtures/sim/<task>`): the task's instruction and
/// layouts rendered by the Meta-World sidecar, each with the simulator's truth.
pub fn sim_fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/sim")
}

/// A layout of `fixtures/sim/<task>/<seed>`, planned with the task's instruction: the
/// repository's own when it has one, else the shared fixtures' demonstration.
pub fn sim_job(task: &str, seed: &str) -> JobInput {
    let root = sim_fixtures().join(task);
    let own = root.join("instruction.json");
    let instruction = if own.exists() {
        own
    } else {
        fixtures().join(task).join("demo/instruction.json")
    };
    load_job_input(
        &[instruction],
        &root.join(seed).join("scene.json"),
        Mode::Crossinstruct,
        PlanOptions::default(),
    )
    .expect("fixture loads")
}

pub fn sim_truth_point(task: &str, seed: &str, name: &str) -> [f64; 3] {
    point_of(
        &sim_fixtures().join(task).join(seed).join("truth.json"),
        name,
    )
}
