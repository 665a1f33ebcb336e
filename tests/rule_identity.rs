//! One rule identity everywhere rules are compared: the rule writer's answer drops a repeat,
//! `lams rules add` refuses it and the rule editor refuses it, for the same pairs of rules.

use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use lams::cli::rules::{RulesArgs, RulesCommand, RulesError, run};
use lams::core::learning::{Learning, parse_rules};
use lams::store::learning;
use lams::tui::rule_editor::{EditorOutcome, RuleEditor};

const TASK: &str = "water-pouring";

/// Pairs of rules: the first is kept, the second says the same (true) or something else.
const PAIRS: [(&str, &str, bool); 6] = [
    (
        "Pitch up near the bottle.",
        "pitch up  near the Bottle",
        true,
    ),
    (
        "Move up to lift the cap",
        "MOVE UP TO LIFT THE CAP...",
        true,
    ),
    // A stop before trailing spaces, as a hand-edited rule file may have it.
    ("Move up to lift the cap. ", "move up to lift the cap", true),
    (
        "Pitch up near the bottle.",
        "Pitch down near the bottle.",
        false,
    ),
    ("Move up.", "Move up. Then pour.", false),
    ("Roll left to pour", "Roll left to pour!", false),
];

/// How many rules the rule writer's answer "1. first\n2. second" gives.
fn parsed(first: &str, second: &str) -> usize {
    parse_rules(&format!("1. {first}\n2. {second}\n"), 12, "").len()
}

/// Whether `lams rules add second` is refused as a repeat of the stored `first`.
fn refused_by_the_rules_command(first: &str, second: &str) -> bool {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = learning::path(dir.path(), "P01", TASK);
    std::fs::create_dir_all(path.parent().expect("parent")).expect("mkdir");
    let stored = Learning {
        examples: vec![],
        rules: vec![first.to_owned()],
    };
    learning::save(&path, TASK, &stored).expect("save");
    let args = RulesArgs {
        participant: "P01".into(),
        task: Some(TASK.into()),
        command: RulesCommand::Add {
            text: second.to_owned(),
        },
    };
    match run(&args, dir.path(), &mut Vec::new()) {
        Ok(()) => false,
        Err(RulesError::Duplicate(1)) => true,
        Err(e) => panic!("{first:?} / {second:?}: {e}"),
    }
}

/// Whether the rule editor refuses to add `second` next to `first`.
fn refused_by_the_rule_editor(first: &str, second: &str) -> bool {
    let mut editor = RuleEditor::new(vec![first.to_owned()], vec![]);
    let key = |code| KeyEvent::new(code, KeyModifiers::NONE);
    editor.key(key(KeyCode::Char('a')));
    for c in second.chars() {
        editor.key(key(KeyCode::Char(c)));
    }
    match editor.key(key(KeyCode::Enter)) {
        EditorOutcome::Changed(rules) => {
            assert_eq!(rules.len(), 2);
            false
        }
        EditorOutcome::Nothing => {
            assert!(editor.wants_text(), "the editor keeps the refused text");
            true
        }
        other => panic!("{first:?} / {second:?}: {other:?}"),
    }
}

#[test]
fn the_parser_the_rules_command_and_the_editor_agree() {
    for (first, second, same) in PAIRS {
        let expected = if same { 1 } else { 2 };
        assert_eq!(
            parsed(first, second),
            expected,
            "parser: {first:?} / {second:?}"
        );
        assert_eq!(
            refused_by_the_rules_command(first, second),
            same,
            "lams rules add: {first:?} / {second:?}"
        );
        assert_eq!(
            refused_by_the_rule_editor(first, second),
            same,
            "rule editor: {first:?} / {second:?}"
        );
    }
}
