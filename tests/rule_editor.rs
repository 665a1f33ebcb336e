//! The rule editor as the experimenter uses it: every editing step rendered on a `TestBackend`
//! and snapshotted, the keys that must never be swallowed (the e-stop, Ctrl-C), every size
//! without a panic, edits that survive a restart, a save killed with SIGKILL at random moments
//! that never leaves a broken file, and a corrupt rule file that is reported and kept aside.

mod support;

use std::path::{Path, PathBuf};

use crossterm::event::{KeyCode, KeyEvent, KeyEventKind, KeyModifiers};
use lams::core::learning::{Example, Learning};
use lams::core::{Action, Direction};
use lams::store::learning::{self, LearningError};
use lams::tui::Theme;
use lams::tui::keymap::is_text_free_stop;
use lams::tui::rule_editor::{AppKey, EditorOutcome, RuleEditor, app_key, editor_area};
use ratatui::Terminal;
use ratatui::backend::TestBackend;
use ratatui::layout::Rect;
use ratatui::style::Modifier;

const TASK: &str = "water-pouring";

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/rules")
        .join(name)
}

/// The fixture's three rules and two examples, read through the store as the app reads them.
fn water_learning() -> Learning {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = learning::path(dir.path(), "P01", TASK);
    std::fs::create_dir_all(path.parent().expect("parent")).expect("mkdir");
    std::fs::copy(fixture("water-pouring.json"), &path).expect("copy fixture");
    learning::load(&path, TASK).expect("the fixture is a valid rule file")
}

fn editor() -> RuleEditor {
    let l = water_learning();
    RuleEditor::new(l.rules, l.examples)
}

fn press(code: KeyCode) -> KeyEvent {
    KeyEvent::new(code, KeyModifiers::NONE)
}

fn ch(c: char) -> KeyEvent {
    press(KeyCode::Char(c))
}

fn typed(editor: &mut RuleEditor, text: &str) {
    for c in text.chars() {
        assert_eq!(editor.key(ch(c)), EditorOutcome::Nothing, "typing {c:?}");
    }
}

/// The editor drawn on a whole `width`×`height` screen: its text, one line per row, and where
/// the terminal cursor is when it is shown.
fn screen(editor: &RuleEditor, width: u16, height: u16) -> String {
    let mut terminal = Terminal::new(TestBackend::new(width, height)).expect("test backend");
    terminal
        .draw(|f| editor.render(&Theme::default(), f, f.area()))
        .expect("draw");
    let backend = terminal.backend();
    let buffer = backend.buffer();
    let mut out = support::screen_text(buffer);
    if backend.cursor_visible() {
        let p = backend.cursor_position();
        let cell = &buffer[(p.x, p.y)];
        assert!(
            cell.modifier.contains(Modifier::REVERSED),
            "the cursor cell is marked for terminals that hide the cursor"
        );
        out.push_str(&format!(
            "cursor at row {}, column {} (on {:?})\n",
            p.y,
            p.x,
            cell.symbol()
        ));
    }
    out
}

const W: u16 = 60;
const H: u16 = 14;

