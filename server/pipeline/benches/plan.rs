//! Plan latency: the built-in backends on the Meta-World fixtures (2 views of 480×480, H = 50)
//! and on the ten committed demo tasks (2 views of 640×480, H = 50), p50/p95 over repeated
//! runs; and the OpenAI reasoner + Molmo pointer against a local mock
//! server answering each call after 200 ms: wall time of a plan ÷ its critical path (reasoning,
//! one round of pointing, drawing, orienting = 4 calls), which is 1 only when all pointing calls
//! run in parallel.
//!
//! Run: `cargo bench -p crossinstruct-pipeline --bench plan`.

#[path = "../tests/common/mod.rs"]
mod common;

use std::sync::Arc;
use std::time::{Duration, Instant};

use common::mock::{config, recorded, start};
use common::{Sink, TASKS, job};
use crossinstruct_core::plan::{Mode, Stage};
use crossinstruct_pipeline::{Pipeline, PipelineConfig, PlanOptions};

/// CPU time (user + system) this process has used, from /proc (Linux; 10 ms ticks), so the
/// figures can be read on a machine shared with other work.
fn cpu_ms() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let after = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = after.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks * 10.0)
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_default()
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn main() {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .expect("runtime");
    rt.block_on(async {
        let pipeline = Pipeline::new(PipelineConfig::default()).expect("pipeline");
        let fixtures: Vec<(String, crossinstruct_pipeline::JobInput)> = TASKS
            .iter()
            .map(|t| (t.to_string(), job(t, "seed101", Mode::Crossinstruct)))
            .collect();
        latency_table(
            &pipeline,
            "built-in backends, 2 views 480×480 (Meta-World fixtures, seed101), H = 50",
            &fixtures,
        )
        .await;
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/tasks");
        let demo: Vec<(String, crossinstruct_pipeline::JobInput)> = [
            "slide-block",
            "push-button",
            "close-drawer",
            "lift-block",
            "rubbish-in-bin",
            "basketball-in-hoop",
            "insert-on-peg",
            "jenga",
            "cups-on-plates",
            "saw",
        ]
        .iter()
        .map(|t| {
            let dir = root.join(t);
            let input = crossinstruct_pipeline::load_job_input(
                &[dir.join("instruction.json")],
                &dir.join("scene/scene.json"),
                Mode::Crossinstruct,
                PlanOptions::default(),
            )
            .expect("committed task fixture");
            (t.to_string(), input)
        })
        .collect();
        println!();
        latency_table(
            &pipeline,
            "built-in backends, 2 views 640×480 (committed demo tasks, fixtures/tasks), H = 50",
            &demo,
        )
        .await;

        println!();
        println!("OpenAI reasoner + Molmo pointer, mock server, 200 ms per call, cache off");
        let input = job(common::mock::TASK, common::mock::SEED, Mode::Crossinstruct);
        let input = crossinstruct_pipeline::JobInput {
            options: PlanOptions {
                use_cache: false,
                ..PlanOptions::default()
            },
            ..input
        };
        let call = Duration::from_millis(200);
        let mock = Arc::new(recorded(&input, call));
        let base = start(mock.clone()).await;
        let pipeline = Pipeline::new(config(&base)).expect("pipeline");
        println!(
            "{:>4} {:>10} {:>15} {:>14} {:>8}",
            "run", "wall ms", "critical ms", "pointing calls", "ratio"
        );
        let mut ratios = Vec::new();
        for run in 0..5 {
            let t = Instant::now();
            let plan = pipeline.run(&input, &Sink::default()).await.expect("plan");
            let wall = t.elapsed().as_secs_f64() * 1e3;
            let pointing = plan
                .transcript
                .iter()
                .filter(|e| e.stage == Stage::Pointing)
                .count();
            let critical = 4.0 * call.as_secs_f64() * 1e3;
            ratios.push(wall / critical);
            println!(
                "{run:>4} {wall:>10.1} {critical:>15.1} {pointing:>14} {:>8.3}",
                wall / critical
            );
        }
        ratios.sort_by(f64::total_cmp);
        println!(
            "median ratio {:.3}   (goal ≤ 1.25); load average at end: {}",
            percentile(&ratios, 0.5),
            load_average()
        );
    });
}

/// Plans each input 20 times (after one warm-up run) and prints p50/p95/max and CPU per plan.
async fn latency_table(
    pipeline: &Pipeline,
    title: &str,
    inputs: &[(String, crossinstruct_pipeline::JobInput)],
) {
    println!("{title}");
    println!("load average at start: {}", load_average());
    println!(
        "{:<26} {:>5} {:>9} {:>9} {:>9} {:>12}",
        "task", "runs", "p50 ms", "p95 ms", "max ms", "CPU ms/plan"
    );
    let mut all = Vec::new();
    for (task, input) in inputs {
        let _ = pipeline.run(input, &Sink::default()).await.expect("plan");
        let cpu0 = cpu_ms();
        let mut ms: Vec<f64> = (0..20)
            .map(|_| {
                let t = Instant::now();
                futures_lite(pipeline, input);
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        let cpu = match (cpu0, cpu_ms()) {
            (Some(a), Some(b)) => format!("{:.1}", (b - a) / 20.0),
            _ => "n/a".into(),
        };
        ms.sort_by(f64::total_cmp);
        all.extend(ms.iter().copied());
        println!(
            "{task:<26} {:>5} {:>9.1} {:>9.1} {:>9.1} {cpu:>12}",
            ms.len(),
            percentile(&ms, 0.5),
            percentile(&ms, 0.95),
            ms[ms.len() - 1]
        );
    }
    all.sort_by(f64::total_cmp);
    println!(
        "{:<26} {:>5} {:>9.1} {:>9.1} {:>9.1}   (goal p50 ≤ 100 ms)",
        "all",
        all.len(),
        percentile(&all, 0.5),
        percentile(&all, 0.95),
        all[all.len() - 1]
    );
}

/// Runs one plan to completion on the current runtime from synchronous code.
fn futures_lite(pipeline: &Pipeline, input: &crossinstruct_pipeline::JobInput) {
    tokio::task::block_in_place(|| {
        tokio::runtime::Handle::current().block_on(async {
            pipeline.run(input, &Sink::default()).await.expect("plan");
        })
    });
}
