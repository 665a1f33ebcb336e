//! The files lams reads and writes: task definitions so far; rule and example files, session
//! logs and config belong here too.

pub mod learning;
pub mod session_log;
pub mod task;

pub use task::{Layout, LineCol, ObjectSpec, Task, TaskError};
