//! Refinements of a job (`/api/jobs/{id}/refinements`): TD3+BC in the simulator, seeded by the
//! plans of the job's instructions, run in the background. Submit one, watch it (poll or
//! Server-Sent Events: `status`, `progress` and `curve` events), cancel it, download its policy
//! (safetensors; `sim/load_policy.py` reads it) and its dataset (D4RL-style npz).

use axum::Json;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::error::{AppError, AppResult, Problem};
use crate::extract::{ApiJson, ApiQuery};
use crate::ids::JobId;
use crate::model::{Refinement, RefinementPage, RefinementRequest};
use crate::routes::PageParams;
use crate::routes::stream::{self, EventParams, Log};
use crate::state::AppState;
use crate::store::Artifact;

/// The `{n}` of a path: refinements are numbered 1, 2, … per job.
fn number(id: &JobId, n: &str) -> AppResult<u32> {
    n.parse::<u32>()
        .ok()
        .filter(|n| *n >= 1)
        .ok_or_else(|| AppError::NotFound {
            what: "refinement",
            id: format!("{id}/refinements/{n} (refinements are numbered 1, 2, …)"),
        })
}

fn with_location(status: StatusCode, r: &Refinement) -> Response {
    let mut response = (status, Json(r)).into_response();
    if let Ok(v) = HeaderValue::from_str(&format!("/api/jobs/{}/refinements/{}", r.job_id, r.n)) {
        response.headers_mut().insert(header::LOCATION, v);
    }
    response
}

#[utoipa::path(post, path = "/api/jobs/{id}/refinements", tag = "refinements",
    params(("id" = String, Path)),
    request_body = RefinementRequest,
    responses(
        (status = 202, description = "queued; `Location` is the refinement", body = Refinement),
        (status = 400, body = Problem, content_type = "application/problem+json"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "the job has not succeeded", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "an unknown task, or a task that cannot be inferred from the scene, or bad seeds or budget", body = Problem, content_type = "application/problem+json"),
    ))]
async fn submit(
    State(state): State<AppState>,
    Path(id): Path<JobId>,
    ApiJson(request): ApiJson<RefinementRequest>,
) -> AppResult<Response> {
    let r = state
        .db
        .submit_refinement(id, request, state.limits.max_attempts)
        .await?;
    Ok(with_location(StatusCode::ACCEPTED, &r))
}

#[utoipa::path(get, path = "/api/jobs/{id}/refinements", tag = "refinements",
    params(("id" = String, Path), PageParams),
    responses(
        (status = 200, description = "newest first", body = RefinementPage),
        (status = 400, body = Problem, content_type = "application/problem+json"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
    ))]
async fn list(
    State(state): State<AppState>,
    Path(id): Path<JobId>,
    ApiQuery(page): ApiQuery<PageParams>,
) -> AppResult<Json<RefinementPage>> {
    let (limit, before) = page.resolve()?;
    let (items, next_cursor) = state.db.list_refinements(id, limit, before).await?;
    Ok(Json(RefinementPage { items, next_cursor }))
}

#[utoipa::path(get, path = "/api/jobs/{id}/refinements/{n}", tag = "refinements",
    params(("id" = String, Path), ("n" = u32, Path)),
    responses(
        (status = 200, body = Refinement),
        (status = 404, body = Problem, content_type = "application/problem+json"),
    ))]
async fn get_one(
    State(state): State<AppState>,
    Path((id, n)): Path<(JobId, String)>,
) -> AppResult<Json<Refinement>> {
    let n = number(&id, &n)?;
    Ok(Json(state.db.get_refinement(id, n).await?))
}

#[utoipa::path(post, path = "/api/jobs/{id}/refinements/{n}/cancel", tag = "refinements",
    params(("id" = String, Path), ("n" = u32, Path)),
    responses(
        (status = 202, description = "cancelled (queued) or asked to stop (running); see `status`", body = Refinement),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "the refinement already succeeded or failed", body = Problem, content_type = "application/problem+json"),
    ))]
