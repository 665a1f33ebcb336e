//! The LAMS method end to end in real time: the engine (session, simulated arm, LLM calls as
//! tasks) against an OpenAI-compatible mock server on loopback. Predictions set the mode,
//! faults keep it and say why while the control loop keeps its rate, and corrections become
//! rules that reach the next prompt and survive a restart.

mod support;

use lams::arm::sim::{SimArm, SimConfig};
use lams::core::task::Task;
use lams::core::{Action, Direction, Initiator, Mode, Stick};
use lams::llm::{LlmClient, LlmConfig};
use lams::runtime::engine::{Engine, EngineOptions};
use lams::runtime::headless;
use lams::session::methods::{Method, MethodSetup};
use lams::session::{Event, StopOrigin};
use lams::store::config::Config;
use lams::store::learning;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use support::engine::push;
use support::mock_llm::{
    MockServer, Reply, TRANSLATE_ANSWER, fixture, is_mode_request, messages, mode_answer, ok,
    status, text_answer,
};

const RATE: f64 = 50.0;

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

fn llm(base_url: String) -> Result<LlmClient, lams::llm::NoLlm> {
    let cfg = LlmConfig {
        base_url,
        model: "test-model".into(),
        connect_timeout: ms(300),
        request_timeout: ms(600),
        max_retries: 1,
        backoff: ms(10),
        max_backoff: ms(20),
        max_retry_after: ms(1500),
        ..LlmConfig::default()
    };
    LlmClient::new(cfg).map_err(lams::llm::NoLlm::settings)
}

type Answers = tokio::sync::mpsc::UnboundedReceiver<Event>;

fn engine(
    method: Method,
    llm: Result<LlmClient, lams::llm::NoLlm>,
    learning_path: Option<PathBuf>,
) -> (Engine, Answers) {
    let learning = learning_path
        .as_deref()
        .map(|p| learning::load(p, "water-pouring").unwrap())
        .unwrap_or_default();
    let mut options = support::engine::options(method, llm);
    options.trial.method_setup = MethodSetup {
        learning,
        ..MethodSetup::default()
    };
    options.trial.learning_path = learning_path;
    let (mut engine, answers) = Engine::new(options).unwrap();
    engine.feed(Event::Start);
    (engine, answers)
}

async fn run(
    (engine, answers): &mut (Engine, Answers),
    script: Vec<(Duration, Event)>,
    total: Duration,
    probe: impl FnMut(Duration, &Engine),
) -> headless::Report {
    headless::run(engine, answers, script, total, RATE, probe).await
}

#[tokio::test]
async fn a_pause_asks_the_llm_and_its_answer_sets_the_mode_with_the_second_choice() {
    let modes = Arc::new(AtomicUsize::new(0));
    let m = modes.clone();
    let server = MockServer::answering(move |seen| {
        assert!(is_mode_request(seen));
        let n = m.fetch_add(1, Ordering::SeqCst);
        let body = if n == 0 {
            mode_answer(TRANSLATE_ANSWER)
        } else {
            // Up: A (Move forward, which the user just did) at 0.6, B at 0.35 > 0.2: take B.
            mode_answer([
                ('A', &[('A', 0.6), ('B', 0.35), ('C', 0.05)]),
                ('B', &[('B', 0.9), ('A', 0.1)]),
                ('A', &[('A', 1.0)]),
                ('A', &[('A', 1.0)]),
            ])
        };
        Reply::Delay(ms(150), Box::new(ok(body)))
    })
    .await;
    let mut rig = engine(Method::Lams, llm(server.base_url()), None);
    let changed_by = Arc::new(Mutex::new(None));
    let c = changed_by.clone();
    // Forward for 0.8 s (6 cm): the grounded state changes, so the prompt is a new one and
    // not served from the cache.
    let report = run(
        &mut rig,
        push(200, 800, 2500, Stick::new(0.0, 1.0)),
        ms(2500),
        move |_, e| {
            let v = e.session.view();
            if v.mode.get(Direction::Up) == Some(Action::MoveUp) && c.lock().unwrap().is_none() {
                *c.lock().unwrap() = Some((
                    v.highlights[0].and_then(|h| h.initiator()),
                    v.highlights[1].and_then(|h| h.initiator()),
                ));
            }
        },
    )
    .await;
    let e = &rig.0;
    assert_eq!(e.session.mode().get(Direction::Up), Some(Action::MoveUp));
    assert_eq!(
        e.session.mode().get(Direction::Down),
        Some(Action::MoveDown)
    );
    assert_eq!(
        *changed_by.lock().unwrap(),
        Some((Some(Initiator::SecondChoice), Some(Initiator::Llm)))
    );
    assert_eq!(modes.load(Ordering::SeqCst), 2, "task start and one pause");
    let p = e.session.view().predictor.unwrap();
    assert!(p.last_latency.unwrap() >= ms(150));
    assert!(p.last_error.is_none());
    // A switch the method made is not a manual one.
    assert_eq!(e.session.switches(), 0);
    assert!(report.max_tick_gap < ms(400), "{report:?}");
}

