//! Refinements as the API sees them (submit, read, list, cancel, events, downloads) and as the
//! runner drives them (claim, progress, curve points, finish, requeue after a restart).
//!
//! ```text
//!            claim                 finish
//!  queued ───────────▶ running ───────────▶ succeeded | failed | cancelled
//!    ▲ │                 │
//!    │ │ cancel          │ server stopped or died (attempts left): queued again, from scratch
//!    │ ▼                 │ cancel: `cancel_requested`; the run stops at its next episode
//!    │ cancelled         │
//!    └───────────────────┘
//! ```
//!
//! A run is held by one runner for one attempt; every call the runner makes is fenced by its
//! [`RunKey`], so a run that was given back (server stopped) cannot write into a later attempt.
//! The result (report, policy, dataset) lands in the transaction that marks the run succeeded.

use rusqlite::{Connection, OptionalExtension, params};

use super::jobs::{Event, load_job};
use super::page::page;
use super::{Db, NOW, Snapshot, unknown_value};
use crate::error::{AppError, AppResult};
use crate::ids::JobId;
use crate::model::{
    JobStatus, Refinement, RefinementCurvePoint, RefinementRequest, RefinementSettings,
};

use JobStatus::{Cancelled, Failed, Queued, Running, Succeeded};

/// The runner's hold on a running refinement.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunKey {
    pub job_id: JobId,
    pub n: u32,
    pub runner: String,
    pub attempt: u32,
}

impl RunKey {
    /// The key the event channel carries for this run.
    pub fn topic(&self) -> String {
        topic(&self.job_id, self.n)
    }
}

pub fn topic(job_id: &str, n: u32) -> String {
    format!("{job_id}/refinements/{n}")
}

/// A refinement the runner has claimed, with the job it refines.
pub struct ClaimedRefinement {
    pub key: RunKey,
    pub settings: RefinementSettings,
    pub snapshot: Snapshot,
}

/// How a run ended, as the runner reports it.
pub enum RunOutcome {
    Succeeded {
        report: serde_json::Value,
        policy: Vec<u8>,
        dataset: Vec<u8>,
    },
    Failed(String),
    Cancelled,
    /// The server is stopping: the run goes back in the queue (it starts over).
    Interrupted,
}

/// What a finished run lets one download.
#[derive(Debug, Clone, Copy)]
pub enum Artifact {
    Policy,
    Dataset,
}

const COLS: &str = "seq, job_id, n, status, progress, message, error, settings, curve, report, \
    attempts, max_attempts, cancel_requested, created_at, updated_at, started_at, finished_at";

/// The SQL condition that a row is the run `?1`/`?2` still held by runner `?3` for attempt `?4`.
const FENCED: &str =
    "job_id = ?1 AND n = ?2 AND runner = ?3 AND attempts = ?4 AND status = 'running'";

fn row(r: &rusqlite::Row<'_>) -> rusqlite::Result<(i64, Refinement)> {
    let status: JobStatus = r.get(3)?;
    let settings: String = r.get(7)?;
    let settings: RefinementSettings = serde_json::from_str(&settings)
        .map_err(|_| unknown_value(7, "refinement settings", &settings))?;
    let curve: String = r.get(8)?;
    let curve: Vec<RefinementCurvePoint> =
        serde_json::from_str(&curve).map_err(|_| unknown_value(8, "refinement curve", &curve))?;
    let report: Option<String> = r.get(9)?;
    let report = report
        .map(|text| {
            serde_json::from_str::<serde_json::Value>(&text)
                .map_err(|_| unknown_value(9, "refinement report", &text))
        })
        .transpose()?;
    let job_id: JobId = r.get(1)?;
    let n: u32 = r.get(2)?;
    let url = |what: &str| {
        (status == Succeeded).then(|| format!("/api/jobs/{job_id}/refinements/{n}/{what}"))
    };
    Ok((
        r.get(0)?,
        Refinement {
            policy_url: url("policy"),
            dataset_url: url("dataset"),
            job_id: job_id.clone(),
            n,
            status,
            progress: r.get(4)?,
            message: r.get(5)?,
            error: r.get(6)?,
            settings,
            curve,
            report,
            attempts: r.get(10)?,
            max_attempts: r.get(11)?,
            cancel_requested: r.get::<_, i64>(12)? != 0,
            created_at: r.get(13)?,
            updated_at: r.get(14)?,
            started_at: r.get(15)?,
            finished_at: r.get(16)?,
        },
    ))
}

