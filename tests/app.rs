//! The whole terminal app as the experimenter drives it, like gitui's whole-app test: the app
//! built on a fixed-size `TestBackend`, fed key presses, its screen snapshotted after steps and
//! the session events it produced asserted. A stand-in session takes the events in (the
//! e-stop shows as E-STOP, a notice on the status line), so the snapshots show what the app
//! draws over a known view: the help, the blind view, the rule editor.
//!
//! No terminal, no tokio, no arm: the app is pure.

mod support;

use std::path::Path;
use std::time::Duration;

use crossterm::event::{KeyCode, KeyEvent, KeyEventKind, KeyModifiers};
use lams::core::Stick;
use lams::core::learning::{Example, Learning};
use lams::session::view::{MotionState, Notice, NoticeKind, View};
use lams::session::{Command, Event, StopOrigin};
use lams::store::config::Keyboard;
use lams::store::learning;
use lams::tui::Theme;
use lams::tui::app::{App, SessionFacts};
use ratatui::Terminal;
use ratatui::backend::TestBackend;

const W: u16 = 80;
const H: u16 = 24;

/// The fixture's three water-pouring rules and two examples.
fn water_learning() -> Learning {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = learning::path(dir.path(), "P01", "water-pouring");
    std::fs::create_dir_all(path.parent().expect("parent")).expect("mkdir");
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/rules/water-pouring.json"),
        &path,
    )
    .expect("copy fixture");
    learning::load(&path, "water-pouring").expect("the fixture is a valid rule file")
}

/// A stand-in for the session: it answers what the app asks and takes in the events the app
/// produces the way the screen shows them.
struct Trial {
    view: View,
    started: bool,
    /// `None`: the method has no rules to edit.
    rules: Option<Vec<String>>,
    examples: Vec<Example>,
}

impl SessionFacts for Trial {
    fn view(&self) -> View {
        self.view.clone()
    }
    fn started(&self) -> bool {
        self.started
    }
    fn holding(&self) -> bool {
        self.view.held.is_some()
    }
    fn editable_rules(&self) -> Option<Vec<String>> {
        self.rules.clone()
    }
    fn examples(&self) -> Vec<Example> {
        self.examples.clone()
    }
}

impl Trial {
    /// A notice as the session tells it: on the experimenter's status line, and on the
    /// participant's when they may read it.
    fn notice(&mut self, kind: NoticeKind, text: &str) {
        let notice = Notice::new(kind, text);
        if let Some(shown) = notice.for_participant() {
            self.view.participant_message = Some(shown);
        }
        self.view.message = Some(notice);
    }

    fn take(&mut self, events: &[Event]) {
        for event in events {
            match event {
                Event::EStop(_) => self.view.motion = MotionState::EStop,
                Event::ReleaseStop(_) => self.view.motion = MotionState::Idle,
                Event::Start => {
                    self.started = true;
                    self.notice(NoticeKind::Task, "Trial started");
                }
                Event::Experimenter(Command::EndTrial) => {
                    self.notice(NoticeKind::Task, "Trial ended");
                }
                Event::Experimenter(Command::SetRules(rules)) => {
                    self.rules = Some(rules.clone());
                    self.view.rules = rules.clone();
                    self.notice(NoticeKind::Method, "Rules saved");
                }
                Event::Notice(text) => self.notice(NoticeKind::Experimenter, text),
                _ => {}
            }
        }
    }
}

struct Harness {
    app: App,
    trial: Trial,
    theme: Theme,
    now: Duration,
}

impl Harness {
    /// The water-pouring screen, the trial started, a method with the fixture's rules.
    fn new() -> Harness {
        let l = water_learning();
        Harness::with_rules(Some(l.rules), l.examples)
    }

    fn with_rules(rules: Option<Vec<String>>, examples: Vec<Example>) -> Harness {
        let mut view = support::water_view();
        view.rules = rules.clone().unwrap_or_default();
        Harness {
            app: App::new(&Keyboard::default()),
            trial: Trial {
                view,
                started: true,
                rules,
                examples,
            },
            theme: Theme::default(),
            now: Duration::from_secs(42),
        }
    }

    /// One key event: the session events it produced (the stand-in has taken them in).
    fn key(&mut self, key: KeyEvent) -> Vec<Event> {
        self.now += Duration::from_millis(5);
        let reaction = self.app.key(key, self.now, &self.trial);
        self.trial.take(&reaction.events);
        reaction.events
    }

