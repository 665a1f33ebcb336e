//! The preference questionnaire's analysis: per task and question, how many participants chose
//! each offered method, their share, and the exact multinomial test against equal preference;
//! as Markdown, CSV and a figure (share per method, one group per question, one panel per task).
//!
//! A participant's questionnaire files for a task are one questionnaire: merged in the order
//! they were started, a later answer to a question replacing an earlier one (each merge is a
//! warning). Methods offered in a question are those on the questionnaires'
//! label keys, less Grouped Mapping in question 4.

use super::LogWarning;
use super::figure::{Bar, BarChart, BarGroup, Panel};
use super::multinomial::{Multinomial, MultinomialMethod, multinomial_equal};
use super::table::{csv_field, method_order};
use crate::core::questionnaire::{GROUPED, QUESTIONS, Questionnaire};
use std::fmt::Write as _;

/// One question of one task.
#[derive(Debug, Clone, PartialEq)]
pub struct PreferenceRow {
    pub task: String,
    pub question: u8,
    /// Every offered method (table order) and how many chose it.
    pub counts: Vec<(String, u64)>,
    pub test: Multinomial,
}

impl PreferenceRow {
    pub fn answers(&self) -> u64 {
        self.counts.iter().map(|(_, c)| c).sum()
    }
}

/// One questionnaire per participant and task: a participant's files of one task (a
/// questionnaire broken off and resumed) are merged (`core::questionnaire::merge`: a later
/// answer to a question replaces an earlier one), and each merge is a warning naming its files.
pub fn merged(qs: Vec<Questionnaire>) -> (Vec<Questionnaire>, Vec<LogWarning>) {
    let merged = crate::core::questionnaire::merge(qs);
    let warnings = merged
        .iter()
        .filter(|q| !q.merged.is_empty())
        .map(|q| LogWarning {
            file: q.file.clone(),
            line: None,
            message: format!(
                "the questionnaire of {} for {} is in {} files (broken off and resumed); merged \
                 with {}: a later answer to a question replaces an earlier one",
                q.participant,
                q.task,
                q.merged.len() + 1,
                q.merged
                    .iter()
                    .map(|f| f.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        })
        .collect();
    (merged, warnings)
}

/// The rows, by task (sorted) and question.
pub fn aggregate(qs: &[Questionnaire]) -> Vec<PreferenceRow> {
    let mut tasks: Vec<&str> = qs.iter().map(|q| q.task.as_str()).collect();
    tasks.sort();
    tasks.dedup();
    let mut rows = Vec::new();
    for task in tasks {
        let of_task: Vec<&Questionnaire> = qs.iter().filter(|q| q.task == task).collect();
        let mut methods: Vec<&str> = of_task
            .iter()
            .flat_map(|q| q.labels.iter().map(|l| l.method.as_str()))
            .collect();
        methods.sort_by(|a, b| method_order(a, b));
        methods.dedup();
        for question in &QUESTIONS {
            let offered: Vec<&str> = methods
                .iter()
                .copied()
                .filter(|m| question.offers_grouped || *m != GROUPED)
                .collect();
            let counts: Vec<(String, u64)> = offered
                .iter()
                .map(|m| {
                    let c = of_task
                        .iter()
                        .filter(|q| {
                            q.answers
                                .iter()
                                .any(|(n, chosen)| *n == question.number && chosen == m)
                        })
                        .count() as u64;
                    (m.to_string(), c)
                })
                .collect();
            let test = multinomial_equal(&counts.iter().map(|(_, c)| *c).collect::<Vec<_>>());
            rows.push(PreferenceRow {
                task: task.to_string(),
                question: question.number,
                counts,
                test,
            });
        }
    }
    rows
}

fn short(number: u8) -> &'static str {
    crate::core::questionnaire::question(number).map_or("?", |q| q.short)
}

fn p_text(test: &Multinomial) -> String {
    match test.p {
        None => "–".into(),
        Some(p) if p < 0.001 => "< 0.001".into(),
        Some(p) => format!("{p:.3}"),
    }
}

fn method_note(test: &Multinomial) -> &'static str {
    match test.method {
        MultinomialMethod::Exact => "exact",
        MultinomialMethod::ChiSquare => "chi-square",
    }
}

