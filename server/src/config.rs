//! `crossinstruct serve` settings: every flag also reads a `CROSSINSTRUCT_*` environment
//! variable (the README's Configuration table lists them).

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use clap::Args;

/// A secret from the command line or environment: `Debug` never shows it, so it cannot reach
/// the logs by accident.
#[derive(Clone)]
pub struct Secret(String);

impl Secret {
    pub fn expose(&self) -> &str {
        &self.0
    }
}

impl std::fmt::Debug for Secret {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Secret(***)")
    }
}

impl std::str::FromStr for Secret {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s.trim().is_empty() {
            return Err("the API token must not be empty".into());
        }
        Ok(Secret(s.to_string()))
    }
}

fn default_static_dir() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../static"))
}

#[derive(Debug, Clone, Args)]
pub struct ServeArgs {
    /// Address to listen on. Port 0 picks a free port (printed on start).
    #[arg(long, env = "CROSSINSTRUCT_ADDR", default_value = "127.0.0.1:8080")]
    pub addr: SocketAddr,
    /// Where the SQLite database lives (created if missing).
    #[arg(long, env = "CROSSINSTRUCT_DATA_DIR", default_value = "./data")]
    pub data_dir: PathBuf,
    /// Background planning workers.
    #[arg(long, env = "CROSSINSTRUCT_WORKERS", default_value_t = 2)]
    pub workers: usize,
    /// When set, every /api request except /api/health needs `Authorization: Bearer <token>`.
    #[arg(long, env = "CROSSINSTRUCT_API_TOKEN", hide_env_values = true)]
    pub api_token: Option<Secret>,
    /// Largest image upload, bytes.
    #[arg(long, env = "CROSSINSTRUCT_MAX_IMAGE_BYTES", default_value_t = 20 * 1024 * 1024)]
    pub max_image_bytes: usize,
    /// Largest image width or height, pixels.
    #[arg(long, env = "CROSSINSTRUCT_MAX_IMAGE_SIDE", default_value_t = 8192)]
    pub max_image_side: u32,
    /// Largest image in pixels (width × height; 4K UHD fits), checked from its header before
    /// decoding.
    #[arg(
        long,
        env = "CROSSINSTRUCT_MAX_IMAGE_PIXELS",
        default_value_t = 8_388_608
    )]
    pub max_image_pixels: u64,
    /// Pixels one planning job may decode, summed over its instruction images and views (a job
    /// holds about 57 bytes per pixel while it plans).
    #[arg(
        long,
        env = "CROSSINSTRUCT_MAX_JOB_PIXELS",
        default_value_t = 16_777_216
    )]
    pub max_job_pixels: u64,
    /// Image uploads received at once (each buffers up to the image byte limit); more wait.
    #[arg(
        long,
        env = "CROSSINSTRUCT_MAX_CONCURRENT_UPLOADS",
        default_value_t = 4
    )]
    pub max_concurrent_uploads: usize,
    /// Image uploads decoded at once (a decode holds up to 8 bytes per pixel); more wait.
    #[arg(
        long,
        env = "CROSSINSTRUCT_MAX_CONCURRENT_DECODES",
        default_value_t = 2
    )]
    pub max_concurrent_decodes: usize,
    /// `npz` exports written at once; more are refused with 503 and `Retry-After`.
    #[arg(
        long,
        env = "CROSSINSTRUCT_MAX_CONCURRENT_EXPORTS",
        default_value_t = 2
    )]
    pub max_concurrent_exports: usize,
    /// Largest export file, bytes.
    #[arg(long, env = "CROSSINSTRUCT_MAX_EXPORT_BYTES", default_value_t = 256 * 1024 * 1024)]
    pub max_export_bytes: u64,
    /// Largest JSON request body, bytes.
    #[arg(long, env = "CROSSINSTRUCT_MAX_JSON_BYTES", default_value_t = 2 * 1024 * 1024)]
    pub max_json_bytes: usize,
    /// Attempts a job gets when its failures are temporary (a backend timed out).
    #[arg(long, env = "CROSSINSTRUCT_MAX_ATTEMPTS", default_value_t = 3)]
    pub max_attempts: u32,
    /// How long a worker's claim on a job lasts without a heartbeat, seconds.
    #[arg(long, env = "CROSSINSTRUCT_LEASE_SECS", default_value_t = 30)]
    pub lease_secs: u64,
    /// Per-request time limit, seconds (event streams are exempt once they have started).
    #[arg(long, env = "CROSSINSTRUCT_REQUEST_TIMEOUT_SECS", default_value_t = 30)]
    pub request_timeout_secs: u64,
    /// Requests handled at once; more wait.
    #[arg(
        long,
        env = "CROSSINSTRUCT_MAX_CONCURRENT_REQUESTS",
        default_value_t = 256
    )]
    pub max_concurrent_requests: usize,
    /// Open connections at most; past it new ones are closed at once.
    #[arg(long, env = "CROSSINSTRUCT_MAX_CONNECTIONS", default_value_t = 1024)]
    pub max_connections: usize,
    /// A request head (or the next one on a kept-alive connection) must arrive within this many
    /// seconds, or the connection is closed.
    #[arg(
        long,
        env = "CROSSINSTRUCT_HEADER_READ_TIMEOUT_SECS",
        default_value_t = 20
    )]
    pub header_read_timeout_secs: u64,
    /// A connection on which no byte moves either way for this many seconds is closed (event
    /// streams send a keep-alive every 15 s).
    #[arg(long, env = "CROSSINSTRUCT_IDLE_TIMEOUT_SECS", default_value_t = 60)]
    pub idle_timeout_secs: u64,
    /// The web UI's files.
    #[arg(long, env = "CROSSINSTRUCT_STATIC_DIR", default_value_os_t = default_static_dir())]
    pub static_dir: PathBuf,
    /// Origins allowed to call the API from a browser (CORS). None by default.
    #[arg(
        long = "cors-origin",
        env = "CROSSINSTRUCT_CORS_ORIGINS",
        value_delimiter = ','
    )]
    pub cors_origins: Vec<String>,
    /// Host names the server answers to besides IP addresses, `localhost` and `*.localhost`
    /// (a guard against DNS rebinding); `*` allows any.
    #[arg(
        long = "allowed-host",
        env = "CROSSINSTRUCT_ALLOWED_HOSTS",
        value_delimiter = ','
    )]
    pub allowed_hosts: Vec<String>,
    /// Do not load the demo tasks' instructions and scenes into an empty data directory.
    #[arg(long, env = "CROSSINSTRUCT_NO_DEMO")]
    pub no_demo: bool,
    /// Refinements run one at a time; 0 leaves them queued.
    #[arg(long, env = "CROSSINSTRUCT_REFINE_RUNNERS", default_value_t = 1, value_parser = clap::value_parser!(u8).range(0..=1))]
    pub refine_runners: u8,
    /// A program speaking the simulator protocol (`sim/PROTOCOL.md`), with its arguments split
    /// at spaces, instead of Meta-World in the managed environment.
    #[arg(long, env = "CROSSINSTRUCT_SIM_SIDECAR")]
    pub sim_sidecar: Option<String>,
    /// Bound on every simulator call, seconds (default: 120 to start or reset, 10 per step).
    #[arg(long, env = "CROSSINSTRUCT_SIM_TIMEOUT_SECS")]
    pub sim_timeout_secs: Option<u64>,
}

impl ServeArgs {
    pub fn lease(&self) -> Duration {
        Duration::from_secs(self.lease_secs.max(1))
    }

    /// The simulator refinements talk to, and the bounds on its calls.
    pub fn simulator(
        &self,
    ) -> (
        crate::refinement::SidecarSource,
        crossinstruct_refine::sidecar::Limits,
    ) {
        use crossinstruct_refine::sidecar::{Limits, SidecarCommand};
        let words: Vec<&str> = self
            .sim_sidecar
            .as_deref()
            .map(|c| c.split_whitespace().collect())
            .unwrap_or_default();
        let source = match words.split_first() {
            Some((program, args)) => crate::refinement::SidecarSource::Command(
                args.iter()
                    .fold(SidecarCommand::new(program), |c, a| c.arg(a)),
            ),
            None => crate::refinement::SidecarSource::MetaWorld {
                venv_dir: crossinstruct_refine::venv::default_dir(),
            },
        };
        let mut limits = Limits::default();
        if let Some(secs) = self.sim_timeout_secs {
            let bound = Duration::from_secs(secs.max(1));
            (limits.start, limits.reset, limits.step) = (bound, bound, bound);
        }
        (source, limits)
    }
}
