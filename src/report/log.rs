//! Reads one session log (JSONL, one trial) into the trial's identity and its metrics, tolerantly:
//! unknown events and fields are ignored, a torn or malformed line is skipped with a warning.

use super::{LogWarning, ReportError};
use crate::session::record::read_header;
use serde_json::Value;
use std::path::{Path, PathBuf};

/// Who did which trial with which method, from the log's `log-start` line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TrialId {
    pub participant: String,
    pub task: String,
    pub layout: Option<u64>,
    pub trial: u64,
    pub method: String,
}

/// The numbers the study reports for one trial (definitions in the `report` module docs).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TrialMetrics {
    /// `trial-end.switches`, else the last `manual-switches.total`, else 0.
    pub manual_switches: u64,
    /// From `trial-start` to `task-complete` (else `trial-end`, else the last event), in ms.
    pub task_time_ms: u64,
    /// A `task-complete` event was logged, or `trial-end` said `success: true`.
    pub completed: bool,
    /// The log has a `trial-end` (false: the program probably crashed).
    pub ended: bool,
    /// Time spent switching modes by hand, in ms.
    pub switching_ms: u64,
    /// Number of `llm-request` events (mode and rules calls).
    pub llm_calls: u64,
    /// Sum of `llm-answer.tokens`.
    pub tokens: u64,
}

/// One trial as read from its log.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialRecord {
    pub file: PathBuf,
    pub id: TrialId,
    pub metrics: TrialMetrics,
}

