//! A plan: what the five pipeline stages produced for one job (DESIGN §2), in the shape
//! `GET /api/jobs/{id}/plan` serves. Shared by the pipeline (which writes it), the server (which
//! stores and serves it) and the frontend (which draws it).

use serde::{Deserialize, Serialize};

use crate::trajectory::Waypoint;

/// Planning mode: the full method, or the paper's ablation without the pointing model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    #[default]
    Crossinstruct,
    VlmOnly,
}

/// The pipeline's stages, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    Reasoning,
    Pointing,
    Drawing,
    Lifting,
    Orienting,
}

impl Stage {
    pub const ALL: [Stage; 5] = [
        Stage::Reasoning,
        Stage::Pointing,
        Stage::Drawing,
        Stage::Lifting,
        Stage::Orienting,
    ];

    /// The stage of a wire name (`as_str`'s inverse).
    pub fn parse(name: &str) -> Option<Stage> {
        Stage::ALL.into_iter().find(|s| s.as_str() == name)
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Stage::Reasoning => "reasoning",
            Stage::Pointing => "pointing",
            Stage::Drawing => "drawing",
            Stage::Lifting => "lifting",
            Stage::Orienting => "orienting",
        }
    }

    /// The stages a mode runs (`vlm_only` skips pointing).
    pub fn for_mode(mode: Mode) -> &'static [Stage] {
        match mode {
            Mode::Crossinstruct => &Stage::ALL,
            Mode::VlmOnly => &[
                Stage::Reasoning,
                Stage::Drawing,
                Stage::Lifting,
                Stage::Orienting,
            ],
        }
    }
}

/// A keypoint descriptor k_i from the reasoning stage, with where it was found in each view.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Keypoint {
    /// A short description the pointer can find, e.g. "the red button".
    pub label: String,
    /// Free-form metadata from the reasoner (role in the task, colour, notes).
    #[serde(default)]
    #[cfg_attr(feature = "openapi", schema(value_type = Object))]
    pub metadata: serde_json::Map<String, serde_json::Value>,
    /// One entry per view: the pixel, or `null` where the keypoint is not visible.
    #[serde(default)]
    pub pixels: Vec<Option<PointedPixel>>,
    /// The lifted world position (m), when seen in two or more views.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(value_type = Option<Vec<f64>>, min_items = 3, max_items = 3))]
    pub position: Option<[f64; 3]>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct PointedPixel {
    /// Pixel `[u, v]` (DESIGN §3: origin at the top-left corner of the top-left pixel).
    #[cfg_attr(feature = "openapi", schema(value_type = Vec<f64>, min_items = 2, max_items = 2))]
    pub uv: [f64; 2],
    /// 0..1, how sure the pointer is.
    #[cfg_attr(feature = "openapi", schema(minimum = 0.0, maximum = 1.0))]
    pub confidence: f64,
}

/// One backend call, kept so a reviewer can see why a waypoint is where it is. Images appear by
/// their sha256, never as bytes; API keys never appear.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct TranscriptEntry {
    pub stage: Stage,
    /// e.g. "builtin-reasoner", "openai:o3", "molmo:allenai/Molmo-7B-D-0924".
    pub backend: String,
    #[cfg_attr(feature = "openapi", schema(value_type = Object))]
    pub request: serde_json::Value,
    #[cfg_attr(feature = "openapi", schema(value_type = Object))]
    pub response: serde_json::Value,
    pub duration_ms: f64,
    #[serde(default)]
    pub cached: bool,
}

/// Which backends produced a plan.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Backends {
    pub reasoner: String,
    pub pointer: String,
}

/// The planner's result: the keypoints (label, per-view pixel, lifted position), one 2D
/// trajectory per view, p(τ) as per-step waypoints, the transcript of backend calls, and which
/// backends made it.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Plan {
    pub mode: Mode,
    /// Steps per trajectory (H).
    #[cfg_attr(feature = "openapi", schema(value_type = u32))]
    pub horizon: usize,
    pub keypoints: Vec<Keypoint>,
    /// One 2D trajectory per view, each of `horizon` pixels `[u, v]`.
    #[cfg_attr(feature = "openapi", schema(value_type = Vec<Vec<Vec<f64>>>))]
    pub trajectories_2d: Vec<Vec<[f64; 2]>>,
    /// p(τ): one Gaussian, orientation and gripper state per step.
    pub waypoints: Vec<Waypoint>,
    pub transcript: Vec<TranscriptEntry>,
    pub backends: Backends,
}
