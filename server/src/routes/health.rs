//! `GET /api/health`: is the server up, which version, which planning backends. It needs no
//! token (a supervisor probes it), so what it tells about the work stays behind the token: job
//! counts are shown only to a caller the API would let in.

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
    /// Job counts by status; only with the API token when the server has one.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    jobs: Option<serde_json::Value>,
}

#[utoipa::path(get, path = "/api/health", tag = "health",
    responses((status = 200, body = Health)))]
async fn health(
    State(state): State<AppState>,
    headers: axum::http::HeaderMap,
) -> AppResult<Json<Health>> {
    let jobs = if crate::security::authorized(state.api_token.as_ref(), &headers) {
        let counts = state.db.job_counts().await?;
        let jobs: serde_json::Map<String, serde_json::Value> = counts
            .into_iter()
            .map(|(status, n)| (status, n.into()))
            .collect();
        Some(jobs.into())
    } else {
        None
    };
    Ok(Json(Health {
        status: "ok".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        backends: (*state.backends).clone(),
        jobs,
    }))
}

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new().routes(routes!(health))
}
