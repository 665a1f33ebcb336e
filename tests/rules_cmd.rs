//! `lams rules` without the TUI, against a temporary data dir: every command's output and
//! effect on the rule file, numbering from 1, clear errors that change nothing, reset only
//! with --yes, and a corrupt file that is reported and never written over.

use std::path::{Path, PathBuf};

use clap::Parser;
use lams::cli::rules::{ExportFormat, RulesArgs, RulesCommand, RulesError, run};
use lams::core::learning::Learning;
use lams::store::learning;

const TASK: &str = "water-pouring";

/// A data dir holding participant P01's fixture file (three rules, two examples).
fn data_dir() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = learning::path(dir.path(), "P01", TASK);
    std::fs::create_dir_all(path.parent().expect("parent")).expect("mkdir");
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/rules/water-pouring.json"),
        &path,
    )
    .expect("copy fixture");
    (dir, path)
}

fn args(command: RulesCommand) -> RulesArgs {
    RulesArgs {
        participant: "P01".into(),
        task: Some(TASK.into()),
        command,
    }
}

/// Runs a command; its output on success, or the error.
fn rules(dir: &Path, command: RulesCommand) -> Result<String, RulesError> {
    let mut out = Vec::new();
    run(&args(command), dir, &mut out)?;
    Ok(String::from_utf8(out).expect("utf-8 output"))
}

fn saved(path: &Path) -> Learning {
    learning::load(path, TASK).expect("the rule file loads")
}

