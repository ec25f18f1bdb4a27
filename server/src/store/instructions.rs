//! Instructions: a title, an image and the sketch drawn on it, checked against that image.

use rusqlite::{Connection, OptionalExtension, params};

use super::images::image_size;
use super::page::newest_first;
use super::{Db, NOW};
use crate::error::{AppError, AppResult};
use crate::ids::{ImageId, InstructionId};
use crate::model::{Instruction, InstructionBody, JobStatus};
use crossinstruct_core::domain::Sketch;

// ---- instructions ------------------------------------------------------------------------------

fn instruction_row(
    r: &rusqlite::Row<'_>,
) -> rusqlite::Result<(i64, InstructionId, String, ImageId, String, String, String)> {
    Ok((
        r.get(0)?,
        r.get(1)?,
        r.get(2)?,
        r.get(3)?,
        r.get(4)?,
        r.get(5)?,
        r.get(6)?,
    ))
}

fn instruction_from(
    row: (i64, InstructionId, String, ImageId, String, String, String),
) -> AppResult<(i64, Instruction)> {
    let (seq, id, title, image_id, sketch, created_at, updated_at) = row;
    let sketch: Sketch = serde_json::from_str(&sketch)?;
    Ok((
        seq,
        Instruction {
            id,
            title,
            image_id,
            strokes: sketch.strokes,
            texts: sketch.texts,
            created_at,
            updated_at,
        },
    ))
}

const INSTRUCTION_COLS: &str = "seq, id, title, image_id, sketch, created_at, updated_at";

/// Checks an instruction against its image (inside the transaction that writes it).
fn validate_instruction(tx: &Connection, body: &InstructionBody) -> AppResult<Sketch> {
    let title = body.title.trim();
    if title.is_empty() {
        return Err(AppError::validation("title", "title must not be empty"));
    }
    if body.title.chars().count() > 200 {
        return Err(AppError::validation(
            "title",
            "title is longer than 200 characters",
        ));
    }
    let (w, h) = image_size(tx, &body.image_id, "image_id")?;
    let sketch = Sketch {
        strokes: body.strokes.clone(),
        texts: body.texts.clone(),
    };
    sketch.validate(w, h)?;
    Ok(sketch)
}

/// The instruction `id`, if there is one (the API's reads and a job's snapshot both ask here).
pub(super) fn find_instruction(
    c: &Connection,
    id: &InstructionId,
) -> AppResult<Option<Instruction>> {
    c.query_row(
        &format!("SELECT {INSTRUCTION_COLS} FROM instructions WHERE id = ?1"),
        params![id],
        instruction_row,
    )
    .optional()?
    .map(|row| Ok(instruction_from(row)?.1))
    .transpose()
}

/// Refuses to delete something a queued or running job still needs: `sql` selects such a job's
/// id for the thing `?1`, with the unfinished statuses bound as `?2` and `?3`.
pub(super) fn ensure_unused(tx: &Connection, sql: &str, id: &str, what: &str) -> AppResult<()> {
    let job: Option<String> = tx
        .query_row(
            sql,
            params![id, JobStatus::Queued, JobStatus::Running],
            |r| r.get(0),
        )
        .optional()?;
    match job {
        Some(job) => Err(AppError::Conflict(format!(
            "{what} {id} is used by job {job}, which has not finished; cancel the job or wait for it"
        ))),
        None => Ok(()),
    }
}

impl Db {
    pub async fn create_instruction(&self, body: InstructionBody) -> AppResult<Instruction> {
        self.write(move |tx| {
            let sketch = validate_instruction(tx, &body)?;
            let row = tx.query_row(
                &format!(
                    "INSERT INTO instructions (id, title, image_id, sketch, created_at, updated_at)
                     VALUES (?1, ?2, ?3, ?4, {NOW}, {NOW}) RETURNING {INSTRUCTION_COLS}"
                ),
                params![
                    InstructionId::generate(),
                    body.title,
                    body.image_id,
                    serde_json::to_string(&sketch)?
                ],
                instruction_row,
            )?;
            Ok(instruction_from(row)?.1)
        })
        .await
    }

    pub async fn update_instruction(
        &self,
        id: InstructionId,
        body: InstructionBody,
    ) -> AppResult<Instruction> {
        self.write(move |tx| {
            let sketch = validate_instruction(tx, &body)?;
            let row = tx
                .query_row(
                    &format!(
                        "UPDATE instructions SET title = ?2, image_id = ?3, sketch = ?4, updated_at = {NOW}
                         WHERE id = ?1 RETURNING {INSTRUCTION_COLS}"
                    ),
                    params![id, body.title, body.image_id, serde_json::to_string(&sketch)?],
                    instruction_row,
                )
                .optional()?
                .ok_or(AppError::NotFound {
                    what: "instruction",
                    id: id.into(),
                })?;
            Ok(instruction_from(row)?.1)
        })
        .await
    }

    pub async fn get_instruction(&self, id: InstructionId) -> AppResult<Instruction> {
        self.call(move |c| {
            find_instruction(c, &id)?.ok_or(AppError::NotFound {
                what: "instruction",
                id: id.into(),
            })
        })
        .await
    }

    pub async fn list_instructions(
        &self,
        limit: u32,
        before: Option<i64>,
    ) -> AppResult<(Vec<Instruction>, Option<String>)> {
        self.call(move |c| {
            newest_first(
                c,
                INSTRUCTION_COLS,
                "instructions",
                limit,
                before,
                instruction_row,
                instruction_from,
            )
        })
        .await
    }

    pub async fn delete_instruction(&self, id: InstructionId) -> AppResult<()> {
        self.write(move |tx| {
            ensure_unused(
                tx,
                "SELECT j.id FROM job_instructions ji JOIN jobs j ON j.id = ji.job_id
                 WHERE ji.instruction_id = ?1 AND j.status IN (?2, ?3) LIMIT 1",
                &id,
                "instruction",
            )?;
            let n = tx.execute("DELETE FROM instructions WHERE id = ?1", params![id])?;
            if n == 0 {
                return Err(AppError::NotFound {
                    what: "instruction",
                    id: id.into(),
                });
            }
            Ok(())
        })
        .await
    }
}
