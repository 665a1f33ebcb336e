//! lams' speed and size targets (figures in docs/evaluation.md, "Benchmarks"):
//! - grounding + prompt building, and response parsing: each under 100 µs for the water task;
//! - with a mock LLM answering after 800 ms, the time from letting go of the stick to the new
//!   mode, in real time over HTTP: 1.5 s of pause plus under 50 ms with prefetch (the goal),
//!   plus ≈ 800 ms without;
//! - the prediction prompt after 0, 10 and 50 corrections (goal: bounded, at most twice the
//!   size at 0), printed, and its building time.
//!
//! Run: `cargo bench --bench lams`.

#[path = "../tests/support/engine.rs"]
mod engine_options;
#[path = "../tests/support/mock_llm.rs"]
mod mock_llm;

use criterion::{Criterion, criterion_group, criterion_main};
use lams::core::grounding::{GroundedState, GroundingConfig, Style};
use lams::core::prompt::{Prompt, Prompts};
use lams::core::selection::Prediction;
use lams::core::task::Task;
use lams::core::{Action, Direction, Mode, Pose, Stick};
use lams::llm::predict::to_prediction;
use lams::llm::{Completion, LlmClient, LlmConfig};
use lams::runtime::engine::Engine;
use lams::runtime::headless;
use lams::session::methods::{self, Method, MethodSetup};
use lams::session::{Event, InputSource, LlmFailure, Setup};
use lams::sim::lockstep::{Lockstep, Responder};
use lams::store::config::Config;
use std::hint::black_box;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

fn rules(n: usize) -> Vec<String> {
    (0..n)
        .map(|i| format!("When the gripper is above the bottle cap and open (case {i}), map up to Move up and down to Move down."))
        .collect()
}

fn grounding_and_prompt(c: &mut Criterion) {
    let task = Task::load("water-pouring", None).unwrap();
    let scene = task.scene(0).unwrap();
    let prompts = Prompts::builtin();
    let g = GroundingConfig::default();
    let ee = Pose::from_kinova([38.0, 22.0, 21.0, 165.0, 10.0, 80.0]);
    let r = rules(12);
    c.bench_function("grounding + prompt (water, 12 rules)", |b| {
        b.iter(|| {
            let state = GroundedState::new(
                black_box(&scene),
                black_box(&ee),
                0.0,
                &g,
                Default::default(),
            );
            let text = state.text(&task.description, Style::Phrases, &g);
            black_box(
                prompts
                    .prediction(Style::Phrases, &g, Default::default(), &r, &[], &text)
                    .unwrap(),
            )
        })
    });
}

fn response_parsing(c: &mut Criterion) {
    for name in ["openai.json", "llamacpp_schema.json"] {
        let body = mock_llm::fixture(name);
        c.bench_function(&format!("response parsing ({name})"), |b| {
            b.iter(|| to_prediction(&Completion::from_json(black_box(&body)).unwrap()))
        });
    }
}

/// Answers every mode request with the start mode, and the rule writer with a list that grows
/// by one rule per call (the rules so far plus a new one): the worst case for a revising
/// writer, which lams must keep bounded. With `batch`, it answers as a summarising writer that
/// sees only the examples: `batch` new rules per call, as the published writer's whole answer,
/// which the `paper` profile appends to the list.
struct Growing {
    rules_written: usize,
    batch: Option<usize>,
}

impl Responder for Growing {
    fn predict(&mut self, _prompt: &Prompt) -> (Duration, Result<Prediction, LlmFailure>) {
        (
            Duration::from_millis(300),
            Ok(Prediction::certain(&Mode::TRANSLATE)),
        )
    }
    fn write_rules(&mut self, _prompt: &Prompt) -> (Duration, Result<String, LlmFailure>) {
        self.rules_written += 1;
        let all = rules(self.rules_written * self.batch.unwrap_or(1));
        let given = match self.batch {
            None => &all[..],
            Some(k) => &all[all.len() - k..],
        };
        let text: Vec<String> = given
            .iter()
            .enumerate()
            .map(|(i, r)| format!("{}. {r}", i + 1))
            .collect();
        (Duration::from_millis(500), Ok(text.join("\n")))
    }
}

/// The last prediction prompt after `n` corrections under `profile`, made in virtual time.
fn prompt_after(n: usize, profile: &str) -> Prompt {
    let profile = lams::store::profile::Profile::load(profile, None).unwrap();
    let config = lams::store::config::Config::of_profile(&profile).unwrap();
    let task = Task::load("water-pouring", None).unwrap();
    let setup = Setup {
        trial: Some(1),
        ..Setup::new(task, 0, &config)
    };
    let method_setup = MethodSetup {
        prompts: Prompts::load(None, &config.prompt_set).unwrap(),
        lams: config.lams,
        pitch: config.pitch_up,
        ..MethodSetup::default()
    };
    let batch =
        (config.lams.rule_update == lams::session::methods::lams::RuleUpdate::Append).then_some(3);
    let method = methods::method(Method::Lams, &method_setup).unwrap();
    let mut rig = Lockstep::simulated(setup, method, &config)
        .unwrap()
        .with_responder(Box::new(Growing {
            rules_written: 0,
            batch,
        }));
    rig.send(Event::Start);
    let pad = InputSource::Gamepad;
    for i in 0..n {
        // Each round: the user corrects Up by hand, moves a little, and pauses.
        rig.hold(pad, Stick::NEUTRAL, Duration::from_millis(600));
        rig.send(Event::DPad(Direction::Up));
        let stick = if i % 2 == 0 {
            Stick::new(-1.0, 0.0)
        } else {
            Stick::new(1.0, 0.0)
        };
        rig.hold(pad, stick, Duration::from_millis(700));
        rig.hold(pad, Stick::NEUTRAL, Duration::from_millis(2000));
    }
    rig.hold(pad, Stick::new(0.0, -0.5), Duration::from_millis(200));
    rig.hold(pad, Stick::NEUTRAL, Duration::from_millis(2000));
    assert_eq!(rig.session.switches() as usize, n);
    rig.io
        .prompts
        .iter()
        .rev()
        .find(|(_, p)| !p.user.starts_with("Examples:") && !p.user.starts_with("Current rules:"))
        .unwrap()
        .1
        .clone()
}

