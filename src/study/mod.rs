//! The real study, with no tokio: its plan (who does which method on which task and layout,
//! in which order), the schedule of one participant's trials and their progress as the logs
//! tell it, and the runner that says what comes next and acts on the study's files.

pub mod plan;
pub mod runner;
pub mod schedule;
