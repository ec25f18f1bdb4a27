//! Jobs: submit planning work, watch it (poll or Server-Sent Events), cancel it, fetch its plan.

use axum::Json;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use sha2::{Digest, Sha256};
use utoipa::IntoParams;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::error::{AppError, AppResult, Problem};
use crate::extract::{ApiJson, ApiQuery};
use crate::ids::JobId;
use crate::model::{Job, JobPage, JobRequest, JobStatus};
use crate::routes::stream::{self, EventParams, Log};
use crate::state::AppState;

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
    stream::respond(&state, Log::Job(id), &headers, params).await
}

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(submit, list))
        .routes(routes!(get_one))
        .routes(routes!(cancel))
        .routes(routes!(plan))
        .routes(routes!(events))
}
