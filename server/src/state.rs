//! What every handler can reach: the store and the limits it enforces.

use std::sync::Arc;

use tokio::sync::watch;

use crate::store::Db;

#[derive(Debug, Clone)]
pub struct Limits {
    pub max_image_bytes: usize,
    pub max_image_side: u32,
    pub max_json_bytes: usize,
    pub max_attempts: u32,
}

#[derive(Clone)]
pub struct AppState {
    pub db: Db,
    pub limits: Arc<Limits>,
    /// Flips to true when the server starts shutting down, so long-lived event streams end and
    /// let the graceful shutdown finish.
    pub shutdown: watch::Receiver<bool>,
    /// Which backends plan jobs, for `/api/health`.
    pub backends: Arc<serde_json::Value>,
}