    fn keys(&mut self, keys: &[KeyEvent]) {
        for k in keys {
            self.key(*k);
        }
    }

    fn stick(&mut self) -> Stick {
        self.app.stick(self.now)
    }

    /// The screen's text, one line per row, trailing blanks cut.
    fn screen(&mut self) -> String {
        let mut terminal = Terminal::new(TestBackend::new(W, H)).expect("test backend");
        let (app, trial, theme) = (&mut self.app, &self.trial, &self.theme);
        terminal
            .draw(|f| app.draw(trial, theme, f))
            .expect("draw on a test backend");
        support::screen_text(terminal.backend().buffer())
    }
}

fn press(code: KeyCode) -> KeyEvent {
    KeyEvent::new(code, KeyModifiers::NONE)
}

fn ch(c: char) -> KeyEvent {
    press(KeyCode::Char(c))
}

fn ctrl(c: char) -> KeyEvent {
    KeyEvent::new(KeyCode::Char(c), KeyModifiers::CONTROL)
}

fn kind(key: KeyEvent, kind: KeyEventKind) -> KeyEvent {
    KeyEvent { kind, ..key }
}

/// The screens the experimenter can be on: the keys that lead there from the main view, and
/// what shows that the screen is up.
fn screens() -> Vec<(&'static str, Vec<KeyEvent>, &'static str)> {
    vec![
        ("main", vec![], "Switches"),
        ("help", vec![ch('?')], " Keys "),
        ("editor", vec![ch('r')], "Esc close"),
        ("typing", vec![ch('r'), ch('e')], " editing "),
        ("examples", vec![ch('r'), ch('x')], " Examples (2) "),
        (
            "reset_confirmation",
            vec![ch('r'), ch('R')],
            "Delete all 3 rules?",
        ),
        (
            "editor_key_list",
            vec![ch('r'), ch('?')],
            " Rule editor keys ",
        ),
    ]
}

/// Space, F12 and Ctrl-Space stop the arm from every screen (Space types a space while a rule
/// is typed); the stop lets go of held keys and leaves the screen as it was.
#[test]
fn the_emergency_stop_works_from_every_screen() {
    for (name, keys, shown) in screens() {
        for (stop, stop_name) in [
            (ch(' '), "Space"),
            (press(KeyCode::F(12)), "F12"),
            (ctrl(' '), "Ctrl-Space"),
        ] {
            let mut h = Harness::new();
            // The stick held by a key while the screen is reached.
            assert_eq!(h.key(ch('w')), vec![], "{name}: w");
            assert_eq!(h.stick(), Stick::new(0.0, 1.0), "{name}: w pushes up");
            h.keys(&keys);
            assert!(h.screen().contains(shown), "{name}\n{}", h.screen());
            let events = h.key(stop);
            if name == "typing" && stop_name == "Space" {
                assert_eq!(events, vec![], "{name}: Space is a space");
                h.key(ch('Z'));
                let events = h.key(press(KeyCode::Enter));
                let Some(Event::Experimenter(Command::SetRules(rules))) = events.first() else {
                    panic!("{name}: the rule is saved: {events:?}")
                };
                assert!(rules[0].ends_with("Move down. Z"), "{rules:?}");
                continue;
            }
            assert_eq!(
                events,
                vec![Event::EStop(StopOrigin::Terminal)],
                "{name}: {stop_name}"
            );
            assert_eq!(h.stick(), Stick::NEUTRAL, "{name}: {stop_name} lets go");
            let after = h.screen();
            assert!(after.contains("E-STOP"), "{name}: {stop_name}\n{after}");
            if stop_name == "F12" {
                insta::assert_snapshot!(format!("estop_{name}"), after);
            }
            assert!(
                after.contains(shown),
                "{name}: the stop keeps the screen\n{after}"
            );
        }
    }
}

/// Enter releases the stop wherever Space stops; a held key's repeat or release is no stop.
#[test]
fn enter_releases_and_only_presses_stop_in_the_main_view() {
    for (name, keys, _) in screens() {
        if name == "typing" {
            continue;
        }
        let mut h = Harness::new();
        h.keys(&keys);
        assert_eq!(
            h.key(ch(' ')),
            vec![Event::EStop(StopOrigin::Terminal)],
            "{name}"
        );
        assert_eq!(
            h.key(press(KeyCode::Enter)),
            vec![Event::ReleaseStop(StopOrigin::Terminal)],
            "{name}"
        );
        assert_eq!(
            h.key(kind(ch(' '), KeyEventKind::Release)),
            vec![],
            "{name}: a release"
        );
    }
    let mut h = Harness::new();
    assert_eq!(h.key(kind(ch(' '), KeyEventKind::Repeat)), vec![]);
    assert_eq!(
        h.key(kind(press(KeyCode::Enter), KeyEventKind::Repeat)),
        vec![]
    );
}

