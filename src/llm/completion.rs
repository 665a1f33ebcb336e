//! One chat answer with its token log-probabilities, normalised from whatever shape the server
//! sent: OpenAI and vLLM (`logprob`, `top_logprobs`, unlisted tokens at -9999), llama.cpp's
//! server (the same, or linear `prob` / `top_probs` with `post_sampling_probs`) and Ollama
//! (`bytes` or `top_logprobs` missing). Parsing walks a `serde_json::Value`, so a missing or
//! oddly typed field is skipped instead of failing the whole answer.

use super::error::LlmError;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::time::Duration;

/// One generated token: its text, its natural-log probability and the alternatives the server
/// listed at that position (natural-log probabilities too, best first as the server sent them).
#[derive(Debug, Clone, PartialEq)]
pub struct TokenLogprob {
    pub token: String,
    /// `ln p`; `f64::NEG_INFINITY` for probability 0 (OpenAI's -9999 marker, or `prob: 0`),
    /// `f64::NAN` when the server gave none for this token.
    pub logprob: f64,
    pub top: Vec<(String, f64)>,
}

impl TokenLogprob {
    /// The linear probability, 0 when unknown.
    pub fn prob(&self) -> f64 {
        to_prob(self.logprob)
    }
}

/// Linear probability of a natural-log probability; NaN (unknown) counts as 0.
pub fn to_prob(logprob: f64) -> f64 {
    if logprob.is_nan() {
        0.0
    } else {
        logprob.exp().min(1.0)
    }
}

/// Token counts as the server reported them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Usage {
    pub prompt_tokens: u32,
    pub completion_tokens: u32,
    pub total_tokens: u32,
    /// Prompt tokens served from the server's prompt cache: OpenAI's
    /// `prompt_tokens_details.cached_tokens`, else llama.cpp's `timings.cache_n`.
    pub cached_tokens: Option<u32>,
}

/// A chat answer.
#[derive(Debug, Clone, PartialEq)]
pub struct Completion {
    /// The message content (or, if the server left it empty, the tokens joined).
    pub text: String,
    /// Empty when the server sent no log-probabilities.
    pub tokens: Vec<TokenLogprob>,
    /// `"stop"`, `"length"` (cut off at `max_tokens`), …
    pub finish_reason: Option<String>,
    pub usage: Option<Usage>,
    /// From the first attempt's start to the answer's last byte, retries and waits included.
    pub latency: Duration,
    /// HTTP attempts made, 1 when the first one succeeded.
    pub attempts: u32,
    /// llama.cpp's `timings` object (prompt and generation speed, `cache_n`), as sent.
    pub server_timings: Option<Value>,
}

/// OpenAI's marker for "not in the top list"; anything this low is probability 0.
const UNLISTED: f64 = -9999.0;

