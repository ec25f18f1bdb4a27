//! The planning pipeline (DESIGN §2): `reasoning → pointing → drawing → lifting → orienting`.
//!
//! The server's job worker and the `crossinstruct plan` command both call [`Pipeline::run`]: the
//! one place where jobs meet planning. Backends are chosen by [`PipelineConfig`] (environment
//! variables, see [`config`]); the built-in pair is the default and needs no network.

pub mod backend;
pub mod builtin;
pub mod config;
pub mod files;
pub mod http;
pub mod imaging;
pub mod matching;
pub mod molmo;
pub mod openai;
pub mod sketch;

pub use config::{PipelineConfig, PointerKind, ReasonerKind};
pub use files::{PlanFilesError, load_job_input, plan_files, plan_files_with};

use std::sync::Arc;

use backend::{Context, DrawInput, OrientInput, Pointer, Reasoner};
use crossinstruct_core::camera::CameraCalibration;
use crossinstruct_core::domain::{Sketch, Workspace, validate_view_camera};
use crossinstruct_core::lift::{LiftOptions, Observation, lift_track};
use crossinstruct_core::plan::{Backends, Keypoint, Mode, Plan, Stage};
use crossinstruct_core::trajectory::{Correspondence, Waypoint, correspond, resample};
use imaging::Rgb;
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
    /// Answer identical backend calls from the cache (when the pipeline has it enabled).
    pub use_cache: bool,
}

