//! What the network backends share: an OpenAI-compatible chat-completions client with per-call
//! timeouts, retries (exponential backoff with jitter on 429, 5xx, connection errors and
//! timeouts; none on other 4xx), a cache of identical calls keyed by the request's content hash,
//! image data URLs, and transcript sanitising (images by sha256; the API key is only ever in the
//! `Authorization` header, never in a body, a transcript or an error).

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use base64::Engine;
use rand::RngExt;
use serde_json::{Value, json};
use sha2::{Digest, Sha256};

use crate::PipelineError;
use crate::config::{Endpoint, PipelineConfig};
use crate::imaging::{Rgb, Scale};

/// Why a network backend could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    /// The HTTP client could not be built. The message carries reqwest's, so the error is not
    /// also its `source` (a printed chain would say it twice).
    #[error("cannot build the HTTP client for the {role}: {error}")]
    HttpClient {
        role: &'static str,
        error: reqwest::Error,
    },
}

pub fn sha256_hex(bytes: &[u8]) -> String {
    let d = Sha256::digest(bytes);
    d.iter().map(|b| format!("{b:02x}")).collect()
}

/// Answers of identical calls, keyed by the sha256 of endpoint + request body. Shared by a
/// pipeline's backends; capacity 0 turns it off.
#[derive(Clone, Default)]
pub struct Cache {
    inner: Arc<Mutex<HashMap<String, Value>>>,
    capacity: usize,
}

impl Cache {
    pub fn new(capacity: usize) -> Self {
        Cache {
            inner: Arc::new(Mutex::new(HashMap::new())),
            capacity,
        }
    }
    fn get(&self, key: &str) -> Option<Value> {
        if self.capacity == 0 {
            return None;
        }
        self.inner.lock().ok()?.get(key).cloned()
    }
    fn remove(&self, key: &str) {
        if let Ok(mut m) = self.inner.lock() {
            m.remove(key);
        }
    }
    fn put(&self, key: String, value: Value) {
        if self.capacity == 0 {
            return;
        }
        if let Ok(mut m) = self.inner.lock() {
            // Simple bound: start over when full (entries are cheap to recompute, never wrong).
            if m.len() >= self.capacity {
                m.clear();
            }
            m.insert(key, value);
        }
    }
}

/// An image ready to send: a PNG data URL of the downscaled image, and the map back.
pub struct SentImage {
    pub url: String,
    pub sha256: String,
    pub width: usize,
    pub height: usize,
    pub scale: Scale,
}

impl SentImage {
    pub fn new(img: &Rgb, long_side: usize) -> Result<Self, PipelineError> {
        let (small, factor) = img.downscale_to(long_side);
        Self::from_small(&small, Scale { factor })
    }
    pub fn from_small(small: &Rgb, scale: Scale) -> Result<Self, PipelineError> {
        let png = small.encode_png()?;
        let sha256 = sha256_hex(&png);
        let url = format!(
            "data:image/png;base64,{}",
            base64::engine::general_purpose::STANDARD.encode(&png)
        );
        Ok(SentImage {
            url,
            sha256,
            width: small.width,
            height: small.height,
            scale,
        })
    }
}

/// A copy of a request body fit for a transcript: every data URL replaced by its image's sha256.
pub fn sanitize(body: &Value) -> Value {
    match body {
        Value::String(s) if s.starts_with("data:image/") => {
            let payload = s.split_once(',').map(|x| x.1).unwrap_or("");
            let bytes = base64::engine::general_purpose::STANDARD
                .decode(payload)
                .unwrap_or_default();
            json!({"image_sha256": sha256_hex(&bytes), "bytes": bytes.len()})
        }
        Value::Array(a) => Value::Array(a.iter().map(sanitize).collect()),
        Value::Object(o) => {
            Value::Object(o.iter().map(|(k, v)| (k.clone(), sanitize(v))).collect())
        }
        other => other.clone(),
    }
}

/// One completed call.
pub struct Answer {
    pub body: Value,
    pub cached: bool,
    pub attempts: u32,
    pub duration_ms: f64,
}

pub struct ChatClient {
    http: reqwest::Client,
    pub endpoint: Endpoint,
    timeout: Duration,
    retries: u32,
    retry_base: Duration,
    cache: Cache,
    /// For messages: "reasoner" or "pointer".
    role: &'static str,
}

/// Installs the process's TLS crypto provider (once; later calls do nothing).
pub fn install_tls_provider() {
    // reqwest is built with `rustls-no-provider`; the process needs one provider installed.
    // Installing twice is harmless (the second call reports an error we ignore).
    // `ring` is deprecated by rustls only for lacking post-quantum key exchange; it avoids the
    // aws-lc C build and is fine for talking to model servers.
    #[allow(deprecated)]
    let _ = rustls::crypto::ring::default_provider().install_default();
}

impl ChatClient {
    pub fn new(
        endpoint: &Endpoint,
        config: &PipelineConfig,
        cache: Cache,
        role: &'static str,
    ) -> Result<Self, BackendError> {
        install_tls_provider();
        let http = reqwest::Client::builder()
            .timeout(config.call_timeout)
            .build()
            .map_err(|error| BackendError::HttpClient { role, error })?;
        Ok(ChatClient {
            http,
            endpoint: endpoint.clone(),
            timeout: config.call_timeout,
            retries: config.retries,
            retry_base: config.retry_base,
            cache,
            role,
        })
    }