/// The preferences as Markdown: one table per task.
pub fn render_markdown(rows: &[PreferenceRow]) -> String {
    let mut out = String::from(
        "## Preferences\n\nParticipants choosing each method, per question; p: exact multinomial test against equal preference.\n",
    );
    let mut task: Option<&str> = None;
    for row in rows {
        if task != Some(row.task.as_str()) {
            task = Some(&row.task);
            let _ = writeln!(
                out,
                "\n### {}\n\n| question | choices | n | p |\n|---|---|---:|---:|",
                row.task
            );
        }
        let n = row.answers();
        let choices: Vec<String> = row
            .counts
            .iter()
            .map(|(m, c)| {
                if n == 0 {
                    format!("{m} {c}")
                } else {
                    format!("{m} {c} ({:.0} %)", *c as f64 * 100.0 / n as f64)
                }
            })
            .collect();
        let _ = writeln!(
            out,
            "| {} {} | {} | {n} | {} |",
            row.question,
            short(row.question),
            choices.join(", "),
            p_text(&row.test)
        );
    }
    out
}

/// One CSV row per task × question × method.
pub fn render_csv(rows: &[PreferenceRow]) -> String {
    let mut out = String::from("task,question,question_text,method,count,n,share,p,p_method\n");
    for row in rows {
        let n = row.answers();
        for (m, c) in &row.counts {
            let share = if n == 0 {
                String::new()
            } else {
                format!("{:.4}", *c as f64 / n as f64)
            };
            let _ = writeln!(
                out,
                "{},{},{},{},{c},{n},{share},{},{}",
                csv_field(&row.task),
                row.question,
                csv_field(short(row.question)),
                csv_field(m),
                row.test.p.map(|p| format!("{p:.6}")).unwrap_or_default(),
                method_note(&row.test)
            );
        }
    }
    out
}

