//! The background job workers. Each worker claims the oldest runnable job with a lease, keeps the
//! lease alive with a heartbeat while the pipeline runs, and records the outcome in one fenced
//! transaction (see `Db::finish`), so a job reaches `succeeded` exactly once even when the server
//! dies mid-job and another attempt runs after a restart.
//!
//! Workers run on their own tokio runtime: planning can be CPU-heavy, and it must not starve
//! the runtime that answers HTTP.

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crossinstruct_core::plan::Plan;
use crossinstruct_pipeline::{
    ImageInput, InstructionInput, JobInput, Pipeline, PipelineError, Progress, ProgressSink,
    SceneInput, ViewInput,
};
use tokio::sync::{Notify, mpsc, watch};

use crate::store::{Claimed, Db, LeaseFence, Outcome, Snapshot, now_ms};

/// The one place where jobs meet planning.
async fn plan(
    pipeline: &Pipeline,
    input: &JobInput,
    progress: &dyn ProgressSink,
) -> Result<Plan, PipelineError> {
    pipeline.run(input, progress).await
}

pub struct WorkerSettings {
    pub workers: usize,
    pub lease: Duration,
    /// Prefix of every lease owner this process uses.
    pub instance: String,
}

struct Ctx {
    db: Db,
    pipeline: Arc<Pipeline>,
    lease: Duration,
}

/// The running pool; [`WorkerPool::stop`] ends it.
pub struct WorkerPool {
    runtime: Option<tokio::runtime::Runtime>,
    stop: watch::Sender<bool>,
    tasks: Vec<tokio::task::JoinHandle<()>>,
    db: Db,
    instance: String,
}

impl WorkerPool {
    pub fn start(
        db: Db,
        pipeline: Arc<Pipeline>,
        settings: WorkerSettings,
    ) -> std::io::Result<WorkerPool> {
        let (stop, stop_rx) = watch::channel(false);
        let mut pool = WorkerPool {
            runtime: None,
            stop,
            tasks: Vec::new(),
            db: db.clone(),
            instance: settings.instance.clone(),
        };
        if settings.workers == 0 {
            // No workers: jobs stay queued (useful to inspect or test the queue).
            return Ok(pool);
        }
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(settings.workers)
            .thread_name("job-worker")
            .enable_all()
            .build()?;
        let ctx = Arc::new(Ctx {
            db,
            pipeline,
            lease: settings.lease,
        });
        for n in 0..settings.workers {
            let worker = format!("{}-w{n}", settings.instance);
            pool.tasks
                .push(runtime.spawn(work(ctx.clone(), worker, stop_rx.clone())));
        }
        pool.tasks
            .push(runtime.spawn(reap(ctx.clone(), stop_rx.clone())));
        pool.runtime = Some(runtime);
        Ok(pool)
    }

    /// Stops claiming, abandons running attempts and puts their jobs back in the queue.
    pub async fn stop(mut self) {
        let _ = self.stop.send(true);
        for task in self.tasks.drain(..) {
            let _ = tokio::time::timeout(Duration::from_secs(5), task).await;
        }
        if let Some(runtime) = self.runtime.take() {
            runtime.shutdown_background();
        }
        match self.db.release_owned(self.instance.clone()).await {
            Ok(0) => {}
            Ok(n) => tracing::info!(jobs = n, "put running jobs back in the queue"),
            Err(e) => {
                tracing::warn!(error = %e, "could not release running jobs; they will be re-queued at the next start")
            }
        }
    }
}

/// Requeues jobs whose lease ran out (a worker that hung or lost the database).
async fn reap(ctx: Arc<Ctx>, mut stop: watch::Receiver<bool>) {
    loop {
        tokio::select! {
            _ = tokio::time::sleep(ctx.lease / 2) => {}
            _ = stop.changed() => return,
        }
        match ctx.db.requeue_expired(now_ms()).await {
            Ok(ids) if !ids.is_empty() => tracing::warn!(?ids, "leases expired; jobs queued again"),
            Ok(_) => {}
            Err(e) => tracing::warn!(error = %e, "lease reaper failed"),
        }
    }
}

