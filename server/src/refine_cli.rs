//! `crossinstruct refine`: the refinement experiment on a Meta-World task, with its baselines, from
//! the command line. The task's instruction is the one committed under `fixtures/sim/<task>/`
//! (sketched over the task's demonstration layout, seed 0) unless `--instruction` names another;
//! each layout is planned in-process with the configured backends (built-in by default).

use std::path::PathBuf;

use std::sync::Arc;

use anyhow::Context;
use crossinstruct_core::plan::Mode;
use crossinstruct_pipeline::files::instruction_input;
use crossinstruct_pipeline::{InstructionInput, Pipeline, PipelineConfig, PlanOptions};
use crossinstruct_refine::output;
use crossinstruct_refine::refine::{self, Conditioning, CurvePoint, Hooks};

use crate::model::RefinementRequest;
use crate::refinement::{self, PipelinePlanner};

/// The committed instructions: (task, instruction JSON, its image).
const INSTRUCTIONS: [(&str, &str, &[u8]); 4] = [
    (
        "handle-press-v3",
        include_str!("../../fixtures/sim/handle-press-v3/instruction.json"),
        include_bytes!("../../fixtures/sim/handle-press-v3/instruction.png"),
    ),
    (
        "plate-slide-v3",
        include_str!("../../fixtures/sim/plate-slide-v3/instruction.json"),
        include_bytes!("../../fixtures/sim/plate-slide-v3/instruction.png"),
    ),
    (
        "shelf-place-v3",
        include_str!("../../fixtures/sim/shelf-place-v3/instruction.json"),
        include_bytes!("../../fixtures/sim/shelf-place-v3/instruction.png"),
    ),
    (
        "sweep-into-v3",
        include_str!("../../fixtures/sim/sweep-into-v3/instruction.json"),
        include_bytes!("../../fixtures/sim/sweep-into-v3/instruction.png"),
    ),
];

#[derive(Debug, clap::Args)]
pub struct RefineArgs {
    /// The Meta-World v3 task.
    #[arg(long, default_value = "shelf-place-v3")]
    pub task: String,
    /// The instruction to plan with (fixture JSON: `"image"` names a file beside it); default:
    /// the committed one for the task.
    #[arg(long)]
    pub instruction: Option<PathBuf>,
    /// Training layouts (ranges and lists: 101-110,125).
    #[arg(long, default_value = "101-150", value_parser = parse_seeds)]
    pub seeds: SeedList,
    /// Held-back layouts every method is evaluated on.
    #[arg(long, default_value = "201-220", value_parser = parse_seeds)]
    pub eval_seeds: SeedList,
    /// Online simulator steps, for TD3+BC and for TD3 from scratch alike.
    #[arg(long)]
    pub steps: Option<u64>,
    /// Trajectories drawn from p(τ) per training layout.
    #[arg(long)]
    pub samples: Option<usize>,
    /// The draws' spread relative to p(τ) as lifted (each waypoint's σ times this).
    #[arg(long)]
    pub spread: Option<f64>,
    /// TD3+BC's α (the BC weight's normaliser).
    #[arg(long)]
    pub lambda: Option<f64>,
    #[arg(long)]
    pub bc_steps: Option<u64>,
    #[arg(long)]
    pub offline_steps: Option<u64>,
    #[arg(long)]
    pub eval_every: Option<u64>,
    /// Hidden layer width of every network.
    #[arg(long)]
    pub hidden: Option<usize>,
    /// What the policy acts on: `state` (the default: the observation alone; the whole action, no
    /// plan needed) or `residual` (the observation and the layout's plan; it corrects the plan's
    /// action).
    #[arg(long)]
    pub conditioning: Option<Conditioning>,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Where to write report.json, curve.csv, curve.png, policy.safetensors and dataset.npz.
    #[arg(long, default_value = "refine-out")]
    pub out: PathBuf,
    /// Also write the report here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

#[derive(Debug, Clone)]
pub struct SeedList(pub Vec<u64>);

fn parse_seeds(text: &str) -> Result<SeedList, String> {
    let mut seeds = Vec::new();
    for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let bad = || format!("`{part}` is not a seed or a range like 101-110");
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b): (u64, u64) =
                    (a.parse().map_err(|_| bad())?, b.parse().map_err(|_| bad())?);
                if a > b || b - a > 10_000 {
                    return Err(bad());
                }
                seeds.extend(a..=b);
            }
            None => seeds.push(part.parse().map_err(|_| bad())?),
        }
    }
    if seeds.is_empty() {
        return Err("give at least one seed".into());
    }
    Ok(SeedList(seeds))
}

/// Progress on stderr, a line per tenth and per curve point.
struct Printed {
    last: f64,
}