fn load(c: &Connection, job_id: &str, n: u32) -> AppResult<Refinement> {
    c.query_row(
        &format!("SELECT {COLS} FROM refinements WHERE job_id = ?1 AND n = ?2"),
        params![job_id, n],
        row,
    )
    .optional()?
    .map(|(_, r)| r)
    .ok_or_else(|| {
        // Say which half is missing: the job, or its refinement.
        match load_job(c, job_id) {
            Err(e) => e,
            Ok(_) => AppError::NotFound {
                what: "refinement",
                id: format!("{job_id}/refinements/{n}"),
            },
        }
    })
}

fn add_event(
    tx: &Connection,
    job_id: &str,
    n: u32,
    kind: &str,
    data: &serde_json::Value,
) -> AppResult<()> {
    tx.execute(
        &format!(
            "INSERT INTO refinement_events (job_id, n, kind, data, created_at) VALUES (?1, ?2, ?3, ?4, {NOW})"
        ),
        params![job_id, n, kind, data.to_string()],
    )?;
    Ok(())
}

fn status_event(tx: &Connection, job_id: &str, n: u32) -> AppResult<()> {
    let r = load(tx, job_id, n)?;
    add_event(
        tx,
        job_id,
        n,
        "status",
        &serde_json::json!({
            "status": r.status,
            "progress": r.progress,
            "message": r.message,
            "error": r.error,
            "attempts": r.attempts,
        }),
    )
}

/// Puts a running refinement back in the queue (its attempt stays counted), or fails it when it
/// has used its attempts. The run starts over, so its curve so far goes.
fn requeue(tx: &Connection, job_id: &str, n: u32) -> AppResult<()> {
    tx.execute(
        &format!(
            "UPDATE refinements SET
               status = CASE WHEN attempts < max_attempts THEN 'queued' ELSE 'failed' END,
               error = CASE WHEN attempts < max_attempts THEN NULL
                       ELSE 'the server stopped while this refinement ran, ' || attempts || ' times' END,
               message = CASE WHEN attempts < max_attempts THEN 'server stopped; queued again' ELSE NULL END,
               finished_at = CASE WHEN attempts < max_attempts THEN NULL ELSE {NOW} END,
               runner = NULL, progress = 0, curve = '[]', cancel_requested = 0, updated_at = {NOW}
             WHERE job_id = ?1 AND n = ?2"
        ),
        params![job_id, n],
    )?;
    status_event(tx, job_id, n)
}

impl Db {
    /// Queues a refinement of a succeeded job.
    pub async fn submit_refinement(
        &self,
        job_id: JobId,
        request: RefinementRequest,
        max_attempts: u32,
    ) -> AppResult<Refinement> {
        let made = self
            .write(move |tx| {
                let job = load_job(tx, &job_id)?;
                match job.status {
                    Succeeded => {}
                    Failed => {
                        return Err(AppError::Conflict(format!(
                            "job {job_id} failed, so it has no plan to refine: {}",
                            job.error.as_deref().unwrap_or_default()
                        )));
                    }
                    other => {
                        return Err(AppError::Conflict(format!(
                            "job {job_id} is {}; a job can be refined once it has succeeded",
                            other.as_str()
                        )));
                    }
                }
                let snapshot: String = tx.query_row(
                    "SELECT snapshot FROM jobs WHERE id = ?1",
                    params![job_id],
                    |r| r.get(0),
                )?;
                let snapshot: Snapshot = serde_json::from_str(&snapshot)?;
                let scene_task =
                    crate::refinement::parse_scene_name(&snapshot.scene.name).map(|(task, _)| task);
                let settings = crate::refinement::resolve(request, scene_task.as_deref())?;
                let n: u32 = tx.query_row(
                    "SELECT COALESCE(MAX(n), 0) + 1 FROM refinements WHERE job_id = ?1",
                    params![job_id],
                    |r| r.get(0),
                )?;
                tx.execute(
                    &format!(
                        "INSERT INTO refinements (job_id, n, seq, status, settings, max_attempts, created_at, updated_at)
                         VALUES (?1, ?2, (SELECT COALESCE(MAX(seq), 0) + 1 FROM refinements), 'queued', ?3, ?4, {NOW}, {NOW})"
                    ),
                    params![job_id, n, serde_json::to_string(&settings)?, max_attempts],
                )?;
                status_event(tx, &job_id, n)?;
                load(tx, &job_id, n)
            })
            .await?;
        self.notify(&topic(&made.job_id, made.n));
        Ok(made)
    }

