//! The SQLite store: a small pool of connections (WAL, foreign keys, busy timeout), the embedded
//! migrations, and every query the API and the worker make. Each change is one `IMMEDIATE`
//! transaction, so a request either lands completely or not at all, and writers queue on SQLite's
//! lock instead of failing half-way. Calls run on tokio's blocking pool, never on the async
//! workers.

mod reviews;

pub use reviews::ExportSource;

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use base64::Engine;
use base64::engine::general_purpose::URL_SAFE_NO_PAD;
use rusqlite::{Connection, OptionalExtension, TransactionBehavior, params};
use rusqlite_migration::{M, Migrations};
use serde::{Deserialize, Serialize};
use tokio::sync::broadcast;

use crate::error::{AppError, AppResult};
use crate::model::{
    Decision, Image, Instruction, InstructionBody, Job, JobStatus, ReviewStatus, Scene, SceneBody,
    ViewBody,
};
use crossinstruct_core::domain::{Sketch, Workspace};
use crossinstruct_core::plan::Mode;
use crossinstruct_pipeline::PlanOptions;

/// SQL for "now" as RFC 3339 text, so timestamps need no date crate.
const NOW: &str = "strftime('%Y-%m-%dT%H:%M:%fZ','now')";

/// The migrations, embedded so a built binary needs no files beside it.
const MIGRATIONS: &[M<'static>] = &[
    M::up(include_str!("../../../migrations/0001_initial.sql")),
    M::up(include_str!("../../../migrations/0002_reviews.sql")),
];

