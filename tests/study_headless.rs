//! `lams study run --headless` unattended: the scripted participant (`--input sim`) drives every
//! trial through the input seam in real time, each trial starts by itself (`--auto-start`) and
//! ends once its task is done (`--auto-end`), and the participant answers the questionnaire
//! with its screen commands. Killed with SIGKILL mid-trial and run again with the same command,
//! the study resumes: the killed trial's log is marked interrupted, the trial runs again, and in
//! the end each trial of the schedule has exactly one counted log and every question an answer.
//!
//! lams runs as a child process in real time on a short task of its own (grasp the bottle cap
//! and lift it), so a trial takes seconds; every wait is a condition polled with a generous
//! deadline, never a timing asserted.

mod support;

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The water-pouring task cut short: its objects, layouts and sub-tasks, done once the cap is
/// lifted.
fn short_task() -> String {
    let water = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tasks/water-pouring.toml"
    ))
    .unwrap();
    let head = &water[..water.find("[[success]]").unwrap()];
    let subtasks = &water[water.find("[[subtasks]]").unwrap()..water.find("[[plan]]").unwrap()];
    format!(
        "{}{}{}",
        head.replace("name = \"water-pouring\"", "name = \"cap-lift\""),
        subtasks,
        r#"
[[success]]
kind = "held"
object = "bottle cap"

[[success]]
kind = "detached"
object = "bottle cap"
from = "bottle"
min_cm = 5.0

[[plan]]
goal = "reach"
object = "bottle cap"

[[plan]]
goal = "close"

[[plan]]
goal = "move"
by_cm = [0.0, 0.0, 10.0]
"#
    )
}

struct Home {
    dir: tempfile::TempDir,
}

impl Home {
    fn new() -> Home {
        let dir = tempfile::tempdir().unwrap();
        let tasks = dir.path().join("config/lams/tasks");
        std::fs::create_dir_all(&tasks).unwrap();
        std::fs::write(tasks.join("cap-lift.toml"), short_task()).unwrap();
        let run = dir.path().join("run");
        std::fs::create_dir(&run).unwrap();
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&run, std::fs::Permissions::from_mode(0o700)).unwrap();
        Home { dir }
    }

    fn logs(&self) -> PathBuf {
        self.dir.path().join("logs")
    }

    /// The study's command: two methods that ask no LLM, one trial each, unattended.
    fn study(&self) -> std::process::Command {
        let mut c = support::lams(self.dir.path());
        c.env("XDG_RUNTIME_DIR", self.dir.path().join("run"))
            .args([
                "study",
                "run",
                "--participant",
                "P01",
                "--participants",
                "1",
                "--methods",
                "heuristic,grouped",
                "--trials",
                "1",
                "--tasks",
                "cap-lift",
                "--headless",
                "--input",
                "sim",
                "--sim-seed",
                "3",
                "--auto-start",
                "0.2",
                "--auto-end",
                "0.5",
                "--log-dir",
            ])
            .arg(self.logs())
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped());
        c
    }
}

/// Each line of `path` as JSON (a torn line is `Value::Null`).
fn lines(path: &Path) -> Vec<Value> {
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or(Value::Null))
        .collect()
}

fn event(v: &Value) -> &str {
    v["event"].as_str().unwrap_or_default()
}

fn trial_logs(logs: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = support::files_under(logs)
        .into_iter()
        .filter(|p| {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            name.contains("-trial") && name.ends_with(".jsonl")
        })
        .collect();
    v.sort();
    v
}

/// Waits for `done`, polling; false if it did not come within `limit`.
fn wait_for(limit: Duration, mut done: impl FnMut() -> bool) -> bool {
    let t0 = Instant::now();
    while t0.elapsed() < limit {
        if done() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    done()
}

fn finish(mut child: std::process::Child) -> String {
    let ended = wait_for(Duration::from_secs(600), || {
        child.try_wait().unwrap().is_some()
    });
    if !ended {
        let _ = child.kill();
    }
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(ended, "the study did not end: {err}");
    assert!(out.status.success(), "{err}");
    err
}

#[test]
fn a_headless_study_runs_unattended_and_resumes_after_a_kill_with_nothing_lost() {
    let home = Home::new();
    // The first run is killed while the first trial's arm moves.
    let mut first = home.study().spawn().unwrap();
    let moving = wait_for(Duration::from_secs(300), || {
        trial_logs(&home.logs())
            .iter()
            .any(|p| lines(p).iter().any(|v| event(v) == "stick"))
            || first.try_wait().unwrap().is_some()
    });
    let running = first.try_wait().unwrap().is_none();
    first.kill().unwrap();
    let out = first.wait_with_output().unwrap();
    assert!(
        moving && running,
        "the scripted participant never moved the arm: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let killed = trial_logs(&home.logs());
    assert_eq!(killed.len(), 1, "{killed:?}");
    assert!(
        !lines(&killed[0]).iter().any(|v| event(v) == "trial-end"),
        "killed mid-trial"
    );

    // The same command resumes and finishes the study.
    let said = finish(home.study().spawn().unwrap());
    assert!(
        said.contains("every trial of the study is settled"),
        "{said}"
    );

    let logs = trial_logs(&home.logs());
    assert_eq!(logs.len(), 3, "the killed trial ran again: {logs:?}");
    let interrupted = lines(&killed[0]);
    assert!(
        interrupted.iter().any(|v| v["reason"] == "interrupted"),
        "the killed trial's log is marked: {interrupted:?}"
    );
    let mut counted = Vec::new();
    for p in &logs {
        let records = lines(p);
        if p == &killed[0] {
            continue;
        }
        assert!(
            records.iter().all(|v| !v.is_null()),
            "no torn line in {p:?}"
        );
        let end = records
            .iter()
            .find(|v| event(v) == "trial-end")
            .unwrap_or_else(|| panic!("{p:?} ends"));
        assert_eq!(end["success"], true, "{p:?}: {end}");
        counted.push(records[0]["method"].as_str().unwrap().to_string());
        // The arm moved only on fresh input: every stick record's oldest push is younger than
        // the watchdog's period (100 ms by default).
        let sticks: Vec<&Value> = records.iter().filter(|v| event(v) == "stick").collect();
        assert!(!sticks.is_empty(), "{p:?} moved");
        for s in sticks {
            let age = s["input_age_ms"]
                .as_u64()
                .expect("the input's age is logged");
            assert!(age <= 100, "{p:?}: {s}");
        }
    }
    counted.sort();
    assert_eq!(counted, ["grouped", "heuristic"]);

    // The questionnaire, answered by the scripted participant: every question, then its end.
    let questionnaires: Vec<PathBuf> = support::files_under(&home.logs())
        .into_iter()
        .filter(|p| p.to_string_lossy().contains("questionnaire-"))
        .collect();
    assert_eq!(questionnaires.len(), 1, "{questionnaires:?}");
    let q = lines(&questionnaires[0]);
    let answered: Vec<u64> = q
        .iter()
        .filter(|v| event(v) == "answer")
        .filter_map(|v| v["question"].as_u64())
        .collect();
    assert_eq!(answered, [1, 2, 3, 4, 5], "{q:?}");
    assert_eq!(event(q.last().unwrap()), "questionnaire-end");

    // Run again, it has nothing left to do and says so.
    let said = finish(home.study().spawn().unwrap());
    assert!(
        said.contains("every trial of the study is settled"),
        "{said}"
    );
    assert_eq!(trial_logs(&home.logs()).len(), 3);
}
