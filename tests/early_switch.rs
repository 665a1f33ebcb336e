//! Early switching (`[control] early_switch`), in virtual time: a confident pause prediction
//! changes the directions the user was not driving as soon as it arrives (after the settle),
//! the driven direction keeps the published 1.5 s rule, and nothing changes under a D-pad
//! press, a push or a method that decides at once.

use lams::core::prompt::Prompt;
use lams::core::selection::Prediction;
use lams::core::{Action, Direction, Initiator, Mode, Stick};
use lams::session::methods::Method;
use lams::session::{Event, InputSource, LlmFailure, LogRecord};
use lams::sim::lockstep::{Lockstep, Responder};
use lams::store::config::Config;
use std::time::Duration;

mod common;

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

const PAD: InputSource = InputSource::Gamepad;
const LATENCY: u64 = 100;

/// The task-start answer is the start mode; every later one is `answer`, after 100 ms.
struct Scripted {
    answer: Prediction,
    calls: usize,
}

impl Responder for Scripted {
    fn predict(&mut self, _prompt: &Prompt) -> (Duration, Result<Prediction, LlmFailure>) {
        let mut p = if self.calls == 0 {
            Prediction::certain(&Mode::TRANSLATE)
        } else {
            self.answer.clone()
        };
        self.calls += 1;
        p.latency = ms(LATENCY);
        (ms(LATENCY), Ok(p))
    }
    fn write_rules(&mut self, _prompt: &Prompt) -> (Duration, Result<String, LlmFailure>) {
        (ms(LATENCY), Ok("1. A rule.".into()))
    }
}

/// Up: `up` with probability `p_up` (the rest on Pitch up); Left: Yaw left, certain.
fn answer(up: Action, p_up: f64) -> Prediction {
    let mut p = Prediction::default();
    p.distributions[Direction::Up.index()] = Some(vec![
        (Action::MoveForward, 0.0),
        (up, p_up),
        (Action::PitchUp, 1.0 - p_up),
        (Action::OpenGripper, 0.0),
    ]);
    p.set_certain(Action::YawLeft);
    p
}

fn config(early: bool) -> Config {
    let mut c = Config::default();
    c.control.early_switch = early;
    c
}

/// LAMS on water pouring with `method`, answered by `answer`; started, its start mode in.
fn rig_with(config: &Config, method: Method, answer: Prediction) -> Lockstep {
    let responder = Box::new(Scripted { answer, calls: 0 });
    let mut rig = common::water_pouring(config, method, responder);
    rig.send(Event::Start);
    rig.advance(ms(LATENCY + 100));
    assert_eq!(rig.session.mode(), Mode::TRANSLATE);
    rig
}

fn rig(early: bool, answer: Prediction) -> Lockstep {
    rig_with(&config(early), Method::Lams, answer)
}

/// Drives left (Move left) for half a second, lets go; returns when the arm stopped.
fn drive_left(rig: &mut Lockstep) -> Duration {
    rig.hold(PAD, Stick::new(-1.0, 0.0), ms(500));
    rig.hold(PAD, Stick::NEUTRAL, ms(20));
    common::last_neutral_stop(&rig.io.logs)
}

/// Every automatic change of `d` after `after`: when, by whom, early or not.
fn changes(rig: &Lockstep, d: Direction, after: Duration) -> Vec<(Duration, Initiator, bool)> {
    rig.io
        .logs
        .iter()
        .filter_map(|r| match r {
            LogRecord::ModeChange {
                at_ms,
                directions,
                initiator,
                early,
                ..
            } if directions.contains(&d) && ms(*at_ms) > after => {
                Some((ms(*at_ms), *initiator, *early))
            }
            _ => None,
        })
        .collect()
}

#[test]
fn idle_directions_switch_early_and_the_driven_one_waits_for_the_mark() {
    let mut rig = rig(true, answer(Action::MoveUp, 0.9));
    let stop = drive_left(&mut rig);
    rig.hold(PAD, Stick::NEUTRAL, ms(400));
    // The experimenter's view marks the early change while it is highlighted.
    let h = rig.session.view().highlights[Direction::Up.index()];
    assert!(h.is_some_and(|h| h.early), "{h:?}");
    let h = rig.session.view().for_participant().highlights[Direction::Up.index()];
    assert!(
        h.is_some_and(|h| !h.early),
        "the participant's view does not tell"
    );
    rig.hold(PAD, Stick::NEUTRAL, ms(1600));
    // Up was idle: Move up as soon as the 300 ms settle had passed (the answer was in at
    // 200 + 100 ms), marked early.
    let up = changes(&rig, Direction::Up, stop);
    assert_eq!(up.len(), 1, "{up:?}");
    let (at, by, early) = up[0];
    assert!(early && by == Initiator::Llm, "{up:?}");
    assert!(
        at >= stop + ms(300) && at <= stop + ms(320),
        "{:?}",
        at - stop
    );
    // Left was just driven: Yaw left at the 1.5 s mark, as published.
    let left = changes(&rig, Direction::Left, stop);
    assert_eq!(left.len(), 1, "{left:?}");
    let (at, _, early) = left[0];
    assert!(!early);
    assert!(
        at >= stop + ms(1500) && at <= stop + ms(1520),
        "{:?}",
        at - stop
    );
    assert_eq!(rig.session.mode().get(Direction::Up), Some(Action::MoveUp));
    assert_eq!(
        rig.session.mode().get(Direction::Left),
        Some(Action::YawLeft)
    );
    assert_eq!(rig.session.switches(), 0, "no manual switch");
}

