//! `POST /api/images`, `GET /api/images/{id}`, `GET /api/images`: PNG or JPEG bytes, validated by
//! decoding them fully (a truncated file or a text file is refused), stored once per content.

use std::io::Cursor;

use axum::Json;
use axum::body::Body;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use image::{ImageFormat, ImageReader};
use sha2::{Digest, Sha256};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::error::{AppError, AppResult, Problem};
use crate::extract::ApiQuery;
use crate::model::{Image, ImagePage};
use crate::routes::PageParams;
use crate::state::{AppState, Limits};
use crate::store::NewImage;

/// Checks the bytes really are a whole image of the declared type, within the limits.
fn decode(bytes: &[u8], declared: ImageFormat, limits: &Limits) -> AppResult<(u32, u32)> {
    let name = if declared == ImageFormat::Png {
        "PNG"
    } else {
        "JPEG"
    };
    match image::guess_format(bytes) {
        Ok(found) if found == declared => {}
        Ok(found) => {
            return Err(AppError::validation(
                "body",
                format!(
                    "the body is declared {name} but looks like {found:?}; send the right Content-Type"
                ),
            ));
        }
        Err(_) => {
            return Err(AppError::validation(
                "body",
                format!(
                    "the body is not a {name} image (its first bytes are not a {name} signature)"
                ),
            ));
        }
    }
    let reader = ImageReader::with_format(Cursor::new(bytes), declared);
    let (w, h) = reader
        .into_dimensions()
        .map_err(|e| AppError::validation("body", format!("cannot read the {name} header: {e}")))?;
    if w == 0 || h == 0 || w > limits.max_image_side || h > limits.max_image_side {
        return Err(AppError::validation(
            "body",
            format!(
                "the image is {w}×{h} px; each side must be 1 to {} px",
                limits.max_image_side
            ),
        ));
    }
    // Decode all of it: only a full decode notices a truncated or corrupt file.
    let mut reader = ImageReader::with_format(Cursor::new(bytes), declared);
    let mut decoder_limits = image::Limits::default();
    decoder_limits.max_image_width = Some(limits.max_image_side);
    decoder_limits.max_image_height = Some(limits.max_image_side);
    reader.limits(decoder_limits);
    reader.decode().map_err(|e| {
        AppError::validation("body", format!("the {name} image cannot be decoded: {e}"))
    })?;
    Ok((w, h))
}

#[utoipa::path(post, path = "/api/images", tag = "images",
    request_body(content = Vec<u8>, content_type = "image/png", description = "PNG or JPEG bytes (image/png or image/jpeg)"),
    responses(
        (status = 201, description = "stored", body = Image),
        (status = 200, description = "the same bytes were already stored", body = Image),
        (status = 413, body = Problem, content_type = "application/problem+json"),
        (status = 415, body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "not a valid image", body = Problem, content_type = "application/problem+json"),
    ))]
async fn upload(
    State(state): State<AppState>,
    headers: HeaderMap,
    body: Body,
) -> AppResult<Response> {
    let content_type = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    let (format, content_type) = match content_type.as_str() {
        "image/png" => (ImageFormat::Png, "image/png"),
        "image/jpeg" | "image/jpg" => (ImageFormat::Jpeg, "image/jpeg"),
        other => {
            return Err(AppError::UnsupportedMediaType(format!(
                "send the image as `Content-Type: image/png` or `image/jpeg` (got {:?})",
                if other.is_empty() { "nothing" } else { other }
            )));
        }
    };
    let max = state.limits.max_image_bytes;
    let bytes = axum::body::to_bytes(body, max)
        .await
        .map_err(|_| AppError::PayloadTooLarge(format!("images may be at most {max} bytes")))?;
    if bytes.is_empty() {
        return Err(AppError::validation(
            "body",
            "the body is empty; send the image bytes",
        ));
    }
    let limits = state.limits.clone();
    let image = tokio::task::spawn_blocking(move || -> AppResult<NewImage> {
        let (width, height) = decode(&bytes, format, &limits)?;
        let sha256 = hex(&Sha256::digest(&bytes));
        Ok(NewImage {
            sha256,
            content_type,
            width,
            height,
            bytes: bytes.to_vec(),
        })
    })
    .await
    .map_err(AppError::internal)??;
    let (stored, created) = state.db.put_image(image).await?;
    let status = if created {
        StatusCode::CREATED
    } else {
        StatusCode::OK
    };
    let mut response = (status, Json(&stored)).into_response();
    if let Ok(location) = HeaderValue::from_str(&format!("/api/images/{}", stored.id)) {
        response.headers_mut().insert(header::LOCATION, location);
    }
    Ok(response)
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[utoipa::path(get, path = "/api/images/{id}", tag = "images",
    params(("id" = String, Path)),
    responses(
        (status = 200, description = "the bytes, with their content type", content_type = "image/png"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
    ))]
async fn get_image(State(state): State<AppState>, Path(id): Path<String>) -> AppResult<Response> {
    let image = state
        .db
        .image_bytes(id.clone())
        .await?
        .ok_or(AppError::NotFound { what: "image", id })?;
    let mut response = image.bytes.into_response();
    let h = response.headers_mut();
    if let Ok(v) = HeaderValue::from_str(&image.content_type) {
        h.insert(header::CONTENT_TYPE, v);
    }
    if let Ok(v) = HeaderValue::from_str(&format!("\"{}\"", image.sha256)) {
        h.insert(header::ETAG, v);
    }
    // Content never changes under an id.
    h.insert(
        header::CACHE_CONTROL,
        HeaderValue::from_static("private, max-age=31536000, immutable"),
    );
    Ok(response)
}

#[utoipa::path(get, path = "/api/images", tag = "images",
    params(PageParams),
    responses((status = 200, body = ImagePage), (status = 400, body = Problem, content_type = "application/problem+json")))]
async fn list_images(
    State(state): State<AppState>,
    ApiQuery(params): ApiQuery<PageParams>,
) -> AppResult<Json<ImagePage>> {
    let (limit, before) = params.resolve()?;
    let (items, next_cursor) = state.db.list_images(limit, before).await?;
    Ok(Json(ImagePage { items, next_cursor }))
}

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(upload, list_images))
        .routes(routes!(get_image))
}