impl Completion {
    /// Parses a chat-completions response body. Latency and attempts are left at zero for the
    /// caller to fill in.
    pub fn from_json(body: &[u8]) -> Result<Completion, LlmError> {
        // The common, well-formed shape parses straight into borrowed structs (several times
        // faster than a `Value` walk); anything it does not fit goes the tolerant way.
        if let Some(c) = fast::parse(body) {
            return Ok(c);
        }
        let root: Value = serde_json::from_slice(body).map_err(|e| LlmError::MalformedJson {
            reason: e.to_string(),
        })?;
        let Some(obj) = root.as_object() else {
            return Err(LlmError::MalformedJson {
                reason: format!("expected a JSON object, got {}", kind(&root)),
            });
        };
        let choice = obj
            .get("choices")
            .and_then(Value::as_array)
            .and_then(|c| c.first());
        let Some(choice) = choice else {
            // Some servers answer 200 with an `error` object instead of choices.
            let message = obj
                .get("error")
                .map(|e| {
                    e.get("message")
                        .and_then(Value::as_str)
                        .map(str::to_owned)
                        .unwrap_or_else(|| e.to_string())
                })
                .map(|m| super::error::excerpt(&m));
            return Err(LlmError::NoChoices { message });
        };
        let tokens: Vec<TokenLogprob> = choice
            .pointer("/logprobs/content")
            .and_then(Value::as_array)
            .map(|toks| toks.iter().filter_map(token).collect())
            .unwrap_or_default();
        let content = choice
            .pointer("/message/content")
            .and_then(Value::as_str)
            .or_else(|| choice.get("text").and_then(Value::as_str));
        let text = match content {
            Some(t) if !t.is_empty() => t.to_owned(),
            _ => tokens.iter().map(|t| t.token.as_str()).collect(),
        };
        let finish_reason = choice
            .get("finish_reason")
            .and_then(Value::as_str)
            .map(str::to_owned);
        let server_timings = obj.get("timings").filter(|t| t.is_object()).cloned();
        let cache_n = server_timings
            .as_ref()
            .and_then(|t| t.get("cache_n"))
            .and_then(as_u32);
        let usage = obj.get("usage").filter(|u| u.is_object()).map(|u| Usage {
            prompt_tokens: u.get("prompt_tokens").and_then(as_u32).unwrap_or(0),
            completion_tokens: u.get("completion_tokens").and_then(as_u32).unwrap_or(0),
            total_tokens: u.get("total_tokens").and_then(as_u32).unwrap_or(0),
            cached_tokens: u
                .pointer("/prompt_tokens_details/cached_tokens")
                .and_then(as_u32)
                .or(cache_n),
        });
        Ok(Completion {
            text,
            tokens,
            finish_reason,
            usage,
            latency: Duration::ZERO,
            attempts: 0,
            server_timings,
        })
    }
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

fn as_u32(v: &Value) -> Option<u32> {
    v.as_u64()
        .or_else(|| v.as_f64().filter(|f| *f >= 0.0).map(|f| f as u64))
        .map(|n| n.min(u32::MAX as u64) as u32)
}

/// A token entry (or one of its alternatives): its text and `ln p`. `None` when it has neither
/// text nor bytes, so it cannot be placed in the stream.
fn text_and_logprob(v: &Value) -> Option<(String, f64)> {
    let text = token_text(v)?;
    let logprob = if let Some(lp) = v.get("logprob").and_then(Value::as_f64) {
        if lp <= UNLISTED {
            f64::NEG_INFINITY
        } else {
            lp.min(0.0)
        }
    } else if let Some(p) = v.get("prob").and_then(Value::as_f64) {
        // llama.cpp's post-sampling probabilities are linear.
        if p > 0.0 {
            p.min(1.0).ln()
        } else {
            f64::NEG_INFINITY
        }
    } else {
        f64::NAN
    };
    Some((text, logprob))
}

/// The token's text. `bytes` wins when `token` is missing, or when it is a placeholder for a
/// piece of a multi-byte character (OpenAI writes those as `bytes:\xe2\x80`), so that joining
/// the tokens rebuilds the text.
fn token_text(v: &Value) -> Option<String> {
    let token = v.get("token").and_then(Value::as_str);
    let bytes = || -> Option<Vec<u8>> {
        v.get("bytes")?
            .as_array()?
            .iter()
            .map(|b| b.as_u64().and_then(|b| u8::try_from(b).ok()))
            .collect()
    };
    match token {
        Some(t) if !t.starts_with("bytes:") => Some(t.to_owned()),
        _ => match bytes() {
            Some(b) => Some(String::from_utf8_lossy(&b).into_owned()),
            None => token.map(str::to_owned),
        },
    }
}

fn token(v: &Value) -> Option<TokenLogprob> {
    let (token, logprob) = text_and_logprob(v)?;
    let top = v
        .get("top_logprobs")
        .or_else(|| v.get("top_probs"))
        .and_then(Value::as_array)
        .map(|alts| alts.iter().filter_map(text_and_logprob).collect())
        .unwrap_or_default();
    Some(TokenLogprob {
        token,
        logprob,
        top,
    })
}

/// The typed fast path of `Completion::from_json`. It gives exactly what the `Value` walk
/// gives, or `None` when the body has a shape it does not expect (then the walk decides).
mod fast {
    use super::{Completion, TokenLogprob, UNLISTED, Usage};
    use serde::Deserialize;
    use std::borrow::Cow;
    use std::time::Duration;

    #[derive(Deserialize)]
    struct Root<'a> {
        #[serde(borrow)]
        choices: Vec<Choice<'a>>,
        #[serde(default)]
        usage: Option<RawUsage>,
        #[serde(default)]
        timings: Option<serde_json::Value>,
    }

