//! `lams report` on a study's folder: repeated trials count once (the repeat), skip records
//! and questionnaires are not trials, and the questionnaires make the preference outputs.

use lams::core::questionnaire::{QuestionnaireRecord, labels};
use lams::report::{FontSource, ReportOptions, report};
use lams::store::questionnaire::QuestionnaireLog;
use std::path::Path;

fn write_log(dir: &Path, name: &str, method: &str, switches: u32, extra: &[&str]) {
    let mut lines = vec![
        format!(
            r#"{{"event":"log-start","schema":1,"participant":"P01","task":"water-pouring","layout":0,"trial":1,"method":"{method}","started":"2026-12-16T07:00:00Z","lams_version":"0.1.0"}}"#
        ),
        format!(
            r#"{{"event":"trial-start","at_ms":0,"task":"water-pouring","layout":0,"trial":1,"method":"{method}","mode":["move-forward","move-backward","move-left","move-right"]}}"#
        ),
        format!(
            r#"{{"event":"trial-end","at_ms":1000,"switches":{switches},"success":true,"reason":"task-complete"}}"#
        ),
    ];
    lines.extend(extra.iter().map(|s| s.to_string()));
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(dir.join(name), lines.join("\n") + "\n").unwrap();
}

#[test]
fn repeats_skips_and_questionnaires_in_a_study_folder() {
    let logs = tempfile::tempdir().unwrap();
    let dir = logs.path().join("P01/water-pouring");
    // A failed trial, repeated: only the repeat's 4 switches count.
    write_log(
        &dir,
        "a.jsonl",
        "lams",
        11,
        &[r#"{"event":"trial-repeated","at":"2026-12-16T07:05:00Z","reason":"experimenter"}"#],
    );
    write_log(&dir, "b.jsonl", "lams", 4, &[]);
    // A skipped trial of another method: a header and the skip, no trial.
    std::fs::write(
        dir.join("c.jsonl"),
        concat!(
            r#"{"event":"log-start","schema":1,"participant":"P01","task":"water-pouring","layout":0,"trial":1,"method":"grouped","started":"x","lams_version":"0.1.0"}"#,
            "\n",
            r#"{"event":"trial-skipped","at":"x","reason":"arm fault"}"#,
            "\n"
        ),
    )
    .unwrap();
    write_log(&dir, "d.jsonl", "static-llm", 9, &[]);
    // A trial repeated whose repeat was never run.
    write_log(
        &dir,
        "e.jsonl",
        "heuristic",
        7,
        &[r#"{"event":"trial-repeated","at":"2026-12-16T07:09:00Z","reason":"experimenter"}"#],
    );
    let methods: Vec<String> = ["lams", "static-llm"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let mut q = QuestionnaireLog::create(
        &dir,
        "P01",
        "water-pouring",
        "2026-12-16T08:00:00Z",
        &labels(&methods),
    )
    .unwrap();
    for n in 1..=5 {
        q.write(&QuestionnaireRecord::Answer {
            question: n,
            label: "A".into(),
            method: "lams".into(),
        })
        .unwrap();
    }
    q.write(&QuestionnaireRecord::QuestionnaireEnd).unwrap();
    drop(q);

    let out = tempfile::tempdir().unwrap();
    let opts = ReportOptions {
        font: FontSource::NoText,
        ..ReportOptions::default()
    };
    let summary = report(logs.path(), out.path(), &opts).unwrap();
    assert_eq!(summary.trials, 2, "{summary}");
    assert_eq!(summary.skipped, 0, "{summary}");
    assert_eq!(summary.repeated, 2);
    // What was not counted, in words: the repeats, a skip that left its condition without a
    // log, a repeat never run, and the cells left empty by them.
    let said = summary.to_string();
    for line in [
        "2 repeated trial logs not counted: their repeats count instead\n",
        "P01 · water-pouring · trial 1 · grouped: skipped (arm fault); no log counts for it\n",
        "P01 · water-pouring · trial 1 · heuristic: repeated, and no repeat is logged; no log \
         counts for it\n",
        "water-pouring · grouped · trial 1: no log counted in this cell; every log of it was \
         repeated or skipped\n",
        "water-pouring · heuristic · trial 1: no log counted in this cell; every log of it was \
         repeated or skipped\n",
    ] {
        assert!(said.contains(line), "{line}\n{said}");
    }
    assert!(
        !said.contains("lams: repeated"),
        "the repeat of lams counts: {said}"
    );
    assert!(summary.warnings.is_empty(), "{summary}");
    let lams = summary
        .table
        .rows
        .iter()
        .find(|r| r.method == "lams")
        .unwrap();
    assert_eq!(lams.manual_switches.mean, 4.0, "the repeat counts");
    assert_eq!(summary.preferences.len(), 5);
    for name in [
        "preferences.csv",
        "preferences.svg",
        "preferences.png",
        "rotation.csv",
        "glmm.csv",
        "glmm.R",
    ] {
        assert!(out.path().join(name).is_file(), "{name}");
    }
    let glmm = std::fs::read_to_string(out.path().join("glmm.csv")).unwrap();
    assert_eq!(glmm.lines().count(), 3, "{glmm}");
    let md = std::fs::read_to_string(out.path().join("report.md")).unwrap();
    assert!(md.contains("## Preferences"), "{md}");
    assert!(md.contains("lams 1 (100 %)"), "{md}");
    assert!(md.contains("## Rotation predictions"));
}
