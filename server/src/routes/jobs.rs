//! Jobs: submit planning work, watch it (poll or Server-Sent Events), cancel it, fetch its plan.

use std::convert::Infallible;
use std::time::Duration;

use axum::Json;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use sha2::{Digest, Sha256};
use tokio_stream::wrappers::ReceiverStream;
use utoipa::IntoParams;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::error::{AppError, AppResult, Problem};
use crate::extract::{ApiJson, ApiQuery};
use crate::ids::JobId;
use crate::model::{Job, JobPage, JobRequest, JobStatus};
use crate::state::AppState;
use crate::store::Db;

fn with_location(status: StatusCode, job: &Job) -> Response {
    let mut response = (status, Json(job)).into_response();
    if let Ok(v) = HeaderValue::from_str(&format!("/api/jobs/{}", job.id)) {
        response.headers_mut().insert(header::LOCATION, v);
    }
    response
}

fn idempotency_key(headers: &HeaderMap) -> AppResult<Option<String>> {
    let Some(value) = headers.get("idempotency-key") else {
        return Ok(None);
    };
    let key = value
        .to_str()
        .ok()
        .map(str::trim)
        .filter(|k| !k.is_empty() && k.len() <= 255)
        .ok_or_else(|| {
            AppError::bad_request(
                Some("Idempotency-Key".into()),
                "Idempotency-Key must be 1 to 255 visible ASCII characters",
            )
        })?;
    Ok(Some(key.to_string()))
}

#[utoipa::path(post, path = "/api/jobs", tag = "jobs",
    request_body = JobRequest,
    params(("Idempotency-Key" = Option<String>, Header, description = "retrying with the same key and body returns the same job")),
    responses(
        (status = 202, description = "queued; `Location` is the job", body = Job),
        (status = 200, description = "an earlier submission with this Idempotency-Key", body = Job),
        (status = 400, body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "unknown instruction or scene, bad options, or an Idempotency-Key reused with another body", body = Problem, content_type = "application/problem+json"),
    ))]
async fn submit(
    State(state): State<AppState>,
    headers: HeaderMap,
    ApiJson(request): ApiJson<JobRequest>,
) -> AppResult<Response> {
    let idempotency = match idempotency_key(&headers)? {
        Some(key) => {
            // The parsed body, re-serialised: the same request in other whitespace or key order
            // is the same request.
            let canonical = serde_json::to_vec(&serde_json::to_value(&request)?)?;
            let sha: String = Sha256::digest(&canonical)
                .iter()
                .map(|b| format!("{b:02x}"))
                .collect();
            Some((key, sha))
        }
        None => None,
    };
    let submitted = state
        .db
        .submit_job(
            request,
            idempotency,
            state.limits.max_attempts,
            state.limits.max_job_pixels,
        )
        .await?;
    let status = if submitted.created {
        StatusCode::ACCEPTED
    } else {
        StatusCode::OK
    };
    Ok(with_location(status, &submitted.job))
}

#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
struct JobListParams {
    /// Only jobs with this status.
    status: Option<String>,
    limit: Option<u32>,
    cursor: Option<String>,
}

#[utoipa::path(get, path = "/api/jobs", tag = "jobs",
    params(JobListParams),
    responses((status = 200, description = "newest first", body = JobPage),
              (status = 400, body = Problem, content_type = "application/problem+json")))]
async fn list(
    State(state): State<AppState>,
    ApiQuery(params): ApiQuery<JobListParams>,
) -> AppResult<Json<JobPage>> {
    let status = params
        .status
        .as_deref()
        .map(|s| {
            JobStatus::parse(s).ok_or_else(|| {
                AppError::bad_request(
                    Some("status".into()),
                    format!(
                        "unknown status {s:?}; one of queued, running, succeeded, failed, cancelled"
                    ),
                )
            })
        })
        .transpose()?;
    let page = crate::routes::PageParams {
        limit: params.limit,
        cursor: params.cursor,
    };
    let (limit, before) = page.resolve()?;
    let (items, next_cursor) = state.db.list_jobs(status, limit, before).await?;
    Ok(Json(JobPage { items, next_cursor }))
}

#[utoipa::path(get, path = "/api/jobs/{id}", tag = "jobs",
    params(("id" = String, Path)),
    responses((status = 200, body = Job), (status = 404, body = Problem, content_type = "application/problem+json")))]
async fn get_one(State(state): State<AppState>, Path(id): Path<JobId>) -> AppResult<Json<Job>> {
    Ok(Json(state.db.get_job(id).await?))
}

