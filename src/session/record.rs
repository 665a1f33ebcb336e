//! The session's record: what it reports as it runs, one `LogRecord` per event of note, and
//! the header every log starts with. This is the schema of the session logs (JSONL) that
//! `report`, `shadow` and the study read back.

use super::RequestId;
use super::event::StopOrigin;
use super::methods::{Method, Trigger};
use crate::core::scene::{GraspBy, Miss};
use crate::core::selection::Prediction;
use crate::core::{Action, Direction, Initiator, Mode};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// Why motion ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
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
    /// A switch was held past `[scanning] max_hold_ms`.
    SwitchHeld,
}

/// What the session reports for the record: the runtime writes these to its log, the study
/// workflow to session files; `shadow` reads them back.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "kebab-case")]
pub enum LogRecord {
    TrialStart {
        at_ms: u64,
        task: String,
        layout: usize,
        trial: Option<u32>,
        method: Method,
        mode: Mode,
    },
    ModeChange {
        at_ms: u64,
        directions: Vec<Direction>,
        mode: Mode,
        initiator: Initiator,
        /// Applied as soon as a confident prediction came, before the pause mark
        /// (`[control] early_switch`); left out when false.
        #[serde(default, skip_serializing_if = "std::ops::Not::not")]
        early: bool,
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
        /// How the grasp was decided: `feedback` (the fingers stopped short of fully closed),
        /// `geometry` (closed within tolerance of the object's pose) or `experimenter` (the
        /// `g` key). Logs written before this field have none: geometry, or the `g` key.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        by: Option<GraspBy>,
        /// The gripper position (0 open, 1 closed) it was decided at: with feedback, where the
        /// fingers stopped.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        gripper: Option<f64>,
    },
    /// The gripper's feedback told a stop that holds nothing: the fingers closed fully, or
    /// stopped short with no object in reach.
    NothingGrasped {
        at_ms: u64,
        gripper: f64,
        why: Miss,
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
    /// The e-stop was pressed (latched, or pressed again while latched), and where. Logs
    /// written before this record have only the `stop` record with reason `e-stop`.
    EStop {
        at_ms: u64,
        from: StopOrigin,
    },
    /// A release of the e-stop was asked from `from`: `released` whether the stop let go (it
    /// does only where the arm can be seen), `held_by` where it stays latched from, if anywhere.
    StopRelease {
        at_ms: u64,
        from: StopOrigin,
        released: bool,
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        held_by: Vec<StopOrigin>,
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
        /// How old the oldest reading pushing the arm was when it was told to move, ms: under
        /// the watchdog's period, or the arm would have stopped (`lams` checks it in a soak,
        /// docs/soak.md). Logs written before this field have none.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        input_age_ms: Option<u64>,
    },
    TrialEnd {
        at_ms: u64,
        switches: u32,
        success: bool,
        reason: EndReason,
    },
    /// A shadow method (`lams run --shadow`) runs beside the live one in this trial, from this
    /// mode. One per shadow method, after `trial-start`; `lams shadow` takes a method named
    /// here as run live, and counts its corrections from its `shadow-correction` records.
    ShadowStart {
        at_ms: u64,
        method: Method,
        mode: Mode,
    },
    /// A shadow method's decision at a prediction point of the live method, once it is applied
    /// or dropped (one per point at which the method decided or asked).
    ShadowPrediction {
        at_ms: u64,
        method: Method,
        /// The mode it chose, its mode from here on; none when it was not applied.
        mode: Option<Mode>,
        /// How long its LLM call took; none for a decision made without a call (or no answer).
        latency_ms: Option<u64>,
        /// Why it was not applied: the call failed, the participant moved before it was
        /// applied ("late: …"), or the next prediction point came first ("superseded: …").
        error: Option<String>,
    },
    /// The participant's movement used actions a shadow method's mode lacked: corrections
    /// counted for that method and fed to its learning. `directions` and `actions` pair up.
    ShadowCorrection {
        at_ms: u64,
        method: Method,
        directions: Vec<Direction>,
        actions: Vec<Action>,
        /// The method's corrections so far in this trial.
        total: u32,
    },
}

/// An object as a `state` record holds it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StateObject {
    pub name: String,
    pub pose: [f64; 6],
    pub held: bool,
    pub dropped: bool,
}

/// Why a trial ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EndReason {
    TaskComplete,
    Experimenter,
    Quit,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RequestKind {
    Mode,
    Rules,
}

/// The version of this schema, in every log's first line; bumped when readers must know.
pub const SCHEMA: u32 = 1;

