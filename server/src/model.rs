//! The JSON shapes of the API (DESIGN §5) with their OpenAPI schemas. Core's wire types
//! (strokes, labels, workspaces, modes, plan edits) derive their schemas themselves (core's
//! `openapi` feature). The camera calibration and the plan keep `*Schema` mirrors below: their
//! Rust fields are fixed-size arrays and nalgebra matrices, and the document must state their
//! shapes (`min_items`, row-major 4×4, per-view nullables) that a derive cannot see; parsing
//! always goes through core's serde types.

#![allow(dead_code)] // the *Schema mirrors are read by utoipa's derive, never by code

use crossinstruct_core::camera::CameraCalibration;
use crossinstruct_core::domain::{Stroke, TextLabel, Workspace};
use crossinstruct_core::plan::{Mode, Plan, Stage};
use crossinstruct_pipeline::PlanOptions;
use crossinstruct_refine::refine::Conditioning;
use serde::{Deserialize, Serialize};

use crate::ids::{ImageId, InstructionId, JobId, ReviewId, SceneId};
use utoipa::ToSchema;

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Image {
    #[schema(value_type = String)]
    pub id: ImageId,
    pub width: u32,
    pub height: u32,
    /// Hex SHA-256 of the bytes; an image is stored once per content.
    pub sha256: String,
    pub content_type: String,
    pub size_bytes: u64,
    pub created_at: String,
}

