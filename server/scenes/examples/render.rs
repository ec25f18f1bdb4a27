//! Renders every task's demonstration scene and its instruction sketch to `target/scenes/` so a
//! person can look at them: `cargo run -p crossinstruct-scenes --example render`.

use crossinstruct_scenes::{Task, generate, instruction};

fn main() -> std::io::Result<()> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/scenes");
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
