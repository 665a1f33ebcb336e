//! The HTTP side of the LLM link: `POST {base_url}/chat/completions` to any OpenAI-compatible
//! server (OpenAI, vLLM, llama.cpp's llama-server, Ollama's `/v1`), asking for token
//! log-probabilities. Bounded retries with exponential backoff on 429, 5xx and connection
//! failures (honouring `Retry-After`), a cap on the response size, and errors that say what
//! went wrong and what to do — never with the API key in them.

use super::completion::Completion;
use super::config::{ConfigError, LlmConfig, MAX_TOP_LOGPROBS, is_loopback};
use super::error::{LlmError, excerpt};
use super::schema::answer_response_format;
use reqwest::StatusCode;
use reqwest::header::{AUTHORIZATION, CONTENT_TYPE, HeaderMap, HeaderValue, RETRY_AFTER};
use serde::Serialize;
use serde_json::{Value, json};
use std::time::{Duration, Instant, SystemTime};

/// Who says a chat message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    System,
    User,
    Assistant,
}

/// One chat message of a request.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Message {
    pub role: Role,
    pub content: String,
}

impl Message {
    pub fn system(content: impl Into<String>) -> Message {
        Message {
            role: Role::System,
            content: content.into(),
        }
    }

    pub fn user(content: impl Into<String>) -> Message {
        Message {
            role: Role::User,
            content: content.into(),
        }
    }

    pub fn assistant(content: impl Into<String>) -> Message {
        Message {
            role: Role::Assistant,
            content: content.into(),
        }
    }
}

/// Bytes of an error body read at most: enough for the excerpt, never a flood.
const ERROR_BODY_BYTES: usize = 16 * 1024;

/// A chat client for one server and model. Cheap to clone (the connection pool is shared).
#[derive(Debug, Clone)]
pub struct LlmClient {
    http: reqwest::Client,
    config: LlmConfig,
    url: reqwest::Url,
}

/// How an attempt failed, and whether another attempt may help.
struct Failure {
    error: LlmError,
    retry: Retry,
}

enum Retry {
    No,
    /// Retry, after the server's `Retry-After` if it gave one, else after the backoff.
    Yes(Option<Duration>),
}

/// With [`LlmConfig::llama_slots`]: the llama-server slot of mode predictions, and of rule
/// writes (the plain calls).
pub const PREDICTION_SLOT: u32 = 0;
pub const RULES_SLOT: u32 = 1;

impl LlmClient {
    /// Checks the configuration and builds the HTTP client.
    pub fn new(config: LlmConfig) -> Result<LlmClient, LlmError> {
        config.validate()?;
        let url = reqwest::Url::parse(&config.chat_url()).map_err(|e| {
            LlmError::Config(ConfigError::BadBaseUrl {
                url: config.base_url.clone(),
                reason: e.to_string(),
            })
        })?;
        install_crypto_provider();
        let mut headers = HeaderMap::new();
        headers.insert(CONTENT_TYPE, HeaderValue::from_static("application/json"));
        if let Some(key) = &config.api_key {
            let mut value = HeaderValue::from_str(&format!("Bearer {}", key.expose()))
                .map_err(|_| LlmError::Config(ConfigError::KeyNotPrintable))?;
            // Keeps the value out of reqwest's and hyper's debug output.
            value.set_sensitive(true);
            headers.insert(AUTHORIZATION, value);
        }
        let mut builder = reqwest::Client::builder()
            .default_headers(headers)
            .user_agent(concat!("lams/", env!("CARGO_PKG_VERSION")))
            .connect_timeout(config.connect_timeout)
            .timeout(config.request_timeout);
        if is_loopback(&url) {
            // A local server is never reached through a proxy from the environment.
            builder = builder.no_proxy();
        }
        let http = builder.build().map_err(|e| LlmError::Client {
            reason: error_chain(&e),
        })?;
        Ok(LlmClient { http, config, url })
    }

    pub fn config(&self) -> &LlmConfig {
        &self.config
    }

    /// The body of a mode-prediction request: log-probabilities on, the answer schema as
    /// `response_format` when `json_schema` is set.
    pub fn prediction_body(&self, messages: &[Message]) -> Value {
        let mut body = json!({
            "model": self.config.model,
            "messages": messages,
            "temperature": self.config.temperature,
            "max_tokens": self.config.max_tokens,
            "logprobs": true,
            "top_logprobs": self.config.top_logprobs.min(MAX_TOP_LOGPROBS),
            "stream": false,
        });
        if self.config.json_schema {
            body["response_format"] = answer_response_format(self.config.answer_form);
        }
        if self.config.llama_slots {
            body["id_slot"] = json!(PREDICTION_SLOT);
        }
        body
    }

