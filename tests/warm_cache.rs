//! Warming the server's prompt cache (`[llm] warm_cache`), in virtual time: when the prediction
//! prompt's stable part changes (new rules, or new examples for Direct-Examples), the session
//! sends it once, ahead of the next prediction, and when the arm comes to rest it sends the
//! prompt of the state it stops in; a prediction asked while the predictions' slot is still
//! busy with one waits for it, as a server serving the slot in order makes it; methods that ask
//! no LLM send nothing.

use lams::core::prompt::Prompt;
use lams::core::selection::Prediction;
use lams::core::{Direction, Mode, Stick};
use lams::session::methods::Method;
use lams::session::{Event, InputSource, LlmFailure, LogRecord, RequestKind};
use lams::sim::lockstep::{Lockstep, Responder};
use lams::store::config::Config;
use std::sync::{Arc, Mutex};
use std::time::Duration;

mod common;

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

const PAD: InputSource = InputSource::Gamepad;
const LATENCY: u64 = 100;
const RULE: &str = "Use Move up for the up direction while the gripper is above the cup.";

#[derive(Debug, Clone, PartialEq)]
enum Call {
    Predict { system: String, user: String },
    Rules,
    Warm(Prompt),
}

/// Answers every prediction with the start mode after 100 ms and every rule write with
/// [`RULE`] (and, with `vary`, a second rule that names the write); a warming of the prefix
/// keeps the slot busy for `warm_busy`, one of a state's whole prompt for `state_busy`.
struct Scripted {
    calls: Arc<Mutex<Vec<Call>>>,
    warm_busy: Duration,
    state_busy: Duration,
    vary: bool,
}

/// Whether a warming carries a whole state (the arm's line is in it), not only the prefix.
fn is_state(prompt: &Prompt) -> bool {
    prompt.user.contains("Robot arm:")
}

impl Responder for Scripted {
    fn predict(&mut self, prompt: &Prompt) -> (Duration, Result<Prediction, LlmFailure>) {
        self.calls.lock().unwrap().push(Call::Predict {
            system: prompt.system.clone(),
            user: prompt.user.clone(),
        });
        let mut p = Prediction::certain(&Mode::TRANSLATE);
        p.latency = ms(LATENCY);
        (ms(LATENCY), Ok(p))
    }
    fn write_rules(&mut self, _prompt: &Prompt) -> (Duration, Result<String, LlmFailure>) {
        let mut calls = self.calls.lock().unwrap();
        calls.push(Call::Rules);
        let n = calls.iter().filter(|c| **c == Call::Rules).count();
        let text = if self.vary {
            format!("1. {RULE}\n2. This is rule write {n}.")
        } else {
            format!("1. {RULE}")
        };
        (ms(LATENCY), Ok(text))
    }
    fn warm(&mut self, prefix: &Prompt) -> Duration {
        self.calls.lock().unwrap().push(Call::Warm(prefix.clone()));
        if is_state(prefix) {
            self.state_busy
        } else {
            self.warm_busy
        }
    }
}

/// `method` on water pouring, started, its start-mode answer in.
fn rig(method: Method, warm_busy: Duration) -> (Lockstep, Arc<Mutex<Vec<Call>>>) {
    rig_with(method, warm_busy, Duration::ZERO, false)
}

fn rig_with(
    method: Method,
    warm_busy: Duration,
    state_busy: Duration,
    vary: bool,
) -> (Lockstep, Arc<Mutex<Vec<Call>>>) {
    let calls = Arc::new(Mutex::new(Vec::new()));
    let responder = Box::new(Scripted {
        calls: calls.clone(),
        warm_busy,
        state_busy,
        vary,
    });
    let mut rig = common::water_pouring(&Config::default(), method, responder);
    rig.send(Event::Start);
    rig.advance(ms(LATENCY + 100));
    (rig, calls)
}

/// The warmings of the prefix alone (new learning).
fn warms(calls: &Arc<Mutex<Vec<Call>>>) -> Vec<Prompt> {
    all_warms(calls)
        .into_iter()
        .filter(|p| !is_state(p))
        .collect()
}

/// The warmings of a whole state's prompt (the arm coming to rest).
fn state_warms(calls: &Arc<Mutex<Vec<Call>>>) -> Vec<Prompt> {
    all_warms(calls).into_iter().filter(is_state).collect()
}

fn all_warms(calls: &Arc<Mutex<Vec<Call>>>) -> Vec<Prompt> {
    calls
        .lock()
        .unwrap()
        .iter()
        .filter_map(|c| match c {
            Call::Warm(p) => Some(p.clone()),
            _ => None,
        })
        .collect()
}

