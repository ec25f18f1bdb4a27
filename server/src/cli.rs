//! Command-line interface: `crossinstruct <subcommand>`.

use std::io::{Read, Write};

use anyhow::Context;
use clap::{Parser, Subcommand};
use crossinstruct_core::lift_request::LiftRequest;

use std::num::NonZeroUsize;
use std::path::PathBuf;

use crossinstruct_core::plan::Mode;
use crossinstruct_pipeline::{Pipeline, PipelineConfig};
use crossinstruct_scenes::eval::EvalConfig;
use crossinstruct_scenes::{DEMO_SEED, Task};

use crate::config::ServeArgs;

#[derive(Debug, Parser)]
#[command(
    name = "crossinstruct",
    version,
    about = "Sketched instructions to robot motion"
)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,
    /// With no subcommand, `crossinstruct` serves (these are `serve`'s flags).
    #[command(flatten)]
    pub serve: ServeArgs,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Serve the web UI and the REST API (the default).
    Serve(ServeArgs),
    /// Lift per-view pixel tracks to 3D Gaussians: JSON request on stdin, JSON result on stdout.
    Lift,
    /// Plan one job from files, without the server (backends from the environment).
    Plan(PlanArgs),
    /// Run the demo tasks over held-out seeds and print the paper's Table I.
    Eval(EvalArgs),
    /// Write a plan on disk in a robot or dataset format (as `GET /api/jobs/{id}/export`).
    Export(ExportArgs),
    /// Meta-World scenes and plan execution in the simulator (against a running server).
    Sim(crate::sim_cli::SimArgs),
    /// Refine a task's plans by reinforcement learning (TD3+BC seeded by p(τ)), with baselines.
    Refine(crate::refine_cli::RefineArgs),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FormatArg {
    Json,
    Csv,
    Ros2,
    Rlbench,
    Npz,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum EncodingArg {
    Json,
    Yaml,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MessageArg {
    Both,
    Path,
    #[value(name = "multi_dof")]
    MultiDof,
}

#[derive(Debug, clap::Args)]
pub struct ExportArgs {
    /// A plan from `crossinstruct plan`, or a `json` export from the server (which carries its
    /// review status).
    #[arg(long)]
    pub plan: PathBuf,
    #[arg(long, value_enum)]
    pub format: FormatArg,
    /// Where to write; standard output if absent.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write csv, ros2 or rlbench although the plan is not approved.
    #[arg(long)]
    pub allow_unapproved: bool,
    /// ros2: JSON or YAML.
    #[arg(long, value_enum, default_value = "json")]
    pub encoding: EncodingArg,
    /// ros2: both messages, or only one (for `ros2 topic pub`).
    #[arg(long, value_enum, default_value = "both")]
    pub message: MessageArg,
    /// ros2: end-effector speed for `time_from_start` (m/s).
    #[arg(long, default_value_t = 0.1)]
    pub speed: f64,
    /// ros2: rotation speed for `time_from_start` (rad/s).
    #[arg(long, default_value_t = 0.5)]
    pub angular_speed: f64,
    /// ros2: `header.frame_id`.
    #[arg(long, default_value = "world")]
    pub frame_id: String,
    /// npz: trajectories to sample.
    #[arg(long, default_value_t = 100)]
    pub samples: usize,
    /// npz: sampler seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// npz: temporally correlated (smooth) noise instead of independent per step.
    #[arg(long)]
    pub correlated: bool,
    /// npz: length scale of the correlated noise (steps).
    #[arg(long, default_value_t = 5.0)]
    pub length_scale: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ModeArg {
    Crossinstruct,
    VlmOnly,
    Both,
}

impl ModeArg {
    fn modes(self) -> Vec<Mode> {
        match self {
            ModeArg::Crossinstruct => vec![Mode::Crossinstruct],
            ModeArg::VlmOnly => vec![Mode::VlmOnly],
            ModeArg::Both => vec![Mode::Crossinstruct, Mode::VlmOnly],
        }
    }
}

#[derive(Debug, clap::Args)]
pub struct PlanArgs {
    /// Instruction JSON: the body of `POST /api/instructions` with `"image": "file.png"`
    /// (relative to the JSON file) in place of `image_id`, e.g. fixtures/tasks/saw/instruction.json.
    #[arg(long)]
    pub instruction: PathBuf,
    /// Scene JSON: the body of `POST /api/scenes` with `"image"` per view in place of `image_id`.
    #[arg(long)]
    pub scene: PathBuf,
    #[arg(long, value_enum, default_value = "crossinstruct")]
    pub mode: PlanMode,
    /// Where to write the plan (JSON); standard output if absent.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PlanMode {
    Crossinstruct,
    VlmOnly,
}

/// The eval's seed ranges: disjoint, so figures on `test` are measured on scenes no rule of the
/// planner was tuned on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SplitArg {
    Tune,
    Test,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SettingArg {
    Lab,
    Varied,
}

/// The first seed of the test split.
pub const TEST_SEEDS_FROM: u64 = 1001;

#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// Comma-separated task names (default: all ten).
    #[arg(long, value_delimiter = ',')]
    pub tasks: Vec<String>,
    /// The seed whose scene each instruction is drawn on.
    #[arg(long, default_value_t = DEMO_SEED)]
    pub demo_seed: u64,
    /// Which seeds: `test` (1001..=1000+N; no rule was tuned on them: report these) or
    /// `tune` (1..=N, skipping the demo seed; for development).
    #[arg(long, value_enum, default_value = "test")]
    pub split: SplitArg,
    /// Number of seeds per task.
    #[arg(long, default_value_t = 20)]
    pub seeds: u64,
    /// `varied` (cameras turned up to 20° and moved up to 20 cm, other light, calibrations off
    /// by 1–2 px, objects repainted and resized) or `lab` (the cameras and light the
    /// instruction was drawn under).
    #[arg(long, value_enum, default_value = "varied")]
    pub setting: SettingArg,
    #[arg(long, value_enum, default_value = "both")]
    pub mode: ModeArg,
    /// `builtin` (default), or `configured` for the backends set in the environment.
    #[arg(long, default_value = "builtin")]
    pub backends: String,
    /// Cameras per scene (2 or 3).
    #[arg(long, default_value_t = 2)]
    pub views: usize,
    /// Also write every result as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Plans run at once (default: one per CPU core). Results do not depend on it.
    #[arg(long)]
    pub jobs: Option<NonZeroUsize>,
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        None => serve(cli.serve),
        Some(Command::Serve(args)) => serve(args),
        Some(Command::Lift) => lift(std::io::stdin().lock(), std::io::stdout().lock()),
        Some(Command::Plan(args)) => plan(args),
        Some(Command::Eval(args)) => eval(args),
        Some(Command::Export(args)) => export(args),
        Some(Command::Sim(args)) => crate::sim_cli::sim(args),
        Some(Command::Refine(args)) => crate::refine_cli::refine(args),
    }
}

fn export(args: ExportArgs) -> anyhow::Result<()> {
    use crate::export::{Encoding, ExportOptions, Format, PlanExport, Provenance, RosMessage};
    let text = std::fs::read_to_string(&args.plan)
        .with_context(|| format!("cannot read {}", args.plan.display()))?;
    let value: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{} is not JSON", args.plan.display()))?;
    let (plan, provenance) =
        if value.get("format").and_then(|f| f.as_str()) == Some(crate::export::EXPORT_FORMAT) {
            let e: PlanExport = serde_json::from_value(value)
                .with_context(|| format!("{} is not a valid plan export", args.plan.display()))?;
            (e.plan, e.provenance)
        } else {
            let plan: crossinstruct_core::plan::Plan =
                serde_json::from_value(value).with_context(|| {
                    format!(
                        "{} is neither a plan nor a plan export",
                        args.plan.display()
                    )
                })?;
            let provenance = Provenance {
                job_id: None,
                revision: 1,
                parent_revision: None,
                instruction_ids: Vec::new(),
                scene_id: None,
                mode: plan.mode,
                backends: plan.backends.clone(),
                // Planned outside the server: nobody has reviewed it.
                review_status: "pending".into(),
                review: None,
                generator: crate::export::GENERATOR.into(),
            };
            (plan, provenance)
        };
    let format = match args.format {
        FormatArg::Json => Format::Json,
        FormatArg::Csv => Format::Csv,
        FormatArg::Ros2 => Format::Ros2,
        FormatArg::Rlbench => Format::Rlbench,
        FormatArg::Npz => Format::Npz,
    };
    if format.is_robot_facing() && provenance.review_status != "approved" && !args.allow_unapproved
    {
        anyhow::bail!(
            "this plan is {} (not approved); {} is for a robot. Approve it in the server and export \
             it from there, or pass --allow-unapproved",
            provenance.review_status,
            format.as_str()
        );
    }
    let options = ExportOptions {
        encoding: match args.encoding {
            EncodingArg::Json => Encoding::Json,
            EncodingArg::Yaml => Encoding::Yaml,
        },
        message: match args.message {
            MessageArg::Both => RosMessage::Both,
            MessageArg::Path => RosMessage::Path,
            MessageArg::MultiDof => RosMessage::MultiDof,
        },
        speed: args.speed,
        angular_speed: args.angular_speed,
        frame_id: args.frame_id,
        samples: args.samples,
        seed: args.seed,
        correlated: args.correlated,
        length_scale: args.length_scale,
    };
    let exported = crate::export::export(&plan, &provenance, format, &options)
        .map_err(|e| anyhow::anyhow!("--{}: {}", e.field.replace('_', "-"), e.detail))?;
    match &args.out {
        Some(path) => std::fs::write(path, &exported.bytes)
            .with_context(|| format!("cannot write {}", path.display()))?,
        None => std::io::stdout().lock().write_all(&exported.bytes)?,
    }
    Ok(())
}

fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")
}

