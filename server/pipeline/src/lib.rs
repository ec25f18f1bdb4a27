//! The planning pipeline (DESIGN §2): `reasoning → pointing → drawing → lifting → orienting`.
//! Each stage is one module, which also holds the stage's built-in backend:
//!
//! | stage | module | files | what it makes |
//! |---|---|---|---|
//! | reasoning | [`reasoning`] | `reasoning/mod.rs`; the sketch's geometry `sketch.rs`, its words `vocabulary.rs`, the program read from them `program/` | the keypoints of the task (and, built in, what happens along each path) |
//! | pointing | [`pointing`] | `pointing/mod.rs`; appearance matching `exemplar/`, the joint choice across views `choice.rs`, colours `colour.rs`, regions `region.rs` | every keypoint in pixels in every view, or "not visible" |
//! | drawing | [`drawing`] | `drawing/mod.rs`; the instruction's camera `camera.rs`, the path through 3D `transfer.rs`, the hand's motion `motion.rs` | one 2D trajectory per view |
//! | lifting | [`lifting`] | `lifting.rs` | a Gaussian per step in the world frame |
//! | orienting | [`orienting`] | `orienting.rs` | an orientation and a gripper value per step |
//!
//! The network backends are [`openai`] (the reasoner: reasoning, drawing and orienting;
//! `openai/mod.rs`, its schemas and answer readers `openai/answers.rs`) and [`molmo`] (the
//! pointer, `molmo.rs`), over the client in [`http`]. The roles themselves are traits in
//! [`backend`]; [`registration`] finds which view took an instruction image, [`imaging`] is the
//! raster toolkit the backends share, [`files`] plans from files.
//!
//! The server's job worker and the `crossinstruct plan` command both call [`Pipeline::run`]: the
//! one place where jobs meet planning. Backends are chosen by [`PipelineConfig`] (environment
//! variables, see [`config`]); the built-in pair is the default and needs no network.
//!
//! # Errors
//!
//! A run fails with a [`PipelineError`]: `Permanent` (the inputs cannot be planned: the job
//! fails with the message), `Transient` (a backend may answer later: the job is tried again) or
//! `Cancelled`. Its message is what the job's failure shows, and its first clause is the failure
//! label of `crossinstruct eval`. Errors before and below a run are typed:
//!
//! - [`ConfigError`]: a backend setting in the environment cannot be used
//!   ([`PipelineConfig::from_env`]);
//! - [`BackendError`]: a configured network backend cannot be set up ([`Pipeline::new`]);
//! - [`reasoning::SketchError`]: the built-in reasoner cannot read a sketch; a run fails
//!   `Permanent` with every instruction's reason;
//! - [`openai::SchemaProblem`]: an answer breaks its stage's schema; it is sent back to the
//!   model once, and a second broken answer fails the run `Permanent` with the last problem.

pub mod backend;
pub mod config;
pub mod drawing;
pub mod files;
pub mod http;
pub mod imaging;
pub mod lifting;
pub mod molmo;
pub mod openai;
pub mod orienting;
pub mod pointing;
pub mod reasoning;
pub mod registration;

pub use config::{ConfigError, PipelineConfig, PointerKind, ReasonerKind};
pub use files::{PlanFilesError, load_job_input, plan_files, plan_files_with};
pub use http::BackendError;

use std::sync::Arc;

use backend::{
    Context, DrawInput, DrawingOut, OrientInput, OrientingOut, Pointer, PointingOut, Reasoner,
    ReasoningOut,
};
use crossinstruct_core::camera::CameraCalibration;
use crossinstruct_core::domain::{Sketch, Workspace, validate_view_camera};
use crossinstruct_core::plan::{Backends, Keypoint, Mode, Plan, Stage};
use crossinstruct_core::trajectory::{Waypoint, resample};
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

impl PlanOptions {
    /// Most steps a trajectory may have: the one bound the API, the command line and the
    /// pipeline share.
    pub const MAX_HORIZON: usize = 2000;
    pub const MAX_PIXEL_SIGMA: f64 = 100.0;

