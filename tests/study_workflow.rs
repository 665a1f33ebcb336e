//! The study's workflow (`study::workflow`) driven over a participant's real files
//! (`study::runner`), with no terminal: a scripted experimenter starts, skips, repeats and
//! pauses; a trial ends, is quit, or dies with the process; the participant answers the
//! questionnaire; each new workflow resumes where the files say, as `lams study run` does.

use lams::core::questionnaire::{QuestionnaireRecord, choices, question};
use lams::session::LogRecord;
use lams::session::methods::Method;
use lams::session::record::EndReason;
use lams::study::plan::plan;
use lams::study::runner::Study;
use lams::study::schedule::{StudyTask, TrialStatus, schedule};
use lams::study::workflow::{Decision, Input, Step, Stop, Workflow};
use std::collections::VecDeque;
use std::path::Path;

/// P01's study: one task, three methods, one trial each.
fn study(logs: &Path) -> Study {
    let rows = plan(&[Method::Lams, Method::StaticLlm, Method::Heuristic], 3, 1);
    let tasks = [StudyTask {
        name: "water-pouring".into(),
        layouts: vec![0],
    }];
    Study::new("P01", schedule(&rows, "P01", &tasks).unwrap(), logs)
}

/// How a trial goes.
#[derive(Clone, Copy, Debug)]
enum Trial {
    Ends,
    /// The experimenter quits it half way.
    Quit,
    /// The process dies in it: the log has no end.
    Dies,
}

/// One run of `lams study run`: the workflow's steps performed on the files, the screens
/// answered from `decisions`, the trials as `trials` says. Returns what was done, one word a
/// step, and how it stopped (`None`: the process died).
fn run(
    logs: &Path,
    decisions: &mut VecDeque<Decision>,
    trials: &mut VecDeque<Trial>,
) -> (Vec<String>, Option<Stop>) {
    let s = study(logs);
    let (mut w, steps) = Workflow::new(true, false);
    let mut todo = VecDeque::from(steps);
    let mut done = Vec::new();
    while let Some(step) = todo.pop_front() {
        let input = match step {
            Step::ReadFiles => {
                let (status, next) = s.state();
                Input::Read { status, next }
            }
            Step::ShowScreen { status, .. } => {
                let settled = status.iter().filter(|s| s.is_settled()).count();
                let decision = decisions.pop_front().expect("a decision for the screen");
                done.push(format!("screen {settled}: {decision:?}"));
                Input::Decided {
                    decision,
                    blind: true,
                }
            }
            Step::AskQuestionnaire { task, labels } => {
                let mut q = s.questionnaire(&task).unwrap();
                for n in 1..=5u8 {
                    let l = choices(&labels, question(n).unwrap())[0];
                    q.write(&QuestionnaireRecord::Answer {
                        question: n,
                        label: l.label.clone(),
                        method: l.method.clone(),
                    })
                    .unwrap();
                }
                q.write(&QuestionnaireRecord::QuestionnaireEnd).unwrap();
                done.push(format!("questionnaire {task}"));
                Input::QuestionnaireEnded { complete: true }
            }
            Step::MarkInterrupted { file } => {
                s.mark_interrupted(&file).unwrap();
                done.push("mark interrupted".into());
                continue;
            }
            Step::MarkLastRepeated => {
                let t = s.repeat_last().unwrap();
                done.push(format!("repeat {}", t.number));
                continue;
            }
            Step::Skip { trial, reason } => {
                s.skip(&trial, &reason).unwrap();
                done.push(format!("skip {}: {reason}", trial.number));
                continue;
            }
            Step::Undo(undo) => {
                s.undo(&undo).unwrap();
                done.push(format!("undo {undo:?}").chars().take(11).collect());
                continue;
            }
            Step::RunTrial { trial, .. } => {
                let how = trials.pop_front().expect("how the trial goes");
                done.push(format!("trial {}: {how:?}", trial.number));
                let mut log = s.create_log(&trial).unwrap();
                let end = |reason| LogRecord::TrialEnd {
                    at_ms: 1000,
                    switches: 3,
                    success: true,
                    reason,
                };
                match how {
                    Trial::Ends => log.record(&end(EndReason::Experimenter)).unwrap(),
                    Trial::Quit => log.record(&end(EndReason::Quit)).unwrap(),
                    Trial::Dies => return (done, None),
                }
                Input::TrialEnded {
                    quit: matches!(how, Trial::Quit),
                }
            }
            Step::Quit(why) => return (done, Some(why)),
            // This workflow runs without the pre-flight (tests/study_preflight.rs has it).
            Step::PreFlight { .. } | Step::LogPreflight { .. } => {
                panic!("a pre-flight step without the pre-flight: {step:?}")
            }
        };
        todo.extend(w.handle(input));
    }
    panic!("the workflow ran out of steps: {done:?}");
}