#[test]
fn quit_and_what_q_closes_first() {
    // From the main view q, Q and Ctrl-C quit.
    for key in [ch('q'), ch('Q'), ctrl('c')] {
        let mut h = Harness::new();
        assert_eq!(h.key(key), vec![Event::Quit], "{key:?}");
    }
    // Ctrl-C quits from every screen.
    for (name, keys, _) in screens() {
        let mut h = Harness::new();
        h.keys(&keys);
        assert_eq!(h.key(ctrl('c')), vec![Event::Quit], "{name}: Ctrl-C");
    }
    // q closes the help first, then quits.
    let mut h = Harness::new();
    h.key(ch('?'));
    assert!(h.screen().contains(" Keys "));
    assert_eq!(h.key(ch('q')), vec![]);
    let screen = h.screen();
    assert!(!screen.contains(" Keys "), "{screen}");
    insta::assert_snapshot!("q_closed_the_help", screen);
    assert_eq!(h.key(ch('q')), vec![Event::Quit]);

    // In the rule editor q closes the editor (the examples: back to the rules); in a text it
    // is a letter; at the reset question it is nothing.
    let mut h = Harness::new();
    h.key(ch('r'));
    h.key(ch('x'));
    assert_eq!(h.key(ch('q')), vec![]);
    assert!(h.screen().contains("Esc close"));
    assert_eq!(h.key(ch('q')), vec![]);
    assert!(!h.screen().contains("Esc close"));
    let mut h = Harness::new();
    h.keys(&[ch('r'), ch('a'), ch('q')]);
    assert!(h.screen().contains("›4. q"), "{}", h.screen());
    let mut h = Harness::new();
    h.keys(&[ch('r'), ch('R')]);
    assert_eq!(h.key(ch('q')), vec![]);
    assert!(h.screen().contains("Delete all 3 rules?"));
}

#[test]
fn help_toggles_and_holds_the_stick_still() {
    let mut h = Harness::new();
    h.key(ch('d'));
    assert_eq!(h.stick(), Stick::new(1.0, 0.0));
    h.key(ch('?'));
    assert_eq!(h.stick(), Stick::NEUTRAL, "opening the help lets go");
    insta::assert_snapshot!("help_open", h.screen());
    // The stick keys do nothing under the help; the D-pad and the stop still work.
    assert_eq!(h.key(press(KeyCode::Up)), vec![]);
    assert_eq!(h.key(ch('w')), vec![]);
    assert_eq!(h.stick(), Stick::NEUTRAL);
    assert_eq!(h.key(ch('i')), vec![Event::DPad(lams::core::Direction::Up)]);
    h.key(ch('?'));
    assert!(!h.screen().contains(" Keys "), "? closes it");
    h.key(ch('?'));
    h.key(press(KeyCode::Esc));
    assert!(!h.screen().contains(" Keys "), "Esc closes it");
    assert_eq!(h.key(ch('w')), vec![]);
    assert_eq!(h.stick(), Stick::new(0.0, 1.0), "the stick is back");
    // A key release (kitty protocol) ends the push at once.
    h.key(kind(ch('w'), KeyEventKind::Release));
    assert_eq!(h.stick(), Stick::NEUTRAL);
}

/// The blind view is the participant's: no method name, no rules; the task's notice stays.
/// The rule editor does not open over it (it would show the rules).
#[test]
fn the_blind_view_hides_the_method() {
    let mut h = Harness::new();
    let experimenter = h.screen();
    assert!(experimenter.contains("method manual"), "{experimenter}");
    assert!(
        experimenter.contains("1. When the gripper is open"),
        "{experimenter}"
    );
    assert_eq!(h.key(ch('b')), vec![]);
    let screen = h.screen();
    assert!(screen.contains("method hidden"), "{screen}");
    assert!(!screen.contains("manual"), "{screen}");
    assert!(!screen.contains("When the gripper"), "{screen}");
    assert!(screen.contains("› Grasped the bottle cap"), "{screen}");
    insta::assert_snapshot!("blind", screen);
    assert_eq!(h.key(ch('r')), vec![]);
    assert_eq!(h.screen(), screen, "r opens no editor while blind");
    h.key(ch('B'));
    assert_eq!(h.screen(), experimenter);
    assert_eq!(h.key(ch('r')), vec![]);
    assert!(h.screen().contains("Esc close"), "r opens the editor again");
}

