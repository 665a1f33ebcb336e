//! Shadow methods run live beside the participant's (`lams run --shadow`, the paper's shadow
//! mode): each decides at the live method's prediction points, counts a correction where the
//! participant's next movement used an action its mode lacks, and learns from it into its own
//! file — while the live method's trial stays exactly as it would have been. In virtual time
//! (lockstep) and in real time against an OpenAI-compatible mock server on loopback; and
//! `lams shadow` counting a live shadow method from the log's records without calling the LLM.

mod support;

use lams::arm::sim::SimArm;
use lams::core::prompt::Prompt;
use lams::core::selection::Prediction;
use lams::core::task::Task;
use lams::core::{Action, Direction, Mode, Stick};
use lams::llm::{LlmClient, LlmConfig};
use lams::runtime::engine::{Engine, ShadowOptions};
use lams::runtime::headless;
use lams::session::methods::{self, Method, MethodSetup};
use lams::session::record::LogRecord;
use lams::session::{Event, InputSource, LlmFailure, Session, Setup};
use lams::sim::lockstep::{Lockstep, Responder};
use lams::sim::shadow::{Carried, Replay};
use lams::store::config::Config;
use lams::store::learning;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use support::engine::push;
use support::mock_llm::{
    MockServer, Reply, Seen, TRANSLATE_ANSWER, is_mode_request, messages, mode_answer, ok,
};

const PAD: InputSource = InputSource::Gamepad;

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

/// Whether a prompt is Num-State's (signed numbers instead of phrases).
fn numeric(system: &str, user: &str) -> bool {
    system.contains("as signed numbers") || user.contains("as signed numbers")
}

/// Num-State's answer: Pitch up on Up, the start mapping elsewhere.
fn pitch_up() -> Mode {
    let mut m = Mode::TRANSLATE;
    m.set(Direction::Up, Some(Action::PitchUp));
    m
}

const RULE: &str = "1. Move forward toward the bottle first.";

/// Answers Num-State's mode requests with `pitch_up`, every other with the start mapping, after
/// `latency`; counts the calls.
struct ByStyle {
    latency: Duration,
    calls: Arc<AtomicUsize>,
}

impl Responder for ByStyle {
    fn predict(&mut self, p: &Prompt) -> (Duration, Result<Prediction, LlmFailure>) {
        self.calls.fetch_add(1, Ordering::SeqCst);
        let mode = if numeric(&p.system, &p.user) {
            pitch_up()
        } else {
            Mode::TRANSLATE
        };
        let mut prediction = Prediction::certain(&mode);
        prediction.latency = self.latency;
        (self.latency, Ok(prediction))
    }
    fn write_rules(&mut self, _p: &Prompt) -> (Duration, Result<String, LlmFailure>) {
        self.calls.fetch_add(1, Ordering::SeqCst);
        (self.latency, Ok(RULE.into()))
    }
}

fn by_style(latency: u64) -> (Box<dyn Responder>, Arc<AtomicUsize>) {
    let calls = Arc::new(AtomicUsize::new(0));
    let r = ByStyle {
        latency: ms(latency),
        calls: calls.clone(),
    };
    (Box::new(r), calls)
}

fn water() -> Task {
    Task::load("water-pouring", None).unwrap()
}

fn switcher(m: Method) -> Box<dyn methods::ModeSwitcher> {
    methods::method(m, &MethodSetup::default()).unwrap()
}

/// One LAMS trial in virtual time with `shadows` beside it: forward, rest, forward again, rest,
/// left, rest — each rest long enough for the pause and the answers.
fn lockstep_trial(shadows: &[Method]) -> Lockstep {
    let config = Config::default();
    let task = water();
    let setup = Setup {
        trial: Some(1),
        ..Setup::new(task.clone(), 0, &config)
    };
    let session = Session::new(setup, switcher(Method::Lams))
        .unwrap()
        .with_shadows(shadows.iter().map(|m| switcher(*m)).collect());
    let arm = SimArm::new(config.sim, task.start, task.start_gripper);
    let (responder, _) = by_style(300);
    let mut rig =
        Lockstep::new(session, Box::new(arm), config.control.rate_hz).with_responder(responder);
    rig.send(Event::Start);
    rig.advance(ms(500));
    for stick in [
        Stick::new(0.0, 1.0),
        Stick::new(0.0, 1.0),
        Stick::new(-1.0, 0.0),
    ] {
        rig.hold(PAD, stick, ms(800));
        rig.hold(PAD, Stick::NEUTRAL, ms(2500));
    }
    rig.send(Event::Quit);
    rig
}