/// Runs a trial whose every LLM answer is `reply`, and returns the engine.
async fn faulty(reply: Reply, base_url: Option<String>) -> (Engine, headless::Report) {
    let server = MockServer::answering(move |_| reply.clone()).await;
    let url = base_url.unwrap_or_else(|| server.base_url());
    let mut rig = engine(Method::Lams, llm(url), None);
    let report = run(
        &mut rig,
        push(100, 300, 2500, Stick::new(0.0, 1.0)),
        ms(2500),
        |_, _| {},
    )
    .await;
    drop(server);
    (rig.0, report)
}

#[track_caller]
fn assert_kept_and_told(
    e: &Engine,
    report: &headless::Report,
    directions: &[Direction],
    what: &str,
) {
    for d in directions {
        assert_eq!(
            e.session.mode().get(*d),
            Mode::TRANSLATE.get(*d),
            "{what}: {d} changed"
        );
    }
    let v = e.session.view();
    let p = v.predictor.clone().unwrap();
    let shown = format!("{:?} {:?}", p.last_error, v.message);
    assert!(p.last_error.is_some(), "{what}: no error shown: {shown}");
    // The loop kept its 20 ms rate while the requests were out: no gap near a request's
    // length (generous, for a loaded machine).
    assert!(report.max_tick_gap < ms(300), "{what}: {report:?}");
    assert!(report.ticks > 80, "{what}: {report:?}");
}

const ALL: [Direction; 4] = Direction::ALL;

#[tokio::test]
async fn a_timeout_keeps_the_mode_and_says_so() {
    let (e, r) = faulty(
        Reply::Delay(ms(2000), Box::new(ok(mode_answer(TRANSLATE_ANSWER)))),
        None,
    )
    .await;
    assert_kept_and_told(&e, &r, &ALL, "timeout");
    assert!(
        e.session
            .view()
            .predictor
            .unwrap()
            .last_error
            .unwrap()
            .contains("time")
    );
}

#[tokio::test]
async fn a_refused_connection_keeps_the_mode_and_says_so() {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let (e, r) = faulty(ok(vec![]), Some(format!("http://127.0.0.1:{port}/v1"))).await;
    assert_kept_and_told(&e, &r, &ALL, "refused");
}

#[tokio::test]
async fn server_errors_and_rate_limits_keep_the_mode() {
    let limited = Reply::Http {
        status: 429,
        headers: vec![("Retry-After", "1".into())],
        body: b"{\"error\": {\"message\": \"slow down\"}}".to_vec(),
    };
    let ((e1, r1), (e2, r2)) = tokio::join!(
        faulty(status(500, "{\"error\": \"boom\"}"), None),
        faulty(limited, None)
    );
    assert_kept_and_told(&e1, &r1, &ALL, "500");
    assert_kept_and_told(&e2, &r2, &ALL, "429");
}

