//! The real study, with no tokio: its plan (who does which method on which task and layout,
//! in which order), the schedule of one participant's trials and their progress as the logs
//! tell it, the runner that says what comes next and acts on the study's files, and the
//! workflow that says what `lams study run` does next, as a pure state machine, and the
//! pre-flight check before a run's first trial.

pub mod plan;
pub mod preflight;
pub mod runner;
pub mod schedule;
pub mod workflow;
