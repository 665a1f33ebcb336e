//! Where the LLM server is and how to ask it: [`LlmConfig`], built from defaults or from the
//! usual environment variables, and [`ApiKey`], a secret that never prints.

use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// OpenAI's own endpoint, used when `OPENAI_BASE_URL` is not set.
pub const DEFAULT_BASE_URL: &str = "https://api.openai.com/v1";
/// The model the paper used.
pub const DEFAULT_MODEL: &str = "gpt-4o";
/// OpenAI accepts at most 20 alternatives per token; so do llama.cpp and vLLM by default.
pub const MAX_TOP_LOGPROBS: u8 = 20;

/// Environment variables [`LlmConfig::from_env`] reads.
pub const ENV_BASE_URL: &str = "OPENAI_BASE_URL";
pub const ENV_MODEL: &str = "LAMS_MODEL";
pub const ENV_API_KEY: &str = "OPENAI_API_KEY";
pub const ENV_API_KEY_FILE: &str = "LAMS_API_KEY_FILE";

/// An API key. `Debug` and `Display` print `***`, so the key cannot end up in a log line or an
/// error message by accident; [`ApiKey::expose`] is the one way to read it.
#[derive(Clone, PartialEq, Eq)]
pub struct ApiKey(String);

impl ApiKey {
    /// Takes the key as given, minus surrounding whitespace (key files end with a newline).
    /// Fails if nothing is left or the key has characters an HTTP header cannot carry.
    pub fn new(key: impl Into<String>) -> Result<ApiKey, ConfigError> {
        let key = key.into();
        let trimmed = key.trim();
        if trimmed.is_empty() {
            return Err(ConfigError::EmptyKey);
        }
        if !trimmed.bytes().all(|b| b.is_ascii_graphic()) {
            return Err(ConfigError::KeyNotPrintable);
        }
        Ok(ApiKey(trimmed.to_owned()))
    }

    /// Reads a key from a file holding only the key (surrounding whitespace is ignored).
    pub fn from_file(path: &Path) -> Result<ApiKey, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::KeyFile {
            path: path.to_owned(),
            reason: e.to_string(),
        })?;
        ApiKey::new(text).map_err(|e| ConfigError::KeyFile {
            path: path.to_owned(),
            reason: e.to_string(),
        })
    }

    /// The key itself, for the `Authorization` header and nothing else.
    pub fn expose(&self) -> &str {
        &self.0
    }
}

impl fmt::Debug for ApiKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("***")
    }
}

impl fmt::Display for ApiKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("***")
    }
}

/// How to reach and ask an OpenAI-compatible chat server.
#[derive(Debug, Clone, PartialEq)]
pub struct LlmConfig {
    /// The API root, up to and including `/v1` (`http://127.0.0.1:8080/v1` for llama-server,
    /// `http://127.0.0.1:11434/v1` for Ollama); `/chat/completions` is appended.
    pub base_url: String,
    pub model: String,
    /// Sent as `Authorization: Bearer …` when present.
    pub api_key: Option<ApiKey>,
    pub temperature: f64,
    /// Alternatives per token; capped at [`MAX_TOP_LOGPROBS`] when the request is built.
    pub top_logprobs: u8,
    pub max_tokens: u32,
    pub connect_timeout: Duration,
    /// The whole of one attempt: connecting, waiting and reading the body.
    pub request_timeout: Duration,
    /// Attempts after the first one, for 429, 5xx and connection failures.
    pub max_retries: u32,
    /// The first backoff; it doubles with each retry, up to `max_backoff`.
    pub backoff: Duration,
    pub max_backoff: Duration,
    /// A `Retry-After` longer than this is not waited out: the call fails at once, saying so.
    pub max_retry_after: Duration,
    /// A response body longer than this is an error.
    pub max_body_bytes: usize,
    /// Constrain the answer with a JSON schema (`response_format`), see [`super::answer_schema`].
    pub json_schema: bool,
    /// llama.cpp's server slots: predictions ask slot 0 and rule writes slot 1 (`id_slot`), so
    /// a prediction never queues behind a rule write and each kind keeps its prompt cache.
    /// Only for a llama-server started with at least two slots (`--parallel 2`, as
    /// `scripts/local-llm.sh` does); other servers may refuse the field.
    pub llama_slots: bool,
    /// Send prediction prompts ahead of time (new rules; the state the arm is coming to rest
    /// in), a request for one token, so that the next prediction finds them in the server's
    /// prompt cache (see [`super::predict::warm`]).
    pub warm_cache: bool,
    /// The schema's form of a group's value (with `json_schema`).
    pub answer_form: super::schema::AnswerForm,
}

