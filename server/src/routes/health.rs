//! `GET /api/health`: is the server up, which version, which planning backends.

use axum::Json;
use axum::extract::State;
use serde::Serialize;
use utoipa::ToSchema;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::error::AppResult;
use crate::state::AppState;

#[derive(Serialize, ToSchema)]
pub struct Health {
    /// `ok` when the database answers.
    status: String,
    version: String,
    #[schema(value_type = Object)]
    backends: serde_json::Value,
    /// Job counts by status.
    #[schema(value_type = Object)]
    jobs: serde_json::Value,
}

#[utoipa::path(get, path = "/api/health", tag = "health",
    responses((status = 200, body = Health)))]
async fn health(State(state): State<AppState>) -> AppResult<Json<Health>> {
    let counts = state.db.job_counts().await?;
    let jobs: serde_json::Map<String, serde_json::Value> = counts
        .into_iter()
        .map(|(status, n)| (status, n.into()))
        .collect();
    Ok(Json(Health {
        status: "ok".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        backends: (*state.backends).clone(),
        jobs: jobs.into(),
    }))
}

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new().routes(routes!(health))
}
