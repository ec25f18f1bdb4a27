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

/// What a keypoint is for in the motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Something acted on (circled, grasped, pushed, pressed).
    #[default]
    Object,
    /// Where something goes.
    Target,
    /// Where the motion starts (the hand, if it is there).
    Start,
    /// A point of the path in free space.
    Via,
}

/// The patch of an instruction image a keypoint looks like.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Exemplar {
    pub instruction: usize,
    /// Centre, instruction pixels.
    pub uv: [f64; 2],
    pub radius_px: f64,
    /// The loop drawn around it, when it was circled: only what is inside is the thing.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub outline: Option<Vec<[f64; 2]>>,
}

/// What the reasoner tells the pointer and the drawing stage about a keypoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct KeypointHints {
    pub role: Role,
    /// Which instruction it was named in.
    pub instruction: usize,
    /// Where it is in that instruction's image, when it is there.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub instruction_uv: Option<[f64; 2]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub exemplar: Option<Exemplar>,
    /// A colour name from the labels.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub colour: Option<String>,
    /// Whether the pointer should look for it (false for points in free space).
    pub point: bool,
    /// The path of the instruction it anchors (built-in reasoner), for messages.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub path: Option<usize>,
}

impl Default for KeypointHints {
    fn default() -> Self {
        KeypointHints {
            role: Role::Object,
            instruction: 0,
            instruction_uv: None,
            exemplar: None,
            colour: None,
            point: true,
            path: None,
        }
    }
}

/// A keypoint descriptor k_i from the reasoning stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeypointSpec {
    pub label: String,
    #[serde(default)]
    pub hints: KeypointHints,
    /// Anything else the reasoner said about it (external reasoners).
    #[serde(default)]
    pub metadata: serde_json::Map<String, serde_json::Value>,
}

impl KeypointSpec {
    /// The metadata a plan shows for this keypoint: the hints, then the reasoner's own notes.
    pub fn plan_metadata(&self) -> serde_json::Map<String, serde_json::Value> {
        let mut out = match serde_json::to_value(&self.hints) {
            Ok(serde_json::Value::Object(m)) => m,
            _ => serde_json::Map::new(),
        };
        for (k, v) in &self.metadata {
            out.entry(k.clone()).or_insert_with(|| v.clone());
        }
        out
    }
}

/// Result of `reasoning`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReasoningOut {
    pub keypoints: Vec<KeypointSpec>,
    /// The built-in reasoner's reading of the sketch, which its drawing stage carries out.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub program: Option<crate::reasoning::Program>,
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
    /// Where in the instruction image the thing it found is (instruction pixels), where the
    /// pointer knows it: the built-in pointer centres an exemplar on the thing that moved next
    /// to an anchor drawn beside it.
    #[serde(default)]
    pub exemplar_uv: Vec<Option<[f64; 2]>>,
    /// Whether each keypoint's anchor lies on a thing bounded in the instruction image (a
    /// region of one colour about the patch's size, or a thin bar), where the pointer knows.
    #[serde(default)]
    pub on_thing: Vec<bool>,
}

/// How the hand moves along the drawn trajectory, when the drawing stage knows: what the
/// orienting stage needs.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Motion {
    /// Gripper per step (0 open, 1 closed).
    pub gripper: Vec<f64>,
    /// The horizontal direction of a push or slide (unit, world frame), when there is one.
    pub push_direction: Option<[f64; 3]>,
}

/// Result of `drawing`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DrawingOut {
    /// One 2D trajectory per view, `horizon` points each.
    pub trajectories_2d: Vec<Vec<[f64; 2]>>,
    /// Pixels the drawing placed for keypoints the pointer did not (free-space targets):
    /// `Some(per-view)` replaces that keypoint's pixels.
    pub keypoint_pixels: Vec<Option<Vec<Option<PointedPixel>>>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motion: Option<Motion>,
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
    /// Which view took each instruction image, found on first use.
    pub registration: std::sync::OnceLock<crate::registration::Registration>,
    /// Each view made ready for matching at full resolution, on first use: pointing and the
    /// drawing stage's look at silhouettes share one.
    pub full_views: Vec<std::sync::OnceLock<std::sync::Arc<crate::pointing::exemplar::Prepared>>>,
}

impl<'s> Context<'s> {
    /// Checks a job's inputs and decodes its images (what [`crate::Pipeline::run`] does first).
    pub fn new(input: &'s JobInput, sink: &'s dyn ProgressSink) -> Result<Self, PipelineError> {
        crate::prepare(input, sink)
    }
}

impl Context<'_> {
    /// Which view, if any, took each instruction image ([`crate::registration`]).
    pub fn registration(&self) -> &crate::registration::Registration {
        self.registration
            .get_or_init(|| crate::registration::Registration::of(&self.instructions, &self.views))
    }

    /// View `v` made ready for matching at full resolution ([`Context::full_views`]).
    pub fn full_view(&self, v: usize) -> std::sync::Arc<crate::pointing::exemplar::Prepared> {
        std::sync::Arc::clone(self.full_views[v].get_or_init(|| {
            std::sync::Arc::new(crate::pointing::exemplar::Prepared::new(&self.views[v], 1))
        }))
    }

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