#[test]
fn list_numbers_from_one() {
    let (dir, _) = data_dir();
    insta::assert_snapshot!(rules(dir.path(), RulesCommand::List).expect("list"), @r"
    1. When the gripper is open above the bottle cap, map down to Move down.
    2. When the robot arm is holding the bottle cap, map up to Move up to lift it off the bottle.
    3. When the bottle is held above the bowl, map left and right to Roll left and Roll right to pour.
    ");
}

#[test]
fn show_gives_the_rule_and_the_examples_the_rule_writer_saw() {
    let (dir, _) = data_dir();
    let out = rules(dir.path(), RulesCommand::Show { number: 2 }).expect("show");
    insta::assert_snapshot!(out, @r#"
    Rule 2 of 3: When the robot arm is holding the bottle cap, map up to Move up to lift it off the bottle.

    The rule writer learned from these 2 examples of the task:

    Example 1: {"Group 2": "B: Move down"}
        Task: open the cap of the bottle, then pour the water into the bowl.
        The end effector is at (40, 35, 20) cm with theta (180, 0, 90) degrees; the gripper is open.
        The bottle cap is forward, close, below; roll close, pitch close, yaw more left.

    Example 2: {"Group 1": "B: Move up", "Group 4": "C: Yaw right"}
        Task: open the cap of the bottle, then pour the water into the bowl.
        The end effector is at (40, 35, 15) cm with theta (180, 0, 90) degrees; the gripper is closed.
        The robot arm is holding the bottle cap.
    "#);
}

#[test]
fn add_edit_delete_change_the_file_and_keep_the_examples() {
    let (dir, path) = data_dir();
    let before = saved(&path);

    let out = rules(
        dir.path(),
        RulesCommand::Add {
            text: "  Pitch down   to pour. ".into(),
        },
    )
    .expect("add");
    assert_eq!(out, "Added rule 4.\n");
    assert_eq!(saved(&path).rules[3], "Pitch down to pour.");

    let out = rules(
        dir.path(),
        RulesCommand::Edit {
            number: 1,
            text: "Map down to Move down above the cap.".into(),
        },
    )
    .expect("edit");
    assert_eq!(out, "Rule 1 saved.\n");
    assert_eq!(
        saved(&path).rules[0],
        "Map down to Move down above the cap."
    );

    let out = rules(dir.path(), RulesCommand::Delete { number: 2 }).expect("delete");
    assert!(out.starts_with("Deleted rule 2: When the robot arm is holding"));
    let after = saved(&path);
    assert_eq!(
        after.rules,
        [
            "Map down to Move down above the cap.",
            before.rules[2].as_str(),
            "Pitch down to pour.",
        ]
    );
    assert_eq!(after.examples, before.examples);
}

#[test]
fn errors_are_clear_and_change_nothing() {
    let (dir, path) = data_dir();
    let original = std::fs::read(&path).expect("read");
    let cases = [
        (
            RulesCommand::Show { number: 7 },
            "rule 7 does not exist: there are 3 rules",
        ),
        (
            RulesCommand::Delete { number: 0 },
            "rule 0 does not exist: there are 3 rules",
        ),
        (
            RulesCommand::Edit {
                number: 4,
                text: "x y z".into(),
            },
            "rule 4 does not exist: there are 3 rules",
        ),
        (
            RulesCommand::Add { text: "  ".into() },
            "a rule cannot be empty",
        ),
        (
            RulesCommand::Add {
                text: "when the bottle is held above the bowl, map left and right to roll left \
                       and roll right to pour"
                    .into(),
            },
            "rule 3 already says that",
        ),
        (
            RulesCommand::Reset { yes: false },
            "reset deletes all 3 rules of participant 'P01' for task 'water-pouring'; run it \
             again with --yes to do it",
        ),
    ];
    for (command, message) in cases {
        let err = rules(dir.path(), command).expect_err(message);
        assert_eq!(err.to_string(), message);
    }
    assert_eq!(std::fs::read(&path).expect("read"), original);

    // Counting words follow the count.
    let empty = tempfile::tempdir().expect("temp dir");
    let err = rules(empty.path(), RulesCommand::Delete { number: 1 }).expect_err("none");
    assert_eq!(err.to_string(), "rule 1 does not exist: there are no rules");

    let mut out = Vec::new();
    let no_task = RulesArgs {
        task: None,
        ..args(RulesCommand::List)
    };
    let err = run(&no_task, dir.path(), &mut out).expect_err("no task");
    assert!(err.to_string().contains("--task"), "{err}");
}

#[test]
fn reset_with_yes_deletes_the_rules_but_keeps_the_examples() {
    let (dir, path) = data_dir();
    let out = rules(dir.path(), RulesCommand::Reset { yes: true }).expect("reset");
    assert_eq!(
        out,
        "Deleted all 3 rules for participant 'P01', task 'water-pouring'; the 2 examples are \
         kept.\n"
    );
    let after = saved(&path);
    assert!(after.rules.is_empty());
    assert_eq!(after.examples.len(), 2);
    assert_eq!(
        rules(dir.path(), RulesCommand::Reset { yes: true }).expect("again"),
        "No rules for participant 'P01', task 'water-pouring'; nothing to reset.\n"
    );
}

#[test]
fn export_as_json_and_markdown() {
    let (dir, _) = data_dir();
    let json = rules(
        dir.path(),
        RulesCommand::Export {
            format: ExportFormat::Json,
        },
    )
    .expect("json");
    let doc: serde_json::Value = serde_json::from_str(&json).expect("valid JSON");
    assert_eq!(doc["participant"], "P01");
    assert_eq!(doc["task"], TASK);
    assert_eq!(doc["rules"].as_array().map(Vec::len), Some(3));
    assert_eq!(doc["examples"][1]["corrections"][1][1], "yaw-right");

    let md = rules(
        dir.path(),
        RulesCommand::Export {
            format: ExportFormat::Markdown,
        },
    )
    .expect("markdown");
    insta::assert_snapshot!(md, @r#"
    # Rules: participant P01, task water-pouring

    1. When the gripper is open above the bottle cap, map down to Move down.
    2. When the robot arm is holding the bottle cap, map up to Move up to lift it off the bottle.
    3. When the bottle is held above the bowl, map left and right to Roll left and Roll right to pour.

    ## Examples (2)

    ### Example 1

    Correction: `{"Group 2": "B: Move down"}`

    ```text
    Task: open the cap of the bottle, then pour the water into the bowl.
    The end effector is at (40, 35, 20) cm with theta (180, 0, 90) degrees; the gripper is open.
    The bottle cap is forward, close, below; roll close, pitch close, yaw more left.
    ```

    ### Example 2

    Correction: `{"Group 1": "B: Move up", "Group 4": "C: Yaw right"}`

    ```text
    Task: open the cap of the bottle, then pour the water into the bowl.
    The end effector is at (40, 35, 15) cm with theta (180, 0, 90) degrees; the gripper is closed.
    The robot arm is holding the bottle cap.
    ```
    "#);
}

#[test]
fn a_new_participant_starts_empty_and_a_mistyped_task_is_hinted() {
    let (dir, path) = data_dir();
    let mut out = Vec::new();
    let other = RulesArgs {
        task: Some("water-pour".into()),
        ..args(RulesCommand::List)
    };
    run(&other, dir.path(), &mut out).expect("list");
    let out = String::from_utf8(out).expect("utf-8");
    assert!(out.starts_with("No rules for participant 'P01', task 'water-pour' ("));
    assert!(
        out.contains("Rules saved for other tasks: water-pouring"),
        "{out}"
    );
    assert!(!learning::path(dir.path(), "P01", "water-pour").exists());

    // The first add creates the file; a different participant's file is untouched.
    let fresh = RulesArgs {
        participant: "P02".into(),
        ..args(RulesCommand::Add {
            text: "Move up first.".into(),
        })
    };
    let mut out = Vec::new();
    run(&fresh, dir.path(), &mut out).expect("add");
    let p2 = learning::path(dir.path(), "P02", TASK);
    assert_eq!(
        learning::load(&p2, TASK).expect("load").rules,
        ["Move up first."]
    );
    assert_eq!(saved(&path).rules.len(), 3);
}

#[test]
fn a_corrupt_file_is_reported_and_never_written_over() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = learning::path(dir.path(), "P01", TASK);
    std::fs::create_dir_all(path.parent().expect("parent")).expect("mkdir");
    let corrupt = std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/rules/corrupt-truncated.json"),
    )
    .expect("fixture");
    std::fs::write(&path, &corrupt).expect("write");

    let err = rules(
        dir.path(),
        RulesCommand::Add {
            text: "Move up.".into(),
        },
    )
    .expect_err("a corrupt file is not edited");
    let message = err.to_string();
    let RulesError::Corrupt { kept, .. } = &err else {
        panic!("{message}")
    };
    assert!(message.contains(&path.display().to_string()), "{message}");
    assert!(message.contains("not a valid rule file"), "{message}");
    assert!(message.contains("nothing was changed"), "{message}");
    assert!(message.contains(&kept.display().to_string()), "{message}");
    // Kept aside byte for byte, and no new file took its place.
    assert_eq!(std::fs::read(kept).expect("kept"), corrupt);
    assert!(!path.exists(), "the add did not write a new file");
}

/// The argument types as the binary embeds them: `lams rules <command> --task T`.
#[derive(Parser)]
struct Cli {
    #[command(subcommand)]
    command: Top,
}

#[derive(clap::Subcommand)]
enum Top {
    Rules(RulesArgs),
}

#[test]
fn the_clap_arguments_parse_as_documented() {
    let parse = |line: &str| {
        Cli::try_parse_from(line.split(' ')).map(|c| {
            let Top::Rules(a) = c.command;
            a
        })
    };
    let a = parse("lams rules list --task water-pouring").expect("list");
    assert_eq!(a.participant, "default");
    assert_eq!(a.task.as_deref(), Some("water-pouring"));
    assert_eq!(a.command, RulesCommand::List);
    let a = parse("lams rules --participant P03 --task book-storage edit 2 Yaw").expect("edit");
    assert_eq!(a.participant, "P03");
    assert_eq!(
        a.command,
        RulesCommand::Edit {
            number: 2,
            text: "Yaw".into()
        }
    );
    let a = parse("lams rules export --format json --task t").expect("export");
    assert_eq!(
        a.command,
        RulesCommand::Export {
            format: ExportFormat::Json
        }
    );
    assert_eq!(
        parse("lams rules reset --yes --task t")
            .expect("reset")
            .command,
        RulesCommand::Reset { yes: true }
    );
    assert!(parse("lams rules show x --task t").is_err());
}
