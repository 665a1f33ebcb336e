//! From a completion to the session's `Prediction`, and the two calls a method makes: a mode
//! request (with token probabilities) and a rule-writing request (plain text).

use super::{Completion, LlmClient, LlmError, Message, read_letters};
use crate::core::Direction;
use crate::core::selection::Prediction;
use crate::prompt::Prompt;

/// Longest answer the rule writer may give, in tokens.
pub const RULES_MAX_TOKENS: u32 = 600;

/// Reads the four groups' letter probabilities out of a completion. A group that cannot be read
/// carries its error, so the session keeps that direction's mapping and says why.
pub fn to_prediction(c: &Completion) -> Prediction {
    let mut p = Prediction {
        latency: c.latency,
        tokens: c.usage.as_ref().map(|u| u.total_tokens).filter(|t| *t > 0),
        ..Prediction::default()
    };
    for (d, reading) in Direction::ALL.into_iter().zip(read_letters(c)) {
        match reading {
            Ok(r) => p.distributions[d.index()] = Some(r.probabilities),
            Err(e) => p.errors[d.index()] = Some(format!("{d}: {e}")),
        }
    }
    p
}

fn messages(prompt: &Prompt) -> [Message; 2] {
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
