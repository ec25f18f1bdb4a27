//! `POST /api/images`, `GET /api/images/{id}`, `GET /api/images`: PNG or JPEG bytes, stored once
//! per content. An upload is checked in increasing cost: its signature, whether the same bytes are
//! stored already, its size from the header (pixel budget), then a full decode in one of a few
//! decode slots (a truncated or corrupt file is refused).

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
use crate::ids::ImageId;
use crate::model::{Image, ImagePage};
use crate::routes::PageParams;
use crate::state::{AppState, Limits};
use crate::store::NewImage;

fn format_name(format: ImageFormat) -> &'static str {
    if format == ImageFormat::Png {
        "PNG"
    } else {
        "JPEG"
    }
}

/// Checks the signature: the bytes are an image of the declared type (cheap; before anything
/// else, so that a mislabelled upload is refused even when the same bytes are stored already).
fn check_signature(bytes: &[u8], declared: ImageFormat) -> AppResult<()> {
    let name = format_name(declared);
    match image::guess_format(bytes) {
        Ok(found) if found == declared => Ok(()),
        Ok(found) => Err(AppError::validation(
            "body",
            format!(
                "the body is declared {name} but looks like {found:?}; send the right Content-Type"
            ),
        )),
        Err(_) => Err(AppError::validation(
            "body",
            format!("the body is not a {name} image (its first bytes are not a {name} signature)"),
        )),
    }
}

/// Reads the size from the header and holds it to the limits, before a pixel is decoded: an
/// image bomb (a small file that decodes to gigabytes) is refused here.
fn check_header(bytes: &[u8], declared: ImageFormat, limits: &Limits) -> AppResult<(u32, u32)> {
    let name = format_name(declared);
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
    let pixels = u64::from(w) * u64::from(h);
    if pixels > limits.max_image_pixels {
        return Err(AppError::validation(
            "body",
            format!(
                "the image is {w}×{h} = {pixels} px; at most {} px are accepted (scale it down)",
                limits.max_image_pixels
            ),
        ));
    }
    Ok((w, h))
}

/// Decodes the whole image: only a full decode notices a corrupt file. The JPEG decoder fills
/// in a truncated scan with grey rather than failing, so a JPEG must also end its last scan
/// with an end-of-image marker.
fn check_pixels(bytes: &[u8], declared: ImageFormat, limits: &Limits) -> AppResult<()> {
    let name = format_name(declared);
    if declared == ImageFormat::Jpeg && !jpeg_is_complete(bytes) {
        return Err(AppError::validation(
            "body",
            "the JPEG ends before its end-of-image marker (the file is truncated); send the whole file",
        ));
    }
    let mut reader = ImageReader::with_format(Cursor::new(bytes), declared);
    let mut decoder_limits = image::Limits::default();
    decoder_limits.max_image_width = Some(limits.max_image_side);
    decoder_limits.max_image_height = Some(limits.max_image_side);
    // 16-bit RGBA is the widest layout either format decodes to.
    decoder_limits.max_alloc = Some(limits.max_image_pixels.saturating_mul(8) + (16 << 20));
    reader.limits(decoder_limits);
    reader.decode().map_err(|e| {
        AppError::validation("body", format!("the {name} image cannot be decoded: {e}"))
    })?;
    Ok(())
}

