//! `lams study run`'s pre-flight check: a dead LLM (nothing listening on a loopback port, a
//! server answering 500), an unwritable log folder and a far-away arm each fail their check;
//! the study does not start while one fails, an override starts it and is logged in the
//! participant's `preflight.jsonl`, which `lams report` and the study's own reading pass over;
//! and `study run` takes `run`'s LLM flags, which the pre-flight names.

mod support;

use lams::arm::sim::{SimArm, SimConfig};
use lams::core::Pose;
use lams::core::homing::Homing;
use lams::core::prompt::Prompt;
use lams::llm::{LlmClient, LlmConfig};
use lams::runtime::preflight as measure;
use lams::session::methods::Method;
use lams::study::plan::plan;
use lams::study::preflight::{self, Checklist, Item, Outcome, PreflightRecord};
use lams::study::runner::Study;
use lams::study::schedule::{StudyTask, schedule};
use lams::study::workflow::{Decision, Input, Step, Workflow};
use std::path::Path;
use std::time::Duration;
use support::mock_llm::{MockServer, mode_answer, ok, status};

fn client(url: &str) -> LlmClient {
    let config = LlmConfig::from_lookup(|k| match k {
        "OPENAI_BASE_URL" => Some(url.to_string()),
        "LAMS_MODEL" => Some("test-model".into()),
        _ => None,
    })
    .unwrap();
    LlmClient::new(LlmConfig {
        max_retries: 0,
        ..config
    })
    .unwrap()
}

fn prompt() -> Prompt {
    Prompt {
        system: "You choose modes.".into(),
        user: "The task.".into(),
    }
}

/// A loopback port with nothing listening on it.
fn dead_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    l.local_addr().unwrap().port()
}

#[tokio::test(flavor = "multi_thread")]
async fn a_dead_llm_fails_its_check_and_a_live_one_passes_with_its_latency() {
    let dead = format!("http://127.0.0.1:{}/v1", dead_port());
    let check = tokio::task::spawn_blocking(move || measure::llm(&client(&dead), &prompt()))
        .await
        .unwrap();
    assert!(!check.ok, "{check:?}");
    assert_eq!(check.item, Item::Llm);
    assert!(
        check.detail.contains("test-model at http://127.0.0.1:"),
        "{}",
        check.detail
    );
    assert!(
        check.detail.contains("no test prediction"),
        "{}",
        check.detail
    );

    let failing = MockServer::start(vec![status(500, "overloaded")]).await;
    let url = failing.base_url();
    let check = tokio::task::spawn_blocking(move || measure::llm(&client(&url), &prompt()))
        .await
        .unwrap();
    assert!(!check.ok, "{check:?}");

    let good = MockServer::start(vec![ok(mode_answer([
        ('A', &[('A', 0.9), ('B', 0.1)]),
        ('A', &[('A', 1.0)]),
        ('A', &[('A', 1.0)]),
        ('A', &[('A', 1.0)]),
    ]))])
    .await;
    let url = good.base_url();
    let check = tokio::task::spawn_blocking(move || measure::llm(&client(&url), &prompt()))
        .await
        .unwrap();
    assert!(check.ok, "{check:?}");
    assert!(
        check.detail.contains(" ms, token probabilities present"),
        "{}",
        check.detail
    );
}

#[test]
fn an_unwritable_log_folder_and_a_far_away_arm_fail_their_checks() {
    let dir = tempfile::tempdir().unwrap();
    let ro = dir.path().join("ro");
    std::fs::create_dir(&ro).unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o555)).unwrap();
    // Root writes anyway; a file in the folder's place fails for everyone.
    let can_write = std::fs::write(ro.join("probe"), "x").is_ok();
    let check = measure::logs(&ro);
    assert_eq!(check.ok, can_write, "{check:?}");
    std::fs::write(dir.path().join("file"), "x").unwrap();
    let check = measure::logs(&dir.path().join("file").join("sessions"));
    assert!(
        !check.ok && check.detail.contains("not writable"),
        "{check:?}"
    );
    std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o755)).unwrap();

    let start = Pose::from_kinova([30.0, 10.0, 30.0, 180.0, 0.0, 90.0]);
    let away = Pose::from_kinova([30.0, 40.0, 30.0, 180.0, 0.0, 90.0]);
    let mut arm = SimArm::new(SimConfig::default(), away, 0.0);
    let reading = measure::arm_reading(&mut arm, &start, 0.0, &Homing::default(), Duration::ZERO);
    let check = preflight::arm(&reading);
    assert!(!check.ok, "{check:?}");
    assert!(check.detail.contains("30.0 cm"), "{}", check.detail);
}

