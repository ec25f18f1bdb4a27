//! `crossinstruct sim …`: scenes straight from the simulator, and plans executed in it, against a
//! running server's REST API.
//!
//! - `sim scene --task T --seed S` renders calibrated views of one Meta-World layout, uploads them
//!   and creates a scene (with the reachable box as its workspace), so an operator can plan on it
//!   in the UI. The scene is named `meta-world <task> seed <seed>`.
//! - `sim run --job J` executes job J's plan (its mean) in the layout its scene was made from and
//!   reports Meta-World's own success.

use std::path::PathBuf;

use anyhow::{Context, bail};
use crossinstruct_core::trajectory::Waypoint;
use crossinstruct_refine::controller::Target;
use crossinstruct_refine::episode::{self, EpisodeOptions};
use crossinstruct_refine::sidecar::{Limits, Sidecar, SidecarCommand};
use crossinstruct_refine::venv;
use serde_json::{Value, json};

use crate::model::{SceneBody, ViewBody};
use crate::refinement::{parse_scene_name, scene_name};

#[derive(Debug, clap::Args)]
pub struct SimArgs {
    #[command(subcommand)]
    pub command: SimCommand,
}

#[derive(Debug, clap::Subcommand)]
pub enum SimCommand {
    /// Render one layout of a Meta-World task and store it as a scene on the server.
    Scene(SimSceneArgs),
    /// Execute a job's plan in the simulator and report success.
    Run(SimRunArgs),
}

#[derive(Debug, clap::Args)]
pub struct ServerArgs {
    /// The CrossInstruct server.
    #[arg(
        long,
        env = "CROSSINSTRUCT_SERVER",
        default_value = "http://127.0.0.1:8080"
    )]
    pub server: String,
    /// The server's API token, when it has one.
    #[arg(long, env = "CROSSINSTRUCT_API_TOKEN", hide_env_values = true)]
    pub api_token: Option<String>,
}

#[derive(Debug, clap::Args)]
pub struct SimSceneArgs {
    /// A Meta-World v3 task, e.g. shelf-place-v3.
    #[arg(long)]
    pub task: String,
    /// The layout (seed s is train task s % 50 of MT1(task, seed = s / 50)).
    #[arg(long)]
    pub seed: u64,
    /// Cameras to render, comma-separated (MuJoCo's names).
    #[arg(long, value_delimiter = ',', default_value = "corner4,corner")]
    pub cameras: Vec<String>,
    /// Image width and height, pixels.
    #[arg(long, default_value_t = 480)]
    pub size: u32,
    #[command(flatten)]
    pub server: ServerArgs,
}

#[derive(Debug, clap::Args)]
pub struct SimRunArgs {
    /// The planning job whose plan to execute.
    #[arg(long)]
    pub job: String,
    /// The task, when the job's scene was not made by `sim scene`.
    #[arg(long, requires = "seed")]
    pub task: Option<String>,
    /// The layout, when the job's scene was not made by `sim scene`.
    #[arg(long, requires = "task")]
    pub seed: Option<u64>,
    /// Also write the result as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    #[command(flatten)]
    pub server: ServerArgs,
}

pub fn sim(args: SimArgs) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the HTTP client's runtime")?;
    match args.command {
        SimCommand::Scene(args) => runtime.block_on(scene(args)),
        SimCommand::Run(args) => runtime.block_on(run(args)),
    }
}

/// The managed Meta-World sidecar, its environment made first when missing (steps on stderr).
pub(crate) fn start_simulator() -> anyhow::Result<Sidecar> {
    let env = venv::ensure(&venv::default_dir(), |step| eprintln!("{step} …"))?;
    let (sidecar, _hello) = Sidecar::spawn(&SidecarCommand::meta_world(&env), Limits::default())?;
    Ok(sidecar)
}

async fn scene(args: SimSceneArgs) -> anyhow::Result<()> {
    let api = Api::new(&args.server)?;
    let mut sidecar = start_simulator()?;
    let reset = sidecar.reset(&args.task, args.seed, &args.cameras, args.size)?;
    sidecar.close()?;
    let mut views = Vec::new();
    for view in reset.views {
        let image_id = api.post_image(view.png).await?.into();
        views.push(ViewBody {
            image_id,
            camera: view.calibration,
        });
    }
    let body = SceneBody {
        name: scene_name(&args.task, args.seed),
        views,
        workspace: Some(reset.workspace),
    };
    let scene = api
        .post_json("/api/scenes", &serde_json::to_value(&body)?)
        .await?;
    let id = scene["id"]
        .as_str()
        .context("the server's scene has no id")?;
    println!("{id}");
    eprintln!(
        "stored scene {id} ({}, {} views); plan on it in the UI or with POST /api/jobs",
        scene_name(&args.task, args.seed),
        views_len(&scene)
    );
    Ok(())
}

