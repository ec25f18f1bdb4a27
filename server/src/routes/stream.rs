//! Server-Sent Events of an event log (a job's, or a refinement's): every event after
//! `Last-Event-ID`, then new ones as they are written, until the final status.

use std::convert::Infallible;
use std::time::Duration;

use axum::http::{HeaderMap, StatusCode};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use tokio_stream::wrappers::ReceiverStream;
use utoipa::IntoParams;

use crate::error::{AppError, AppResult};
use crate::ids::JobId;
use crate::model::JobStatus;
use crate::state::AppState;
use crate::store::{self, Db};

#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct EventParams {
    /// Resume after this event id (same as the `Last-Event-ID` header, for clients that cannot set headers).
    last_event_id: Option<i64>,
}

/// Whose events a stream carries.
#[derive(Debug, Clone)]
pub enum Log {
    Job(JobId),
    Refinement(JobId, u32),
}

impl Log {
    /// The key the database's event channel announces this log's growth with.
    fn topic(&self) -> String {
        match self {
            Log::Job(id) => id.to_string(),
            Log::Refinement(id, n) => store::refinement_topic(id, *n),
        }
    }

    async fn after(&self, db: &Db, last: i64, limit: u32) -> AppResult<Vec<store::Event>> {
        match self {
            Log::Job(id) => db.events_after(id.clone(), last, limit).await,
            Log::Refinement(id, n) => {
                db.refinement_events_after(id.clone(), *n, last, limit)
                    .await
            }
        }
    }

    /// Whether what the log is about has ended (it will say nothing more).
    async fn ended(&self, db: &Db) -> AppResult<bool> {
        Ok(match self {
            Log::Job(id) => db.get_job(id.clone()).await?.status.is_terminal(),
            Log::Refinement(id, n) => db
                .get_refinement(id.clone(), *n)
                .await?
                .status
                .is_terminal(),
        })
    }
}

fn ends_stream(kind: &str, data: &str) -> bool {
    kind == "status"
        && serde_json::from_str::<serde_json::Value>(data)
            .ok()
            .and_then(|v| {
                v.get("status")
                    .and_then(|s| s.as_str())
                    .and_then(JobStatus::parse)
            })
            .is_some_and(JobStatus::is_terminal)
}

/// Waits until the log may have grown (or a short while has passed, as a fallback).
async fn wait_for(
    rx: &mut tokio::sync::broadcast::Receiver<String>,
    topic: &str,
    shutdown: &mut tokio::sync::watch::Receiver<bool>,
) -> bool {
    let deadline = tokio::time::sleep(Duration::from_secs(2));
    tokio::pin!(deadline);
    loop {
        tokio::select! {
            r = rx.recv() => match r {
                Ok(id) if id == topic => return true,
                Ok(_) => {}
                Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => return true,
                Err(tokio::sync::broadcast::error::RecvError::Closed) => return false,
            },
            _ = &mut deadline => return true,
            _ = shutdown.changed() => return false,
        }
    }
}

async fn pump(
    db: Db,
    log: Log,
    mut last: i64,
    tx: tokio::sync::mpsc::Sender<Result<Event, Infallible>>,
    mut shutdown: tokio::sync::watch::Receiver<bool>,
) {
    let mut rx = db.subscribe();
    let topic = log.topic();
    let mut ended = false;
    loop {
        if *shutdown.borrow() {
            return;
        }
        let events = match log.after(&db, last, 200).await {
            Ok(e) => e,
            Err(e) => {
                tracing::warn!(?log, error = %e, "event stream stopped");
                return;
            }
        };
        if events.is_empty() {
            if ended {
                return;
            }
            // Nothing after `last`: what has ended will say nothing more (a client may resume
            // from an id past its last event), so the stream ends with it, after one more read
            // for what it said as it ended.
            match log.ended(&db).await {
                Ok(true) => {
                    ended = true;
                    continue;
                }
                Ok(false) => {}
                Err(e) => {
                    tracing::warn!(?log, error = %e, "event stream stopped");
                    return;
                }
            }
            if !wait_for(&mut rx, &topic, &mut shutdown).await {
                return;
            }
            continue;
        }
        for e in events {
            last = e.id;
            let end = ends_stream(&e.kind, &e.data);
            let event = Event::default()
                .id(e.id.to_string())
                .event(e.kind)
                .data(e.data);
            if tx.send(Ok(event)).await.is_err() {
                return; // the client went away
            }
            if end {
                return;
            }
        }
    }
}

/// The stream of `log` after the client's `Last-Event-ID` (header or query); 204 when it has
/// ended and nothing is left to say, so an `EventSource` does not reconnect.
pub async fn respond(
    state: &AppState,
    log: Log,
    headers: &HeaderMap,
    params: EventParams,
) -> AppResult<Response> {
    let from_header = match headers.get("last-event-id") {
        Some(v) => Some(
            v.to_str()
                .ok()
                .and_then(|s| s.trim().parse::<i64>().ok())
                .ok_or_else(|| {
                    AppError::bad_request(
                        Some("Last-Event-ID".into()),
                        "Last-Event-ID must be an event id this server sent",
                    )
                })?,
        ),
        None => None,
    };
    let last = from_header.or(params.last_event_id).unwrap_or(0);
    // A 404 for what does not exist comes from here.
    if log.ended(&state.db).await? && log.after(&state.db, last, 1).await?.is_empty() {
        return Ok(StatusCode::NO_CONTENT.into_response());
    }
    let (tx, rx) = tokio::sync::mpsc::channel(64);
    tokio::spawn(pump(
        state.db.clone(),
        log,
        last,
        tx,
        state.shutdown.clone(),
    ));
    Ok(Sse::new(ReceiverStream::new(rx))
        .keep_alive(KeepAlive::new().interval(Duration::from_secs(15)))
        .into_response())
}