impl Default for PlanOptions {
    fn default() -> Self {
        PlanOptions {
            horizon: 50,
            pixel_sigma: 2.0,
            use_cache: true,
        }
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

pub struct Pipeline {
    config: PipelineConfig,
    reasoner: Box<dyn Reasoner>,
    pointer: Box<dyn Pointer>,
}

/// How far (metres) a lifted waypoint may lie outside the scene's workspace before the plan is
/// refused as not physically meaningful.
const WORKSPACE_MARGIN: f64 = 0.05;

impl Pipeline {
    pub fn new(config: PipelineConfig) -> Result<Self, String> {
        let cache = http::Cache::new(if config.cache {
            config.cache_entries
        } else {
            0
        });
        let reasoner: Box<dyn Reasoner> = match config.reasoner {
            ReasonerKind::Builtin => Box::new(builtin::BuiltinReasoner),
            ReasonerKind::Openai => Box::new(openai::OpenAiReasoner::new(&config, cache.clone())?),
        };
        let pointer: Box<dyn Pointer> = match config.pointer {
            PointerKind::Builtin => Box::new(builtin::BuiltinPointer),
            PointerKind::Molmo => Box::new(molmo::MolmoPointer::new(&config, cache)?),
        };
        Ok(Pipeline {
            config,
            reasoner,
            pointer,
        })
    }

    pub fn config(&self) -> &PipelineConfig {
        &self.config
    }

    /// Plans one job.
    pub async fn run(
        &self,
        input: &JobInput,
        progress: &dyn ProgressSink,
    ) -> Result<Plan, PipelineError> {
        let stages = Stage::for_mode(input.mode);
        let report = |stage: Stage, done: f64, message: String| {
            let index = stages.iter().position(|s| *s == stage).unwrap_or(0) as f64;
            progress.report(Progress {
                stage,
                fraction: ((index + done) / stages.len() as f64).clamp(0.0, 1.0),
                message,
            });
        };
        let ctx = prepare(input, progress)?;
        let h = input.options.horizon;

        // reasoning
        ctx.check_cancelled()?;
        report(
            Stage::Reasoning,
            0.0,
            format!("{} reads the instruction", self.reasoner.name()),
        );
        let reasoning = self.reasoner.reason(&ctx).await?;
        if reasoning.keypoints.is_empty() {
            return Err(PipelineError::Permanent(
                "the reasoner named no keypoints".into(),
            ));
        }
        let mut keypoints: Vec<Keypoint> = reasoning
            .keypoints
            .iter()
            .map(|k| Keypoint {
                label: k.label.clone(),
                metadata: k.metadata.clone(),
                pixels: vec![None; ctx.views.len()],
                position: None,
            })
            .collect();

        // pointing
        let pointing = if input.mode == Mode::Crossinstruct {
            ctx.check_cancelled()?;
            report(
                Stage::Pointing,
                0.0,
                format!(
                    "{} points {} keypoints in {} views",
                    self.pointer.name(),
                    keypoints.len(),
                    ctx.views.len()
                ),
            );
            let out = self.pointer.point(&ctx, &reasoning.keypoints).await?;
            if out.pixels.len() != keypoints.len()
                || out.pixels.iter().any(|p| p.len() != ctx.views.len())
            {
                return Err(PipelineError::Permanent(
                    "the pointer answered for the wrong number of keypoints or views".into(),
                ));
            }
            for (k, px) in keypoints.iter_mut().zip(&out.pixels) {
                k.pixels = px.clone();
                k.position = builtin::lift_keypoint(&ctx, px);
            }
            Some(out)
        } else {
            None
        };

        // drawing
        ctx.check_cancelled()?;
        report(
            Stage::Drawing,
            0.0,
            format!(
                "{} draws the trajectory in every view",
                self.reasoner.name()
            ),
        );
        let drawing = self
            .reasoner
            .draw(
                &ctx,
                DrawInput {
                    reasoning: &reasoning,
                    keypoints: &keypoints,
                    pointing: pointing.as_ref(),
                    horizon: h,
                },
            )
            .await?;
        if drawing.trajectories_2d.len() != ctx.views.len() {
            return Err(PipelineError::Permanent(format!(
                "the reasoner drew {} trajectories for {} views",
                drawing.trajectories_2d.len(),
                ctx.views.len()
            )));
        }
        for (i, px) in drawing.keypoint_pixels.iter().enumerate() {
            if let (Some(px), Some(k)) = (px, keypoints.get_mut(i))
                && px.len() == ctx.views.len()
            {
                k.pixels = px.clone();
                k.position = builtin::lift_keypoint(&ctx, px).or(k.position);
            }
        }
        let trajectories: Vec<Vec<[f64; 2]>> = drawing
            .trajectories_2d
            .iter()
            .map(|t| {
                if t.len() == h {
                    t.clone()
                } else {
                    resample(t, h)
                }
            })
            .collect();

        // lifting
        ctx.check_cancelled()?;
        report(
            Stage::Lifting,
            0.0,
            format!("lifting {h} steps from {} views", ctx.views.len()),
        );
        let started = std::time::Instant::now();
        let means_cov = lift_trajectories(&ctx, &trajectories, h)?;
        ctx.record_builtin(
            Stage::Lifting,
            "core-lifter:optimal",
            serde_json::json!({"horizon": h, "pixel_sigma": input.options.pixel_sigma, "correspondence": "index"}),
            serde_json::json!({"max_reprojection_error_px": means_cov.iter().map(|m| m.2).fold(0.0, f64::max)}),
            started,
        );
        let means: Vec<[f64; 3]> = means_cov.iter().map(|m| m.0).collect();

        // orienting
        ctx.check_cancelled()?;
        report(
            Stage::Orienting,
            0.0,
            format!("{} chooses orientation and gripper", self.reasoner.name()),
        );
        let oriented = self
            .reasoner
            .orient(
                &ctx,
                OrientInput {
                    reasoning: &reasoning,
                    drawing: &drawing,
                    keypoints: &keypoints,
                    means: &means,
                },
            )
            .await?;
        if oriented.orientations.len() != h || oriented.gripper.len() != h {
            return Err(PipelineError::Permanent(format!(
                "orienting gave {} orientations and {} gripper values for {h} steps",
                oriented.orientations.len(),
                oriented.gripper.len()
            )));
        }
        let waypoints = means_cov
            .iter()
            .enumerate()
            .map(|(t, (mean, cov, _))| Waypoint {
                t,
                mean: *mean,
                cov: *cov,
                orientation: normalize_quaternion(oriented.orientations[t]),
                gripper: oriented.gripper[t].clamp(0.0, 1.0),
            })
            .collect();
        progress.report(Progress {
            stage: Stage::Orienting,
            fraction: 1.0,
            message: "plan ready".into(),
        });
        let transcript = ctx.transcript.into_inner().unwrap_or_default();
        Ok(Plan {
            mode: input.mode,
            horizon: h,
            keypoints,
            trajectories_2d: trajectories,
            waypoints,
            transcript,
            backends: Backends {
                reasoner: self.reasoner.name(),
                pointer: if input.mode == Mode::Crossinstruct {
                    self.pointer.name()
                } else {
                    "none".into()
                },
            },
        })
    }
}

/// Checks the inputs and decodes every image once.
pub(crate) fn prepare<'s>(
    input: &'s JobInput,
    sink: &'s dyn ProgressSink,
) -> Result<Context<'s>, PipelineError> {
    let p = |m: String| PipelineError::Permanent(m);
    if input.instructions.is_empty() {
        return Err(p("a job needs at least one instruction".into()));
    }
    if input.scene.views.len() < 2 {
        return Err(p(format!(
            "a scene needs at least 2 calibrated views, got {}",
            input.scene.views.len()
        )));
    }
    let o = &input.options;
    if !(2..=10_000).contains(&o.horizon) {
        return Err(p(format!(
            "options.horizon must be between 2 and 10000, got {}",
            o.horizon
        )));
    }
    if !(o.pixel_sigma.is_finite() && o.pixel_sigma > 0.0 && o.pixel_sigma <= 100.0) {
        return Err(p(format!(
            "options.pixel_sigma must be in (0, 100] px, got {}",
            o.pixel_sigma
        )));
    }
    let mut cameras = Vec::new();
    let mut views = Vec::new();
    for (i, v) in input.scene.views.iter().enumerate() {
        let img = Rgb::decode(&v.image.bytes, &format!("view {i}"))?;
        let cam = validate_view_camera(i, &v.camera, Some((img.width as u32, img.height as u32)))
            .map_err(|e| p(e.to_string()))?;
        cameras.push(cam);
        views.push(img);
    }
    let mut instructions = Vec::new();
    for (i, ins) in input.instructions.iter().enumerate() {
        let img = Rgb::decode(&ins.image.bytes, &format!("instruction {i}"))?;
        ins.sketch
            .validate(img.width as u32, img.height as u32)
            .map_err(|e| p(format!("instruction {i}: {e}")))?;
        instructions.push(img);
    }
    Ok(Context {
        input,
        cameras,
        views,
        instructions,
        sink,
        transcript: std::sync::Mutex::new(Vec::new()),
    })
}