#[test]
fn a_study_started_skipped_repeated_paused_quit_and_resumed_over_its_files() {
    let dir = tempfile::tempdir().unwrap();
    let logs = dir.path();
    use Decision::*;
    let mut decisions = VecDeque::from([
        Start,
        Skip("the cap fell off the table".into()),
        RepeatLast,
        Pause,
    ]);
    let mut trials = VecDeque::from([Trial::Ends]);
    let (done, stop) = run(logs, &mut decisions, &mut trials);
    assert_eq!(
        done,
        [
            "screen 0: Start",
            "trial 1: Ends",
            "screen 1: Skip(\"the cap fell off the table\")",
            "skip 2: the cap fell off the table",
            "screen 2: RepeatLast",
            "repeat 2",
            "screen 1: Pause",
        ]
    );
    assert_eq!(
        stop,
        Some(Stop::Paused {
            settled: 1,
            total: 3
        })
    );

    // Resumed: trial 2 is quit, then resumed again it dies with the process.
    let mut decisions = VecDeque::from([Start]);
    let mut trials = VecDeque::from([Trial::Quit]);
    let (done, stop) = run(logs, &mut decisions, &mut trials);
    assert_eq!(done, ["screen 1: Start", "trial 2: Quit"]);
    assert_eq!(stop, Some(Stop::QuitTrial { number: 2 }));
    let mut decisions = VecDeque::from([Start]);
    let mut trials = VecDeque::from([Trial::Dies]);
    let (done, stop) = run(logs, &mut decisions, &mut trials);
    // A quit trial was not finished: its log is marked and the trial runs again.
    assert_eq!(
        done,
        ["screen 1: Start", "mark interrupted", "trial 2: Dies"]
    );
    assert_eq!(stop, None);
    assert!(matches!(
        study(logs).status()[1],
        TrialStatus::Interrupted { .. }
    ));

    // Resumed after the crash: the interrupted run is marked and trial 2 runs again; after the
    // last trial the questionnaire comes before the screen; the complete study only pauses.
    let mut decisions = VecDeque::from([Start, Start, Start, Pause]);
    let mut trials = VecDeque::from([Trial::Ends, Trial::Ends]);
    let (done, stop) = run(logs, &mut decisions, &mut trials);
    assert_eq!(
        done,
        [
            "screen 1: Start",
            "mark interrupted",
            "trial 2: Ends",
            "screen 2: Start",
            "trial 3: Ends",
            "questionnaire water-pouring",
            "screen 3: Start",
            "screen 3: Pause",
        ]
    );
    assert_eq!(
        stop,
        Some(Stop::Paused {
            settled: 3,
            total: 3
        })
    );
    assert!(decisions.is_empty() && trials.is_empty());
    let s = study(logs);
    assert!(
        s.status()
            .iter()
            .all(|t| matches!(t, TrialStatus::Done { .. }))
    );
    // Trial 2's earlier runs are kept, each marked repeated: the skip (the experimenter's
    // repeat), the quit run and the one the crash cut short (interrupted).
    let folder = logs.join("P01").join("water-pouring");
    let texts: Vec<String> = std::fs::read_dir(&folder)
        .unwrap()
        .map(|e| std::fs::read_to_string(e.unwrap().path()).unwrap())
        .collect();
    let marks = |reason: &str| {
        texts
            .iter()
            .filter(|t| t.contains("\"trial-repeated\",\"at\"") && t.contains(reason))
            .count()
    };
    assert_eq!(marks("\"reason\":\"experimenter\"}"), 1, "{texts:#?}");
    assert_eq!(marks("\"reason\":\"interrupted\"}"), 2, "{texts:#?}");
    assert_eq!(
        texts.len(),
        3 + 3 + 1,
        "three trials, three earlier runs, a questionnaire"
    );
}