/// `POST /api/instructions` and `PUT /api/instructions/{id}`.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct InstructionBody {
    pub title: String,
    #[schema(value_type = String)]
    pub image_id: ImageId,
    #[serde(default)]
    pub strokes: Vec<Stroke>,
    #[serde(default)]
    pub texts: Vec<TextLabel>,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Instruction {
    #[schema(value_type = String)]
    pub id: InstructionId,
    pub title: String,
    #[schema(value_type = String)]
    pub image_id: ImageId,
    pub strokes: Vec<Stroke>,
    pub texts: Vec<TextLabel>,
    pub created_at: String,
    pub updated_at: String,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ViewBody {
    #[schema(value_type = String)]
    pub image_id: ImageId,
    #[schema(value_type = CameraSchema)]
    pub camera: CameraCalibration,
}

/// `POST /api/scenes`.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SceneBody {
    pub name: String,
    pub views: Vec<ViewBody>,
    #[serde(default)]
    pub workspace: Option<Workspace>,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Scene {
    #[schema(value_type = String)]
    pub id: SceneId,
    pub name: String,
    pub views: Vec<ViewBody>,
    pub workspace: Option<Workspace>,
    pub created_at: String,
}

/// `POST /api/jobs`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct JobRequest {
    /// One or more in-context examples, in order.
    #[schema(value_type = Vec<String>)]
    pub instruction_ids: Vec<InstructionId>,
    #[schema(value_type = String)]
    pub scene_id: SceneId,
    #[serde(default)]
    pub mode: Mode,
    #[serde(default)]
    #[schema(value_type = Option<PlanOptionsSchema>)]
    pub options: Option<PlanOptions>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum JobStatus {
    Queued,
    Running,
    Succeeded,
    Failed,
    Cancelled,
}

impl JobStatus {
    pub fn as_str(self) -> &'static str {
        match self {
            JobStatus::Queued => "queued",
            JobStatus::Running => "running",
            JobStatus::Succeeded => "succeeded",
            JobStatus::Failed => "failed",
            JobStatus::Cancelled => "cancelled",
        }
    }

    pub fn parse(s: &str) -> Option<JobStatus> {
        Some(match s {
            "queued" => JobStatus::Queued,
            "running" => JobStatus::Running,
            "succeeded" => JobStatus::Succeeded,
            "failed" => JobStatus::Failed,
            "cancelled" => JobStatus::Cancelled,
            _ => return None,
        })
    }

    pub fn is_terminal(self) -> bool {
        matches!(
            self,
            JobStatus::Succeeded | JobStatus::Failed | JobStatus::Cancelled
        )
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Job {
    #[schema(value_type = String)]
    pub id: JobId,
    pub status: JobStatus,
    /// The pipeline stage last reported (`reasoning`, `pointing`, …), if any.
    #[schema(value_type = Option<String>)]
    pub stage: Option<Stage>,
    /// Overall fraction done, 0..1.
    pub progress: f64,
    pub message: Option<String>,
    /// Why the job failed (or, while it waits for a retry, why the last attempt failed).
    pub error: Option<String>,
    pub mode: Mode,
    #[schema(value_type = Vec<String>)]
    pub instruction_ids: Vec<InstructionId>,
    #[schema(value_type = String)]
    pub scene_id: SceneId,
    pub attempts: u32,
    pub max_attempts: u32,
    pub cancel_requested: bool,
    pub created_at: String,
    pub updated_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
    /// The latest revision of the plan (`null` until the job has succeeded).
    pub revision: Option<u32>,
    /// The review standing of the latest revision (`null` until the job has succeeded).
    pub review_status: Option<ReviewStatus>,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct ImagePage {
    pub items: Vec<Image>,
    pub next_cursor: Option<String>,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct InstructionPage {
    pub items: Vec<Instruction>,
    /// Pass as `cursor` to get the next page; `null` on the last page.
    pub next_cursor: Option<String>,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct ScenePage {
    pub items: Vec<Scene>,
    pub next_cursor: Option<String>,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct JobPage {
    pub items: Vec<Job>,
    pub next_cursor: Option<String>,
}

// ---- reviews and revisions ---------------------------------------------------------------------

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Decision {
    Approve,
    Reject,
}

impl Decision {
    pub fn as_str(self) -> &'static str {
        match self {
            Decision::Approve => "approve",
            Decision::Reject => "reject",
        }
    }

    pub fn parse(s: &str) -> Option<Decision> {
        match s {
            "approve" => Some(Decision::Approve),
            "reject" => Some(Decision::Reject),
            _ => None,
        }
    }
}

/// A revision's standing: its latest review decides.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum ReviewStatus {
    Pending,
    Approved,
    Rejected,
}

impl ReviewStatus {
    pub fn of(latest: Option<Decision>) -> ReviewStatus {
        match latest {
            None => ReviewStatus::Pending,
            Some(Decision::Approve) => ReviewStatus::Approved,
            Some(Decision::Reject) => ReviewStatus::Rejected,
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            ReviewStatus::Pending => "pending",
            ReviewStatus::Approved => "approved",
            ReviewStatus::Rejected => "rejected",
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ReviewBody {
    pub decision: Decision,
    /// Who decides: 1 to 100 characters.
    pub reviewer: String,
    /// Why, up to 4000 characters.
    #[serde(default)]
    pub comment: Option<String>,
    /// The revision reviewed; the latest when omitted.
    #[serde(default)]
    pub revision: Option<u32>,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Review {
    #[schema(value_type = String)]
    pub id: ReviewId,
    #[schema(value_type = String)]
    pub job_id: JobId,
    pub revision: u32,
    pub decision: Decision,
    pub reviewer: String,
    pub comment: Option<String>,
    pub created_at: String,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct ReviewPage {
    pub items: Vec<Review>,
    pub next_cursor: Option<String>,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RevisionBody {
    /// The revision the edits apply to; the latest when omitted.
    #[serde(default)]
    pub parent: Option<u32>,
    /// Who made the edits: 1 to 100 characters.
    pub author: String,
    #[serde(default)]
    pub comment: Option<String>,
    /// 1 to 100 edits, applied in order.
    pub edits: Vec<crate::revise::Edit>,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct RevisionSummary {
    #[schema(value_type = String)]
    pub job_id: JobId,
    /// 1 is the plan the pipeline made; each edit adds one.
    pub revision: u32,
    /// The revision this one was edited from (`null` for revision 1).
    pub parent: Option<u32>,
    pub author: Option<String>,
    pub comment: Option<String>,
    pub edits: Vec<crate::revise::Edit>,
    pub status: ReviewStatus,
    pub latest_review: Option<Review>,
    pub created_at: String,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct RevisionPage {
    pub items: Vec<RevisionSummary>,
    pub next_cursor: Option<String>,
}

/// A revision with its plan.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct RevisionDetail {
    #[serde(flatten)]
    pub summary: RevisionSummary,
    #[schema(value_type = Plan)]
    pub plan: serde_json::Value,
}

// ---- OpenAPI mirrors of core types -------------------------------------------------------------

/// A camera calibration (DESIGN §3).
#[derive(ToSchema)]
#[schema(as = CameraCalibration)]
pub struct CameraSchema {
    width: u32,
    height: u32,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    /// `[k1, k2, p1, p2, k3?]`
    distortion: Option<Vec<f64>>,
    /// 4×4 row-major, `point_in_world = world_from_camera · point_in_camera`.
    world_from_camera: Vec<Vec<f64>>,
    #[schema(value_type = Option<ConventionSchema>)]
    convention: Option<String>,
}

#[derive(ToSchema, Serialize)]
#[schema(as = Convention)]
#[serde(rename_all = "lowercase")]
pub enum ConventionSchema {
    Opencv,
    Opengl,
}

#[derive(ToSchema)]
#[schema(as = PlanOptions)]
pub struct PlanOptionsSchema {
    /// Steps per trajectory H (default 50).
    horizon: Option<u32>,
    /// Pixel standard deviation for drawn trajectories (default 2).
    pixel_sigma: Option<f64>,
    /// Answer identical backend calls from the pipeline's cache (default true).
    use_cache: Option<bool>,
}

/// The `json` export: the plan of one revision with where it came from.
#[derive(ToSchema)]
#[schema(as = PlanExport)]
pub struct PlanExportSchema {
    /// Always `crossinstruct.plan`.
    format: String,
    /// 1 for this layout.
    format_version: u32,
    provenance: crate::export::Provenance,
    plan: Plan,
}

// ---- refinements -------------------------------------------------------------------------------

/// `POST /api/jobs/{id}/refinements`: every field has a default (`crossinstruct refine`'s).
#[derive(Debug, Clone, Default, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RefinementRequest {
    /// The Meta-World v3 task; default: the task of a scene made by `crossinstruct sim scene`.
    pub task: Option<String>,
    /// Training layouts (simulator seeds), planned and sampled for the dataset (default 101–150).
    pub seeds: Option<Vec<u64>>,
    /// Held-back layouts every method is evaluated on (default 201–220); none may be a
    /// training layout.
    pub eval_seeds: Option<Vec<u64>>,
    /// Online simulator steps, for TD3+BC and for TD3 from scratch alike (default 10000).
    pub steps: Option<u64>,
    /// Trajectories drawn from p(τ) per training layout, besides the mean (default 10).
    pub samples: Option<usize>,
    /// The draws' spread relative to p(τ) as lifted: each waypoint's σ is multiplied by it
    /// (default 1; at most 10).
    pub spread: Option<f64>,
    /// TD3+BC's α, the normaliser of the BC weight λ (default 0.1).
    pub lambda: Option<f64>,
    /// Behaviour-cloning updates before anything else (default 3000).
    pub bc_steps: Option<u64>,
    /// Offline TD3+BC updates on the dataset before going online (default 1000).
    pub offline_steps: Option<u64>,
    /// Online steps between evaluations on the held-back layouts (default 2500).
    pub eval_every: Option<u64>,
    /// Width of both hidden layers of every network (default 256).
    pub hidden: Option<usize>,
    /// Seed of the networks' initialisation, sampling and exploration (default 0).
    pub seed: Option<u64>,
    /// What the learned policy acts on: `"residual"` (the observation and the layout's plan; its
    /// action corrects the plan's own) or `"state"` (the observation alone, the whole action;
    /// it needs no plan once trained). Default `"state"`.
    #[schema(value_type = Option<String>)]
    pub conditioning: Option<Conditioning>,
}

/// A refinement's request with every default filled in: what the run uses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RefinementSettings {
    pub task: String,
    pub seeds: Vec<u64>,
    pub eval_seeds: Vec<u64>,
    pub steps: u64,
    pub samples: usize,
    /// Runs stored before the spread existed drew from p(τ) as lifted.
    #[serde(default = "unit_spread")]
    pub spread: f64,
    pub lambda: f64,
    pub bc_steps: u64,
    pub offline_steps: u64,
    pub eval_every: u64,
    pub hidden: usize,
    pub seed: u64,
    /// Runs stored before the choice existed learned residuals on the plan.
    #[serde(default = "residual")]
    #[schema(value_type = String)]
    pub conditioning: Conditioning,
}

fn unit_spread() -> f64 {
    1.0
}

fn residual() -> Conditioning {
    Conditioning::Residual
}

/// One evaluation on the held-back layouts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct RefinementCurvePoint {
    /// `open_loop` and `bc` (measured once, at step 0), `td3_bc` or `td3`.
    pub method: String,
    /// Online simulator steps so far.
    pub env_steps: u64,
    pub updates: u64,
    pub success_rate: f64,
}

/// A refinement of a job: TD3+BC seeded by the plans of the job's instructions, with its
/// baselines, run in the simulator in the background.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Refinement {
    #[schema(value_type = String)]
    pub job_id: JobId,
    /// 1, 2, … per job, in submission order.
    pub n: u32,
    pub status: JobStatus,
    /// Overall fraction done, 0..1.
    pub progress: f64,
    /// What the run is doing now (planning a layout, collecting, training, evaluating).
    pub message: Option<String>,
    pub error: Option<String>,
    pub settings: RefinementSettings,
    /// Every evaluation so far, in the order measured: the open-loop plan and BC (at step 0),
    /// then TD3+BC and TD3 from scratch at every `eval_every` online steps.
    pub curve: Vec<RefinementCurvePoint>,
    /// Once succeeded: success rates on the held-back layouts (`open_loop`, `bc`, `td3`,
    /// `td3_bc`), the curve, the dataset's size, the layouts that could not be planned.
    #[schema(value_type = Option<Object>)]
    pub report: Option<serde_json::Value>,
    /// Once succeeded: where the policy (safetensors) and the dataset (D4RL-style npz) download.
    pub policy_url: Option<String>,
    pub dataset_url: Option<String>,
    pub attempts: u32,
    pub max_attempts: u32,
    pub cancel_requested: bool,
    pub created_at: String,
    pub updated_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct RefinementPage {
    pub items: Vec<Refinement>,
    pub next_cursor: Option<String>,
}