    /// Checks the options; on failure names the field (`options.horizon`, …) and what is wrong.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        if !(2..=Self::MAX_HORIZON).contains(&self.horizon) {
            return Err((
                "options.horizon",
                format!(
                    "horizon must be between 2 and {} steps, got {}",
                    Self::MAX_HORIZON,
                    self.horizon
                ),
            ));
        }
        if !(self.pixel_sigma.is_finite()
            && self.pixel_sigma > 0.0
            && self.pixel_sigma <= Self::MAX_PIXEL_SIGMA)
        {
            return Err((
                "options.pixel_sigma",
                format!(
                    "pixel_sigma must be in (0, {}] px, got {}",
                    Self::MAX_PIXEL_SIGMA,
                    self.pixel_sigma
                ),
            ));
        }
        Ok(())
    }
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

/// What the stages have produced so far in one run.
#[derive(Default)]
struct Produced {
    reasoning: Option<ReasoningOut>,
    keypoints: Vec<Keypoint>,
    pointing: Option<PointingOut>,
    drawing: Option<DrawingOut>,
    trajectories: Vec<Vec<[f64; 2]>>,
    lifted: Vec<lifting::LiftedStep>,
    oriented: Option<OrientingOut>,
}

impl Pipeline {
    pub fn new(config: PipelineConfig) -> Result<Self, BackendError> {
        let cache = http::Cache::new(if config.cache {
            config.cache_entries
        } else {
            0
        });
        let reasoner: Box<dyn Reasoner> = match config.reasoner {
            ReasonerKind::Builtin => Box::new(reasoning::BuiltinReasoner),
            ReasonerKind::Openai => Box::new(openai::OpenAiReasoner::new(&config, cache.clone())?),
        };
        let pointer: Box<dyn Pointer> = match config.pointer {
            PointerKind::Builtin => Box::new(pointing::BuiltinPointer),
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

    /// Plans one job: the stages of its mode ([`Stage::for_mode`]), in order.
    pub async fn run(
        &self,
        input: &JobInput,
        progress: &dyn ProgressSink,
    ) -> Result<Plan, PipelineError> {
        let stages = Stage::for_mode(input.mode);
        let ctx = prepare(input, progress)?;
        let mut produced = Produced::default();
        for (index, &stage) in stages.iter().enumerate() {
            ctx.check_cancelled()?;
            progress.report(Progress {
                stage,
                fraction: (index as f64 / stages.len() as f64).clamp(0.0, 1.0),
                message: self.describe(stage, &ctx, &produced),
            });
            match stage {
                Stage::Reasoning => self.reasoning(&ctx, &mut produced).await?,
                Stage::Pointing => self.pointing(&ctx, &mut produced).await?,
                Stage::Drawing => self.drawing(&ctx, &mut produced).await?,
                Stage::Lifting => Self::lifting(&ctx, &mut produced)?,
                Stage::Orienting => self.orienting(&ctx, &mut produced).await?,
            }
        }
        progress.report(Progress {
            stage: Stage::Orienting,
            fraction: 1.0,
            message: "plan ready".into(),
        });
        let oriented = produced
            .oriented
            .ok_or_else(|| PipelineError::Permanent("the plan was not oriented".into()))?;
        let waypoints = produced
            .lifted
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
        let transcript = ctx.transcript.into_inner().unwrap_or_default();
        Ok(Plan {
            mode: input.mode,
            horizon: input.options.horizon,
            keypoints: produced.keypoints,
            trajectories_2d: produced.trajectories,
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

    /// The progress message a stage starts with.
    fn describe(&self, stage: Stage, ctx: &Context<'_>, produced: &Produced) -> String {
        match stage {
            Stage::Reasoning => format!("{} reads the instruction", self.reasoner.name()),
            Stage::Pointing => format!(
                "{} points {} keypoints in {} views",
                self.pointer.name(),
                produced.keypoints.len(),
                ctx.views.len()
            ),
            Stage::Drawing => format!(
                "{} draws the trajectory in every view",
                self.reasoner.name()
            ),
            Stage::Lifting => format!(
                "lifting {} steps from {} views",
                ctx.input.options.horizon,
                ctx.views.len()
            ),
            Stage::Orienting => format!("{} chooses orientation and gripper", self.reasoner.name()),
        }
    }

    async fn reasoning(
        &self,
        ctx: &Context<'_>,
        produced: &mut Produced,
    ) -> Result<(), PipelineError> {
        let reasoning = self.reasoner.reason(ctx).await?;
        if reasoning.keypoints.is_empty() {
            return Err(PipelineError::Permanent(
                "the reasoner named no keypoints".into(),
            ));
        }
        produced.keypoints = reasoning
            .keypoints
            .iter()
            .map(|k| Keypoint {
                label: k.label.clone(),
                metadata: k.plan_metadata(),
                pixels: vec![None; ctx.views.len()],
                position: None,
            })
            .collect();
        produced.reasoning = Some(reasoning);
        Ok(())
    }

    async fn pointing(
        &self,
        ctx: &Context<'_>,
        produced: &mut Produced,
    ) -> Result<(), PipelineError> {
        let reasoning = produced
            .reasoning
            .as_ref()
            .ok_or_else(|| PipelineError::Permanent("pointing needs reasoning first".into()))?;
        let out = self.pointer.point(ctx, &reasoning.keypoints).await?;
        if out.pixels.len() != produced.keypoints.len()
            || out.pixels.iter().any(|p| p.len() != ctx.views.len())
        {
            return Err(PipelineError::Permanent(
                "the pointer answered for the wrong number of keypoints or views".into(),
            ));
        }
        for (k, px) in produced.keypoints.iter_mut().zip(&out.pixels) {
            k.pixels = px.clone();
            k.position = lifting::lift_pixels(ctx, px);
        }
        produced.pointing = Some(out);
        Ok(())
    }

    async fn drawing(
        &self,
        ctx: &Context<'_>,
        produced: &mut Produced,
    ) -> Result<(), PipelineError> {
        let h = ctx.input.options.horizon;
        let reasoning = produced
            .reasoning
            .as_ref()
            .ok_or_else(|| PipelineError::Permanent("drawing needs reasoning first".into()))?;
        let drawing = self
            .reasoner
            .draw(
                ctx,
                DrawInput {
                    reasoning,
                    keypoints: &produced.keypoints,
                    pointing: produced.pointing.as_ref(),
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
            if let (Some(px), Some(k)) = (px, produced.keypoints.get_mut(i))
                && px.len() == ctx.views.len()
            {
                k.pixels = px.clone();
                k.position = lifting::lift_pixels(ctx, px).or(k.position);
            }
        }
        produced.trajectories = drawing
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
        produced.drawing = Some(drawing);
        Ok(())
    }

    fn lifting(ctx: &Context<'_>, produced: &mut Produced) -> Result<(), PipelineError> {
        let h = ctx.input.options.horizon;
        let started = std::time::Instant::now();
        produced.lifted = lifting::lift_trajectories(ctx, &produced.trajectories, h)?;
        ctx.record_builtin(
            Stage::Lifting,
            "core-lifter:optimal",
            serde_json::json!({"horizon": h, "pixel_sigma": ctx.input.options.pixel_sigma, "correspondence": "index"}),
            serde_json::json!({"max_reprojection_error_px": produced.lifted.iter().map(|m| m.2).fold(0.0, f64::max)}),
            started,
        );
        Ok(())
    }

    async fn orienting(
        &self,
        ctx: &Context<'_>,
        produced: &mut Produced,
    ) -> Result<(), PipelineError> {
        let h = ctx.input.options.horizon;
        let (Some(reasoning), Some(drawing)) =
            (produced.reasoning.as_ref(), produced.drawing.as_ref())
        else {
            return Err(PipelineError::Permanent(
                "orienting needs reasoning and drawing first".into(),
            ));
        };
        let means: Vec<[f64; 3]> = produced.lifted.iter().map(|m| m.0).collect();
        let oriented = self
            .reasoner
            .orient(
                ctx,
                OrientInput {
                    reasoning,
                    drawing,
                    keypoints: &produced.keypoints,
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
        produced.oriented = Some(oriented);
        Ok(())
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
    input
        .options
        .check()
        .map_err(|(field, detail)| p(format!("{field}: {detail}")))?;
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
    let full_views = views.iter().map(|_| std::sync::OnceLock::new()).collect();
    Ok(Context {
        input,
        cameras,
        full_views,
        views,
        instructions,
        sink,
        transcript: std::sync::Mutex::new(Vec::new()),
        registration: std::sync::OnceLock::new(),
    })
}

fn normalize_quaternion(q: [f64; 4]) -> [f64; 4] {
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if n.is_finite() && n > 1e-9 {
        q.map(|v| v / n)
    } else {
        [0.0, 0.0, 0.0, 1.0]
    }
}
