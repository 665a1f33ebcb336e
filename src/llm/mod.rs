//! The LLM link: an OpenAI-compatible chat client that asks for token log-probabilities, and a
//! pure reader that turns the answer's letter probabilities into per-direction action
//! probabilities (docs/ARCHITECTURE.md, "The method's numbers": the answer).
//!
//! `client` does the HTTP (reqwest over rustls, bounded retries, a body size limit);
//! `completion` normalises the servers' response shapes into one [`Completion`]; `letters`
//! reads the four groups out of it; `schema` is the JSON schema of the answer.

pub mod client;
pub mod completion;
pub mod config;
pub mod error;
pub mod letters;
pub mod predict;
pub mod schema;

pub use client::{LimitedBody, LlmClient, Message, Role};
pub use completion::{Completion, TokenLogprob, Usage};
pub use config::{ApiKey, ConfigError, LlmConfig};
pub use error::{LlmError, NoLlm};
pub use letters::{GroupReading, ReadError, parse_answer, read_letters};
pub use schema::answer_schema;
