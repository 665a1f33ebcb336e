//! The study's preference questionnaire (the model; `store::questionnaire` writes its files), asked after a task's last trial: its five questions,
//! the neutral labels the participant knew the methods by, and the answer file — one JSON line
//! per event, appended and flushed as each answer is given, so a crash loses at most the answer
//! being written.
//!
//! A questionnaire file (`questionnaire-<task>-<stamp>.jsonl` beside the participant's session
//! logs) starts with a `questionnaire-start` line holding the label-to-method key; each
//! `answer` line names a question, the label chosen and the method behind it; a `comment`
//! line holds the participant's free text; `questionnaire-end` closes it. A later answer to
//! the same question replaces an earlier one (the participant changed their mind).
//!
//! A questionnaire broken off (a crash, Ctrl-C) is resumed in a new file: no file is written
//! to again once closed. A participant's files for one task are one questionnaire
//! ([`merge`]): read in the order they were started, a later answer to a question replaces an
//! earlier one, the last comment counts, and it is complete when one of them is.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The questionnaire files' schema version.
pub const SCHEMA: u32 = 1;

/// One of the paper's five questions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Question {
    /// 1 to 5, as the paper numbers them.
    pub number: u8,
    /// As the participant reads it.
    pub text: &'static str,
    /// For tables and figures.
    pub short: &'static str,
    /// Whether Grouped Mapping is among the choices (not for "when and why the mode switched":
    /// Grouped Mapping switches only when the user presses X).
    pub offers_grouped: bool,
}

/// The questions, in the order they are asked.
pub const QUESTIONS: [Question; 5] = [
    Question {
        number: 1,
        text: "Which method needed the least mental effort?",
        short: "least effort",
        offers_grouped: true,
    },
    Question {
        number: 2,
        text: "With which method was it easiest to complete the task?",
        short: "easiest to complete",
        offers_grouped: true,
    },
    Question {
        number: 3,
        text: "Which method needed the fewest corrections?",
        short: "fewest corrections",
        offers_grouped: true,
    },
    Question {
        number: 4,
        text: "With which method was it easiest to understand when and why the mode switched?",
        short: "easiest to understand",
        offers_grouped: false,
    },
    Question {
        number: 5,
        text: "Which method was the most satisfying?",
        short: "most satisfying",
        offers_grouped: true,
    },
];

/// The question numbered `number`.
pub fn question(number: u8) -> Option<&'static Question> {
    QUESTIONS.iter().find(|q| q.number == number)
}

/// The method Grouped Mapping is known by in logs; the participant sees it by name.
pub const GROUPED: &str = "grouped";

/// A method as the participant knew it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Label {
    /// "A", "B", … in the order the participant first used them, or "Grouped Mapping".
    pub label: String,
    pub method: String,
}

/// Neutral labels for `methods` in the order the participant first met them: A, B, C, … for
/// the blind methods, Grouped Mapping by its name (it has its own button, so it was never
/// hidden).
pub fn labels(methods_in_order: &[String]) -> Vec<Label> {
    let mut out: Vec<Label> = Vec::new();
    let mut next = b'A';
    for m in methods_in_order {
        if out.iter().any(|l| &l.method == m) {
            continue;
        }
        let label = if m == GROUPED {
            "Grouped Mapping".to_string()
        } else {
            let l = (next as char).to_string();
            next = next.saturating_add(1);
            l
        };
        out.push(Label {
            label,
            method: m.clone(),
        });
    }
    out
}

/// The choices for `question`: every label, less Grouped Mapping where it is not offered.
pub fn choices<'a>(labels: &'a [Label], question: &Question) -> Vec<&'a Label> {
    labels
        .iter()
        .filter(|l| question.offers_grouped || l.method != GROUPED)
        .collect()
}

/// One line of a questionnaire file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "kebab-case")]
pub enum QuestionnaireRecord {
    QuestionnaireStart {
        schema: u32,
        participant: String,
        task: String,
        /// When it was asked (RFC 3339, UTC).
        started: String,
        labels: Vec<Label>,
    },
    Answer {
        question: u8,
        label: String,
        method: String,
    },
    Comment {
        text: String,
    },
    QuestionnaireEnd,
}

