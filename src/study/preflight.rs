//! The pre-flight check of `lams study run`: before the first trial of a run (a fresh start or
//! a resume), what the study depends on is checked and shown as a checklist — the arm, the
//! LLM (only when the plan has a method that asks one), the log folder, the consoles' socket
//! and the plan. This module is the pure part: each check's result from what was measured, the
//! checklist, whether it lets the study start, and the record written to the participant's
//! `preflight.jsonl`. The measuring (connecting, asking the LLM, writing a probe file) is
//! `runtime::preflight`'s.

use super::schedule::ScheduledTrial;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The file, in the participant's folder, that the checks are appended to.
pub const FILE: &str = "preflight.jsonl";

/// Least free space in the log folder, in MiB: a study's logs take a few MiB a trial.
pub const MIN_FREE_MIB: u64 = 100;

/// What is checked.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Item {
    Arm,
    Llm,
    Logs,
    Consoles,
    Plan,
}

impl Item {
    pub fn name(self) -> &'static str {
        match self {
            Item::Arm => "arm",
            Item::Llm => "LLM",
            Item::Logs => "logs",
            Item::Consoles => "consoles",
            Item::Plan => "plan",
        }
    }
}

/// One check's result: whether it passed, and what was found (shown and logged).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Check {
    pub item: Item,
    pub ok: bool,
    pub detail: String,
}

impl Check {
    fn pass(item: Item, detail: impl Into<String>) -> Check {
        Check {
            item,
            ok: true,
            detail: detail.into(),
        }
    }

    fn fail(item: Item, detail: impl Into<String>) -> Check {
        Check {
            item,
            ok: false,
            detail: detail.into(),
        }
    }
}

/// Where the arm was found.
#[derive(Debug, Clone, PartialEq)]
pub enum ArmReading {
    /// The simulated arm: every trial starts a new one at the start pose.
    Simulated,
    /// The arm could not be reached or read.
    Unreachable(String),
    /// A real arm, `cm` and `deg` from the next trial's start pose; `arrived` as homing counts
    /// it.
    At { cm: f64, deg: f64, arrived: bool },
}

/// The arm: connected, and at the next trial's start pose (the study screen brings it there
/// while h is held).
pub fn arm(reading: &ArmReading) -> Check {
    match reading {
        ArmReading::Simulated => {
            Check::pass(Item::Arm, "simulated: every trial starts at the start pose")
        }
        ArmReading::Unreachable(why) => Check::fail(Item::Arm, format!("not connected: {why}")),
        ArmReading::At { arrived: true, .. } => {
            Check::pass(Item::Arm, "connected, at the start pose")
        }
        ArmReading::At { cm, deg, .. } => Check::fail(
            Item::Arm,
            format!(
                "connected, {cm:.1} cm and {deg:.0}° from the start pose: hold h to bring it there"
            ),
        ),
    }
}

/// What one test prediction gave.
#[derive(Debug, Clone, PartialEq)]
pub struct TestAnswer {
    pub latency_ms: u64,
    /// How many of the four groups came with token probabilities.
    pub with_probabilities: usize,
    /// What could not be read, per group.
    pub errors: Vec<String>,
}

/// The LLM: which server and model, and one test prediction at the next trial's start, with
/// its latency and token probabilities for all four groups (without them the LLM methods
/// cannot select).
pub fn llm(endpoint: &str, model: &str, answer: &Result<TestAnswer, String>) -> Check {
    let at = format!("{model} at {endpoint}");
    match answer {
        Err(why) => Check::fail(Item::Llm, format!("{at}: no test prediction: {why}")),
        Ok(a) if a.with_probabilities < 4 => Check::fail(
            Item::Llm,
            format!(
                "{at}: test prediction in {} ms, but token probabilities for {} of 4 groups{}",
                a.latency_ms,
                a.with_probabilities,
                a.errors
                    .first()
                    .map_or(String::new(), |e| format!(" ({e})"))
            ),
        ),
        Ok(a) => Check::pass(
            Item::Llm,
            format!(
                "{at}: test prediction in {} ms, token probabilities present",
                a.latency_ms
            ),
        ),
    }
}

