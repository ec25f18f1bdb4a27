//! Regenerates `fixtures/tasks/` from the generator:
//! `cargo run -p crossinstruct-scenes --example write_fixtures`.

use crossinstruct_scenes::Task;
use crossinstruct_scenes::fixtures::task_files;

fn main() -> std::io::Result<()> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/tasks");
    for task in Task::ALL {
        for file in task_files(task) {
            let path = root.join(&file.path);
            if let Some(dir) = path.parent() {
                std::fs::create_dir_all(dir)?;
            }
            std::fs::write(&path, &file.bytes)?;
        }
    }
    println!("wrote {}", root.display());
    Ok(())
}