#[tokio::test]
async fn broken_answers_keep_the_mode_where_they_are_broken() {
    let (e, r) = faulty(ok("{\"choices\": [ {\"message\": "), None).await;
    assert_kept_and_told(&e, &r, &ALL, "malformed JSON");
    let (e, r) = faulty(ok(fixture("no_logprobs.json")), None).await;
    assert_kept_and_told(&e, &r, &ALL, "no logprobs");
    let (e, r) = faulty(ok(fixture("missing_group.json")), None).await;
    assert_kept_and_told(&e, &r, &[Direction::Right], "missing group");
    assert_eq!(
        e.session.view().predictor.unwrap().unread,
        vec![Direction::Right]
    );
    let (e, r) = faulty(ok(fixture("invalid_letter.json")), None).await;
    assert_kept_and_told(&e, &r, &[Direction::Left], "invalid letter");
    let (e, r) = faulty(ok(fixture("truncated.json")), None).await;
    assert_kept_and_told(
        &e,
        &r,
        &[Direction::Left, Direction::Right],
        "finish_reason length",
    );
    let (e, r) = faulty(
        Reply::Flood {
            len: 10 << 20,
            chunked: false,
        },
        None,
    )
    .await;
    assert_kept_and_told(&e, &r, &ALL, "10 MB body");
}

#[tokio::test]
async fn without_an_llm_lams_runs_and_manual_switching_works() {
    let mut rig = engine(
        Method::Lams,
        Err(lams::llm::NoLlm::settings("no LLM configured")),
        None,
    );
    let mut script = vec![(ms(100), Event::DPad(Direction::Up))];
    script.extend(push(300, 200, 1500, Stick::new(0.0, 1.0)));
    run(&mut rig, script, ms(1500), |_, _| {}).await;
    let e = &rig.0;
    assert_eq!(e.session.mode().get(Direction::Up), Some(Action::MoveUp));
    assert_eq!(e.session.switches(), 1);
    let p = e.session.view().predictor.unwrap();
    assert!(
        p.endpoint.starts_with("offline: no LLM configured"),
        "{p:?}"
    );
}

/// A server that answers predictions with the start mode and every rule write with `rule`.
async fn rule_server(rule: &'static str) -> MockServer {
    MockServer::answering(move |seen| {
        if is_mode_request(seen) {
            ok(mode_answer(TRANSLATE_ANSWER))
        } else {
            ok(text_answer(&format!("Here are the rules:\n1. {rule}\n")))
        }
    })
    .await
}

#[tokio::test]
async fn a_correction_becomes_a_rule_in_the_next_prompt_and_survives_a_restart() {
    let dir = tempfile::tempdir().unwrap();
    let path = learning::path(dir.path(), "P07", "water-pouring");
    const RULE: &str = "Use Move up for the up direction while the gripper is above the cap.";
    let server = rule_server(RULE).await;
    let mut rig = engine(Method::Lams, llm(server.base_url()), Some(path.clone()));
    // The user corrects Up to Move up with the D-pad, then moves, then pauses.
    let mut script = vec![(ms(300), Event::DPad(Direction::Up))];
    script.extend(push(500, 200, 2200, Stick::new(0.0, 1.0)));
    run(&mut rig, script, ms(2200), |_, _| {}).await;
    let e = &rig.0;
    assert_eq!(e.session.switches(), 1);
    let seen = server.seen();
    let rules_request = seen
        .iter()
        .find(|s| !is_mode_request(s))
        .expect("a rule-writer request");
    let (_, user) = messages(rules_request);
    assert!(
        user.contains("Corrected: {\"Group 1\": \"B: Move up\"}"),
        "{user}"
    );
    assert!(user.contains("Task: Open the cap of a bottle"), "{user}");
    // The prediction after the rule was written carries it.
    let after: Vec<_> = seen
        .iter()
        .skip_while(|s| is_mode_request(s) || s.at < rules_request.at)
        .filter(|s| is_mode_request(s))
        .collect();
    let last = after.last().expect("a prediction after the rules came");
    let (system, _) = messages(last);
    assert!(system.contains(&format!("1. {RULE}")), "{system}");
    assert_eq!(e.session.view().rules, vec![RULE.to_string()]);
    // Saved, and back after a restart.
    drop(rig);
    std::thread::sleep(ms(200));
    let saved = learning::load(&path, "water-pouring").unwrap();
    assert_eq!(saved.rules, vec![RULE.to_string()]);
    assert_eq!(saved.examples.len(), 1);
    assert_eq!(
        saved.examples[0].corrections,
        vec![(Direction::Up, Action::MoveUp)]
    );
    let (e2, _) = engine(Method::Lams, llm(server.base_url()), Some(path.clone()));
    assert_eq!(e2.session.view().rules, vec![RULE.to_string()]);
}

