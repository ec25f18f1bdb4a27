//! Revisions and reviews of a job's plan. Revision 1 is `jobs.plan` as the pipeline wrote it;
//! edits insert revisions ≥ 2 and reviews insert decisions, so nothing once stored changes. The
//! checks that make an approved revision immutable run inside the inserting transaction.

use rusqlite::{Connection, OptionalExtension, params};

use super::jobs::load_job;
use super::page::page;
use super::{Db, NOW, Snapshot};
use crate::error::{AppError, AppResult};
use crate::export::Provenance;
use crate::ids::{JobId, ReviewId};
use crate::model::{
    Decision, Job, JobStatus, Review, ReviewBody, ReviewStatus, RevisionBody, RevisionSummary,
};
use crate::review_policy;
use crate::revise::{Edit, apply_edits};
use crossinstruct_core::domain::validate_view_camera;
use crossinstruct_core::plan::Plan;

const MAX_NAME: usize = 100;
const MAX_COMMENT: usize = 4000;

/// A job that has a plan, or the 409 that says why it has none (every plan route asks here).
fn succeeded_job(c: &Connection, job_id: &str) -> AppResult<Job> {
    let job = load_job(c, job_id)?;
    let why = match job.status {
        JobStatus::Succeeded => return Ok(job),
        JobStatus::Queued | JobStatus::Running => format!(
            "job {job_id} is {}; its plan (to view, review, revise or export) is available once it has succeeded",
            job.status.as_str()
        ),
        JobStatus::Failed => format!(
            "job {job_id} failed, so it has no plan: {}",
            job.error.as_deref().unwrap_or_default()
        ),
        other => format!("job {job_id} is {} and has no plan", other.as_str()),
    };
    Err(AppError::Conflict(why))
}

fn latest_revision(c: &Connection, job_id: &str) -> AppResult<u32> {
    Ok(c.query_row(
        "SELECT COALESCE(MAX(revision), 1) FROM plan_revisions WHERE job_id = ?1",
        params![job_id],
        |r| r.get(0),
    )?)
}

/// `requested`, or the latest revision; a 404 when the job has no such revision.
fn resolve_revision(c: &Connection, job_id: &str, requested: Option<u32>) -> AppResult<u32> {
    let latest = latest_revision(c, job_id)?;
    match requested {
        None => Ok(latest),
        Some(n) if (1..=latest).contains(&n) => Ok(n),
        Some(n) => Err(AppError::NotFound {
            what: "revision",
            id: format!("{job_id}/revisions/{n} (the job has revisions 1 to {latest})"),
        }),
    }
}

const REVIEW_COLS: &str = "seq, id, job_id, revision, decision, reviewer, comment, created_at";

fn review_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<(i64, Review)> {
    let decision: String = r.get(4)?;
    let decision = Decision::parse(&decision)
        .ok_or_else(|| super::unknown_value(4, "review decision", &decision))?;
    Ok((
        r.get(0)?,
        Review {
            id: r.get(1)?,
            job_id: r.get(2)?,
            revision: r.get(3)?,
            decision,
            reviewer: r.get(5)?,
            comment: r.get(6)?,
            created_at: r.get(7)?,
        },
    ))
}

fn latest_review(c: &Connection, job_id: &str, revision: u32) -> AppResult<Option<Review>> {
    Ok(c.query_row(
        &format!(
            "SELECT {REVIEW_COLS} FROM reviews WHERE job_id = ?1 AND revision = ?2 \
             ORDER BY seq DESC LIMIT 1"
        ),
        params![job_id, revision],
        review_row,
    )
    .optional()?
    .map(|(_, r)| r))
}

