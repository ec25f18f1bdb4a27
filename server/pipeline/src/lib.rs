//! The planning pipeline (DESIGN §2): `reasoning → pointing → drawing → lifting → orienting`.
//!
//! The server's job worker and the `crossinstruct plan` command both call [`Pipeline::run`]: the
//! one place where jobs meet planning.

use std::sync::Arc;

use crossinstruct_core::camera::CameraCalibration;
use crossinstruct_core::domain::{Sketch, Workspace};
use crossinstruct_core::plan::{Mode, Plan, Stage};
use serde::{Deserialize, Serialize};

/// An image with its bytes (PNG or JPEG) and identity.
#[derive(Debug, Clone)]
pub struct ImageInput {
    pub bytes: Arc<Vec<u8>>,
    /// Hex sha256 of `bytes`; transcripts name images by it.
    pub sha256: String,
    pub width: u32,
    pub height: u32,
}

/// One in-context example: an image with what the operator drew on it.
#[derive(Debug, Clone)]
pub struct InstructionInput {
    pub title: String,
    pub image: ImageInput,
    pub sketch: Sketch,
}

#[derive(Debug, Clone)]
pub struct ViewInput {
    pub image: ImageInput,
    pub camera: CameraCalibration,
}

/// The new scene: two or more calibrated views.
#[derive(Debug, Clone)]
pub struct SceneInput {
    pub views: Vec<ViewInput>,
    pub workspace: Option<Workspace>,
}

/// Per-job options (the `options` of `POST /api/jobs`); every field has a default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlanOptions {
    /// Steps per trajectory (H).
    pub horizon: usize,
    /// Pixel standard deviation assumed for drawn trajectories and pointed keypoints.
    pub pixel_sigma: f64,
}

impl Default for PlanOptions {
    fn default() -> Self {
        PlanOptions { horizon: 50, pixel_sigma: 2.0 }
    }
}

#[derive(Debug, Clone)]
pub struct JobInput {
    pub instructions: Vec<InstructionInput>,
    pub scene: SceneInput,
    pub mode: Mode,
    pub options: PlanOptions,
}

/// Progress within the pipeline.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    pub stage: Stage,
    /// Overall fraction done, 0..1.
    pub fraction: f64,
    pub message: String,
}

/// Where the pipeline reports progress, and how it learns that the job was cancelled.
pub trait ProgressSink: Send + Sync {
    fn report(&self, progress: Progress);
    fn is_cancelled(&self) -> bool;
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PipelineError {
    /// The inputs cannot be planned (e.g. the sketch could not be understood): retrying will not
    /// help; the message says what to change.
    #[error("{0}")]
    Permanent(String),
    /// A backend was unreachable, overloaded or timed out: retrying later may succeed.
    #[error("{0}")]
    Transient(String),
    #[error("cancelled")]
    Cancelled,
}

/// Backend selection and settings, read from the environment (see the README).
#[derive(Debug, Clone, Default)]
pub struct PipelineConfig {}

impl PipelineConfig {
    pub fn from_env() -> Result<Self, String> {
        Ok(PipelineConfig {})
    }
}

pub struct Pipeline {
    #[allow(dead_code)]
    config: PipelineConfig,
}

impl Pipeline {
    pub fn new(config: PipelineConfig) -> Result<Self, String> {
        Ok(Pipeline { config })
    }

    /// Plans one job.
    pub async fn run(
        &self,
        _input: &JobInput,
        _progress: &dyn ProgressSink,
    ) -> Result<Plan, PipelineError> {
        Err(PipelineError::Permanent("the planning pipeline is being built (issue 4)".into()))
    }
}
