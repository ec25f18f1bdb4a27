//! Builds the application from its settings — data directory lock, database, workers, router
//! with its protective layers — and runs it until SIGINT or SIGTERM. [`Application::build`] binds
//! the port (0 picks one) so callers can learn it before serving.

use std::fs::File;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use axum::Router;
use axum::extract::DefaultBodyLimit;
use axum::http::{HeaderValue, Method, StatusCode, header};
use axum::response::{Html, IntoResponse};
use axum::routing::{any, get};
use tokio::net::TcpListener;
use tokio::sync::{Semaphore, watch};
use tower_http::cors::{AllowOrigin, CorsLayer};
use tower_http::limit::RequestBodyLimitLayer;
use tower_http::services::ServeDir;
use tower_http::timeout::TimeoutLayer;
use tower_http::trace::TraceLayer;

use crate::config::ServeArgs;
use crate::error::AppError;
use crate::refinement::{RefinementRunner, RunnerSettings};
use crate::security;
use crate::state::{AppState, Limits, Slots};
use crate::store::Db;
use crate::worker::{WorkerPool, WorkerSettings};

pub struct Application {
    listener: TcpListener,
    connections: crate::serve::ConnectionLimits,
    router: Router,
    db: Db,
    pipeline: Arc<crossinstruct_pipeline::Pipeline>,
    settings: WorkerSettings,
    refiner: RunnerSettings,
    shutdown: watch::Sender<bool>,
    /// Held for the life of the process: one server per data directory.
    _lock: File,
}

const NOT_BUILT: &str = "<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\">\
<title>CrossInstruct</title></head><body><h1>CrossInstruct</h1>\
<p>The web UI is not built yet (no <code>static/index.html</code>). The REST API is running: \
see <a href=\"/api/openapi.json\">/api/openapi.json</a> and <a href=\"/api/health\">/api/health</a>.</p>\
</body></html>";

fn lock_data_dir(dir: &Path) -> anyhow::Result<File> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("creating the data directory {}", dir.display()))?;
    let path = dir.join("crossinstruct.lock");
    let file = File::options()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .with_context(|| format!("opening {}", path.display()))?;
    file.try_lock().map_err(|_| {
        anyhow::anyhow!(
            "another crossinstruct server is using the data directory {}",
            dir.display()
        )
    })?;
    Ok(file)
}

async fn api_not_found(uri: axum::http::Uri) -> AppError {
    AppError::NoRoute(uri.path().to_string())
}

impl Application {
    pub async fn build(args: ServeArgs) -> anyhow::Result<Application> {
        let lock = lock_data_dir(&args.data_dir)?;
        let db_path = args.data_dir.join("crossinstruct.db");
        let db = tokio::task::spawn_blocking(move || Db::open(&db_path, 4))
            .await
            .context("opening the database")??;
        // We hold the directory lock, so no other process can be running these jobs: their
        // leases are void and they go back in the queue.
        let requeued = db
            .requeue_expired(i64::MAX)
            .await
            .map_err(|e| anyhow::anyhow!("re-queueing interrupted jobs: {e}"))?;
        if !requeued.is_empty() {
            tracing::info!(jobs = requeued.len(), "queued interrupted jobs again");
        }
        let refinements = db
            .requeue_refinements()
            .await
            .map_err(|e| anyhow::anyhow!("re-queueing interrupted refinements: {e}"))?;
        if refinements > 0 {
            tracing::info!(refinements, "queued interrupted refinements again");
        }

        if !args.no_demo {
            let loaded = crate::demo::load_if_empty(&db).await?;
            if loaded > 0 {
                tracing::info!(tasks = loaded, "loaded demo instructions and scenes");
            }
        }

        let config = crossinstruct_pipeline::PipelineConfig::from_env()
            .map_err(|e| anyhow::anyhow!("pipeline configuration: {e}"))?;
        let backends = describe_backends(&config);
        let pipeline = crossinstruct_pipeline::Pipeline::new(config)
            .map_err(|e| anyhow::anyhow!("pipeline: {e}"))?;

        let (shutdown, shutdown_rx) = watch::channel(false);
        let state = AppState {
            db: db.clone(),
            limits: Arc::new(Limits {
                max_image_bytes: args.max_image_bytes,
                max_image_side: args.max_image_side,
                max_image_pixels: args.max_image_pixels.max(1),
                max_job_pixels: args.max_job_pixels.max(1),
                max_export_bytes: args.max_export_bytes.max(1),
                max_json_bytes: args.max_json_bytes,
                max_attempts: args.max_attempts.max(1),
            }),
            slots: Slots {
                uploads: Arc::new(Semaphore::new(args.max_concurrent_uploads.max(1))),
                decodes: Arc::new(Semaphore::new(args.max_concurrent_decodes.max(1))),
                exports: Arc::new(Semaphore::new(args.max_concurrent_exports.max(1))),
            },
            shutdown: shutdown_rx,
            api_token: args.api_token.clone(),
            backends: Arc::new(backends),
        };
        let router = router(&args, state);
        let instance = format!("srv-{}", uuid::Uuid::new_v4().simple());
        let listener = TcpListener::bind(args.addr)
            .await
            .with_context(|| format!("binding {}", args.addr))?;
        Ok(Application {
            listener,
            connections: crate::serve::ConnectionLimits {
                max_connections: args.max_connections.max(1),
                header_read_timeout: Duration::from_secs(args.header_read_timeout_secs.max(1)),
                // Longer than the event streams' keep-alive interval, which counts as activity.
                idle_timeout: Duration::from_secs(args.idle_timeout_secs.max(16)),
            },
            router,
            db,
            pipeline: Arc::new(pipeline),
            refiner: {
                let (sidecar, limits) = args.simulator();
                RunnerSettings {
                    runners: usize::from(args.refine_runners),
                    instance: instance.clone(),
                    sidecar,
                    limits,
                }
            },
            settings: WorkerSettings {
                workers: args.workers,
                lease: args.lease(),
                instance,
            },
            shutdown,
            _lock: lock,
        })
    }