/// No LLM could be set up at all (no key, a bad URL): `why` says.
pub fn no_llm(why: &str) -> Check {
    Check::fail(Item::Llm, format!("none: {why}"))
}

/// The log folder: writable (a probe file was written and removed), and its free space in MiB
/// where it could be measured.
pub fn logs(folder: &Path, writable: &Result<(), String>, free_mib: Option<u64>) -> Check {
    let at = folder.display();
    match (writable, free_mib) {
        (Err(why), _) => Check::fail(Item::Logs, format!("{at} is not writable: {why}")),
        (Ok(()), Some(free)) if free < MIN_FREE_MIB => Check::fail(
            Item::Logs,
            format!("{at}: only {free} MiB free (at least {MIN_FREE_MIB} MiB needed)"),
        ),
        (Ok(()), Some(free)) => Check::pass(Item::Logs, format!("{at}: writable, {free} MiB free")),
        (Ok(()), None) => Check::pass(Item::Logs, format!("{at}: writable (free space unknown)")),
    }
}

/// The consoles' socket: listening at `socket` (`Ok(Some)`), none asked for (`Ok(None)`,
/// `--no-attach`), or not there.
pub fn consoles(socket: &Result<Option<&Path>, String>) -> Check {
    match socket {
        Ok(Some(path)) => Check::pass(
            Item::Consoles,
            format!("`lams attach` on this machine ({})", path.display()),
        ),
        Ok(None) => Check::pass(Item::Consoles, "none (--no-attach)"),
        Err(why) => Check::fail(Item::Consoles, format!("no socket: {why}")),
    }
}

/// The plan: the participant has trials in it, and what remains of them.
pub fn plan(
    participant: &str,
    schedule: &[ScheduledTrial],
    settled: usize,
    next: Option<&ScheduledTrial>,
) -> Check {
    let total = schedule.len();
    match next {
        _ if total == 0 => Check::fail(
            Item::Plan,
            format!("{participant} has no trials in the plan"),
        ),
        Some(t) => Check::pass(
            Item::Plan,
            format!(
                "{participant}: {settled} of {total} trials settled, {} to go; next trial {} \
                 ({}, layout {})",
                total - settled,
                t.number,
                t.task,
                t.layout
            ),
        ),
        None => Check::pass(
            Item::Plan,
            format!("{participant}: all {total} trials settled"),
        ),
    }
}

/// The checks of one pre-flight, in the order they are shown.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Checklist {
    pub checks: Vec<Check>,
}

impl Checklist {
    pub fn new(checks: Vec<Check>) -> Checklist {
        Checklist { checks }
    }

    /// Every check passed: the study may start.
    pub fn passed(&self) -> bool {
        self.checks.iter().all(|c| c.ok)
    }

    /// What failed.
    pub fn failed(&self) -> Vec<Item> {
        self.checks
            .iter()
            .filter(|c| !c.ok)
            .map(|c| c.item)
            .collect()
    }

    /// Replaces the check of `check.item` (e.g. the arm's, as it is brought home), or adds it.
    pub fn set(&mut self, check: Check) {
        match self.checks.iter_mut().find(|c| c.item == check.item) {
            Some(c) => *c = check,
            None => self.checks.push(check),
        }
    }

    /// Whether the study may start, the experimenter having overridden or not.
    pub fn verdict(&self, overridden: bool) -> Verdict {
        if self.passed() {
            Verdict::Go
        } else if overridden {
            Verdict::Overridden(self.failed())
        } else {
            Verdict::Refused(self.failed())
        }
    }
}

/// Whether the study may start.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Verdict {
    /// Every check passed.
    Go,
    /// These failed, and the experimenter started anyway.
    Overridden(Vec<Item>),
    /// These failed: the study does not start.
    Refused(Vec<Item>),
}

/// What a pre-flight line records.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Outcome {
    /// Every check passed.
    Passed,
    /// A check failed: the study waits.
    Failed,
    /// A check failed and the experimenter started the study anyway.
    Overridden,
}

/// One line of `preflight.jsonl`: a pre-flight's checks and what came of them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename = "preflight")]
pub struct PreflightRecord {
    /// When (RFC 3339, UTC).
    pub at: String,
    pub participant: String,
    /// The trial (its number in the schedule) the study was about to start.
    pub trial: usize,
    pub outcome: Outcome,
    /// What failed (for an override: what was overridden).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub failed: Vec<Item>,
    pub checks: Vec<Check>,
}