fn views_len(scene: &Value) -> usize {
    scene["views"].as_array().map_or(0, Vec::len)
}

async fn run(args: SimRunArgs) -> anyhow::Result<()> {
    let api = Api::new(&args.server)?;
    let job = api.get(&format!("/api/jobs/{}", args.job)).await?;
    let (task, seed) = match (args.task, args.seed) {
        (Some(task), Some(seed)) => (task, seed),
        _ => {
            let scene_id = job["scene_id"]
                .as_str()
                .context("the job has no scene_id")?;
            let scene = api.get(&format!("/api/scenes/{scene_id}")).await?;
            let name = scene["name"].as_str().unwrap_or_default();
            parse_scene_name(name).with_context(|| {
                format!(
                    "scene {scene_id} (\"{name}\") was not made by `crossinstruct sim scene`; \
                     say which layout it shows with --task and --seed"
                )
            })?
        }
    };
    let plan = api.get(&format!("/api/jobs/{}/plan", args.job)).await?;
    let waypoints: Vec<Waypoint> = serde_json::from_value(plan["waypoints"].clone())
        .context("the job's plan has no readable waypoints")?;
    if waypoints.is_empty() {
        bail!("job {} has a plan without waypoints", args.job);
    }
    let mut sidecar = start_simulator()?;
    let outcome = episode::track(
        &mut sidecar,
        &task,
        seed,
        Target::from_plan(&waypoints),
        EpisodeOptions::default(),
    )?;
    sidecar.close()?;
    let result = json!({
        "job_id": args.job,
        "task": task,
        "seed": seed,
        "success": outcome.success,
        "success_step": outcome.success_step,
        "steps": outcome.steps,
        "waypoints": waypoints.len(),
    });
    match outcome.success_step {
        Some(step) => println!("{task} seed {seed}: success at step {step}"),
        None => println!("{task} seed {seed}: no success in {} steps", outcome.steps),
    }
    if let Some(path) = args.json {
        std::fs::write(&path, serde_json::to_vec_pretty(&result)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// A small client of the server's REST API; an error answer becomes a message with the problem's
/// detail.
struct Api {
    base: String,
    token: Option<String>,
    http: reqwest::Client,
}

impl Api {
    fn new(server: &ServerArgs) -> anyhow::Result<Api> {
        crossinstruct_pipeline::http::install_tls_provider();
        let http = reqwest::Client::builder()
            .timeout(std::time::Duration::from_secs(60))
            .build()
            .context("building the HTTP client")?;
        Ok(Api {
            base: server.server.trim_end_matches('/').to_string(),
            token: server.api_token.clone(),
            http,
        })
    }

    fn request(&self, method: reqwest::Method, path: &str) -> reqwest::RequestBuilder {
        let request = self.http.request(method, format!("{}{path}", self.base));
        match &self.token {
            Some(token) => request.bearer_auth(token),
            None => request,
        }
    }

    async fn send(&self, what: &str, request: reqwest::RequestBuilder) -> anyhow::Result<Value> {
        let response = request.send().await.with_context(|| {
            format!(
                "{what}: cannot reach the server at {} (is it running?)",
                self.base
            )
        })?;
        let status = response.status();
        let body: Value = response.json().await.unwrap_or(Value::Null);
        if !status.is_success() {
            let detail = body["detail"].as_str().unwrap_or("no detail");
            bail!("{what}: the server answered {status}: {detail}");
        }
        Ok(body)
    }

    async fn get(&self, path: &str) -> anyhow::Result<Value> {
        self.send(
            &format!("GET {path}"),
            self.request(reqwest::Method::GET, path),
        )
        .await
    }

    async fn post_json(&self, path: &str, body: &Value) -> anyhow::Result<Value> {
        let request = self.request(reqwest::Method::POST, path).json(body);
        self.send(&format!("POST {path}"), request).await
    }

    async fn post_image(&self, png: Vec<u8>) -> anyhow::Result<String> {
        let request = self
            .request(reqwest::Method::POST, "/api/images")
            .header(reqwest::header::CONTENT_TYPE, "image/png")
            .body(png);
        let image = self.send("POST /api/images", request).await?;
        Ok(image["id"]
            .as_str()
            .context("the server's image has no id")?
            .to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scene_names_round_trip() {
        let name = scene_name("shelf-place-v3", 201);
        assert_eq!(
            parse_scene_name(&name),
            Some(("shelf-place-v3".to_string(), 201))
        );
        assert_eq!(parse_scene_name("kitchen"), None);
        assert_eq!(parse_scene_name("meta-world x seed y"), None);
    }
}