    /// The body of a plain request (rule writing): no log-probabilities, no schema.
    pub fn plain_body(&self, messages: &[Message], max_tokens: u32) -> Value {
        self.text_body(messages, max_tokens, RULES_SLOT)
    }

    /// The body of a cache-warming request: a prediction's messages, one token, no
    /// log-probabilities and no schema, in the predictions' slot (with `llama_slots`), so that
    /// the server keeps the prompt in the cache the next prediction is served from.
    pub fn warm_body(&self, messages: &[Message]) -> Value {
        self.text_body(messages, 1, PREDICTION_SLOT)
    }

    /// A request for text alone, in llama-server slot `slot` with `llama_slots`.
    fn text_body(&self, messages: &[Message], max_tokens: u32, slot: u32) -> Value {
        let mut body = json!({
            "model": self.config.model,
            "messages": messages,
            "temperature": self.config.temperature,
            "max_tokens": max_tokens,
            "stream": false,
        });
        if self.config.llama_slots {
            body["id_slot"] = json!(slot);
        }
        body
    }

    /// Asks for the next mode: the answer with its token log-probabilities. Dropping the
    /// future cancels the call (and any wait between retries).
    pub async fn complete(&self, messages: &[Message]) -> Result<Completion, LlmError> {
        self.send(&self.prediction_body(messages)).await
    }

    /// Asks for free text (the rule writer's call).
    pub async fn complete_plain(
        &self,
        messages: &[Message],
        max_tokens: u32,
    ) -> Result<Completion, LlmError> {
        self.send(&self.plain_body(messages, max_tokens)).await
    }

    /// Posts a request body, retrying as configured.
    pub async fn send(&self, body: &Value) -> Result<Completion, LlmError> {
        self.send_retrying(body, self.config.max_retries).await
    }

    /// Posts a request body once: for a request whose failure costs nothing (a warming).
    pub async fn send_once(&self, body: &Value) -> Result<Completion, LlmError> {
        self.send_retrying(body, 0).await
    }

    async fn send_retrying(&self, body: &Value, max_retries: u32) -> Result<Completion, LlmError> {
        let body = serde_json::to_vec(body).map_err(|e| LlmError::Client {
            reason: format!("cannot encode the request: {e}"),
        })?;
        let start = Instant::now();
        let mut attempts = 0;
        loop {
            attempts += 1;
            let failure = match self.attempt(&body).await {
                Ok(mut completion) => {
                    completion.latency = start.elapsed();
                    completion.attempts = attempts;
                    return Ok(completion);
                }
                Err(f) => f,
            };
            let hint = match failure.retry {
                Retry::No => return Err(with_attempts(failure.error, attempts)),
                Retry::Yes(hint) => hint,
            };
            if attempts > max_retries {
                return Err(with_attempts(failure.error, attempts));
            }
            let wait = match hint {
                // Waiting longer than the cap would stall the user; say so instead.
                Some(d) if d > self.config.max_retry_after => {
                    return Err(with_attempts(failure.error, attempts));
                }
                Some(d) => d,
                None => backoff(&self.config, attempts),
            };
            tracing::debug!(attempt = attempts, ?wait, error = %failure.error, "LLM call failed, retrying");
            tokio::time::sleep(wait).await;
        }
    }

    async fn attempt(&self, body: &[u8]) -> Result<Completion, Failure> {
        let response = self
            .http
            .post(self.url.clone())
            .body(body.to_vec())
            .send()
            .await
            .map_err(|e| self.transport_failure(e))?;
        let status = response.status();
        if status.is_success() {
            let bytes = self
                .read_limited(response, self.config.max_body_bytes)
                .await?;
            return Completion::from_json(&bytes).map_err(|error| Failure {
                error,
                retry: Retry::No,
            });
        }
        let retry_after = retry_after(response.headers());
        let mut text =
            String::from_utf8_lossy(&read_prefix(response, ERROR_BODY_BYTES).await).into_owned();
        if let Some(key) = &self.config.api_key {
            text = text.replace(key.expose(), "***");
        }
        // OpenAI answers 429 for an exhausted quota too; waiting does not help there.
        if status == StatusCode::TOO_MANY_REQUESTS && !text.contains("insufficient_quota") {
            return Err(Failure {
                error: LlmError::RateLimited {
                    attempts: 1,
                    retry_after,
                },
                retry: Retry::Yes(retry_after),
            });
        }
        Err(Failure {
            error: LlmError::Status {
                status: status.as_u16(),
                excerpt: excerpt(&text),
                attempts: 1,
            },
            retry: if status.is_server_error() {
                Retry::Yes(retry_after)
            } else {
                Retry::No
            },
        })
    }

