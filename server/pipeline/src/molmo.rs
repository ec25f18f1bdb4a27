//! The Molmo pointer over an OpenAI-compatible server (e.g. `vllm serve allenai/Molmo-7B-D-0924`):
//! `Point to <label>` once per keypoint per view, concurrently (bounded). Molmo answers
//! `<point x="…" y="…" alt="…">…</point>` or `<points x1="…" y1="…" x2="…" …>` with coordinates in
//! percent of the image's width and height; values outside 0–100 are discarded, and an answer
//! with no usable point means "not visible".

use std::time::Instant;

use crossinstruct_core::plan::{PointedPixel, Stage, TranscriptEntry};
use futures::StreamExt;
use futures::future::BoxFuture;
use serde_json::json;

use crate::PipelineError;
use crate::backend::{Context, KeypointSpec, Pointer, PointingOut};
use crate::config::PipelineConfig;
use crate::http::{BackendError, Cache, ChatClient, SentImage, message_content, sanitize};

/// Confidence given to a point Molmo returns (it reports none).
pub const MOLMO_CONFIDENCE: f64 = 0.9;

/// One call's outcome: keypoint, view, pixel (or not visible).
type Pointed = (usize, usize, Option<PointedPixel>);

pub struct MolmoPointer {
    client: ChatClient,
    concurrency: usize,
}

impl MolmoPointer {
    pub fn new(config: &PipelineConfig, cache: Cache) -> Result<Self, BackendError> {
        Ok(MolmoPointer {
            client: ChatClient::new(&config.pointer_endpoint, config, cache, "pointer")?,
            concurrency: config.pointer_concurrency.max(1),
        })
    }
}

/// Every `(x, y)` in percent from an answer, in order; values outside 0–100 dropped.
pub fn parse_points(text: &str) -> Vec<[f64; 2]> {
    let mut out = Vec::new();
    let mut rest = text;
    while let Some(i) = rest.find("<point") {
        rest = &rest[i + 6..];
        let plural = rest.starts_with('s');
        let end = rest.find('>').unwrap_or(rest.len());
        let attrs = parse_attrs(&rest[..end]);
        let get = |k: &str| {
            attrs
                .iter()
                .find(|a| a.0 == k)
                .and_then(|a| a.1.trim().parse::<f64>().ok())
        };
        let mut pairs = Vec::new();
        if plural {
            for n in 1.. {
                match (get(&format!("x{n}")), get(&format!("y{n}"))) {
                    (Some(x), Some(y)) => pairs.push([x, y]),
                    _ => break,
                }
            }
        } else if let (Some(x), Some(y)) = (get("x"), get("y")) {
            pairs.push([x, y]);
        }
        out.extend(
            pairs
                .into_iter()
                .filter(|p| p.iter().all(|v| v.is_finite() && (0.0..=100.0).contains(v))),
        );
        rest = &rest[end..];
    }
    out
}

fn parse_attrs(s: &str) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let mut rest = s;
    while let Some(eq) = rest.find('=') {
        let key = rest[..eq]
            .split_whitespace()
            .last()
            .unwrap_or("")
            .to_string();
        let after = rest[eq + 1..].trim_start();
        let (value, next) =
            if let Some(q) = after.chars().next().filter(|c| *c == '"' || *c == '\'') {
                let body = &after[1..];
                match body.find(q) {
                    Some(e) => (body[..e].to_string(), &body[e + 1..]),
                    None => (body.to_string(), ""),
                }
            } else {
                let e = after.find(char::is_whitespace).unwrap_or(after.len());
                (after[..e].to_string(), &after[e..])
            };
        out.push((key, value));
        rest = next;
    }
    out
}

impl Pointer for MolmoPointer {
    fn name(&self) -> String {
        format!("molmo:{}", self.client.endpoint.model)
    }