    fn url(&self) -> String {
        format!(
            "{}/chat/completions",
            self.endpoint.base_url.trim_end_matches('/')
        )
    }

    fn key(&self, text: &str) -> String {
        sha256_hex(format!("{}\n{}", self.url(), text).as_bytes())
    }

    /// Drops a cached answer that turned out unusable (refused, cut off, off-schema), so a
    /// retried job asks again.
    pub fn forget(&self, body: &Value) {
        self.cache.remove(&self.key(&body.to_string()));
    }

    /// POSTs a chat-completions body; retries what may succeed later.
    pub async fn call(&self, body: &Value, use_cache: bool) -> Result<Answer, PipelineError> {
        let started = Instant::now();
        let text = body.to_string();
        let key = self.key(&text);
        if use_cache && let Some(hit) = self.cache.get(&key) {
            return Ok(Answer {
                body: hit,
                cached: true,
                attempts: 0,
                duration_ms: started.elapsed().as_secs_f64() * 1e3,
            });
        }
        let mut attempt = 0u32;
        loop {
            attempt += 1;
            let mut req = self
                .http
                .post(self.url())
                .header("content-type", "application/json")
                .body(text.clone());
            if let Some(k) = &self.endpoint.api_key {
                req = req.bearer_auth(k);
            }
            let outcome = tokio::time::timeout(self.timeout, req.send()).await;
            let retry_reason = match outcome {
                Err(_) => format!("no answer within {:?}", self.timeout),
                Ok(Err(e)) => format!("connection failed: {}", without_url(&e)),
                Ok(Ok(resp)) => {
                    let status = resp.status();
                    let retry_after = resp
                        .headers()
                        .get("retry-after")
                        .and_then(|v| v.to_str().ok())
                        .and_then(|v| v.parse::<u64>().ok());
                    let bytes = resp.bytes().await.unwrap_or_default();
                    let snippet: String =
                        String::from_utf8_lossy(&bytes).chars().take(300).collect();
                    if status.is_success() {
                        let value: Value = serde_json::from_slice(&bytes).map_err(|e| {
                            PipelineError::Permanent(format!(
                                "the {} at {} answered with invalid JSON ({e}): {snippet}",
                                self.role, self.endpoint.base_url
                            ))
                        })?;
                        self.cache.put(key, value.clone());
                        return Ok(Answer {
                            body: value,
                            cached: false,
                            attempts: attempt,
                            duration_ms: started.elapsed().as_secs_f64() * 1e3,
                        });
                    }
                    let code = status.as_u16();
                    if code != 429 && !status.is_server_error() {
                        return Err(PipelineError::Permanent(format!(
                            "the {} at {} refused the request: HTTP {code}: {snippet}",
                            self.role, self.endpoint.base_url
                        )));
                    }
                    if let Some(s) = retry_after
                        && attempt <= self.retries
                    {
                        tokio::time::sleep(Duration::from_secs(s.min(30))).await;
                    }
                    format!("HTTP {code}: {snippet}")
                }
            };
            if attempt > self.retries {
                return Err(PipelineError::Transient(format!(
                    "the {} at {} failed after {attempt} attempts; last: {retry_reason}",
                    self.role, self.endpoint.base_url
                )));
            }
            tracing::warn!(role = self.role, attempt, reason = %retry_reason, "retrying backend call");
            let base = self.retry_base.as_secs_f64() * 2f64.powi(attempt as i32 - 1);
            let jitter: f64 = rand::rng().random_range(0.5..1.5);
            tokio::time::sleep(Duration::from_secs_f64((base * jitter).min(60.0))).await;
        }
    }
}

/// A reqwest error's message without its URL (which could carry credentials in odd setups).
fn without_url(e: &reqwest::Error) -> String {
    let mut s = e.to_string();
    if let Some(u) = e.url() {
        s = s.replace(u.as_str(), "<url>");
    }
    s
}

/// The first choice's message content, failing clearly on refusals and truncated answers.
pub fn message_content(body: &Value, role: &str) -> Result<String, PipelineError> {
    let choice = body.get("choices").and_then(|c| c.get(0)).ok_or_else(|| {
        PipelineError::Permanent(format!(
            "the {role}'s answer has no choices: {}",
            short(body)
        ))
    })?;
    let message = choice.get("message").unwrap_or(&Value::Null);
    if let Some(r) = message
        .get("refusal")
        .and_then(Value::as_str)
        .filter(|r| !r.is_empty())
    {
        return Err(PipelineError::Permanent(format!("the {role} refused: {r}")));
    }
    if choice.get("finish_reason").and_then(Value::as_str) == Some("length") {
        return Err(PipelineError::Permanent(format!(
            "the {role}'s answer was cut off at its token limit (finish_reason \"length\"); raise CROSSINSTRUCT_REASONER_MAX_TOKENS"
        )));
    }
    message
        .get("content")
        .and_then(Value::as_str)
        .map(str::to_string)
        .ok_or_else(|| {
            PipelineError::Permanent(format!(
                "the {role}'s answer has no text content: {}",
                short(body)
            ))
        })
}

pub fn short(v: &Value) -> String {
    v.to_string().chars().take(300).collect()
}
