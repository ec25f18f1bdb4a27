//! `GET /api/jobs/{id}/export`: a revision in robot-ready and learning-ready formats. Robot
//! formats need an approved revision; an `npz` dataset streams as it is sampled.

use axum::body::Body;
use axum::extract::{Path, State};
use axum::http::{HeaderValue, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use utoipa::IntoParams;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::error::{AppError, AppResult, Problem};
use crate::export::{Encoding, ExportOptions, Format, RosMessage, export};
use crate::extract::ApiQuery;
use crate::ids::JobId;
use crate::review_policy;
use crate::state::AppState;

#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
struct ExportParams {
    /// `json`, `csv`, `ros2`, `rlbench` or `npz`.
    format: String,
    /// The revision to export; the latest when omitted.
    revision: Option<u32>,
    /// Export `csv`, `ros2` or `rlbench` of a revision that is not approved (default false).
    allow_unapproved: Option<bool>,
    /// ros2: `json` (default) or `yaml`.
    #[param(value_type = Option<String>)]
    encoding: Option<Encoding>,
    /// ros2: `both` (default), `path` or `multi_dof`.
    #[param(value_type = Option<String>)]
    message: Option<RosMessage>,
    /// ros2: end-effector speed for `time_from_start`, m/s (default 0.1).
    speed: Option<f64>,
    /// ros2: rotation speed for `time_from_start`, rad/s (default 0.5).
    angular_speed: Option<f64>,
    /// ros2: `header.frame_id` (default `world`).
    frame_id: Option<String>,
    /// npz: trajectories to sample (default 100).
    samples: Option<usize>,
    /// npz: sampler seed (default 0).
    seed: Option<u64>,
    /// npz: temporally correlated noise (smooth samples) instead of independent per step (default false).
    correlated: Option<bool>,
    /// npz: length scale of correlated noise, in steps (default 5).
    length_scale: Option<f64>,
}

#[utoipa::path(get, path = "/api/jobs/{id}/export", tag = "reviews",
    params(("id" = String, Path), ExportParams),
    responses(
        (status = 200, description = "the file, as `Content-Disposition: attachment`: `json` a PlanExport; `csv` text; `ros2` JSON or YAML; `rlbench` a JSON array; `npz` a NumPy archive",
            content(
                (crate::model::PlanExportSchema = "application/json"),
                (String = "text/csv"),
                (String = "application/yaml"),
                (Vec<u8> = "application/octet-stream"),
            )),
        (status = 400, body = Problem, content_type = "application/problem+json"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "a robot-facing format of a revision that is not approved (pass allow_unapproved=true to override), or a job without a plan", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "an option out of range, or an npz larger than the server's export limit", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "as many npz exports as the server writes at once are running; retry after `Retry-After` seconds", body = Problem, content_type = "application/problem+json"),
    ))]
async fn export_plan(
    State(state): State<AppState>,
    Path(id): Path<JobId>,
    ApiQuery(params): ApiQuery<ExportParams>,
) -> AppResult<Response> {
    let format = Format::parse(&params.format).ok_or_else(|| {
        AppError::validation(
            "format",
            format!(
                "unknown format {:?}; one of json, csv, ros2, rlbench, npz",
                params.format
            ),
        )
    })?;
    let defaults = ExportOptions::default();
    let options = ExportOptions {
        encoding: params.encoding.unwrap_or(defaults.encoding),
        message: params.message.unwrap_or(defaults.message),
        speed: params.speed.unwrap_or(defaults.speed),
        angular_speed: params.angular_speed.unwrap_or(defaults.angular_speed),
        frame_id: params.frame_id.unwrap_or(defaults.frame_id),
        samples: params.samples.unwrap_or(defaults.samples),
        seed: params.seed.unwrap_or(defaults.seed),
        correlated: params.correlated.unwrap_or(defaults.correlated),
        length_scale: params.length_scale.unwrap_or(defaults.length_scale),
    };
    let source = state.db.export_source(id.clone(), params.revision).await?;
    let revision = source.provenance.revision;
    review_policy::may_export(
        &id,
        revision,
        source.status,
        format,
        params.allow_unapproved.unwrap_or(false),
    )?;
    if format == Format::Npz {
        return stream_npz(&state, &id, revision, source.plan, options);
    }
    // Sampling thousands of trajectories is CPU work: keep it off the async workers.
    let exported = tokio::task::spawn_blocking(move || {
        export(&source.plan, &source.provenance, format, &options)
    })
    .await
    .map_err(|e| AppError::internal(format!("export task failed: {e}")))?
    .map_err(|e| AppError::validation(e.field, e.detail))?;
    let disposition = format!(
        "attachment; filename=\"{id}-r{revision}.{}\"",
        exported.extension
    );
    let mut response = exported.bytes.into_response();
    let headers = response.headers_mut();
    headers.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static(exported.content_type),
    );
    if let Ok(v) = HeaderValue::from_str(&disposition) {
        headers.insert(header::CONTENT_DISPOSITION, v);
    }
    Ok(response)
}

