//! The files lams reads and writes: task files, themes and prompt templates (built in, or
//! the user's in the config dir), rule and example files, session logs and the config.

pub mod assets;
pub mod config;
pub mod learning;
pub mod profile;
pub mod questionnaire;
pub mod session_log;
pub mod task;

/// A TOML file that does not read, named by its path and the line and column of the mistake.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{path}:{line}:{column}: {message}")]
pub struct TomlError {
    pub path: std::path::PathBuf,
    pub line: usize,
    pub column: usize,
    pub message: String,
}

impl TomlError {
    /// `e`, met reading `text` (the file at `path`).
    pub fn new(text: &str, path: &std::path::Path, e: &toml::de::Error) -> TomlError {
        let at = crate::core::LineCol::of(text, e.span().map_or(0, |s| s.start));
        TomlError {
            path: path.into(),
            line: at.line,
            column: at.column,
            message: e.message().to_string(),
        }
    }
}

/// A name (participant, task, method) made safe as one path component: anything but ASCII
/// letters, digits, `-` and `_` becomes `_`, so a name can never leave its folder.
pub(crate) fn path_component(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty() { "_".into() } else { s }
}
