//! Backend selection and settings, read from the environment. Every variable is optional; the
//! defaults plan with the built-in backends, offline.
//!
//! | variable | default | meaning |
//! |---|---|---|
//! | `CROSSINSTRUCT_REASONER` | `builtin` | `builtin` or `openai` (any OpenAI-compatible chat-completions server) |
//! | `CROSSINSTRUCT_REASONER_BASE_URL` | `https://api.openai.com/v1` | base URL; `/chat/completions` is appended |
//! | `CROSSINSTRUCT_REASONER_MODEL` | `o3` | model name; names starting `o` + digit get `max_completion_tokens` and no temperature |
//! | `CROSSINSTRUCT_REASONER_API_KEY` | `OPENAI_API_KEY` | bearer token (optional for local servers) |
//! | `CROSSINSTRUCT_REASONER_MAX_TOKENS` | `8192` | answer token limit |
//! | `CROSSINSTRUCT_REASONER_IMAGE_LONG_SIDE` | `1024` | images are downscaled to this long side |
//! | `CROSSINSTRUCT_POINTER` | `builtin` | `builtin` or `molmo` |
//! | `CROSSINSTRUCT_POINTER_BASE_URL` | `http://127.0.0.1:8000/v1` | Molmo's OpenAI-compatible server (e.g. `vllm serve allenai/Molmo-7B-D-0924`) |
//! | `CROSSINSTRUCT_POINTER_MODEL` | `allenai/Molmo-7B-D-0924` | model name |
//! | `CROSSINSTRUCT_POINTER_API_KEY` | none | bearer token, if the server wants one |
//! | `CROSSINSTRUCT_POINTER_IMAGE_LONG_SIDE` | `1024` | images are downscaled to this long side |
//! | `CROSSINSTRUCT_POINTER_CONCURRENCY` | `8` | pointing calls in flight at once |
//! | `CROSSINSTRUCT_CALL_TIMEOUT_SECS` | `120` | per-call timeout (each attempt) |
//! | `CROSSINSTRUCT_RETRIES` | `3` | retries after the first attempt (429, 5xx, connection errors, timeouts) |
//! | `CROSSINSTRUCT_RETRY_BASE_MS` | `500` | first backoff; doubles each retry, with ±50 % jitter |
//! | `CROSSINSTRUCT_CACHE` | `1` | `0` turns the cache of identical calls off |
//! | `CROSSINSTRUCT_CACHE_ENTRIES` | `512` | cache capacity |

use std::time::Duration;

/// A setting that cannot be used; the message names the variable and what it was given.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ConfigError {
    #[error("{name} must be a whole number, got {value:?}")]
    NotWholeNumber { name: &'static str, value: String },
    #[error("CROSSINSTRUCT_REASONER must be builtin or openai, got {0:?}")]
    UnknownReasoner(String),
    #[error("CROSSINSTRUCT_POINTER must be builtin or molmo, got {0:?}")]
    UnknownPointer(String),
    #[error("{name} must start with http:// or https://, got {url:?}")]
    NotHttpUrl { name: &'static str, url: String },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ReasonerKind {
    #[default]
    Builtin,
    Openai,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PointerKind {
    #[default]
    Builtin,
    Molmo,
}

/// One HTTP endpoint's settings. `Debug` never shows the key.
#[derive(Clone, PartialEq)]
pub struct Endpoint {
    pub base_url: String,
    pub model: String,
    pub api_key: Option<String>,
    pub image_long_side: usize,
}

impl std::fmt::Debug for Endpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Endpoint")
            .field("base_url", &self.base_url)
            .field("model", &self.model)
            .field("api_key", &self.api_key.as_ref().map(|_| "<redacted>"))
            .field("image_long_side", &self.image_long_side)
            .finish()
    }
}