async fn cancel(
    State(state): State<AppState>,
    Path((id, n)): Path<(JobId, String)>,
) -> AppResult<Response> {
    let n = number(&id, &n)?;
    let r = state.db.cancel_refinement(id, n).await?;
    Ok(with_location(StatusCode::ACCEPTED, &r))
}

#[utoipa::path(get, path = "/api/jobs/{id}/refinements/{n}/events", tag = "refinements",
    params(("id" = String, Path), ("n" = u32, Path), EventParams,
           ("Last-Event-ID" = Option<String>, Header, description = "resume after this event id")),
    responses(
        (status = 200, description = "text/event-stream: `status`, `progress` and `curve` events (JSON data) with ids; the stream ends after the final status", content_type = "text/event-stream"),
        (status = 204, description = "the refinement has finished and nothing is left after Last-Event-ID"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
    ))]
async fn events(
    State(state): State<AppState>,
    Path((id, n)): Path<(JobId, String)>,
    headers: HeaderMap,
    ApiQuery(params): ApiQuery<EventParams>,
) -> AppResult<Response> {
    let n = number(&id, &n)?;
    stream::respond(&state, Log::Refinement(id, n), &headers, params).await
}

async fn download(state: &AppState, id: JobId, n: &str, artifact: Artifact) -> AppResult<Response> {
    let n = number(&id, n)?;
    let bytes = state
        .db
        .refinement_artifact(id.clone(), n, artifact)
        .await?;
    let (content_type, name) = match artifact {
        Artifact::Policy => (
            "application/octet-stream",
            format!("{id}-refinement-{n}-policy.safetensors"),
        ),
        Artifact::Dataset => (
            "application/zip",
            format!("{id}-refinement-{n}-dataset.npz"),
        ),
    };
    let mut response = bytes.into_response();
    let headers = response.headers_mut();
    headers.insert(header::CONTENT_TYPE, HeaderValue::from_static(content_type));
    if let Ok(v) = HeaderValue::from_str(&format!("attachment; filename=\"{name}\"")) {
        headers.insert(header::CONTENT_DISPOSITION, v);
    }
    Ok(response)
}

#[utoipa::path(get, path = "/api/jobs/{id}/refinements/{n}/policy", tag = "refinements",
    params(("id" = String, Path), ("n" = u32, Path)),
    responses(
        (status = 200, description = "the TD3+BC policy as safetensors: `actor.{i}.weight` (in × out), `actor.{i}.bias`, `state_mean`, `state_std`; `sim/load_policy.py` loads it with NumPy alone", content_type = "application/octet-stream"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "the refinement has not succeeded", body = Problem, content_type = "application/problem+json"),
    ))]
async fn policy(
    State(state): State<AppState>,
    Path((id, n)): Path<(JobId, String)>,
) -> AppResult<Response> {
    download(&state, id, &n, Artifact::Policy).await
}

#[utoipa::path(get, path = "/api/jobs/{id}/refinements/{n}/dataset", tag = "refinements",
    params(("id" = String, Path), ("n" = u32, Path)),
    responses(
        (status = 200, description = "the demonstrations sampled from p(τ) and executed, as D4RL arrays in an npz: `observations`, `actions`, `rewards`, `next_observations`, `terminals`, `timeouts`", content_type = "application/zip"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "the refinement has not succeeded", body = Problem, content_type = "application/problem+json"),
    ))]
async fn dataset(
    State(state): State<AppState>,
    Path((id, n)): Path<(JobId, String)>,
) -> AppResult<Response> {
    download(&state, id, &n, Artifact::Dataset).await
}

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(submit, list))
        .routes(routes!(get_one))
        .routes(routes!(cancel))
        .routes(routes!(events))
        .routes(routes!(policy))
        .routes(routes!(dataset))
}
