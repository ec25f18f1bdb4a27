//! The job state machine: every change of a job's status after it was submitted happens here.
//!
//! ```text
//!            claim                finish
//!  queued ───────────▶ running ───────────▶ succeeded | failed | cancelled
//!    ▲ │                 │
//!    │ │ cancel          │ finish (transient, attempts left), lease expired, server stopped
//!    │ ▼                 │
//!    │ cancelled         │ cancel: `cancel_requested`, and the next finish records `cancelled`
//!    └───────────────────┘
//! ```
//!
//! A worker holds a running job through a lease; every call it makes while it holds one is
//! fenced by its [`LeaseFence`] (job, owner, attempt number), so a worker whose lease was lost
//! (it stalled, the server restarted, another worker took the job) can neither extend, report on
//! nor finish the job: this is what makes success happen exactly once.

use rusqlite::types::{FromSql, FromSqlError, FromSqlResult, ToSql, ToSqlOutput, ValueRef};
use rusqlite::{OptionalExtension, params};

use super::jobs::{add_event, load_job, status_event};
use super::{Db, NOW, Snapshot, now_ms};
use crate::error::{AppError, AppResult};
use crate::ids::JobId;
use crate::model::{Job, JobStatus};
use crossinstruct_core::plan::{Plan, Stage};

use JobStatus::{Cancelled, Failed, Queued, Running, Succeeded};

impl ToSql for JobStatus {
    fn to_sql(&self) -> rusqlite::Result<ToSqlOutput<'_>> {
        Ok(self.as_str().into())
    }
}

impl FromSql for JobStatus {
    fn column_result(value: ValueRef<'_>) -> FromSqlResult<Self> {
        let text = value.as_str()?;
        JobStatus::parse(text).ok_or_else(|| {
            FromSqlError::Other(format!("unknown job status {text:?} in the database").into())
        })
    }
}

/// The `stage` column: a pipeline stage by its wire name (core's `Stage` carries no SQL).
pub(crate) struct StageColumn(pub Stage);

impl ToSql for StageColumn {
    fn to_sql(&self) -> rusqlite::Result<ToSqlOutput<'_>> {
        Ok(self.0.as_str().into())
    }
}

impl FromSql for StageColumn {
    fn column_result(value: ValueRef<'_>) -> FromSqlResult<Self> {
        let text = value.as_str()?;
        Stage::parse(text).map(StageColumn).ok_or_else(|| {
            FromSqlError::Other(format!("unknown job stage {text:?} in the database").into())
        })
    }
}

/// Who holds a running job: the job, the lease owner and the attempt the lease was granted for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LeaseFence {
    pub job_id: JobId,
    pub worker: String,
    pub attempt: u32,
}

/// A job a worker has claimed.
pub struct Claimed {
    pub fence: LeaseFence,
    pub snapshot: Snapshot,
}

/// How an attempt ended, as the worker reports it.
#[derive(Debug, Clone)]
pub enum Outcome {
    Succeeded(Box<Plan>),
    Failed(String),
    Transient(String),
    Cancelled,
}

/// The SQL condition that a row is the job `?1` still held by owner `?2` for attempt `?3`.
const FENCED: &str = "id = ?1 AND status = ?4 AND lease_owner = ?2 AND attempts = ?3";

/// Ends a lease on a row.
const RELEASE: &str = "lease_owner = NULL, lease_expires_ms = NULL";