#[test]
fn each_editing_step() {
    let mut e = editor();
    insta::assert_snapshot!("1_browse", screen(&e, W, H));

    assert_eq!(e.key(press(KeyCode::Down)), EditorOutcome::Nothing);
    assert_eq!(e.selected(), 1);
    insta::assert_snapshot!("2_select_second", screen(&e, W, H));

    // Edit in place: the cursor starts at the end; move it back over "bottle." and insert.
    assert_eq!(e.key(ch('e')), EditorOutcome::Nothing);
    assert!(e.wants_text());
    for _ in 0.."bottle.".len() {
        e.key(press(KeyCode::Left));
    }
    typed(&mut e, "water ");
    insta::assert_snapshot!("3_edit_in_place_cursor", screen(&e, W, H));

    // Home, Delete and Backspace act where the cursor is.
    e.key(press(KeyCode::Home));
    e.key(press(KeyCode::Delete));
    typed(&mut e, "W");
    e.key(press(KeyCode::End));
    e.key(press(KeyCode::Backspace));
    typed(&mut e, "!");
    let edited = "When the robot arm is holding the bottle cap, map up to Move up to lift it off \
                  the water bottle!";
    assert_eq!(
        e.key(press(KeyCode::Enter)),
        EditorOutcome::Changed(vec![
            e.rules()[0].clone(),
            edited.to_owned(),
            e.rules()[2].clone()
        ])
    );
    assert!(!e.wants_text());
    insta::assert_snapshot!("4_commit", screen(&e, W, H));

    assert_eq!(e.key(ch('a')), EditorOutcome::Nothing);
    typed(&mut e, "Use Pitch down to pour.");
    insta::assert_snapshot!("5_add_typing", screen(&e, W, H));
    let EditorOutcome::Changed(rules) = e.key(press(KeyCode::Enter)) else {
        panic!("adding a rule changes the list")
    };
    assert_eq!(rules.len(), 4);
    assert_eq!(rules[3], "Use Pitch down to pour.");
    assert_eq!(e.selected(), 3);
    insta::assert_snapshot!("6_added", screen(&e, W, H));

    e.key(press(KeyCode::Home));
    let EditorOutcome::Changed(rules) = e.key(ch('d')) else {
        panic!("deleting a rule changes the list")
    };
    assert_eq!(rules.len(), 3);
    assert!(rules[0].starts_with("When the robot arm is holding"));
    insta::assert_snapshot!("7_deleted_first", screen(&e, W, H));

    assert_eq!(e.key(ch('R')), EditorOutcome::Nothing);
    insta::assert_snapshot!("8_reset_confirmation", screen(&e, W, H));
    assert_eq!(e.key(ch('y')), EditorOutcome::Changed(vec![]));
    insta::assert_snapshot!("9_reset_done", screen(&e, W, H));

    // Undo walks back through reset, delete, add and edit.
    let EditorOutcome::Changed(rules) = e.key(ch('u')) else {
        panic!("undo restores")
    };
    assert_eq!(rules.len(), 3);
    insta::assert_snapshot!("10_undo_reset", screen(&e, W, H));
    for _ in 0..3 {
        assert!(matches!(e.key(ch('u')), EditorOutcome::Changed(_)));
    }
    assert_eq!(e.rules(), water_learning().rules);
    assert_eq!(
        e.key(ch('u')),
        EditorOutcome::Nothing,
        "nothing left to undo"
    );
    insta::assert_snapshot!("11_undo_to_the_start", screen(&e, W, H));

    assert_eq!(e.key(ch('x')), EditorOutcome::Nothing);
    insta::assert_snapshot!("12_examples", screen(&e, W, H));
    e.key(press(KeyCode::PageDown));
    insta::assert_snapshot!("13_examples_scrolled", screen(&e, W, H));
    assert_eq!(e.key(press(KeyCode::Esc)), EditorOutcome::Nothing);
    assert_eq!(e.key(press(KeyCode::Esc)), EditorOutcome::Close);
}

#[test]
fn smallest_screen_40x12() {
    let mut e = editor();
    insta::assert_snapshot!("40x12_browse", screen(&e, 40, 12));
    e.key(press(KeyCode::Down));
    e.key(ch('e'));
    e.key(press(KeyCode::Home));
    insta::assert_snapshot!("40x12_editing", screen(&e, 40, 12));
}

#[test]
fn empty_editor_says_how_rules_come() {
    let mut e = RuleEditor::new(vec![], vec![]);
    insta::assert_snapshot!("empty", screen(&e, W, H));
    // Nothing to edit, delete or reset; a message says so instead of a panic.
    for key in [ch('e'), ch('d'), ch('R'), ch('u')] {
        assert_eq!(e.key(key), EditorOutcome::Nothing);
        assert!(!e.wants_text());
    }
    e.key(ch('x'));
    insta::assert_snapshot!("empty_examples", screen(&e, W, H));
}