/// A questionnaire as read back: the last answer per question counts.
#[derive(Debug, Clone, PartialEq)]
pub struct Questionnaire {
    pub file: PathBuf,
    pub participant: String,
    pub task: String,
    /// When it was asked, as its start line says (RFC 3339, UTC).
    pub started: String,
    pub labels: Vec<Label>,
    /// (question number, method) in question order, one per answered question.
    pub answers: Vec<(u8, String)>,
    pub comment: Option<String>,
    /// It has its `questionnaire-end` line.
    pub complete: bool,
    /// The earlier files of the same participant and task merged into this one ([`merge`]),
    /// oldest first; empty for a questionnaire read from one file.
    pub merged: Vec<PathBuf>,
}

/// Why a file is not a usable questionnaire.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum QuestionnaireError {
    #[error("the first line is not a questionnaire-start record")]
    NotAQuestionnaire,
    #[error("schema {found} is newer than this lams reads ({SCHEMA})")]
    Schema { found: u32 },
    #[error("line {line}: {message}")]
    Line { line: usize, message: String },
}

impl Questionnaire {
    /// Reads a questionnaire file's text. A last line torn by a crash (no newline after it) is
    /// left out; any other line that does not parse, or an answer to no question or naming a
    /// method the key lacks, is an error.
    pub fn parse(file: &Path, text: &str) -> Result<Questionnaire, QuestionnaireError> {
        let lines: Vec<&str> = text.lines().collect();
        // lams writes whole lines: one with its newline was written to its end.
        let torn = !text.ends_with('\n');
        let mut records = Vec::new();
        for (i, line) in lines.iter().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            match serde_json::from_str::<QuestionnaireRecord>(line) {
                Ok(r) => records.push((i + 1, r)),
                Err(_) if torn && i + 1 == lines.len() && i > 0 => {}
                Err(e) if i == 0 => {
                    let _ = e;
                    return Err(QuestionnaireError::NotAQuestionnaire);
                }
                Err(e) => {
                    return Err(QuestionnaireError::Line {
                        line: i + 1,
                        message: e.to_string(),
                    });
                }
            }
        }
        let mut it = records.into_iter();
        let Some((
            _,
            QuestionnaireRecord::QuestionnaireStart {
                schema,
                participant,
                task,
                started,
                labels,
            },
        )) = it.next()
        else {
            return Err(QuestionnaireError::NotAQuestionnaire);
        };
        if schema > SCHEMA {
            return Err(QuestionnaireError::Schema { found: schema });
        }
        let mut q = Questionnaire {
            file: file.to_path_buf(),
            participant,
            task,
            started,
            labels,
            answers: Vec::new(),
            comment: None,
            complete: false,
            merged: Vec::new(),
        };
        for (line, record) in it {
            match record {
                QuestionnaireRecord::Answer {
                    question: n,
                    method,
                    ..
                } => {
                    if question(n).is_none() {
                        return Err(QuestionnaireError::Line {
                            line,
                            message: format!("there is no question {n} (1 to 5)"),
                        });
                    }
                    if !q.labels.iter().any(|l| l.method == method) {
                        return Err(QuestionnaireError::Line {
                            line,
                            message: format!("\"{method}\" is not among the labelled methods"),
                        });
                    }
                    q.answers.retain(|(k, _)| *k != n);
                    q.answers.push((n, method));
                }
                QuestionnaireRecord::Comment { text } => q.comment = Some(text),
                QuestionnaireRecord::QuestionnaireEnd => q.complete = true,
                QuestionnaireRecord::QuestionnaireStart { .. } => {
                    return Err(QuestionnaireError::Line {
                        line,
                        message: "a second questionnaire-start".into(),
                    });
                }
            }
        }
        q.answers.sort_by_key(|(n, _)| *n);
        Ok(q)
    }
}

/// The order files were started in: the start time, then the number a file created in the
/// same second carries (`…Z-1.jsonl` after `…Z.jsonl`), then the name.
fn started_order(q: &Questionnaire) -> (String, u32, PathBuf) {
    let n = q
        .file
        .file_stem()
        .and_then(|s| s.to_str())
        .and_then(|s| s.rsplit_once('-'))
        .filter(|(stamp, n)| stamp.ends_with('Z') && n.bytes().all(|b| b.is_ascii_digit()))
        .and_then(|(_, n)| n.parse().ok())
        .unwrap_or(0);
    (q.started.clone(), n, q.file.clone())
}

