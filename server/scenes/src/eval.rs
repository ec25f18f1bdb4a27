//! `crossinstruct eval`: the paper's Table I, end to end. For every task and held-out seed it
//! renders the scene, plans with the task's instruction (drawn on the demonstration seed) through
//! the same pipeline the server runs, and judges the plan with the task's kinematic check.

use std::collections::BTreeMap;
use std::num::NonZeroUsize;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use crossinstruct_core::plan::{Mode, Plan};
use crossinstruct_pipeline::{
    ImageInput, InstructionInput, JobInput, Pipeline, PipelineError, PlanOptions, Progress,
    ProgressSink, SceneInput, ViewInput,
};
use serde::{Deserialize, Serialize};

use crate::oracle::{self, Spoil};
use crate::tasks::{Scene, Setting, Task, generate_in, instruction_on};
use crate::{check, world};

#[derive(Debug, Clone)]
pub struct EvalConfig {
    pub tasks: Vec<Task>,
    pub demo_seed: u64,
    pub seeds: Vec<u64>,
    /// Where the scenes are shot.
    pub setting: Setting,
    pub modes: Vec<Mode>,
    pub views: usize,
    /// Plans run at once, each on its own thread.
    pub workers: NonZeroUsize,
}

/// One plan of one task on one seed.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalRow {
    pub task: Task,
    pub mode: Mode,
    pub seed: u64,
    pub success: bool,
    /// Why it failed: the check's reason, or the planner's error.
    pub reason: String,
    /// Mean distance of the plan's lifted keypoints to the nearest ground-truth point, mm.
    pub keypoint_error_mm: Option<f64>,
    /// Each lifted keypoint with the ground-truth point nearest to it: what a failure was
    /// mistaken for.
    #[serde(default)]
    pub keypoints: Vec<KeypointOutcome>,
    pub plan_ms: f64,
}

/// The reference plan of one scene, judged.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct OracleRow {
    pub task: Task,
    pub seed: u64,
    pub success: bool,
    pub reason: String,
}

/// A lifted keypoint of a plan, against the scene's ground truth.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct KeypointOutcome {
    pub label: String,
    /// The ground-truth point nearest to it (an object's name, or `gripper`).
    pub nearest: String,
    pub error_mm: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalReport {
    pub rows: Vec<EvalRow>,
    /// The ceiling: the hand-made reference plan from each scene's ground truth, checked the
    /// same way (`oracle.rs`). Below 1.0 on a task, the check or the scene is at fault.
    #[serde(default)]
    pub oracle: Vec<OracleRow>,
    pub backends: String,
    pub wall_seconds: f64,
}

struct Quiet;

impl ProgressSink for Quiet {
    fn report(&self, _: Progress) {}
    fn is_cancelled(&self) -> bool {
        false
    }
}

fn image_input(png: Vec<u8>, width: u32, height: u32) -> ImageInput {
    use sha2::Digest;
    let sha256 = sha2::Sha256::digest(&png)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    ImageInput {
        bytes: Arc::new(png),
        sha256,
        width,
        height,
    }
}

/// The job the server would run for `task` on `scene`.
pub fn job_input(instruction: &crate::Instruction, scene: &Scene, mode: Mode) -> JobInput {
    let views = scene
        .render_png()
        .into_iter()
        .zip(scene.calibrations())
        .map(|(png, camera)| ViewInput {
            image: image_input(png, camera.width, camera.height),
            camera,
        })
        .collect();
    JobInput {
        instructions: vec![InstructionInput {
            title: instruction.title.clone(),
            image: image_input(
                instruction.image_png.clone(),
                instruction.width,
                instruction.height,
            ),
            sketch: instruction.sketch.clone(),
        }],
        scene: SceneInput {
            views,
            workspace: Some(world::workspace()),
        },
        mode,
        options: PlanOptions::default(),
    }
}

fn keypoint_outcomes(scene: &Scene, plan: &Plan) -> Vec<KeypointOutcome> {
    let truth = scene.truth_points();
    plan.keypoints
        .iter()
        .filter_map(|k| {
            let p = k.position?;
            let (name, d) = truth
                .iter()
                .map(|(name, t)| {
                    let d = ((p[0] - t[0]).powi(2) + (p[1] - t[1]).powi(2) + (p[2] - t[2]).powi(2))
                        .sqrt();
                    (name, d)
                })
                .min_by(|a, b| a.1.total_cmp(&b.1))?;
            Some(KeypointOutcome {
                label: k.label.clone(),
                nearest: name.clone(),
                error_mm: 1000.0 * d,
            })
        })
        .collect()
}

fn mean_error_mm(keypoints: &[KeypointOutcome]) -> Option<f64> {
    (!keypoints.is_empty())
        .then(|| keypoints.iter().map(|k| k.error_mm).sum::<f64>() / keypoints.len() as f64)
}