/// What a trial's log is of: who, which task and layout, which trial, which method. `M` is
/// the method: a [`Method`] in the logs lams writes; readers that take any log (`report`,
/// `shadow`) read it as text, so a log naming a method this lams does not know still counts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LogHeader<M = Method> {
    pub participant: String,
    pub task: String,
    pub layout: usize,
    pub trial: Option<u32>,
    pub method: M,
    /// For a layout drawn from the task's ranges (`--layout random`, a bench's draws): how it
    /// was drawn, so a replay draws the same one (`layout` is its number in the run's task,
    /// after the task's own layouts). Absent for the task's own layouts and in older logs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drawn: Option<DrawnLayout>,
}

/// How a layout was drawn from a task's ranges: the seed and the box its poses were kept in.
/// The same task file, seed and box give the same layout.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DrawnLayout {
    pub seed: u64,
    /// `[min, max]`, cm, base frame.
    pub bounds_cm: [[f64; 3]; 2],
}

/// A log's first line, the `log-start` record: the header, the schema, and when and by which
/// lams the log was started.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename = "log-start")]
pub struct LogStart<M = Method> {
    pub schema: u32,
    #[serde(flatten)]
    pub header: LogHeader<M>,
    /// When the log was created (RFC 3339, UTC).
    pub started: String,
    pub lams_version: String,
    /// The settings profile and what differs from lams' defaults (logs from before profiles
    /// read as `default` with nothing changed).
    #[serde(flatten)]
    pub settings: LogSettings,
}

/// The settings a trial ran under: the profile they stand on and every setting that differs
/// from lams' defaults, by dotted key (`lams.grounding.format`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LogSettings {
    #[serde(default = "default_profile")]
    pub profile: String,
    #[serde(default)]
    pub settings: std::collections::BTreeMap<String, serde_json::Value>,
}

fn default_profile() -> String {
    "default".into()
}

impl Default for LogSettings {
    fn default() -> Self {
        LogSettings {
            profile: default_profile(),
            settings: Default::default(),
        }
    }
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

    /// The first line of this trial's log, started at `started` (RFC 3339) by this lams,
    /// under `settings`.
    pub fn start(&self, started: String, settings: &LogSettings) -> LogStart {
        LogStart {
            schema: SCHEMA,
            header: self.clone(),
            settings: settings.clone(),
            started,
            lams_version: env!("CARGO_PKG_VERSION").to_string(),
        }
    }
}

/// Why a line is not a log's first line.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum HeaderError {
    #[error("the first line is not a JSON object")]
    NotJson,
    #[error("the first event is {0:?}, not \"log-start\"")]
    NotLogStart(String),
    #[error("log-start has no {0:?}")]
    Missing(&'static str),
    #[error("log-start: {0}")]
    Invalid(String),
}

/// Reads a log's first line (the `log-start` record). `M` is how the method is read: as a
/// [`Method`], or as text to take logs that name a method this lams does not know.
pub fn read_header<M: DeserializeOwned>(line: &str) -> Result<LogStart<M>, HeaderError> {
    let value: Value = serde_json::from_str(line.trim()).map_err(|_| HeaderError::NotJson)?;
    let Some(object) = value.as_object() else {
        return Err(HeaderError::NotJson);
    };
    match object.get("event").and_then(Value::as_str) {
        Some("log-start") => {}
        Some(event) if !event.is_empty() => {
            return Err(HeaderError::NotLogStart(event.to_string()));
        }
        _ => return Err(HeaderError::NotLogStart("(none)".into())),
    }
    for field in ["participant", "task", "method"] {
        let given = object.get(field);
        if given.is_none()
            || given
                .and_then(Value::as_str)
                .is_some_and(|s| s.trim().is_empty())
        {
            return Err(HeaderError::Missing(field));
        }
    }
    serde_json::from_value(value).map_err(|e| HeaderError::Invalid(e.to_string()))
}

// The study's marks: whole lines the study runner appends to (or writes in) a session log.

/// The line appended to a log whose trial is run again.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "event", rename = "trial-repeated")]
pub struct TrialRepeated {
    /// When the repeat was decided (RFC 3339, UTC).
    pub at: String,
    /// Why: "experimenter" (the trial failed) or "interrupted" (the study resumed after it).
    pub reason: String,
}

/// The line of a skip record (after its `log-start`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "event", rename = "trial-skipped")]
pub struct TrialSkipped {
    pub at: String,
    pub reason: String,
}

/// The line appended to a log to undo the experimenter's last mark on it (`mark` is
/// `trial-repeated` or `trial-skipped`), before the next trial started: the mark stays in the
/// log and no longer counts. Added after the first study logs; a log without one reads as
/// before, and a lams older than this line reads the mark as if it stood.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "event", rename = "trial-mark-undone")]
pub struct TrialMarkUndone {
    /// When it was undone (RFC 3339, UTC).
    pub at: String,
    /// The event of the mark undone.
    pub mark: String,
}