fn is_shadow_record(r: &LogRecord) -> bool {
    matches!(
        r,
        LogRecord::ShadowStart { .. }
            | LogRecord::ShadowPrediction { .. }
            | LogRecord::ShadowCorrection { .. }
    )
}

/// The `shadow-correction` records of `method`: (directions, actions, total).
fn corrections(records: &[LogRecord], method: Method) -> Vec<(Vec<Direction>, Vec<Action>, u32)> {
    records
        .iter()
        .filter_map(|r| match r {
            LogRecord::ShadowCorrection {
                method: m,
                directions,
                actions,
                total,
                ..
            } if *m == method => Some((directions.clone(), actions.clone(), *total)),
            _ => None,
        })
        .collect()
}

/// The `shadow-prediction` records of `method`: (mode, latency, error).
fn predictions(
    records: &[LogRecord],
    method: Method,
) -> Vec<(Option<Mode>, Option<u64>, Option<String>)> {
    records
        .iter()
        .filter_map(|r| match r {
            LogRecord::ShadowPrediction {
                method: m,
                mode,
                latency_ms,
                error,
                ..
            } if *m == method => Some((*mode, *latency_ms, error.clone())),
            _ => None,
        })
        .collect()
}

#[test]
fn shadow_methods_count_their_own_corrections_and_leave_the_live_trial_as_it_was() {
    let alone = lockstep_trial(&[]);
    let shadowed = lockstep_trial(&[Method::NumState, Method::TopAction]);
    // The live method's trial, record for record, with or without shadows beside it.
    let live: Vec<&LogRecord> = shadowed
        .io
        .logs
        .iter()
        .filter(|r| !is_shadow_record(r))
        .collect();
    assert_eq!(live, alone.io.logs.iter().collect::<Vec<_>>());
    assert!(!alone.io.logs.iter().any(is_shadow_record));
    assert_eq!(
        shadowed.io.prompts, alone.io.prompts,
        "the live method's requests"
    );
    assert_eq!(shadowed.io.saved, alone.io.saved);
    assert_eq!(shadowed.session.switches(), 0);
    assert_eq!(shadowed.session.mode(), Mode::TRANSLATE);

    // Each shadow method starts, then predicts at every prediction point: the task start and
    // the pause after each movement.
    let starts: Vec<Method> = shadowed
        .io
        .logs
        .iter()
        .filter_map(|r| match r {
            LogRecord::ShadowStart { method, mode, .. } => {
                assert_eq!(*mode, Mode::TRANSLATE);
                Some(*method)
            }
            _ => None,
        })
        .collect();
    assert_eq!(starts, vec![Method::NumState, Method::TopAction]);
    let num = predictions(&shadowed.io.logs, Method::NumState);
    assert_eq!(num.len(), 4, "{num:?}");
    for (mode, latency, error) in &num {
        assert_eq!(
            (*mode, *latency, error.as_deref()),
            (Some(pitch_up()), Some(300), None)
        );
    }
    // Num-State had Pitch up where the participant moved forward, twice (its answer at the
    // pause put Pitch up back); left was the same in both. Top-Action agreed throughout.
    let up = (vec![Direction::Up], vec![Action::MoveForward]);
    assert_eq!(
        corrections(&shadowed.io.logs, Method::NumState),
        vec![(up.0.clone(), up.1.clone(), 1), (up.0, up.1, 2)]
    );
    assert_eq!(corrections(&shadowed.io.logs, Method::TopAction), vec![]);
    let counts: Vec<(Method, u32)> = shadowed
        .session
        .shadows()
        .map(|s| (s.method(), s.corrections()))
        .collect();
    assert_eq!(counts, vec![(Method::NumState, 2), (Method::TopAction, 0)]);
    // Num-State learned from both, and its rule writer's answer became its rules; it was saved
    // as its own, never as the live method's.
    let (method, learning) = shadowed.io.saved_shadow.last().unwrap();
    assert_eq!(*method, Method::NumState);
    assert_eq!(learning.examples.len(), 2);
    assert_eq!(learning.rules, vec![RULE[3..].to_string()]);
    assert!(shadowed.io.saved.is_empty());
}

