//! The SQLite store: every query the API and the worker make, one file per resource, plus the
//! worker's side of the job lifecycle. Each change is one `IMMEDIATE` transaction, so a request
//! either lands completely or not at all, and writers queue on one write turn instead of failing
//! half-way. Calls run on tokio's blocking pool, never on the async workers.
//!
//! - `db.rs`: the connection pool, the write turn, the migrations;
//! - `page.rs`: newest-first pagination with opaque cursors;
//! - `images.rs`, `instructions.rs`, `scenes.rs`, `jobs.rs`, `reviews.rs`: one resource each;
//! - `refinements.rs`: refinement runs, for the API and for their runner;
//! - `queue.rs`: the job state machine as the worker drives it (claim, heartbeat, progress,
//!   finish, requeue, release), every call fenced by a [`LeaseFence`].

mod db;
mod images;
mod instructions;
mod jobs;
mod page;
mod queue;
mod refinements;
mod reviews;
mod scenes;

pub use db::{Db, OpenError, now_ms};
pub use images::{ImageBytes, NewImage};
pub use jobs::{Event, Snapshot, SnapshotInstruction, Submitted};
pub use page::{DEFAULT_LIMIT, MAX_LIMIT, check_limit, decode_cursor, encode_cursor};
pub use queue::{Claimed, LeaseFence, Outcome};
pub use refinements::{Artifact, ClaimedRefinement, RunKey, RunOutcome, topic as refinement_topic};
pub use reviews::ExportSource;
pub use scenes::MAX_VIEWS;

use db::NOW;

/// A column value this program never writes: an error, never a silent default (a bad row must
/// not read as a failed job, or as a plan in another mode).
pub(crate) fn unknown_value(column: usize, what: &str, value: &str) -> rusqlite::Error {
    rusqlite::Error::FromSqlConversionFailure(
        column,
        rusqlite::types::Type::Text,
        format!("unknown {what} {value:?} in the database").into(),
    )
}