impl Hooks for Printed {
    fn progress(&mut self, fraction: f64, message: &str) {
        if fraction - self.last >= 0.05 || fraction < self.last {
            eprintln!("[{:>3.0} %] {message}", fraction * 100.0);
            self.last = fraction;
        }
    }
    fn baseline(&mut self, method: &'static str, rate: f64) {
        eprintln!("        {method}: {:.0} % success", rate * 100.0);
    }
    fn curve_point(&mut self, p: &CurvePoint) {
        eprintln!(
            "        {}: {:.0} % success after {} online steps",
            p.method,
            p.success_rate * 100.0,
            p.env_steps
        );
    }
}

fn instruction(args: &RefineArgs) -> anyhow::Result<InstructionInput> {
    if let Some(path) = &args.instruction {
        let dir = path.parent().map(PathBuf::from).unwrap_or_default();
        let json =
            std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
        return Ok(instruction_input(
            &json,
            &path.display().to_string(),
            |name| std::fs::read(dir.join(name)).ok(),
        )?);
    }
    let (_, json, png) = INSTRUCTIONS
        .iter()
        .find(|(task, _, _)| *task == args.task)
        .with_context(|| {
            let known: Vec<&str> = INSTRUCTIONS.iter().map(|(t, _, _)| *t).collect();
            format!(
                "no committed instruction for {}; sketch one over `crossinstruct sim scene --task {} --seed 0` \
                 and pass it with --instruction (committed: {})",
                args.task,
                args.task,
                known.join(", ")
            )
        })?;
    Ok(instruction_input(
        json.as_bytes(),
        &format!("fixtures/sim/{}", args.task),
        |_| Some(png.to_vec()),
    )?)
}

pub fn refine(args: RefineArgs) -> anyhow::Result<()> {
    let request = RefinementRequest {
        task: Some(args.task.clone()),
        seeds: Some(args.seeds.0.clone()),
        eval_seeds: Some(args.eval_seeds.0.clone()),
        steps: args.steps,
        samples: args.samples,
        spread: args.spread,
        lambda: args.lambda,
        bc_steps: args.bc_steps,
        offline_steps: args.offline_steps,
        eval_every: args.eval_every,
        hidden: args.hidden,
        seed: Some(args.seed),
        conditioning: args.conditioning,
    };
    let settings = refinement::resolve(request, None).map_err(|e| anyhow::anyhow!("{e}"))?;
    let setup = refinement::setup(&settings);
    let instruction = instruction(&args)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;

    let config = PipelineConfig::from_env()?;
    let pipeline = Pipeline::new(config)?;
    // The pipeline's backend calls are driven by this runtime's thread while planning blocks.
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .context("starting the planner's runtime")?;
    let mut planner = PipelinePlanner {
        pipeline: Arc::new(pipeline),
        instructions: vec![instruction],
        mode: Mode::Crossinstruct,
        options: PlanOptions::default(),
        runtime: runtime.handle().clone(),
    };
    let mut sidecar = crate::sim_cli::start_simulator()?;
    let outcome = refine::run(
        &mut sidecar,
        &mut planner,
        &setup,
        &mut Printed { last: -1.0 },
    )?;
    sidecar.close()?;

    let report = &outcome.report;
    let json = serde_json::to_vec_pretty(report)?;
    let write = |name: &str, bytes: &[u8]| {
        let path = args.out.join(name);
        std::fs::write(&path, bytes).with_context(|| format!("writing {}", path.display()))
    };
    write("report.json", &json)?;
    write("curve.csv", output::curve_csv(report).as_bytes())?;
    write("curve.png", &output::curve_png(report))?;
    outcome
        .policy
        .save_policy(&args.out.join("policy.safetensors"))
        .context("writing the policy")?;
    output::write_dataset(&args.out.join("dataset.npz"), &outcome.dataset)
        .context("writing the dataset")?;
    if let Some(path) = &args.json {
        std::fs::write(path, &json).with_context(|| format!("writing {}", path.display()))?;
    }
    let rate = |r: f64| format!("{:>5.1} %", r * 100.0);
    println!(
        "{} on {} held-back layouts ({} online steps, {:.0} s):",
        report.task,
        report.eval_seeds.len(),
        report.online_steps,
        report.elapsed_seconds
    );
    println!("  open_loop {}", rate(report.open_loop));
    println!("  bc        {}", rate(report.bc));
    println!("  td3       {}", rate(report.td3));
    println!("  td3_bc    {}", rate(report.td3_bc));
    eprintln!("wrote {}", args.out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seed_lists_take_ranges_and_lists_and_refuse_the_rest() {
        assert_eq!(
            parse_seeds("101-103,110").map(|s| s.0),
            Ok(vec![101, 102, 103, 110])
        );
        assert!(parse_seeds("5-3").is_err());
        assert!(parse_seeds("x").is_err());
        assert!(parse_seeds("").is_err());
    }

    #[test]
    fn every_committed_instruction_parses() {
        for (task, json, png) in INSTRUCTIONS {
            let input = instruction_input(json.as_bytes(), task, |_| Some(png.to_vec()))
                .unwrap_or_else(|e| panic!("{task}: {e}"));
            assert!(!input.sketch.strokes.is_empty());
            assert_eq!((input.image.width, input.image.height), (480, 480));
        }
    }
}
