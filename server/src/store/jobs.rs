//! Jobs as the API sees them: submission (a frozen snapshot of what the job plans with, checked
//! and idempotent), reads, lists and the event log. Status changes after submission live in
//! `queue.rs`.

use rusqlite::{Connection, OptionalExtension, params};
use serde::{Deserialize, Serialize};

use super::instructions::find_instruction;
use super::page::page;
use super::queue::StageColumn;
use super::scenes::find_scene;
use super::{Db, NOW, unknown_value};
use crate::error::{AppError, AppResult};
use crate::ids::{ImageId, InstructionId, JobId};
use crate::model::{Decision, Job, JobStatus, ReviewStatus, Scene};
use crossinstruct_core::domain::Sketch;
use crossinstruct_core::plan::Mode;
use crossinstruct_pipeline::PlanOptions;

// ---- jobs --------------------------------------------------------------------------------------

/// What a job was submitted with, frozen.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Snapshot {
    pub instructions: Vec<SnapshotInstruction>,
    pub scene: Scene,
    pub mode: Mode,
    pub options: PlanOptions,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SnapshotInstruction {
    pub id: InstructionId,
    pub title: String,
    pub image_id: ImageId,
    pub sketch: Sketch,
}

const JOB_COLS: &str = "j.seq, j.id, j.status, j.stage, j.progress, j.message, j.error, j.mode, j.scene_id, \
    j.attempts, j.max_attempts, j.cancel_requested, j.created_at, j.updated_at, j.started_at, j.finished_at, \
    (SELECT group_concat(instruction_id, ' ') FROM (SELECT instruction_id FROM job_instructions ji \
     WHERE ji.job_id = j.id ORDER BY position)), \
    CASE WHEN j.status = 'succeeded' THEN \
      COALESCE((SELECT MAX(revision) FROM plan_revisions pr WHERE pr.job_id = j.id), 1) END, \
    (SELECT decision FROM reviews r WHERE r.job_id = j.id AND r.revision = \
      COALESCE((SELECT MAX(revision) FROM plan_revisions pr WHERE pr.job_id = j.id), 1) \
     ORDER BY r.seq DESC LIMIT 1)";

fn job_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<(i64, Job)> {
    let status: JobStatus = r.get(2)?;
    let mode: String = r.get(7)?;
    let mode = serde_json::from_value(serde_json::Value::String(mode.clone()))
        .map_err(|_| unknown_value(7, "job mode", &mode))?;
    let ids: Option<String> = r.get(16)?;
    Ok((
        r.get(0)?,
        Job {
            id: r.get(1)?,
            status,
            stage: r.get::<_, Option<StageColumn>>(3)?.map(|s| s.0),
            progress: r.get(4)?,
            message: r.get(5)?,
            error: r.get(6)?,
            mode,
            scene_id: r.get(8)?,
            attempts: r.get(9)?,
            max_attempts: r.get(10)?,
            cancel_requested: r.get::<_, i64>(11)? != 0,
            created_at: r.get(12)?,
            updated_at: r.get(13)?,
            started_at: r.get(14)?,
            finished_at: r.get(15)?,
            instruction_ids: ids
                .map(|s| s.split(' ').map(InstructionId::from).collect())
                .unwrap_or_default(),
            revision: r.get(17)?,
            review_status: match r.get::<_, Option<u32>>(17)? {
                Some(_) => Some(ReviewStatus::of(
                    r.get::<_, Option<String>>(18)?
                        .as_deref()
                        .and_then(Decision::parse),
                )),
                None => None,
            },
        },
    ))
}

pub(super) fn load_job(c: &Connection, id: &str) -> AppResult<Job> {
    c.query_row(
        &format!("SELECT {JOB_COLS} FROM jobs j WHERE j.id = ?1"),
        params![id],
        job_row,
    )
    .optional()?
    .map(|(_, j)| j)
    .ok_or_else(|| AppError::NotFound {
        what: "job",
        id: id.to_string(),
    })
}

