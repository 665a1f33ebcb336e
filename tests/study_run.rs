//! A whole study run by simulated participants through `study::runner::Study`, as `lams study
//! run` walks it: 3 participants × 2 tasks × 3 trials × 4 methods, a crash in the middle of a
//! trial and a resume, a failed trial repeated, a trial skipped, scripted questionnaires; then
//! `lams report` on the folder.

use lams::core::learning::Learning;
use lams::core::questionnaire::{QuestionnaireRecord, choices, question};
use lams::core::task::Task;
use lams::report::{FontSource, ReportOptions, report};
use lams::session::methods::{Method, MethodSetup};
use lams::sim::bench::{BenchLlm, Simulator};
use lams::sim::participant::ParticipantConfig;
use lams::store::config::Config;
use lams::store::learning;
use lams::study::plan::plan;
use lams::study::runner::{Next, Study};
use lams::study::schedule::{StudyTask, TrialStatus, schedule};
use std::path::Path;
use std::time::Duration;

const METHODS: [Method; 4] = [
    Method::Lams,
    Method::StaticLlm,
    Method::Heuristic,
    Method::Grouped,
];

fn tasks() -> Vec<Task> {
    ["water-pouring", "book-storage"]
        .iter()
        .map(|t| Task::load(t, None).unwrap())
        .collect()
}

fn study(p: &str, logs: &Path) -> Study {
    let rows = plan(&METHODS, 3, 3);
    let slots: Vec<StudyTask> = tasks()
        .iter()
        .map(|t| StudyTask {
            name: t.name.clone(),
            layouts: vec![0, 1, 2],
        })
        .collect();
    Study::new(p, schedule(&rows, p, &slots).unwrap(), logs)
}

/// What the simulated experimenter does at a trial, by its number in the schedule.
#[derive(Clone, Copy, PartialEq)]
enum Act {
    Run,
    /// The program dies half way through the trial.
    Crash,
}

/// Walks `p`'s study until it completes or `stop_after` trials were run in this "process".
fn walk(
    p_index: usize,
    logs: &Path,
    data: &Path,
    sim: &Simulator,
    act: impl Fn(usize) -> Act,
) -> usize {
    let pid = format!("P{:02}", p_index + 1);
    let all = tasks();
    let mut ran = 0;
    loop {
        // A fresh view of the files each time, as after a restart.
        let s = study(&pid, logs);
        let next = s.next();
        match &next {
            Next::Complete => return ran,
            Next::Questionnaire { task, labels } => {
                let mut q = s.questionnaire(task).unwrap();
                // Every participant prefers the first method offered, except on question 4
                // where they name the second.
                for n in 1..=5u8 {
                    let offered = choices(labels, question(n).unwrap());
                    let l = offered[if n == 4 { 1 } else { 0 }];
                    q.write(&QuestionnaireRecord::Answer {
                        question: n,
                        label: l.label.clone(),
                        method: l.method.clone(),
                    })
                    .unwrap();
                }
                q.write(&QuestionnaireRecord::QuestionnaireEnd).unwrap();
            }
            Next::Trial { trial, .. } => {
                s.begin(&next).unwrap();
                let task = all.iter().find(|t| t.name == trial.task).unwrap();
                let path = Study::learning_path(data, &pid, &task.name, trial.method);
                let before = learning::load(&path, &task.name).unwrap_or_default();
                let done = sim
                    .trial(
                        p_index,
                        task,
                        trial.method,
                        trial.trial,
                        trial.layout,
                        before,
                    )
                    .unwrap();
                let mut log = s.create_log(trial).unwrap();
                match act(trial.number) {
                    Act::Run => {
                        done.write(&mut log).unwrap();
                        if let Some(l) = done.learning() {
                            learning::save(&path, &task.name, l).unwrap();
                        }
                    }
                    Act::Crash => {
                        // Half the records reach the disk, then the process dies: nothing
                        // learned is saved past that point either.
                        let half = done.rig.io.logs.len() / 2;
                        for r in &done.rig.io.logs[..half] {
                            log.record(r).unwrap();
                        }
                        drop(log);
                        return ran;
                    }
                }
                ran += 1;
            }
        }
    }
}

