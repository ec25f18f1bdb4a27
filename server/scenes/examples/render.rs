//! Renders scenes to `target/scenes/` so a person can look at them:
//! `cargo run -p crossinstruct-scenes --example render` writes every task's demonstration scene
//! and its instruction sketch; `-- <task> <seed> [lab|varied]` writes one seed's scene (varied
//! unless told) as plan input (views, `scene.json`, `truth.json`), to plan a failing eval seed
//! again with `crossinstruct plan`.

use crossinstruct_scenes::fixtures::scene_json;
use crossinstruct_scenes::{Setting, Task, generate, generate_in, instruction};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/scenes");
    let args: Vec<String> = std::env::args().skip(1).collect();
    if let [task, seed, rest @ ..] = args.as_slice() {
        let task = Task::parse(task).ok_or_else(|| format!("unknown task {task:?}"))?;
        let seed: u64 = seed.parse()?;
        let setting = match rest.first().map(String::as_str) {
            None | Some("varied") => Setting::Varied,
            Some("lab") => Setting::Lab,
            Some(other) => {
                return Err(format!("setting must be lab or varied, got {other:?}").into());
            }
        };
        let scene = generate_in(task, seed, 2, setting);
        let dir = dir.join(format!("{}-{seed}", task.name()));
        std::fs::create_dir_all(&dir)?;
        for (i, png) in scene.render_png().iter().enumerate() {
            std::fs::write(dir.join(format!("view{i}.png")), png)?;
        }
        let (body, truth) = scene_json(&scene, &format!("{} seed {seed}", task.name()));
        std::fs::write(dir.join("scene.json"), serde_json::to_string_pretty(&body)?)?;
        std::fs::write(
            dir.join("truth.json"),
            serde_json::to_string_pretty(&truth)?,
        )?;
        println!("wrote {}", dir.display());
        return Ok(());
    }
    std::fs::create_dir_all(&dir)?;
    for task in Task::ALL {
        let scene = generate(task, 0, 3);
        for (i, png) in scene.render_png().iter().enumerate() {
            std::fs::write(dir.join(format!("{}-view{i}.png", task.name())), png)?;
        }
        let ins = instruction(task);
        std::fs::write(
            dir.join(format!("{}-instruction.json", task.name())),
            serde_json::to_string_pretty(&ins.sketch)?,
        )?;
    }
    println!("wrote {}", dir.display());
    Ok(())
}
