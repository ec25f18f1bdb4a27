//! What every handler can reach: the store and the limits it enforces.

use std::sync::Arc;

use tokio::sync::watch;

use crate::store::Db;

#[derive(Debug, Clone)]
pub struct Limits {
    pub max_image_bytes: usize,
    pub max_image_side: u32,
    /// Largest image, width × height: checked from the header, before any decoding.
    pub max_image_pixels: u64,
    /// Pixels one job may decode, summed over its instruction images and views.
    pub max_job_pixels: u64,
    pub max_json_bytes: usize,
    /// Largest export file.
    pub max_export_bytes: u64,
    pub max_attempts: u32,
}

/// Work that holds a lot of memory while it runs waits for one of a few slots, so concurrent
/// requests cannot add up to more than the README's stated peak.
#[derive(Debug, Clone)]
pub struct Slots {
    /// Image uploads being received (each buffers up to `max_image_bytes`).
    pub uploads: Arc<tokio::sync::Semaphore>,
    /// Full decodes of uploaded images (each holds up to `max_image_pixels` × 8 bytes).
    pub decodes: Arc<tokio::sync::Semaphore>,
    /// `npz` exports being written.
    pub exports: Arc<tokio::sync::Semaphore>,
}

#[derive(Clone)]
pub struct AppState {
    pub db: Db,
    pub limits: Arc<Limits>,
    pub slots: Slots,
    /// Flips to true when the server starts shutting down, so long-lived event streams end and
    /// let the graceful shutdown finish.
    pub shutdown: watch::Receiver<bool>,
    /// The API token, when the server has one (for what `/api/health` may show).
    pub api_token: Option<crate::config::Secret>,
    /// Which backends plan jobs, for `/api/health`.
    pub backends: Arc<serde_json::Value>,
}
