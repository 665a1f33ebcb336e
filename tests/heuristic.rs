//! The heuristic baseline: the subtasks declared in the task files switch the mode at their
//! kinematic events, in both study tasks, and bad subtask declarations are clear errors.

use lams::core::scene::Scene;
use lams::core::task::Task;
use lams::core::{Action, Direction, Initiator, Mode, Stick};
use lams::session::methods::{self, Context, Decision, Method, MethodSetup, ModeSwitcher, Trigger};
use lams::session::{Command, Effect, Event, InputSource, LogRecord, Session, Setup};
use lams::sim::lockstep::Lockstep;
use lams::store::config::Config;
use std::time::Duration;

fn heuristic(task: &Task) -> Box<dyn ModeSwitcher> {
    let setup = MethodSetup {
        subtasks: task.subtasks.clone(),
        ..MethodSetup::default()
    };
    methods::method(Method::Heuristic, &setup).unwrap()
}

fn mode(up: Action, down: Action, left: Action, right: Action) -> Mode {
    Mode::new(up, down, left, right).unwrap()
}

/// Feeds `triggers` and returns the mode after each (None: kept).
fn replay(task: &Task, triggers: &[Trigger]) -> (Mode, Vec<Option<Mode>>) {
    let mut h = heuristic(task);
    let scene: Scene = task.scene(0).unwrap();
    let start = h.start_mode();
    let mut current = start;
    let mut out = Vec::new();
    for t in triggers {
        let cx = Context {
            now: Duration::ZERO,
            task,
            scene: &scene,
            arm: None,
            mode: &current,
            last_executed: &[None; 4],
        };
        match h.on_trigger(&cx, t) {
            Decision::Switch { mode, initiators } => {
                assert!(initiators.iter().all(|i| *i == Initiator::Heuristic));
                current = mode;
                out.push(Some(mode));
            }
            Decision::Keep => out.push(None),
            other => panic!("the heuristic asks no LLM: {other:?}"),
        }
    }
    (start, out)
}

fn grasp(o: &str) -> Trigger {
    Trigger::Grasp { object: o.into() }
}

fn release(o: &str) -> Trigger {
    Trigger::Release {
        object: o.into(),
        dropped: false,
    }
}

#[test]
fn water_pouring_switches_at_each_declared_event() {
    use Action::*;
    let task = Task::load("water-pouring", None).unwrap();
    let (start, modes) = replay(
        &task,
        &[
            Trigger::TaskStart,
            Trigger::Pause,
            grasp("bottle"), // not the cap: the first step goes on
            grasp("bottle cap"),
            release("bottle cap"),
            grasp("bottle"),
            release("bottle"),
            Trigger::Pause,
        ],
    );
    assert_eq!(start, mode(MoveForward, MoveBackward, MoveLeft, MoveRight));
    assert_eq!(modes[..3], [None, None, None]);
    assert_eq!(modes[3], Some(mode(MoveUp, MoveDown, MoveLeft, MoveRight)));
    assert_eq!(modes[4], Some(mode(PitchUp, MoveDown, MoveLeft, MoveRight)));
    assert_eq!(modes[5], Some(mode(MoveUp, MoveDown, RollLeft, RollRight)));
    // The last step lasts to the end.
    assert_eq!(modes[6..], [None, None]);
}

#[test]
fn book_storage_switches_at_each_declared_event() {
    use Action::*;
    let task = Task::load("book-storage", None).unwrap();
    let (start, modes) = replay(
        &task,
        &[
            Trigger::TaskStart,
            release("book"),
            grasp("book"),
            Trigger::Pause,
            release("book"),
        ],
    );
    assert_eq!(start, mode(MoveForward, MoveDown, RollLeft, RollRight));
    assert_eq!(
        modes[..2],
        [None, None],
        "letting go before grasping ends nothing"
    );
    assert_eq!(modes[2], Some(mode(PitchUp, MoveDown, YawLeft, YawRight)));
    assert_eq!(modes[3], None);
    assert_eq!(
        modes[4],
        Some(mode(MoveForward, MoveBackward, MoveLeft, MoveRight))
    );
}