fn prompt_size(c: &mut Criterion) {
    for profile in ["default", "paper"] {
        let base = prompt_after(0, profile).len();
        for n in [0, 10, 50] {
            let p = prompt_after(n, profile);
            eprintln!(
                "{profile}: prompt size after {n:>2} corrections: {} chars ({:.2}x the size at 0)",
                p.len(),
                p.len() as f64 / base as f64
            );
        }
    }
    c.bench_function(
        "50 corrections in virtual time (switching, learning, prompts)",
        |b| b.iter(|| black_box(prompt_after(50, "default").len())),
    );
}

/// Real time over HTTP: the engine against a mock that answers after 800 ms. Returns the time
/// from letting go of the stick to the new mode: the 1.5 s pause plus whatever the LLM adds.
fn pause_to_mode(prefetch: bool) -> Duration {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async move {
        let calls = Arc::new(Mutex::new(0usize));
        let c = calls.clone();
        let server = mock_llm::MockServer::answering(move |_| {
            let mut n = c.lock().unwrap();
            *n += 1;
            let up = if *n == 1 { 'A' } else { 'B' };
            mock_llm::Reply::Delay(
                Duration::from_millis(800),
                Box::new(mock_llm::ok(mock_llm::mode_answer([
                    (up, &[('A', 0.5), ('B', 0.5)]),
                    ('A', &[('A', 1.0)]),
                    ('A', &[('A', 1.0)]),
                    ('A', &[('A', 1.0)]),
                ]))),
            )
        })
        .await;
        // The study's timing (a 1.5 s pause), not the tests' shorter one.
        let mut config = Config::default();
        config.control.prefetch = prefetch;
        let llm = LlmClient::new(LlmConfig {
            base_url: server.base_url(),
            model: "bench".into(),
            ..LlmConfig::default()
        })
        .map_err(lams::llm::NoLlm::settings);
        let mut options = engine_options::options(Method::Lams, llm);
        options.trial.setup.trial = None;
        options.trial.setup.settings.control = config.control;
        let (mut engine, mut answers) = Engine::new(options).unwrap();
        engine.feed(Event::Start);
        // Wait out the task-start call, push forward for a second, let go.
        let mut script = Vec::new();
        let mut t = 1000;
        while t < 5000 {
            let s = if t < 2000 {
                Stick::new(0.0, 1.0)
            } else {
                Stick::NEUTRAL
            };
            script.push((
                Duration::from_millis(t),
                Event::Stick(InputSource::Gamepad, s),
            ));
            t += 20;
        }
        let released: Arc<Mutex<Option<Instant>>> = Arc::default();
        let applied: Arc<Mutex<Option<Instant>>> = Arc::default();
        let (r, a) = (released.clone(), applied.clone());
        let mut was_moving = false;
        headless::run(
            &mut engine,
            &mut answers,
            script,
            Duration::from_millis(5000),
            50.0,
            move |_, e| {
                let moving = e.session.is_moving();
                if was_moving && !moving && r.lock().unwrap().is_none() {
                    *r.lock().unwrap() = Some(Instant::now());
                }
                was_moving = moving;
                if e.session.mode().get(Direction::Up) == Some(Action::MoveUp)
                    && a.lock().unwrap().is_none()
                {
                    *a.lock().unwrap() = Some(Instant::now());
                }
            },
        )
        .await;
        let released = released.lock().unwrap().expect("released");
        let applied = applied.lock().unwrap().expect("the answer was applied");
        applied.saturating_duration_since(released)
    })
}

fn prefetch_latency(c: &mut Criterion) {
    let mut g =
        c.benchmark_group("stick released to new mode (1.5 s pause), LLM answering in 800 ms");
    // Each sample is a real 5 s trial: few samples, short warm-up.
    g.sample_size(10);
    g.warm_up_time(Duration::from_millis(1));
    g.measurement_time(Duration::from_secs(1));
    for (name, prefetch) in [("with prefetch", true), ("without prefetch", false)] {
        g.bench_function(name, |b| {
            b.iter_custom(|iters| (0..iters).map(|_| pause_to_mode(prefetch)).sum())
        });
    }
    g.finish();
}

criterion_group!(
    benches,
    grounding_and_prompt,
    response_parsing,
    prompt_size,
    prefetch_latency
);
criterion_main!(benches);
