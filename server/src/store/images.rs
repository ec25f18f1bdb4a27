//! Stored images: one row per distinct content (SHA-256), with the size the checks use.

use rusqlite::{Connection, OptionalExtension, params};

use super::page::newest_first;
use super::{Db, NOW};
use crate::error::{AppError, AppResult};
use crate::ids::ImageId;
use crate::model::Image;

// ---- images ------------------------------------------------------------------------------------

pub struct NewImage {
    pub sha256: String,
    pub content_type: &'static str,
    pub width: u32,
    pub height: u32,
    pub bytes: Vec<u8>,
}

const IMAGE_COLS: &str = "id, width, height, sha256, content_type, size_bytes, created_at";

fn image_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<Image> {
    Ok(Image {
        id: r.get(0)?,
        width: r.get(1)?,
        height: r.get(2)?,
        sha256: r.get(3)?,
        content_type: r.get(4)?,
        size_bytes: r.get::<_, i64>(5)? as u64,
        created_at: r.get(6)?,
    })
}

/// Image bytes for the pipeline.
pub struct ImageBytes {
    pub content_type: String,
    pub sha256: String,
    pub width: u32,
    pub height: u32,
    pub bytes: Vec<u8>,
}

impl Db {
    /// Stores an image unless the same bytes are already stored; returns it and whether it is new.
    pub async fn put_image(&self, image: NewImage) -> AppResult<(Image, bool)> {
        self.write(move |tx| {
            let existing = tx
                .query_row(
                    &format!("SELECT {IMAGE_COLS} FROM images WHERE sha256 = ?1"),
                    params![image.sha256],
                    image_row,
                )
                .optional()?;
            if let Some(found) = existing {
                return Ok((found, false));
            }
            let id = ImageId::generate();
            let stored = tx.query_row(
                &format!(
                    "INSERT INTO images (id, sha256, content_type, width, height, size_bytes, bytes, created_at)
                     VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, {NOW}) RETURNING {IMAGE_COLS}"
                ),
                params![
                    id,
                    image.sha256,
                    image.content_type,
                    image.width,
                    image.height,
                    image.bytes.len() as i64,
                    image.bytes
                ],
                image_row,
            )?;
            Ok((stored, true))
        })
        .await
    }

    pub async fn image_by_sha256(&self, sha256: String) -> AppResult<Option<Image>> {
        self.call(move |c| {
            Ok(c.query_row(
                &format!("SELECT {IMAGE_COLS} FROM images WHERE sha256 = ?1"),
                params![sha256],
                image_row,
            )
            .optional()?)
        })
        .await
    }

    pub async fn image_bytes(&self, id: ImageId) -> AppResult<Option<ImageBytes>> {
        self.call(move |c| {
            Ok(c.query_row(
                "SELECT content_type, sha256, width, height, bytes FROM images WHERE id = ?1",
                params![id],
                |r| {
                    Ok(ImageBytes {
                        content_type: r.get(0)?,
                        sha256: r.get(1)?,
                        width: r.get(2)?,
                        height: r.get(3)?,
                        bytes: r.get(4)?,
                    })
                },
            )
            .optional()?)
        })
        .await
    }

    pub async fn get_image(&self, id: ImageId) -> AppResult<Option<Image>> {
        self.call(move |c| {
            Ok(c.query_row(
                &format!("SELECT {IMAGE_COLS} FROM images WHERE id = ?1"),
                params![id],
                image_row,
            )
            .optional()?)
        })
        .await
    }

    pub async fn list_images(
        &self,
        limit: u32,
        before: Option<i64>,
    ) -> AppResult<(Vec<Image>, Option<String>)> {
        self.call(move |c| {
            let columns = format!("seq, {IMAGE_COLS}");
            let read = |r: &rusqlite::Row<'_>| Ok((r.get(0)?, image_row_offset(r)?));
            newest_first(c, &columns, "images", limit, before, read, Ok)
        })
        .await
    }
}

fn image_row_offset(r: &rusqlite::Row<'_>) -> rusqlite::Result<Image> {
    Ok(Image {
        id: r.get(1)?,
        width: r.get(2)?,
        height: r.get(3)?,
        sha256: r.get(4)?,
        content_type: r.get(5)?,
        size_bytes: r.get::<_, i64>(6)? as u64,
        created_at: r.get(7)?,
    })
}

/// The size of an image, for validating what is drawn or calibrated on it.
pub(super) fn image_size(tx: &Connection, image_id: &str, field: &str) -> AppResult<(u32, u32)> {
    tx.query_row(
        "SELECT width, height FROM images WHERE id = ?1",
        params![image_id],
        |r| Ok((r.get(0)?, r.get(1)?)),
    )
    .optional()?
    .ok_or_else(|| {
        AppError::validation(
            field,
            format!("no image with id {image_id:?}; upload it with POST /api/images first"),
        )
    })
}