/// The `mark` of a [`TrialMarkUndone`] that undoes a repeat.
pub const REPEATED: &str = "trial-repeated";
/// The `mark` of a [`TrialMarkUndone`] that undoes a skip.
pub const SKIPPED: &str = "trial-skipped";

/// What the study's marks and the trial's end say about a log, from its text.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LogMarks {
    /// A `trial-end` other than by quitting lams (a trial quit half-way was not finished).
    pub ended: bool,
    /// A `trial-repeated` line: the trial was run again, this log does not count.
    pub repeated: bool,
    /// A `trial-skipped` line, with its reason: no trial in this log.
    pub skipped: Option<String>,
    /// A skip record whose skip was undone: no trial in it, and no skip either (it counts for
    /// nothing).
    pub withdrawn: bool,
}

impl LogMarks {
    /// Reads the marks of a log's text, in order (an undo undoes the mark before it); lines
    /// that do not parse are passed over.
    pub fn of(text: &str) -> LogMarks {
        let mut m = LogMarks::default();
        for line in text.lines() {
            // Cheap tests first: a log has thousands of lines and few marks.
            if line.contains("\"trial-mark-undone\"") {
                if let Ok(u) = serde_json::from_str::<TrialMarkUndone>(line) {
                    match u.mark.as_str() {
                        REPEATED => m.repeated = false,
                        SKIPPED => {
                            m.withdrawn |= m.skipped.is_some();
                            m.skipped = None;
                        }
                        _ => {}
                    }
                }
            } else if line.contains("\"trial-end\"") {
                m.ended |= serde_json::from_str::<Value>(line)
                    .is_ok_and(|v| v["event"] == "trial-end" && v["reason"] != "quit");
            } else if line.contains("\"trial-repeated\"") {
                m.repeated |= serde_json::from_str::<TrialRepeated>(line).is_ok();
            } else if line.contains("\"trial-skipped\"")
                && let Ok(s) = serde_json::from_str::<TrialSkipped>(line)
            {
                m.skipped = Some(s.reason);
            }
        }
        m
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
            method: Method::Lams,
            drawn: None,
        };
        let start = header.start("2026-12-13T06:00:00Z".into(), &LogSettings::default());
        let line = serde_json::to_string(&start).unwrap();
        assert!(
            line.starts_with(
                r#"{"event":"log-start","schema":1,"participant":"P03","task":"water-pouring","layout":1,"trial":2,"method":"lams","started":"2026-12-13T06:00:00Z","lams_version":""#
            ),
            "{line}"
        );
        assert!(
            line.ends_with(r#","profile":"default","settings":{}}"#),
            "{line}"
        );
        assert_eq!(serde_json::from_str::<LogStart>(&line).unwrap(), start);
        // A log from before profiles reads as the default profile with nothing changed.
        let old = r#"{"event":"log-start","schema":1,"participant":"P03","task":"water-pouring","layout":1,"trial":2,"method":"lams","started":"2026-12-13T06:00:00Z","lams_version":"0.1.0"}"#;
        let read: LogStart = serde_json::from_str(old).unwrap();
        assert_eq!(read.settings, LogSettings::default());
        assert_eq!(
            header.filing(),
            (["P03", "water-pouring"], "lams-trial2".into())
        );
    }