/// One lifted step: mean, covariance (row-major, m²), reprojection error (px).
type LiftedStep = ([f64; 3], [[f64; 3]; 3], f64);

/// The lifting stage: pairs the views' trajectories step by step and lifts each step to a
/// Gaussian; refuses steps that cannot be lifted or land well outside the workspace.
fn lift_trajectories(
    ctx: &Context<'_>,
    trajectories: &[Vec<[f64; 2]>],
    h: usize,
) -> Result<Vec<LiftedStep>, PipelineError> {
    let tracks = correspond(&ctx.cameras, trajectories, h, Correspondence::Index);
    let sigma = ctx.input.options.pixel_sigma;
    let obs: Vec<Vec<Option<Observation>>> = tracks
        .iter()
        .map(|step| {
            step.iter()
                .map(|p| {
                    Some(Observation::isotropic(
                        nalgebra::Point2::new(p[0], p[1]),
                        sigma,
                    ))
                })
                .collect()
        })
        .collect();
    let lifted = lift_track(&ctx.cameras, &obs, &LiftOptions::default());
    let mut out = Vec::with_capacity(h);
    for (t, r) in lifted.into_iter().enumerate() {
        let p = r.map_err(|e| {
            PipelineError::Permanent(format!(
                "step {t} of the drawn trajectories cannot be lifted: {e}"
            ))
        })?;
        let mean = [p.mean.x, p.mean.y, p.mean.z];
        if let Some(ws) = &ctx.input.scene.workspace
            && !ws.contains(mean, WORKSPACE_MARGIN)
        {
            return Err(PipelineError::Permanent(format!(
                "step {t} lifts to ({:.3}, {:.3}, {:.3}) m, more than {WORKSPACE_MARGIN} m outside the workspace {:?}–{:?}: the drawn trajectories do not agree between views",
                mean[0], mean[1], mean[2], ws.min, ws.max
            )));
        }
        let mut cov = [[0.0; 3]; 3];
        for (i, row) in cov.iter_mut().enumerate() {
            for (j, c) in row.iter_mut().enumerate() {
                *c = p.cov[(i, j)];
            }
        }
        out.push((mean, cov, p.reprojection_error_px));
    }
    Ok(out)
}

fn normalize_quaternion(q: [f64; 4]) -> [f64; 4] {
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if n.is_finite() && n > 1e-9 {
        q.map(|v| v / n)
    } else {
        [0.0, 0.0, 0.0, 1.0]
    }
}
