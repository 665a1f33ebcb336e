//! Files a crash may tear, read as lams reads them: a session log (by the report, by
//! `lams shadow`, by a resumed study's schedule, by the report's rotation counts), a
//! questionnaire (by the report), a rule file (JSON, written atomically but maybe not by lams)
//! and a study plan (JSON). The first byte picks the kind; the rest is the file.
//!
//! Beside no panic, the property of a JSON Lines file: the same file torn in its last line (a
//! complete line of it cut short, with no newline after, as a crash leaves it) reads the same,
//! with at most a warning for the torn line: nothing else is lost. A whole-file JSON error names
//! the file and its line and column.
#![no_main]
lams_fuzz::capped!();

use lams::core::prompt::Prompt;
use lams::core::questionnaire::Questionnaire;
use lams::core::selection::Prediction;
use lams::session::LlmFailure;
use lams::session::methods::{Method, MethodSetup};
use lams::session::record::{LogMarks, read_header};
use lams::sim::lockstep::Responder;
use lams::sim::shadow::{Replay, live_methods};
use lams::store::learning::{self, LearningError};
use lams::study::plan::read_plan;
use lams::study::runner::logged_trial;
use std::path::Path;
use std::sync::LazyLock;
use std::time::Duration;

static SETUP: LazyLock<MethodSetup> = LazyLock::new(MethodSetup::default);

fuzz_target!(|data: &[u8]| {
    let Some((&kind, rest)) = data.split_first() else {
        return;
    };
    match kind % 4 {
        // The report and the runner read logs lossily (a torn multi-byte character is one
        // replacement character).
        0 => {
            let text = String::from_utf8_lossy(rest);
            session_log(&text);
            if let Some(torn) = torn(&text, kind) {
                same_log(&text, &torn);
            }
        }
        1 => {
            let text = String::from_utf8_lossy(rest);
            questionnaire(&text);
            if let Some(torn) = torn(&text, kind) {
                same_questionnaire(&text, &torn);
            }
        }
        2 => {
            if let Ok(text) = std::str::from_utf8(rest) {
                learning_file(text);
            }
        }
        _ => {
            if let Ok(text) = std::str::from_utf8(rest) {
                plan(text);
            }
        }
    }
});

/// `text` up to its last newline, then its last complete line cut short (where `kind`'s high
/// bits say), as a crash writing one more line would leave it: `None` if `text` has no such
/// line (a line that is a JSON object, so any cut of it is not one).
fn torn(text: &str, kind: u8) -> Option<String> {
    let whole = &text[..text.rfind('\n')? + 1];
    let last = whole[..whole.len() - 1].rsplit('\n').next()?.trim();
    if !matches!(serde_json::from_str(last), Ok(serde_json::Value::Object(_))) {
        return None;
    }
    let mut cut = last.len() * (kind as usize >> 2) / 64;
    while !last.is_char_boundary(cut) {
        cut -= 1;
    }
    let fragment = last[..cut].trim_end();
    if fragment.is_empty() {
        return None;
    }
    Some(format!("{whole}{fragment}"))
}

const LOG: &str = "/fuzz/logs/P01/water-pouring/fuzz.jsonl";

/// An LLM that never answers: the LLM methods replay with their modes kept.
struct Silent;

impl Responder for Silent {
    fn predict(&mut self, _: &Prompt) -> (Duration, Result<Prediction, LlmFailure>) {
        (Duration::ZERO, Err(LlmFailure::no_llm("fuzzing")))
    }
    fn write_rules(&mut self, _: &Prompt) -> (Duration, Result<String, LlmFailure>) {
        (Duration::ZERO, Err(LlmFailure::no_llm("fuzzing")))
    }
}

/// Everything that reads a log, on `text`.
fn session_log(text: &str) {
    let path = Path::new(LOG);
    match lams::report::log::parse_log(path, text) {
        Ok((record, warnings)) => {
            assert_eq!(record.file, path);
            assert!(warnings.iter().all(|w| w.file == path));
        }
        Err(e) => {
            assert!(e.to_string().contains(LOG), "{e}");
        }
    }
    let _ = lams::report::rotation::count_log(text);
    let _ = LogMarks::of(text);
    let _ = logged_trial(path, text);
    let _ = live_methods(text);
    let _ = shadow(text);
}