#[test]
fn an_unsure_prediction_waits_for_the_mark() {
    // 0.6 against 0.4: under the 0.7 probability and the 0.4 margin.
    let mut rig = rig(true, answer(Action::MoveUp, 0.6));
    let stop = drive_left(&mut rig);
    rig.hold(PAD, Stick::NEUTRAL, ms(2000));
    let up = changes(&rig, Direction::Up, stop);
    assert_eq!(up.len(), 1, "{up:?}");
    let (at, _, early) = up[0];
    assert!(!early && at >= stop + ms(1500), "{up:?}");
}

#[test]
fn switched_off_everything_waits_for_the_mark() {
    let mut rig = rig(false, answer(Action::MoveUp, 0.9));
    let stop = drive_left(&mut rig);
    rig.hold(PAD, Stick::NEUTRAL, ms(2000));
    for d in [Direction::Up, Direction::Left] {
        let c = changes(&rig, d, stop);
        assert_eq!(c.len(), 1, "{d}: {c:?}");
        assert!(!c[0].2 && c[0].0 >= stop + ms(1500), "{d}: {c:?}");
    }
}

#[test]
fn a_dpad_press_during_the_settle_keeps_the_mode_as_today() {
    let mut rig = rig(true, answer(Action::MoveUp, 0.9));
    let stop = drive_left(&mut rig);
    // 100 ms into the rest, before the answer and the settle: the user adjusts by hand.
    rig.hold(PAD, Stick::NEUTRAL, ms(80));
    rig.send(Event::DPad(Direction::Right));
    rig.hold(PAD, Stick::NEUTRAL, ms(2000));
    assert!(changes(&rig, Direction::Up, stop).is_empty());
    let left = changes(&rig, Direction::Left, stop);
    assert!(left.is_empty(), "{left:?}");
    assert_eq!(
        rig.session.mode().get(Direction::Up),
        Some(Action::MoveForward)
    );
}

#[test]
fn pushing_a_just_switched_direction_uses_the_new_action_and_a_correction_after_it_counts() {
    let mut rig = rig(true, answer(Action::MoveUp, 0.9));
    drive_left(&mut rig);
    rig.hold(PAD, Stick::NEUTRAL, ms(400));
    assert_eq!(rig.session.mode().get(Direction::Up), Some(Action::MoveUp));
    // The user takes the new action at once, before the mark: the arm goes up.
    let z0 = rig.session.arm_state().unwrap().pose.position_cm().z;
    rig.hold(PAD, Stick::new(0.0, 1.0), ms(400));
    let z1 = rig.session.arm_state().unwrap().pose.position_cm().z;
    assert!(z1 > z0 + 1.0, "moved up: {z0} → {z1}");
    assert_eq!(rig.session.switches(), 0, "using it is not a correction");
    // That push left the state: the driven direction's change (Yaw left) never came.
    assert_eq!(
        rig.session.mode().get(Direction::Left),
        Some(Action::MoveLeft)
    );
    // Now the user corrects Up by hand (Move up → Pitch up) and uses it: one manual switch.
    rig.hold(PAD, Stick::NEUTRAL, ms(100));
    rig.send(Event::DPad(Direction::Up));
    rig.hold(PAD, Stick::new(0.0, 1.0), ms(200));
    assert_eq!(rig.session.switches(), 1);
    assert!(rig.io.logs.iter().any(|r| matches!(r,
        LogRecord::ManualSwitches { directions, .. } if directions == &[Direction::Up])));
}

#[test]
fn methods_that_decide_at_once_are_unaffected() {
    // Grouped Mapping and the heuristic never ask an LLM at a pause: with early switching on
    // a trial runs as with it off, record for record.
    for method in [Method::Grouped, Method::Heuristic] {
        let run = |early: bool| {
            let mut rig = rig_with(&config(early), method, answer(Action::MoveUp, 0.9));
            drive_left(&mut rig);
            rig.hold(PAD, Stick::NEUTRAL, ms(2000));
            rig.send(Event::CycleGroup);
            rig.hold(PAD, Stick::new(0.0, 1.0), ms(300));
            rig.hold(PAD, Stick::NEUTRAL, ms(2000));
            rig.io.logs
        };
        assert_eq!(run(true), run(false), "{method}");
    }
}