/// Drives left for half a second and lets go; returns when the arm stopped.
fn drive_left(rig: &mut Lockstep) -> Duration {
    rig.hold(PAD, Stick::new(-1.0, 0.0), ms(500));
    rig.hold(PAD, Stick::NEUTRAL, ms(20));
    common::last_neutral_stop(&rig.io.logs)
}

/// The mode answers logged after `after`: when each came and how long it took.
fn mode_answers(rig: &Lockstep, after: Duration) -> Vec<(Duration, Duration)> {
    rig.io
        .logs
        .iter()
        .filter_map(|r| match r {
            LogRecord::LlmAnswer {
                at_ms,
                kind: RequestKind::Mode,
                latency_ms: Some(l),
                ..
            } if ms(*at_ms) > after => Some((ms(*at_ms), ms(*l))),
            _ => None,
        })
        .collect()
}

/// When the rules' answer came.
fn rules_answered(rig: &Lockstep) -> Vec<Duration> {
    rig.io
        .logs
        .iter()
        .filter_map(|r| match r {
            LogRecord::LlmAnswer {
                at_ms,
                kind: RequestKind::Rules,
                ..
            } => Some(ms(*at_ms)),
            _ => None,
        })
        .collect()
}

#[test]
fn new_rules_are_sent_once_and_a_prediction_asked_meanwhile_waits_for_the_slot() {
    let (mut rig, calls) = rig(Method::Lams, ms(1000));
    // The task-start prediction carried the prefix: nothing to warm yet.
    assert!(warms(&calls).is_empty());
    rig.send(Event::DPad(Direction::Up));
    assert!(
        warms(&calls).is_empty(),
        "a correction counts once the stick moves"
    );
    // The correction counts as the user drives off; its rules come 100 ms later, and their
    // prefix is sent at once (with no state lines: only one state was asked so far).
    let stop = drive_left(&mut rig);
    let sent = warms(&calls);
    assert_eq!(sent.len(), 1, "{:?}", calls.lock().unwrap());
    assert!(
        sent[0].system.contains(&format!("1. {RULE}")),
        "{}",
        sent[0].system
    );
    assert_eq!(sent[0].user, "");
    let rules_at = rules_answered(&rig)[0];
    // The pause's prediction is asked 200 ms after the stop, while the slot is still busy
    // warming (until 1 s after the rules came), so its answer comes 100 ms after that, not
    // 100 ms after it was asked.
    rig.hold(PAD, Stick::NEUTRAL, ms(1700));
    let answers = mode_answers(&rig, stop);
    assert_eq!(answers.len(), 1, "{answers:?}");
    let (at, _) = answers[0];
    assert!(
        at >= rules_at + ms(1000 + LATENCY) && at <= rules_at + ms(1000 + LATENCY + 40),
        "answered at {at:?}, rules at {rules_at:?}"
    );
    // The prediction's system part is the warmed prefix's.
    let last = calls.lock().unwrap().last().cloned();
    let Some(Call::Predict { system, .. }) = last else {
        panic!("{last:?}");
    };
    assert_eq!(system, sent[0].system);
    // Another pause with the same rules sends nothing more, and its answer is not held up.
    let stop = drive_left(&mut rig);
    rig.hold(PAD, Stick::NEUTRAL, ms(1700));
    assert_eq!(warms(&calls).len(), 1);
    let answers = mode_answers(&rig, stop);
    assert_eq!(answers.len(), 1, "{answers:?}");
    assert_eq!(answers[0].1, ms(LATENCY));
}

#[test]
fn the_warmed_prefix_carries_the_lines_the_last_two_states_began_with() {
    let (mut rig, calls) = rig_with(Method::Lams, ms(200), Duration::ZERO, true);
    drive_left(&mut rig);
    rig.hold(PAD, Stick::NEUTRAL, ms(1700));
    rig.send(Event::DPad(Direction::Up));
    drive_left(&mut rig);
    let sent = warms(&calls);
    assert_eq!(sent.len(), 1, "{:?}", calls.lock().unwrap());
    let users: Vec<String> = calls
        .lock()
        .unwrap()
        .iter()
        .filter_map(|c| match c {
            Call::Predict { user, .. } => Some(user.clone()),
            _ => None,
        })
        .collect();
    assert_eq!(users.len(), 2, "the task start's and the pause's");
    assert_ne!(users[0], users[1]);
    // The task's line is the same in both, the arm's is not: the warming sends the first.
    let stable = &sent[0].user;
    assert!(
        stable.starts_with("Task: ") && stable.ends_with('\n'),
        "{stable}"
    );
    assert!(users[0].starts_with(stable.as_str()) && users[1].starts_with(stable.as_str()));
    assert!(!stable.contains("Robot arm:"), "{stable}");
    // New rules again after another pause and correction: sent again, and the next
    // prediction begins with what was sent.
    rig.hold(PAD, Stick::NEUTRAL, ms(1700));
    rig.send(Event::DPad(Direction::Down));
    drive_left(&mut rig);
    rig.hold(PAD, Stick::NEUTRAL, ms(1700));
    let sent = warms(&calls);
    assert_eq!(sent.len(), 2, "{:?}", calls.lock().unwrap());
    assert!(
        sent[1].system.contains("This is rule write 2."),
        "{}",
        sent[1].system
    );
    let last = calls.lock().unwrap().last().cloned();
    let Some(Call::Predict { system, user }) = last else {
        panic!("{last:?}");
    };
    assert_eq!(system, sent[1].system);
    assert!(user.starts_with(sent[1].user.as_str()));
}

