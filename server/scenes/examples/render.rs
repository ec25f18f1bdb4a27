//! Renders scenes to `target/scenes/` so a person can look at them:
//! `cargo run -p crossinstruct-scenes --example render` writes every task's demonstration scene
//! and its instruction sketch; `-- <task> <seed>` writes one seed's scene as plan input (views,
//! `scene.json`, `truth.json`), to plan a failing eval seed again with `crossinstruct plan`.

use crossinstruct_scenes::fixtures::scene_json;
use crossinstruct_scenes::{Task, generate, instruction};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/scenes");
    let args: Vec<String> = std::env::args().skip(1).collect();
    if let [task, seed] = args.as_slice() {
        let task = Task::parse(task).ok_or_else(|| format!("unknown task {task:?}"))?;
        let seed: u64 = seed.parse()?;
        let scene = generate(task, seed, 2);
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
