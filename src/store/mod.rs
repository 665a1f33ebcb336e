//! The files lams reads and writes: task files, themes and prompt templates (built in, or
//! the user's in the config dir), rule and example files, session logs and the config.

pub mod assets;
pub mod config;
pub mod learning;
pub mod profile;
pub mod questionnaire;
pub mod session_log;
pub mod task;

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
