//! The live engine and virtual-time lockstep perform a session's effects with one interpreter
//! (`session::perform`) on ports of their own. This test runs one scripted LAMS trial through
//! both — the same stick readings at the same session times, the same LLM answers from one
//! OpenAI-compatible server on loopback — and compares what each did: every command the arm
//! received, in order, and every record of the session log, in order.

use lams::arm::sim::{SimArm, SimConfig};
use lams::arm::{ArmBackend, ArmCommand, ArmError, ArmState};
use lams::core::learning::Learning;
use lams::core::prompt::Prompt;
use lams::core::selection::Prediction;
use lams::core::task::Task;
use lams::core::{Direction, Stick, Time};
use lams::llm::{LlmClient, LlmConfig};
use lams::runtime::engine::{Engine, EngineOptions};
use lams::session::methods::{self, Method, MethodSetup};
use lams::session::perform::{self, Ports};
use lams::session::record::{LogSettings, RequestKind};
use lams::session::{Event, InputSource, Lane, LlmFailure, LogRecord, RequestId, Session, Setup};
use lams::sim::lockstep::{Lockstep, Responder};
use lams::store::config::Config;
use serde_json::Value;
use std::collections::HashSet;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

mod support;
use support::mock_llm::{
    MockServer, TRANSLATE_ANSWER, is_mode_request, mode_answer, ok, text_answer,
};

const PAD: InputSource = InputSource::Gamepad;

/// The requests whose answers the engine has still to hear.
type Out = HashSet<(Lane, RequestId)>;

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

fn client(base_url: String) -> LlmClient {
    LlmClient::new(LlmConfig {
        base_url,
        model: "test-model".into(),
        connect_timeout: ms(1000),
        request_timeout: ms(3000),
        max_retries: 0,
        ..LlmConfig::default()
    })
    .unwrap()
}

/// The trial's script: per control period from the first on, the gamepad's reading (if any).
/// Forward for 0.6 s, rest 2 s (the pause's prediction, answered with a second choice on up),
/// a D-pad correction on left, forward again (the correction counted, rules written), rest.
fn script(period: Duration) -> Vec<(Option<Stick>, Option<Direction>)> {
    let n = |d: Duration| (d.as_secs_f64() / period.as_secs_f64()).round() as usize;
    let mut s = Vec::new();
    s.extend((0..n(ms(200))).map(|_| (Some(Stick::NEUTRAL), None)));
    s.extend((0..n(ms(600))).map(|_| (Some(Stick::new(0.0, 1.0)), None)));
    s.extend((0..n(ms(2000))).map(|_| (Some(Stick::NEUTRAL), None)));
    s.push((Some(Stick::NEUTRAL), Some(Direction::Left)));
    s.extend((0..n(ms(300))).map(|_| (Some(Stick::NEUTRAL), None)));
    s.extend((0..n(ms(400))).map(|_| (Some(Stick::new(-1.0, 0.0)), None)));
    s.extend((0..n(ms(2000))).map(|_| (Some(Stick::NEUTRAL), None)));
    s
}

/// An arm that records every command it is sent (the simulated Gen3 does the moving).
struct Recording {
    arm: SimArm,
    sent: Arc<Mutex<Vec<ArmCommand>>>,
}

impl ArmBackend for Recording {
    fn name(&self) -> &str {
        self.arm.name()
    }
    fn send(&mut self, command: &ArmCommand) -> Result<(), ArmError> {
        self.sent.lock().unwrap().push(*command);
        self.arm.send(command)
    }
    fn poll(&mut self, now: Time) -> Result<ArmState, ArmError> {
        self.arm.poll(now)
    }
}

/// The server's answers, asked synchronously: a real client against the same loopback server,
/// counting no time on the virtual clock (the engine's answers are fed at the same moment).
struct SameServer {
    client: LlmClient,
    rt: tokio::runtime::Runtime,
}

impl Responder for SameServer {
    fn predict(&mut self, prompt: &Prompt) -> (Duration, Result<Prediction, LlmFailure>) {
        let r = self
            .rt
            .block_on(lams::llm::predict::predict(&self.client, prompt));
        (Duration::ZERO, r.map_err(LlmFailure::from))
    }
    fn write_rules(&mut self, prompt: &Prompt) -> (Duration, Result<String, LlmFailure>) {
        let r = self
            .rt
            .block_on(lams::llm::predict::write_rules(&self.client, prompt));
        (Duration::ZERO, r.map_err(LlmFailure::from))
    }
}