/// `crossinstruct plan`: one job from files, printed or written as JSON.
pub fn plan(args: PlanArgs) -> anyhow::Result<()> {
    let mode = match args.mode {
        PlanMode::Crossinstruct => Mode::Crossinstruct,
        PlanMode::VlmOnly => Mode::VlmOnly,
    };
    let plan = runtime()?.block_on(crossinstruct_pipeline::files::plan_files(
        &args.instruction,
        &args.scene,
        mode,
        args.out.as_deref(),
    ))?;
    if args.out.is_none() {
        println!("{}", serde_json::to_string_pretty(&plan)?);
    } else {
        eprintln!(
            "planned {} waypoints, {} keypoints",
            plan.waypoints.len(),
            plan.keypoints.len()
        );
    }
    Ok(())
}

/// `crossinstruct eval`: tasks × held-out seeds × modes through the pipeline; Table I.
pub fn eval(args: EvalArgs) -> anyhow::Result<()> {
    let tasks = if args.tasks.is_empty() {
        Task::ALL.to_vec()
    } else {
        args.tasks
            .iter()
            .map(|name| {
                Task::parse(name.trim()).with_context(|| {
                    let known: Vec<&str> = Task::ALL.iter().map(|t| t.name()).collect();
                    format!("unknown task {name:?}; known: {}", known.join(", "))
                })
            })
            .collect::<anyhow::Result<Vec<_>>>()?
    };
    anyhow::ensure!(
        args.views == 2 || args.views == 3,
        "--views must be 2 or 3, got {}",
        args.views
    );
    let config = match args.backends.as_str() {
        "builtin" => PipelineConfig::default(),
        "configured" => PipelineConfig::from_env().map_err(anyhow::Error::msg)?,
        other => anyhow::bail!("--backends must be `builtin` or `configured`, got {other:?}"),
    };
    let backends = format!(
        "reasoner {:?}, pointer {:?}",
        config.reasoner, config.pointer
    );
    let pipeline = Pipeline::new(config).map_err(anyhow::Error::msg)?;
    let first = match args.split {
        SplitArg::Tune => 1,
        SplitArg::Test => TEST_SEEDS_FROM,
    };
    let seeds: Vec<u64> = (first..)
        .filter(|s| *s != args.demo_seed)
        .take(args.seeds as usize)
        .collect();
    let eval_config = EvalConfig {
        tasks,
        demo_seed: args.demo_seed,
        seeds,
        setting: match args.setting {
            SettingArg::Lab => crossinstruct_scenes::Setting::Lab,
            SettingArg::Varied => crossinstruct_scenes::Setting::Varied,
        },
        modes: args.mode.modes(),
        views: args.views,
        workers: args
            .jobs
            .or_else(|| std::thread::available_parallelism().ok())
            .unwrap_or(NonZeroUsize::MIN),
    };
    let total = eval_config.tasks.len() * eval_config.seeds.len() * eval_config.modes.len();
    let mut done = 0;
    let runtime = runtime()?;
    let report = crossinstruct_scenes::eval::run(
        &eval_config,
        &pipeline,
        runtime.handle(),
        backends,
        |row| {
            done += 1;
            eprint!(
                "\r[{done}/{total}] {} seed {} {}        ",
                row.task.name(),
                row.seed,
                if row.success { "ok" } else { "failed" }
            );
        },
    )?;
    eprintln!();
    println!(
        "{}",
        crossinstruct_scenes::eval::table(&report, &eval_config.modes)
    );
    if let Some(path) = args.json {
        std::fs::write(&path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// `crossinstruct serve`: runs until SIGINT or SIGTERM.
pub fn serve(args: ServeArgs) -> anyhow::Result<()> {
    crate::telemetry::init();
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name("http")
        .build()
        .context("starting the async runtime")?;
    runtime.block_on(async {
        let app = crate::startup::Application::build(args).await?;
        app.run_until_stopped().await
    })
}

/// `crossinstruct lift`: reads a [`LiftRequest`] and writes a `LiftResponse`.
pub fn lift(mut input: impl Read, mut output: impl Write) -> anyhow::Result<()> {
    let mut text = String::new();
    input
        .read_to_string(&mut text)
        .context("reading the request from stdin")?;
    let request: LiftRequest =
        serde_json::from_str(&text).context("the request on stdin is not a valid lift request")?;
    let response = request.run()?;
    serde_json::to_writer(&mut output, &response)?;
    writeln!(output)?;
    Ok(())
}