fn study(logs: &Path) -> Study {
    let rows = plan(&[Method::Lams, Method::StaticLlm, Method::Heuristic], 3, 1);
    let tasks = [StudyTask {
        name: "water-pouring".into(),
        layouts: vec![0],
    }];
    Study::new("P01", schedule(&rows, "P01", &tasks).unwrap(), logs)
}

/// The workflow with the pre-flight over P01's files, the checks answered with `checks`, the
/// screen with `decisions`; returns the trials it started, by number.
fn walk(s: &Study, checks: &mut Vec<Checklist>, decisions: &mut Vec<Decision>) -> Vec<usize> {
    let (w, steps) = Workflow::new(true, false);
    let mut w = w.with_preflight();
    let mut todo = std::collections::VecDeque::from(steps);
    let mut started = Vec::new();
    while let Some(step) = todo.pop_front() {
        let input = match step {
            Step::ReadFiles => {
                let (status, next) = s.state();
                Input::Read { status, next }
            }
            Step::PreFlight { .. } => Input::Checked(checks.remove(0)),
            Step::LogPreflight {
                trial,
                checklist,
                overridden,
            } => {
                let r = PreflightRecord::new("now".into(), "P01", trial, &checklist, overridden);
                s.record_preflight(&r).unwrap();
                continue;
            }
            Step::ShowScreen { .. } if decisions.is_empty() => return started,
            Step::ShowScreen { .. } => Input::Decided {
                decision: decisions.remove(0),
                blind: true,
            },
            Step::RunTrial { trial, .. } => {
                started.push(trial.number);
                return started;
            }
            other => panic!("unexpected {other:?}"),
        };
        todo.extend(w.handle(input));
    }
    started
}

fn records(s: &Study) -> Vec<PreflightRecord> {
    let text = std::fs::read_to_string(s.log_dir.join("P01").join(preflight::FILE)).unwrap();
    text.lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn the_study_does_not_start_while_a_check_fails_and_an_override_is_logged() {
    let dir = tempfile::tempdir().unwrap();
    let s = study(dir.path());
    let dead = || {
        Checklist::new(vec![
            preflight::arm(&preflight::ArmReading::Simulated),
            preflight::llm(
                "http://127.0.0.1:9/v1",
                "m",
                &Err("connection refused".into()),
            ),
        ])
    };
    // Start twice on a dead LLM: checked again each time, no trial.
    let started = walk(
        &s,
        &mut vec![dead(), dead(), dead()],
        &mut vec![Decision::Start, Decision::Start],
    );
    assert!(started.is_empty());
    let logged = records(&s);
    assert_eq!(logged.len(), 3);
    assert!(
        logged
            .iter()
            .all(|r| r.outcome == Outcome::Failed && r.failed == [Item::Llm])
    );
    // The experimenter overrides (a fresh run: checked again, then overridden).
    let started = walk(&s, &mut vec![dead()], &mut vec![Decision::Override]);
    assert_eq!(started, [1]);
    let logged = records(&s);
    assert_eq!(logged.len(), 5);
    assert_eq!(logged[4].outcome, Outcome::Overridden);
    assert_eq!(logged[4].failed, [Item::Llm]);
    assert_eq!(logged[4].trial, 1);
    // The pre-flight file is neither a trial nor a questionnaire.
    assert!(s.status().iter().all(|t| !t.is_settled()));
    let read = lams::report::read_logs(dir.path()).unwrap();
    assert!(read.warnings.is_empty(), "{:?}", read.warnings);
    assert_eq!(read.skipped, 0);
}

#[test]
fn study_run_takes_the_llm_flags_and_its_pre_flight_names_and_refuses_a_dead_llm() {
    let home = tempfile::tempdir().unwrap();
    let logs = home.path().join("logs");
    let url = format!("http://127.0.0.1:{}/v1", dead_port());
    let out = support::lams(home.path())
        .args(["study", "run", "--participant", "P01", "--no-attach"])
        .args(["--llm-url", &url, "--model", "test-model"])
        .arg("--log-dir")
        .arg(&logs)
        .stdin(std::process::Stdio::null())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("pre-flight check before trial 1"),
        "{stderr}"
    );
    // With no terminal the screen cannot come up; the checks were logged before it.
    let text = std::fs::read_to_string(logs.join("P01").join(preflight::FILE)).unwrap();
    let r: PreflightRecord = serde_json::from_str(text.lines().next().unwrap()).unwrap();
    assert_eq!(r.outcome, Outcome::Failed);
    assert!(r.failed.contains(&Item::Llm), "{r:?}");
    let llm = r.checks.iter().find(|c| c.item == Item::Llm).unwrap();
    assert!(
        llm.detail.starts_with(&format!("test-model at {url}")),
        "{}",
        llm.detail
    );
    for item in [Item::Arm, Item::Logs, Item::Consoles, Item::Plan] {
        let c = r.checks.iter().find(|c| c.item == item).unwrap();
        assert!(c.ok, "{c:?}");
    }
    // `--llm local` is the other of run's flags; with --llm-url it is refused as for run.
    let out = support::lams(home.path())
        .args(["study", "run", "--participant", "P01", "--llm", "local"])
        .args(["--llm-url", &url])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot be used with"));
}

