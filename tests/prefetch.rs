//! When predictions are asked and applied, in virtual time: with prefetch a slow answer
//! costs nothing visible at the pause mark; without it the user waits for the call; answers
//! for a state the user has left are dropped; identical prompts are not asked twice.

use lams::core::prompt::Prompt;
use lams::core::selection::Prediction;
use lams::core::task::Task;
use lams::core::{Action, Direction, Initiator, Mode, Stick};
use lams::session::methods::{self, Method, MethodSetup};
use lams::session::{Event, InputSource, LlmFailure, LogRecord, Setup};
use lams::sim::lockstep::{Lockstep, Responder};
use lams::store::config::Config;
use std::time::Duration;

mod common;

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

/// Answers the first mode request (task start) with the start mode and every later one with
/// "Up: Move up", after `latency`.
struct Slow {
    latency: Duration,
    calls: usize,
}

impl Responder for Slow {
    fn predict(&mut self, _prompt: &Prompt) -> (Duration, Result<Prediction, LlmFailure>) {
        let mut m = Mode::TRANSLATE;
        if self.calls > 0 {
            m.set(Direction::Up, Some(Action::MoveUp));
        }
        self.calls += 1;
        let mut p = Prediction::certain(&m);
        p.latency = self.latency;
        (self.latency, Ok(p))
    }
    fn write_rules(&mut self, _prompt: &Prompt) -> (Duration, Result<String, LlmFailure>) {
        (self.latency, Ok("1. A rule.".into()))
    }
}

fn rig(prefetch: bool, latency: u64) -> Lockstep {
    let mut config = Config::default();
    config.control.prefetch = prefetch;
    // The published timing: every change at the mark (early switching: tests/early_switch.rs).
    config.control.early_switch = false;
    let task = Task::load("water-pouring", None).unwrap();
    let slow = Slow {
        latency: ms(latency),
        calls: 0,
    };
    started(task, &config, Box::new(slow), latency)
}

/// LAMS on `task`, layout 0, answered by `responder` in `latency`; started, and its task-start
/// answer come and gone.
fn started(task: Task, config: &Config, responder: Box<dyn Responder>, latency: u64) -> Lockstep {
    let setup = Setup {
        trial: Some(1),
        ..Setup::new(task, 0, config)
    };
    let method = methods::method(Method::Lams, &MethodSetup::default()).unwrap();
    let mut rig = Lockstep::simulated(setup, method, config)
        .unwrap()
        .with_responder(responder);
    rig.send(Event::Start);
    rig.advance(ms(latency + 100));
    rig
}

const PAD: InputSource = InputSource::Gamepad;

/// Moves left for a second (a new state), then lets go; returns the release time.
fn move_and_release(rig: &mut Lockstep) -> Duration {
    rig.hold(PAD, Stick::new(-1.0, 0.0), ms(1000));
    rig.hold(PAD, Stick::NEUTRAL, ms(20));
    stop_time(rig)
}

fn stop_time(rig: &Lockstep) -> Duration {
    common::last_neutral_stop(&rig.io.logs)
}

fn up_switched_at(rig: &Lockstep) -> Option<Duration> {
    rig.io.logs.iter().find_map(|r| match r {
        LogRecord::ModeChange {
            at_ms,
            directions,
            initiator: Initiator::Llm,
            ..
        } if directions.contains(&Direction::Up) => Some(ms(*at_ms)),
        _ => None,
    })
}

fn mode_requests(rig: &Lockstep) -> Vec<Duration> {
    rig.io
        .logs
        .iter()
        .filter_map(|r| match r {
            LogRecord::LlmRequest {
                at_ms,
                kind: lams::session::RequestKind::Mode,
                ..
            } => Some(ms(*at_ms)),
            _ => None,
        })
        .collect()
}

