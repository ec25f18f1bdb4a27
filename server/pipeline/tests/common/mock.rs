//! A local mock of an OpenAI-compatible chat-completions server (reasoner stages and Molmo
//! pointing) with answers recorded from the coffee-push fixture's truth. Shared by the
//! mock-server tests and the benchmark.
#![allow(dead_code)]

use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::extract::State;
use axum::http::{HeaderMap, StatusCode};
use axum::routing::post;
use axum::{Json, Router};
use base64::Engine;
use crossinstruct_pipeline::JobInput;
use crossinstruct_pipeline::config::{PipelineConfig, PointerKind, ReasonerKind};
use crossinstruct_pipeline::http::{SentImage, sha256_hex};
use crossinstruct_pipeline::imaging::Rgb;
use serde_json::{Value, json};

use super::{fixtures, json};

pub const KEY: &str = "sk-test-key-do-not-log";
pub const TASK: &str = "coffee-push-v3";
pub const SEED: &str = "seed101";
/// The reasoner sees images downscaled to this long side (480 → 320: factor 1.5).
pub const LONG_SIDE: usize = 320;

/// One scripted reply: HTTP status and body.
pub type Reply = (u16, Value);

#[derive(Default)]
pub struct Mock {
    /// Scripted replies by key ("reasoning", "drawing", "orienting", "point:<label>"); when a
    /// queue is empty the default for that key is used.
    pub queued: Mutex<HashMap<String, VecDeque<Reply>>>,
    pub defaults: Mutex<HashMap<String, Reply>>,
    /// Molmo answers per (label, view), view found from the image's sha256.
    pub points: Mutex<HashMap<(String, usize), String>>,
    pub view_of_sha: Mutex<HashMap<String, usize>>,
    pub requests: Mutex<Vec<(String, Value, Option<String>)>>,
    pub delay: Duration,
}

pub fn completion(content: &str, finish: &str) -> Value {
    json!({"id": "chatcmpl-mock", "object": "chat.completion", "choices": [{"index": 0, "message": {"role": "assistant", "content": content, "refusal": null}, "finish_reason": finish}]})
}

fn key_of(body: &Value) -> String {
    if let Some(name) = body
        .pointer("/response_format/json_schema/name")
        .and_then(Value::as_str)
    {
        return name.to_string();
    }
    let text = body
        .pointer("/messages/0/content")
        .and_then(Value::as_array)
        .and_then(|parts| {
            parts
                .iter()
                .find_map(|p| p.get("text").and_then(Value::as_str))
        })
        .unwrap_or("");
    format!("point:{}", text.trim_start_matches("Point to ").trim())
}

fn image_sha(body: &Value) -> Option<String> {
    let url = body
        .pointer("/messages/0/content")?
        .as_array()?
        .iter()
        .find_map(|p| p.pointer("/image_url/url").and_then(Value::as_str))?;
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(url.split_once(',')?.1)
        .ok()?;
    Some(sha256_hex(&bytes))
}

async fn handle(
    State(mock): State<Arc<Mock>>,
    headers: HeaderMap,
    Json(body): Json<Value>,
) -> (StatusCode, Json<Value>) {
    if !mock.delay.is_zero() {
        tokio::time::sleep(mock.delay).await;
    }
    let key = key_of(&body);
    let auth = headers
        .get("authorization")
        .and_then(|v| v.to_str().ok())
        .map(str::to_string);
    mock.requests
        .lock()
        .unwrap()
        .push((key.clone(), body.clone(), auth));
    let queued = mock
        .queued
        .lock()
        .unwrap()
        .get_mut(&key)
        .and_then(VecDeque::pop_front);
    let reply = queued
        .or_else(|| mock.defaults.lock().unwrap().get(&key).cloned())
        .or_else(|| {
            let label = key.strip_prefix("point:")?.to_string();
            let view = *mock.view_of_sha.lock().unwrap().get(&image_sha(&body)?)?;
            let text = mock.points.lock().unwrap().get(&(label, view))?.clone();
            Some((200, completion(&text, "stop")))
        });
    match reply {
        Some((status, body)) => (StatusCode::from_u16(status).unwrap(), Json(body)),
        None => (
            StatusCode::NOT_FOUND,
            Json(json!({"error": format!("no recorded answer for {key}")})),
        ),
    }
}