async fn work(ctx: Arc<Ctx>, worker: String, mut stop: watch::Receiver<bool>) {
    let mut wake = ctx.db.subscribe();
    let lease_ms = ctx.lease.as_millis() as i64;
    loop {
        if *stop.borrow() {
            return;
        }
        match ctx.db.claim(worker.clone(), lease_ms).await {
            Ok(Some(job)) => {
                let fence = &job.fence;
                tracing::info!(job = %fence.job_id, attempt = fence.attempt, %worker, "job started");
                run_job(&ctx, job, &mut stop).await;
            }
            Ok(None) => {
                tokio::select! {
                    _ = wake.recv() => {}
                    _ = tokio::time::sleep(Duration::from_millis(500)) => {}
                    _ = stop.changed() => {}
                }
            }
            Err(e) => {
                tracing::warn!(error = %e, "could not claim a job");
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
        }
    }
}

/// Progress from the pipeline goes through a channel: `report` is synchronous and must not
/// touch the database itself.
struct Sink {
    tx: mpsc::UnboundedSender<Progress>,
    cancelled: Arc<AtomicBool>,
}

impl ProgressSink for Sink {
    fn report(&self, progress: Progress) {
        let _ = self.tx.send(progress);
    }

    fn is_cancelled(&self) -> bool {
        self.cancelled.load(Ordering::Relaxed)
    }
}

/// Loads the images a snapshot names.
pub(crate) async fn build_input(db: &Db, snapshot: &Snapshot) -> Result<JobInput, String> {
    let mut cache: HashMap<String, ImageInput> = HashMap::new();
    let mut ids: Vec<&str> = snapshot
        .instructions
        .iter()
        .map(|i| i.image_id.as_str())
        .collect();
    ids.extend(snapshot.scene.views.iter().map(|v| v.image_id.as_str()));
    for id in ids {
        if cache.contains_key(id) {
            continue;
        }
        let image = db
            .image_bytes(id.into())
            .await
            .map_err(|e| format!("could not load image {id}: {e}"))?
            .ok_or_else(|| format!("image {id} is missing from the store"))?;
        cache.insert(
            id.to_string(),
            ImageInput {
                bytes: Arc::new(image.bytes),
                sha256: image.sha256,
                width: image.width,
                height: image.height,
            },
        );
    }
    let get = |id: &str| {
        cache
            .get(id)
            .cloned()
            .ok_or_else(|| format!("image {id} is missing"))
    };
    let instructions = snapshot
        .instructions
        .iter()
        .map(|i| {
            Ok(InstructionInput {
                title: i.title.clone(),
                image: get(&i.image_id)?,
                sketch: i.sketch.clone(),
            })
        })
        .collect::<Result<Vec<_>, String>>()?;
    let views = snapshot
        .scene
        .views
        .iter()
        .map(|v| {
            Ok(ViewInput {
                image: get(&v.image_id)?,
                camera: v.camera.clone(),
            })
        })
        .collect::<Result<Vec<_>, String>>()?;
    Ok(JobInput {
        instructions,
        scene: SceneInput {
            views,
            workspace: snapshot.scene.workspace,
        },
        mode: snapshot.mode,
        options: snapshot.options.clone(),
    })
}

fn backoff_ms(attempt: u32) -> i64 {
    (1000i64 << attempt.saturating_sub(1).min(6)).min(60_000)
}

async fn run_job(ctx: &Ctx, job: Claimed, stop: &mut watch::Receiver<bool>) {
    let Claimed { fence, snapshot } = job;
    let (id, attempt) = (fence.job_id.clone(), fence.attempt);
    let mut pending_planning = None;
    let outcome = match build_input(&ctx.db, &snapshot).await {
        Err(message) => Outcome::Failed(message),
        Ok(input) => {
            let cancelled = Arc::new(AtomicBool::new(false));
            let cancel_now = Arc::new(Notify::new());
            let (tx, rx) = mpsc::unbounded_channel();
            let sink = Arc::new(Sink {
                tx,
                cancelled: cancelled.clone(),
            });
            let keeper = tokio::spawn(keep_alive(
                ctx.db.clone(),
                fence.clone(),
                ctx.lease,
                rx,
                cancelled.clone(),
                cancel_now.clone(),
            ));
            // Planning decodes images and searches them: CPU work that would stall this
            // runtime's heartbeats, progress writes and cancel checks if it ran on it. It runs
            // on a blocking thread instead; its few awaits (backend requests) still use this
            // runtime's drivers through the handle.
            let mut planning = {
                let pipeline = ctx.pipeline.clone();
                let sink = sink.clone();
                let runtime = tokio::runtime::Handle::current();
                tokio::task::spawn_blocking(move || {
                    runtime.block_on(plan(&pipeline, &input, sink.as_ref()))
                })
            };
            let result = tokio::select! {
                r = &mut planning => Some(r.unwrap_or_else(|e| {
                    Err(PipelineError::Permanent(format!("planning stopped unexpectedly: {e}")))
                })),
                _ = cancel_now.notified() => Some(Err(PipelineError::Cancelled)),
                _ = stop.changed() => None,
            };
            // Closing the progress channel lets the keeper write what is still buffered (a fast
            // pipeline can finish before a single report was stored) and then end. A planning
            // thread that is still running (cancelled, or shutting down) holds the other sender,
            // so the keeper is stopped instead of waited for.
            drop(sink);
            if result.is_none() || !planning.is_finished() {
                keeper.abort();
            } else if tokio::time::timeout(Duration::from_secs(5), keeper)
                .await
                .is_err()
            {
                tracing::warn!(job = %id, "progress writer did not finish in time");
            }
            if result.is_some() && !planning.is_finished() {
                // Cancelled: the outcome is recorded at once, and the planning thread ends at
                // its next cancellation check. This worker waits for it before claiming more,
                // so cancelled work never runs beside new work.
                pending_planning = Some(planning);
            }
            match result {
                // Shutting down: leave the job to `WorkerPool::stop`, which queues it again.
                None => return,
                Some(Ok(plan)) => Outcome::Succeeded(Box::new(plan)),
                Some(Err(PipelineError::Permanent(m))) => Outcome::Failed(m),
                Some(Err(PipelineError::Transient(m))) => Outcome::Transient(m),
                Some(Err(PipelineError::Cancelled)) => Outcome::Cancelled,
            }
        }
    };
    // The outcome is worth a few retries: losing it would mean running the job again.
    for retry in 0..5 {
        match ctx
            .db
            .finish(fence.clone(), outcome.clone(), backoff_ms(attempt))
            .await
        {
            Ok(Some(recorded)) => {
                tracing::info!(job = %id, attempt, outcome = recorded, "job attempt ended");
                break;
            }
            Ok(None) => {
                tracing::warn!(job = %id, attempt, "lease lost before the job ended; result discarded");
                break;
            }
            Err(e) => {
                tracing::warn!(job = %id, error = %e, retry, "could not record the job's outcome");
                tokio::time::sleep(Duration::from_millis(200 << retry)).await;
            }
        }
    }
    if let Some(planning) = pending_planning {
        let _ = planning.await;
    }
}

/// Heartbeats the lease, writes progress (coalesced), and notices cancellation; ends when the
/// pipeline's progress sink is dropped.
async fn keep_alive(
    db: Db,
    fence: LeaseFence,
    lease: Duration,
    mut progress: mpsc::UnboundedReceiver<Progress>,
    cancelled: Arc<AtomicBool>,
    cancel_now: Arc<Notify>,
) {
    let lease_ms = lease.as_millis() as i64;
    let mut beat = tokio::time::interval((lease / 3).max(Duration::from_millis(200)));
    let mut signals = db.subscribe();
    let id = fence.job_id.clone();
    let mut last_stage = None;
    let mut last_write = Instant::now();
    let stop = |cancelled: &AtomicBool, cancel_now: &Notify| {
        cancelled.store(true, Ordering::Relaxed);
        cancel_now.notify_one();
    };
    loop {
        let mut check = false;
        tokio::select! {
            _ = beat.tick() => check = true,
            s = signals.recv() => {
                // Someone touched this job (e.g. asked to cancel it): look now, not at the next beat.
                if matches!(&s, Ok(j) if j.as_str() == id.as_str()) {
                    check = true;
                }
            }
            p = progress.recv() => {
                // The pipeline has returned: everything buffered is written, so stop.
                let Some(p) = p else { return };
                // Write every stage change, otherwise at most four updates a second.
                let changed = last_stage != Some(p.stage);
                if changed || last_write.elapsed() >= Duration::from_millis(250) {
                    last_stage = Some(p.stage);
                    last_write = Instant::now();
                    let fraction = if p.fraction.is_finite() { p.fraction.clamp(0.0, 1.0) } else { 0.0 };
                    if let Err(e) = db
                        .report_progress(fence.clone(), p.stage, fraction, p.message)
                        .await
                    {
                        tracing::warn!(job = %id, error = %e, "could not record progress");
                    }
                }
            }
        }
        if check {
            match db.heartbeat(fence.clone(), lease_ms).await {
                Ok(Some(false)) => {}
                Ok(Some(true)) => stop(&cancelled, &cancel_now),
                Ok(None) => {
                    tracing::warn!(job = %id, "lease lost; stopping this attempt");
                    stop(&cancelled, &cancel_now);
                }
                Err(e) => tracing::warn!(job = %id, error = %e, "heartbeat failed"),
            }
        }
    }
}