impl Default for LlmConfig {
    fn default() -> Self {
        LlmConfig {
            base_url: DEFAULT_BASE_URL.to_owned(),
            model: DEFAULT_MODEL.to_owned(),
            api_key: None,
            temperature: 0.0,
            top_logprobs: MAX_TOP_LOGPROBS,
            max_tokens: 120,
            connect_timeout: Duration::from_secs(3),
            request_timeout: Duration::from_secs(20),
            max_retries: 2,
            backoff: Duration::from_millis(250),
            max_backoff: Duration::from_secs(4),
            max_retry_after: Duration::from_secs(10),
            max_body_bytes: 4 * 1024 * 1024,
            json_schema: false,
            llama_slots: false,
            warm_cache: false,
            answer_form: super::schema::AnswerForm::Full,
        }
    }
}

impl LlmConfig {
    /// Defaults overridden by the process environment: `OPENAI_BASE_URL`, `LAMS_MODEL`, and
    /// the key from `OPENAI_API_KEY` or the file named by `LAMS_API_KEY_FILE`. A key is
    /// required unless the server is on loopback.
    pub fn from_env() -> Result<LlmConfig, ConfigError> {
        LlmConfig::from_lookup(|name| std::env::var(name).ok())
    }

    /// [`LlmConfig::from_env`] with the environment given as a function, for tests and for
    /// config files that carry the same names.
    pub fn from_lookup(lookup: impl Fn(&str) -> Option<String>) -> Result<LlmConfig, ConfigError> {
        let get = |name: &str| lookup(name).filter(|v| !v.trim().is_empty());
        let mut cfg = LlmConfig::default();
        if let Some(url) = get(ENV_BASE_URL) {
            cfg.base_url = url.trim().trim_end_matches('/').to_owned();
        }
        if let Some(model) = get(ENV_MODEL) {
            cfg.model = model.trim().to_owned();
        }
        cfg.api_key = match (get(ENV_API_KEY), get(ENV_API_KEY_FILE)) {
            (Some(key), _) => Some(ApiKey::new(key)?),
            (None, Some(path)) => Some(ApiKey::from_file(Path::new(path.trim()))?),
            (None, None) => None,
        };
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks the base URL and that a remote server has a key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let url = reqwest::Url::parse(&self.base_url).map_err(|e| ConfigError::BadBaseUrl {
            url: self.base_url.clone(),
            reason: e.to_string(),
        })?;
        if !matches!(url.scheme(), "http" | "https") {
            return Err(ConfigError::BadBaseUrl {
                url: self.base_url.clone(),
                reason: format!("the scheme must be http or https, not {}", url.scheme()),
            });
        }
        if self.api_key.is_none() && !is_loopback(&url) {
            return Err(ConfigError::MissingKey {
                base_url: self.base_url.clone(),
            });
        }
        Ok(())
    }

    /// `{base_url}/chat/completions` (a base URL that already ends so is taken as it is).
    pub fn chat_url(&self) -> String {
        let base = self.base_url.trim_end_matches('/');
        if base.ends_with("/chat/completions") {
            base.to_owned()
        } else {
            format!("{base}/chat/completions")
        }
    }
}