/// The engine's ports, counting the requests whose answers are still to come, so the test can
/// wait for each before the next control period (lockstep delivers an answer that takes no
/// time in the period it was asked in).
struct Counting<'a> {
    inner: &'a mut lams::runtime::engine::LivePorts,
    out: &'a mut Out,
}

impl Ports for Counting<'_> {
    fn arm(&mut self, command: ArmCommand) -> Result<(), ArmError> {
        self.inner.arm(command)
    }
    fn ask(&mut self, lane: Lane, id: RequestId, kind: RequestKind, prompt: Prompt) {
        self.out.insert((lane, id));
        self.inner.ask(lane, id, kind, prompt)
    }
    fn cancel(&mut self, lane: Lane, id: RequestId) {
        self.out.remove(&(lane, id));
        self.inner.cancel(lane, id)
    }
    fn deadman(&mut self, held: bool) {
        self.inner.deadman(held)
    }
    fn warm(&mut self, prompt: Prompt) {
        self.inner.warm(prompt)
    }
    fn save(&mut self, owner: Lane, learning: Learning) {
        self.inner.save(owner, learning)
    }
    fn record(&mut self, record: LogRecord) -> Result<(), String> {
        self.inner.record(record)
    }
    fn prompt(&mut self, at_ms: u64, id: RequestId, prompt: &Prompt) -> Result<(), String> {
        self.inner.prompt(at_ms, id, prompt)
    }
    fn redraw(&mut self) {
        self.inner.redraw()
    }
    fn quit(&mut self) {
        self.inner.quit()
    }
}

/// A record as compared: its JSON with the measured latencies (real time, not the session's)
/// taken out.
fn comparable(v: &mut Value) {
    match v {
        Value::Object(map) => {
            map.remove("latency_ms");
            map.remove("latency");
            map.values_mut().for_each(comparable);
        }
        Value::Array(items) => items.iter_mut().for_each(comparable),
        _ => {}
    }
}