/// `lams shadow` on the log: the live methods counted, two more replayed offline, when the log
/// names a built-in task (a task named by a path would be read from disk).
fn shadow(text: &str) -> Option<lams::sim::shadow::ShadowTrial> {
    let first = text.lines().find(|l| !l.trim().is_empty())?;
    let task = read_header::<String>(first).ok()?.header.task;
    let methods: &[Method] = if lams::core::task::Task::builtin_names().contains(&task.as_str()) {
        &[Method::Heuristic, Method::Lams, Method::Memory]
    } else {
        &[]
    };
    let replay = Replay {
        methods,
        setup: &SETUP,
        config_dir: None,
        offline_only: false,
    };
    replay
        .trial(Path::new(LOG), text, &mut Silent, &mut Default::default())
        .ok()
}

/// The torn log reads as the whole one: the same trial and counts, the warnings of the whole
/// one and one more for the torn line.
fn same_log(whole: &str, torn: &str) {
    let path = Path::new(LOG);
    let whole_end = &whole[..whole.rfind('\n').unwrap() + 1];
    if let Ok((record, mut warnings)) = lams::report::log::parse_log(path, whole_end) {
        let (torn_record, torn_warnings) =
            lams::report::log::parse_log(path, torn).expect("a torn log still reads");
        assert_eq!(torn_record, record, "the torn line changed the trial");
        let line = whole_end.split('\n').count();
        let (mut at_torn, others): (Vec<_>, Vec<_>) = torn_warnings
            .into_iter()
            .partition(|w| w.line == Some(line));
        let w = at_torn.pop().expect("the torn line is warned about");
        assert!(at_torn.is_empty() && w.message.contains("torn"), "{w:?}");
        warnings.sort_by(|a, b| (a.line, &a.message).cmp(&(b.line, &b.message)));
        let mut others = others;
        others.sort_by(|a, b| (a.line, &a.message).cmp(&(b.line, &b.message)));
        assert_eq!(others, warnings, "the torn line changed the other warnings");
    }
    assert_eq!(
        logged_trial(path, torn),
        logged_trial(path, whole_end),
        "the torn line changed what a resumed study sees"
    );
    assert_eq!(LogMarks::of(torn), LogMarks::of(whole_end));
    assert_eq!(live_methods(torn), live_methods(whole_end));
    if let (Some(t), Some(w)) = (shadow(torn), shadow(whole_end)) {
        assert_eq!(
            (t.real, &t.estimates),
            (w.real, &w.estimates),
            "shadow counts changed"
        );
        assert!(
            (w.unreadable..=w.unreadable + 1).contains(&t.unreadable),
            "more than the torn line unreadable"
        );
    }
}

const QUESTIONNAIRE: &str = "/fuzz/logs/P01/water-pouring/questionnaire.jsonl";

fn questionnaire(text: &str) {
    if let Ok(q) = Questionnaire::parse(Path::new(QUESTIONNAIRE), text) {
        let (merged, _) = lams::report::preferences::merged(vec![q]);
        let _ = lams::report::preferences::aggregate(&merged);
    }
}

/// The torn questionnaire reads as the whole one.
fn same_questionnaire(whole: &str, torn: &str) {
    let path = Path::new(QUESTIONNAIRE);
    let whole_end = &whole[..whole.rfind('\n').unwrap() + 1];
    if let Ok(q) = Questionnaire::parse(path, whole_end) {
        let t = Questionnaire::parse(path, torn).expect("a torn questionnaire still reads");
        assert_eq!(t, q, "the torn line changed the questionnaire");
    }
}

fn learning_file(text: &str) {
    let path = Path::new("/fuzz/learning/P01/water-pouring.json");
    match learning::parse(path, text, "water-pouring") {
        Ok(_) => {}
        Err(e) => {
            let shown = e.to_string();
            assert!(
                shown.contains("/fuzz/learning/P01/water-pouring.json"),
                "{shown}"
            );
            if let LearningError::Corrupt { reason, .. } = &e {
                assert!(
                    reason.contains(" line ") && reason.contains(" column "),
                    "{shown}"
                );
            }
        }
    }
}

fn plan(text: &str) {
    let path = Path::new("/fuzz/plan.json");
    if let Err(e) = read_plan(path, text) {
        assert!(e.line >= 1, "no line: {e}");
        assert!(e.to_string().starts_with("/fuzz/plan.json:"), "{e}");
    }
}