impl PreflightRecord {
    /// The record of `list` before `trial`, overridden or not.
    pub fn new(
        at: String,
        participant: &str,
        trial: usize,
        list: &Checklist,
        overridden: bool,
    ) -> PreflightRecord {
        let outcome = match list.verdict(overridden) {
            Verdict::Go => Outcome::Passed,
            Verdict::Overridden(_) => Outcome::Overridden,
            Verdict::Refused(_) => Outcome::Failed,
        };
        PreflightRecord {
            at,
            participant: participant.to_string(),
            trial,
            outcome,
            failed: list.failed(),
            checks: list.checks.clone(),
        }
    }
}

/// Whether the text of a `.jsonl` file is a pre-flight file (its first line a pre-flight
/// record): not a session log, not a questionnaire.
pub fn is_preflight(text: &str) -> bool {
    text.lines()
        .next()
        .and_then(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .is_some_and(|v| v["event"] == "preflight")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn good() -> Checklist {
        Checklist::new(vec![
            arm(&ArmReading::Simulated),
            llm(
                "http://127.0.0.1:8080/v1",
                "qwen",
                &Ok(TestAnswer {
                    latency_ms: 420,
                    with_probabilities: 4,
                    errors: vec![],
                }),
            ),
            logs(Path::new("/tmp/logs"), &Ok(()), Some(5000)),
            consoles(&Ok(None)),
        ])
    }

    #[test]
    fn every_check_passing_lets_the_study_go() {
        let l = good();
        assert!(l.passed());
        assert_eq!(l.verdict(false), Verdict::Go);
        assert!(
            l.checks[1]
                .detail
                .contains("qwen at http://127.0.0.1:8080/v1")
        );
        assert!(l.checks[1].detail.contains("420 ms"));
    }

    #[test]
    fn a_dead_llm_a_far_arm_and_an_unwritable_folder_refuse_until_overridden() {
        let mut l = good();
        l.set(llm(
            "http://127.0.0.1:9/v1",
            "m",
            &Err("connection refused".into()),
        ));
        l.set(arm(&ArmReading::At {
            cm: 23.4,
            deg: 40.0,
            arrived: false,
        }));
        l.set(logs(
            Path::new("/ro"),
            &Err("permission denied".into()),
            None,
        ));
        assert_eq!(l.checks.len(), 4, "set replaces");
        let failed = vec![Item::Arm, Item::Llm, Item::Logs];
        assert_eq!(l.verdict(false), Verdict::Refused(failed.clone()));
        assert_eq!(l.verdict(true), Verdict::Overridden(failed));
        assert!(l.checks[0].detail.contains("23.4 cm"));
        let r = PreflightRecord::new("t".into(), "P01", 1, &l, true);
        assert_eq!(r.outcome, Outcome::Overridden);
        let line = serde_json::to_string(&r).unwrap();
        assert!(line.starts_with(r#"{"event":"preflight","#), "{line}");
        assert!(line.contains(r#""failed":["arm","llm","logs"]"#), "{line}");
        assert!(is_preflight(&line));
        assert_eq!(serde_json::from_str::<PreflightRecord>(&line).unwrap(), r);
    }

    #[test]
    fn missing_probabilities_little_space_and_no_socket_fail() {
        let c = llm(
            "u",
            "m",
            &Ok(TestAnswer {
                latency_ms: 3,
                with_probabilities: 0,
                errors: vec!["up: no logprobs".into()],
            }),
        );
        assert!(!c.ok && c.detail.contains("0 of 4") && c.detail.contains("no logprobs"));
        assert!(!logs(Path::new("/x"), &Ok(()), Some(MIN_FREE_MIB - 1)).ok);
        assert!(logs(Path::new("/x"), &Ok(()), None).ok);
        assert!(!consoles(&Err("gone".into())).ok);
        assert!(!no_llm("no key").ok);
        assert!(!arm(&ArmReading::Unreachable("timeout".into())).ok);
        assert!(!plan("P99", &[], 0, None).ok);
    }
}
