//! Refinement: TD3+BC in the Meta-World simulator, seeded by the plans of a job's instructions
//! (the paper's second half), as the API's background runs and as `crossinstruct refine`.
//!
//! - `settings`: a request with its defaults filled in and checked, and the experiment it sets up;
//! - `planner`: plans each simulator layout with the planning pipeline;
//! - `runner`: the background runner that claims queued refinements, runs them beside the
//!   simulator sidecar it supervises, and records progress, curve and result.

mod planner;
mod runner;
mod settings;

pub use planner::PipelinePlanner;
pub use runner::{RefinementRunner, RunnerSettings, SidecarSource};
pub use settings::{resolve, setup};

/// The name `crossinstruct sim scene` gives a simulator scene: `sim run` reads the layout back
/// from it, and a refinement its default task.
pub fn scene_name(task: &str, seed: u64) -> String {
    format!("meta-world {task} seed {seed}")
}

/// The task and seed of a scene named by [`scene_name`].
pub fn parse_scene_name(name: &str) -> Option<(String, u64)> {
    let rest = name.strip_prefix("meta-world ")?;
    let (task, seed) = rest.split_once(" seed ")?;
    Some((task.to_string(), seed.parse().ok()?))
}