    fn point<'a>(
        &'a self,
        ctx: &'a Context<'_>,
        keypoints: &'a [KeypointSpec],
    ) -> BoxFuture<'a, Result<PointingOut, PipelineError>> {
        Box::pin(async move {
            let images: Vec<SentImage> = ctx
                .views
                .iter()
                .map(|v| SentImage::new(v, self.client.endpoint.image_long_side))
                .collect::<Result<_, _>>()?;
            let calls: Vec<(usize, usize)> = keypoints
                .iter()
                .enumerate()
                .filter(|(_, k)| k.hints.point)
                .flat_map(|(k, _)| (0..ctx.views.len()).map(move |v| (k, v)))
                .collect();
            let total = calls.len().max(1);
            let done = std::sync::atomic::AtomicUsize::new(0);
            let results: Vec<Result<Pointed, PipelineError>> = futures::stream::iter(calls)
                .map(|(k, v)| {
                    let images = &images;
                    let done = &done;
                    async move {
                        ctx.check_cancelled()?;
                        let img = &images[v];
                        let prompt = format!("Point to {}", keypoints[k].label.trim());
                        let body = json!({
                            "model": self.client.endpoint.model,
                            "messages": [{"role": "user", "content": [
                                {"type": "text", "text": prompt},
                                {"type": "image_url", "image_url": {"url": img.url}}
                            ]}],
                            "temperature": 0.0,
                            "max_tokens": 256,
                        });
                        let started = Instant::now();
                        let answer = self.client.call(&body, ctx.input.options.use_cache).await;
                        let (response, cached, outcome) = match answer {
                            Ok(a) => {
                                let parsed = message_content(&a.body, "pointer").map(|text| {
                                    let pts = parse_points(&text);
                                    (text, pts)
                                });
                                match parsed {
                                    Ok((text, pts)) => {
                                        let px = pts.first().map(|p| {
                                            let (w, h) = (ctx.views[v].width as f64, ctx.views[v].height as f64);
                                            PointedPixel {
                                                uv: [p[0] / 100.0 * w - 0.5, p[1] / 100.0 * h - 0.5],
                                                confidence: MOLMO_CONFIDENCE,
                                            }
                                        });
                                        (json!({"content": text, "points_percent": pts, "pixel": px.map(|p| p.uv), "visible": px.is_some()}), a.cached, Ok(px))
                                    }
                                    Err(e) => {
                                        self.client.forget(&body);
                                        (json!({"error": e.to_string(), "body": a.body}), a.cached, Err(e))
                                    }
                                }
                            }
                            Err(e) => (json!({"error": e.to_string()}), false, Err(e)),
                        };
                        ctx.record(TranscriptEntry {
                            stage: Stage::Pointing,
                            backend: self.name(),
                            request: json!({"keypoint": k, "view": v, "image_sha256": ctx.input.scene.views[v].image.sha256, "sent": {"sha256": img.sha256, "width": img.width, "height": img.height}, "body": sanitize(&body)}),
                            response,
                            duration_ms: started.elapsed().as_secs_f64() * 1e3,
                            cached,
                        });
                        let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                        ctx.sink.report(crate::Progress {
                            stage: Stage::Pointing,
                            fraction: (1.0 + n as f64 / total as f64) / Stage::for_mode(ctx.input.mode).len() as f64,
                            message: format!("pointed {n} of {total}"),
                        });
                        outcome.map(|px| (k, v, px))
                    }
                })
                .buffer_unordered(self.concurrency)
                .collect()
                .await;
            let mut out = PointingOut {
                pixels: vec![vec![None; ctx.views.len()]; keypoints.len()],
                scales: vec![vec![None; ctx.views.len()]; keypoints.len()],
                exemplar_uv: vec![None; keypoints.len()],
                on_thing: vec![false; keypoints.len()],
            };
            for r in results {
                let (k, v, px) = r?;
                out.pixels[k][v] = px;
            }
            Ok(out)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_point_and_points_and_drops_out_of_range() {
        assert_eq!(
            parse_points(r#"<point x="12.5" y="40" alt="mug">mug</point>"#),
            vec![[12.5, 40.0]]
        );
        assert_eq!(
            parse_points(r#"<points x1="10" y1="20" x2="30.5" y2="40" alt="cups">cups</points>"#),
            vec![[10.0, 20.0], [30.5, 40.0]]
        );
        assert!(parse_points(r#"<point x="150" y="40" alt="x">x</point>"#).is_empty());
        assert!(parse_points("There is no mug in the image.").is_empty());
    }
}