/// Appends to a job's event log (inside the caller's transaction).
pub(super) fn add_event(
    tx: &Connection,
    job_id: &str,
    kind: &str,
    data: &serde_json::Value,
) -> AppResult<()> {
    tx.execute(
        &format!(
            "INSERT INTO job_events (job_id, kind, data, created_at) VALUES (?1, ?2, ?3, {NOW})"
        ),
        params![job_id, kind, data.to_string()],
    )?;
    Ok(())
}

pub(super) fn status_event(tx: &Connection, job_id: &str) -> AppResult<()> {
    let job = load_job(tx, job_id)?;
    add_event(
        tx,
        job_id,
        "status",
        &serde_json::json!({
            "status": job.status,
            "stage": job.stage,
            "progress": job.progress,
            "error": job.error,
            "attempts": job.attempts,
        }),
    )
}

pub struct Submitted {
    pub job: Job,
    /// False when an `Idempotency-Key` matched an earlier submission.
    pub created: bool,
}

pub struct Event {
    pub id: i64,
    pub kind: String,
    pub data: String,
}

impl Db {
    pub async fn submit_job(
        &self,
        request: crate::model::JobRequest,
        idempotency: Option<(String, String)>,
        max_attempts: u32,
        max_job_pixels: u64,
    ) -> AppResult<Submitted> {
        let submitted = self
            .write(move |tx| {
                if let Some((key, body_sha)) = &idempotency {
                    let existing: Option<(String, String)> = tx
                        .query_row(
                            "SELECT body_sha256, job_id FROM idempotency_keys WHERE key = ?1",
                            params![key],
                            |r| Ok((r.get(0)?, r.get(1)?)),
                        )
                        .optional()?;
                    if let Some((sha, job_id)) = existing {
                        if &sha != body_sha {
                            return Err(AppError::validation(
                                "Idempotency-Key",
                                "this Idempotency-Key was used with a different body; use a new key for a new job",
                            ));
                        }
                        return Ok(Submitted { job: load_job(tx, &job_id)?, created: false });
                    }
                }
                let snapshot = snapshot(tx, &request)?;
                check_job_pixels(tx, &snapshot, max_job_pixels)?;
                let id = JobId::generate();
                let mode = serde_json::to_value(request.mode)?;
                tx.execute(
                    &format!(
                        "INSERT INTO jobs (id, status, mode, scene_id, snapshot, max_attempts, run_after_ms, created_at, updated_at)
                         VALUES (?1, ?6, ?2, ?3, ?4, ?5, 0, {NOW}, {NOW})"
                    ),
                    params![
                        id,
                        mode.as_str().unwrap_or("crossinstruct"),
                        request.scene_id,
                        serde_json::to_string(&snapshot)?,
                        max_attempts,
                        JobStatus::Queued
                    ],
                )?;
                for (i, ins) in request.instruction_ids.iter().enumerate() {
                    tx.execute(
                        "INSERT INTO job_instructions (job_id, position, instruction_id) VALUES (?1, ?2, ?3)",
                        params![id, i as i64, ins],
                    )?;
                }
                if let Some((key, body_sha)) = &idempotency {
                    tx.execute(
                        &format!("INSERT INTO idempotency_keys (key, body_sha256, job_id, created_at) VALUES (?1, ?2, ?3, {NOW})"),
                        params![key, body_sha, id],
                    )?;
                }
                status_event(tx, &id)?;
                Ok(Submitted { job: load_job(tx, &id)?, created: true })
            })
            .await?;
        self.notify(&submitted.job.id);
        Ok(submitted)
    }

    pub async fn get_job(&self, id: JobId) -> AppResult<Job> {
        self.call(move |c| load_job(c, &id)).await
    }

    pub async fn list_jobs(
        &self,
        status: Option<JobStatus>,
        limit: u32,
        before: Option<i64>,
    ) -> AppResult<(Vec<Job>, Option<String>)> {
        self.call(move |c| {
            let mut stmt = c.prepare(&format!(
                "SELECT {JOB_COLS} FROM jobs j WHERE j.seq < ?1 AND (?2 IS NULL OR j.status = ?2)
                 ORDER BY j.seq DESC LIMIT ?3"
            ))?;
            let rows = stmt
                .query_map(
                    params![before.unwrap_or(i64::MAX), status, limit + 1],
                    job_row,
                )?
                .collect::<Result<Vec<_>, _>>()?;
            Ok(page(rows, limit))
        })
        .await
    }