impl Db {
    /// Cancels a queued job at once; asks a running one to stop. Finished jobs are a conflict,
    /// except that cancelling a cancelled job again is a no-op.
    pub async fn cancel_job(&self, id: JobId) -> AppResult<Job> {
        let job = self
            .write(move |tx| {
                let job = load_job(tx, &id)?;
                match job.status {
                    Queued => {
                        tx.execute(
                            &format!(
                                "UPDATE jobs SET status = ?2, cancel_requested = 1, finished_at = {NOW},
                                 updated_at = {NOW}, message = 'cancelled before it started' WHERE id = ?1"
                            ),
                            params![id, Cancelled],
                        )?;
                        status_event(tx, &id)?;
                    }
                    Running => {
                        if !job.cancel_requested {
                            tx.execute(
                                &format!("UPDATE jobs SET cancel_requested = 1, updated_at = {NOW} WHERE id = ?1"),
                                params![id],
                            )?;
                            add_event(tx, &id, "cancel_requested", &serde_json::json!({}))?;
                        }
                    }
                    Cancelled => {}
                    Succeeded | Failed => {
                        return Err(AppError::Conflict(format!(
                            "job {id} already {}; only queued or running jobs can be cancelled",
                            job.status.as_str()
                        )));
                    }
                }
                load_job(tx, &id)
            })
            .await?;
        self.notify(&job.id);
        Ok(job)
    }