#[test]
fn cancel_keeps_the_rules_and_bad_text_is_refused() {
    let mut e = editor();
    let before = e.rules().to_vec();
    e.key(ch('e'));
    typed(&mut e, " more");
    assert_eq!(e.key(press(KeyCode::Esc)), EditorOutcome::Nothing);
    assert_eq!(e.rules(), before);

    // An emptied rule is not saved; the editor stays in the text.
    e.key(ch('e'));
    for _ in 0..200 {
        e.key(press(KeyCode::Backspace));
    }
    assert_eq!(e.key(press(KeyCode::Enter)), EditorOutcome::Nothing);
    assert!(e.wants_text());
    assert!(screen(&e, W, H).contains("A rule cannot be empty"));
    e.key(press(KeyCode::Esc));

    // A rule that repeats another (ignoring case and the full stop) is refused.
    e.key(ch('a'));
    typed(
        &mut e,
        "when the gripper is open above the bottle cap, map down to move down",
    );
    assert_eq!(e.key(press(KeyCode::Enter)), EditorOutcome::Nothing);
    assert!(screen(&e, W, H).contains("Rule 1 already says that"));
    e.key(press(KeyCode::Esc));

    // Reset answered with n changes nothing.
    e.key(ch('R'));
    assert_eq!(e.key(ch('n')), EditorOutcome::Nothing);
    assert_eq!(e.rules(), before);
}

/// Keys that stop the arm, in every mode of the editor.
#[test]
fn the_emergency_stop_is_never_swallowed() {
    let ctrl = |c| KeyEvent::new(KeyCode::Char(c), KeyModifiers::CONTROL);
    let always = [ctrl(' '), press(KeyCode::F(12)), ctrl('c')];
    assert!(is_text_free_stop(&ctrl(' ')));
    assert!(is_text_free_stop(&press(KeyCode::F(12))));
    assert!(!is_text_free_stop(&ch(' ')));

    let mut modes: Vec<(&str, RuleEditor)> = Vec::new();
    modes.push(("browsing", editor()));
    let mut e = editor();
    e.key(ch('e'));
    modes.push(("editing", e));
    let mut e = editor();
    e.key(ch('a'));
    modes.push(("adding", e));
    let mut e = editor();
    e.key(ch('R'));
    modes.push(("confirming reset", e));
    let mut e = editor();
    e.key(ch('x'));
    modes.push(("examples", e));

    for (name, mut e) in modes {
        for key in always {
            assert_eq!(e.key(key), EditorOutcome::Ignored, "{name}: {key:?}");
        }
        let space = e.key(ch(' '));
        if e.wants_text() {
            assert_eq!(space, EditorOutcome::Nothing, "{name}: Space types a space");
        } else {
            assert_eq!(
                space,
                EditorOutcome::Ignored,
                "{name}: Space is the app's e-stop"
            );
        }
        let release = KeyEvent::new_with_kind(
            KeyCode::Char('y'),
            KeyModifiers::NONE,
            KeyEventKind::Release,
        );
        assert_eq!(e.key(release), EditorOutcome::Ignored, "{name}: releases");
    }
    // Confirming a reset takes y alone; Space stops the arm and leaves the question open.
    let mut e = editor();
    e.key(ch('R'));
    assert_eq!(e.key(ch(' ')), EditorOutcome::Ignored);
    assert!(screen(&e, W, H).contains("Delete all 3 rules? y yes"));
}