#[test]
fn with_prefetch_an_800_ms_answer_is_applied_at_the_pause_mark() {
    let mut rig = rig(true, 800);
    let released = move_and_release(&mut rig);
    rig.hold(PAD, Stick::NEUTRAL, ms(2500));
    let asked = *mode_requests(&rig).last().unwrap();
    assert_eq!(asked - released, ms(200), "asked once the stick settled");
    let applied = up_switched_at(&rig).expect("the answer was applied");
    let late = applied - (released + ms(1500));
    assert!(
        late <= ms(20),
        "applied {late:?} after the 1.5 s mark (one control period at most)"
    );
}

#[test]
fn without_prefetch_the_user_waits_for_the_call() {
    let mut rig = rig(false, 800);
    let released = move_and_release(&mut rig);
    rig.hold(PAD, Stick::NEUTRAL, ms(3000));
    let asked = *mode_requests(&rig).last().unwrap();
    assert!(asked - released >= ms(1500) && asked - released <= ms(1520));
    let applied = up_switched_at(&rig).unwrap();
    let late = applied - (released + ms(1500));
    assert!(late >= ms(800) && late <= ms(820), "{late:?}");
}

#[test]
fn a_pause_mark_counts_as_ready_only_when_the_answer_is_in_by_50_ms_after_it() {
    use lams::session::MarkCounts;
    let at_the_mark = |latency: u64| {
        let mut rig = rig(true, latency);
        move_and_release(&mut rig);
        rig.hold(PAD, Stick::NEUTRAL, ms(3500));
        rig.session.marks()
    };
    // Asked 200 ms after the stick settled: 1300 ms is in at the mark, 1340 ms 40 ms after it
    // (within the tolerance), 1400 ms 100 ms after it.
    assert_eq!(
        at_the_mark(800),
        MarkCounts {
            reached: 1,
            ready: 1
        }
    );
    assert_eq!(
        at_the_mark(1340),
        MarkCounts {
            reached: 1,
            ready: 1
        }
    );
    assert_eq!(
        at_the_mark(1400),
        MarkCounts {
            reached: 1,
            ready: 0
        }
    );
    // Without prefetch the call starts at the mark: any real latency misses it.
    let mut late = rig(false, 800);
    move_and_release(&mut late);
    late.hold(PAD, Stick::NEUTRAL, ms(3500));
    assert_eq!(
        late.session.marks(),
        MarkCounts {
            reached: 1,
            ready: 0
        }
    );
    // A mark the user did not wait for is not counted.
    let mut moved = rig(true, 1400);
    move_and_release(&mut moved);
    moved.hold(PAD, Stick::NEUTRAL, ms(600));
    moved.hold(PAD, Stick::new(-1.0, 0.0), ms(1500));
    assert_eq!(moved.session.marks().reached, 0);
}

#[test]
fn an_answer_for_a_state_the_user_left_is_dropped() {
    let mut rig = rig(true, 800);
    move_and_release(&mut rig);
    // The user moves again before the answer is due: the request is cancelled.
    rig.hold(PAD, Stick::NEUTRAL, ms(600));
    rig.hold(PAD, Stick::new(-1.0, 0.0), ms(200));
    assert_eq!(up_switched_at(&rig), None);
    assert_eq!(
        rig.session.mode().get(Direction::Up),
        Some(Action::MoveForward)
    );
    // A D-pad press while waiting cancels too.
    rig.hold(PAD, Stick::NEUTRAL, ms(400));
    rig.send(Event::DPad(Direction::Left));
    rig.hold(PAD, Stick::NEUTRAL, ms(2000));
    assert_eq!(up_switched_at(&rig), None);
}

#[test]
fn an_identical_prompt_is_served_from_the_cache() {
    let mut rig = rig(true, 300);
    let before = mode_requests(&rig).len();
    // A tiny nudge does not change the grounded state: the same prompt.
    rig.hold(PAD, Stick::new(0.2, 0.0), ms(60));
    rig.hold(PAD, Stick::NEUTRAL, ms(2000));
    if mode_requests(&rig).len() != before {
        let p: Vec<_> = rig.io.prompts.iter().map(|(_, p)| p.user.clone()).collect();
        panic!("asked again: {p:#?}");
    }
    // The cached answer (the start mode) stands.
    assert_eq!(rig.session.mode(), Mode::TRANSLATE);
}