    #[derive(Deserialize)]
    struct Choice<'a> {
        #[serde(default, borrow)]
        message: Option<Message<'a>>,
        #[serde(default, borrow)]
        text: Option<Cow<'a, str>>,
        #[serde(default, borrow)]
        finish_reason: Option<Cow<'a, str>>,
        #[serde(default, borrow)]
        logprobs: Option<Logprobs<'a>>,
    }

    #[derive(Deserialize)]
    struct Message<'a> {
        #[serde(default, borrow)]
        content: Option<Cow<'a, str>>,
    }

    #[derive(Deserialize)]
    struct Logprobs<'a> {
        #[serde(default, borrow)]
        content: Option<Vec<Entry<'a>>>,
    }

    #[derive(Deserialize)]
    struct Entry<'a> {
        #[serde(default, borrow)]
        token: Option<Cow<'a, str>>,
        #[serde(default)]
        logprob: Option<f64>,
        #[serde(default)]
        prob: Option<f64>,
        #[serde(default)]
        bytes: Option<Vec<u8>>,
        #[serde(default, borrow)]
        top_logprobs: Option<Vec<Entry<'a>>>,
        #[serde(default, borrow)]
        top_probs: Option<Vec<Entry<'a>>>,
    }

    #[derive(Deserialize)]
    struct RawUsage {
        #[serde(default)]
        prompt_tokens: Option<u64>,
        #[serde(default)]
        completion_tokens: Option<u64>,
        #[serde(default)]
        total_tokens: Option<u64>,
        #[serde(default)]
        prompt_tokens_details: Option<Details>,
    }

    #[derive(Deserialize)]
    struct Details {
        #[serde(default)]
        cached_tokens: Option<u64>,
    }

    fn u32_of(v: Option<u64>) -> u32 {
        v.map_or(0, |n| n.min(u32::MAX as u64) as u32)
    }

    fn text(e: &Entry) -> Option<String> {
        match &e.token {
            Some(t) if !t.starts_with("bytes:") => Some(t.to_string()),
            t => match &e.bytes {
                Some(b) => Some(String::from_utf8_lossy(b).into_owned()),
                None => t.as_ref().map(|t| t.to_string()),
            },
        }
    }

    fn text_and_logprob(e: &Entry) -> Option<(String, f64)> {
        let text = text(e)?;
        let logprob = match (e.logprob, e.prob) {
            (Some(lp), _) if lp <= UNLISTED => f64::NEG_INFINITY,
            (Some(lp), _) => lp.min(0.0),
            (None, Some(p)) if p > 0.0 => p.min(1.0).ln(),
            (None, Some(_)) => f64::NEG_INFINITY,
            (None, None) => f64::NAN,
        };
        Some((text, logprob))
    }

    pub(super) fn parse(body: &[u8]) -> Option<Completion> {
        let root: Root = serde_json::from_slice(body).ok()?;
        let server_timings = root.timings.filter(|t| t.is_object());
        let cache_n = server_timings
            .as_ref()
            .and_then(|t| t.get("cache_n"))
            .and_then(super::as_u32);
        let choice = root.choices.into_iter().next()?;
        let tokens: Vec<TokenLogprob> = choice
            .logprobs
            .and_then(|l| l.content)
            .unwrap_or_default()
            .iter()
            .filter_map(|e| {
                let (token, logprob) = text_and_logprob(e)?;
                let top = e
                    .top_logprobs
                    .as_ref()
                    .or(e.top_probs.as_ref())
                    .map(|alts| alts.iter().filter_map(text_and_logprob).collect())
                    .unwrap_or_default();
                Some(TokenLogprob {
                    token,
                    logprob,
                    top,
                })
            })
            .collect();
        let content = choice.message.and_then(|m| m.content).or(choice.text);
        let text = match content {
            Some(t) if !t.is_empty() => t.into_owned(),
            _ => tokens.iter().map(|t| t.token.as_str()).collect(),
        };
        let usage = root.usage.map(|u| Usage {
            prompt_tokens: u32_of(u.prompt_tokens),
            completion_tokens: u32_of(u.completion_tokens),
            total_tokens: u32_of(u.total_tokens),
            cached_tokens: u
                .prompt_tokens_details
                .and_then(|d| d.cached_tokens)
                .map(|n| n.min(u32::MAX as u64) as u32)
                .or(cache_n),
        });
        Some(Completion {
            text,
            tokens,
            finish_reason: choice.finish_reason.map(Cow::into_owned),
            usage,
            latency: Duration::ZERO,
            attempts: 0,
            server_timings,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fast path and the tolerant walk read every fixture the same.
    #[test]
    fn the_fast_path_agrees_with_the_tolerant_walk() {
        let dir = format!("{}/tests/fixtures/llm", env!("CARGO_MANIFEST_DIR"));
        let mut compared = 0;
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_none_or(|e| e != "json") {
                continue;
            }
            let body = std::fs::read(&path).unwrap();
            if let Some(fast) = fast::parse(&body) {
                let slow = slow_parse(&body);
                assert_eq!(
                    format!("{fast:?}"),
                    format!("{slow:?}"),
                    "{}",
                    path.display()
                );
                compared += 1;
            }
        }
        assert!(compared >= 5, "only {compared} fixtures took the fast path");
    }

    fn slow_parse(body: &[u8]) -> Completion {
        // Force the walk: a `choices` entry the typed structs refuse (a number for `text`)
        // sends the fast path away; the walk ignores the field.
        let v: Value = serde_json::from_slice(body).unwrap();
        let mut wrapped = v.clone();
        if wrapped["choices"][0]["message"]["content"].is_string() {
            wrapped["choices"][0]["text"] = Value::from(7);
        } else {
            wrapped["choices"][0]["message"] = Value::from(7);
        }
        assert!(fast::parse(&serde_json::to_vec(&wrapped).unwrap()).is_none());
        Completion::from_json(&serde_json::to_vec(&wrapped).unwrap()).unwrap()
    }

    #[test]
    fn shapes_normalise_to_one_form() {
        let body = br#"{"choices":[{"message":{"content":"{\"a\":1}"},"finish_reason":"stop",
            "logprobs":{"content":[
              {"token":"A","logprob":-0.5,"bytes":[65],"top_logprobs":[
                  {"token":"A","logprob":-0.5},{"token":"B","logprob":-9999.0}]},
              {"bytes":[67],"logprob":-0.1},
              {"token":"D","prob":0.25,"top_probs":[{"token":"D","prob":0.25},{"token":"E","prob":0}]},
              {"token":"bytes:\\xc3","bytes":[195,169],"logprob":-1},
              {"token":"F"},
              {"logprob":-1}
            ]}}],
            "usage":{"prompt_tokens":10,"completion_tokens":5,"total_tokens":15,
                     "prompt_tokens_details":{"cached_tokens":8}},
            "unknown":{"x":[1,2]}}"#;
        let c = Completion::from_json(body).unwrap();
        assert_eq!(c.text, "{\"a\":1}");
        assert_eq!(c.finish_reason.as_deref(), Some("stop"));
        let toks: Vec<&str> = c.tokens.iter().map(|t| t.token.as_str()).collect();
        assert_eq!(toks, ["A", "C", "D", "é", "F"]);
        assert_eq!(c.tokens[0].top[1].1, f64::NEG_INFINITY);
        assert!((c.tokens[2].logprob - 0.25f64.ln()).abs() < 1e-12);
        assert_eq!(c.tokens[2].top[1].1, f64::NEG_INFINITY);
        assert!(c.tokens[4].logprob.is_nan());
        assert!(c.tokens[1].top.is_empty());
        let u = c.usage.unwrap();
        assert_eq!(
            (u.prompt_tokens, u.total_tokens, u.cached_tokens),
            (10, 15, Some(8))
        );
    }

    #[test]
    fn llama_cpp_timings_give_cached_tokens() {
        let body = br#"{"choices":[{"message":{"content":"x"}}],
            "usage":{"prompt_tokens":3},"timings":{"cache_n":2,"prompt_ms":1.5}}"#;
        let c = Completion::from_json(body).unwrap();
        assert_eq!(c.usage.unwrap().cached_tokens, Some(2));
        assert_eq!(c.server_timings.unwrap()["prompt_ms"], 1.5);
        assert!(c.tokens.is_empty());
    }

    #[test]
    fn bad_bodies_are_errors() {
        assert!(matches!(
            Completion::from_json(b"{not json"),
            Err(LlmError::MalformedJson { .. })
        ));
        assert!(matches!(
            Completion::from_json(b"[1]"),
            Err(LlmError::MalformedJson { .. })
        ));
        assert!(matches!(
            Completion::from_json(br#"{"choices":[]}"#),
            Err(LlmError::NoChoices { message: None })
        ));
        let err =
            Completion::from_json(br#"{"error":{"message":"model not loaded"}}"#).unwrap_err();
        assert!(err.to_string().contains("model not loaded"), "{err}");
    }
}