    /// Puts back jobs whose lease has expired (`expired_before_ms` = now), or every running job
    /// when called at start-up with `i64::MAX`: this process holds the data directory's lock,
    /// so no other live worker can own them. The interrupted attempt is recorded; a job that
    /// has used all its attempts fails instead of looping forever.
    pub async fn requeue_expired(&self, expired_before_ms: i64) -> AppResult<Vec<JobId>> {
        let ids = self
            .write(move |tx| {
                let ids: Vec<(JobId, u32, u32)> = {
                    let mut stmt = tx.prepare(
                        "SELECT id, attempts, max_attempts FROM jobs WHERE status = ?2 AND coalesce(lease_expires_ms, 0) < ?1",
                    )?;
                    stmt.query_map(params![expired_before_ms, Running], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))?
                        .collect::<Result<Vec<_>, _>>()?
                };
                for (id, attempts, max) in &ids {
                    tx.execute(
                        &format!(
                            "UPDATE job_attempts SET outcome = 'interrupted', finished_at = {NOW}
                             WHERE job_id = ?1 AND attempt = ?2 AND outcome IS NULL"
                        ),
                        params![id, attempts],
                    )?;
                    // Interruptions get a little more room than failures: a restart is not the
                    // job's fault, but a job that kills the server every time must not loop.
                    if attempts >= &(max + 2) {
                        tx.execute(
                            &format!(
                                "UPDATE jobs SET status = ?2, {RELEASE},
                                 error = 'the job was interrupted on every attempt', finished_at = {NOW}, updated_at = {NOW}
                                 WHERE id = ?1"
                            ),
                            params![id, Failed],
                        )?;
                    } else {
                        tx.execute(
                            &format!(
                                "UPDATE jobs SET status = ?2, {RELEASE},
                                 message = 'interrupted; queued again', updated_at = {NOW} WHERE id = ?1"
                            ),
                            params![id, Queued],
                        )?;
                    }
                    status_event(tx, id)?;
                }
                Ok(ids.into_iter().map(|(id, _, _)| id).collect::<Vec<_>>())
            })
            .await?;
        for id in &ids {
            self.notify(id);
        }
        Ok(ids)
    }

    /// Atomically takes the oldest runnable queued job, with a lease for `worker`.
    pub async fn claim(&self, worker: String, lease_ms: i64) -> AppResult<Option<Claimed>> {
        let claimed = self
            .write(move |tx| {
                let now = now_ms();
                let row: Option<(JobId, u32, String)> = tx
                    .query_row(
                        &format!(
                            "UPDATE jobs SET status = ?4, attempts = attempts + 1, lease_owner = ?1,
                               lease_expires_ms = ?2, started_at = coalesce(started_at, {NOW}), updated_at = {NOW},
                               message = NULL
                             WHERE id = (SELECT id FROM jobs WHERE status = ?5 AND run_after_ms <= ?3
                                         ORDER BY seq LIMIT 1)
                             RETURNING id, attempts, snapshot"
                        ),
                        params![worker, now + lease_ms, now, Running, Queued],
                        |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)),
                    )
                    .optional()?;
                let Some((job_id, attempt, snapshot)) = row else {
                    return Ok(None);
                };
                tx.execute(
                    &format!("INSERT INTO job_attempts (job_id, attempt, worker, started_at) VALUES (?1, ?2, ?3, {NOW})"),
                    params![job_id, attempt, worker],
                )?;
                status_event(tx, &job_id)?;
                let snapshot: Snapshot = serde_json::from_str(&snapshot)?;
                Ok(Some(Claimed {
                    fence: LeaseFence { job_id, worker, attempt },
                    snapshot,
                }))
            })
            .await?;
        if let Some(c) = &claimed {
            self.notify(&c.fence.job_id);
        }
        Ok(claimed)
    }

    /// Extends a lease. Returns `None` when the lease is lost (another worker or a restart took
    /// the job), otherwise whether cancellation was requested.
    pub async fn heartbeat(&self, fence: LeaseFence, lease_ms: i64) -> AppResult<Option<bool>> {
        self.write(move |tx| {
            Ok(tx
                .query_row(
                    &format!(
                        "UPDATE jobs SET lease_expires_ms = ?5 WHERE {FENCED} RETURNING cancel_requested"
                    ),
                    params![
                        fence.job_id,
                        fence.worker,
                        fence.attempt,
                        Running,
                        now_ms() + lease_ms
                    ],
                    |r| r.get::<_, i64>(0),
                )
                .optional()?
                .map(|c| c != 0))
        })
        .await
    }

    /// Records where a running job stands (and logs it as a `progress` event) while its lease
    /// holds; a lost lease makes this a no-op.
    pub async fn report_progress(
        &self,
        fence: LeaseFence,
        stage: Stage,
        progress: f64,
        message: String,
    ) -> AppResult<()> {
        let id = fence.job_id.clone();
        self.write(move |tx| {
            let n = tx.execute(
                &format!(
                    "UPDATE jobs SET stage = ?5, progress = ?6, message = ?7, updated_at = {NOW} WHERE {FENCED}"
                ),
                params![
                    fence.job_id,
                    fence.worker,
                    fence.attempt,
                    Running,
                    StageColumn(stage),
                    progress,
                    message
                ],
            )?;
            if n > 0 {
                add_event(
                    tx,
                    &fence.job_id,
                    "progress",
                    &serde_json::json!({"stage": stage, "progress": progress, "message": message}),
                )?;
            }
            Ok(())
        })
        .await?;
        self.notify(&id);
        Ok(())
    }

    /// Records how an attempt ended, while its lease holds. Returns what was recorded
    /// (`succeeded`, `failed`, `transient` or `cancelled`: a job whose cancellation was asked
    /// for is cancelled whatever the attempt's outcome), or `None` when the lease was lost.
    pub async fn finish(
        &self,
        fence: LeaseFence,
        outcome: Outcome,
        backoff_ms: i64,
    ) -> AppResult<Option<&'static str>> {
        let id = fence.job_id.clone();
        // Written before the transaction: a plan that cannot be stored is the attempt's failure.
        let (outcome, plan_json) = match outcome {
            Outcome::Succeeded(plan) => match serde_json::to_string(&plan) {
                Ok(json) => (Outcome::Succeeded(plan), Some(json)),
                Err(e) => (
                    Outcome::Failed(format!("the plan could not be stored: {e}")),
                    None,
                ),
            },
            other => (other, None),
        };
        let done = self
            .write(move |tx| {
                let LeaseFence { job_id: id, worker, attempt } = fence;
                let current: Option<(i64, u32, u32)> = tx
                    .query_row(
                        &format!(
                            "SELECT cancel_requested, attempts, max_attempts FROM jobs WHERE {FENCED}"
                        ),
                        params![id, worker, attempt, Running],
                        |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)),
                    )
                    .optional()?;
                let Some((cancel_requested, attempts, max_attempts)) = current else {
                    return Ok(None);
                };
                let outcome = match outcome {
                    Outcome::Succeeded(_) | Outcome::Transient(_) | Outcome::Failed(_)
                        if cancel_requested != 0 =>
                    {
                        Outcome::Cancelled
                    }
                    o => o,
                };
                let (label, error) = match &outcome {
                    Outcome::Succeeded(_) => {
                        tx.execute(
                            &format!(
                                "UPDATE jobs SET status = ?2, plan = ?3, completions = completions + 1,
                                 progress = 1, error = NULL, message = NULL, {RELEASE}, finished_at = {NOW}, updated_at = {NOW}
                                 WHERE id = ?1"
                            ),
                            params![id, Succeeded, plan_json],
                        )?;
                        ("succeeded", None)
                    }
                    Outcome::Failed(e) => {
                        tx.execute(
                            &format!(
                                "UPDATE jobs SET status = ?2, error = ?3, {RELEASE}, finished_at = {NOW}, updated_at = {NOW}
                                 WHERE id = ?1"
                            ),
                            params![id, Failed, e],
                        )?;
                        ("failed", Some(e.clone()))
                    }
                    Outcome::Transient(e) if attempts < max_attempts => {
                        tx.execute(
                            &format!(
                                "UPDATE jobs SET status = ?2, error = ?3, run_after_ms = ?4,
                                 message = 'temporary failure; will retry', {RELEASE}, updated_at = {NOW} WHERE id = ?1"
                            ),
                            params![id, Queued, e, now_ms() + backoff_ms],
                        )?;
                        ("transient", Some(e.clone()))
                    }
                    Outcome::Transient(e) => {
                        let e = format!("gave up after {attempts} attempts; last error: {e}");
                        tx.execute(
                            &format!(
                                "UPDATE jobs SET status = ?2, error = ?3, {RELEASE}, finished_at = {NOW}, updated_at = {NOW}
                                 WHERE id = ?1"
                            ),
                            params![id, Failed, e],
                        )?;
                        ("failed", Some(e))
                    }
                    Outcome::Cancelled => {
                        tx.execute(
                            &format!(
                                "UPDATE jobs SET status = ?2, message = 'cancelled while running', {RELEASE},
                                 finished_at = {NOW}, updated_at = {NOW} WHERE id = ?1"
                            ),
                            params![id, Cancelled],
                        )?;
                        ("cancelled", None)
                    }
                };
                tx.execute(
                    &format!(
                        "UPDATE job_attempts SET outcome = ?3, error = ?4, finished_at = {NOW}
                         WHERE job_id = ?1 AND attempt = ?2"
                    ),
                    params![id, attempt, label, error],
                )?;
                status_event(tx, &id)?;
                Ok(Some(label))
            })
            .await?;
        self.notify(&id);
        Ok(done)
    }

    /// Gives back every job this worker pool holds (graceful shutdown). The attempt stays counted
    /// (its row in `job_attempts` says `interrupted`), so attempt numbers never repeat.
    pub async fn release_owned(&self, owner_prefix: String) -> AppResult<usize> {
        self.write(move |tx| {
            let ids: Vec<(JobId, u32)> = {
                let mut stmt = tx.prepare(
                    "SELECT id, attempts FROM jobs WHERE status = ?2 AND lease_owner LIKE ?1 || '%'",
                )?;
                stmt.query_map(params![owner_prefix, Running], |r| Ok((r.get(0)?, r.get(1)?)))?
                    .collect::<Result<Vec<_>, _>>()?
            };
            for (id, attempt) in &ids {
                tx.execute(
                    &format!("UPDATE job_attempts SET outcome = 'interrupted', finished_at = {NOW} WHERE job_id = ?1 AND attempt = ?2"),
                    params![id, attempt],
                )?;
                tx.execute(
                    &format!(
                        "UPDATE jobs SET status = ?2, {RELEASE}, message = 'server stopped; queued again', updated_at = {NOW}
                         WHERE id = ?1"
                    ),
                    params![id, Queued],
                )?;
                status_event(tx, id)?;
            }
            Ok(ids.len())
        })
        .await
    }
}