    /// Reads the body, failing once it passes `limit` bytes (by `Content-Length` up front, or
    /// while streaming when the server sends none).
    async fn read_limited(
        &self,
        mut response: reqwest::Response,
        limit: usize,
    ) -> Result<Vec<u8>, Failure> {
        let too_large = |error| Failure {
            error,
            retry: Retry::No,
        };
        let mut body = LimitedBody::new(response.content_length(), limit).map_err(too_large)?;
        while let Some(chunk) = response
            .chunk()
            .await
            .map_err(|e| self.transport_failure(e))?
        {
            body.push(&chunk).map_err(too_large)?;
        }
        Ok(body.into_bytes())
    }

    fn transport_failure(&self, e: reqwest::Error) -> Failure {
        let url = self.config.base_url.clone();
        let reason = error_chain(&e);
        if e.is_connect() {
            Failure {
                error: LlmError::Connect {
                    url,
                    reason,
                    attempts: 1,
                },
                retry: Retry::Yes(None),
            }
        } else if e.is_timeout() {
            // The server may still be working on it; another attempt would double the wait.
            Failure {
                error: LlmError::Timeout {
                    url,
                    after: self.config.request_timeout,
                },
                retry: Retry::No,
            }
        } else {
            // The connection broke before an answer (reset, closed early): worth a retry.
            let before_answer = e.is_request();
            Failure {
                error: LlmError::Transport {
                    url,
                    reason,
                    attempts: 1,
                },
                retry: if before_answer {
                    Retry::Yes(None)
                } else {
                    Retry::No
                },
            }
        }
    }
}

/// Sets the final attempt count.
fn with_attempts(error: LlmError, n: u32) -> LlmError {
    match error {
        LlmError::RateLimited { retry_after, .. } => LlmError::RateLimited {
            attempts: n,
            retry_after,
        },
        LlmError::Status {
            status, excerpt, ..
        } => LlmError::Status {
            status,
            excerpt,
            attempts: n,
        },
        LlmError::Connect { url, reason, .. } => LlmError::Connect {
            url,
            reason,
            attempts: n,
        },
        LlmError::Transport { url, reason, .. } => LlmError::Transport {
            url,
            reason,
            attempts: n,
        },
        other => other,
    }
}

/// A response body as its chunks arrive, refused once it passes `limit` bytes: by its
/// `Content-Length` up front, or while it streams (a server that sends no length, or a wrong
/// one). Nothing is set aside from the length the server claims.
#[derive(Debug)]
pub struct LimitedBody {
    bytes: Vec<u8>,
    limit: usize,
}

impl LimitedBody {
    pub fn new(content_length: Option<u64>, limit: usize) -> Result<LimitedBody, LlmError> {
        if content_length.is_some_and(|n| n > limit as u64) {
            return Err(LlmError::BodyTooLarge { limit });
        }
        Ok(LimitedBody {
            bytes: Vec::new(),
            limit,
        })
    }

    /// The next chunk; an error once the body would pass the limit.
    pub fn push(&mut self, chunk: &[u8]) -> Result<(), LlmError> {
        if self.bytes.len() + chunk.len() > self.limit {
            return Err(LlmError::BodyTooLarge { limit: self.limit });
        }
        self.bytes.extend_from_slice(chunk);
        Ok(())
    }

    pub fn into_bytes(self) -> Vec<u8> {
        self.bytes
    }
}

/// Up to `limit` bytes of an error body, for its excerpt; the rest is never read.
async fn read_prefix(mut response: reqwest::Response, limit: usize) -> Vec<u8> {
    let mut body = Vec::new();
    while body.len() < limit {
        match response.chunk().await {
            Ok(Some(chunk)) => {
                body.extend_from_slice(&chunk[..chunk.len().min(limit - body.len())])
            }
            _ => break,
        }
    }
    body
}

/// The wait before retry `n` (1-based): `backoff · 2^(n-1)`, at most `max_backoff`.
fn backoff(config: &LlmConfig, n: u32) -> Duration {
    let factor = 2u32.saturating_pow(n.saturating_sub(1));
    config
        .backoff
        .saturating_mul(factor)
        .min(config.max_backoff)
}