/// Waits up to `secs` for `f`.
fn wait_for(secs: u64, mut f: impl FnMut() -> bool) -> bool {
    let deadline = std::time::Instant::now() + Duration::from_secs(secs);
    while std::time::Instant::now() < deadline {
        if f() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    f()
}

#[test]
fn on_the_terminal_a_dead_llm_holds_the_study_until_a_confirmed_override() {
    use std::io::Write;
    let home = tempfile::tempdir().unwrap();
    let logs = home.path().join("logs");
    let url = format!("http://127.0.0.1:{}/v1", dead_port());
    let mut child = support::lams_on_a_terminal(
        home.path(),
        &format!(
            "study run --participant P01 --tasks water-pouring --trials 1 --participants 4 \
             --no-attach --llm-url {url} --model test-model --log-dir '{}'",
            logs.display()
        ),
    );
    let file = logs.join("P01").join(preflight::FILE);
    let lines = || {
        std::fs::read_to_string(&file)
            .map(|t| t.lines().count())
            .unwrap_or(0)
    };
    let trial_logs = || {
        std::fs::read_dir(logs.join("P01").join("water-pouring"))
            .map(|d| d.count())
            .unwrap_or(0)
    };
    let mut keys = child.stdin.take().unwrap();
    let mut press = |k: &[u8]| {
        keys.write_all(k).unwrap();
        keys.flush().unwrap();
    };
    assert!(wait_for(30, || lines() == 1), "the first check");
    // Enter on the failed checklist checks again: still dead, no trial.
    std::thread::sleep(Duration::from_millis(300));
    press(b"\r");
    assert!(wait_for(30, || lines() == 2), "checked again");
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(trial_logs(), 0, "no trial while the LLM is dead");
    // O alone starts nothing; O and y start the trial, logged as overridden.
    press(b"O");
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!((lines(), trial_logs()), (2, 0));
    press(b"y");
    assert!(
        wait_for(30, || lines() == 3 && trial_logs() == 1),
        "overridden"
    );
    std::thread::sleep(Duration::from_millis(500));
    press(b"q");
    std::thread::sleep(Duration::from_millis(300));
    press(b"\x03");
    let out = child.wait_with_output().unwrap();
    let screen = support::terminal_words(&out.stdout);
    assert!(screen.contains("pre-flight check"), "{screen}");
    assert!(
        screen.contains("test-model at http://127.0.0.1:"),
        "{screen}"
    );
    assert!(
        // (Drawn over the hint line: only the cells that change are sent.)
        screen.contains("although LLM failed?"),
        "{screen}"
    );
    let text = std::fs::read_to_string(&file).unwrap();
    let r: Vec<PreflightRecord> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(
        r.iter().map(|r| r.outcome).collect::<Vec<_>>(),
        [Outcome::Failed, Outcome::Failed, Outcome::Overridden]
    );
    assert_eq!(r[2].failed, [Item::Llm]);
}

#[test]
fn a_console_overrides_with_o_and_y_and_checks_again_with_enter() {
    use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
    use lams::runtime::attach::console::Console;
    use lams::runtime::attach::{ConsoleCommand, Screen, StudyStep};
    use lams::store::config::Keyboard;
    use lams::tui::study_screen::StudyScreen;
    let s = study(Path::new("/nonexistent"));
    let mut screen = StudyScreen::new(s.schedule.clone(), s.status(), true);
    screen.checklist = Some(Checklist::new(vec![preflight::no_llm("no API key")]));
    let mut console = Console::new(&Keyboard::default());
    console.show(Screen::Study(Box::new(screen)));
    let key = |console: &mut Console, code: KeyCode, m: KeyModifiers| {
        console.key(KeyEvent::new(code, m), Duration::ZERO).commands
    };
    assert_eq!(
        key(&mut console, KeyCode::Enter, KeyModifiers::NONE),
        [ConsoleCommand::Study(StudyStep::Start)]
    );
    assert!(key(&mut console, KeyCode::Char('O'), KeyModifiers::SHIFT).is_empty());
    assert_eq!(
        key(&mut console, KeyCode::Char('y'), KeyModifiers::NONE),
        [ConsoleCommand::Study(StudyStep::Override)]
    );
}