#[utoipa::path(post, path = "/api/jobs/{id}/cancel", tag = "jobs",
    params(("id" = String, Path)),
    responses(
        (status = 202, description = "cancelled (queued) or asked to stop (running); see `status`", body = Job),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "the job already succeeded or failed", body = Problem, content_type = "application/problem+json"),
    ))]
async fn cancel(State(state): State<AppState>, Path(id): Path<JobId>) -> AppResult<Response> {
    let job = state.db.cancel_job(id).await?;
    Ok(with_location(StatusCode::ACCEPTED, &job))
}

#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
struct PlanParams {
    /// The revision (1 is the pipeline's own plan); the latest when omitted.
    revision: Option<u32>,
}

#[utoipa::path(get, path = "/api/jobs/{id}/plan", tag = "jobs",
    params(("id" = String, Path), PlanParams),
    responses(
        (status = 200, body = crossinstruct_core::plan::Plan),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "the job has not succeeded (yet)", body = Problem, content_type = "application/problem+json"),
    ))]
async fn plan(
    State(state): State<AppState>,
    Path(id): Path<JobId>,
    ApiQuery(params): ApiQuery<PlanParams>,
) -> AppResult<Response> {
    let (_, plan) = state.db.get_revision(id, params.revision).await?;
    Ok((
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/json"),
        )],
        plan,
    )
        .into_response())
}

#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
struct EventParams {
    /// Resume after this event id (same as the `Last-Event-ID` header, for clients that cannot set headers).
    last_event_id: Option<i64>,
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

/// Waits until `job_id`'s log may have grown (or a short while has passed, as a fallback).
async fn wait_for(
    rx: &mut tokio::sync::broadcast::Receiver<String>,
    job_id: &str,
    shutdown: &mut tokio::sync::watch::Receiver<bool>,
) -> bool {
    let deadline = tokio::time::sleep(Duration::from_secs(2));
    tokio::pin!(deadline);
    loop {
        tokio::select! {
            r = rx.recv() => match r {
                Ok(id) if id == job_id => return true,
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
    job_id: JobId,
    mut last: i64,
    tx: tokio::sync::mpsc::Sender<Result<Event, Infallible>>,
    mut shutdown: tokio::sync::watch::Receiver<bool>,
) {
    let mut rx = db.subscribe();
    let mut job_ended = false;
    loop {
        if *shutdown.borrow() {
            return;
        }
        let events = match db.events_after(job_id.clone(), last, 200).await {
            Ok(e) => e,
            Err(e) => {
                tracing::warn!(%job_id, error = %e, "event stream stopped");
                return;
            }
        };
        if events.is_empty() {
            if job_ended {
                return;
            }
            // Nothing after `last`: a job that has ended will say nothing more (a client may
            // resume from an id past this job's last event), so the stream ends with it, after
            // one more read for what it said as it ended.
            match db.get_job(job_id.clone()).await {
                Ok(job) if job.status.is_terminal() => {
                    job_ended = true;
                    continue;
                }
                Ok(_) => {}
                Err(e) => {
                    tracing::warn!(%job_id, error = %e, "event stream stopped");
                    return;
                }
            }
            if !wait_for(&mut rx, &job_id, &mut shutdown).await {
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

#[utoipa::path(get, path = "/api/jobs/{id}/events", tag = "jobs",
    params(("id" = String, Path), EventParams,
           ("Last-Event-ID" = Option<String>, Header, description = "resume after this event id")),
    responses(
        (status = 200, description = "text/event-stream: `status` and `progress` events (JSON data) with ids; the stream ends after the final status", content_type = "text/event-stream"),
        (status = 204, description = "the job has finished and nothing is left after Last-Event-ID"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
    ))]
async fn events(
    State(state): State<AppState>,
    Path(id): Path<JobId>,
    headers: HeaderMap,
    ApiQuery(params): ApiQuery<EventParams>,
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
    let job = state.db.get_job(id.clone()).await?;
    if job.status.is_terminal() && state.db.events_after(id.clone(), last, 1).await?.is_empty() {
        // 204 tells an EventSource not to reconnect: there is nothing more to say.
        return Ok(StatusCode::NO_CONTENT.into_response());
    }
    let (tx, rx) = tokio::sync::mpsc::channel(64);
    tokio::spawn(pump(state.db.clone(), id, last, tx, state.shutdown.clone()));
    Ok(Sse::new(ReceiverStream::new(rx))
        .keep_alive(KeepAlive::new().interval(Duration::from_secs(15)))
        .into_response())
}

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(submit, list))
        .routes(routes!(get_one))
        .routes(routes!(cancel))
        .routes(routes!(plan))
        .routes(routes!(events))
}
