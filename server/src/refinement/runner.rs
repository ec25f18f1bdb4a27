//! The background runner of refinements: one run at a time (a run keeps a core busy for
//! minutes to hours), on its own runtime so it never slows the HTTP side. For each claimed run
//! it prepares the simulator (the managed Meta-World environment on first use), spawns and
//! supervises the sidecar, plans every layout with the pipeline and runs the experiment on a
//! blocking thread. Progress and curve points flow back through a channel to one writer, which
//! also notices a cancel request; the result is stored in one transaction, or nothing is.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crossinstruct_pipeline::Pipeline;
use crossinstruct_refine::output;
use crossinstruct_refine::refine::{self, CurvePoint, Hooks, RefineError};
use crossinstruct_refine::sidecar::{Limits, Sidecar, SidecarCommand};
use crossinstruct_refine::venv;
use tokio::sync::{mpsc, watch};

use super::{PipelinePlanner, setup};
use crate::model::RefinementCurvePoint;
use crate::store::{ClaimedRefinement, Db, RunKey, RunOutcome};

/// Which simulator a run talks to.
#[derive(Debug, Clone)]
pub enum SidecarSource {
    /// `sim/sidecar.py` in the managed environment under `dir`, made on first use.
    MetaWorld { venv_dir: PathBuf },
    /// Any program speaking the protocol (`serve --sim-sidecar`).
    Command(SidecarCommand),
}

pub struct RunnerSettings {
    /// 0: refinements stay queued; otherwise one runs at a time.
    pub runners: usize,
    pub instance: String,
    pub sidecar: SidecarSource,
    pub limits: Limits,
}

/// The running runner; [`RefinementRunner::stop`] ends it.
pub struct RefinementRunner {
    runtime: Option<tokio::runtime::Runtime>,
    stop: watch::Sender<bool>,
    task: Option<tokio::task::JoinHandle<()>>,
}

struct Ctx {
    db: Db,
    pipeline: Arc<Pipeline>,
    sidecar: SidecarSource,
    limits: Limits,
    runner: String,
}

impl RefinementRunner {
    pub fn start(
        db: Db,
        pipeline: Arc<Pipeline>,
        settings: RunnerSettings,
    ) -> std::io::Result<RefinementRunner> {
        let (stop, stop_rx) = watch::channel(false);
        if settings.runners == 0 {
            return Ok(RefinementRunner {
                runtime: None,
                stop,
                task: None,
            });
        }
        // Two threads: one drives the database writes and the pipeline's backend calls while
        // the experiment itself holds a blocking thread.
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .thread_name("refinement")
            .enable_all()
            .build()?;
        let ctx = Arc::new(Ctx {
            db,
            pipeline,
            sidecar: settings.sidecar,
            limits: settings.limits,
            runner: format!("{}-refine", settings.instance),
        });
        let task = runtime.spawn(work(ctx, stop_rx));
        Ok(RefinementRunner {
            runtime: Some(runtime),
            stop,
            task: Some(task),
        })
    }

    /// Stops the run in progress (it goes back in the queue) and the runner.
    pub async fn stop(mut self) {
        let _ = self.stop.send(true);
        if let Some(task) = self.task.take() {
            // A run stops at its next check (a few seconds); then its outcome is recorded.
            let _ = tokio::time::timeout(Duration::from_secs(20), task).await;
        }
        if let Some(runtime) = self.runtime.take() {
            runtime.shutdown_background();
        }
    }
}