#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    #[error("cannot open the database {path}: {source}")]
    Open {
        path: String,
        source: rusqlite::Error,
    },
    #[error("cannot migrate the database: {0}")]
    Migrate(#[from] rusqlite_migration::Error),
    #[error("cannot configure the database: {0}")]
    Configure(#[from] rusqlite::Error),
}

pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

pub fn new_id(prefix: &str) -> String {
    format!("{prefix}_{}", uuid::Uuid::now_v7().simple())
}

/// A handle on the database; cheap to clone.
#[derive(Clone)]
pub struct Db {
    conns: Arc<Vec<Mutex<Connection>>>,
    next: Arc<AtomicUsize>,
    /// Job ids whose event log just grew; SSE streams and cancellation listen here.
    events: broadcast::Sender<String>,
    /// Writers take turns here rather than in SQLite's busy handler, whose sleeps (up to
    /// 100 ms each) would dominate tail latency under many concurrent submissions.
    write_lock: Arc<Mutex<()>>,
}

fn configure(conn: &Connection) -> Result<(), rusqlite::Error> {
    conn.busy_timeout(Duration::from_secs(10))?;
    conn.pragma_update(None, "journal_mode", "WAL")?;
    conn.pragma_update(None, "synchronous", "NORMAL")?;
    conn.pragma_update(None, "foreign_keys", "ON")?;
    Ok(())
}

impl Db {
    pub fn open(path: &Path, pool_size: usize) -> Result<Db, OpenError> {
        let open = || {
            Connection::open(path).map_err(|source| OpenError::Open {
                path: path.display().to_string(),
                source,
            })
        };
        let mut first = open()?;
        configure(&first)?;
        Migrations::from_slice(MIGRATIONS).to_latest(&mut first)?;
        let mut conns = vec![Mutex::new(first)];
        for _ in 1..pool_size.max(1) {
            let c = open()?;
            configure(&c)?;
            conns.push(Mutex::new(c));
        }
        let (events, _) = broadcast::channel(1024);
        Ok(Db {
            conns: Arc::new(conns),
            next: Arc::new(AtomicUsize::new(0)),
            events,
            write_lock: Arc::new(Mutex::new(())),
        })
    }

    pub fn subscribe(&self) -> broadcast::Receiver<String> {
        self.events.subscribe()
    }

    fn notify(&self, job_id: &str) {
        // No receivers is fine: nobody is watching this job.
        let _ = self.events.send(job_id.to_string());
    }

    /// Runs `f` with a connection on the blocking pool.
    pub async fn call<T, F>(&self, f: F) -> AppResult<T>
    where
        T: Send + 'static,
        F: FnOnce(&mut Connection) -> AppResult<T> + Send + 'static,
    {
        self.run(None, f).await
    }

    async fn run<T, F>(&self, write_lock: Option<Arc<Mutex<()>>>, f: F) -> AppResult<T>
    where
        T: Send + 'static,
        F: FnOnce(&mut Connection) -> AppResult<T> + Send + 'static,
    {
        let conns = self.conns.clone();
        let start = self.next.fetch_add(1, Ordering::Relaxed);
        tokio::task::spawn_blocking(move || {
            // The write turn first, then a connection: a writer never holds a connection while
            // it waits, so readers are not starved by queued writers.
            let _turn = write_lock
                .as_ref()
                .map(|l| l.lock().unwrap_or_else(|poisoned| poisoned.into_inner()));
            // Prefer a free connection; otherwise wait for the round-robin one.
            let n = conns.len();
            for k in 0..n {
                if let Ok(mut c) = conns[(start + k) % n].try_lock() {
                    return f(&mut c);
                }
            }
            let mut c = conns[start % n]
                .lock()
                .unwrap_or_else(|poisoned| poisoned.into_inner());
            f(&mut c)
        })
        .await
        .map_err(|e| AppError::internal(format!("database task failed: {e}")))?
    }

    /// Runs `f` in one `IMMEDIATE` transaction: committed if `f` succeeds, rolled back otherwise.
    pub async fn write<T, F>(&self, f: F) -> AppResult<T>
    where
        T: Send + 'static,
        F: FnOnce(&rusqlite::Transaction<'_>) -> AppResult<T> + Send + 'static,
    {
        self.run(Some(self.write_lock.clone()), move |conn| {
            let tx = conn.transaction_with_behavior(TransactionBehavior::Immediate)?;
            let value = f(&tx)?;
            tx.commit()?;
            Ok(value)
        })
        .await
    }
}

// ---- pagination --------------------------------------------------------------------------------

pub const DEFAULT_LIMIT: u32 = 20;
pub const MAX_LIMIT: u32 = 100;

/// Lists go newest first; a cursor is the last `seq` seen, made opaque.
pub fn encode_cursor(seq: i64) -> String {
    URL_SAFE_NO_PAD.encode(format!("v1:{seq}"))
}

pub fn decode_cursor(cursor: &str) -> AppResult<i64> {
    let bad = || {
        AppError::bad_request(
            Some("cursor".into()),
            "`cursor` is not one this server gave out; pass `next_cursor` from the previous page unchanged",
        )
    };
    let bytes = URL_SAFE_NO_PAD.decode(cursor).map_err(|_| bad())?;
    let text = String::from_utf8(bytes).map_err(|_| bad())?;
    text.strip_prefix("v1:")
        .and_then(|s| s.parse::<i64>().ok())
        .ok_or_else(bad)
}

pub fn check_limit(limit: Option<u32>) -> AppResult<u32> {
    match limit {
        None => Ok(DEFAULT_LIMIT),
        Some(l) if (1..=MAX_LIMIT).contains(&l) => Ok(l),
        Some(l) => Err(AppError::bad_request(
            Some("limit".into()),
            format!("`limit` must be between 1 and {MAX_LIMIT}, got {l}"),
        )),
    }
}

/// One page of `table`, newest first, before cursor position `before`: rows are read by `read`
/// (whose first column is `seq`) and turned into API values by `parse`.
fn newest_first<R, T>(
    c: &Connection,
    columns: &str,
    table: &str,
    limit: u32,
    before: Option<i64>,
    read: impl FnMut(&rusqlite::Row<'_>) -> rusqlite::Result<R>,
    parse: impl FnMut(R) -> AppResult<(i64, T)>,
) -> AppResult<(Vec<T>, Option<String>)> {
    let mut stmt = c.prepare(&format!(
        "SELECT {columns} FROM {table} WHERE seq < ?1 ORDER BY seq DESC LIMIT ?2"
    ))?;
    let rows = stmt
        .query_map(params![before.unwrap_or(i64::MAX), limit + 1], read)?
        .collect::<Result<Vec<_>, _>>()?;
    let rows = rows.into_iter().map(parse).collect::<AppResult<Vec<_>>>()?;
    Ok(page(rows, limit))
}

fn page<T>(mut rows: Vec<(i64, T)>, limit: u32) -> (Vec<T>, Option<String>) {
    let more = rows.len() > limit as usize;
    rows.truncate(limit as usize);
    let next = if more {
        rows.last().map(|(seq, _)| encode_cursor(*seq))
    } else {
        None
    };
    (rows.into_iter().map(|(_, t)| t).collect(), next)
}

// ---- images ------------------------------------------------------------------------------------

pub struct NewImage {
    pub sha256: String,
    pub content_type: &'static str,
    pub width: u32,
    pub height: u32,
    pub bytes: Vec<u8>,
}

const IMAGE_COLS: &str = "id, width, height, sha256, content_type, size_bytes, created_at";

fn image_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<Image> {
    Ok(Image {
        id: r.get(0)?,
        width: r.get(1)?,
        height: r.get(2)?,
        sha256: r.get(3)?,
        content_type: r.get(4)?,
        size_bytes: r.get::<_, i64>(5)? as u64,
        created_at: r.get(6)?,
    })
}

/// Image bytes for the pipeline.
pub struct ImageBytes {
    pub content_type: String,
    pub sha256: String,
    pub width: u32,
    pub height: u32,
    pub bytes: Vec<u8>,
}

impl Db {
    /// Stores an image unless the same bytes are already stored; returns it and whether it is new.
    pub async fn put_image(&self, image: NewImage) -> AppResult<(Image, bool)> {
        self.write(move |tx| {
            let existing = tx
                .query_row(
                    &format!("SELECT {IMAGE_COLS} FROM images WHERE sha256 = ?1"),
                    params![image.sha256],
                    image_row,
                )
                .optional()?;
            if let Some(found) = existing {
                return Ok((found, false));
            }
            let id = new_id("img");
            let stored = tx.query_row(
                &format!(
                    "INSERT INTO images (id, sha256, content_type, width, height, size_bytes, bytes, created_at)
                     VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, {NOW}) RETURNING {IMAGE_COLS}"
                ),
                params![
                    id,
                    image.sha256,
                    image.content_type,
                    image.width,
                    image.height,
                    image.bytes.len() as i64,
                    image.bytes
                ],
                image_row,
            )?;
            Ok((stored, true))
        })
        .await
    }

    pub async fn image_by_sha256(&self, sha256: String) -> AppResult<Option<Image>> {
        self.call(move |c| {
            Ok(c.query_row(
                &format!("SELECT {IMAGE_COLS} FROM images WHERE sha256 = ?1"),
                params![sha256],
                image_row,
            )
            .optional()?)
        })
        .await
    }

    pub async fn image_bytes(&self, id: String) -> AppResult<Option<ImageBytes>> {
        self.call(move |c| {
            Ok(c.query_row(
                "SELECT content_type, sha256, width, height, bytes FROM images WHERE id = ?1",
                params![id],
                |r| {
                    Ok(ImageBytes {
                        content_type: r.get(0)?,
                        sha256: r.get(1)?,
                        width: r.get(2)?,
                        height: r.get(3)?,
                        bytes: r.get(4)?,
                    })
                },
            )
            .optional()?)
        })
        .await
    }

    pub async fn get_image(&self, id: String) -> AppResult<Option<Image>> {
        self.call(move |c| {
            Ok(c.query_row(
                &format!("SELECT {IMAGE_COLS} FROM images WHERE id = ?1"),
                params![id],
                image_row,
            )
            .optional()?)
        })
        .await
    }

    pub async fn list_images(
        &self,
        limit: u32,
        before: Option<i64>,
    ) -> AppResult<(Vec<Image>, Option<String>)> {
        self.call(move |c| {
            let columns = format!("seq, {IMAGE_COLS}");
            let read = |r: &rusqlite::Row<'_>| Ok((r.get(0)?, image_row_offset(r)?));
            newest_first(c, &columns, "images", limit, before, read, Ok)
        })
        .await
    }
}

fn image_row_offset(r: &rusqlite::Row<'_>) -> rusqlite::Result<Image> {
    Ok(Image {
        id: r.get(1)?,
        width: r.get(2)?,
        height: r.get(3)?,
        sha256: r.get(4)?,
        content_type: r.get(5)?,
        size_bytes: r.get::<_, i64>(6)? as u64,
        created_at: r.get(7)?,
    })
}

/// The size of an image, for validating what is drawn or calibrated on it.
fn image_size(tx: &Connection, image_id: &str, field: &str) -> AppResult<(u32, u32)> {
    tx.query_row(
        "SELECT width, height FROM images WHERE id = ?1",
        params![image_id],
        |r| Ok((r.get(0)?, r.get(1)?)),
    )
    .optional()?
    .ok_or_else(|| {
        AppError::validation(
            field,
            format!("no image with id {image_id:?}; upload it with POST /api/images first"),
        )
    })
}

// ---- instructions ------------------------------------------------------------------------------

fn instruction_row(
    r: &rusqlite::Row<'_>,
) -> rusqlite::Result<(i64, String, String, String, String, String, String)> {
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
    row: (i64, String, String, String, String, String, String),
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

/// Refuses to delete something a queued or running job still needs.
fn ensure_unused(tx: &Connection, sql: &str, id: &str, what: &str) -> AppResult<()> {
    let job: Option<String> = tx.query_row(sql, params![id], |r| r.get(0)).optional()?;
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
                    new_id("ins"),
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
        id: String,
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
                .ok_or(AppError::NotFound { what: "instruction", id })?;
            Ok(instruction_from(row)?.1)
        })
        .await
    }

    pub async fn get_instruction(&self, id: String) -> AppResult<Instruction> {
        self.call(move |c| {
            let row = c
                .query_row(
                    &format!("SELECT {INSTRUCTION_COLS} FROM instructions WHERE id = ?1"),
                    params![id],
                    instruction_row,
                )
                .optional()?
                .ok_or(AppError::NotFound {
                    what: "instruction",
                    id,
                })?;
            Ok(instruction_from(row)?.1)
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

    pub async fn delete_instruction(&self, id: String) -> AppResult<()> {
        self.write(move |tx| {
            ensure_unused(
                tx,
                "SELECT j.id FROM job_instructions ji JOIN jobs j ON j.id = ji.job_id
                 WHERE ji.instruction_id = ?1 AND j.status IN ('queued', 'running') LIMIT 1",
                &id,
                "instruction",
            )?;
            let n = tx.execute("DELETE FROM instructions WHERE id = ?1", params![id])?;
            if n == 0 {
                return Err(AppError::NotFound {
                    what: "instruction",
                    id,
                });
            }
            Ok(())
        })
        .await
    }
}

// ---- scenes ------------------------------------------------------------------------------------

const SCENE_COLS: &str = "seq, id, name, views, workspace, created_at";

type SceneRow = (i64, String, String, String, Option<String>, String);

fn scene_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<SceneRow> {
    Ok((
        r.get(0)?,
        r.get(1)?,
        r.get(2)?,
        r.get(3)?,
        r.get(4)?,
        r.get(5)?,
    ))
}

fn scene_from(row: SceneRow) -> AppResult<(i64, Scene)> {
    let (seq, id, name, views, workspace, created_at) = row;
    let views: Vec<ViewBody> = serde_json::from_str(&views)?;
    let workspace: Option<Workspace> = match workspace {
        Some(w) => Some(serde_json::from_str(&w)?),
        None => None,
    };
    Ok((
        seq,
        Scene {
            id,
            name,
            views,
            workspace,
            created_at,
        },
    ))
}

pub const MAX_VIEWS: usize = 16;

fn validate_scene(tx: &Connection, body: &SceneBody) -> AppResult<()> {
    if body.name.trim().is_empty() {
        return Err(AppError::validation("name", "name must not be empty"));
    }
    if body.name.chars().count() > 200 {
        return Err(AppError::validation(
            "name",
            "name is longer than 200 characters",
        ));
    }
    if body.views.len() < 2 {
        return Err(AppError::validation(
            "views",
            format!(
                "a scene needs at least 2 calibrated views, got {}",
                body.views.len()
            ),
        ));
    }
    if body.views.len() > MAX_VIEWS {
        return Err(AppError::validation(
            "views",
            format!("at most {MAX_VIEWS} views allowed"),
        ));
    }
    let mut cameras = Vec::with_capacity(body.views.len());
    for (i, view) in body.views.iter().enumerate() {
        let size = image_size(tx, &view.image_id, &format!("views[{i}].image_id"))?;
        cameras.push(crossinstruct_core::domain::validate_view_camera(
            i,
            &view.camera,
            Some(size),
        )?);
    }
    if let Some(w) = &body.workspace {
        w.validate()?;
    }
    crossinstruct_core::domain::validate_scene_views(&cameras, body.workspace.as_ref())?;
    Ok(())
}

impl Db {
    pub async fn create_scene(&self, body: SceneBody) -> AppResult<Scene> {
        self.write(move |tx| {
            validate_scene(tx, &body)?;
            let id = new_id("scn");
            let workspace = body
                .workspace
                .as_ref()
                .map(serde_json::to_string)
                .transpose()?;
            let row = tx.query_row(
                &format!(
                    "INSERT INTO scenes (id, name, views, workspace, created_at)
                     VALUES (?1, ?2, ?3, ?4, {NOW}) RETURNING {SCENE_COLS}"
                ),
                params![
                    id,
                    body.name,
                    serde_json::to_string(&body.views)?,
                    workspace
                ],
                scene_row,
            )?;
            for (i, v) in body.views.iter().enumerate() {
                tx.execute(
                    "INSERT INTO scene_images (scene_id, position, image_id) VALUES (?1, ?2, ?3)",
                    params![id, i as i64, v.image_id],
                )?;
            }
            Ok(scene_from(row)?.1)
        })
        .await
    }

    pub async fn get_scene(&self, id: String) -> AppResult<Scene> {
        self.call(move |c| {
            let row = c
                .query_row(
                    &format!("SELECT {SCENE_COLS} FROM scenes WHERE id = ?1"),
                    params![id],
                    scene_row,
                )
                .optional()?
                .ok_or(AppError::NotFound { what: "scene", id })?;
            Ok(scene_from(row)?.1)
        })
        .await
    }

    pub async fn list_scenes(
        &self,
        limit: u32,
        before: Option<i64>,
    ) -> AppResult<(Vec<Scene>, Option<String>)> {
        self.call(move |c| {
            newest_first(
                c, SCENE_COLS, "scenes", limit, before, scene_row, scene_from,
            )
        })
        .await
    }

    pub async fn delete_scene(&self, id: String) -> AppResult<()> {
        self.write(move |tx| {
            ensure_unused(
                tx,
                "SELECT id FROM jobs WHERE scene_id = ?1 AND status IN ('queued', 'running') LIMIT 1",
                &id,
                "scene",
            )?;
            let n = tx.execute("DELETE FROM scenes WHERE id = ?1", params![id])?;
            if n == 0 {
                return Err(AppError::NotFound { what: "scene", id });
            }
            Ok(())
        })
        .await
    }
}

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
    pub id: String,
    pub title: String,
    pub image_id: String,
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

/// A column value this program never writes: an error, never a silent default (a bad row must
/// not read as a failed job, or as a plan in another mode).
pub(crate) fn unknown_value(column: usize, what: &str, value: &str) -> rusqlite::Error {
    rusqlite::Error::FromSqlConversionFailure(
        column,
        rusqlite::types::Type::Text,
        format!("unknown {what} {value:?} in the database").into(),
    )
}

fn job_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<(i64, Job)> {
    let status: String = r.get(2)?;
    let status =
        JobStatus::parse(&status).ok_or_else(|| unknown_value(2, "job status", &status))?;
    let mode: String = r.get(7)?;
    let mode = serde_json::from_value(serde_json::Value::String(mode.clone()))
        .map_err(|_| unknown_value(7, "job mode", &mode))?;
    let ids: Option<String> = r.get(16)?;
    Ok((
        r.get(0)?,
        Job {
            id: r.get(1)?,
            status,
            stage: r.get(3)?,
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
                .map(|s| s.split(' ').map(str::to_string).collect())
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

fn load_job(c: &Connection, id: &str) -> AppResult<Job> {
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
fn add_event(tx: &Connection, job_id: &str, kind: &str, data: &serde_json::Value) -> AppResult<()> {
    tx.execute(
        &format!(
            "INSERT INTO job_events (job_id, kind, data, created_at) VALUES (?1, ?2, ?3, {NOW})"
        ),
        params![job_id, kind, data.to_string()],
    )?;
    Ok(())
}

fn status_event(tx: &Connection, job_id: &str) -> AppResult<()> {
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

/// A job a worker has claimed.
pub struct Claimed {
    pub id: String,
    pub attempt: u32,
    pub snapshot: Snapshot,
}

/// How an attempt ended, as the worker reports it.
#[derive(Debug, Clone)]
pub enum Outcome {
    Succeeded(String),
    Failed(String),
    Transient(String),
    Cancelled,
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
                let id = new_id("job");
                let mode = serde_json::to_value(request.mode)?;
                tx.execute(
                    &format!(
                        "INSERT INTO jobs (id, status, mode, scene_id, snapshot, max_attempts, run_after_ms, created_at, updated_at)
                         VALUES (?1, 'queued', ?2, ?3, ?4, ?5, 0, {NOW}, {NOW})"
                    ),
                    params![
                        id,
                        mode.as_str().unwrap_or("crossinstruct"),
                        request.scene_id,
                        serde_json::to_string(&snapshot)?,
                        max_attempts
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

    pub async fn get_job(&self, id: String) -> AppResult<Job> {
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
                    params![
                        before.unwrap_or(i64::MAX),
                        status.map(JobStatus::as_str),
                        limit + 1
                    ],
                    job_row,
                )?
                .collect::<Result<Vec<_>, _>>()?;
            Ok(page(rows, limit))
        })
        .await
    }

    /// Cancels a queued job at once; asks a running one to stop. Finished jobs are a conflict,
    /// except that cancelling a cancelled job again is a no-op.
    pub async fn cancel_job(&self, id: String) -> AppResult<Job> {
        let job = self
            .write(move |tx| {
                let job = load_job(tx, &id)?;
                match job.status {
                    JobStatus::Queued => {
                        tx.execute(
                            &format!(
                                "UPDATE jobs SET status = 'cancelled', cancel_requested = 1, finished_at = {NOW},
                                 updated_at = {NOW}, message = 'cancelled before it started' WHERE id = ?1"
                            ),
                            params![id],
                        )?;
                        status_event(tx, &id)?;
                    }
                    JobStatus::Running => {
                        if !job.cancel_requested {
                            tx.execute(
                                &format!("UPDATE jobs SET cancel_requested = 1, updated_at = {NOW} WHERE id = ?1"),
                                params![id],
                            )?;
                            add_event(tx, &id, "cancel_requested", &serde_json::json!({}))?;
                        }
                    }
                    JobStatus::Cancelled => {}
                    JobStatus::Succeeded | JobStatus::Failed => {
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

    pub async fn events_after(
        &self,
        job_id: String,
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

    // ---- the worker's side ----

    /// Puts back jobs whose lease has expired (`older_than_ms` = now), or every running job
    /// when called at start-up with `i64::MAX`: this process holds the data directory's lock,
    /// so no other live worker can own them. The interrupted attempt is recorded; a job that
    /// has used all its attempts fails instead of looping forever.
    pub async fn requeue_expired(&self, expired_before_ms: i64) -> AppResult<Vec<String>> {
        let ids = self
            .write(move |tx| {
                let ids: Vec<(String, u32, u32)> = {
                    let mut stmt = tx.prepare(
                        "SELECT id, attempts, max_attempts FROM jobs WHERE status = 'running' AND coalesce(lease_expires_ms, 0) < ?1",
                    )?;
                    stmt.query_map(params![expired_before_ms], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))?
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
                                "UPDATE jobs SET status = 'failed', lease_owner = NULL, lease_expires_ms = NULL,
                                 error = 'the job was interrupted on every attempt', finished_at = {NOW}, updated_at = {NOW}
                                 WHERE id = ?1"
                            ),
                            params![id],
                        )?;
                    } else {
                        tx.execute(
                            &format!(
                                "UPDATE jobs SET status = 'queued', lease_owner = NULL, lease_expires_ms = NULL,
                                 message = 'interrupted; queued again', updated_at = {NOW} WHERE id = ?1"
                            ),
                            params![id],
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

    /// Atomically takes the oldest runnable queued job, with a lease.
    pub async fn claim(&self, worker: String, lease_ms: i64) -> AppResult<Option<Claimed>> {
        let claimed = self
            .write(move |tx| {
                let now = now_ms();
                let row: Option<(String, u32, String)> = tx
                    .query_row(
                        &format!(
                            "UPDATE jobs SET status = 'running', attempts = attempts + 1, lease_owner = ?1,
                               lease_expires_ms = ?2, started_at = coalesce(started_at, {NOW}), updated_at = {NOW},
                               message = NULL
                             WHERE id = (SELECT id FROM jobs WHERE status = 'queued' AND run_after_ms <= ?3
                                         ORDER BY seq LIMIT 1)
                             RETURNING id, attempts, snapshot"
                        ),
                        params![worker, now + lease_ms, now],
                        |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)),
                    )
                    .optional()?;
                let Some((id, attempt, snapshot)) = row else {
                    return Ok(None);
                };
                tx.execute(
                    &format!("INSERT INTO job_attempts (job_id, attempt, worker, started_at) VALUES (?1, ?2, ?3, {NOW})"),
                    params![id, attempt, worker],
                )?;
                status_event(tx, &id)?;
                let snapshot: Snapshot = serde_json::from_str(&snapshot)?;
                Ok(Some(Claimed { id, attempt, snapshot }))
            })
            .await?;
        if let Some(c) = &claimed {
            self.notify(&c.id);
        }
        Ok(claimed)
    }

    /// Extends a lease. Returns `None` when the lease is lost (another worker or a restart took
    /// the job), otherwise whether cancellation was requested.
    pub async fn heartbeat(
        &self,
        id: String,
        worker: String,
        attempt: u32,
        lease_ms: i64,
    ) -> AppResult<Option<bool>> {
        self.write(move |tx| {
            Ok(tx
                .query_row(
                    "UPDATE jobs SET lease_expires_ms = ?4
                     WHERE id = ?1 AND status = 'running' AND lease_owner = ?2 AND attempts = ?3
                     RETURNING cancel_requested",
                    params![id, worker, attempt, now_ms() + lease_ms],
                    |r| r.get::<_, i64>(0),
                )
                .optional()?
                .map(|c| c != 0))
        })
        .await
    }

    pub async fn report_progress(
        &self,
        id: String,
        worker: String,
        attempt: u32,
        stage: String,
        progress: f64,
        message: String,
    ) -> AppResult<()> {
        let id2 = id.clone();
        self.write(move |tx| {
            let n = tx.execute(
                &format!(
                    "UPDATE jobs SET stage = ?4, progress = ?5, message = ?6, updated_at = {NOW}
                     WHERE id = ?1 AND status = 'running' AND lease_owner = ?2 AND attempts = ?3"
                ),
                params![id, worker, attempt, stage, progress, message],
            )?;
            if n > 0 {
                add_event(
                    tx,
                    &id,
                    "progress",
                    &serde_json::json!({"stage": stage, "progress": progress, "message": message}),
                )?;
            }
            Ok(())
        })
        .await?;
        self.notify(&id2);
        Ok(())
    }

    /// Records how an attempt ended. Fenced by the lease (owner and attempt number), so a worker
    /// that lost its job can never complete it: this is what makes success happen exactly once.
    /// Returns what was recorded (`succeeded`, `failed`, `transient` or `cancelled`: a job whose
    /// cancellation was asked for is cancelled whatever the attempt's outcome), or `None` when the
    /// lease was lost.
    pub async fn finish(
        &self,
        id: String,
        worker: String,
        attempt: u32,
        outcome: Outcome,
        backoff_ms: i64,
    ) -> AppResult<Option<&'static str>> {
        let id2 = id.clone();
        let done = self
            .write(move |tx| {
                let current: Option<(i64, u32, u32)> = tx
                    .query_row(
                        "SELECT cancel_requested, attempts, max_attempts FROM jobs
                         WHERE id = ?1 AND status = 'running' AND lease_owner = ?2 AND attempts = ?3",
                        params![id, worker, attempt],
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
                let release = "lease_owner = NULL, lease_expires_ms = NULL";
                let (label, error) = match &outcome {
                    Outcome::Succeeded(plan) => {
                        tx.execute(
                            &format!(
                                "UPDATE jobs SET status = 'succeeded', plan = ?2, completions = completions + 1,
                                 progress = 1, error = NULL, message = NULL, {release}, finished_at = {NOW}, updated_at = {NOW}
                                 WHERE id = ?1"
                            ),
                            params![id, plan],
                        )?;
                        ("succeeded", None)
                    }
                    Outcome::Failed(e) => {
                        tx.execute(
                            &format!(
                                "UPDATE jobs SET status = 'failed', error = ?2, {release}, finished_at = {NOW}, updated_at = {NOW}
                                 WHERE id = ?1"
                            ),
                            params![id, e],
                        )?;
                        ("failed", Some(e.clone()))
                    }
                    Outcome::Transient(e) if attempts < max_attempts => {
                        tx.execute(
                            &format!(
                                "UPDATE jobs SET status = 'queued', error = ?2, run_after_ms = ?3,
                                 message = 'temporary failure; will retry', {release}, updated_at = {NOW} WHERE id = ?1"
                            ),
                            params![id, e, now_ms() + backoff_ms],
                        )?;
                        ("transient", Some(e.clone()))
                    }
                    Outcome::Transient(e) => {
                        let e = format!("gave up after {attempts} attempts; last error: {e}");
                        tx.execute(
                            &format!(
                                "UPDATE jobs SET status = 'failed', error = ?2, {release}, finished_at = {NOW}, updated_at = {NOW}
                                 WHERE id = ?1"
                            ),
                            params![id, e],
                        )?;
                        ("failed", Some(e))
                    }
                    Outcome::Cancelled => {
                        tx.execute(
                            &format!(
                                "UPDATE jobs SET status = 'cancelled', message = 'cancelled while running', {release},
                                 finished_at = {NOW}, updated_at = {NOW} WHERE id = ?1"
                            ),
                            params![id],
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
        self.notify(&id2);
        Ok(done)
    }

    /// Gives back every job this worker pool holds (graceful shutdown). The attempt stays counted
    /// (its row in `job_attempts` says `interrupted`), so attempt numbers never repeat.
    pub async fn release_owned(&self, owner_prefix: String) -> AppResult<usize> {
        self.write(move |tx| {
            let ids: Vec<(String, u32)> = {
                let mut stmt = tx.prepare(
                    "SELECT id, attempts FROM jobs WHERE status = 'running' AND lease_owner LIKE ?1 || '%'",
                )?;
                stmt.query_map(params![owner_prefix], |r| Ok((r.get(0)?, r.get(1)?)))?
                    .collect::<Result<Vec<_>, _>>()?
            };
            for (id, attempt) in &ids {
                tx.execute(
                    &format!("UPDATE job_attempts SET outcome = 'interrupted', finished_at = {NOW} WHERE job_id = ?1 AND attempt = ?2"),
                    params![id, attempt],
                )?;
                tx.execute(
                    &format!(
                        "UPDATE jobs SET status = 'queued', lease_owner = NULL,
                         lease_expires_ms = NULL, message = 'server stopped; queued again', updated_at = {NOW} WHERE id = ?1"
                    ),
                    params![id],
                )?;
                status_event(tx, id)?;
            }
            Ok(ids.len())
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

/// Resolves a job request into a frozen snapshot, checking every reference.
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
        let row = tx
            .query_row(
                &format!("SELECT {INSTRUCTION_COLS} FROM instructions WHERE id = ?1"),
                params![id],
                instruction_row,
            )
            .optional()?
            .ok_or_else(|| {
                AppError::validation(
                    format!("instruction_ids[{i}]"),
                    format!("no instruction with id {id:?}"),
                )
            })?;
        let (_, ins) = instruction_from(row)?;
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
    let row = tx
        .query_row(
            &format!("SELECT {SCENE_COLS} FROM scenes WHERE id = ?1"),
            params![request.scene_id],
            scene_row,
        )
        .optional()?
        .ok_or_else(|| {
            AppError::validation(
                "scene_id",
                format!("no scene with id {:?}", request.scene_id),
            )
        })?;
    let (_, scene) = scene_from(row)?;
    Ok(Snapshot {
        instructions,
        scene,
        mode: request.mode,
        options,
    })
}