#[test]
fn one_trial_through_the_engine_and_through_lockstep_does_the_same() {
    let net = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let mode_calls = Arc::new(AtomicUsize::new(0));
    let calls = mode_calls.clone();
    let server = net.block_on(MockServer::answering(move |seen| {
        if !is_mode_request(seen) {
            return ok(text_answer(
                "Use Roll left for the left direction near the bottle.",
            ));
        }
        // Every second pair of predictions differs on up, so the second choice is read too;
        // the engine's and lockstep's requests come in the same order, one pair at a time.
        let n = calls.fetch_add(1, Ordering::SeqCst);
        if (n / 2).is_multiple_of(2) {
            ok(mode_answer(TRANSLATE_ANSWER))
        } else {
            ok(mode_answer([
                ('A', &[('A', 0.6), ('B', 0.35), ('C', 0.05)]),
                ('B', &[('B', 0.9), ('A', 0.1)]),
                ('A', &[('A', 1.0)]),
                ('A', &[('A', 1.0)]),
            ]))
        }
    }));
    let url = server.base_url();
    let mut config = Config::default();
    config.control.early_switch = false;
    let task = Task::load("water-pouring", None).unwrap();
    let period = Duration::from_secs_f64(1.0 / config.control.rate_hz);
    let script = script(period);

    // Lockstep and the engine take turns with the server: lockstep asks first, then the
    // engine asks the same question, so each pair of requests gets the same answer.
    let lock_sent = Arc::new(Mutex::new(Vec::new()));
    let engine_sent = Arc::new(Mutex::new(Vec::new()));
    let arm = |sent: &Arc<Mutex<Vec<ArmCommand>>>| Recording {
        arm: SimArm::new(SimConfig::default(), task.start, task.start_gripper),
        sent: sent.clone(),
    };

    let setup = Setup {
        trial: Some(1),
        ..Setup::new(task.clone(), 0, &config)
    };
    let switcher = methods::method(Method::Lams, &MethodSetup::default()).unwrap();
    let session = Session::new(setup, switcher).unwrap();
    let mut rig = Lockstep::new(session, Box::new(arm(&lock_sent)), config.control.rate_hz)
        .with_responder(Box::new(SameServer {
            client: client(url.clone()),
            rt: tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .unwrap(),
        }));

    let dir = tempfile::tempdir().unwrap();
    let log = lams::store::session_log::SessionLog::create(
        dir.path(),
        ["P01", "water-pouring"],
        "trial",
        |t| support::engine::header().start(t, &LogSettings::default()),
    )
    .unwrap();
    let log_path = log.path().to_path_buf();
    let _guard = net.enter();
    // The engine runs the same setup.
    let mut trial = support::engine::trial(Method::Lams, Ok(client(url)), &config, task.clone());
    trial.session_log = Some(log);
    let (mut engine, mut answers) = Engine::new(EngineOptions {
        trial,
        arm: Box::new(arm(&engine_sent)),
    })
    .unwrap();
    let mut out = HashSet::new();
    let mut feed = |engine: &mut Engine, out: &mut Out, event: Event| {
        let mut ports = Counting {
            inner: &mut engine.io,
            out,
        };
        if let Event::Answered { lane, id, .. } = &event {
            ports.out.remove(&(*lane, *id));
        }
        perform::feed(&mut engine.session, &mut ports, event);
    };

    // Start, then the script, period by period, as lockstep steps through it.
    rig.send(Event::Start);
    feed(&mut engine, &mut out, Event::Start);
    let mut t = Duration::ZERO;
    let settle = |engine: &mut Engine,
                  out: &mut Out,
                  answers: &mut tokio::sync::mpsc::UnboundedReceiver<Event>,
                  feed: &mut dyn FnMut(&mut Engine, &mut Out, Event)| {
        while !out.is_empty() {
            let answer = net
                .block_on(tokio::time::timeout(ms(5000), answers.recv()))
                .expect("the engine's answer in time")
                .expect("the answer channel open");
            feed(engine, out, answer);
        }
    };
    // Lockstep delivers answers at the end of a period, after its tick: so does the test.
    for (stick, dpad) in &script {
        if let Some(d) = dpad {
            rig.send(Event::DPad(*d));
            feed(&mut engine, &mut out, Event::DPad(*d));
        }
        rig.step(stick.map(|s| (PAD, s)));
        t += period;
        match engine.io.arm.poll(t) {
            Ok(state) => feed(&mut engine, &mut out, Event::Arm(state)),
            Err(e) => feed(&mut engine, &mut out, Event::from(e)),
        }
        if let Some(s) = stick {
            feed(&mut engine, &mut out, Event::Stick(PAD, *s));
        }
        feed(&mut engine, &mut out, Event::Tick(t));
        settle(&mut engine, &mut out, &mut answers, &mut feed);
    }
    rig.send(Event::Quit);
    feed(&mut engine, &mut out, Event::Quit);
    assert_eq!(rig.now(), t, "both ran on the same clock");

    // The arm heard the same commands, in the same order.
    let lock_cmds = lock_sent.lock().unwrap().clone();
    let engine_cmds = engine_sent.lock().unwrap().clone();
    assert!(lock_cmds.len() > 20, "the arm moved: {lock_cmds:?}");
    assert_eq!(lock_cmds, engine_cmds);

    // The session log says the same, record by record (the engine's is the file it wrote).
    drop(engine);
    let text = std::fs::read_to_string(&log_path).unwrap();
    let mut from_engine: Vec<Value> = text
        .lines()
        .skip(1)
        .map(|l| serde_json::from_str(l).unwrap())
        .filter(|v: &Value| v["event"] != "prompt")
        .collect();
    let mut from_lockstep: Vec<Value> = rig
        .io
        .logs
        .iter()
        // Through text, as the engine's came: the same parse of the same numbers.
        .map(|r| serde_json::from_str(&serde_json::to_string(r).unwrap()).unwrap())
        .collect();
    from_engine.iter_mut().for_each(comparable);
    from_lockstep.iter_mut().for_each(comparable);
    let kinds = |v: &[Value], kind: &str| v.iter().filter(|r| r["event"] == kind).count();
    assert!(
        kinds(&from_lockstep, "llm-request") >= 3,
        "{from_lockstep:#?}"
    );
    assert!(
        kinds(&from_lockstep, "rules-changed") >= 1,
        "{from_lockstep:#?}"
    );
    assert!(
        kinds(&from_lockstep, "mode-change") >= 2,
        "{from_lockstep:#?}"
    );
    assert_eq!(from_engine.len(), from_lockstep.len());
    for (i, (e, l)) in from_engine.iter().zip(&from_lockstep).enumerate() {
        assert_eq!(e, l, "record {i} differs");
    }
    // Each request was asked twice (once by each), and answered alike.
    assert_eq!(mode_calls.load(Ordering::SeqCst) % 2, 0);
}
