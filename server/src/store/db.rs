//! The connection pool (WAL, foreign keys, busy timeout), the one write turn, the embedded
//! migrations, and the event channel that tells streams a job's log grew.

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use rusqlite::{Connection, TransactionBehavior};
use rusqlite_migration::{M, Migrations};
use tokio::sync::broadcast;

use crate::error::{AppError, AppResult};

/// SQL for "now" as RFC 3339 text, so timestamps need no date crate.
pub(super) const NOW: &str = "strftime('%Y-%m-%dT%H:%M:%fZ','now')";

/// The migrations, embedded so a built binary needs no files beside it.
const MIGRATIONS: &[M<'static>] = &[
    M::up(include_str!("../../../migrations/0001_initial.sql")),
    M::up(include_str!("../../../migrations/0002_reviews.sql")),
    M::up(include_str!("../../../migrations/0003_refinements.sql")),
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

    pub(super) fn notify(&self, job_id: &str) {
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