/// Backend selection and settings (see the module docs for the environment variables).
#[derive(Debug, Clone, PartialEq)]
pub struct PipelineConfig {
    pub reasoner: ReasonerKind,
    pub reasoner_endpoint: Endpoint,
    pub reasoner_max_tokens: u32,
    pub pointer: PointerKind,
    pub pointer_endpoint: Endpoint,
    pub pointer_concurrency: usize,
    pub call_timeout: Duration,
    pub retries: u32,
    pub retry_base: Duration,
    pub cache: bool,
    pub cache_entries: usize,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        PipelineConfig {
            reasoner: ReasonerKind::Builtin,
            reasoner_endpoint: Endpoint {
                base_url: "https://api.openai.com/v1".into(),
                model: "o3".into(),
                api_key: None,
                image_long_side: 1024,
            },
            reasoner_max_tokens: 8192,
            pointer: PointerKind::Builtin,
            pointer_endpoint: Endpoint {
                base_url: "http://127.0.0.1:8000/v1".into(),
                model: "allenai/Molmo-7B-D-0924".into(),
                api_key: None,
                image_long_side: 1024,
            },
            pointer_concurrency: 8,
            call_timeout: Duration::from_secs(120),
            retries: 3,
            retry_base: Duration::from_millis(500),
            cache: true,
            cache_entries: 512,
        }
    }
}

impl PipelineConfig {
    pub fn from_env() -> Result<Self, ConfigError> {
        Self::from_lookup(|k| std::env::var(k).ok())
    }