/// A revision's summary and its plan (as stored JSON).
fn load_revision(c: &Connection, job: &Job, revision: u32) -> AppResult<(RevisionSummary, String)> {
    let latest_review = latest_review(c, &job.id, revision)?;
    let status = ReviewStatus::of(latest_review.as_ref().map(|r| r.decision));
    if revision == 1 {
        let plan: Option<String> = c.query_row(
            "SELECT plan FROM jobs WHERE id = ?1",
            params![job.id],
            |r| r.get(0),
        )?;
        let plan = plan.ok_or_else(|| AppError::internal("succeeded job without a plan"))?;
        return Ok((
            RevisionSummary {
                job_id: job.id.clone(),
                revision: 1,
                parent: None,
                author: None,
                comment: None,
                edits: Vec::new(),
                status,
                latest_review,
                created_at: job
                    .finished_at
                    .clone()
                    .unwrap_or_else(|| job.updated_at.clone()),
            },
            plan,
        ));
    }
    let (parent, plan, author, comment, edits, created_at): (
        u32,
        String,
        String,
        Option<String>,
        String,
        String,
    ) = c.query_row(
        "SELECT parent, plan, author, comment, edits, created_at FROM plan_revisions \
         WHERE job_id = ?1 AND revision = ?2",
        params![job.id, revision],
        |r| {
            Ok((
                r.get(0)?,
                r.get(1)?,
                r.get(2)?,
                r.get(3)?,
                r.get(4)?,
                r.get(5)?,
            ))
        },
    )?;
    let edits: Vec<Edit> = serde_json::from_str(&edits)?;
    Ok((
        RevisionSummary {
            job_id: job.id.clone(),
            revision,
            parent: Some(parent),
            author: Some(author),
            comment,
            edits,
            status,
            latest_review,
            created_at,
        },
        plan,
    ))
}

fn check_name(field: &str, value: &str) -> AppResult<String> {
    let v = value.trim();
    if v.is_empty() || v.chars().count() > MAX_NAME || v.chars().any(char::is_control) {
        return Err(AppError::validation(
            field,
            format!("{field} must be 1 to {MAX_NAME} printable characters"),
        ));
    }
    Ok(v.to_string())
}

fn check_comment(comment: Option<&str>) -> AppResult<Option<String>> {
    match comment.map(str::trim) {
        None | Some("") => Ok(None),
        Some(c) if c.chars().count() > MAX_COMMENT => Err(AppError::validation(
            "comment",
            format!(
                "comment is {} characters; at most {MAX_COMMENT}",
                c.chars().count()
            ),
        )),
        Some(c) => Ok(Some(c.to_string())),
    }
}

/// Everything an export needs about one revision.
pub struct ExportSource {
    pub plan: Plan,
    pub provenance: Provenance,
    pub status: ReviewStatus,
}

impl Db {
    pub async fn list_revisions(&self, job_id: JobId) -> AppResult<Vec<RevisionSummary>> {
        self.call(move |c| {
            let job = succeeded_job(c, &job_id)?;
            let latest = latest_revision(c, &job_id)?;
            (1..=latest)
                .rev()
                .map(|n| load_revision(c, &job, n).map(|(s, _)| s))
                .collect()
        })
        .await
    }

    pub async fn get_revision(
        &self,
        job_id: JobId,
        revision: Option<u32>,
    ) -> AppResult<(RevisionSummary, String)> {
        self.call(move |c| {
            let job = succeeded_job(c, &job_id)?;
            let n = resolve_revision(c, &job_id, revision)?;
            load_revision(c, &job, n)
        })
        .await
    }