/// Runs the evaluation on `config.workers` threads; `on_row` sees each result as it comes (for
/// progress output), on the calling thread. Each plan is independent of the others, so the rows
/// are the same whatever the number of workers; the report lists them task by task, seed by seed,
/// mode by mode.
///
/// Every worker drives its plans on the one multi-threaded `runtime`: a service backend's pooled
/// connections are tasks of the runtime that opened them, and must keep running while another
/// worker's plan uses them.
pub fn run(
    config: &EvalConfig,
    pipeline: &Pipeline,
    runtime: &tokio::runtime::Handle,
    backends: String,
    mut on_row: impl FnMut(&EvalRow),
) -> Result<EvalReport, EvalError> {
    let start = Instant::now();
    let instructions: Vec<crate::Instruction> = config
        .tasks
        .iter()
        .map(|&task| instruction_on(task, config.demo_seed))
        .collect();
    // One unit of work is one scene, planned in every mode: it is rendered once.
    let units: Vec<(usize, u64)> = (0..config.tasks.len())
        .flat_map(|t| config.seeds.iter().map(move |&seed| (t, seed)))
        .collect();
    let next = AtomicUsize::new(0);
    let workers = config.workers.get().min(units.len().max(1));
    let mut by_unit: Vec<Vec<EvalRow>> = vec![Vec::new(); units.len()];
    let mut oracle_by_unit: Vec<Option<OracleRow>> = vec![None; units.len()];
    std::thread::scope(|scope| -> Result<(), EvalError> {
        let (sender, receiver) = std::sync::mpsc::channel::<(usize, Judged)>();
        let mut handles = Vec::with_capacity(workers);
        for _ in 0..workers {
            let sender = sender.clone();
            let (units, next, instructions) = (&units, &next, &instructions);
            handles.push(scope.spawn(move || {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&(t, seed)) = units.get(i) else {
                        return;
                    };
                    let task = config.tasks[t];
                    let scene = generate_in(task, seed, config.views, config.setting);
                    let reference = check(&scene, &oracle::plan(&scene, Spoil::NONE));
                    let ceiling = OracleRow {
                        task,
                        seed,
                        success: reference.success,
                        reason: reference.reason,
                    };
                    if sender.send((i, Judged::Ceiling(ceiling))).is_err() {
                        return;
                    }
                    // Rendered and encoded once; only the mode differs between the jobs.
                    let mut input = job_input(&instructions[t], &scene, Mode::Crossinstruct);
                    for &mode in &config.modes {
                        input.mode = mode;
                        let row = runtime
                            .block_on(plan_and_check(pipeline, task, seed, &scene, mode, &input));
                        if sender.send((i, Judged::Plan(row))).is_err() {
                            return;
                        }
                    }
                }
            }));
        }
        drop(sender);
        for (i, row) in receiver {
            match row {
                Judged::Plan(row) => {
                    on_row(&row);
                    by_unit[i].push(row);
                }
                Judged::Ceiling(ceiling) => oracle_by_unit[i] = Some(ceiling),
            }
        }
        for handle in handles {
            handle.join().map_err(|_| EvalError::WorkerPanicked)?;
        }
        Ok(())
    })?;
    Ok(EvalReport {
        rows: by_unit.into_iter().flatten().collect(),
        oracle: oracle_by_unit.into_iter().flatten().collect(),
        backends,
        wall_seconds: start.elapsed().as_secs_f64(),
    })
}

/// What a worker sends back for one scene: the planner's plan judged, or the reference plan's.
enum Judged {
    Plan(EvalRow),
    Ceiling(OracleRow),
}

/// Why an evaluation could not run at all (a failed plan is a row, not an error).
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("an eval worker panicked")]
    WorkerPanicked,
}

/// Plans one job and judges the plan: one row of the report.
async fn plan_and_check(
    pipeline: &Pipeline,
    task: Task,
    seed: u64,
    scene: &Scene,
    mode: Mode,
    input: &JobInput,
) -> EvalRow {
    let t0 = Instant::now();
    let result = pipeline.run(input, &Quiet).await;
    let plan_ms = t0.elapsed().as_secs_f64() * 1000.0;
    match result {
        Ok(plan) => {
            let outcome = check(scene, &plan.waypoints);
            let keypoints = keypoint_outcomes(scene, &plan);
            EvalRow {
                task,
                mode,
                seed,
                success: outcome.success,
                reason: outcome.reason,
                keypoint_error_mm: mean_error_mm(&keypoints),
                keypoints,
                plan_ms,
            }
        }
        Err(e) => EvalRow {
            task,
            mode,
            seed,
            success: false,
            reason: match e {
                PipelineError::Permanent(m) | PipelineError::Transient(m) => {
                    format!("planner: {}", first_clause(&m))
                }
                PipelineError::Cancelled => "cancelled".into(),
            },
            keypoint_error_mm: None,
            keypoints: Vec::new(),
            plan_ms,
        },
    }
}