#[test]
fn rules_edited_by_the_experimenter_are_in_the_next_prompt_and_saved() {
    use lams::session::Command;
    let mut rig = rig(true, 100);
    rig.send(Event::Experimenter(Command::SetRules(vec![
        "  Pitch up before grasping the bottle.  ".into(),
        String::new(),
    ])));
    assert_eq!(
        rig.session.view().rules,
        vec!["Pitch up before grasping the bottle.".to_string()]
    );
    assert_eq!(
        rig.io.saved.last().unwrap().rules,
        vec!["Pitch up before grasping the bottle.".to_string()]
    );
    move_and_release(&mut rig);
    rig.hold(PAD, Stick::NEUTRAL, ms(1000));
    let (_, last) = rig.io.prompts.last().unwrap();
    assert!(
        last.system
            .contains("1. Pitch up before grasping the bottle."),
        "{}",
        last.system
    );
}

/// Answers the task-start request with a mode whose Down closes the gripper; every later one
/// puts 0.6 on Close gripper and 0.4 on Move down, so right after the user closed the gripper
/// the second choice, Move down, is taken.
struct AfterGrasp {
    latency: Duration,
    calls: usize,
}

impl Responder for AfterGrasp {
    fn predict(&mut self, _prompt: &Prompt) -> (Duration, Result<Prediction, LlmFailure>) {
        let mut p = if self.calls == 0 {
            let mut m = Mode::TRANSLATE;
            m.set(Direction::Down, Some(Action::CloseGripper));
            Prediction::certain(&m)
        } else {
            let mut p = Prediction::default();
            p.distributions[Direction::Down.index()] = Some(vec![
                (Action::MoveBackward, 0.0),
                (Action::MoveDown, 0.4),
                (Action::PitchDown, 0.0),
                (Action::CloseGripper, 0.6),
            ]);
            p
        };
        self.calls += 1;
        p.latency = self.latency;
        (self.latency, Ok(p))
    }
    fn write_rules(&mut self, _prompt: &Prompt) -> (Duration, Result<String, LlmFailure>) {
        (self.latency, Ok("1. A rule.".into()))
    }
}

/// LAMS on the simulated arm, which starts with the gripper open around the bottle cap
/// (layout 0); the task-start answer (Down: Close gripper) has come.
fn rig_at_the_cap(latency: u64) -> Lockstep {
    rig_at_the_cap_with(latency, &Config::default())
}

fn rig_at_the_cap_with(latency: u64, config: &Config) -> Lockstep {
    let mut task = Task::load("water-pouring", None).unwrap();
    let scene = task.scene(0).unwrap();
    let cap = scene
        .objects()
        .iter()
        .find(|o| o.name == "bottle cap")
        .unwrap()
        .pose;
    task.start.0.translation = cap.0.translation;
    let answers = AfterGrasp {
        latency: ms(latency),
        calls: 0,
    };
    let rig = started(task, config, Box::new(answers), latency);
    assert_eq!(
        rig.session.mode().get(Direction::Down),
        Some(Action::CloseGripper)
    );
    rig
}

/// Closes the gripper on the cap with the stick held down — the grasp comes while the gripper
/// is still closing — then lets go.
fn close_on_the_cap(rig: &mut Lockstep) {
    let down = Stick::new(0.0, -1.0);
    assert!(rig.hold_until(PAD, down, ms(3000), |s| s.scene().held().is_some()));
    rig.hold(PAD, down, ms(600));
    assert!(rig.session.is_moving(), "the grasp came while moving");
    rig.hold(PAD, Stick::NEUTRAL, ms(20));
}

fn triggers(rig: &Lockstep) -> Vec<lams::session::Trigger> {
    rig.io
        .logs
        .iter()
        .filter_map(|r| match r {
            LogRecord::Trigger { trigger, .. } => Some(trigger.clone()),
            _ => None,
        })
        .collect()
}