/// `records` as a session log's text, after its first line.
fn log_text(records: &[LogRecord]) -> String {
    let header = support::engine::header();
    let mut text = serde_json::to_string(&header.start(
        "2026-12-13T06:00:00Z".into(),
        &lams::session::record::LogSettings::default(),
    ))
    .unwrap();
    for r in records {
        text.push('\n');
        text.push_str(&serde_json::to_string(r).unwrap());
    }
    text.push('\n');
    text
}

#[test]
fn a_live_shadow_log_counts_from_its_records_and_replays_offline_to_the_same_counts() {
    let rig = lockstep_trial(&[Method::NumState, Method::TopAction]);
    let text = log_text(&rig.io.logs);
    let setup = MethodSetup::default();
    let methods = [Method::NumState, Method::TopAction, Method::Manual];
    let count = |offline_only: bool| {
        let (mut llm, calls) = by_style(0);
        let replay = Replay {
            methods: &methods,
            setup: &setup,
            config_dir: None,
            offline_only,
        };
        let t = replay
            .trial(
                Path::new("t.jsonl"),
                &text,
                llm.as_mut(),
                &mut Carried::new(),
            )
            .unwrap();
        let estimates: Vec<(Method, u32, bool)> = t
            .estimates
            .iter()
            .map(|e| (e.method, e.corrections, e.live))
            .collect();
        (estimates, calls.load(Ordering::SeqCst))
    };
    let expected = |live| {
        vec![
            (Method::NumState, 2, live),
            (Method::TopAction, 0, live),
            (Method::Manual, 0, false),
        ]
    };
    // From the records: no call at all (Manual, not run live, is replayed: it asks nothing).
    let (live, calls) = count(false);
    assert_eq!(live, expected(true));
    assert_eq!(calls, 0);
    // Replayed offline with the same answers, the counts are the live ones: one logic.
    let (replayed, calls) = count(true);
    assert_eq!(replayed, expected(false));
    assert!(calls > 0);
}

// In real time, against the mock server.

fn llm(base_url: String, timeout: Duration) -> Result<LlmClient, lams::llm::NoLlm> {
    let cfg = LlmConfig {
        base_url,
        model: "test-model".into(),
        connect_timeout: ms(300),
        request_timeout: timeout,
        max_retries: 0,
        ..LlmConfig::default()
    };
    LlmClient::new(cfg).map_err(lams::llm::NoLlm::settings)
}

/// A LAMS trial in real time with Num-State beside it, logged to `dir`; learning files in
/// `dir` too (the live method's `lams.json`, Num-State's own).
fn engine(
    url: String,
    timeout: Duration,
    dir: &Path,
) -> (Engine, tokio::sync::mpsc::UnboundedReceiver<Event>, PathBuf) {
    let (log, path) = support::engine::session_log(dir);
    let mut options = support::engine::options(Method::Lams, llm(url, timeout));
    options.trial.learning_path = Some(dir.join("lams.json"));
    options.trial.session_log = Some(log);
    options.trial.shadows = vec![ShadowOptions {
        method: Method::NumState,
        learning: Default::default(),
        learning_path: Some(dir.join("num-state.json")),
    }];
    let (mut engine, answers) = Engine::new(options).unwrap();
    engine.feed(Event::Start);
    (engine, answers, path)
}

/// Runs the engine in real time, forward at 300 ms, again at 1700 ms (after the pause's
/// answers), quitting at 3000 ms (after the second pause's); `probe` sees it after every tick.
async fn forward_twice(
    engine: &mut Engine,
    answers: &mut tokio::sync::mpsc::UnboundedReceiver<Event>,
    probe: impl FnMut(Duration, &Engine),
) -> headless::Report {
    let mut script = push(300, 400, 1700, Stick::new(0.0, 1.0));
    script.extend(push(1700, 300, 3000, Stick::new(0.0, 1.0)));
    script.push((ms(3000), Event::Quit));
    headless::run(engine, answers, script, ms(3200), 50.0, probe).await
}

fn records(path: &Path) -> Vec<LogRecord> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

/// Whether a request is Num-State's.
fn numeric_request(seen: &Seen) -> bool {
    let (system, user) = messages(seen);
    numeric(&system, &user)
}