/// The whole wiring as the app does it: every stop key stops the arm in every mode (Space
/// only outside text), Ctrl-C quits, and a stray stick or D-pad key moves nothing.
#[test]
fn routed_like_the_app_every_stop_key_stops_and_nothing_else_moves() {
    let ctrl = |c| KeyEvent::new(KeyCode::Char(c), KeyModifiers::CONTROL);
    for (name, prepare) in [
        ("browsing", vec![]),
        ("editing", vec![ch('e')]),
        ("adding", vec![ch('a')]),
        ("confirming reset", vec![ch('R')]),
        ("examples", vec![ch('x')]),
        ("key list", vec![ch('?')]),
    ] {
        let route = |key: KeyEvent| {
            let mut e = editor();
            for k in &prepare {
                e.key(*k);
            }
            let typing = e.wants_text();
            match e.key(key) {
                EditorOutcome::Ignored => (typing, app_key(&key)),
                _ => (typing, None),
            }
        };
        for key in [ctrl(' '), press(KeyCode::F(12))] {
            assert_eq!(route(key).1, Some(AppKey::EStop), "{name}: {key:?}");
        }
        let (typing, space) = route(ch(' '));
        let expected = if typing { None } else { Some(AppKey::EStop) };
        assert_eq!(space, expected, "{name}: Space");
        let expected = if typing {
            None
        } else {
            Some(AppKey::ReleaseStop)
        };
        assert_eq!(route(press(KeyCode::Enter)).1, expected, "{name}: Enter");
        assert_eq!(route(ctrl('c')).1, Some(AppKey::Quit), "{name}: Ctrl-C");
        for c in ['w', 'a', 's', 'd', 'i', 'j', 'k', 'l', 'x'] {
            assert_eq!(route(ch(c)).1, None, "{name}: {c} must not reach the stick");
        }
        for code in [KeyCode::Up, KeyCode::Down, KeyCode::Left, KeyCode::Right] {
            assert_eq!(route(press(code)).1, None, "{name}: {code:?}");
        }
    }
}

#[test]
fn shift_r_from_a_kitty_terminal_asks_to_reset_too() {
    let mut e = editor();
    e.key(KeyEvent::new(KeyCode::Char('r'), KeyModifiers::SHIFT));
    assert!(screen(&e, W, H).contains("Delete all 3 rules?"));
}

#[test]
fn key_list() {
    let mut e = editor();
    assert_eq!(e.key(ch('?')), EditorOutcome::Nothing);
    insta::assert_snapshot!("key_list", screen(&e, 70, 18));
    // Any key closes it and does nothing else.
    assert_eq!(e.key(ch('d')), EditorOutcome::Nothing);
    assert_eq!(e.rules().len(), 3);
    assert!(!screen(&e, 70, 18).contains("Rule editor keys"));
}

/// The editor over the running app's screen, in its place: the E-STOP banner and the status
/// line stay in view.
#[test]
fn over_the_app_screen_the_stop_stays_in_view() {
    use lams::session::view::{MotionState, View};
    let view = View {
        method: "lams".to_owned(),
        motion: MotionState::EStop,
        rules: water_learning().rules,
        message: None,
        ..support::water_view()
    };
    let mut e = editor();
    e.key(press(KeyCode::Down));
    for (w, h) in [(80, 24), (40, 12)] {
        let mut terminal = Terminal::new(TestBackend::new(w, h)).expect("backend");
        terminal
            .draw(|f| {
                let theme = Theme::default();
                lams::tui::render(&view, &theme, f);
                e.render(&theme, f, editor_area(f.area()));
            })
            .expect("draw");
        let buffer = terminal.backend().buffer();
        let text: String = (0..h)
            .map(|y| {
                let row: String = (0..w).map(|x| buffer[(x, y)].symbol()).collect();
                format!("{}\n", row.trim_end())
            })
            .collect();
        assert!(text.contains("E-STOP"), "{text}");
        insta::assert_snapshot!(format!("over_app_{w}x{h}"), text);
    }
    assert_eq!(editor_area(Rect::new(0, 0, 80, 2)), Rect::new(0, 1, 80, 0));
    assert_eq!(editor_area(Rect::new(0, 0, 0, 0)), Rect::default());
}