#[test]
fn a_grasp_while_closing_the_gripper_and_the_rest_after_it_ask_for_one_mode() {
    use lams::session::Trigger;
    let mut rig = rig_at_the_cap(800);
    let before = mode_requests(&rig).len();
    close_on_the_cap(&mut rig);
    rig.hold(PAD, Stick::NEUTRAL, ms(3000));
    assert_eq!(
        mode_requests(&rig).len(),
        before + 1,
        "one call for the grasp and the rest after it; triggers: {:?}",
        triggers(&rig)
    );
    assert_eq!(
        triggers(&rig)[1..],
        [Trigger::Grasp {
            object: "bottle cap".into()
        }]
    );
    // Its answer came: the second choice, as the user had just closed the gripper.
    assert_eq!(
        rig.session.mode().get(Direction::Down),
        Some(Action::MoveDown)
    );
    // A new movement, and its pause asks again as usual.
    rig.hold(PAD, Stick::new(-1.0, 0.0), ms(500));
    rig.hold(PAD, Stick::NEUTRAL, ms(2500));
    assert_eq!(mode_requests(&rig).len(), before + 2);
    assert_eq!(triggers(&rig).last(), Some(&Trigger::Pause));
}

#[test]
fn the_second_choice_made_at_a_grasp_is_not_overwritten_by_the_pause() {
    the_second_choice_at_a_grasp_stands(&Config::default());
}

#[test]
fn early_switching_leaves_the_grasps_answer_as_it_was() {
    // The grasp's answer is applied when it comes (no mark to wait for), so early switching
    // has nothing to hurry: the same changes, none of them early.
    let mut config = Config::default();
    config.control.early_switch = true;
    let rig = the_second_choice_at_a_grasp_stands(&config);
    assert!(
        !rig.io
            .logs
            .iter()
            .any(|r| matches!(r, LogRecord::ModeChange { early: true, .. }))
    );
}

fn the_second_choice_at_a_grasp_stands(config: &Config) -> Lockstep {
    // A fast answer: in by the time the stick is let go.
    let mut rig = rig_at_the_cap_with(50, config);
    close_on_the_cap(&mut rig);
    rig.hold(PAD, Stick::NEUTRAL, ms(3000));
    assert_eq!(
        rig.session.mode().get(Direction::Down),
        Some(Action::MoveDown)
    );
    let down_changes: Vec<Initiator> = rig
        .io
        .logs
        .iter()
        .filter_map(|r| match r {
            LogRecord::ModeChange {
                directions,
                initiator,
                ..
            } if directions.contains(&Direction::Down) => Some(*initiator),
            _ => None,
        })
        .collect();
    assert_eq!(down_changes, [Initiator::Llm, Initiator::SecondChoice]);
    rig
}

#[test]
fn a_grasp_marked_at_rest_takes_the_place_of_that_rests_pause() {
    use lams::session::{Command, Trigger};
    let mut rig = rig(true, 800);
    let before = mode_requests(&rig).len();
    move_and_release(&mut rig);
    rig.hold(PAD, Stick::NEUTRAL, ms(100));
    rig.send(Event::Experimenter(Command::MarkGrasp));
    rig.hold(PAD, Stick::NEUTRAL, ms(3000));
    assert_eq!(
        mode_requests(&rig).len(),
        before + 1,
        "triggers: {:?}",
        triggers(&rig)
    );
    assert!(matches!(triggers(&rig).last(), Some(Trigger::Grasp { .. })));
    assert!(
        up_switched_at(&rig).is_some(),
        "the grasp's answer was applied"
    );
    // Later in the same rest, a release is a trigger of its own.
    rig.send(Event::Experimenter(Command::MarkRelease));
    rig.hold(PAD, Stick::NEUTRAL, ms(1000));
    assert_eq!(mode_requests(&rig).len(), before + 2);
    assert!(matches!(
        triggers(&rig).last(),
        Some(Trigger::Release { .. })
    ));
}