#[test]
fn a_whole_study_with_a_crash_a_repeat_and_a_skip_reports_like_the_paper() {
    let logs = tempfile::tempdir().unwrap();
    let data = tempfile::tempdir().unwrap();
    let config = Config::default();
    let sim = Simulator::new(
        BenchLlm::Oracle,
        config.clone(),
        MethodSetup {
            lams: config.lams,
            ..MethodSetup::default()
        },
        ParticipantConfig {
            seed: 3,
            ..ParticipantConfig::default()
        },
        Duration::from_secs(900),
    );

    // P01 runs through.
    assert_eq!(walk(0, logs.path(), data.path(), &sim, |_| Act::Run), 24);

    // P02 crashes in trial 7; the same command again resumes there.
    let ran = walk(1, logs.path(), data.path(), &sim, |n| {
        if n == 7 { Act::Crash } else { Act::Run }
    });
    assert_eq!(ran, 6);
    let s = study("P02", logs.path());
    let status = s.status();
    assert!(status[..6].iter().all(TrialStatus::is_settled));
    assert!(matches!(status[6], TrialStatus::Interrupted { .. }));
    let Next::Trial {
        index, interrupted, ..
    } = s.next()
    else {
        panic!("the study resumes at the interrupted trial")
    };
    assert_eq!(index, 6);
    let crashed = interrupted.unwrap();
    let crashed_text = std::fs::read_to_string(&crashed).unwrap();
    assert_eq!(walk(1, logs.path(), data.path(), &sim, |_| Act::Run), 18);
    // The crashed log is kept, marked, and not counted.
    let after = std::fs::read_to_string(&crashed).unwrap();
    assert!(
        after.starts_with(&crashed_text),
        "nothing earlier was rewritten"
    );
    assert!(after.contains("\"trial-repeated\""));

    // P03: the experimenter skips trial 1 and repeats trial 2 after it ran.
    let s = study("P03", logs.path());
    let Next::Trial { trial: first, .. } = s.next() else {
        panic!()
    };
    s.skip(&first, "the participant asked for a break").unwrap();
    walk(2, logs.path(), data.path(), &sim, |_| Act::Run);
    let s = study("P03", logs.path());
    assert_eq!(s.next(), Next::Complete);
    // Repeating the last trial makes it the next again, and the study completes once more.
    let repeated = s.repeat_last().unwrap();
    assert_eq!(repeated.number, 24);
    assert!(matches!(s.next(), Next::Trial { index: 23, .. }));
    assert_eq!(walk(2, logs.path(), data.path(), &sim, |_| Act::Run), 1);

    // LAMS learned per participant and task in the file `lams rules` reads; no other method
    // shares it.
    let lams_rules = learning::path(data.path(), "P01", "water-pouring");
    let static_rules = Study::learning_path(data.path(), "P01", "water-pouring", Method::StaticLlm);
    assert_ne!(lams_rules, static_rules);
    let _: Learning = learning::load(&lams_rules, "water-pouring").unwrap();

    // The report: 3 participants in every cell but P03's skipped one, the repeat and the
    // crash not counted, the questionnaires, rotation accuracy and the GLMM's files.
    let out = tempfile::tempdir().unwrap();
    let summary = report(
        logs.path(),
        out.path(),
        &ReportOptions {
            stats: true,
            font: FontSource::NoText,
            ..ReportOptions::default()
        },
    )
    .unwrap();
    assert_eq!(summary.trials, 3 * 24 - 1, "{summary}");
    assert_eq!(
        summary.repeated, 2,
        "the crashed log and the repeated trial"
    );
    assert_eq!(summary.skipped, 0, "{summary}");
    let cells = &summary.table.rows;
    assert_eq!(cells.len(), 2 * 4 * 3);
    assert_eq!(
        cells.iter().filter(|r| r.manual_switches.n == 3).count(),
        cells.len() - 1
    );
    assert_eq!(summary.preferences.len(), 2 * 5);
    for row in &summary.preferences {
        assert_eq!(row.answers(), 3, "one answer per participant and question");
        assert!(row.test.p.is_some());
    }
    for name in [
        "report.md",
        "stats.csv",
        "preferences.csv",
        "preferences.svg",
        "rotation.csv",
        "glmm.csv",
        "glmm.R",
    ] {
        assert!(out.path().join(name).is_file(), "{name}");
    }
    let glmm = std::fs::read_to_string(out.path().join("glmm.csv")).unwrap();
    assert_eq!(glmm.lines().count(), 1 + 3 * 24 - 1);
}
