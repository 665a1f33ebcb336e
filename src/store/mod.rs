//! The files lams reads and writes: task definitions so far; rule and example files, session
//! logs and config belong here too.

pub mod config;
pub mod learning;
pub mod session_log;
pub mod task;

pub use task::{Layout, LineCol, ObjectSpec, Task, TaskError};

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