/// `Retry-After` as seconds or as an HTTP date.
fn retry_after(headers: &HeaderMap) -> Option<Duration> {
    let value = headers.get(RETRY_AFTER)?.to_str().ok()?.trim();
    if let Ok(secs) = value.parse::<f64>() {
        return (secs.is_finite() && secs >= 0.0).then(|| Duration::from_secs_f64(secs.min(1e6)));
    }
    let when = httpdate::parse_http_date(value).ok()?;
    Some(
        when.duration_since(SystemTime::now())
            .unwrap_or(Duration::ZERO),
    )
}

/// The cause of a reqwest error, for a message: reqwest's own text ("error sending request
/// for url …") does not say that the connection was refused, its innermost sources do.
fn error_chain(e: &reqwest::Error) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut current = std::error::Error::source(e);
    while let Some(err) = current {
        parts.push(err.to_string());
        current = err.source();
    }
    if parts.is_empty() {
        parts.push(e.to_string());
    }
    // The last two levels are the specific ones ("tcp connect error: Connection refused").
    let start = parts.len().saturating_sub(2);
    excerpt(&parts[start..].join(": "))
}

/// reqwest is built without a crypto provider (so aws-lc's C build stays out); rustls needs
/// one installed before the first client. An application that installed its own keeps it.
// rustls 0.23.48 deprecates ring's provider for lacking post-quantum key exchange; classic
// TLS 1.3 is enough for talking to an LLM API, and aws-lc would double the build time here.
#[allow(deprecated)]
fn install_crypto_provider() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = rustls::crypto::ring::default_provider().install_default();
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The runtime spawns calls on tokio and shares one client between tasks.
    #[allow(dead_code)]
    fn calls_can_be_spawned(client: &LlmClient, messages: &[Message]) {
        fn is_send<T: Send>(_: &T) {}
        fn is_shared<T: Send + Sync + Clone + 'static>() {}
        is_send(&client.complete(messages));
        is_send(&client.complete_plain(messages, 10));
        is_shared::<LlmClient>();
        is_shared::<LlmError>();
    }

    #[test]
    fn backoff_doubles_up_to_the_cap() {
        let cfg = LlmConfig {
            backoff: Duration::from_millis(100),
            max_backoff: Duration::from_millis(350),
            ..LlmConfig::default()
        };
        let waits: Vec<u128> = (1..=4).map(|n| backoff(&cfg, n).as_millis()).collect();
        assert_eq!(waits, [100, 200, 350, 350]);
        assert_eq!(backoff(&cfg, 100).as_millis(), 350);
    }

    #[test]
    fn retry_after_reads_seconds_and_dates() {
        let mut h = HeaderMap::new();
        h.insert(RETRY_AFTER, HeaderValue::from_static("2"));
        assert_eq!(retry_after(&h), Some(Duration::from_secs(2)));
        let later = httpdate::fmt_http_date(SystemTime::now() + Duration::from_secs(30));
        h.insert(RETRY_AFTER, HeaderValue::from_str(&later).unwrap());
        let d = retry_after(&h).unwrap();
        assert!(
            d > Duration::from_secs(27) && d <= Duration::from_secs(30),
            "{d:?}"
        );
        h.insert(RETRY_AFTER, HeaderValue::from_static("soon"));
        assert_eq!(retry_after(&h), None);
        h.insert(RETRY_AFTER, HeaderValue::from_static("-3"));
        assert_eq!(retry_after(&h), None);
    }

    #[test]
    fn prediction_body_caps_top_logprobs_and_carries_the_schema() {
        let cfg = LlmConfig {
            base_url: "http://127.0.0.1:9/v1".into(),
            top_logprobs: 50,
            json_schema: true,
            ..LlmConfig::default()
        };
        let client = LlmClient::new(cfg).unwrap();
        let body = client.prediction_body(&[Message::system("s"), Message::user("u")]);
        assert_eq!(body["top_logprobs"], 20);
        assert_eq!(body["logprobs"], true);
        assert_eq!(body["messages"][1]["role"], "user");
        assert_eq!(body["response_format"]["json_schema"]["strict"], true);
        assert_eq!(
            body["response_format"]["json_schema"]["schema"],
            super::super::answer_schema()
        );
        let plain = client.plain_body(&[Message::user("u")], 300);
        assert!(plain.get("logprobs").is_none() && plain.get("response_format").is_none());
    }
}
