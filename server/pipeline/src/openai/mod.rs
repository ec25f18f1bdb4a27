//! The reasoner over any OpenAI-compatible chat-completions endpoint (OpenAI o3/GPT, or a local
//! vLLM server). Each stage sends the instruction image with its sketch drawn on it plus the
//! sketch as JSON, the scene's views, and asks for a strict JSON schema. Images are downscaled to
//! a configurable long side; every coordinate sent or received is in the downscaled image's
//! pixels and is mapped back exactly (pixel-centre convention). An answer that breaks the schema
//! gets one repair round, then the stage fails with the reason.

pub mod answers;

use std::time::Instant;

use crossinstruct_core::plan::{Stage, TranscriptEntry};
use futures::future::BoxFuture;
use serde_json::{Value, json};

use crate::PipelineError;
use crate::backend::{
    Context, DrawInput, DrawingOut, OrientInput, OrientingOut, Reasoner, ReasoningOut,
};
use crate::config::PipelineConfig;
use crate::http::{BackendError, Cache, ChatClient, SentImage, message_content, sanitize};
use crate::imaging::{Scale, draw_sketch};
pub use answers::{
    SchemaProblem, drawing_schema, orienting_schema, parse_drawing, parse_orienting,
    parse_reasoning, reasoning_schema,
};

pub struct OpenAiReasoner {
    client: ChatClient,
    max_tokens: u32,
}

/// o-series reasoning models (o1, o3, o4-mini, …) take `max_completion_tokens` and reject
/// `temperature`.
pub fn is_o_series(model: &str) -> bool {
    let m = model.rsplit('/').next().unwrap_or(model).to_lowercase();
    let mut c = m.chars();
    c.next() == Some('o') && c.next().is_some_and(|d| d.is_ascii_digit())
}

const SYSTEM: &str = "You are the reasoning model of CrossInstruct, which turns sketches and text labels drawn over a picture of a scene into robot end-effector motion for a new scene seen by several calibrated cameras. The first image(s) are instruction images with the operator's sketch drawn on them (arrows: motion from first to last point; ellipses/loops: the object to act on; text labels: what to do). The following images are the views of the new scene, in order view 0, view 1, …. Pixel coordinates are [u, v] with u to the right and v down, in the pixels of the image as you receive it. Answer only with JSON matching the schema.";

struct Images {
    instructions: Vec<SentImage>,
    views: Vec<SentImage>,
}

impl OpenAiReasoner {
    pub fn new(config: &PipelineConfig, cache: Cache) -> Result<Self, BackendError> {
        Ok(OpenAiReasoner {
            client: ChatClient::new(&config.reasoner_endpoint, config, cache, "reasoner")?,
            max_tokens: config.reasoner_max_tokens,
        })
    }

    fn images(&self, ctx: &Context<'_>) -> Result<Images, PipelineError> {
        let long = self.client.endpoint.image_long_side;
        let mut instructions = Vec::new();
        for (i, img) in ctx.instructions.iter().enumerate() {
            let (mut small, factor) = img.downscale_to(long);
            let scale = Scale { factor };
            draw_sketch(&mut small, &ctx.input.instructions[i].sketch, &scale);
            instructions.push(SentImage::from_small(&small, scale)?);
        }
        let views = ctx
            .views
            .iter()
            .map(|v| SentImage::new(v, long))
            .collect::<Result<_, _>>()?;
        Ok(Images {
            instructions,
            views,
        })
    }

    /// The sketch of instruction `i` as JSON, in the sent image's pixels.
    fn sketch_json(ctx: &Context<'_>, images: &Images, i: usize) -> Value {
        let s = &images.instructions[i].scale;
        let sk = &ctx.input.instructions[i].sketch;
        json!({
            "title": ctx.input.instructions[i].title,
            "image_size": [images.instructions[i].width, images.instructions[i].height],
            "strokes": sk.strokes.iter().map(|st| json!({"kind": st.kind, "color": st.color, "points": st.points.iter().map(|p| round2(s.to_small(*p))).collect::<Vec<_>>()})).collect::<Vec<_>>(),
            "texts": sk.texts.iter().map(|t| json!({"text": t.text, "at": round2(s.to_small(t.at)), "color": t.color})).collect::<Vec<_>>(),
        })
    }