    pub async fn get_refinement(&self, job_id: JobId, n: u32) -> AppResult<Refinement> {
        self.call(move |c| load(c, &job_id, n)).await
    }

    /// A job's refinements, newest first.
    pub async fn list_refinements(
        &self,
        job_id: JobId,
        limit: u32,
        before: Option<i64>,
    ) -> AppResult<(Vec<Refinement>, Option<String>)> {
        self.call(move |c| {
            load_job(c, &job_id)?;
            let mut stmt = c.prepare(&format!(
                "SELECT {COLS} FROM refinements WHERE job_id = ?1 AND seq < ?2 ORDER BY seq DESC LIMIT ?3"
            ))?;
            let rows = stmt
                .query_map(params![job_id, before.unwrap_or(i64::MAX), limit + 1], row)?
                .collect::<Result<Vec<_>, _>>()?;
            Ok(page(rows, limit))
        })
        .await
    }

    /// Cancels a queued refinement at once; asks a running one to stop. A finished one is a
    /// conflict, except that cancelling a cancelled one again changes nothing.
    pub async fn cancel_refinement(&self, job_id: JobId, n: u32) -> AppResult<Refinement> {
        let topic = topic(&job_id, n);
        let r = self
            .write(move |tx| {
                let r = load(tx, &job_id, n)?;
                match r.status {
                    Queued => {
                        tx.execute(
                            &format!(
                                "UPDATE refinements SET status = 'cancelled', cancel_requested = 1, finished_at = {NOW},
                                 updated_at = {NOW}, message = 'cancelled before it started' WHERE job_id = ?1 AND n = ?2"
                            ),
                            params![job_id, n],
                        )?;
                        status_event(tx, &job_id, n)?;
                    }
                    Running if !r.cancel_requested => {
                        tx.execute(
                            &format!(
                                "UPDATE refinements SET cancel_requested = 1, updated_at = {NOW} WHERE job_id = ?1 AND n = ?2"
                            ),
                            params![job_id, n],
                        )?;
                        add_event(tx, &job_id, n, "cancel_requested", &serde_json::json!({}))?;
                    }
                    Running | Cancelled => {}
                    Succeeded | Failed => {
                        return Err(AppError::Conflict(format!(
                            "refinement {job_id}/refinements/{n} has already {}",
                            r.status.as_str()
                        )));
                    }
                }
                load(tx, &job_id, n)
            })
            .await?;
        self.notify(&topic);
        Ok(r)
    }

    pub async fn refinement_events_after(
        &self,
        job_id: JobId,
        n: u32,
        after: i64,
        limit: u32,
    ) -> AppResult<Vec<Event>> {
        self.call(move |c| {
            let mut stmt = c.prepare(
                "SELECT id, kind, data FROM refinement_events WHERE job_id = ?1 AND n = ?2 AND id > ?3
                 ORDER BY id LIMIT ?4",
            )?;
            let rows = stmt
                .query_map(params![job_id, n, after, limit], |r| {
                    Ok(Event {
                        id: r.get(0)?,
                        kind: r.get(1)?,
                        data: r.get(2)?,
                    })
                })?
                .collect::<Result<Vec<_>, _>>()?;
            Ok(rows)
        })
        .await
    }

