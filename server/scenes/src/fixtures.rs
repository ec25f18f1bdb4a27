//! The task fixtures as files: each task's instruction (the body of `POST /api/instructions`
//! with `"image": "instruction.png"` in place of `image_id`) and a demo scene (the body of
//! `POST /api/scenes` with `"image"` per view) with its ground truth. They are committed under
//! `fixtures/tasks/`, loaded by the server as demo data, and read by `crossinstruct plan`.

use serde_json::json;

use crate::tasks::{Scene, Setting, Task, generate_in, instruction};
use crate::world;

/// The seed of each task's demo scene: a layout other than the one its instruction is drawn on.
pub const DEMO_SCENE_SEED: u64 = 1;

/// A file of the fixture set: path relative to the fixtures root, and its bytes.
pub struct FixtureFile {
    pub path: String,
    pub bytes: Vec<u8>,
}

fn pretty(value: &serde_json::Value) -> Vec<u8> {
    let mut text = serde_json::to_string_pretty(value).unwrap_or_default();
    text.push('\n');
    text.into_bytes()
}

/// The scene body (with image file names) and its ground truth.
pub fn scene_json(scene: &Scene, name: &str) -> (serde_json::Value, serde_json::Value) {
    let views: Vec<serde_json::Value> = scene
        .calibrations()
        .iter()
        .enumerate()
        .map(|(i, c)| json!({"image": format!("view{i}.png"), "camera": c}))
        .collect();
    let body = json!({"name": name, "views": views, "workspace": world::workspace()});
    let truth = json!({
        "task": scene.task.name(),
        "seed": scene.seed,
        "frame": "robot base; metres; right-handed, z up; table surface at z = 0",
        "objects": scene.objects,
        "points": scene.truth_points().into_iter().map(|(n, p)| json!({"name": n, "position": p})).collect::<Vec<_>>(),
    });
    (body, truth)
}

/// Every file of one task's fixtures.
pub fn task_files(task: Task) -> Vec<FixtureFile> {
    let name = task.name();
    let ins = instruction(task);
    let instruction_body = json!({
        "title": ins.title,
        "image": "instruction.png",
        "strokes": ins.sketch.strokes,
        "texts": ins.sketch.texts,
    });
    // The demo scene is shot in the lab the instruction was drawn in: the same cameras.
    let scene = generate_in(task, DEMO_SCENE_SEED, 2, Setting::Lab);
    let (scene_body, truth) = scene_json(
        &scene,
        &format!("{name} demo scene (seed {DEMO_SCENE_SEED})"),
    );
    let mut files = vec![
        FixtureFile {
            path: format!("{name}/instruction.json"),
            bytes: pretty(&instruction_body),
        },
        FixtureFile {
            path: format!("{name}/instruction.png"),
            bytes: ins.image_png,
        },
        FixtureFile {
            path: format!("{name}/scene/scene.json"),
            bytes: pretty(&scene_body),
        },
        FixtureFile {
            path: format!("{name}/scene/truth.json"),
            bytes: pretty(&truth),
        },
    ];
    for (i, png) in scene.render_png().into_iter().enumerate() {
        files.push(FixtureFile {
            path: format!("{name}/scene/view{i}.png"),
            bytes: png,
        });
    }
    files
}