#[tokio::test]
async fn new_rules_are_sent_to_the_predictions_slot_before_the_next_prediction_asks() {
    const RULE: &str = "Use Move up for the up direction while the gripper is above the cap.";
    let server = rule_server(RULE).await;
    let client = LlmClient::new(LlmConfig {
        warm_cache: true,
        llama_slots: true,
        ..llm(server.base_url()).unwrap().config().clone()
    })
    .map_err(lams::llm::NoLlm::settings);
    let mut rig = engine(Method::Lams, client, None);
    // A correction (its rules come back at once), then a movement and a pause.
    let mut script = vec![(ms(300), Event::DPad(Direction::Up))];
    script.extend(push(900, 200, 2600, Stick::new(0.0, 1.0)));
    run(&mut rig, script, ms(2600), |_, _| {}).await;
    let seen = server.seen();
    let slot = |s: &support::mock_llm::Seen| s.json()["id_slot"].as_u64();
    let max_tokens = |s: &support::mock_llm::Seen| s.json()["max_tokens"].as_u64();
    let rules_at = seen
        .iter()
        .position(|s| !is_mode_request(s) && max_tokens(s) != Some(1))
        .expect("a rule-writer request");
    assert_eq!(slot(&seen[rules_at]), Some(1));
    let warming = |s: &support::mock_llm::Seen| !is_mode_request(s) && max_tokens(s) == Some(1);
    let warms: Vec<usize> = (0..seen.len())
        .filter(|i| warming(&seen[*i]) && messages(&seen[*i]).1.is_empty())
        .collect();
    // One warming of the new prefix, after the rule write, for the predictions' slot, with
    // the new rule in its system part and no state (one state was asked before: no lines of
    // it are known to stay).
    assert_eq!(warms.len(), 1, "{seen:#?}");
    let warm = &seen[warms[0]];
    assert!(warms[0] > rules_at);
    assert_eq!(slot(warm), Some(0));
    let body = warm.json();
    assert!(body.get("logprobs").is_none() && body.get("response_format").is_none());
    let (system, user) = messages(warm);
    assert!(system.contains(&format!("1. {RULE}")), "{system}");
    assert_eq!(user, "");
    // The pause's prediction comes after it, in the same slot, with the same system part,
    // and sends nothing again.
    let next = seen[warms[0]..]
        .iter()
        .find(|s| is_mode_request(s))
        .expect("a prediction after the warming");
    assert_eq!(slot(next), Some(0));
    assert_eq!(messages(next).0, system);
    assert!(!messages(next).1.is_empty());
    // The stop sent the state's whole prompt ahead of it, in the same slot.
    let state = seen[warms[0]..]
        .iter()
        .find(|s| warming(s) && !messages(s).1.is_empty())
        .expect("the stop's warming");
    assert_eq!(slot(state), Some(0));
    assert!(state.at <= next.at);
    assert_eq!(messages(state).0, system);
    assert!(
        messages(state).1.contains("Robot arm:"),
        "{:?}",
        messages(state)
    );
}

#[tokio::test]
async fn without_warm_cache_nothing_but_predictions_and_rule_writes_is_sent() {
    let server = rule_server("Use Move up for the up direction.").await;
    let mut rig = engine(Method::Lams, llm(server.base_url()), None);
    let mut script = vec![(ms(300), Event::DPad(Direction::Up))];
    script.extend(push(900, 200, 2600, Stick::new(0.0, 1.0)));
    run(&mut rig, script, ms(2600), |_, _| {}).await;
    let seen = server.seen();
    assert!(seen.iter().any(|s| !is_mode_request(s)));
    assert!(
        seen.iter()
            .all(|s| s.json()["max_tokens"].as_u64() != Some(1)),
        "{seen:#?}"
    );
}

