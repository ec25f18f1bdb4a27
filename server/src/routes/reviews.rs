//! Review of a job's plan: approve or reject a revision (`/api/jobs/{id}/reviews`). Revisions
//! and exports have their own modules.

use axum::Json;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::error::{AppResult, Problem};
use crate::extract::{ApiJson, ApiQuery};
use crate::ids::JobId;
use crate::model::{Review, ReviewBody, ReviewPage};
use crate::state::AppState;

#[utoipa::path(post, path = "/api/jobs/{id}/reviews", tag = "reviews",
    params(("id" = String, Path)),
    request_body = ReviewBody,
    responses(
        (status = 201, description = "recorded; the revision's status is now this decision", body = Review),
        (status = 400, body = Problem, content_type = "application/problem+json"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "the job has no plan (it has not succeeded)", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "bad decision, reviewer, comment or revision", body = Problem, content_type = "application/problem+json"),
    ))]
async fn add_review(
    State(state): State<AppState>,
    Path(id): Path<JobId>,
    ApiJson(body): ApiJson<ReviewBody>,
) -> AppResult<Response> {
    let review = state.db.add_review(id, body).await?;
    Ok((StatusCode::CREATED, Json(review)).into_response())
}

#[utoipa::path(get, path = "/api/jobs/{id}/reviews", tag = "reviews",
    params(("id" = String, Path), crate::routes::PageParams),
    responses(
        (status = 200, description = "every review of every revision, newest first", body = ReviewPage),
        (status = 404, body = Problem, content_type = "application/problem+json"),
    ))]
async fn list_reviews(
    State(state): State<AppState>,
    Path(id): Path<JobId>,
    ApiQuery(page): ApiQuery<crate::routes::PageParams>,
) -> AppResult<Json<ReviewPage>> {
    let (limit, before) = page.resolve()?;
    let (items, next_cursor) = state.db.list_reviews(id, limit, before).await?;
    Ok(Json(ReviewPage { items, next_cursor }))
}

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new().routes(routes!(add_review, list_reviews))
}