/// Failure messages often carry numbers; count them by their first clause.
fn first_clause(message: &str) -> String {
    let cut = message.find([':', ';', '(']).unwrap_or(message.len());
    message[..cut].trim().to_string()
}

fn mode_name(mode: Mode) -> &'static str {
    match mode {
        Mode::Crossinstruct => "crossinstruct",
        Mode::VlmOnly => "vlm_only",
    }
}

/// The report in the form of the paper's Table I: tasks × modes, success rate, then the failure
/// reasons counted and the keypoint lifting error.
pub fn table(report: &EvalReport, modes: &[Mode]) -> String {
    let mut out = String::new();
    let header: Vec<String> = modes
        .iter()
        .map(|m| format!("{} success", mode_name(*m)))
        .collect();
    let err_header: Vec<String> = modes
        .iter()
        .map(|m| format!("{} keypoint err mm", mode_name(*m)))
        .collect();
    out.push_str(&format!(
        "| task | {} | oracle (ceiling) | {} |\n",
        header.join(" | "),
        err_header.join(" | ")
    ));
    out.push_str(&format!("|---|{}\n", "---|".repeat(2 * modes.len() + 1)));
    let mut tasks: Vec<Task> = Vec::new();
    for r in &report.rows {
        if !tasks.contains(&r.task) {
            tasks.push(r.task);
        }
    }
    let mut totals: BTreeMap<&str, (usize, usize)> = BTreeMap::new();
    for task in &tasks {
        let mut cells = Vec::new();
        let mut errs = Vec::new();
        for &mode in modes {
            let rows: Vec<&EvalRow> = report
                .rows
                .iter()
                .filter(|r| r.task == *task && r.mode == mode)
                .collect();
            let ok = rows.iter().filter(|r| r.success).count();
            let total = totals.entry(mode_name(mode)).or_default();
            total.0 += ok;
            total.1 += rows.len();
            cells.push(format!(
                "{:.2} ({ok}/{})",
                ok as f64 / rows.len().max(1) as f64,
                rows.len()
            ));
            let e: Vec<f64> = rows.iter().filter_map(|r| r.keypoint_error_mm).collect();
            errs.push(if e.is_empty() {
                "–".into()
            } else {
                format!("{:.1}", e.iter().sum::<f64>() / e.len() as f64)
            });
        }
        let ceiling: Vec<&OracleRow> = report.oracle.iter().filter(|r| r.task == *task).collect();
        let ceiling_ok = ceiling.iter().filter(|r| r.success).count();
        let total = totals.entry("oracle").or_default();
        total.0 += ceiling_ok;
        total.1 += ceiling.len();
        out.push_str(&format!(
            "| {} | {} | {:.2} ({ceiling_ok}/{}) | {} |\n",
            task.name(),
            cells.join(" | "),
            ceiling_ok as f64 / ceiling.len().max(1) as f64,
            ceiling.len(),
            errs.join(" | ")
        ));
    }
    let mean: Vec<String> = modes
        .iter()
        .map(|m| {
            let (ok, n) = totals.get(mode_name(*m)).copied().unwrap_or((0, 0));
            format!("{:.2} ({ok}/{n})", ok as f64 / n.max(1) as f64)
        })
        .collect();
    let (ceiling_ok, ceiling_n) = totals.get("oracle").copied().unwrap_or((0, 0));
    out.push_str(&format!(
        "| **all** | {} | {:.2} ({ceiling_ok}/{ceiling_n}) |{}\n",
        mean.join(" | "),
        ceiling_ok as f64 / ceiling_n.max(1) as f64,
        " |".repeat(modes.len())
    ));

    let mut reasons: BTreeMap<(String, &str, String), usize> = BTreeMap::new();
    for r in report.rows.iter().filter(|r| !r.success) {
        *reasons
            .entry((
                r.task.name().to_string(),
                mode_name(r.mode),
                r.reason.clone(),
            ))
            .or_default() += 1;
    }
    for r in report.oracle.iter().filter(|r| !r.success) {
        *reasons
            .entry((r.task.name().to_string(), "oracle", r.reason.clone()))
            .or_default() += 1;
    }
    if !reasons.is_empty() {
        out.push_str("\nfailures:\n");
        for ((task, mode, reason), n) in reasons {
            out.push_str(&format!("  {task} [{mode}] ×{n}: {reason}\n"));
        }
    }
    let plan_ms: Vec<f64> = report.rows.iter().map(|r| r.plan_ms).collect();
    out.push_str(&format!(
        "\n{} plans in {:.1} s (mean plan {:.0} ms); backends: {}\n",
        plan_ms.len(),
        report.wall_seconds,
        plan_ms.iter().sum::<f64>() / plan_ms.len().max(1) as f64,
        report.backends
    ));
    out
}