#[test]
fn a_change_from_the_rule_writer_while_open() {
    let mut e = editor();
    e.key(press(KeyCode::Down));
    e.key(ch('e'));
    typed(&mut e, " now");
    // The rule writer puts a new rule first while the experimenter types.
    let mut revised = e.rules().to_vec();
    revised.insert(0, "Yaw right to face the bowl.".to_owned());
    e.update(revised.clone(), vec![]);
    assert!(e.wants_text(), "the text being typed is kept");
    let EditorOutcome::Changed(rules) = e.key(press(KeyCode::Enter)) else {
        panic!("commit")
    };
    // The edit lands on the rule it was made to, now number 3.
    assert_eq!(rules[0], "Yaw right to face the bowl.");
    assert!(rules[2].ends_with("off the bottle. now"), "{rules:?}");
    // The rule writer's revision cannot be undone into oblivion.
    e.key(ch('u'));
    assert_eq!(e.rules(), revised);
    assert_eq!(e.key(ch('u')), EditorOutcome::Nothing);
}

#[test]
fn every_size_renders_without_panic() {
    let mut modes = vec![editor(), RuleEditor::new(vec![], vec![])];
    let mut e = editor();
    e.key(ch('e'));
    modes.push(e);
    let mut e = editor();
    e.key(ch('a'));
    typed(&mut e, &"long words and 水 wide ones ".repeat(12));
    modes.push(e);
    let mut e = editor();
    e.key(ch('R'));
    modes.push(e);
    let mut e = editor();
    e.key(ch('x'));
    e.key(press(KeyCode::End));
    modes.push(e);
    let theme = Theme::no_color();
    for e in &modes {
        for w in 0..=90u16 {
            for h in 0..=30u16 {
                let mut t = Terminal::new(TestBackend::new(w, h)).expect("backend");
                t.draw(|f| e.render(&theme, f, f.area())).expect("draw");
            }
        }
        // An area partly off the frame is clipped, not a panic.
        let mut t = Terminal::new(TestBackend::new(50, 15)).expect("backend");
        t.draw(|f| e.render(&theme, f, Rect::new(30, 10, 100, 100)))
            .expect("draw");
    }
}

mod random_keys {
    use super::*;
    use proptest::prelude::*;

    fn any_key() -> impl Strategy<Value = KeyEvent> {
        let codes = prop_oneof![
            any::<char>().prop_map(KeyCode::Char),
            Just(KeyCode::Char(' ')),
            Just(KeyCode::Char('a')),
            Just(KeyCode::Char('d')),
            Just(KeyCode::Char('e')),
            Just(KeyCode::Char('u')),
            Just(KeyCode::Char('x')),
            Just(KeyCode::Char('R')),
            Just(KeyCode::Char('y')),
            Just(KeyCode::Enter),
            Just(KeyCode::Esc),
            Just(KeyCode::Backspace),
            Just(KeyCode::Delete),
            Just(KeyCode::Left),
            Just(KeyCode::Right),
            Just(KeyCode::Up),
            Just(KeyCode::Down),
            Just(KeyCode::Home),
            Just(KeyCode::End),
            Just(KeyCode::PageDown),
        ];
        (codes, any::<bool>()).prop_map(|(c, shift)| {
            KeyEvent::new(
                c,
                if shift {
                    KeyModifiers::SHIFT
                } else {
                    KeyModifiers::NONE
                },
            )
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]
        /// Any key sequence: no panic, the list it reports is the list it holds, and no rule
        /// it hands out is empty or spans lines.
        #[test]
        fn any_keys_keep_the_editor_sound(keys in proptest::collection::vec(any_key(), 0..80)) {
            let mut e = editor();
            for key in keys {
                if let EditorOutcome::Changed(rules) = e.key(key) {
                    prop_assert_eq!(&rules[..], e.rules());
                    for r in &rules {
                        prop_assert!(!r.trim().is_empty());
                        prop_assert!(!r.contains('\n'));
                    }
                }
                prop_assert!(e.rules().is_empty() || e.selected() < e.rules().len());
            }
            let _ = screen(&e, 41, 12);
        }
    }
}

#[test]
fn edits_survive_a_restart() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = learning::path(dir.path(), "P02", TASK);
    let start = water_learning();
    learning::save(&path, TASK, &start).expect("save");