#[tokio::test]
async fn a_live_shadow_method_asks_the_server_beside_the_live_one_and_learns_into_its_own_file() {
    let server = MockServer::answering(|seen| {
        let body = if !is_mode_request(seen) {
            support::mock_llm::text_answer(RULE)
        } else if numeric_request(seen) {
            // Num-State: Up is C, Pitch up.
            mode_answer([
                ('C', &[('C', 0.9), ('A', 0.1)]),
                ('A', &[('A', 1.0)]),
                ('A', &[('A', 1.0)]),
                ('A', &[('A', 1.0)]),
            ])
        } else {
            mode_answer(TRANSLATE_ANSWER)
        };
        Reply::Delay(ms(60), Box::new(ok(body)))
    })
    .await;
    let dir = tempfile::tempdir().unwrap();
    let (mut engine, mut answers, log) = engine(server.base_url(), ms(2000), dir.path());
    let report = forward_twice(&mut engine, &mut answers, |_, _| {}).await;
    // The live method: its mode and count as if alone.
    assert_eq!(engine.session.mode(), Mode::TRANSLATE);
    assert_eq!(engine.session.switches(), 0);
    let shadow = engine.session.shadows().next().unwrap();
    assert_eq!(
        (shadow.method(), shadow.corrections()),
        (Method::NumState, 2)
    );
    drop(engine);
    let records = records(&log);
    let num = predictions(&records, Method::NumState);
    assert_eq!(num.len(), 3, "task start and two pauses: {num:?}");
    for (mode, latency, error) in &num {
        assert_eq!((*mode, error.as_deref()), (Some(pitch_up()), None));
        assert!(latency.unwrap() >= 60, "{latency:?}");
    }
    let up = (vec![Direction::Up], vec![Action::MoveForward]);
    assert_eq!(
        corrections(&records, Method::NumState),
        vec![(up.0.clone(), up.1.clone(), 1), (up.0, up.1, 2)]
    );
    // What the server saw of Num-State: a mode request at each point (its prompt changed each
    // time) and a rule rewrite after each correction. The live method's own requests are
    // fewer where its prompt came back unchanged (its cache).
    let seen = server.seen();
    let count = |f: &dyn Fn(&Seen) -> bool| seen.iter().filter(|s| f(s)).count();
    assert_eq!(count(&|s| is_mode_request(s) && numeric_request(s)), 3);
    assert_eq!(count(&|s| !is_mode_request(s)), 2);
    assert!(count(&|s| is_mode_request(s) && !numeric_request(s)) >= 1);
    // Num-State's learning is in its own file (written by the saver thread); the live method
    // learned nothing, so its file was never written.
    let path = dir.path().join("num-state.json");
    let mut saved = Default::default();
    for _ in 0..100 {
        saved = learning::load(&path, "water-pouring").unwrap();
        if saved.examples.len() == 2 && !saved.rules.is_empty() {
            break;
        }
        tokio::time::sleep(ms(20)).await;
    }
    assert_eq!(saved.examples.len(), 2);
    assert_eq!(saved.rules, vec![RULE[3..].to_string()]);
    assert!(!dir.path().join("lams.json").exists());
    assert!(report.max_tick_gap < ms(400), "{report:?}");
}