    pub async fn events_after(
        &self,
        job_id: JobId,
        after: i64,
        limit: u32,
    ) -> AppResult<Vec<Event>> {
        self.call(move |c| {
            let mut stmt = c.prepare(
                "SELECT id, kind, data FROM job_events WHERE job_id = ?1 AND id > ?2 ORDER BY id LIMIT ?3",
            )?;
            let rows = stmt
                .query_map(params![job_id, after, limit], |r| {
                    Ok(Event { id: r.get(0)?, kind: r.get(1)?, data: r.get(2)? })
                })?
                .collect::<Result<Vec<_>, _>>()?;
            Ok(rows)
        })
        .await
    }

    pub async fn job_counts(&self) -> AppResult<Vec<(String, i64)>> {
        self.call(|c| {
            let mut stmt = c.prepare("SELECT status, count(*) FROM jobs GROUP BY status")?;
            let rows = stmt
                .query_map([], |r| Ok((r.get(0)?, r.get(1)?)))?
                .collect::<Result<Vec<_>, _>>()?;
            Ok(rows)
        })
        .await
    }
}

/// Planning decodes every instruction image and view of a job: their pixels, summed, must fit
/// the job's budget, or one job could hold gigabytes.
fn check_job_pixels(tx: &Connection, snapshot: &Snapshot, max_job_pixels: u64) -> AppResult<()> {
    let ids = snapshot
        .instructions
        .iter()
        .map(|i| &i.image_id)
        .chain(snapshot.scene.views.iter().map(|v| &v.image_id));
    let mut total: u64 = 0;
    for id in ids {
        let pixels: Option<i64> = tx
            .query_row(
                "SELECT width * height FROM images WHERE id = ?1",
                params![id],
                |r| r.get(0),
            )
            .optional()?;
        total = total.saturating_add(pixels.unwrap_or(0).max(0) as u64);
    }
    if total > max_job_pixels {
        return Err(AppError::validation(
            "scene_id",
            format!(
                "this job's images add up to {total} px; a job may decode at most {max_job_pixels} px \
                 (use smaller images, fewer views or fewer instructions)"
            ),
        ));
    }
    Ok(())
}

/// Resolves a job request into a frozen snapshot, checking every reference.
fn snapshot(tx: &Connection, request: &crate::model::JobRequest) -> AppResult<Snapshot> {
    if request.instruction_ids.is_empty() {
        return Err(AppError::validation(
            "instruction_ids",
            "name at least one instruction (an in-context example)",
        ));
    }
    if request.instruction_ids.len() > 16 {
        return Err(AppError::validation(
            "instruction_ids",
            "at most 16 instructions per job",
        ));
    }
    let options = request.options.clone().unwrap_or_default();
    options
        .check()
        .map_err(|(field, detail)| AppError::validation(field, detail))?;
    let mut instructions = Vec::new();
    for (i, id) in request.instruction_ids.iter().enumerate() {
        let ins = find_instruction(tx, id)?.ok_or_else(|| {
            AppError::validation(
                format!("instruction_ids[{i}]"),
                format!("no instruction with id {id:?}"),
            )
        })?;
        instructions.push(SnapshotInstruction {
            id: ins.id,
            title: ins.title,
            image_id: ins.image_id,
            sketch: Sketch {
                strokes: ins.strokes,
                texts: ins.texts,
            },
        });
    }
    let scene = find_scene(tx, &request.scene_id)?.ok_or_else(|| {
        AppError::validation(
            "scene_id",
            format!("no scene with id {:?}", request.scene_id),
        )
    })?;
    Ok(Snapshot {
        instructions,
        scene,
        mode: request.mode,
        options,
    })
}