/// Walks a JPEG's segments from start-of-image to end-of-image (ITU T.81 B.1.1): marker
/// segments carry their length, entropy-coded data after a start-of-scan runs to the next
/// marker that is neither a stuffed `FF 00` nor a restart marker. False when the bytes run out
/// first.
fn jpeg_is_complete(bytes: &[u8]) -> bool {
    if !bytes.starts_with(&[0xFF, 0xD8]) {
        return false;
    }
    let mut i = 2;
    loop {
        // Markers may be preceded by fill bytes 0xFF.
        while i < bytes.len() && bytes[i] == 0xFF && bytes.get(i + 1) == Some(&0xFF) {
            i += 1;
        }
        let (Some(&0xFF), Some(&marker)) = (bytes.get(i), bytes.get(i + 1)) else {
            return false;
        };
        i += 2;
        match marker {
            0xD9 => return true,
            0x01 | 0xD0..=0xD7 => continue,
            _ => {}
        }
        let Some(len) = bytes
            .get(i..i + 2)
            .map(|b| usize::from(u16::from_be_bytes([b[0], b[1]])))
        else {
            return false;
        };
        if len < 2 {
            return false;
        }
        i += len;
        if i > bytes.len() {
            return false;
        }
        if marker == 0xDA {
            // Entropy-coded data up to the next real marker.
            loop {
                match (bytes.get(i), bytes.get(i + 1)) {
                    (Some(&0xFF), Some(&next)) if next == 0x00 || (0xD0..=0xD7).contains(&next) => {
                        i += 2
                    }
                    (Some(&0xFF), Some(_)) => break,
                    (Some(_), _) => i += 1,
                    (None, _) => return false,
                }
            }
        }
    }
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
    // Bodies are buffered whole: only a few at a time, so that memory is bounded by the limits
    // and not by how many clients upload at once.
    let _receiving = state
        .slots
        .uploads
        .clone()
        .acquire_owned()
        .await
        .map_err(AppError::internal)?;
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
    check_signature(&bytes, format)?;
    let sha256 = hex(&Sha256::digest(&bytes));
    // The same bytes stored before were checked then: answer without decoding them again.
    if let Some(stored) = state.db.image_by_sha256(sha256.clone()).await? {
        return Ok(image_response(StatusCode::OK, &stored));
    }
    let (width, height) = check_header(&bytes, format, &state.limits)?;
    // A full decode holds the whole raster; only a few run at once.
    let _slot = state
        .slots
        .decodes
        .clone()
        .acquire_owned()
        .await
        .map_err(AppError::internal)?;
    let limits = state.limits.clone();
    let image = tokio::task::spawn_blocking(move || -> AppResult<NewImage> {
        check_pixels(&bytes, format, &limits)?;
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
    Ok(image_response(status, &stored))
}

fn image_response(status: StatusCode, stored: &Image) -> Response {
    let mut response = (status, Json(stored)).into_response();
    if let Ok(location) = HeaderValue::from_str(&format!("/api/images/{}", stored.id)) {
        response.headers_mut().insert(header::LOCATION, location);
    }
    response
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
async fn get_image(State(state): State<AppState>, Path(id): Path<ImageId>) -> AppResult<Response> {
    let image = state
        .db
        .image_bytes(id.clone())
        .await?
        .ok_or(AppError::NotFound {
            what: "image",
            id: id.into(),
        })?;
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

/// Fuzzing of the image checks with bounded proptest cases (`PROPTEST_CASES` raises them):
/// arbitrary bytes and damaged copies of real files are accepted whole or refused, never a panic,
/// and no strict prefix of a JPEG passes for a whole one.
#[cfg(test)]
mod fuzz {
    use super::*;
    use proptest::prelude::*;

    fn config() -> ProptestConfig {
        ProptestConfig {
            cases: std::env::var("PROPTEST_CASES")
                .ok()
                .and_then(|v| v.parse().ok())
                .unwrap_or(300),
            ..ProptestConfig::default()
        }
    }

    fn limits() -> Limits {
        Limits {
            max_image_bytes: 1 << 20,
            max_image_side: 4096,
            max_image_pixels: 1 << 20,
            max_job_pixels: 1 << 22,
            max_json_bytes: 1 << 20,
            max_export_bytes: 1 << 20,
            max_attempts: 1,
        }
    }

    fn encoded(format: ImageFormat) -> Vec<u8> {
        let img =
            image::RgbImage::from_fn(37, 23, |x, y| image::Rgb([x as u8 * 7, y as u8 * 11, 99]));
        let mut out = Cursor::new(Vec::new());
        let _ = img.write_to(&mut out, format);
        out.into_inner()
    }

    /// Every check an upload goes through, in order.
    fn check(bytes: &[u8], format: ImageFormat) -> AppResult<(u32, u32)> {
        check_signature(bytes, format)?;
        let size = check_header(bytes, format, &limits())?;
        check_pixels(bytes, format, &limits())?;
        Ok(size)
    }

    proptest! {
        #![proptest_config(config())]

        #[test]
        fn arbitrary_bytes_are_refused_without_a_panic(bytes in proptest::collection::vec(any::<u8>(), 0..2000)) {
            for format in [ImageFormat::Png, ImageFormat::Jpeg] {
                let _ = check(&bytes, format);
                let _ = jpeg_is_complete(&bytes);
            }
        }

        #[test]
        fn damaged_files_are_accepted_whole_or_refused(
            png in any::<bool>(),
            flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..8),
            cut in any::<prop::sample::Index>(),
            truncate in any::<bool>(),
        ) {
            let format = if png { ImageFormat::Png } else { ImageFormat::Jpeg };
            let mut bytes = encoded(format);
            for (at, value) in flips {
                let i = at.index(bytes.len());
                bytes[i] = value;
            }
            if truncate {
                bytes.truncate(cut.index(bytes.len()));
            }
            if let Ok((w, h)) = check(&bytes, format) {
                prop_assert!(w >= 1 && h >= 1 && u64::from(w) * u64::from(h) <= limits().max_image_pixels);
            }
        }

        #[test]
        fn no_strict_prefix_of_a_jpeg_is_whole(cut in any::<prop::sample::Index>()) {
            let bytes = encoded(ImageFormat::Jpeg);
            prop_assert!(jpeg_is_complete(&bytes));
            let cut = cut.index(bytes.len());
            prop_assert!(!jpeg_is_complete(&bytes[..cut]));
        }
    }
}
