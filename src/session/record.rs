//! The session's record: what it reports as it runs, one `LogRecord` per event of note, and
//! the header every log starts with. This is the schema of the session logs (JSONL) that
//! `report`, `shadow` and the study read back.

use super::RequestId;
use super::methods::Trigger;
use crate::core::selection::Prediction;
use crate::core::{Action, Direction, Initiator, Mode};
use serde::{Deserialize, Serialize};

/// Why motion ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum StopReason {
    Neutral,
    Watchdog,
    InputLost,
    EStop,
    ArmLost,
    /// The arm (or its safety layer) refused the motion.
    Refused,
    Quit,
}

/// What the session reports for the record: the runtime writes these to its log, the study
/// workflow to session files.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "event", rename_all = "kebab-case")]
pub enum LogRecord {
    TrialStart {
        at_ms: u64,
        task: String,
        layout: usize,
        trial: Option<u32>,
        method: String,
        mode: Mode,
    },
    ModeChange {
        at_ms: u64,
        directions: Vec<Direction>,
        mode: Mode,
        initiator: Initiator,
    },
    ManualSwitches {
        at_ms: u64,
        directions: Vec<Direction>,
        added: u32,
        total: u32,
    },
    Trigger {
        at_ms: u64,
        trigger: Trigger,
    },
    Grasp {
        at_ms: u64,
        object: String,
    },
    Release {
        at_ms: u64,
        object: String,
        dropped: bool,
    },
    Stop {
        at_ms: u64,
        reason: StopReason,
    },
    TaskComplete {
        at_ms: u64,
        switches: u32,
    },
    LlmRequest {
        at_ms: u64,
        id: RequestId,
        kind: RequestKind,
        prompt_hash: String,
        prompt_chars: usize,
    },
    LlmAnswer {
        at_ms: u64,
        id: RequestId,
        kind: RequestKind,
        /// A prediction: the call's own measured time. Rule writing: from asking to the
        /// answer, on the session's clock (to a control period).
        latency_ms: Option<u64>,
        tokens: Option<u32>,
        cached: bool,
        error: Option<String>,
        /// The answer's text.
        #[serde(skip_serializing_if = "Option::is_none")]
        reply: Option<String>,
        /// For mode requests: per direction, the action probabilities (`Direction::ALL` order).
        #[serde(skip_serializing_if = "Option::is_none")]
        prediction: Option<Box<Prediction>>,
    },
    RulesChanged {
        at_ms: u64,
        rules: Vec<String>,
        examples: usize,
    },
    Notice {
        at_ms: u64,
        message: String,
    },
    /// A correction the method learns from.
    Example {
        at_ms: u64,
        state: String,
        corrections: Vec<(Direction, Action)>,
    },
    /// The state at a prediction point, so other methods can be replayed on it (`lams
    /// shadow`): the arm's pose (Kinova's six numbers), its gripper, and the objects.
    State {
        at_ms: u64,
        pose: [f64; 6],
        gripper: f64,
        objects: Vec<StateObject>,
    },
    /// The stick while moving, at most ten a second.
    Stick {
        at_ms: u64,
        x: f64,
        y: f64,
    },
    TrialEnd {
        at_ms: u64,
        switches: u32,
        success: bool,
        reason: EndReason,
    },
}

/// An object as a `state` record holds it.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct StateObject {
    pub name: String,
    pub pose: [f64; 6],
    pub held: bool,
    pub dropped: bool,
}

/// Why a trial ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum EndReason {
    TaskComplete,
    Experimenter,
    Quit,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RequestKind {
    Mode,
    Rules,
}

/// The version of this schema, in every log's first line; bumped when readers must know.
pub const SCHEMA: u32 = 1;

/// What a trial's log is of: who, which task and layout, which trial, which method.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LogHeader {
    pub participant: String,
    pub task: String,
    pub layout: usize,
    pub trial: Option<u32>,
    pub method: String,
}

/// A log's first line, the `log-start` record: the header, the schema, and when and by which
/// lams the log was started.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename = "log-start")]
pub struct LogStart {
    pub schema: u32,
    #[serde(flatten)]
    pub header: LogHeader,
    /// When the log was created (RFC 3339, UTC).
    pub started: String,
    pub lams_version: String,
}

impl LogHeader {
    /// The folders a log of this trial is filed in under the log folder (participant, task),
    /// and its file's stem (`<method>-trial<N>`).
    pub fn filing(&self) -> ([&str; 2], String) {
        let trial = self
            .trial
            .map_or("notrial".to_string(), |t| format!("trial{t}"));
        (
            [&self.participant, &self.task],
            format!("{}-{trial}", self.method),
        )
    }

    /// The first line of this trial's log, started at `started` (RFC 3339) by this lams.
    pub fn start(&self, started: String) -> LogStart {
        LogStart {
            schema: SCHEMA,
            header: self.clone(),
            started,
            lams_version: env!("CARGO_PKG_VERSION").to_string(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_log_starts_with_its_header_flattened_after_the_event_and_schema() {
        let header = LogHeader {
            participant: "P03".into(),
            task: "water-pouring".into(),
            layout: 1,
            trial: Some(2),
            method: "lams".into(),
        };
        let start = header.start("2026-12-13T06:00:00Z".into());
        let line = serde_json::to_string(&start).unwrap();
        assert!(
            line.starts_with(
                r#"{"event":"log-start","schema":1,"participant":"P03","task":"water-pouring","layout":1,"trial":2,"method":"lams","started":"2026-12-13T06:00:00Z","lams_version":""#
            ),
            "{line}"
        );
        assert_eq!(serde_json::from_str::<LogStart>(&line).unwrap(), start);
        assert_eq!(
            header.filing(),
            (["P03", "water-pouring"], "lams-trial2".into())
        );
    }
}