/// Whether the URL names this machine (no key is needed for a local server).
pub fn is_loopback(url: &reqwest::Url) -> bool {
    let Some(host) = url.host_str() else {
        return false;
    };
    let host = host.trim_start_matches('[').trim_end_matches(']');
    host.eq_ignore_ascii_case("localhost")
        || host
            .parse::<std::net::IpAddr>()
            .is_ok_and(|ip| ip.is_loopback())
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ConfigError {
    #[error(
        "no API key for the LLM server at {base_url}: set OPENAI_API_KEY, or LAMS_API_KEY_FILE \
         to a file holding the key, or point OPENAI_BASE_URL at a local server"
    )]
    MissingKey { base_url: String },
    #[error("the API key is empty")]
    EmptyKey,
    #[error("the API key has spaces or non-ASCII characters; an HTTP header cannot carry it")]
    KeyNotPrintable,
    #[error("cannot read the API key file {}: {reason}", path.display())]
    KeyFile { path: PathBuf, reason: String },
    #[error(
        "OPENAI_BASE_URL {url:?} is not a usable URL ({reason}); expected e.g. http://127.0.0.1:8080/v1"
    )]
    BadBaseUrl { url: String, reason: String },
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn env(pairs: &[(&str, &str)]) -> impl Fn(&str) -> Option<String> {
        let map: HashMap<String, String> = pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        move |k| map.get(k).cloned()
    }

    #[test]
    fn key_never_prints() {
        let key = ApiKey::new("sk-secret-123\n").unwrap();
        assert_eq!(key.expose(), "sk-secret-123");
        assert_eq!(format!("{key}"), "***");
        assert_eq!(format!("{key:?}"), "***");
        let cfg = LlmConfig {
            api_key: Some(key),
            ..LlmConfig::default()
        };
        assert!(!format!("{cfg:?}").contains("secret"));
    }

    #[test]
    fn loopback_needs_no_key_but_remote_does() {
        let cfg = LlmConfig::from_lookup(env(&[
            ("OPENAI_BASE_URL", "http://127.0.0.1:8080/v1/"),
            ("LAMS_MODEL", "qwen2.5-7b"),
        ]))
        .unwrap();
        assert_eq!(cfg.base_url, "http://127.0.0.1:8080/v1");
        assert_eq!(cfg.chat_url(), "http://127.0.0.1:8080/v1/chat/completions");
        let full = LlmConfig {
            base_url: "http://127.0.0.1:8080/v1/chat/completions".into(),
            ..LlmConfig::default()
        };
        assert_eq!(full.chat_url(), "http://127.0.0.1:8080/v1/chat/completions");
        assert_eq!(cfg.model, "qwen2.5-7b");
        assert!(cfg.api_key.is_none());
        for local in ["http://localhost:11434/v1", "http://[::1]:8000/v1"] {
            assert!(LlmConfig::from_lookup(env(&[("OPENAI_BASE_URL", local)])).is_ok());
        }
        let err = LlmConfig::from_lookup(env(&[])).unwrap_err();
        assert!(matches!(err, ConfigError::MissingKey { .. }));
        assert!(err.to_string().contains("OPENAI_API_KEY"));
        let cfg = LlmConfig::from_lookup(env(&[("OPENAI_API_KEY", "sk-x")])).unwrap();
        assert_eq!(cfg.model, DEFAULT_MODEL);
        assert_eq!(cfg.api_key.unwrap().expose(), "sk-x");
    }

    #[test]
    fn key_file_is_read_and_its_errors_name_the_file_not_the_key() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("key");
        std::fs::write(&path, "sk-from-file\n").unwrap();
        let cfg =
            LlmConfig::from_lookup(env(&[("LAMS_API_KEY_FILE", path.to_str().unwrap())])).unwrap();
        assert_eq!(cfg.api_key.unwrap().expose(), "sk-from-file");

        let missing = dir.path().join("nope");
        let err = LlmConfig::from_lookup(env(&[("LAMS_API_KEY_FILE", missing.to_str().unwrap())]))
            .unwrap_err();
        assert!(err.to_string().contains("nope"), "{err}");

        std::fs::write(&path, "sk with space").unwrap();
        let err = ApiKey::from_file(&path).unwrap_err();
        assert!(!err.to_string().contains("sk with"), "{err}");
    }

    #[test]
    fn bad_base_url_is_explained() {
        let err =
            LlmConfig::from_lookup(env(&[("OPENAI_BASE_URL", "127.0.0.1:8080")])).unwrap_err();
        assert!(matches!(err, ConfigError::BadBaseUrl { .. }), "{err}");
        let err = LlmConfig::from_lookup(env(&[("OPENAI_BASE_URL", "not a url")])).unwrap_err();
        assert!(
            err.to_string().contains("http://127.0.0.1:8080/v1"),
            "{err}"
        );
    }
}
