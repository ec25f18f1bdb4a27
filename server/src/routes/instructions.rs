//! Instructions: an image with the strokes and text labels an operator drew on it.

use axum::Json;
use axum::extract::{Path, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::error::{AppResult, Problem};
use crate::extract::{ApiJson, ApiQuery};
use crate::ids::InstructionId;
use crate::model::{Instruction, InstructionBody, InstructionPage};
use crate::routes::PageParams;
use crate::state::AppState;

pub fn created(location: String, body: impl serde::Serialize) -> Response {
    let mut response = (StatusCode::CREATED, Json(body)).into_response();
    if let Ok(v) = HeaderValue::from_str(&location) {
        response.headers_mut().insert(header::LOCATION, v);
    }
    response
}

#[utoipa::path(post, path = "/api/instructions", tag = "instructions",
    request_body = InstructionBody,
    responses(
        (status = 201, body = Instruction),
        (status = 400, description = "malformed JSON", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "invalid content; `field` names it", body = Problem, content_type = "application/problem+json"),
    ))]
async fn create(
    State(state): State<AppState>,
    ApiJson(body): ApiJson<InstructionBody>,
) -> AppResult<Response> {
    let instruction = state.db.create_instruction(body).await?;
    Ok(created(
        format!("/api/instructions/{}", instruction.id),
        instruction,
    ))
}

#[utoipa::path(get, path = "/api/instructions", tag = "instructions",
    params(PageParams),
    responses((status = 200, description = "newest first", body = InstructionPage),
              (status = 400, body = Problem, content_type = "application/problem+json")))]
async fn list(
    State(state): State<AppState>,
    ApiQuery(params): ApiQuery<PageParams>,
) -> AppResult<Json<InstructionPage>> {
    let (limit, before) = params.resolve()?;
    let (items, next_cursor) = state.db.list_instructions(limit, before).await?;
    Ok(Json(InstructionPage { items, next_cursor }))
}

#[utoipa::path(get, path = "/api/instructions/{id}", tag = "instructions",
    params(("id" = String, Path)),
    responses((status = 200, body = Instruction), (status = 404, body = Problem, content_type = "application/problem+json")))]
async fn get_one(
    State(state): State<AppState>,
    Path(id): Path<InstructionId>,
) -> AppResult<Json<Instruction>> {
    Ok(Json(state.db.get_instruction(id).await?))
}

#[utoipa::path(put, path = "/api/instructions/{id}", tag = "instructions",
    params(("id" = String, Path)),
    request_body = InstructionBody,
    responses((status = 200, body = Instruction),
              (status = 404, body = Problem, content_type = "application/problem+json"),
              (status = 422, body = Problem, content_type = "application/problem+json")))]
async fn replace(
    State(state): State<AppState>,
    Path(id): Path<InstructionId>,
    ApiJson(body): ApiJson<InstructionBody>,
) -> AppResult<Json<Instruction>> {
    Ok(Json(state.db.update_instruction(id, body).await?))
}

#[utoipa::path(delete, path = "/api/instructions/{id}", tag = "instructions",
    params(("id" = String, Path)),
    responses((status = 204, description = "deleted"),
              (status = 404, body = Problem, content_type = "application/problem+json"),
              (status = 409, description = "a queued or running job uses it", body = Problem, content_type = "application/problem+json")))]
async fn delete(
    State(state): State<AppState>,
    Path(id): Path<InstructionId>,
) -> AppResult<StatusCode> {
    state.db.delete_instruction(id).await?;
    Ok(StatusCode::NO_CONTENT)
}

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(create, list))
        .routes(routes!(get_one, replace, delete))
}
