//! Extractors whose rejections are problems: axum's own `Json` and `Query` answer malformed input
//! with plain text, which DESIGN §5 rules out. These read the body or query themselves and say
//! which field is wrong.

use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{FromRequest, FromRequestParts, Request};
use axum::http::request::Parts;
use axum::http::{StatusCode, header};
use serde::de::DeserializeOwned;

use crate::error::AppError;

/// A JSON request body, parsed with the failing field's path in the error.
pub struct ApiJson<T>(pub T);

/// Maps a failure to read the body (too large, connection dropped) to a problem.
pub fn body_rejection(e: BytesRejection) -> AppError {
    if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
        AppError::PayloadTooLarge(format!("request body too large: {}", e.body_text()))
    } else {
        AppError::bad_request(
            None,
            format!("could not read the request body: {}", e.body_text()),
        )
    }
}

/// Parses JSON, telling syntax errors (400) from well-formed JSON of the wrong shape (422).
pub fn parse_json<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, AppError> {
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let result: Result<T, _> = serde_path_to_error::deserialize(&mut de);
    let value = match result {
        Ok(v) => v,
        Err(e) => {
            let path = e.path().to_string();
            let inner = e.into_inner();
            let field = (path != ".").then_some(path);
            return Err(match inner.classify() {
                serde_json::error::Category::Data => AppError::Validation {
                    detail: match &field {
                        Some(f) => format!("{f}: {inner}"),
                        None => inner.to_string(),
                    },
                    field,
                },
                _ => AppError::bad_request(None, format!("the body is not valid JSON: {inner}")),
            });
        }
    };
    de.end()
        .map_err(|e| AppError::bad_request(None, format!("trailing data after the JSON: {e}")))?;
    Ok(value)
}

impl<S, T> FromRequest<S> for ApiJson<T>
where
    S: Send + Sync,
    T: DeserializeOwned,
{
    type Rejection = AppError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        let content_type = req
            .headers()
            .get(header::CONTENT_TYPE)
            .and_then(|v| v.to_str().ok())
            .unwrap_or("")
            .to_ascii_lowercase();
        let essence = content_type.split(';').next().unwrap_or("").trim();
        if essence != "application/json" && !essence.ends_with("+json") {
            return Err(AppError::UnsupportedMediaType(format!(
                "send the body as `Content-Type: application/json` (got {:?})",
                if essence.is_empty() {
                    "nothing"
                } else {
                    essence
                }
            )));
        }
        let bytes = Bytes::from_request(req, state)
            .await
            .map_err(body_rejection)?;
        parse_json(&bytes).map(ApiJson)
    }
}

/// A query string, parsed into `T`; unknown or malformed parameters are a 400 problem.
pub struct ApiQuery<T>(pub T);

impl<S, T> FromRequestParts<S> for ApiQuery<T>
where
    S: Send + Sync,
    T: DeserializeOwned,
{
    type Rejection = AppError;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, Self::Rejection> {
        let query = parts.uri.query().unwrap_or("");
        serde_urlencoded::from_str(query)
            .map(ApiQuery)
            .map_err(|e| AppError::bad_request(None, format!("bad query string: {e}")))
    }
}