    #[test]
    fn the_header_reader_says_what_is_wrong_with_a_first_line() {
        let good = r#"{"event":"log-start","schema":1,"participant":"P01","task":"t","layout":2,"trial":3,"method":"teleport","started":"x","lams_version":"0.1.0"}"#;
        let start = read_header::<String>(good).unwrap();
        assert_eq!(start.header.method, "teleport");
        assert_eq!((start.header.layout, start.header.trial), (2, Some(3)));
        // As a `Method`, a name this lams does not know is refused.
        let e = read_header::<Method>(good).unwrap_err().to_string();
        assert!(e.contains("unknown method 'teleport'"), "{e}");
        for (line, want) in [
            ("not json", "not a JSON object"),
            ("[1]", "not a JSON object"),
            (
                r#"{"event":"notice"}"#,
                r#"the first event is "notice", not "log-start""#,
            ),
            (r#"{"at_ms":1}"#, r#""(none)""#),
            (
                r#"{"event":"log-start","task":"t"}"#,
                r#"log-start has no "participant""#,
            ),
            (
                r#"{"event":"log-start","participant":" ","task":"t","method":"m"}"#,
                r#"log-start has no "participant""#,
            ),
            (
                r#"{"event":"log-start","participant":"P","task":"t","method":"m"}"#,
                "log-start: missing field",
            ),
        ] {
            let e = read_header::<String>(line).unwrap_err().to_string();
            assert!(e.contains(want), "{line}: {e}");
        }
    }

    #[test]
    fn records_read_back_as_they_were_written() {
        let records = [
            LogRecord::TrialStart {
                at_ms: 0,
                task: "water-pouring".into(),
                layout: 1,
                trial: Some(2),
                method: Method::StaticLlm,
                mode: Mode::TRANSLATE,
            },
            LogRecord::Trigger {
                at_ms: 5,
                trigger: Trigger::Release {
                    object: "cup".into(),
                    dropped: true,
                },
            },
            LogRecord::LlmAnswer {
                at_ms: 9,
                id: 3,
                kind: RequestKind::Mode,
                latency_ms: Some(700),
                tokens: None,
                cached: false,
                error: Some("the LLM server answered HTTP 500".into()),
                reply: None,
                prediction: Some(Box::new(Prediction::certain(&Mode::TRANSLATE))),
            },
            LogRecord::Stop {
                at_ms: 10,
                reason: StopReason::Refused,
            },
            LogRecord::EStop {
                at_ms: 10,
                from: StopOrigin::Console(2),
            },
            LogRecord::StopRelease {
                at_ms: 10,
                from: StopOrigin::Console(2),
                released: false,
                held_by: vec![StopOrigin::Terminal],
            },
            LogRecord::TrialEnd {
                at_ms: 11,
                switches: 4,
                success: true,
                reason: EndReason::Experimenter,
            },
        ];
        for r in records {
            let line = serde_json::to_string(&r).unwrap();
            assert_eq!(
                serde_json::from_str::<LogRecord>(&line).unwrap(),
                r,
                "{line}"
            );
        }
    }

    /// A log from before the stop's origin was recorded still reads: its e-stop is a `stop`
    /// record alone.
    #[test]
    fn an_old_logs_e_stop_still_reads() {
        let old = r#"{"event":"stop","at_ms":900,"reason":"e-stop"}"#;
        assert_eq!(
            serde_json::from_str::<LogRecord>(old).unwrap(),
            LogRecord::Stop {
                at_ms: 900,
                reason: StopReason::EStop
            }
        );
    }

    #[test]
    fn the_marks_are_one_json_line_each() {
        let r = TrialRepeated {
            at: "2026-12-16T07:00:00Z".into(),
            reason: "interrupted".into(),
        };
        let line = serde_json::to_string(&r).unwrap();
        assert_eq!(
            line,
            r#"{"event":"trial-repeated","at":"2026-12-16T07:00:00Z","reason":"interrupted"}"#
        );
        assert_eq!(serde_json::from_str::<TrialRepeated>(&line).unwrap(), r);
    }

    #[test]
    fn marks_say_ended_repeated_and_skipped() {
        let end = r#"{"event":"trial-end","at_ms":1,"switches":0,"success":true,"reason":"experimenter"}"#;
        let quit =
            r#"{"event":"trial-end","at_ms":1,"switches":0,"success":false,"reason":"quit"}"#;
        let rep = r#"{"event":"trial-repeated","at":"x","reason":"interrupted"}"#;
        let skip = r#"{"event":"trial-skipped","at":"x","reason":"arm fault"}"#;
        assert_eq!(LogMarks::of(""), LogMarks::default());
        assert!(LogMarks::of(end).ended);
        assert!(
            !LogMarks::of(quit).ended,
            "quitting does not finish a trial"
        );
        let m = LogMarks::of(&format!("{end}\n{{torn\n{rep}"));
        assert!(m.ended && m.repeated);
        assert_eq!(LogMarks::of(skip).skipped.as_deref(), Some("arm fault"));
        // An undo undoes the mark before it; a mark after the undo stands again.
        let undo = |mark: &str| {
            serde_json::to_string(&TrialMarkUndone {
                at: "x".into(),
                mark: mark.into(),
            })
            .unwrap()
        };
        assert_eq!(
            undo(REPEATED),
            r#"{"event":"trial-mark-undone","at":"x","mark":"trial-repeated"}"#
        );
        let m = LogMarks::of(&format!("{end}\n{rep}\n{}", undo(REPEATED)));
        assert!(m.ended && !m.repeated);
        assert!(LogMarks::of(&format!("{end}\n{rep}\n{}\n{rep}", undo(REPEATED))).repeated);
        let withdrawn = LogMarks::of(&format!("{skip}\n{}", undo(SKIPPED)));
        assert_eq!(withdrawn.skipped, None);
        assert!(withdrawn.withdrawn);
        assert!(LogMarks::of(&format!("{rep}\n{}", undo(SKIPPED))).repeated);
    }
}
