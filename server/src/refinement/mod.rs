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