#[test]
fn t_starts_the_trial_then_ends_it() {
    let mut h = Harness::new();
    h.trial.started = false;
    assert_eq!(h.key(ch('t')), vec![Event::Start]);
    assert_eq!(h.key(ch('t')), vec![Event::Experimenter(Command::EndTrial)]);
    assert!(h.screen().contains("Trial ended"));
    // A repeat is not a second press.
    assert_eq!(h.key(kind(ch('t'), KeyEventKind::Repeat)), vec![]);
}

#[test]
fn the_experimenters_other_keys() {
    let mut h = Harness::new();
    assert_eq!(
        h.key(ch('g')),
        vec![Event::Experimenter(Command::MarkRelease)]
    );
    h.trial.view.held = None;
    assert_eq!(
        h.key(ch('g')),
        vec![Event::Experimenter(Command::MarkGrasp)]
    );
    assert_eq!(
        h.key(ch('0')),
        vec![Event::Experimenter(Command::ResetLayout)]
    );
    assert_eq!(h.key(ch('x')), vec![Event::CycleGroup]);
    assert_eq!(
        h.key(ch('L')),
        vec![Event::DPad(lams::core::Direction::Right)]
    );
    assert_eq!(h.key(ch('z')), vec![]);
    assert_eq!(h.key(ctrl('x')), vec![]);
}

#[test]
fn the_rule_editor_edits_the_sessions_rules() {
    let mut h = Harness::new();
    h.key(ch('a'));
    assert_eq!(h.stick(), Stick::new(-1.0, 0.0));
    assert_eq!(h.key(ch('r')), vec![]);
    assert_eq!(h.stick(), Stick::NEUTRAL, "opening the editor lets go");
    insta::assert_snapshot!("editor_open", h.screen());
    // No stick and no D-pad from the keyboard while rules are edited.
    for key in [ch('w'), ch('i'), press(KeyCode::Left), ch('l')] {
        assert_eq!(h.key(key), vec![], "{key:?}");
    }
    assert_eq!(h.stick(), Stick::NEUTRAL);

    // An edit is handed to the session.
    h.keys(&[press(KeyCode::Home), ch('e')]);
    for c in " now".chars() {
        assert_eq!(h.key(ch(c)), vec![]);
    }
    let events = h.key(press(KeyCode::Enter));
    let Some(Event::Experimenter(Command::SetRules(rules))) = events.first() else {
        panic!("the edit goes to the session: {events:?}")
    };
    assert!(rules[0].ends_with("Move down. now"), "{rules:?}");
    assert_eq!(events.len(), 1);

    // The rule writer revises the rules while the editor is open: the editor shows them.
    let mut revised = h.trial.rules.clone().expect("rules");
    revised.push("Pitch down to pour.".to_owned());
    h.trial.rules = Some(revised);
    let screen = h.screen();
    assert!(screen.contains("4. Pitch down to pour."), "{screen}");
    assert!(
        screen.contains("The rule writer revised the rules"),
        "{screen}"
    );

    assert_eq!(h.key(press(KeyCode::Esc)), vec![]);
    assert!(!h.screen().contains("Esc close"));
}

/// A method without rules (heuristic, memory) gets a notice instead of an editor that would
/// refuse every edit.
#[test]
fn r_without_rules_to_edit_says_so() {
    let mut h = Harness::with_rules(None, vec![]);
    h.key(ch('s'));
    let events = h.key(ch('r'));
    assert_eq!(
        events,
        vec![Event::Notice("This method has no rules to edit".to_owned())]
    );
    let screen = h.screen();
    assert!(!screen.contains("Esc close"), "{screen}");
    insta::assert_snapshot!("no_rules_to_edit", screen);
    // The keys still drive: the editor did not open.
    assert_eq!(h.stick(), Stick::new(0.0, -1.0));
    assert_eq!(h.key(ch('q')), vec![Event::Quit]);
}