async fn work(ctx: Arc<Ctx>, mut stop: watch::Receiver<bool>) {
    let mut wake = ctx.db.subscribe();
    loop {
        if *stop.borrow() {
            return;
        }
        match ctx.db.claim_refinement(ctx.runner.clone()).await {
            Ok(Some(run)) => {
                tracing::info!(job = %run.key.job_id, n = run.key.n, attempt = run.key.attempt, "refinement started");
                run_one(&ctx, run, &mut stop).await;
            }
            Ok(None) => {
                tokio::select! {
                    _ = wake.recv() => {}
                    _ = tokio::time::sleep(Duration::from_secs(1)) => {}
                    _ = stop.changed() => {}
                }
            }
            Err(e) => {
                tracing::warn!(error = %e, "could not claim a refinement");
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
        }
    }
}

enum Message {
    Progress(f64, String),
    Curve(CurvePoint),
}

/// The experiment's hooks: everything goes to the writer; `cancelled` reads the flag the writer
/// (cancel requests) and the runner (shutdown) set.
struct ChannelHooks {
    tx: mpsc::UnboundedSender<Message>,
    stop: Arc<AtomicBool>,
}

impl Hooks for ChannelHooks {
    fn progress(&mut self, fraction: f64, message: &str) {
        let _ = self
            .tx
            .send(Message::Progress(fraction, message.to_string()));
    }
    fn curve_point(&mut self, point: &CurvePoint) {
        let _ = self.tx.send(Message::Curve(point.clone()));
    }
    fn baseline(&mut self, method: &'static str, rate: f64) {
        // On the curve at step 0, so a client sees the plan's own rate beside the learning.
        let _ = self.tx.send(Message::Curve(CurvePoint {
            method,
            env_steps: 0,
            updates: 0,
            success_rate: rate,
        }));
    }
    fn cancelled(&mut self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }
}

/// What a finished experiment hands to the store.
struct Produced {
    report: serde_json::Value,
    policy: Vec<u8>,
    dataset: Vec<u8>,
}

async fn run_one(ctx: &Ctx, run: ClaimedRefinement, stop: &mut watch::Receiver<bool>) {
    let ClaimedRefinement {
        key,
        settings,
        snapshot,
    } = run;
    let stop_flag = Arc::new(AtomicBool::new(false));
    let interrupted = Arc::new(AtomicBool::new(false));
    let outcome = match crate::worker::build_input(&ctx.db, &snapshot).await {
        Err(message) => RunOutcome::Failed(message),
        Ok(input) => {
            let (tx, rx) = mpsc::unbounded_channel();
            let writer = tokio::spawn(write_progress(
                ctx.db.clone(),
                key.clone(),
                rx,
                stop_flag.clone(),
            ));
            let mut experiment = {
                let planner = PipelinePlanner {
                    pipeline: ctx.pipeline.clone(),
                    instructions: input.instructions,
                    mode: input.mode,
                    options: input.options,
                    runtime: tokio::runtime::Handle::current(),
                };
                let hooks = ChannelHooks {
                    tx,
                    stop: stop_flag.clone(),
                };
                let sidecar = ctx.sidecar.clone();
                let limits = ctx.limits;
                tokio::task::spawn_blocking(move || {
                    experiment(sidecar, limits, planner, &settings, hooks)
                })
            };
            let result = tokio::select! {
                r = &mut experiment => r,
                _ = stop.changed() => {
                    interrupted.store(true, Ordering::Relaxed);
                    stop_flag.store(true, Ordering::Relaxed);
                    // The experiment stops at its next check; the sidecar dies with it.
                    (&mut experiment).await
                }
            };
            // The hooks (the channel's sender) are gone with the experiment: the writer
            // stores what is still buffered and ends.
            if tokio::time::timeout(Duration::from_secs(10), writer)
                .await
                .is_err()
            {
                tracing::warn!(job = %key.job_id, n = key.n, "progress writer did not finish in time");
            }
            match result {
                Err(e) => RunOutcome::Failed(format!("the refinement stopped unexpectedly: {e}")),
                Ok(Ok(produced)) => RunOutcome::Succeeded {
                    report: produced.report,
                    policy: produced.policy,
                    dataset: produced.dataset,
                },
                Ok(Err(RefineError::Cancelled)) if interrupted.load(Ordering::Relaxed) => {
                    RunOutcome::Interrupted
                }
                Ok(Err(RefineError::Cancelled)) => RunOutcome::Cancelled,
                Ok(Err(e)) => RunOutcome::Failed(e.to_string()),
            }
        }
    };
    let label = match &outcome {
        RunOutcome::Succeeded { .. } => "succeeded".to_string(),
        RunOutcome::Failed(m) => format!("failed: {m}"),
        RunOutcome::Cancelled => "cancelled".into(),
        RunOutcome::Interrupted => "interrupted; queued again".into(),
    };
    match ctx.db.finish_refinement(key.clone(), outcome).await {
        Ok(true) => {
            tracing::info!(job = %key.job_id, n = key.n, outcome = %label, "refinement ended")
        }
        Ok(false) => {
            tracing::warn!(job = %key.job_id, n = key.n, "the refinement was no longer this runner's; result discarded")
        }
        Err(e) => {
            tracing::warn!(job = %key.job_id, n = key.n, error = %e, "could not record how the refinement ended")
        }
    }
}

/// The experiment on a blocking thread: the simulator, the run, and its files in memory.
fn experiment(
    source: SidecarSource,
    limits: Limits,
    mut planner: PipelinePlanner,
    settings: &crate::model::RefinementSettings,
    mut hooks: ChannelHooks,
) -> Result<Produced, RefineError> {
    let command = match source {
        SidecarSource::Command(command) => command,
        SidecarSource::MetaWorld { venv_dir } => {
            hooks.progress(0.0, "preparing the simulator's Python environment");
            let mut say = |step: &str| hooks.progress(0.0, step);
            let env = venv::ensure(&venv_dir, &mut say).map_err(|e| {
                RefineError::Environment(format!("preparing the simulator's environment: {e}"))
            })?;
            SidecarCommand::meta_world(&env)
        }
    };
    hooks.progress(0.0, "starting the simulator");
    let (mut sidecar, _) = Sidecar::spawn(&command, limits)?;
    let outcome = refine::run(&mut sidecar, &mut planner, &setup(settings), &mut hooks)?;
    sidecar.close()?;
    let report = serde_json::to_value(&outcome.report)
        .map_err(|e| RefineError::Environment(format!("the report: {e}")))?;
    let policy = outcome.policy.policy_bytes()?;
    let dataset = output::dataset_npz(&outcome.dataset)
        .map_err(|e| RefineError::Environment(format!("the dataset: {e}")))?;
    Ok(Produced {
        report,
        policy,
        dataset,
    })
}

/// Stores progress (at most once a second, and always the last) and curve points, and turns a
/// cancel request into the experiment's stop flag. Ends when the experiment drops its hooks.
async fn write_progress(
    db: Db,
    key: RunKey,
    mut rx: mpsc::UnboundedReceiver<Message>,
    stop: Arc<AtomicBool>,
) {
    let mut events = db.subscribe();
    let topic = key.topic();
    let mut pending: Option<(f64, String)> = None;
    let mut last_write = Instant::now() - Duration::from_secs(10);
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    loop {
        let mut check = false;
        tokio::select! {
            m = rx.recv() => match m {
                None => break,
                Some(Message::Progress(f, text)) => pending = Some((f, text)),
                Some(Message::Curve(p)) => {
                    let point = RefinementCurvePoint {
                        method: p.method.to_string(),
                        env_steps: p.env_steps,
                        updates: p.updates,
                        success_rate: p.success_rate,
                    };
                    if let Err(e) = db.refinement_curve_point(key.clone(), point).await {
                        tracing::warn!(job = %key.job_id, n = key.n, error = %e, "could not record a curve point");
                    }
                }
            },
            _ = tick.tick() => check = true,
            e = events.recv() => {
                if matches!(&e, Ok(t) if *t == topic) {
                    check = true;
                }
            }
        }
        if let Some((f, text)) = pending.take_if(|_| last_write.elapsed() >= Duration::from_secs(1))
        {
            last_write = Instant::now();
            match db.refinement_progress(key.clone(), f, text).await {
                Ok(true) => stop.store(true, Ordering::Relaxed),
                Ok(false) => {}
                Err(e) => {
                    tracing::warn!(job = %key.job_id, n = key.n, error = %e, "could not record progress")
                }
            }
        } else if check {
            match db.refinement_should_stop(key.clone()).await {
                Ok(true) => stop.store(true, Ordering::Relaxed),
                Ok(false) => {}
                Err(e) => {
                    tracing::warn!(job = %key.job_id, n = key.n, error = %e, "could not read the refinement")
                }
            }
        }
    }
    if let Some((f, text)) = pending
        && let Err(e) = db.refinement_progress(key.clone(), f, text).await
    {
        tracing::warn!(job = %key.job_id, n = key.n, error = %e, "could not record progress");
    }
}
