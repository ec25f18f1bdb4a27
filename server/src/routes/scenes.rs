//! Scenes: two or more calibrated views of the place where the robot should act.

use axum::Json;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use axum::response::Response;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::error::{AppResult, Problem};
use crate::extract::{ApiJson, ApiQuery};
use crate::ids::SceneId;
use crate::model::{Scene, SceneBody, ScenePage};
use crate::routes::PageParams;
use crate::routes::instructions::created;
use crate::state::AppState;

#[utoipa::path(post, path = "/api/scenes", tag = "scenes",
    request_body = SceneBody,
    responses(
        (status = 201, body = Scene),
        (status = 400, description = "malformed JSON", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "invalid content (e.g. a singular calibration); `field` names it", body = Problem, content_type = "application/problem+json"),
    ))]
async fn create(
    State(state): State<AppState>,
    ApiJson(body): ApiJson<SceneBody>,
) -> AppResult<Response> {
    let scene = state.db.create_scene(body).await?;
    Ok(created(format!("/api/scenes/{}", scene.id), scene))
}

#[utoipa::path(get, path = "/api/scenes", tag = "scenes",
    params(PageParams),
    responses((status = 200, description = "newest first", body = ScenePage),
              (status = 400, body = Problem, content_type = "application/problem+json")))]
async fn list(
    State(state): State<AppState>,
    ApiQuery(params): ApiQuery<PageParams>,
) -> AppResult<Json<ScenePage>> {
    let (limit, before) = params.resolve()?;
    let (items, next_cursor) = state.db.list_scenes(limit, before).await?;
    Ok(Json(ScenePage { items, next_cursor }))
}

#[utoipa::path(get, path = "/api/scenes/{id}", tag = "scenes",
    params(("id" = String, Path)),
    responses((status = 200, body = Scene), (status = 404, body = Problem, content_type = "application/problem+json")))]
async fn get_one(State(state): State<AppState>, Path(id): Path<SceneId>) -> AppResult<Json<Scene>> {
    Ok(Json(state.db.get_scene(id).await?))
}

#[utoipa::path(delete, path = "/api/scenes/{id}", tag = "scenes",
    params(("id" = String, Path)),
    responses((status = 204, description = "deleted"),
              (status = 404, body = Problem, content_type = "application/problem+json"),
              (status = 409, description = "a queued or running job uses it", body = Problem, content_type = "application/problem+json")))]
async fn delete(State(state): State<AppState>, Path(id): Path<SceneId>) -> AppResult<StatusCode> {
    state.db.delete_scene(id).await?;
    Ok(StatusCode::NO_CONTENT)
}

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(create, list))
        .routes(routes!(get_one, delete))
}