/// Reads the log at `path`. Warnings (skipped lines, missing `trial-end`, …) are returned beside
/// the record; a file that cannot be read or does not start with `log-start` is an error.
pub fn read_log(path: &Path) -> Result<(TrialRecord, Vec<LogWarning>), ReportError> {
    let bytes = std::fs::read(path).map_err(|source| ReportError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let text = String::from_utf8_lossy(&bytes);
    parse_log(path, &text)
}

/// Like [`read_log`], from the file's text; `path` only names the file in messages.
pub fn parse_log(path: &Path, text: &str) -> Result<(TrialRecord, Vec<LogWarning>), ReportError> {
    let mut warnings = Vec::new();
    let warn = |warnings: &mut Vec<LogWarning>, line: Option<usize>, message: String| {
        warnings.push(LogWarning {
            file: path.to_path_buf(),
            line,
            message,
        });
    };
    let lines: Vec<&str> = text.split('\n').collect();
    // The index of the last line with content: a parse failure there is a torn write.
    let last_content = lines.iter().rposition(|l| !l.trim().is_empty());
    let ends_with_newline = text.ends_with('\n');

    let mut id: Option<TrialId> = None;
    let mut fold = MetricsFold::default();
    for (index, raw) in lines.iter().enumerate() {
        let number = index + 1;
        let raw = raw.trim();
        if raw.is_empty() {
            continue;
        }
        if id.is_none() {
            id = Some(trial_id(path, number, raw)?);
            continue;
        }
        let parsed: Option<serde_json::Map<String, Value>> = match serde_json::from_str(raw) {
            Ok(Value::Object(map)) => Some(map),
            _ => None,
        };
        let Some(object) = parsed else {
            let torn = Some(index) == last_content && !ends_with_newline;
            let message = if torn {
                "the last line is torn (the program probably stopped while writing it); skipped"
                    .to_string()
            } else {
                "not a JSON object; line skipped".to_string()
            };
            warn(&mut warnings, Some(number), message);
            continue;
        };
        let event = object.get("event").and_then(Value::as_str).unwrap_or("");
        if event.is_empty() {
            warn(
                &mut warnings,
                Some(number),
                "no \"event\" field; line skipped".into(),
            );
            continue;
        }
        let Some(at_ms) = object.get("at_ms").and_then(as_ms) else {
            warn(
                &mut warnings,
                Some(number),
                format!("{event} has no valid \"at_ms\"; line skipped"),
            );
            continue;
        };
        fold.event(event, at_ms, &object);
    }
    let Some(id) = id else {
        return Err(ReportError::NotALog {
            path: path.to_path_buf(),
            line: 1,
            message: "the file is empty".into(),
        });
    };
    let metrics = fold.finish();
    if fold.trial_start.is_none() {
        warn(
            &mut warnings,
            None,
            "no trial-start; task time counted from 0".into(),
        );
    }
    if !metrics.ended {
        warn(
            &mut warnings,
            None,
            "no trial-end (the program probably crashed); switches and times from the last events"
                .into(),
        );
    }
    Ok((
        TrialRecord {
            file: path.to_path_buf(),
            id,
            metrics,
        },
        warnings,
    ))
}

/// The trial's identity from the log's first line. The method is read as text: a log naming a
/// method this lams does not know (from another version, say) is still a trial of the study.
pub(crate) fn trial_id(path: &Path, line: usize, raw: &str) -> Result<TrialId, ReportError> {
    let not_a_log = |message: String| ReportError::NotALog {
        path: path.to_path_buf(),
        line,
        message,
    };
    let header = read_header::<String>(raw)
        .map_err(|e| not_a_log(e.to_string()))?
        .header;
    let trial = header
        .trial
        .ok_or_else(|| not_a_log("log-start has no \"trial\" number".into()))?;
    Ok(TrialId {
        participant: header.participant.trim().to_string(),
        task: header.task.trim().to_string(),
        layout: Some(header.layout as u64),
        trial: u64::from(trial),
        method: header.method.trim().to_string(),
    })
}

/// Milliseconds as written: a non-negative integer, or a float (rounded down).
fn as_ms(value: &Value) -> Option<u64> {
    value.as_u64().or_else(|| {
        value
            .as_f64()
            .filter(|f| f.is_finite() && *f >= 0.0 && *f < u64::MAX as f64)
            .map(|f| f as u64)
    })
}

/// Deflections below this are the stick at rest (logged when it returns to neutral).
const MOVING: f64 = 1e-3;

/// A run of mode changes by the user, not yet closed.
#[derive(Debug, Clone, Copy)]
struct SwitchRun {
    start: u64,
    last_change: u64,
    /// At least one change was a D-pad (`manual`) press, so a `manual-switches` record ends it.
    has_manual: bool,
}

#[derive(Debug, Default)]
struct MetricsFold {
    trial_start: Option<u64>,
    task_complete: Option<u64>,
    trial_end: Option<(u64, Option<u64>, bool)>,
    last_total: Option<u64>,
    last_at: Option<u64>,
    llm_calls: u64,
    tokens: u64,
    last_stop: Option<u64>,
    run: Option<SwitchRun>,
    switching_ms: u64,
}

impl MetricsFold {
    fn event(&mut self, event: &str, at: u64, object: &serde_json::Map<String, Value>) {
        self.last_at = Some(self.last_at.map_or(at, |last| last.max(at)));
        match event {
            "trial-start" => {
                self.trial_start.get_or_insert(at);
            }
            "trial-end" => {
                self.close_run_at_last_change();
                let switches = object.get("switches").and_then(Value::as_u64);
                let success = object
                    .get("success")
                    .and_then(Value::as_bool)
                    .unwrap_or(false);
                self.trial_end.get_or_insert((at, switches, success));
            }
            "task-complete" => {
                self.close_run_at_last_change();
                self.task_complete.get_or_insert(at);
            }
            "manual-switches" => {
                if let Some(total) = object.get("total").and_then(Value::as_u64) {
                    self.last_total = Some(total);
                }
                match self.run {
                    Some(run) if run.has_manual => self.close_run(at),
                    Some(_) => self.close_run_at_last_change(),
                    None => {}
                }
            }
            "llm-request" => self.llm_calls += 1,
            "llm-answer" => {
                self.tokens = self
                    .tokens
                    .saturating_add(object.get("tokens").and_then(Value::as_u64).unwrap_or(0));
            }
            "stop" if self.run.is_none() => self.last_stop = Some(at),
            "stick" => {
                let axis = |k: &str| object.get(k).and_then(Value::as_f64).unwrap_or(0.0).abs();
                if axis("x") > MOVING || axis("y") > MOVING {
                    // The movement that counts the switches (its record may come just after).
                    match self.run {
                        Some(run) if run.has_manual => self.close_run(at),
                        Some(_) => self.close_run_at_last_change(),
                        None => {}
                    }
                    self.last_stop = None;
                }
            }
            "mode-change" => {
                let initiator = object.get("initiator").and_then(Value::as_str);
                match initiator {
                    Some(by @ ("manual" | "grouped")) => {
                        let manual = by == "manual";
                        match &mut self.run {
                            Some(run) => {
                                run.last_change = run.last_change.max(at);
                                run.has_manual |= manual;
                            }
                            None => {
                                let start = self.last_stop.filter(|s| *s <= at).unwrap_or(at);
                                self.run = Some(SwitchRun {
                                    start,
                                    last_change: at,
                                    has_manual: manual,
                                });
                            }
                        }
                    }
                    _ => self.close_run_at_last_change(),
                }
            }
            _ => {}
        }
    }

    fn close_run(&mut self, end: u64) {
        if let Some(run) = self.run.take() {
            self.switching_ms = self
                .switching_ms
                .saturating_add(end.max(run.last_change).saturating_sub(run.start));
        }
        self.last_stop = None;
    }

    fn close_run_at_last_change(&mut self) {
        if let Some(run) = self.run {
            self.close_run(run.last_change);
        }
    }

    fn finish(&mut self) -> TrialMetrics {
        self.close_run_at_last_change();
        let start = self.trial_start.unwrap_or(0);
        let end = self
            .task_complete
            .or(self.trial_end.map(|(at, _, _)| at))
            .or(self.last_at)
            .unwrap_or(start);
        let manual_switches = self
            .trial_end
            .and_then(|(_, switches, _)| switches)
            .or(self.last_total)
            .unwrap_or(0);
        TrialMetrics {
            manual_switches,
            task_time_ms: end.saturating_sub(start),
            completed: self.task_complete.is_some()
                || self.trial_end.is_some_and(|(_, _, success)| success),
            ended: self.trial_end.is_some(),
            switching_ms: self.switching_ms,
            llm_calls: self.llm_calls,
            tokens: self.tokens,
        }
    }
}