    fn content(ctx: &Context<'_>, images: &Images, text: String) -> Value {
        let mut parts = vec![json!({"type": "text", "text": text})];
        for (i, img) in images.instructions.iter().enumerate() {
            parts.push(json!({"type": "text", "text": format!("Instruction image {i} ({}×{}), sketch drawn on it; the sketch as JSON: {}", img.width, img.height, Self::sketch_json(ctx, images, i))}));
            parts.push(json!({"type": "image_url", "image_url": {"url": img.url}}));
        }
        for (v, img) in images.views.iter().enumerate() {
            parts.push(json!({"type": "text", "text": format!("View {v} of the new scene ({}×{}):", img.width, img.height)}));
            parts.push(json!({"type": "image_url", "image_url": {"url": img.url}}));
        }
        Value::Array(parts)
    }

    fn body(&self, messages: &[Value], name: &str, schema: &Value) -> Value {
        let mut body = json!({
            "model": self.client.endpoint.model,
            "messages": messages,
            "response_format": {"type": "json_schema", "json_schema": {"name": name, "strict": true, "schema": schema}},
        });
        if is_o_series(&self.client.endpoint.model) {
            body["max_completion_tokens"] = json!(self.max_tokens);
        } else {
            body["max_tokens"] = json!(self.max_tokens);
            body["temperature"] = json!(0.0);
        }
        body
    }

    /// One stage's exchange: ask, validate, and on a schema-breaking answer ask once more.
    async fn ask<T>(
        &self,
        ctx: &Context<'_>,
        stage: Stage,
        mut messages: Vec<Value>,
        schema: &Value,
        validate: impl Fn(&Value) -> Result<T, SchemaProblem>,
    ) -> Result<T, PipelineError> {
        let mut round = 0;
        loop {
            ctx.check_cancelled()?;
            let body = self.body(&messages, stage.as_str(), schema);
            let started = Instant::now();
            let answer = self.client.call(&body, ctx.input.options.use_cache).await;
            let record = |response: Value, cached: bool| {
                ctx.record(TranscriptEntry {
                    stage,
                    backend: self.name(),
                    request: json!({"round": round, "body": sanitize(&body)}),
                    response,
                    duration_ms: started.elapsed().as_secs_f64() * 1e3,
                    cached,
                });
            };
            let answer = match answer {
                Ok(a) => a,
                Err(e) => {
                    record(json!({"error": e.to_string()}), false);
                    return Err(e);
                }
            };
            let content = match message_content(&answer.body, "reasoner") {
                Ok(c) => c,
                Err(e) => {
                    self.client.forget(&body);
                    record(
                        json!({"error": e.to_string(), "body": answer.body}),
                        answer.cached,
                    );
                    return Err(e);
                }
            };
            let problem = match serde_json::from_str::<Value>(&content) {
                Err(e) => SchemaProblem::NotJson(e),
                Ok(v) => match validate(&v) {
                    Ok(t) => {
                        record(
                            json!({"content": v, "attempts": answer.attempts}),
                            answer.cached,
                        );
                        return Ok(t);
                    }
                    Err(e) => e,
                },
            };
            self.client.forget(&body);
            record(
                json!({"content": content, "schema_problem": problem.to_string()}),
                answer.cached,
            );
            if round == 1 {
                return Err(PipelineError::Permanent(format!(
                    "the reasoner's {} answer broke the schema twice; last problem: {problem}",
                    stage.as_str()
                )));
            }
            messages.push(json!({"role": "assistant", "content": content}));
            messages.push(json!({"role": "user", "content": format!("That answer does not match the required JSON schema: {problem}. Answer again with only JSON that matches the schema.")}));
            round += 1;
        }
    }
}

fn round2(p: [f64; 2]) -> [f64; 2] {
    p.map(|v| (v * 100.0).round() / 100.0)
}

impl Reasoner for OpenAiReasoner {
    fn name(&self) -> String {
        format!("openai:{}", self.client.endpoint.model)
    }