#[test]
fn coming_to_rest_sends_the_states_prompt_and_the_pause_asks_with_it_once_it_is_in() {
    let (mut rig, calls) = rig_with(Method::Lams, ms(200), ms(700), false);
    assert!(state_warms(&calls).is_empty(), "nothing while standing");
    let stop = drive_left(&mut rig);
    // At the stop, the whole prompt of the state the arm stopped in.
    let sent = state_warms(&calls);
    assert_eq!(sent.len(), 1, "{:?}", calls.lock().unwrap());
    rig.hold(PAD, Stick::NEUTRAL, ms(1700));
    // The pause asked with that very prompt, 200 ms after the stop, while the slot was still
    // busy with it (700 ms): its answer came 100 ms after the warming ended.
    let last = calls.lock().unwrap().last().cloned();
    let Some(Call::Predict { system, user }) = last else {
        panic!("{last:?}");
    };
    assert_eq!(
        (system, user),
        (sent[0].system.clone(), sent[0].user.clone())
    );
    let answers = mode_answers(&rig, stop);
    assert_eq!(answers.len(), 1, "{answers:?}");
    let at = answers[0].0;
    assert!(
        at >= stop + ms(700 + LATENCY) && at <= stop + ms(700 + LATENCY + 40),
        "answered at {at:?}, stopped at {stop:?}"
    );
    // Only motion that ends sends one: standing still, and the D-pad, do not.
    rig.send(Event::DPad(Direction::Right));
    rig.advance(ms(500));
    assert_eq!(state_warms(&calls).len(), 1);
}

#[test]
fn corrections_that_leave_the_prefix_alone_send_nothing() {
    // Static LLM never learns.
    let (mut static_llm, calls) = rig(Method::StaticLlm, ms(500));
    static_llm.send(Event::DPad(Direction::Up));
    drive_left(&mut static_llm);
    static_llm.hold(PAD, Stick::NEUTRAL, ms(1700));
    assert!(warms(&calls).is_empty());
    // LAMS keeps its examples out of the prediction prompt: a correction changes it only
    // when the rules that come back differ from the ones it has.
    let (mut lams, calls) = rig(Method::Lams, ms(500));
    lams.send(Event::DPad(Direction::Up));
    drive_left(&mut lams);
    assert_eq!(warms(&calls).len(), 1);
    lams.hold(PAD, Stick::NEUTRAL, ms(1700));
    // The same rule written again: nothing new to send.
    lams.send(Event::DPad(Direction::Down));
    drive_left(&mut lams);
    let rule_writes = calls
        .lock()
        .unwrap()
        .iter()
        .filter(|c| **c == Call::Rules)
        .count();
    assert_eq!(rule_writes, 2);
    assert_eq!(warms(&calls).len(), 1);
}

#[test]
fn direct_examples_sends_the_prefix_when_a_correction_adds_an_example() {
    let (mut rig, calls) = rig(Method::DirectExamples, ms(500));
    rig.send(Event::DPad(Direction::Up));
    drive_left(&mut rig);
    let sent = warms(&calls);
    assert_eq!(sent.len(), 1, "{:?}", calls.lock().unwrap());
    assert!(
        !calls.lock().unwrap().contains(&Call::Rules),
        "Direct-Examples writes no rules"
    );
    let Some(Call::Predict { system, .. }) = calls.lock().unwrap().first().cloned() else {
        panic!("the task-start prediction first");
    };
    assert_ne!(sent[0].system, system, "the example is in the new prefix");
    assert!(sent[0].system.starts_with(system.trim_end()));
}

#[test]
fn methods_that_ask_no_llm_send_nothing() {
    for method in [
        Method::Manual,
        Method::Grouped,
        Method::Memory,
        Method::Heuristic,
    ] {
        let (mut rig, calls) = rig(method, ms(500));
        rig.send(Event::DPad(Direction::Up));
        drive_left(&mut rig);
        rig.hold(PAD, Stick::NEUTRAL, ms(1700));
        rig.send(Event::CycleGroup);
        rig.advance(ms(500));
        assert!(calls.lock().unwrap().is_empty(), "{method}");
    }
}