    let mut e = RuleEditor::new(start.rules.clone(), start.examples.clone());
    e.key(press(KeyCode::End));
    e.key(ch('d'));
    e.key(ch('a'));
    typed(&mut e, "Pitch down to pour into the bowl.");
    let EditorOutcome::Changed(rules) = e.key(press(KeyCode::Enter)) else {
        panic!("add")
    };
    // What the app does with `Changed`: the session takes the rules and saves them.
    let saved = Learning {
        rules: rules.clone(),
        ..start.clone()
    };
    learning::save(&path, TASK, &saved).expect("save");

    // Restart: load the file again and open the editor on it.
    let loaded = learning::load(&path, TASK).expect("load");
    assert_eq!(loaded, saved);
    assert_eq!(loaded.examples, start.examples);
    let again = RuleEditor::new(loaded.rules, loaded.examples);
    assert_eq!(again.rules(), rules);
    assert!(screen(&again, W, H).contains("3. Pitch down to pour into the bowl."));
}

#[test]
fn a_corrupt_rule_file_is_reported_and_kept_aside() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = learning::path(dir.path(), "P03", TASK);
    std::fs::create_dir_all(path.parent().expect("parent")).expect("mkdir");
    let original = std::fs::read(fixture("corrupt-truncated.json")).expect("fixture");
    std::fs::write(&path, &original).expect("write");

    let err = learning::load(&path, TASK).expect_err("a truncated file does not load");
    let message = err.to_string();
    assert!(message.contains(&path.display().to_string()), "{message}");
    assert!(message.contains("not a valid rule file"), "{message}");
    let LearningError::Corrupt { kept, .. } = err else {
        panic!("{message}")
    };
    assert!(message.contains(&kept.display().to_string()), "{message}");
    assert_eq!(std::fs::read(&kept).expect("kept file"), original);
    assert!(
        !path.exists(),
        "the corrupt file is moved, not left to be written over"
    );

    // A second corrupt file in the same second does not overwrite the first one kept aside.
    std::fs::write(&path, b"{not json").expect("write");
    let LearningError::Corrupt { kept: kept2, .. } = learning::load(&path, TASK).expect_err("bad")
    else {
        panic!("corrupt")
    };
    assert_ne!(kept, kept2);
    assert_eq!(std::fs::read(&kept).expect("first kept"), original);
    assert_eq!(std::fs::read(&kept2).expect("second kept"), b"{not json");
}

/// A child that saves two different learnings in turn, forever: the test re-runs this binary
/// with `LAMS_TEST_SAVE_LOOP=<path>` and only this test selected.
#[test]
fn child_saves_in_a_loop() {
    let Some(path) = std::env::var_os("LAMS_TEST_SAVE_LOOP") else {
        return;
    };
    let path = PathBuf::from(path);
    let (a, b) = (big_learning('a'), big_learning('b'));
    let mut announced = false;
    loop {
        for l in [&a, &b] {
            learning::save(&path, TASK, l).expect("save");
            if !announced {
                println!("LAMS-SAVING");
                announced = true;
            }
        }
    }
}

/// A learning big enough (about 350 kB, a save takes some 15 ms in a debug build) that kills
/// land in every part of a save.
fn big_learning(tag: char) -> Learning {
    let example = Example {
        state: format!(
            "Task: pour ({tag}).\n{}\n",
            "The bottle is close. ".repeat(20)
        ),
        grounded: None,
        corrections: vec![(Direction::Up, Action::PitchUp)],
    };
    Learning {
        examples: vec![example; 600],
        rules: (0..12).map(|i| format!("Rule {i} of set {tag}.")).collect(),
    }
}

