//! From a completion to the session's `Prediction`, and the two calls a method makes: a mode
//! request (with token probabilities) and a rule-writing request (plain text).

use super::{Completion, LlmClient, LlmError, Message, read_letters};
use crate::core::Direction;
use crate::core::prompt::Prompt;
use crate::core::selection::Prediction;

/// Longest answer the rule writer may give, in tokens.
pub const RULES_MAX_TOKENS: u32 = 600;

/// Reads the four groups' letter probabilities out of a completion. A group that cannot be read
/// carries its error, so the session keeps that direction's mapping and says why.
pub fn to_prediction(c: &Completion) -> Prediction {
    let mut p = Prediction {
        reply: c.text.clone(),
        latency: c.latency,
        tokens: c.usage.as_ref().map(|u| u.total_tokens).filter(|t| *t > 0),
        ..Prediction::default()
    };
    for (d, reading) in Direction::ALL.into_iter().zip(read_letters(c)) {
        match reading {
            // Without token probabilities there is nothing to select by, and a guess from the
            // text alone would be a silently weaker method: keep the mapping and say so.
            Ok(r) if r.from_text_only => {
                p.errors[d.index()] = Some(format!(
                    "{d}: the server sent no token probabilities (does it support logprobs?)"
                ))
            }
            Ok(r) => p.distributions[d.index()] = Some(r.probabilities),
            Err(e) => p.errors[d.index()] = Some(format!("{d}: {e}")),
        }
    }
    p
}

/// A prompt as the two messages of a chat request.
pub fn messages(prompt: &Prompt) -> [Message; 2] {
    [
        Message::system(prompt.system.clone()),
        Message::user(prompt.user.clone()),
    ]
}

/// A mode request.
pub async fn predict(client: &LlmClient, prompt: &Prompt) -> Result<Prediction, LlmError> {
    client
        .complete(&messages(prompt))
        .await
        .map(|c| to_prediction(&c))
}

/// A rule-writing request: the rule writer's text.
pub async fn write_rules(client: &LlmClient, prompt: &Prompt) -> Result<String, LlmError> {
    client
        .complete_plain(&messages(prompt), RULES_MAX_TOKENS)
        .await
        .map(|c| c.text)
}

/// Has the server process `prefix` (a prediction prompt's stable part, with whatever user
/// part) into the cache the predictions are served from, answering one token that nobody
/// reads. Without [`LlmConfig::warm_cache`](super::LlmConfig::warm_cache) nothing is sent.
/// One attempt only: a failed warming costs nothing but the next prediction's time. Returns
/// the server's answer (for its prompt and cache counts), `None` when not sent.
pub async fn warm(client: &LlmClient, prefix: &Prompt) -> Result<Option<Completion>, LlmError> {
    if !client.config().warm_cache {
        return Ok(None);
    }
    client
        .send_once(&client.warm_body(&messages(prefix)))
        .await
        .map(Some)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn completion(fixture: &str) -> Completion {
        let path = format!(
            "{}/tests/fixtures/llm/{fixture}",
            env!("CARGO_MANIFEST_DIR")
        );
        Completion::from_json(&std::fs::read(path).unwrap()).unwrap()
    }

    #[test]
    fn an_answer_without_token_probabilities_is_an_error_for_every_direction() {
        let p = to_prediction(&completion("no_logprobs.json"));
        assert!(p.distributions.iter().all(Option::is_none));
        assert!(p.errors.iter().all(|e| {
            e.as_deref()
                .is_some_and(|e| e.contains("no token probabilities"))
        }));
    }

    #[test]
    fn a_missing_group_fails_only_its_direction() {
        let p = to_prediction(&completion("missing_group.json"));
        assert!(p.distributions[0].is_some() && p.distributions[2].is_some());
        assert!(p.distributions[3].is_none());
        assert!(p.errors[3].as_deref().unwrap().starts_with("right: "));
    }
}
