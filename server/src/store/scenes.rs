//! Scenes: two or more calibrated views (and an optional workspace), checked as a whole.

use rusqlite::{Connection, OptionalExtension, params};

use super::images::image_size;
use super::instructions::ensure_unused;
use super::page::newest_first;
use super::{Db, NOW};
use crate::error::{AppError, AppResult};
use crate::ids::SceneId;
use crate::model::{Scene, SceneBody, ViewBody};
use crossinstruct_core::domain::Workspace;

// ---- scenes ------------------------------------------------------------------------------------

const SCENE_COLS: &str = "seq, id, name, views, workspace, created_at";

type SceneRow = (i64, SceneId, String, String, Option<String>, String);

fn scene_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<SceneRow> {
    Ok((
        r.get(0)?,
        r.get(1)?,
        r.get(2)?,
        r.get(3)?,
        r.get(4)?,
        r.get(5)?,
    ))
}

fn scene_from(row: SceneRow) -> AppResult<(i64, Scene)> {
    let (seq, id, name, views, workspace, created_at) = row;
    let views: Vec<ViewBody> = serde_json::from_str(&views)?;
    let workspace: Option<Workspace> = match workspace {
        Some(w) => Some(serde_json::from_str(&w)?),
        None => None,
    };
    Ok((
        seq,
        Scene {
            id,
            name,
            views,
            workspace,
            created_at,
        },
    ))
}

/// The scene `id`, if there is one (the API's reads and a job's snapshot both ask here).
pub(super) fn find_scene(c: &Connection, id: &SceneId) -> AppResult<Option<Scene>> {
    c.query_row(
        &format!("SELECT {SCENE_COLS} FROM scenes WHERE id = ?1"),
        params![id],
        scene_row,
    )
    .optional()?
    .map(|row| Ok(scene_from(row)?.1))
    .transpose()
}

pub const MAX_VIEWS: usize = 16;

fn validate_scene(tx: &Connection, body: &SceneBody) -> AppResult<()> {
    if body.name.trim().is_empty() {
        return Err(AppError::validation("name", "name must not be empty"));
    }
    if body.name.chars().count() > 200 {
        return Err(AppError::validation(
            "name",
            "name is longer than 200 characters",
        ));
    }
    if body.views.len() < 2 {
        return Err(AppError::validation(
            "views",
            format!(
                "a scene needs at least 2 calibrated views, got {}",
                body.views.len()
            ),
        ));
    }
    if body.views.len() > MAX_VIEWS {
        return Err(AppError::validation(
            "views",
            format!("at most {MAX_VIEWS} views allowed"),
        ));
    }
    let mut cameras = Vec::with_capacity(body.views.len());
    for (i, view) in body.views.iter().enumerate() {
        let size = image_size(tx, &view.image_id, &format!("views[{i}].image_id"))?;
        cameras.push(crossinstruct_core::domain::validate_view_camera(
            i,
            &view.camera,
            Some(size),
        )?);
    }
    if let Some(w) = &body.workspace {
        w.validate()?;
    }
    crossinstruct_core::domain::validate_scene_views(&cameras, body.workspace.as_ref())?;
    Ok(())
}

impl Db {
    pub async fn create_scene(&self, body: SceneBody) -> AppResult<Scene> {
        self.write(move |tx| {
            validate_scene(tx, &body)?;
            let id = SceneId::generate();
            let workspace = body
                .workspace
                .as_ref()
                .map(serde_json::to_string)
                .transpose()?;
            let row = tx.query_row(
                &format!(
                    "INSERT INTO scenes (id, name, views, workspace, created_at)
                     VALUES (?1, ?2, ?3, ?4, {NOW}) RETURNING {SCENE_COLS}"
                ),
                params![
                    id,
                    body.name,
                    serde_json::to_string(&body.views)?,
                    workspace
                ],
                scene_row,
            )?;
            for (i, v) in body.views.iter().enumerate() {
                tx.execute(
                    "INSERT INTO scene_images (scene_id, position, image_id) VALUES (?1, ?2, ?3)",
                    params![id, i as i64, v.image_id],
                )?;
            }
            Ok(scene_from(row)?.1)
        })
        .await
    }

    pub async fn get_scene(&self, id: SceneId) -> AppResult<Scene> {
        self.call(move |c| {
            find_scene(c, &id)?.ok_or(AppError::NotFound {
                what: "scene",
                id: id.into(),
            })
        })
        .await
    }

    pub async fn list_scenes(
        &self,
        limit: u32,
        before: Option<i64>,
    ) -> AppResult<(Vec<Scene>, Option<String>)> {
        self.call(move |c| {
            newest_first(
                c, SCENE_COLS, "scenes", limit, before, scene_row, scene_from,
            )
        })
        .await
    }

    pub async fn delete_scene(&self, id: SceneId) -> AppResult<()> {
        self.write(move |tx| {
            ensure_unused(
                tx,
                "SELECT id FROM jobs WHERE scene_id = ?1 AND status IN (?2, ?3) LIMIT 1",
                &id,
                "scene",
            )?;
            let n = tx.execute("DELETE FROM scenes WHERE id = ?1", params![id])?;
            if n == 0 {
                return Err(AppError::NotFound {
                    what: "scene",
                    id: id.into(),
                });
            }
            Ok(())
        })
        .await
    }
}
