//! The two backend roles (DESIGN §2) as traits, the typed results of each stage, and the job
//! context every backend call sees (decoded images, cameras, transcript, cancellation).

use std::sync::Mutex;

use crossinstruct_core::camera::Camera;
use crossinstruct_core::domain::Quaternion;
use crossinstruct_core::plan::{Keypoint, PointedPixel, Stage, TranscriptEntry};
use futures::future::BoxFuture;
use serde::{Deserialize, Serialize};

use crate::imaging::Rgb;
use crate::{JobInput, PipelineError, ProgressSink};

/// A keypoint descriptor k_i from the reasoning stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeypointSpec {
    pub label: String,
    #[serde(default)]
    pub metadata: serde_json::Map<String, serde_json::Value>,
}

/// Result of `reasoning`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReasoningOut {
    pub keypoints: Vec<KeypointSpec>,
    /// What the reasoner understood of the task, passed to its later stages.
    pub notes: serde_json::Value,
}

/// Result of `pointing`: `pixels[keypoint][view]`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PointingOut {
    pub pixels: Vec<Vec<Option<PointedPixel>>>,
    /// Apparent size in each view relative to the instruction image (view px per instruction
    /// px), where the pointer knows it.
    pub scales: Vec<Vec<Option<f64>>>,
}

/// Result of `drawing`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DrawingOut {
    /// One 2D trajectory per view, `horizon` points each.
    pub trajectories_2d: Vec<Vec<[f64; 2]>>,
    /// Pixels the drawing placed for keypoints the pointer did not (free-space targets):
    /// `Some(per-view)` replaces that keypoint's pixels.
    pub keypoint_pixels: Vec<Option<Vec<Option<PointedPixel>>>>,
    pub notes: serde_json::Value,
}

/// Result of `orienting`: one orientation and gripper value per step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OrientingOut {
    pub orientations: Vec<Quaternion>,
    pub gripper: Vec<f64>,
}

/// Everything a backend may look at while planning one job.
pub struct Context<'s> {
    pub input: &'s JobInput,
    pub cameras: Vec<Camera>,
    pub views: Vec<Rgb>,
    pub instructions: Vec<Rgb>,
    pub sink: &'s dyn ProgressSink,
    pub transcript: Mutex<Vec<TranscriptEntry>>,
}

impl<'s> Context<'s> {
    /// Checks a job's inputs and decodes its images (what [`crate::Pipeline::run`] does first).
    pub fn new(input: &'s JobInput, sink: &'s dyn ProgressSink) -> Result<Self, PipelineError> {
        crate::prepare(input, sink)
    }
}

impl Context<'_> {
    pub fn check_cancelled(&self) -> Result<(), PipelineError> {
        if self.sink.is_cancelled() {
            Err(PipelineError::Cancelled)
        } else {
            Ok(())
        }
    }

    pub fn record(&self, entry: TranscriptEntry) {
        if let Ok(mut t) = self.transcript.lock() {
            t.push(entry);
        }
    }

    /// Records a built-in backend's stage result.
    pub fn record_builtin(
        &self,
        stage: Stage,
        backend: &str,
        request: serde_json::Value,
        response: serde_json::Value,
        started: std::time::Instant,
    ) {
        self.record(TranscriptEntry {
            stage,
            backend: backend.to_string(),
            request,
            response,
            duration_ms: started.elapsed().as_secs_f64() * 1e3,
            cached: false,
        });
    }
}

/// What `drawing` is given.
pub struct DrawInput<'a> {
    pub reasoning: &'a ReasoningOut,
    /// Keypoints with the pointed pixels (empty pixels in `vlm_only`) and lifted positions.
    pub keypoints: &'a [Keypoint],
    pub pointing: Option<&'a PointingOut>,
    pub horizon: usize,
}

/// What `orienting` is given.
pub struct OrientInput<'a> {
    pub reasoning: &'a ReasoningOut,
    pub drawing: &'a DrawingOut,
    pub keypoints: &'a [Keypoint],
    /// Lifted mean per step.
    pub means: &'a [[f64; 3]],
}

/// The reasoning model R: names keypoints, draws trajectories, chooses orientation and gripper.
pub trait Reasoner: Send + Sync {
    fn name(&self) -> String;
    fn reason<'a>(
        &'a self,
        ctx: &'a Context<'_>,
    ) -> BoxFuture<'a, Result<ReasoningOut, PipelineError>>;
    fn draw<'a>(
        &'a self,
        ctx: &'a Context<'_>,
        input: DrawInput<'a>,
    ) -> BoxFuture<'a, Result<DrawingOut, PipelineError>>;
    fn orient<'a>(
        &'a self,
        ctx: &'a Context<'_>,
        input: OrientInput<'a>,
    ) -> BoxFuture<'a, Result<OrientingOut, PipelineError>>;
}

/// The pointing model G: finds every keypoint in every view.
pub trait Pointer: Send + Sync {
    fn name(&self) -> String;
    fn point<'a>(
        &'a self,
        ctx: &'a Context<'_>,
        keypoints: &'a [KeypointSpec],
    ) -> BoxFuture<'a, Result<PointingOut, PipelineError>>;
}