/// Merges each participant's questionnaire files of one task into one questionnaire (the
/// module's rule): answers in the order the files were started, the later answer to a question
/// replacing the earlier; the last comment; complete if any file is; the labels of every file
/// (a method once). The merged one is named by its newest file, started when its first was,
/// and lists the earlier files in `merged`. Returned in the order of their first files.
pub fn merge(mut qs: Vec<Questionnaire>) -> Vec<Questionnaire> {
    qs.sort_by_key(started_order);
    let mut out: Vec<Questionnaire> = Vec::new();
    for q in qs {
        let Some(m) = out
            .iter_mut()
            .find(|m| m.participant == q.participant && m.task == q.task)
        else {
            out.push(q);
            continue;
        };
        for (n, method) in q.answers {
            m.answers.retain(|(k, _)| *k != n);
            m.answers.push((n, method));
        }
        m.answers.sort_by_key(|(n, _)| *n);
        for l in q.labels {
            if !m.labels.iter().any(|k| k.method == l.method) {
                m.labels.push(l);
            }
        }
        if q.comment.is_some() {
            m.comment = q.comment;
        }
        m.complete |= q.complete;
        let earlier = std::mem::replace(&mut m.file, q.file);
        m.merged.push(earlier);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn methods(names: &[&str]) -> Vec<String> {
        names.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn labels_follow_first_use_and_name_grouped_mapping() {
        let l = labels(&methods(&[
            "heuristic",
            "grouped",
            "lams",
            "heuristic",
            "static-llm",
        ]));
        let pairs: Vec<(&str, &str)> = l
            .iter()
            .map(|l| (l.label.as_str(), l.method.as_str()))
            .collect();
        assert_eq!(
            pairs,
            [
                ("A", "heuristic"),
                ("Grouped Mapping", "grouped"),
                ("B", "lams"),
                ("C", "static-llm")
            ]
        );
        let q4 = question(4).unwrap();
        assert_eq!(
            choices(&l, q4).len(),
            3,
            "Grouped Mapping is not offered in question 4"
        );
        assert_eq!(choices(&l, question(1).unwrap()).len(), 4);
    }

    /// Found by fuzzing (fuzz/regressions/torn_files/questionnaire-whole-last-line-*): a last
    /// line that did not parse was left out as torn even when its newline showed it was written
    /// whole, so the same file lost an answer silently, yet failed once one more line was
    /// appended after it.
    #[test]
    fn a_whole_last_line_that_does_not_parse_is_an_error_and_a_torn_one_is_left_out() {
        let start = r#"{"event":"questionnaire-start","schema":1,"participant":"P1","task":"t","started":"x","labels":[{"label":"A","method":"lams"}]}"#;
        let answer = r#"{"event":"answer","question":1,"label":"A","method":"lams"}"#;
        let bad = r#"{"event":"answer","question":2,"labelevent":"a first felt faster"}"#;
        let p = Path::new("q.jsonl");
        let e = Questionnaire::parse(p, &format!("{start}\n{answer}\n{bad}\n")).unwrap_err();
        assert!(
            matches!(&e, QuestionnaireError::Line { line: 3, message } if message.contains("label")),
            "{e}"
        );
        // The same line cut short by a crash, and the file whole before it, read alike.
        let whole = Questionnaire::parse(p, &format!("{start}\n{answer}\n")).unwrap();
        let torn = Questionnaire::parse(p, &format!("{start}\n{answer}\n{}", &bad[..30])).unwrap();
        assert_eq!(torn, whole);
        assert_eq!(torn.answers, [(1, "lams".to_string())]);
    }

    #[test]
    fn bad_lines_are_errors_with_their_line() {
        let start = r#"{"event":"questionnaire-start","schema":1,"participant":"P1","task":"t","started":"x","labels":[{"label":"A","method":"lams"}]}"#;
        let p = Path::new("q.jsonl");
        let e = Questionnaire::parse(
            p,
            &format!("{start}\n{{\"event\":\"answer\",\"question\":9,\"label\":\"A\",\"method\":\"lams\"}}\n"),
        )
        .unwrap_err();
        assert_eq!(
            e,
            QuestionnaireError::Line {
                line: 2,
                message: "there is no question 9 (1 to 5)".into()
            }
        );
        let e = Questionnaire::parse(
            p,
            &format!("{start}\n{{\"event\":\"answer\",\"question\":1,\"label\":\"B\",\"method\":\"memory\"}}\n{{\"event\":\"questionnaire-end\"}}\n"),
        )
        .unwrap_err();
        assert!(matches!(e, QuestionnaireError::Line { line: 2, .. }), "{e}");
        assert_eq!(
            Questionnaire::parse(p, "{\"event\":\"log-start\"}\n").unwrap_err(),
            QuestionnaireError::NotAQuestionnaire
        );
        assert_eq!(
            Questionnaire::parse(p, "").unwrap_err(),
            QuestionnaireError::NotAQuestionnaire
        );
    }
}
