//! Why an LLM call failed: one error type for the HTTP client and the response reader, with
//! messages that say what went wrong and what to try, and never hold the API key.

use super::config::ConfigError;
use std::time::Duration;

/// Why a chat call failed. Messages name the server and say what to try; none holds the key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LlmError {
    #[error("LLM configuration: {0}")]
    Config(#[from] ConfigError),
    #[error("cannot set up the HTTP client: {reason}")]
    Client { reason: String },
    #[error(
        "cannot connect to the LLM server at {url} ({reason}) after {attempts} attempt(s); \
         is the server running, and is OPENAI_BASE_URL right?"
    )]
    Connect {
        url: String,
        reason: String,
        attempts: u32,
    },
    #[error(
        "the LLM server at {url} did not answer within {after:?}; raise the request timeout, \
         or use a smaller or faster model"
    )]
    Timeout { url: String, after: Duration },
    #[error(
        "lost the connection to the LLM server at {url} ({reason}) after {attempts} attempt(s)"
    )]
    Transport {
        url: String,
        reason: String,
        attempts: u32,
    },
    #[error("the LLM server answered HTTP {status}{}: {excerpt}", status_hint(*status))]
    Status {
        status: u16,
        /// The start of the response body, key redacted.
        excerpt: String,
        attempts: u32,
    },
    #[error(
        "the LLM server is still rate limiting (HTTP 429) after {attempts} attempt(s){}; wait a \
         little, or lower the request rate",
        retry_after.map(|d| format!(", it asks to wait {}s", d.as_secs_f64().ceil())).unwrap_or_default()
    )]
    RateLimited {
        attempts: u32,
        retry_after: Option<Duration>,
    },
    #[error(
        "the LLM server's answer is larger than {}; no chat completion of ours is that big \
         (is max_tokens far too high, or the base URL wrong?)",
        human_bytes(*limit)
    )]
    BodyTooLarge { limit: usize },
    #[error("the LLM server's answer is not chat-completions JSON: {reason}")]
    MalformedJson { reason: String },
    #[error(
        "the LLM server's answer has no choices{}",
        message.as_ref().map(|m| format!(": {m}")).unwrap_or_default()
    )]
    NoChoices { message: Option<String> },
}

fn human_bytes(n: usize) -> String {
    match n {
        n if n >= 1 << 20 && n % (1 << 20) == 0 => format!("{} MiB", n >> 20),
        n if n >= 1 << 10 && n % (1 << 10) == 0 => format!("{} KiB", n >> 10),
        n => format!("{n} bytes"),
    }
}

fn status_hint(status: u16) -> &'static str {
    match status {
        401 | 403 => " (check the API key)",
        404 => " (check OPENAI_BASE_URL, it should end in /v1, and the model name)",
        400 | 422 => " (the server rejected the request; does it support logprobs and this model?)",
        429 => " (rate limited or out of quota)",
        s if s >= 500 => " (a server error; it persisted through the retries)",
        _ => "",
    }
}

/// Characters of a server's error body kept in an error message.
const EXCERPT_CHARS: usize = 200;

/// The first [`EXCERPT_CHARS`] characters of `s`, control characters flattened to spaces.
pub(crate) fn excerpt(s: &str) -> String {
    let mut out: String = s
        .chars()
        .take(EXCERPT_CHARS)
        .map(|c| if c.is_control() { ' ' } else { c })
        .collect();
    if s.chars().nth(EXCERPT_CHARS).is_some() {
        out.push('…');
    }
    out.trim().to_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn excerpts_are_short_and_flat() {
        let long = "x\n".repeat(500);
        let e = excerpt(&long);
        assert!(e.chars().count() <= EXCERPT_CHARS + 1);
        assert!(!e.contains('\n'));
    }
}

/// Why a run has no LLM client (LLM methods then keep their mode and say why).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NoLlm {
    /// The settings do not make a client (no key for a cloud server, a bad URL, …).
    #[error("{reason}")]
    Settings { reason: String },
    /// `$LAMS_LOCAL_LLM_PORT` is set to something that is not a port.
    #[error("{variable}={value:?} is not a port number")]
    LocalPort {
        variable: &'static str,
        value: String,
    },
    /// `--llm local` names an address that is not on this machine.
    #[error("{url} is not a loopback address")]
    NotLoopback { url: String },
    /// `--llm local`, and nothing listens there.
    #[error(
        "no local LLM answers at {url} ({reason}); start it with `bash scripts/local-llm.sh start`"
    )]
    LocalNotListening { url: String, reason: String },
}

impl NoLlm {
    pub fn settings(e: impl std::fmt::Display) -> NoLlm {
        NoLlm::Settings {
            reason: e.to_string(),
        }
    }
}
