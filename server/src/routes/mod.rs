//! The HTTP API of DESIGN §5, one module per resource. Each exposes `router()`, an
//! `OpenApiRouter` so the OpenAPI document is generated from the handlers themselves.

pub mod exports;
pub mod health;
pub mod images;
pub mod instructions;
pub mod jobs;
pub mod refinements;
pub mod reviews;
pub mod revisions;
pub mod scenes;
pub mod stream;

use axum::Json;
use axum::extract::State;
use axum::routing::get;
use serde::Deserialize;
use utoipa::IntoParams;
use utoipa::openapi::OpenApi;
use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityRequirement, SecurityScheme};
use utoipa_axum::router::OpenApiRouter;

use crate::error::AppError;
use crate::state::AppState;

/// `limit` and `cursor`, shared by every list.
#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct PageParams {
    /// 1 to 100 (default 20).
    pub limit: Option<u32>,
    /// `next_cursor` of the previous page.
    pub cursor: Option<String>,
}

impl PageParams {
    pub fn resolve(&self) -> Result<(u32, Option<i64>), AppError> {
        let limit = crate::store::check_limit(self.limit)?;
        let before = self
            .cursor
            .as_deref()
            .map(crate::store::decode_cursor)
            .transpose()?;
        Ok((limit, before))
    }
}

/// Every `/api` route, and the OpenAPI document describing them.
pub fn api() -> (axum::Router<AppState>, OpenApi) {
    let (router, mut openapi) = OpenApiRouter::<AppState>::new()
        .merge(health::router())
        .merge(images::router())
        .merge(instructions::router())
        .merge(scenes::router())
        .merge(jobs::router())
        .merge(reviews::router())
        .merge(revisions::router())
        .merge(exports::router())
        .merge(refinements::router())
        .split_for_parts();
    openapi.info.title = "CrossInstruct".into();
    // utoipa fills these from the package that expands its macro; they must be ours.
    openapi.info.version = env!("CARGO_PKG_VERSION").into();
    openapi.info.contact = None;
    openapi.info.license = Some(utoipa::openapi::License::new(env!("CARGO_PKG_LICENSE")));
    openapi.info.description = Some(
        "Sketched instructions to robot motion. Errors are RFC 9457 application/problem+json."
            .into(),
    );
    // The token is optional (only when the server has one): either no security or a bearer.
    if let Some(components) = openapi.components.as_mut() {
        components.add_security_scheme(
            "bearer",
            SecurityScheme::Http(HttpBuilder::new().scheme(HttpAuthScheme::Bearer).build()),
        );
    }
    openapi.security = Some(vec![
        SecurityRequirement::default(),
        SecurityRequirement::new("bearer", Vec::<String>::new()),
    ]);
    let document = serde_json::to_value(&openapi).unwrap_or_default();
    let router = router.route(
        "/api/openapi.json",
        get(move |State(_): State<AppState>| {
            let document = document.clone();
            async move { Json(document) }
        }),
    );
    (router, openapi)
}