#[cfg(unix)]
#[test]
fn a_save_killed_at_any_moment_leaves_the_old_or_the_new_file() {
    use std::io::BufRead;
    use std::process::{Command, Stdio};
    use std::time::{Duration, SystemTime};

    let dir = tempfile::tempdir().expect("temp dir");
    let path = learning::path(dir.path(), "P04", TASK);
    let (a, b) = (big_learning('a'), big_learning('b'));
    learning::save(&path, TASK, &a).expect("first save");
    let exe = std::env::current_exe().expect("test binary");
    // A small xorshift, seeded from the clock and printed so a failure can be replayed.
    let mut seed = SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map_or(1, |d| d.as_nanos() as u64)
        | 1;
    println!("seed {seed}");
    let mut next = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed
    };
    const KILLS: usize = 50;
    for round in 0..KILLS {
        let mut child = Command::new(&exe)
            .args([
                "--exact",
                "child_saves_in_a_loop",
                "--nocapture",
                "--test-threads=1",
            ])
            .env("LAMS_TEST_SAVE_LOOP", &path)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn the saving child");
        // Wait until it has saved once, then let it run a random while into its loop: up to
        // several saves, so the kill lands anywhere in one.
        let stdout = child.stdout.take().expect("child stdout");
        let mut lines = std::io::BufReader::new(stdout).lines();
        let started = lines.any(|l| l.is_ok_and(|l| l.contains("LAMS-SAVING")));
        assert!(started, "round {round}: the child never started saving");
        std::thread::sleep(Duration::from_micros(next() % 80_000));
        child.kill().expect("SIGKILL");
        child.wait().expect("reap");

        let loaded = learning::load(&path, TASK)
            .unwrap_or_else(|e| panic!("round {round}: the file is broken after a kill: {e}"));
        assert!(
            loaded == a || loaded == b,
            "round {round}: neither the old nor the new learning"
        );
    }
    // The kills did land mid-save: each left its unfinished temporary file behind.
    let leftovers = std::fs::read_dir(path.parent().expect("parent"))
        .expect("list")
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with(".tmp"))
        .count();
    println!("{leftovers} of {KILLS} kills interrupted a write");
    assert!(leftovers > 0, "no kill landed in the middle of a save");
}

/// Without colour the selection, the cursor and the reset question still stand out, and every
/// theme writes the same text.
#[test]
fn selection_and_reset_show_in_every_theme() {
    let mut themes: Vec<Theme> = Theme::builtin_names()
        .iter()
        .map(|n| Theme::load(n, None).expect("built-in"))
        .collect();
    themes.push(Theme::no_color());
    let mut e = editor();
    e.key(press(KeyCode::Down));
    let mut confirm = editor();
    confirm.key(ch('R'));
    for theme in &themes {
        let draw = |e: &RuleEditor| {
            let mut t = Terminal::new(TestBackend::new(W, H)).expect("backend");
            t.draw(|f| e.render(theme, f, f.area())).expect("draw");
            t.backend().buffer().clone()
        };
        let b = draw(&e);
        // Row 3 is the selected rule 2; column 6 is inside its text.
        assert!(
            b[(6, 3)].modifier.contains(Modifier::REVERSED),
            "{}: selection",
            theme.name
        );
        assert!(
            !b[(6, 1)].modifier.contains(Modifier::REVERSED),
            "{}: rule 1 is not selected",
            theme.name
        );
        let b = draw(&confirm);
        let badge = theme.error_badge();
        let cell = &b[(3, H - 2)];
        assert_eq!(
            (Some(cell.fg), Some(cell.bg)),
            (badge.fg.or(Some(cell.fg)), badge.bg.or(Some(cell.bg))),
            "{}: the reset question is a badge",
            theme.name
        );
        assert!(cell.modifier.contains(badge.add_modifier), "{}", theme.name);
    }
    for theme in &themes[1..] {
        let text = |theme: &Theme| {
            let mut t = Terminal::new(TestBackend::new(W, H)).expect("backend");
            t.draw(|f| e.render(theme, f, f.area())).expect("draw");
            let b = t.backend().buffer().clone();
            b.content().iter().map(|c| c.symbol()).collect::<String>()
        };
        assert_eq!(text(theme), text(&themes[0]), "{}", theme.name);
    }
}
