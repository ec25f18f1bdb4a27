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

/// Whether a request carries the server's token (always true for a server without one).
pub fn authorized(token: Option<&Secret>, headers: &axum::http::HeaderMap) -> bool {
    let Some(token) = token else { return true };
    headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
        .map(str::trim)
        .is_some_and(|given| same(given.as_bytes(), token.expose().as_bytes()))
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
        if path.starts_with("/api")
            && path != "/api/health"
            && !authorized(Some(&token), request.headers())
        {
            return AppError::Unauthorized.into_response();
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

/// Which `Host` names the server answers to, and which browser origins may change things.
///
/// DNS rebinding points a name the attacker owns at 127.0.0.1, so a web page the operator opens
/// can reach the API as "same origin": refusing unknown `Host` names stops it. An IP literal
/// cannot be rebound, so it is always accepted, as are `localhost` and `*.localhost`; other names
/// must be listed (`--allowed-host`, or `*` for any).
///
/// A cross-site form or `fetch` needs no preflight for a simple POST, so an unsafe method from a
/// browser must come from this server's own origin or a configured CORS origin. Browsers say
/// where a request comes from (`Sec-Fetch-Site`, `Origin`); a client that sends neither (curl, a
/// script) is not a browser and is not subject to this.
#[derive(Debug, Clone, Default)]
pub struct OriginPolicy {
    pub allowed_hosts: Vec<String>,
    pub cors_origins: Vec<String>,
}

impl OriginPolicy {
    fn host_allowed(&self, host: &str) -> bool {
        let name = host_name(host).to_ascii_lowercase();
        if name.parse::<std::net::IpAddr>().is_ok()
            || name == "localhost"
            || name.ends_with(".localhost")
        {
            return true;
        }
        self.allowed_hosts
            .iter()
            .any(|allowed| allowed == "*" || allowed.eq_ignore_ascii_case(&name))
    }

    fn origin_allowed(&self, origin: &str, host: &str) -> bool {
        let origin = origin.trim_end_matches('/');
        if self
            .cors_origins
            .iter()
            .any(|o| o.trim_end_matches('/').eq_ignore_ascii_case(origin))
        {
            return true;
        }
        // Same origin: the origin's authority is the Host the request was sent to.
        origin
            .split_once("://")
            .is_some_and(|(_, authority)| authority.eq_ignore_ascii_case(host))
    }
}

/// The name part of a `Host` value: without its port, IPv6 without brackets.
fn host_name(host: &str) -> &str {
    if let Some(rest) = host.strip_prefix('[') {
        return rest.split(']').next().unwrap_or(rest);
    }
    match host.rsplit_once(':') {
        Some((name, port)) if port.bytes().all(|b| b.is_ascii_digit()) => name,
        _ => host,
    }
}

pub async fn check_origin(
    State(policy): State<std::sync::Arc<OriginPolicy>>,
    request: Request,
    next: Next,
) -> Response {
    let headers = request.headers();
    let host = headers
        .get(header::HOST)
        .and_then(|v| v.to_str().ok())
        .map(str::to_string)
        .or_else(|| request.uri().authority().map(|a| a.to_string()));
    let Some(host) = host else {
        return AppError::bad_request(
            Some("Host".into()),
            "the request has no Host header; HTTP/1.1 requires one",
        )
        .into_response();
    };
    if !policy.host_allowed(&host) {
        return AppError::Forbidden(format!(
            "this server does not answer to the host name {:?} (a guard against DNS rebinding); \
             start it with `--allowed-host {}` to allow it",
            host_name(&host),
            host_name(&host)
        ))
        .into_response();
    }
    let method = request.method();
    let safe = matches!(
        *method,
        axum::http::Method::GET | axum::http::Method::HEAD | axum::http::Method::OPTIONS
    );
    if !safe {
        let origin = headers.get(header::ORIGIN).and_then(|v| v.to_str().ok());
        let fetch_site = headers
            .get("sec-fetch-site")
            .and_then(|v| v.to_str().ok())
            .unwrap_or("");
        let allowed = match origin {
            Some(origin) => policy.origin_allowed(origin, &host),
            // Without an Origin, only a browser's own word that it is cross-site counts.
            None => !matches!(fetch_site, "cross-site" | "same-site"),
        };
        if !allowed {
            return AppError::Forbidden(format!(
                "a {method} from another site ({}) is refused; the UI on this server, a client \
                 that is not a browser, or an origin given with --cors-origin may change things",
                origin.unwrap_or(fetch_site)
            ))
            .into_response();
        }
    }
    next.run(request).await
}

/// Keeps the UI's file server inside its directory: a request whose path resolves (through
/// symbolic links or `..`) to a file outside the static directory is answered 404, as if the file
/// did not exist. The root is canonicalised once, at start.
pub async fn stay_in_static_dir(
    State(root): State<std::sync::Arc<std::path::PathBuf>>,
    request: Request,
    next: Next,
) -> Response {
    let decoded = percent_encoding::percent_decode_str(request.uri().path()).decode_utf8_lossy();
    let mut path = root.as_ref().clone();
    for part in decoded.split('/') {
        match part {
            "" | "." => {}
            ".." => return StatusCode::NOT_FOUND.into_response(),
            part => path.push(part),
        }
    }
    let inside = match tokio::fs::canonicalize(&path).await {
        Ok(resolved) => resolved.starts_with(root.as_ref()),
        // Missing: the file server answers 404 itself.
        Err(_) => true,
    };
    if !inside {
        return StatusCode::NOT_FOUND.into_response();
    }
    next.run(request).await
}