/// Sends an `npz` as it is written: a blocking thread samples and writes it into a bounded
/// channel that the response body drains, so a large dataset costs its sampled positions in
/// memory, not the file. Only a few are written at once; more are told to retry.
fn stream_npz(
    state: &AppState,
    id: &str,
    revision: u32,
    plan: crossinstruct_core::plan::Plan,
    options: ExportOptions,
) -> AppResult<Response> {
    let max_bytes = state.limits.max_export_bytes;
    crate::export::check_npz(&plan, &options, max_bytes)
        .map_err(|e| AppError::validation(e.field, e.detail))?;
    let permit = state.slots.exports.clone().try_acquire_owned().map_err(|_| {
        AppError::Busy(
            "as many npz exports as this server writes at once are being written; try again in a moment"
                .into(),
        )
    })?;
    let (tx, rx) = tokio::sync::mpsc::channel::<std::io::Result<axum::body::Bytes>>(4);
    let id_for_log = id.to_string();
    tokio::task::spawn_blocking(move || {
        let _permit = permit;
        let writer = ChannelWriter {
            tx: tx.clone(),
            buffer: Vec::with_capacity(ChannelWriter::CHUNK),
        };
        match crate::export::write_npz(writer, &plan, &options) {
            Ok(mut writer) => {
                let _ = std::io::Write::flush(&mut writer);
            }
            Err(e) => {
                // The client went away (or the write failed): the stream ends short, which
                // the client sees as a truncated download.
                tracing::debug!(job = %id_for_log, error = %e, "npz export stopped");
                let _ = tx.blocking_send(Err(std::io::Error::other(e.detail)));
            }
        }
    });
    let mut response =
        Body::from_stream(tokio_stream::wrappers::ReceiverStream::new(rx)).into_response();
    let headers = response.headers_mut();
    headers.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/octet-stream"),
    );
    if let Ok(v) = HeaderValue::from_str(&format!("attachment; filename=\"{id}-r{revision}.npz\""))
    {
        headers.insert(header::CONTENT_DISPOSITION, v);
    }
    Ok(response)
}

/// A `Write` that hands its bytes to an async body in chunks.
struct ChannelWriter {
    tx: tokio::sync::mpsc::Sender<std::io::Result<axum::body::Bytes>>,
    buffer: Vec<u8>,
}

impl ChannelWriter {
    const CHUNK: usize = 256 * 1024;

    fn send(&mut self) -> std::io::Result<()> {
        if self.buffer.is_empty() {
            return Ok(());
        }
        let chunk = std::mem::replace(&mut self.buffer, Vec::with_capacity(Self::CHUNK));
        self.tx
            .blocking_send(Ok(axum::body::Bytes::from(chunk)))
            .map_err(|_| {
                std::io::Error::new(std::io::ErrorKind::BrokenPipe, "the client went away")
            })
    }
}

impl std::io::Write for ChannelWriter {
    fn write(&mut self, data: &[u8]) -> std::io::Result<usize> {
        self.buffer.extend_from_slice(data);
        if self.buffer.len() >= Self::CHUNK {
            self.send()?;
        }
        Ok(data.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.send()
    }
}

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new().routes(routes!(export_plan))
}
