//! Planning from files, for `crossinstruct plan --instruction I.json --scene S.json [--mode …]
//! [--out plan.json]`: the instruction JSON is the body of `POST /api/instructions` with
//! `"image": "file.png"` (relative to the JSON's folder) in place of `image_id`; the scene JSON is
//! the body of `POST /api/scenes` with `"image"` per view in place of `image_id`.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crossinstruct_core::camera::CameraCalibration;
use crossinstruct_core::domain::{Stroke, TextLabel, Workspace};
use crossinstruct_core::plan::{Mode, Plan};
use serde::Deserialize;

use crate::http::sha256_hex;
use crate::{
    BackendError, ConfigError, ImageInput, InstructionInput, JobInput, Pipeline, PipelineConfig,
    PipelineError, PlanOptions, Progress, ProgressSink, SceneInput, ViewInput,
};

#[derive(Debug, thiserror::Error)]
pub enum PlanFilesError {
    /// A file is missing or malformed: the message names it.
    #[error("{0}")]
    Input(String),
    /// The backend settings cannot be used. (The message says the setting's error, so it is
    /// no `source` as well: a printed chain would say it twice.)
    #[error("backend configuration: {0}")]
    Config(ConfigError),
    /// A configured backend cannot be set up (same message rule as `Config`).
    #[error("backend configuration: {0}")]
    Backend(BackendError),
    #[error(transparent)]
    Pipeline(#[from] PipelineError),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct InstructionFile {
    #[serde(default)]
    title: String,
    image: String,
    #[serde(default)]
    strokes: Vec<Stroke>,
    #[serde(default)]
    texts: Vec<TextLabel>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SceneFile {
    #[serde(default)]
    #[allow(dead_code)]
    name: String,
    views: Vec<ViewFile>,
    #[serde(default)]
    workspace: Option<Workspace>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ViewFile {
    image: String,
    camera: CameraCalibration,
}

fn read(path: &Path) -> Result<Vec<u8>, PlanFilesError> {
    std::fs::read(path).map_err(|e| PlanFilesError::Input(format!("{}: {e}", path.display())))
}

fn image_at(json_path: &Path, name: &str) -> Result<ImageInput, PlanFilesError> {
    let dir = json_path.parent().unwrap_or(Path::new("."));
    let path: PathBuf = dir.join(name);
    image_input(read(&path)?).ok_or_else(|| {
        PlanFilesError::Input(format!("{}: not a PNG or JPEG image", path.display()))
    })
}

/// An image for the pipeline from PNG or JPEG bytes (`None` when they are neither).
pub fn image_input(bytes: Vec<u8>) -> Option<ImageInput> {
    let dims = image::ImageReader::new(std::io::Cursor::new(&bytes))
        .with_guessed_format()
        .ok()
        .and_then(|r| r.into_dimensions().ok())?;
    Some(ImageInput {
        sha256: sha256_hex(&bytes),
        bytes: Arc::new(bytes),
        width: dims.0,
        height: dims.1,
    })
}

/// An instruction from its JSON (the body of `POST /api/instructions` with `"image"` naming
/// a file in place of `image_id`) and a way to read the image it names.
pub fn instruction_input(
    json: &[u8],
    what: &str,
    image: impl FnOnce(&str) -> Option<Vec<u8>>,
) -> Result<InstructionInput, PlanFilesError> {
    let f: InstructionFile =
        serde_json::from_slice(json).map_err(|e| PlanFilesError::Input(format!("{what}: {e}")))?;
    let bytes = image(&f.image).ok_or_else(|| {
        PlanFilesError::Input(format!("{what}: cannot read its image {}", f.image))
    })?;
    let image = image_input(bytes).ok_or_else(|| {
        PlanFilesError::Input(format!(
            "{what}: its image {} is not a PNG or JPEG",
            f.image
        ))
    })?;
    Ok(InstructionInput {
        title: f.title,
        image,
        sketch: crossinstruct_core::domain::Sketch {
            strokes: f.strokes,
            texts: f.texts,
        },
    })
}

/// Reads fixture-style instruction and scene files into a job.
pub fn load_job_input(
    instructions: &[PathBuf],
    scene: &Path,
    mode: Mode,
    options: PlanOptions,
) -> Result<JobInput, PlanFilesError> {
    let mut ins = Vec::new();
    for path in instructions {
        let dir = path.parent().unwrap_or(Path::new("."));
        let json = read(path)?;
        ins.push(instruction_input(
            &json,
            &path.display().to_string(),
            |name| std::fs::read(dir.join(name)).ok(),
        )?);
    }
    let s: SceneFile = serde_json::from_slice(&read(scene)?)
        .map_err(|e| PlanFilesError::Input(format!("{}: {e}", scene.display())))?;
    let views = s
        .views
        .into_iter()
        .map(|v| {
            Ok(ViewInput {
                image: image_at(scene, &v.image)?,
                camera: v.camera,
            })
        })
        .collect::<Result<Vec<_>, PlanFilesError>>()?;
    Ok(JobInput {
        instructions: ins,
        scene: SceneInput {
            views,
            workspace: s.workspace,
        },
        mode,
        options,
    })
}

/// Prints nothing and is never cancelled: the command line's progress sink.
pub struct Quiet;
impl ProgressSink for Quiet {
    fn report(&self, p: Progress) {
        tracing::info!(
            stage = p.stage.as_str(),
            fraction = p.fraction,
            "{}",
            p.message
        );
    }
    fn is_cancelled(&self) -> bool {
        false
    }
}

/// Plans from files with a given pipeline; writes the plan as pretty JSON to `out` if given.
pub async fn plan_files_with(
    pipeline: &Pipeline,
    instructions: &[PathBuf],
    scene: &Path,
    mode: Mode,
    options: PlanOptions,
    out: Option<&Path>,
) -> Result<Plan, PlanFilesError> {
    let input = load_job_input(instructions, scene, mode, options)?;
    let plan = pipeline.run(&input, &Quiet).await?;
    if let Some(out) = out {
        let text = serde_json::to_string_pretty(&plan)
            .map_err(|e| PlanFilesError::Input(format!("cannot serialise the plan: {e}")))?;
        tokio::fs::write(out, text)
            .await
            .map_err(|e| PlanFilesError::Input(format!("{}: {e}", out.display())))?;
    }
    Ok(plan)
}

/// `crossinstruct plan`: one instruction file, one scene file, backends from the environment.
pub async fn plan_files(
    instruction: &Path,
    scene: &Path,
    mode: Mode,
    out: Option<&Path>,
) -> Result<Plan, PlanFilesError> {
    let config = PipelineConfig::from_env().map_err(PlanFilesError::Config)?;
    let pipeline = Pipeline::new(config).map_err(PlanFilesError::Backend)?;
    plan_files_with(
        &pipeline,
        &[instruction.to_path_buf()],
        scene,
        mode,
        PlanOptions::default(),
        out,
    )
    .await
}