    /// A finished run's policy or dataset; a 409 that says why when there is none (yet).
    pub async fn refinement_artifact(
        &self,
        job_id: JobId,
        n: u32,
        artifact: Artifact,
    ) -> AppResult<Vec<u8>> {
        self.call(move |c| {
            let r = load(c, &job_id, n)?;
            if r.status != Succeeded {
                let why = match r.status {
                    Failed => format!("it failed: {}", r.error.as_deref().unwrap_or_default()),
                    other => format!("it is {}", other.as_str()),
                };
                return Err(AppError::Conflict(format!(
                    "refinement {job_id}/refinements/{n} has no result: {why}"
                )));
            }
            let column = match artifact {
                Artifact::Policy => "policy",
                Artifact::Dataset => "dataset",
            };
            let bytes: Option<Vec<u8>> = c.query_row(
                &format!("SELECT {column} FROM refinements WHERE job_id = ?1 AND n = ?2"),
                params![job_id, n],
                |r| r.get(0),
            )?;
            bytes.ok_or_else(|| {
                AppError::internal(format!("refinement {job_id}/{n} has no {column}"))
            })
        })
        .await
    }

    // ---- the runner's side ---------------------------------------------------------------------

    /// Takes the oldest queued refinement.
    pub async fn claim_refinement(&self, runner: String) -> AppResult<Option<ClaimedRefinement>> {
        let claimed = self
            .write(move |tx| {
                let claimed: Option<(JobId, u32, u32, String)> = tx
                    .query_row(
                        &format!(
                            "UPDATE refinements SET status = 'running', attempts = attempts + 1, runner = ?1,
                               started_at = COALESCE(started_at, {NOW}), updated_at = {NOW}, message = NULL
                             WHERE seq = (SELECT seq FROM refinements WHERE status = 'queued' ORDER BY seq LIMIT 1)
                             RETURNING job_id, n, attempts, settings"
                        ),
                        params![runner],
                        |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?)),
                    )
                    .optional()?;
                let Some((job_id, n, attempt, settings)) = claimed else {
                    return Ok(None);
                };
                let snapshot: String = tx.query_row(
                    "SELECT snapshot FROM jobs WHERE id = ?1",
                    params![job_id],
                    |r| r.get(0),
                )?;
                status_event(tx, &job_id, n)?;
                Ok(Some(ClaimedRefinement {
                    key: RunKey {
                        job_id,
                        n,
                        runner,
                        attempt,
                    },
                    settings: serde_json::from_str(&settings)?,
                    snapshot: serde_json::from_str(&snapshot)?,
                }))
            })
            .await?;
        if let Some(c) = &claimed {
            self.notify(&c.key.topic());
        }
        Ok(claimed)
    }

    /// Records where a run stands (and logs it as a `progress` event). Returns whether the run
    /// should stop: it was asked to, or it is no longer this runner's.
    pub async fn refinement_progress(
        &self,
        key: RunKey,
        fraction: f64,
        message: String,
    ) -> AppResult<bool> {
        let topic = key.topic();
        let stop = self
            .write(move |tx| {
                let cancel: Option<i64> = tx
                    .query_row(
                        &format!(
                            "UPDATE refinements SET progress = ?5, message = ?6, updated_at = {NOW}
                             WHERE {FENCED} RETURNING cancel_requested"
                        ),
                        params![
                            key.job_id,
                            key.n,
                            key.runner,
                            key.attempt,
                            fraction,
                            message
                        ],
                        |r| r.get(0),
                    )
                    .optional()?;
                if cancel.is_some() {
                    add_event(
                        tx,
                        &key.job_id,
                        key.n,
                        "progress",
                        &serde_json::json!({"progress": fraction, "message": message}),
                    )?;
                }
                Ok(cancel.is_none_or(|c| c != 0))
            })
            .await?;
        self.notify(&topic);
        Ok(stop)
    }

    /// Appends an evaluation to the run's curve (and logs it as a `curve` event).
    pub async fn refinement_curve_point(
        &self,
        key: RunKey,
        point: RefinementCurvePoint,
    ) -> AppResult<()> {
        let topic = key.topic();
        self.write(move |tx| {
            let curve: Option<String> = tx
                .query_row(
                    &format!("SELECT curve FROM refinements WHERE {FENCED}"),
                    params![key.job_id, key.n, key.runner, key.attempt],
                    |r| r.get(0),
                )
                .optional()?;
            let Some(curve) = curve else { return Ok(()) };
            let mut curve: Vec<RefinementCurvePoint> = serde_json::from_str(&curve)?;
            curve.push(point.clone());
            tx.execute(
                &format!("UPDATE refinements SET curve = ?5, updated_at = {NOW} WHERE {FENCED}"),
                params![
                    key.job_id,
                    key.n,
                    key.runner,
                    key.attempt,
                    serde_json::to_string(&curve)?
                ],
            )?;
            add_event(
                tx,
                &key.job_id,
                key.n,
                "curve",
                &serde_json::to_value(&point)?,
            )
        })
        .await?;
        self.notify(&topic);
        Ok(())
    }

    /// Whether the run was asked to stop (or is no longer this runner's).
    pub async fn refinement_should_stop(&self, key: RunKey) -> AppResult<bool> {
        self.call(move |c| {
            let cancel: Option<i64> = c
                .query_row(
                    &format!("SELECT cancel_requested FROM refinements WHERE {FENCED}"),
                    params![key.job_id, key.n, key.runner, key.attempt],
                    |r| r.get(0),
                )
                .optional()?;
            Ok(cancel.is_none_or(|c| c != 0))
        })
        .await
    }

    /// Records how a run ended; `false` when the run was no longer this runner's.
    pub async fn finish_refinement(&self, key: RunKey, outcome: RunOutcome) -> AppResult<bool> {
        let topic = key.topic();
        let done = self
            .write(move |tx| {
                let fence = params![key.job_id, key.n, key.runner, key.attempt];
                let held: bool = tx
                    .query_row(
                        &format!("SELECT COUNT(*) FROM refinements WHERE {FENCED}"),
                        fence,
                        |r| r.get::<_, i64>(0),
                    )?
                    > 0;
                if !held {
                    return Ok(false);
                }
                let (job_id, n) = (&key.job_id, key.n);
                // Status, message (None keeps the last), error, and the result's three columns.
                type Finish = (
                    &'static str,
                    Option<&'static str>,
                    Option<String>,
                    Option<String>,
                    Option<Vec<u8>>,
                    Option<Vec<u8>>,
                );
                let (status, message, error, report, policy, dataset): Finish = match outcome {
                    RunOutcome::Succeeded {
                        report,
                        policy,
                        dataset,
                    } => (
                        "succeeded",
                        Some("done"),
                        None,
                        Some(report.to_string()),
                        Some(policy),
                        Some(dataset),
                    ),
                    RunOutcome::Failed(error) => ("failed", None, Some(error), None, None, None),
                    RunOutcome::Cancelled => (
                        "cancelled",
                        Some("cancelled while it ran"),
                        None,
                        None,
                        None,
                        None,
                    ),
                    RunOutcome::Interrupted => {
                        requeue(tx, job_id, n)?;
                        return Ok(true);
                    }
                };
                tx.execute(
                    &format!(
                        "UPDATE refinements SET status = ?3, message = COALESCE(?4, message), error = ?5,
                           report = ?6, policy = ?7, dataset = ?8,
                           progress = CASE WHEN ?3 = 'succeeded' THEN 1 ELSE progress END,
                           runner = NULL, finished_at = {NOW}, updated_at = {NOW}
                         WHERE job_id = ?1 AND n = ?2"
                    ),
                    params![job_id, n, status, message, error, report, policy, dataset],
                )?;
                status_event(tx, job_id, n)?;
                Ok(true)
            })
            .await?;
        self.notify(&topic);
        Ok(done)
    }

    /// At start-up (this process holds the data directory, so no run is really running): every
    /// run left `running` goes back in the queue, or fails when it has used its attempts.
    pub async fn requeue_refinements(&self) -> AppResult<usize> {
        self.write(|tx| {
            let runs: Vec<(String, u32)> = {
                let mut stmt =
                    tx.prepare("SELECT job_id, n FROM refinements WHERE status = 'running'")?;
                stmt.query_map([], |r| Ok((r.get(0)?, r.get(1)?)))?
                    .collect::<Result<Vec<_>, _>>()?
            };
            for (job_id, n) in &runs {
                requeue(tx, job_id, *n)?;
            }
            Ok(runs.len())
        })
        .await
    }
}