    /// Reads the settings through `get` (the environment, or a map in tests).
    pub fn from_lookup(get: impl Fn(&str) -> Option<String>) -> Result<Self, ConfigError> {
        let mut c = PipelineConfig::default();
        let get = |k: &str| {
            get(k)
                .map(|v| v.trim().to_string())
                .filter(|v| !v.is_empty())
        };
        let num = |name: &'static str| -> Result<Option<u64>, ConfigError> {
            get(name)
                .map(|value| {
                    value
                        .parse::<u64>()
                        .map_err(|_| ConfigError::NotWholeNumber { name, value })
                })
                .transpose()
        };
        if let Some(v) = get("CROSSINSTRUCT_REASONER") {
            c.reasoner = match v.to_lowercase().as_str() {
                "builtin" | "built-in" => ReasonerKind::Builtin,
                "openai" => ReasonerKind::Openai,
                _ => return Err(ConfigError::UnknownReasoner(v)),
            };
        }
        if let Some(v) = get("CROSSINSTRUCT_POINTER") {
            c.pointer = match v.to_lowercase().as_str() {
                "builtin" | "built-in" => PointerKind::Builtin,
                "molmo" => PointerKind::Molmo,
                _ => return Err(ConfigError::UnknownPointer(v)),
            };
        }
        if let Some(v) = get("CROSSINSTRUCT_REASONER_BASE_URL") {
            c.reasoner_endpoint.base_url = v;
        }
        if let Some(v) = get("CROSSINSTRUCT_REASONER_MODEL") {
            c.reasoner_endpoint.model = v;
        }
        c.reasoner_endpoint.api_key =
            get("CROSSINSTRUCT_REASONER_API_KEY").or_else(|| get("OPENAI_API_KEY"));
        if let Some(v) = num("CROSSINSTRUCT_REASONER_MAX_TOKENS")? {
            c.reasoner_max_tokens = v.clamp(256, 1_000_000) as u32;
        }
        if let Some(v) = num("CROSSINSTRUCT_REASONER_IMAGE_LONG_SIDE")? {
            c.reasoner_endpoint.image_long_side = v.clamp(64, 8192) as usize;
        }
        if let Some(v) = get("CROSSINSTRUCT_POINTER_BASE_URL") {
            c.pointer_endpoint.base_url = v;
        }
        if let Some(v) = get("CROSSINSTRUCT_POINTER_MODEL") {
            c.pointer_endpoint.model = v;
        }
        c.pointer_endpoint.api_key = get("CROSSINSTRUCT_POINTER_API_KEY");
        if let Some(v) = num("CROSSINSTRUCT_POINTER_IMAGE_LONG_SIDE")? {
            c.pointer_endpoint.image_long_side = v.clamp(64, 8192) as usize;
        }
        if let Some(v) = num("CROSSINSTRUCT_POINTER_CONCURRENCY")? {
            c.pointer_concurrency = v.clamp(1, 256) as usize;
        }
        if let Some(v) = num("CROSSINSTRUCT_CALL_TIMEOUT_SECS")? {
            c.call_timeout = Duration::from_secs(v.clamp(1, 3600));
        }
        if let Some(v) = num("CROSSINSTRUCT_RETRIES")? {
            c.retries = v.min(10) as u32;
        }
        if let Some(v) = num("CROSSINSTRUCT_RETRY_BASE_MS")? {
            c.retry_base = Duration::from_millis(v.min(60_000));
        }
        if let Some(v) = get("CROSSINSTRUCT_CACHE") {
            c.cache = !matches!(v.to_lowercase().as_str(), "0" | "false" | "off" | "no");
        }
        if let Some(v) = num("CROSSINSTRUCT_CACHE_ENTRIES")? {
            c.cache_entries = v.min(1_000_000) as usize;
        }
        for (name, url) in [
            (
                "CROSSINSTRUCT_REASONER_BASE_URL",
                &c.reasoner_endpoint.base_url,
            ),
            (
                "CROSSINSTRUCT_POINTER_BASE_URL",
                &c.pointer_endpoint.base_url,
            ),
        ] {
            if !(url.starts_with("http://") || url.starts_with("https://")) {
                return Err(ConfigError::NotHttpUrl {
                    name,
                    url: url.clone(),
                });
            }
        }
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    #[test]
    fn defaults_are_builtin_and_keys_are_redacted() {
        let c = PipelineConfig::from_lookup(|_| None).unwrap();
        assert_eq!(c.reasoner, ReasonerKind::Builtin);
        assert_eq!(c.pointer, PointerKind::Builtin);
        let env: HashMap<&str, &str> = [
            ("CROSSINSTRUCT_REASONER", "openai"),
            ("OPENAI_API_KEY", "sk-secret"),
        ]
        .into();
        let c = PipelineConfig::from_lookup(|k| env.get(k).map(|v| v.to_string())).unwrap();
        assert_eq!(c.reasoner, ReasonerKind::Openai);
        assert_eq!(c.reasoner_endpoint.api_key.as_deref(), Some("sk-secret"));
        assert!(!format!("{c:?}").contains("sk-secret"));
        let bad: HashMap<&str, &str> = [("CROSSINSTRUCT_POINTER", "sam")].into();
        assert!(PipelineConfig::from_lookup(|k| bad.get(k).map(|v| v.to_string())).is_err());
    }

    #[test]
    fn a_setting_that_cannot_be_used_is_named_with_what_it_was_given() {
        let refused = |key: &str, value: &str| {
            PipelineConfig::from_lookup(|k| (k == key).then(|| value.to_string()))
                .unwrap_err()
                .to_string()
        };
        assert_eq!(
            refused("CROSSINSTRUCT_RETRIES", " three "),
            "CROSSINSTRUCT_RETRIES must be a whole number, got \"three\""
        );
        assert_eq!(
            refused("CROSSINSTRUCT_REASONER", "claude"),
            "CROSSINSTRUCT_REASONER must be builtin or openai, got \"claude\""
        );
        assert_eq!(
            refused("CROSSINSTRUCT_POINTER", "sam"),
            "CROSSINSTRUCT_POINTER must be builtin or molmo, got \"sam\""
        );
        assert_eq!(
            refused("CROSSINSTRUCT_POINTER_BASE_URL", "ftp://host"),
            "CROSSINSTRUCT_POINTER_BASE_URL must start with http:// or https://, got \"ftp://host\""
        );
    }
}