/// The figure: per task a panel, per question a group, per method its share in percent.
pub fn chart(rows: &[PreferenceRow]) -> BarChart {
    let mut series: Vec<String> = rows
        .iter()
        .flat_map(|r| r.counts.iter().map(|(m, _)| m.clone()))
        .collect();
    series.sort_by(|a, b| method_order(a, b));
    series.dedup();
    let mut panels: Vec<Panel> = Vec::new();
    for row in rows {
        if panels.last().is_none_or(|p| p.title != row.task) {
            panels.push(Panel {
                title: row.task.clone(),
                groups: Vec::new(),
            });
        }
        let n = row.answers();
        let bars = row
            .counts
            .iter()
            .filter_map(|(m, c)| {
                let series = series.iter().position(|s| s == m)?;
                let share = if n == 0 {
                    0.0
                } else {
                    *c as f64 * 100.0 / n as f64
                };
                Some(Bar {
                    series,
                    value: share,
                    error: None,
                    title: format!(
                        "{} · {} · {m}: {c} of {n} ({share:.0} %)",
                        row.task,
                        short(row.question)
                    ),
                })
            })
            .collect();
        if let Some(panel) = panels.last_mut() {
            panel.groups.push(BarGroup {
                label: format!("Q{}", row.question),
                bars,
            });
        }
    }
    BarChart {
        series,
        panels,
        y_label: "% of participants".into(),
        y_max: Some(100.0),
        empty: "no questionnaires".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::questionnaire::Label;
    use std::path::PathBuf;

    fn q(participant: &str, task: &str, answers: &[(u8, &str)]) -> Questionnaire {
        Questionnaire {
            file: PathBuf::from(format!("{participant}-{task}.jsonl")),
            participant: participant.into(),
            task: task.into(),
            started: String::new(),
            labels: ["lams", "static-llm", "heuristic", "grouped"]
                .iter()
                .enumerate()
                .map(|(i, m)| Label {
                    label: ((b'A' + i as u8) as char).to_string(),
                    method: m.to_string(),
                })
                .collect(),
            answers: answers.iter().map(|(n, m)| (*n, m.to_string())).collect(),
            comment: None,
            complete: true,
            merged: Vec::new(),
        }
    }

    #[test]
    fn counts_shares_and_tests_per_question() {
        let mut qs: Vec<Questionnaire> = (0..8)
            .map(|i| {
                q(
                    &format!("P{i}"),
                    "water-pouring",
                    &[(1, "lams"), (4, "lams")],
                )
            })
            .collect();
        qs.push(q(
            "P8",
            "water-pouring",
            &[(1, "grouped"), (4, "heuristic")],
        ));
        qs.push(q("P9", "water-pouring", &[(1, "static-llm")]));
        let rows = aggregate(&qs);
        assert_eq!(rows.len(), 5);
        let q1 = &rows[0];
        assert_eq!(q1.question, 1);
        assert_eq!(q1.answers(), 10);
        let lams = q1.counts.iter().find(|(m, _)| m == "lams").unwrap().1;
        assert_eq!(lams, 8);
        // (8, 1, 1, 0) of 10: checked by enumerating all 286 outcomes independently.
        assert!(
            (q1.test.p.unwrap() - 0.001_663_208).abs() < 1e-8,
            "{:?}",
            q1.test
        );
        let q4 = &rows[3];
        assert!(
            q4.counts.iter().all(|(m, _)| m != "grouped"),
            "Grouped Mapping is not a choice in question 4"
        );
        assert_eq!(q4.answers(), 9);
        let q2 = &rows[1];
        assert_eq!(q2.answers(), 0);
        assert_eq!(q2.test.p, None);
        let md = render_markdown(&rows);
        assert!(md.contains("| 1 least effort | lams 8 (80 %)"), "{md}");
        let csv = render_csv(&rows);
        assert!(
            csv.contains("water-pouring,1,least effort,lams,8,10,0.8000,"),
            "{csv}"
        );
        let chart = chart(&rows);
        assert_eq!(chart.panels.len(), 1);
        assert_eq!(chart.panels[0].groups.len(), 5);
        assert_eq!(chart.panels[0].groups[0].bars[0].value, 80.0);
    }

    #[test]
    fn a_participant_s_questionnaires_of_a_task_are_merged_the_later_answer_counting() {
        let at = |mut q: Questionnaire, t: &str, file: &str| {
            q.started = t.into();
            q.file = file.into();
            q
        };
        // Broken off after two answers, resumed, question 1 changed; then three more.
        let first = at(
            q("P1", "book-storage", &[(1, "grouped"), (2, "heuristic")]),
            "2026-12-16T08:00:00Z",
            "questionnaire-book-storage-20261216T080000Z.jsonl",
        );
        let second = at(
            q("P1", "book-storage", &[(1, "lams"), (3, "lams")]),
            "2026-12-16T08:00:00Z",
            "questionnaire-book-storage-20261216T080000Z-1.jsonl",
        );
        let third = at(
            q("P1", "book-storage", &[(4, "static-llm"), (5, "lams")]),
            "2026-12-16T08:01:00Z",
            "questionnaire-book-storage-20261216T080100Z.jsonl",
        );
        let other = at(
            q("P2", "book-storage", &[(1, "lams")]),
            "2026-12-16T08:30:00Z",
            "p2.jsonl",
        );
        let (kept, warnings) = merged(vec![third, other, second, first]);
        assert_eq!(kept.len(), 2);
        assert_eq!(warnings.len(), 1, "{warnings:?}");
        assert!(
            warnings[0].message.contains("is in 3 files"),
            "{}",
            warnings[0].message
        );
        let p1 = kept.iter().find(|k| k.participant == "P1").unwrap();
        let answers: Vec<(u8, &str)> = p1.answers.iter().map(|(n, m)| (*n, m.as_str())).collect();
        assert_eq!(
            answers,
            [
                (1, "lams"),
                (2, "heuristic"),
                (3, "lams"),
                (4, "static-llm"),
                (5, "lams")
            ]
        );
        assert_eq!(
            p1.file,
            PathBuf::from("questionnaire-book-storage-20261216T080100Z.jsonl")
        );
        let rows = aggregate(&kept);
        assert!(rows.iter().all(|r| r.answers() >= 1));
    }
}
