//! A quick look at how the built-in planner does on a few seeds of every task:
//! `cargo run -p crossinstruct-scenes --example eval_quick -- [seeds]`.

use crossinstruct_core::plan::Mode;
use crossinstruct_pipeline::{Pipeline, PipelineConfig};
use crossinstruct_scenes::Task;
use crossinstruct_scenes::eval::{EvalConfig, run, table};

fn main() {
    let seeds: u64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(3);
    let only: Option<Task> = std::env::args().nth(2).and_then(|s| Task::parse(&s));
    let config = EvalConfig {
        tasks: only.map(|t| vec![t]).unwrap_or(Task::ALL.to_vec()),
        demo_seed: 0,
        seeds: (1..=seeds).collect(),
        modes: vec![Mode::Crossinstruct],
        views: 2,
    };
    let pipeline = Pipeline::new(PipelineConfig::default()).expect("built-in pipeline");
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime");
    let report = runtime.block_on(run(&config, &pipeline, "builtin".into(), |r| {
        eprintln!(
            "{} seed {} {:?}: {} {}",
            r.task.name(),
            r.seed,
            r.mode,
            r.success,
            r.reason
        )
    }));
    println!("{}", table(&report, &config.modes));
}