/// The questionnaire is killed at question 3 (questions 1 and 2 answered and on disk), and
/// again right after the restart: `lams report` still counts both answers.
#[test]
fn answers_given_before_two_crashes_in_the_questionnaire_all_count() {
    let dir = tempfile::tempdir().unwrap();
    let logs = dir.path();
    // Every trial ends; the questionnaire is due.
    let s = study(logs);
    for _ in 0..3 {
        let (_, next) = s.state();
        let lams::study::runner::Next::Trial { trial, .. } = next else {
            panic!("a trial is next: {next:?}");
        };
        let mut log = s.create_log(&trial).unwrap();
        log.record(&LogRecord::TrialEnd {
            at_ms: 1000,
            switches: 3,
            success: true,
            reason: EndReason::Experimenter,
        })
        .unwrap();
    }
    let lams::study::runner::Next::Questionnaire { task, labels } = s.next() else {
        panic!("the questionnaire is due");
    };
    // The first run: questions 1 and 2 answered, then lams is killed at question 3.
    let mut q = s.questionnaire(&task).unwrap();
    for n in 1..=2u8 {
        let l = choices(&labels, question(n).unwrap())[1];
        q.write(&QuestionnaireRecord::Answer {
            question: n,
            label: l.label.clone(),
            method: l.method.clone(),
        })
        .unwrap();
    }
    drop(q);
    // The restart asks it again (a second later at least: its file's start time is later);
    // lams is killed again before an answer.
    std::thread::sleep(std::time::Duration::from_millis(1100));
    let s = study(logs);
    assert!(matches!(
        s.next(),
        lams::study::runner::Next::Questionnaire { .. }
    ));
    // It resumes at question 3, the two answers kept.
    let so_far = s.answered(&task).expect("the answers so far");
    assert_eq!(so_far.answers.len(), 2, "{so_far:?}");
    let form = lams::tui::questionnaire::QuestionnaireForm::resume(
        "Water pouring",
        labels.clone(),
        Some(&so_far),
    );
    assert_eq!(form.current(), Some(3));
    assert_eq!(
        form.given(2),
        Some(choices(&labels, question(2).unwrap())[1].method.as_str())
    );
    drop(s.questionnaire(&task).unwrap());
    // After the second crash it still resumes at question 3.
    let s = study(logs);
    assert_eq!(s.answered(&task).unwrap().answers.len(), 2);

    let out = tempfile::tempdir().unwrap();
    let opts = lams::report::ReportOptions {
        font: lams::report::FontSource::NoText,
        ..Default::default()
    };
    let summary = lams::report::report(logs, out.path(), &opts).unwrap();
    let n: Vec<(u8, u64)> = summary
        .preferences
        .iter()
        .map(|r| (r.question, r.answers()))
        .collect();
    assert_eq!(n, [(1, 1), (2, 1), (3, 0), (4, 0), (5, 0)], "{summary}");
}

/// Every file's bytes under `logs`, by path.
fn files(logs: &Path) -> std::collections::BTreeMap<std::path::PathBuf, Vec<u8>> {
    let mut out = std::collections::BTreeMap::new();
    let mut pending = vec![logs.to_path_buf()];
    while let Some(d) = pending.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                pending.push(p);
            } else {
                out.insert(p.clone(), std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

/// A repeat and a skip undone before the next trial: each undo is a line appended (nothing
/// written before changes), the trials stand as before the marks, and `lams report` counts the
/// repeated trial again.
#[test]
fn a_repeat_and_a_skip_undone_leave_the_trials_as_they_were() {
    let dir = tempfile::tempdir().unwrap();
    let logs = dir.path();
    use Decision::*;
    let mut decisions = VecDeque::from([
        Start,
        RepeatLast,
        Undo,
        Skip("by mistake".into()),
        Undo,
        Pause,
    ]);
    let mut trials = VecDeque::from([Trial::Ends]);
    let (done, _) = run(logs, &mut decisions, &mut trials);
    assert_eq!(
        done,
        [
            "screen 0: Start",
            "trial 1: Ends",
            "screen 1: RepeatLast",
            "repeat 1",
            "screen 0: Undo",
            "undo Repeat",
            "screen 1: Skip(\"by mistake\")",
            "skip 2: by mistake",
            "screen 2: Undo",
            "undo Skip {",
            "screen 1: Pause",
        ]
    );
    let s = study(logs);
    let status = s.status();
    assert!(matches!(status[0], TrialStatus::Done { .. }), "{status:?}");
    assert_eq!(status[1], TrialStatus::Pending);
    // Appended only: the first trial's log starts with what it held before the marks.
    let before = files(logs);
    let opts = lams::report::ReportOptions {
        font: lams::report::FontSource::NoText,
        ..Default::default()
    };
    let out = tempfile::tempdir().unwrap();
    let summary = lams::report::report(logs, out.path(), &opts).unwrap();
    assert_eq!(summary.trials, 1, "{summary}");
    assert_eq!(summary.repeated, 0, "the repeat was undone: {summary}");
    assert_eq!(files(logs), before, "the report writes nothing there");
    let texts: Vec<String> = before
        .values()
        .map(|b| String::from_utf8_lossy(b).into_owned())
        .collect();
    let trial1 = texts.iter().find(|t| t.contains("trial-end")).unwrap();
    let tail: Vec<&str> = trial1.lines().rev().take(2).collect();
    assert!(tail[0].contains("trial-mark-undone") && tail[0].contains("trial-repeated"));
    assert!(tail[1].starts_with("{\"event\":\"trial-repeated\""));
    let skip = texts.iter().find(|t| t.contains("trial-skipped")).unwrap();
    assert!(
        skip.lines()
            .last()
            .unwrap()
            .contains("\"mark\":\"trial-skipped\"")
    );
}