#[tokio::test]
async fn the_emergency_stop_works_while_an_llm_request_hangs() {
    // Every call hangs far longer than the test, and the client waits for it.
    let server = MockServer::answering(|_| Reply::Delay(ms(30_000), Box::new(ok(vec![])))).await;
    let patient = LlmClient::new(LlmConfig {
        base_url: server.base_url(),
        model: "test-model".into(),
        request_timeout: ms(20_000),
        ..LlmConfig::default()
    })
    .map_err(lams::llm::NoLlm::settings);
    let mut rig = engine(Method::Lams, patient, None);
    // Left for 0.3 s, then at rest: the pause's request goes out at 0.6 s and hangs.
    let mut script = push(100, 300, 1500, Stick::new(-1.0, 0.0));
    script.push((ms(900), Event::EStop(StopOrigin::Terminal)));
    let seen: Arc<Mutex<(bool, Option<Duration>)>> = Arc::default();
    let s = seen.clone();
    run(&mut rig, script, ms(1500), move |now, e| {
        let v = e.session.view();
        let mut s = s.lock().unwrap();
        if now > ms(800) && now < ms(900) && v.predictor.as_ref().unwrap().querying_since.is_some()
        {
            s.0 = true;
        }
        if v.faults.iter().any(|f| f.contains("emergency")) && s.1.is_none() {
            s.1 = Some(now);
        }
    })
    .await;
    let (asking, stopped_at) = *seen.lock().unwrap();
    assert!(asking, "a request was out when the e-stop came");
    let at = stopped_at.expect("the arm reports the e-stop");
    assert!(at >= ms(900) && at < ms(1000), "e-stop seen at {at:?}");
    let e = &rig.0;
    assert_eq!(e.session.motion(), lams::session::view::MotionState::EStop);
    assert!(!e.session.is_moving());
}

#[tokio::test]
async fn a_trial_is_logged_line_by_line_with_prompts_once() {
    let server = MockServer::answering(|_| ok(mode_answer(TRANSLATE_ANSWER))).await;
    let dir = tempfile::tempdir().unwrap();
    let (log, path) = support::engine::session_log(dir.path());
    let task = Task::load("water-pouring", None).unwrap();
    let config = Config::default();
    let arm = SimArm::new(SimConfig::default(), task.start, task.start_gripper);
    let mut trial = support::engine::trial(Method::Lams, llm(server.base_url()), &config, task);
    trial.session_log = Some(log);
    let (e, a) = Engine::new(EngineOptions {
        trial,
        arm: Box::new(arm),
    })
    .unwrap();
    let mut rig = (e, a);
    rig.0.feed(Event::Start);
    let mut script = vec![(ms(100), Event::DPad(Direction::Up))];
    script.extend(push(300, 500, 2600, Stick::new(0.0, 1.0)));
    script.push((ms(2600), Event::Quit));
    run(&mut rig, script, ms(3000), |_, _| {}).await;
    drop(rig);
    let text = std::fs::read_to_string(&path).unwrap();
    let lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let events: Vec<&str> = lines.iter().map(|l| l["event"].as_str().unwrap()).collect();
    assert_eq!(events[0], "log-start");
    assert_eq!(events[1], "trial-start");
    for e in [
        "mode-change",
        "manual-switches",
        "stick",
        "stop",
        "llm-request",
        "llm-answer",
        "prompt",
        "example",
        "rules-changed",
    ] {
        assert!(events.contains(&e), "no {e} in {events:?}");
    }
    assert_eq!(*events.last().unwrap(), "trial-end");
    let end = lines.last().unwrap();
    assert_eq!(end["switches"], 1);
    assert_eq!(end["reason"], "quit");
    // Sticks at most ten a second: 0.5 s of pushing gives no more than 6.
    assert!(events.iter().filter(|e| **e == "stick").count() <= 6);
    // Each distinct prompt once.
    let hashes: Vec<&str> = lines
        .iter()
        .filter(|l| l["event"] == "prompt")
        .map(|l| l["hash"].as_str().unwrap())
        .collect();
    let mut unique = hashes.clone();
    unique.dedup();
    assert_eq!(hashes.len(), unique.len());
    // The server's reply text is kept with each answer.
    let answer = lines
        .iter()
        .find(|l| l["event"] == "llm-answer" && l["kind"] == "mode")
        .unwrap();
    assert!(
        answer["reply"]
            .as_str()
            .unwrap()
            .contains("\"Group 1\": \"A: Move forward\""),
        "{answer}"
    );
    // The report reads what the engine wrote.
    let (trial, warnings) = lams::report::read_log(&path).unwrap();
    assert!(warnings.is_empty(), "{warnings:?}");
    assert_eq!(trial.metrics.manual_switches, 1);
    assert!(trial.metrics.ended);
    assert!(trial.metrics.llm_calls >= 2);
    assert!(trial.metrics.switching_ms > 0);
}
