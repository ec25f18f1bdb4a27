//! A plan's revisions (`/api/jobs/{id}/revisions`): revision 1 is what the planner made; a
//! correction makes a new one, never changing an old one.

use axum::Json;
use axum::extract::{Path, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::error::{AppError, AppResult, Problem};
use crate::extract::ApiJson;
use crate::ids::JobId;
use crate::model::{RevisionBody, RevisionDetail, RevisionPage, RevisionSummary};
use crate::state::AppState;

fn detail(summary: RevisionSummary, plan: String) -> AppResult<RevisionDetail> {
    Ok(RevisionDetail {
        summary,
        plan: serde_json::from_str(&plan)?,
    })
}

#[utoipa::path(get, path = "/api/jobs/{id}/revisions", tag = "reviews",
    params(("id" = String, Path)),
    responses(
        (status = 200, description = "every revision, newest first", body = RevisionPage),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "the job has no plan (it has not succeeded)", body = Problem, content_type = "application/problem+json"),
    ))]
async fn list_revisions(
    State(state): State<AppState>,
    Path(id): Path<JobId>,
) -> AppResult<Json<RevisionPage>> {
    let items = state.db.list_revisions(id).await?;
    Ok(Json(RevisionPage {
        items,
        next_cursor: None,
    }))
}

#[utoipa::path(post, path = "/api/jobs/{id}/revisions", tag = "reviews",
    params(("id" = String, Path)),
    request_body = RevisionBody,
    responses(
        (status = 201, description = "the new revision; `Location` names it", body = RevisionDetail),
        (status = 400, body = Problem, content_type = "application/problem+json"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "the parent revision is approved (immutable), or the job has no plan", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "an edit names something that does not exist, or the result cannot be lifted", body = Problem, content_type = "application/problem+json"),
    ))]
async fn create_revision(
    State(state): State<AppState>,
    Path(id): Path<JobId>,
    ApiJson(body): ApiJson<RevisionBody>,
) -> AppResult<Response> {
    let (summary, plan) = state.db.create_revision(id.clone(), body).await?;
    let location = format!("/api/jobs/{id}/revisions/{}", summary.revision);
    let mut response = (StatusCode::CREATED, Json(detail(summary, plan)?)).into_response();
    if let Ok(v) = HeaderValue::from_str(&location) {
        response.headers_mut().insert(header::LOCATION, v);
    }
    Ok(response)
}

#[utoipa::path(get, path = "/api/jobs/{id}/revisions/{revision}", tag = "reviews",
    params(("id" = String, Path), ("revision" = u32, Path)),
    responses(
        (status = 200, body = RevisionDetail),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "the job has no plan (it has not succeeded)", body = Problem, content_type = "application/problem+json"),
    ))]
async fn get_revision(
    State(state): State<AppState>,
    Path((id, revision)): Path<(JobId, String)>,
) -> AppResult<Json<RevisionDetail>> {
    let n = revision.parse::<u32>().map_err(|_| AppError::NotFound {
        what: "revision",
        id: format!("{id}/revisions/{revision} (revisions are numbered 1, 2, …)"),
    })?;
    let (summary, plan) = state.db.get_revision(id, Some(n)).await?;
    Ok(Json(detail(summary, plan)?))
}

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(list_revisions, create_revision))
        .routes(routes!(get_revision))
}
