//! Cross-cutting HTTP protections: the optional bearer token on `/api`, security headers, and the
//! rewrite of any bare error response (from routing, body limits, timeouts) into a problem, so
//! no client ever sees a plain-text error.

use axum::extract::{Request, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use crate::config::Secret;
use crate::error::{AppError, PROBLEM_JSON, Problem, problem_response};

/// Constant-time comparison, so the token cannot be guessed byte by byte from timings.
fn same(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// Requires `Authorization: Bearer <token>` on `/api/*` when a token is configured.
/// `/api/health` stays open so a supervisor can probe the server without the secret; it tells
/// nothing but the version and backend names.
pub async fn require_token(
    State(token): State<Option<Secret>>,
    request: Request,
    next: Next,
) -> Response {
    if let Some(token) = token {
        let path = request.uri().path();
        if path.starts_with("/api") && path != "/api/health" {
            let given = request
                .headers()
                .get(header::AUTHORIZATION)
                .and_then(|v| v.to_str().ok())
                .and_then(|v| v.strip_prefix("Bearer "))
                .map(str::trim);
            match given {
                Some(given) if same(given.as_bytes(), token.expose().as_bytes()) => {}
                _ => return AppError::Unauthorized.into_response(),
            }
        }
    }
    next.run(request).await
}

/// The Content-Security-Policy for the UI: only our own scripts (and WebAssembly), no inline
/// script, no framing.
pub const CSP: &str = "default-src 'self'; script-src 'self' 'wasm-unsafe-eval'; \
    style-src 'self'; img-src 'self' data: blob:; connect-src 'self'; object-src 'none'; \
    base-uri 'none'; frame-ancestors 'none'; form-action 'self'";

pub async fn headers(request: Request, next: Next) -> Response {
    let mut response = next.run(request).await;
    let h = response.headers_mut();
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    h.insert(header::X_FRAME_OPTIONS, HeaderValue::from_static("DENY"));
    h.insert(
        header::REFERRER_POLICY,
        HeaderValue::from_static("no-referrer"),
    );
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(CSP),
    );
    response
}

/// Turns error responses that are not problems yet (a 404 or 405 from routing, a 413 from a
/// body limit, a 408 from the timeout) into problems.
pub async fn problems_everywhere(request: Request, next: Next) -> Response {
    let response = next.run(request).await;
    let status = response.status();
    if !(status.is_client_error() || status.is_server_error()) {
        return response;
    }
    let is_problem = response
        .headers()
        .get(header::CONTENT_TYPE)
        .is_some_and(|v| v.as_bytes().starts_with(PROBLEM_JSON.as_bytes()));
    if is_problem {
        return response;
    }
    let detail = match status {
        StatusCode::NOT_FOUND => "nothing here; see /api/openapi.json for the API".to_string(),
        StatusCode::METHOD_NOT_ALLOWED => {
            "this method is not allowed on this path; see /api/openapi.json".to_string()
        }
        StatusCode::PAYLOAD_TOO_LARGE => {
            "the request body is larger than this server accepts".to_string()
        }
        StatusCode::REQUEST_TIMEOUT => "the request took too long and was stopped".to_string(),
        other => other
            .canonical_reason()
            .unwrap_or("request failed")
            .to_string(),
    };
    let problem = Problem {
        kind: format!(
            "urn:crossinstruct:problem:{}",
            status
                .canonical_reason()
                .unwrap_or("error")
                .to_ascii_lowercase()
                .replace(' ', "-")
        ),
        title: status.canonical_reason().unwrap_or("Error").to_string(),
        status: status.as_u16(),
        detail,
        field: None,
    };
    let mut rewritten = problem_response(&problem);
    // Keep headers such as `Allow` or `WWW-Authenticate`.
    for (name, value) in response.headers() {
        if name != header::CONTENT_TYPE && name != header::CONTENT_LENGTH {
            rewritten.headers_mut().insert(name.clone(), value.clone());
        }
    }
    rewritten
}