#[test]
fn grasping_the_cap_on_the_simulated_arm_switches_to_the_lifting_mode() {
    let config = Config::default();
    let task = Task::load("water-pouring", None).unwrap();
    let h = heuristic(&task);
    let mut rig = Lockstep::simulated(Setup::new(task, 0, &config), h, &config).unwrap();
    rig.send(Event::Start);
    let s = InputSource::Script;
    let ms = Duration::from_millis;
    rig.advance(ms(20));
    let cap = rig
        .session
        .scene()
        .object("bottle cap")
        .unwrap()
        .pose
        .position_cm();
    let pos = |ss: &Session| ss.arm_state().unwrap().pose.position_cm();
    assert!(
        rig.hold_until(s, Stick::new(0.0, 1.0), ms(5000), |ss| pos(ss).x
            >= cap.x - 0.2)
    );
    assert!(
        rig.hold_until(s, Stick::new(-1.0, 0.0), ms(5000), |ss| pos(ss).y
            >= cap.y - 0.2)
    );
    rig.hold(s, Stick::NEUTRAL, ms(100));
    rig.send(Event::DPad(Direction::Down));
    assert!(
        rig.hold_until(s, Stick::new(0.0, -1.0), ms(5000), |ss| pos(ss).z
            <= cap.z + 0.2)
    );
    for _ in 0..2 {
        rig.hold(s, Stick::NEUTRAL, ms(600));
        rig.send(Event::DPad(Direction::Down));
    }
    assert_eq!(
        rig.session.mode().get(Direction::Down),
        Some(Action::CloseGripper)
    );
    assert!(rig.hold_until(s, Stick::new(0.0, -1.0), ms(6000), |ss| {
        ss.scene().held().is_some()
    }));
    // The grasp comes while the stick still closes the gripper: the mode under the held stick
    // stays as it is (Down would otherwise move the arm down) until the stick is let go.
    rig.hold(s, Stick::new(0.0, -1.0), ms(400));
    assert!(rig.session.is_moving());
    assert_eq!(
        rig.session.mode().get(Direction::Down),
        Some(Action::CloseGripper)
    );
    rig.hold(s, Stick::NEUTRAL, ms(100));
    assert_eq!(
        rig.session.scene().held().map(|o| o.name.as_str()),
        Some("bottle cap")
    );
    // The grasp ended the first step: the heuristic set the lifting mode.
    assert_eq!(rig.session.mode().get(Direction::Up), Some(Action::MoveUp));
    assert_eq!(
        rig.session.mode().get(Direction::Down),
        Some(Action::MoveDown)
    );
    assert!(rig.io.logs.iter().any(|r| matches!(
        r,
        LogRecord::ModeChange {
            initiator: Initiator::Heuristic,
            ..
        }
    )));
    // The user's own corrections before it: Down to Move down (counted at the push down),
    // then on to Close gripper (counted at the push that closed it).
    assert_eq!(rig.session.switches(), 2);
}

#[test]
fn bad_subtasks_are_clear_errors() {
    let base = std::fs::read_to_string(format!(
        "{}/tasks/water-pouring.toml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let cases = [
        (
            "up = \"move-forward\", down = \"move-backward\"",
            "up = \"move-left\", down = \"move-backward\"",
            "not an action of the up direction",
        ),
        (
            "until = { event = \"grasp\", object = \"bottle cap\" }",
            "until = { event = \"grasp\", object = \"cup\" }",
            "\"cup\", which is not a declared object",
        ),
        (
            "until = { event = \"release\", object = \"bottle cap\" }",
            "",
            "only the last subtask may last to the end",
        ),
        (
            "until = { event = \"grasp\", object = \"bottle\" }",
            "until = { event = \"squeeze\" }",
            "unknown variant",
        ),
    ];
    for (from, to, want) in cases {
        let text = base.replacen(from, to, 1);
        assert_ne!(text, base, "{from}");
        let e = Task::parse(&text, "w.toml").unwrap_err().to_string();
        assert!(e.contains(want), "{e}");
        assert!(e.starts_with("w.toml:"), "names the file and line: {e}");
    }
    // Without subtasks the heuristic says why it cannot run.
    let task = Task::load("water-pouring", None).unwrap();
    let e = methods::method(Method::Heuristic, &MethodSetup::default())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("needs subtasks"), "{e}");
    assert!(!task.subtasks.is_empty());
}

#[test]
fn the_plan_shows_in_the_rule_panel_but_is_not_offered_as_rules_to_edit() {
    let config = Config::default();
    let task = Task::load("water-pouring", None).unwrap();
    let h = heuristic(&task);
    let mut session = Session::new(Setup::new(task.clone(), 0, &config), h).unwrap();
    session.handle(Event::Start);
    let panel = session.view().rules;
    assert_eq!(panel.len(), task.subtasks.len());
    assert!(panel[0].starts_with('▶'), "{panel:?}");
    assert_eq!(session.editable_rules(), None);
    // An edit is refused, and said so.
    let fx = session.handle(Event::Experimenter(Command::SetRules(vec![
        "A rule.".into(),
    ])));
    assert!(fx.iter().any(|e| matches!(e,
        Effect::Log(LogRecord::Notice { message, .. })
            if message == "The heuristic method has no rules to edit")));
    assert_eq!(session.view().rules, panel);
    // LAMS has rules to edit, none yet.
    let lams = methods::method(Method::Lams, &MethodSetup::default()).unwrap();
    let session = Session::new(Setup::new(task, 0, &config), lams).unwrap();
    assert_eq!(session.editable_rules(), Some(vec![]));
}