    pub fn port(&self) -> u16 {
        self.listener.local_addr().map(|a| a.port()).unwrap_or(0)
    }

    pub async fn run_until_stopped(self) -> anyhow::Result<()> {
        let addr = self.listener.local_addr()?;
        let workers = WorkerPool::start(self.db.clone(), self.pipeline.clone(), self.settings)
            .context("starting the job workers")?;
        let refiner = RefinementRunner::start(self.db.clone(), self.pipeline.clone(), self.refiner)
            .context("starting the refinement runner")?;
        {
            use std::io::Write;
            let mut out = std::io::stdout().lock();
            writeln!(out, "listening on http://{addr}")?;
            out.flush()?;
        }
        tracing::info!(%addr, "serving");
        let shutdown = self.shutdown;
        crate::serve::serve(
            self.listener,
            self.router,
            self.connections,
            async move {
                stop_signal().await;
                tracing::info!("shutting down");
                let _ = shutdown.send(true);
            },
            Duration::from_secs(10),
        )
        .await
        .context("serving HTTP")?;
        workers.stop().await;
        refiner.stop().await;
        tracing::info!("stopped");
        Ok(())
    }
}

/// Names the configured backends for `/api/health`: kind and model only, never URLs or keys.
fn describe_backends(config: &crossinstruct_pipeline::PipelineConfig) -> serde_json::Value {
    use crossinstruct_pipeline::{PointerKind, ReasonerKind};
    let reasoner = match config.reasoner {
        ReasonerKind::Builtin => "builtin".to_string(),
        ReasonerKind::Openai => format!("openai:{}", config.reasoner_endpoint.model),
    };
    let pointer = match config.pointer {
        PointerKind::Builtin => "builtin".to_string(),
        PointerKind::Molmo => format!("molmo:{}", config.pointer_endpoint.model),
    };
    serde_json::json!({"reasoner": reasoner, "pointer": pointer})
}

async fn stop_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {}
        _ = term => {}
    }
}

fn router(args: &ServeArgs, state: AppState) -> Router {
    let (api, _openapi) = crate::routes::api();
    let mut app: Router<AppState> = api
        .route("/api", any(api_not_found))
        .route("/api/{*rest}", any(api_not_found));

    let index = args.static_dir.join("index.html");
    let app_routes = if index.is_file() {
        let root = std::fs::canonicalize(&args.static_dir).unwrap_or(args.static_dir.clone());
        let files = tower::ServiceBuilder::new()
            .layer(axum::middleware::from_fn_with_state(
                Arc::new(root),
                security::stay_in_static_dir,
            ))
            .service(ServeDir::new(&args.static_dir).append_index_html_on_directories(true));
        app = app.fallback_service(files);
        app
    } else {
        tracing::warn!(dir = %args.static_dir.display(), "no web UI found; serving a placeholder page");
        app.route("/", get(|| async { Html(NOT_BUILT) }))
            .fallback(|| async { StatusCode::NOT_FOUND.into_response() })
    };

    let body_cap = args.max_image_bytes.max(args.max_json_bytes) + 64 * 1024;
    let mut router = app_routes
        .layer(axum::middleware::from_fn_with_state(
            args.api_token.clone(),
            security::require_token,
        ))
        .layer(DefaultBodyLimit::max(args.max_json_bytes))
        .layer(RequestBodyLimitLayer::new(body_cap))
        .layer(tower::limit::GlobalConcurrencyLimitLayer::new(
            args.max_concurrent_requests.max(1),
        ))
        .layer(TimeoutLayer::with_status_code(
            StatusCode::REQUEST_TIMEOUT,
            Duration::from_secs(args.request_timeout_secs.max(1)),
        ))
        .with_state(state);
    if !args.cors_origins.is_empty() {
        let origins: Vec<HeaderValue> = args
            .cors_origins
            .iter()
            .filter_map(|o| HeaderValue::from_str(o).ok())
            .collect();
        router = router.layer(
            CorsLayer::new()
                .allow_origin(AllowOrigin::list(origins))
                .allow_methods([Method::GET, Method::POST, Method::PUT, Method::DELETE])
                .allow_headers([
                    header::CONTENT_TYPE,
                    header::AUTHORIZATION,
                    "idempotency-key".parse().unwrap_or(header::CONTENT_TYPE),
                    "last-event-id".parse().unwrap_or(header::CONTENT_TYPE),
                ]),
        );
    }
    let policy = Arc::new(security::OriginPolicy {
        allowed_hosts: args.allowed_hosts.clone(),
        cors_origins: args.cors_origins.clone(),
    });
    router
        .layer(axum::middleware::from_fn_with_state(
            policy,
            security::check_origin,
        ))
        .layer(axum::middleware::from_fn(security::headers))
        .layer(axum::middleware::from_fn(security::problems_everywhere))
        .layer(TraceLayer::new_for_http())
}