    /// Applies `body.edits` to the parent revision and stores the result as the next revision.
    pub async fn create_revision(
        &self,
        job_id: JobId,
        body: RevisionBody,
    ) -> AppResult<(RevisionSummary, String)> {
        let author = check_name("author", &body.author)?;
        let comment = check_comment(body.comment.as_deref())?;
        self.write(move |tx| {
            let job = succeeded_job(tx, &job_id)?;
            let parent = resolve_revision(tx, &job_id, body.parent)?;
            let (parent_summary, parent_plan) = load_revision(tx, &job, parent)?;
            review_policy::may_edit(&job_id, parent, parent_summary.status)?;
            let snapshot: String =
                tx.query_row("SELECT snapshot FROM jobs WHERE id = ?1", params![job_id], |r| {
                    r.get(0)
                })?;
            let snapshot: Snapshot = serde_json::from_str(&snapshot)?;
            let cameras = snapshot
                .scene
                .views
                .iter()
                .enumerate()
                .map(|(i, v)| validate_view_camera(i, &v.camera, None))
                .collect::<Result<Vec<_>, _>>()
                .map_err(|e| AppError::internal(format!("stored camera no longer valid: {e}")))?;
            let parent_plan: Plan = serde_json::from_str(&parent_plan)?;
            let plan = apply_edits(
                &parent_plan,
                &cameras,
                snapshot.options.pixel_sigma,
                &body.edits,
            )
            .map_err(|e| AppError::validation(e.field, e.detail))?;
            let revision = latest_revision(tx, &job_id)? + 1;
            tx.execute(
                &format!(
                    "INSERT INTO plan_revisions (job_id, revision, parent, plan, author, comment, edits, created_at) \
                     VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, {NOW})"
                ),
                params![
                    job_id,
                    revision,
                    parent,
                    serde_json::to_string(&plan)?,
                    author,
                    comment,
                    serde_json::to_string(&body.edits)?,
                ],
            )?;
            tx.execute(
                &format!("UPDATE jobs SET updated_at = {NOW} WHERE id = ?1"),
                params![job_id],
            )?;
            load_revision(tx, &job, revision)
        })
        .await
    }

    pub async fn add_review(&self, job_id: JobId, body: ReviewBody) -> AppResult<Review> {
        let reviewer = check_name("reviewer", &body.reviewer)?;
        let comment = check_comment(body.comment.as_deref())?;
        self.write(move |tx| {
            succeeded_job(tx, &job_id)?;
            let revision = resolve_revision(tx, &job_id, body.revision).map_err(|e| match e {
                AppError::NotFound { id, .. } => {
                    AppError::validation("revision", format!("no revision {id}"))
                }
                other => other,
            })?;
            let id = ReviewId::generate();
            tx.execute(
                &format!(
                    "INSERT INTO reviews (id, job_id, revision, decision, reviewer, comment, created_at) \
                     VALUES (?1, ?2, ?3, ?4, ?5, ?6, {NOW})"
                ),
                params![id, job_id, revision, body.decision.as_str(), reviewer, comment],
            )?;
            Ok(tx
                .query_row(
                    &format!("SELECT {REVIEW_COLS} FROM reviews WHERE id = ?1"),
                    params![id],
                    review_row,
                )?
                .1)
        })
        .await
    }

    /// Every review of every revision of the job, newest first.
    pub async fn list_reviews(
        &self,
        job_id: JobId,
        limit: u32,
        before: Option<i64>,
    ) -> AppResult<(Vec<Review>, Option<String>)> {
        self.call(move |c| {
            load_job(c, &job_id)?;
            let mut stmt = c.prepare(&format!(
                "SELECT {REVIEW_COLS} FROM reviews WHERE job_id = ?1 AND seq < ?2 \
                 ORDER BY seq DESC LIMIT ?3"
            ))?;
            let rows = stmt
                .query_map(
                    params![job_id, before.unwrap_or(i64::MAX), limit + 1],
                    review_row,
                )?
                .collect::<Result<Vec<_>, _>>()?;
            Ok(page(rows, limit))
        })
        .await
    }

    pub async fn export_source(
        &self,
        job_id: JobId,
        revision: Option<u32>,
    ) -> AppResult<ExportSource> {
        self.call(move |c| {
            let job = succeeded_job(c, &job_id)?;
            let n = resolve_revision(c, &job_id, revision)?;
            let (summary, plan) = load_revision(c, &job, n)?;
            let plan: Plan = serde_json::from_str(&plan)?;
            let provenance = Provenance {
                job_id: Some(job.id.to_string()),
                revision: n,
                parent_revision: summary.parent,
                instruction_ids: job.instruction_ids.iter().map(|i| i.to_string()).collect(),
                scene_id: Some(job.scene_id.to_string()),
                mode: job.mode,
                backends: plan.backends.clone(),
                review_status: summary.status.as_str().into(),
                review: summary
                    .latest_review
                    .as_ref()
                    .map(serde_json::to_value)
                    .transpose()?,
                generator: crate::export::GENERATOR.into(),
            };
            Ok(ExportSource {
                plan,
                provenance,
                status: summary.status,
            })
        })
        .await
    }
}