pub async fn start(mock: Arc<Mock>) -> String {
    let app = Router::new()
        .route("/v1/chat/completions", post(handle))
        .with_state(mock);
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(async move {
        let _ = axum::serve(listener, app).await;
    });
    format!("http://{addr}/v1")
}

pub fn truth_pixel(name: &str, view: usize) -> [f64; 2] {
    let t = json(&fixtures().join(TASK).join(SEED).join("truth.json"));
    let p = t["points"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == name)
        .unwrap();
    let uv = &p["pixels"][view]["uv"];
    [uv[0].as_f64().unwrap(), uv[1].as_f64().unwrap()]
}

pub fn to_small(p: [f64; 2]) -> [f64; 2] {
    let f = 480.0 / LONG_SIDE as f64;
    [(p[0] + 0.5) / f - 0.5, (p[1] + 0.5) / f - 0.5]
}

/// A mock with the recorded answers of a good run: keypoints mug and marker, Molmo points at
/// their truth pixels, the truth plan drawn in both views, top-down orientation.
pub fn recorded(input: &JobInput, delay: Duration) -> Mock {
    let reasoning = json!({"task": "move the mug onto the red marker", "keypoints": [
        {"label": "the mug", "role": "object", "instruction_uv": to_small([258.4, 303.8])},
        {"label": "the red marker", "role": "target", "instruction_uv": to_small([298.6, 288.8])}
    ]});
    let t = json(&fixtures().join(TASK).join(SEED).join("truth.json"));
    let trajectories: Vec<Value> = (0..2)
        .map(|v| {
            let uv: Vec<[f64; 2]> = t["plan"]["pixels"][v]["uv"]
                .as_array()
                .unwrap()
                .iter()
                .map(|p| to_small([p[0].as_f64().unwrap(), p[1].as_f64().unwrap()]))
                .collect();
            json!({"view": v, "points": uv})
        })
        .collect();
    let drawing = json!({"trajectories": trajectories});
    let orienting = json!({"keyframes": [
        {"t": 0, "orientation": [1.0, 0.0, 0.0, 0.0], "gripper": 0.0},
        {"t": 20, "orientation": [1.0, 0.0, 0.0, 0.0], "gripper": 1.0}
    ]});
    let mock = Mock {
        delay,
        ..Mock::default()
    };
    {
        let mut d = mock.defaults.lock().unwrap();
        d.insert(
            "reasoning".into(),
            (200, completion(&reasoning.to_string(), "stop")),
        );
        d.insert(
            "drawing".into(),
            (200, completion(&drawing.to_string(), "stop")),
        );
        d.insert(
            "orienting".into(),
            (200, completion(&orienting.to_string(), "stop")),
        );
        let mut pts = mock.points.lock().unwrap();
        for v in 0..2 {
            for (label, name) in [("the mug", "mug"), ("the red marker", "goal")] {
                let p = truth_pixel(name, v);
                let (x, y) = ((p[0] + 0.5) / 480.0 * 100.0, (p[1] + 0.5) / 480.0 * 100.0);
                pts.insert(
                    (label.to_string(), v),
                    format!(r#" <point x="{x:.3}" y="{y:.3}" alt="{label}">{label}</point>"#),
                );
            }
        }
        let mut shas = mock.view_of_sha.lock().unwrap();
        for (v, view) in input.scene.views.iter().enumerate() {
            let img = Rgb::decode(&view.image.bytes, "view").unwrap();
            shas.insert(SentImage::new(&img, 1024).unwrap().sha256, v);
        }
    }
    mock
}

pub fn config(base: &str) -> PipelineConfig {
    let mut c = PipelineConfig {
        reasoner: ReasonerKind::Openai,
        pointer: PointerKind::Molmo,
        retries: 2,
        retry_base: Duration::from_millis(5),
        call_timeout: Duration::from_secs(10),
        ..PipelineConfig::default()
    };
    c.reasoner_endpoint.base_url = base.into();
    c.reasoner_endpoint.api_key = Some(KEY.into());
    c.reasoner_endpoint.image_long_side = LONG_SIDE;
    c.pointer_endpoint.base_url = base.into();
    c
}