#[tokio::test]
async fn a_shadow_call_that_hangs_never_delays_the_live_prediction() {
    let shadow_calls = Arc::new(AtomicUsize::new(0));
    let calls = shadow_calls.clone();
    let server = MockServer::answering(move |seen| {
        if numeric_request(seen) {
            // Num-State's calls hang far beyond the trial.
            calls.fetch_add(1, Ordering::SeqCst);
            Reply::Delay(ms(30_000), Box::new(ok(mode_answer(TRANSLATE_ANSWER))))
        } else {
            // LAMS: Up is B, Move up.
            Reply::Delay(
                ms(80),
                Box::new(ok(mode_answer([
                    ('B', &[('B', 1.0)]),
                    ('A', &[('A', 1.0)]),
                    ('A', &[('A', 1.0)]),
                    ('A', &[('A', 1.0)]),
                ]))),
            )
        }
    })
    .await;
    let dir = tempfile::tempdir().unwrap();
    let (mut engine, mut answers, log) = engine(server.base_url(), ms(20_000), dir.path());
    let switched = Arc::new(Mutex::new(None));
    let s = switched.clone();
    let report = forward_twice(&mut engine, &mut answers, move |t, e| {
        if e.session.mode().get(Direction::Up) == Some(Action::MoveUp) {
            s.lock().unwrap().get_or_insert(t);
        }
    })
    .await;
    // The live answer came in its own time, the shadow call still out.
    let at = switched
        .lock()
        .unwrap()
        .expect("the live prediction was applied");
    assert!(at < ms(500), "applied at {at:?}");
    drop(engine);
    let records = records(&log);
    let live_latencies: Vec<u64> = records
        .iter()
        .filter_map(|r| match r {
            LogRecord::LlmAnswer {
                latency_ms: Some(l),
                ..
            } => Some(*l),
            _ => None,
        })
        .collect();
    assert!(!live_latencies.is_empty());
    assert!(
        live_latencies.iter().all(|l| *l < 500),
        "{live_latencies:?}"
    );
    // Each hanging call was given up when the participant moved on (the last one was still
    // out at the end): one call per point, none queued up behind another.
    let num = predictions(&records, Method::NumState);
    assert_eq!(num.len(), 2, "{num:?}");
    for (mode, latency, error) in &num {
        assert_eq!((*mode, *latency), (None, None));
        assert!(error.as_deref().unwrap().starts_with("late"), "{num:?}");
    }
    assert_eq!(shadow_calls.load(Ordering::SeqCst), 3);
    assert!(report.max_tick_gap < ms(400), "{report:?}");
}

// `lams shadow` on such a log, through the binary.

async fn shadow_cmd(home: &Path, args: Vec<String>) -> (i32, String, String) {
    let mut c = support::lams(home);
    c.arg("shadow").args(args);
    let out = tokio::task::spawn_blocking(move || c.output().unwrap())
        .await
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[tokio::test]
async fn lams_shadow_reads_live_records_without_any_request_reaching_the_server() {
    let server = MockServer::answering(|_| ok(mode_answer(TRANSLATE_ANSWER))).await;
    let home = tempfile::tempdir().unwrap();
    let rig = lockstep_trial(&[Method::NumState]);
    let file = home.path().join("lams-trial1.jsonl");
    std::fs::write(&file, log_text(&rig.io.logs)).unwrap();
    let args = |methods: &str, more: &[&str]| {
        let mut v: Vec<String> = [file.to_str().unwrap(), "--methods", methods]
            .into_iter()
            .chain(["--llm-url", &server.base_url(), "--model", "test-model"])
            .map(String::from)
            .collect();
        v.extend(more.iter().map(|s| s.to_string()));
        v
    };
    let (code, out, err) = shadow_cmd(home.path(), args("num-state,manual", &[])).await;
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains(
            "| lams-trial1.jsonl | lams | 0 | 2 | 0 | live: num-state; replayed: manual |"
        ),
        "{out}"
    );
    assert_eq!(server.seen().len(), 0, "no request for a live method");
    // --replay asks the model again.
    let (code, out, err) = shadow_cmd(home.path(), args("num-state", &["--replay"])).await;
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("| replayed |"), "{out}");
    assert!(!server.seen().is_empty());
}

/// `lams ARGS` (split at spaces) with a private home: it must fail; what it said on stderr.
async fn refused(args: &str) -> String {
    let home = tempfile::tempdir().unwrap();
    let mut c = support::lams(home.path());
    c.args(args.split(' '));
    let out = tokio::task::spawn_blocking(move || c.output().unwrap())
        .await
        .unwrap();
    assert!(!out.status.success(), "{args:?}");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[tokio::test]
async fn a_shadow_method_must_not_be_the_live_one_nor_share_a_study_methods_file() {
    const STUDY: &str = "study run --participant P01";
    for (args, said) in [
        (
            "run --method num-state --shadow top-action,num-state".to_string(),
            "--shadow num-state: num-state is the live method",
        ),
        (
            format!("{STUDY} --shadow static-llm"),
            "static-llm is one of the plan's methods",
        ),
        (
            format!("{STUDY} --methods static-llm,grouped --shadow num-state"),
            "beside the LAMS trials",
        ),
    ] {
        let err = refused(&args).await;
        assert!(err.contains(said), "{args}: {err}");
    }
}