    fn reason<'a>(
        &'a self,
        ctx: &'a Context<'_>,
    ) -> BoxFuture<'a, Result<ReasoningOut, PipelineError>> {
        Box::pin(async move {
            let images = self.images(ctx)?;
            let text = "Stage: reasoning. Read the instruction(s) and name the keypoints the motion is built around (the object to act on, where it must go, the gripper if the path starts there, any contact point), each as a short description a pointing model can find in a photo, e.g. \"the red mug\". For each give its role (object, target, start, via) and instruction_uv: where it is in instruction image 0, or null if it is not in that image. Also summarise the task in `task`.".to_string();
            let messages = vec![
                json!({"role": "system", "content": SYSTEM}),
                json!({"role": "user", "content": Self::content(ctx, &images, text)}),
            ];
            let ins_scale = images.instructions[0].scale;
            let (iw, ih) = (
                images.instructions[0].width as f64,
                images.instructions[0].height as f64,
            );
            let out = self
                .ask(ctx, Stage::Reasoning, messages, &reasoning_schema(), |v| {
                    parse_reasoning(v, (iw, ih), &ins_scale)
                })
                .await?;
            Ok(out)
        })
    }

    fn draw<'a>(
        &'a self,
        ctx: &'a Context<'_>,
        input: DrawInput<'a>,
    ) -> BoxFuture<'a, Result<DrawingOut, PipelineError>> {
        Box::pin(async move {
            let images = self.images(ctx)?;
            let m = ctx.views.len();
            let kps: Vec<Value> = input
                .keypoints
                .iter()
                .map(|k| {
                    json!({
                        "label": k.label,
                        "pixels": k.pixels.iter().enumerate().map(|(v, p)| p.map(|p| round2(images.views[v].scale.to_small(p.uv)))).collect::<Vec<_>>(),
                        "position_m": k.position,
                    })
                })
                .collect();
            let text = if input.pointing.is_some() {
                format!(
                    "Stage: drawing. Task: {}. The pointing model found these keypoints (pixels per view, null where not visible; 3D position in metres, world frame z up): {}. Draw the end-effector path in every view as a polyline of [u, v] points in that view's pixels, passing through the keypoints and keeping the sketch's shape (approach, contact, carry, release). Give exactly one trajectory per view, views 0..{}.",
                    input
                        .reasoning
                        .notes
                        .get("task")
                        .and_then(Value::as_str)
                        .unwrap_or(""),
                    Value::Array(kps),
                    m - 1
                )
            } else {
                format!(
                    "Stage: drawing. Task: {}. Keypoints: {}. Draw the end-effector path in every view directly as a polyline of [u, v] points in that view's pixels, keeping the sketch's shape. Give exactly one trajectory per view, views 0..{}.",
                    input
                        .reasoning
                        .notes
                        .get("task")
                        .and_then(Value::as_str)
                        .unwrap_or(""),
                    Value::Array(input.keypoints.iter().map(|k| json!(k.label)).collect()),
                    m - 1
                )
            };
            let messages = vec![
                json!({"role": "system", "content": SYSTEM}),
                json!({"role": "user", "content": Self::content(ctx, &images, text)}),
            ];
            let scales: Vec<(Scale, f64, f64)> = images
                .views
                .iter()
                .map(|i| (i.scale, i.width as f64, i.height as f64))
                .collect();
            let n_kp = input.keypoints.len();
            self.ask(ctx, Stage::Drawing, messages, &drawing_schema(), |v| {
                parse_drawing(v, &scales, n_kp)
            })
            .await
        })
    }

    fn orient<'a>(
        &'a self,
        ctx: &'a Context<'_>,
        input: OrientInput<'a>,
    ) -> BoxFuture<'a, Result<OrientingOut, PipelineError>> {
        Box::pin(async move {
            let h = input.means.len();
            let means: Vec<[f64; 3]> = input
                .means
                .iter()
                .map(|m| m.map(|v| (v * 1e4).round() / 1e4))
                .collect();
            let text = format!(
                "Stage: orienting. Task: {}. The lifted 3D end-effector path has {h} steps (metres, world frame, z up): {}. Give keyframes (step t, orientation as a unit quaternion [x, y, z, w] of the gripper frame whose z axis is the approach direction, gripper 0 open or 1 closed); orientation is interpolated between keyframes, the gripper holds each keyframe's value until the next. Include t = 0.",
                input
                    .reasoning
                    .notes
                    .get("task")
                    .and_then(Value::as_str)
                    .unwrap_or(""),
                serde_json::to_string(&means).unwrap_or_default()
            );
            let messages = vec![
                json!({"role": "system", "content": SYSTEM}),
                json!({"role": "user", "content": text}),
            ];
            self.ask(ctx, Stage::Orienting, messages, &orienting_schema(), |v| {
                parse_orienting(v, h)
            })
            .await
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn o_series_detection() {
        assert!(is_o_series("o3"));
        assert!(is_o_series("o4-mini"));
        assert!(is_o_series("openai/o1"));
        assert!(!is_o_series("gpt-4o"));
        assert!(!is_o_series("omni-large"));
    }
}
