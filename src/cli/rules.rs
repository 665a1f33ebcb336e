//! `lams rules`: list, show, add, edit, delete, reset and export a participant's learned rules
//! for a task without the TUI, on the same rule files the TUI uses (atomic writes; a corrupt
//! file is reported and kept aside, never written over).
//!
//! Rules are numbered from 1, as `list` shows them. The argument types derive clap's `Args`
//! and `Subcommand`, so the binary embeds [`RulesArgs`] as its `rules` sub-command and calls
//! [`run`].

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::core::learning::{Learning, same_rule, tidy_rule};
use crate::store::learning::{self, LearningError};

/// `lams rules [--participant P] --task T <command>`.
#[derive(Debug, Clone, PartialEq, Eq, clap::Args)]
pub struct RulesArgs {
    /// Participant id whose rules to use.
    #[arg(long, default_value = "default", global = true)]
    pub participant: String,
    /// Task name (as in the task file), e.g. water-pouring. Required: the binary may fill it
    /// in from the config before calling [`run`].
    #[arg(long, global = true)]
    pub task: Option<String>,
    #[command(subcommand)]
    pub command: RulesCommand,
}

/// What to do with the rules.
#[derive(Debug, Clone, PartialEq, Eq, clap::Subcommand)]
pub enum RulesCommand {
    /// The rules, numbered from 1.
    List,
    /// One rule and all examples of the task, as the rule writer saw them.
    Show {
        /// Rule number, from 1.
        number: usize,
    },
    /// Add a rule at the end.
    Add {
        /// The rule's text (quote it).
        text: String,
    },
    /// Replace rule N's text.
    Edit {
        /// Rule number, from 1.
        number: usize,
        /// The new text (quote it).
        text: String,
    },
    /// Delete rule N.
    Delete {
        /// Rule number, from 1.
        number: usize,
    },
    /// Delete all rules (examples are kept).
    Reset {
        /// Really delete them all.
        #[arg(long)]
        yes: bool,
    },
    /// Rules and examples on stdout.
    Export {
        #[arg(long, value_enum, default_value_t = ExportFormat::Markdown)]
        format: ExportFormat,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ExportFormat {
    Json,
    Markdown,
}

#[derive(Debug, thiserror::Error)]
pub enum RulesError {
    #[error(transparent)]
    Store(LearningError),
    #[error(
        "{path} is not a valid rule file ({reason}); nothing was changed. It was moved to \
         {kept}: fix it and move it back, or leave it there and start with no rules"
    )]
    Corrupt {
        path: PathBuf,
        reason: String,
        kept: PathBuf,
    },
    #[error("rule {number} does not exist: there {}", count_phrase(*count))]
    NoSuchRule { number: usize, count: usize },
    #[error("a rule cannot be empty")]
    EmptyRule,
    #[error("rule {0} already says that")]
    Duplicate(usize),
    #[error(
        "reset deletes all {count} rules of participant '{participant}' for task '{task}'; \
         run it again with --yes to do it"
    )]
    ResetNeedsYes {
        count: usize,
        participant: String,
        task: String,
    },
    #[error("which task? give --task NAME (e.g. --task water-pouring)")]
    NoTask,
    #[error("cannot write the output: {0}")]
    Output(#[from] std::io::Error),
}

impl From<LearningError> for RulesError {
    fn from(e: LearningError) -> Self {
        match e {
            LearningError::Corrupt { path, reason, kept } => {
                RulesError::Corrupt { path, reason, kept }
            }
            e => RulesError::Store(e),
        }
    }
}

fn count_phrase(n: usize) -> String {
    match n {
        0 => "are no rules".into(),
        1 => "is 1 rule".into(),
        n => format!("are {n} rules"),
    }
}

/// Runs one `lams rules` command on the rule file under `data_dir`, writing what it shows to
/// `out`. Nothing is written to the rule file unless the command changes it and the file
/// loaded cleanly.
pub fn run(args: &RulesArgs, data_dir: &Path, out: &mut impl Write) -> Result<(), RulesError> {
    let Some(task) = args.task.as_deref() else {
        return Err(RulesError::NoTask);
    };
    let path = learning::path(data_dir, &args.participant, task);
    let mut learning = learning::load(&path, task)?;
    let who = format!("participant '{}', task '{task}'", args.participant);
    match &args.command {
        RulesCommand::List => {
            if learning.rules.is_empty() {
                writeln!(out, "No rules for {who} ({}).", path.display())?;
                let others = saved_tasks(data_dir, &args.participant, task);
                if !others.is_empty() {
                    writeln!(out, "Rules saved for other tasks: {}", others.join(", "))?;
                }
                return Ok(());
            }
            let w = learning.rules.len().to_string().len();
            for (i, rule) in learning.rules.iter().enumerate() {
                writeln!(out, "{:>w$}. {rule}", i + 1)?;
            }
        }
        RulesCommand::Show { number } => {
            let i = index(&learning, *number)?;
            writeln!(
                out,
                "Rule {number} of {}: {}",
                learning.rules.len(),
                learning.rules[i]
            )?;
            writeln!(out)?;
            if learning.examples.is_empty() {
                writeln!(out, "No examples: this rule was written by hand.")?;
            } else {
                writeln!(
                    out,
                    "The rule writer learned from these {} examples of the task:",
                    learning.examples.len()
                )?;
                write_examples(out, &learning)?;
            }
        }
        RulesCommand::Add { text } => {
            let text = checked(&learning, text, None)?;
            learning.rules.push(text);
            learning::save(&path, task, &learning)?;
            writeln!(out, "Added rule {}.", learning.rules.len())?;
        }
        RulesCommand::Edit { number, text } => {
            let i = index(&learning, *number)?;
            let text = checked(&learning, text, Some(i))?;
            learning.rules[i] = text;
            learning::save(&path, task, &learning)?;
            writeln!(out, "Rule {number} saved.")?;
        }
        RulesCommand::Delete { number } => {
            let i = index(&learning, *number)?;
            let gone = learning.rules.remove(i);
            learning::save(&path, task, &learning)?;
            writeln!(out, "Deleted rule {number}: {gone}")?;
        }
        RulesCommand::Reset { yes } => {
            let count = learning.rules.len();
            if count == 0 {
                writeln!(out, "No rules for {who}; nothing to reset.")?;
                return Ok(());
            }
            if !yes {
                return Err(RulesError::ResetNeedsYes {
                    count,
                    participant: args.participant.clone(),
                    task: task.to_owned(),
                });
            }
            learning.rules.clear();
            learning::save(&path, task, &learning)?;
            writeln!(
                out,
                "Deleted all {count} rules for {who}; the {} examples are kept.",
                learning.examples.len()
            )?;
        }
        RulesCommand::Export { format } => match format {
            ExportFormat::Json => {
                let doc = serde_json::json!({
                    "participant": args.participant,
                    "task": task,
                    "rules": learning.rules,
                    "examples": learning.examples,
                });
                let text = serde_json::to_string_pretty(&doc).map_err(std::io::Error::other)?;
                writeln!(out, "{text}")?;
            }
            ExportFormat::Markdown => {
                writeln!(
                    out,
                    "# Rules: participant {}, task {}\n",
                    args.participant, task
                )?;
                if learning.rules.is_empty() {
                    writeln!(out, "No rules.")?;
                }
                for (i, rule) in learning.rules.iter().enumerate() {
                    writeln!(out, "{}. {}", i + 1, rule.replace('\n', " "))?;
                }
                writeln!(out, "\n## Examples ({})\n", learning.examples.len())?;
                for (k, e) in learning.examples.iter().enumerate() {
                    writeln!(out, "### Example {}\n", k + 1)?;
                    writeln!(out, "Correction: `{}`\n", e.answer())?;
                    writeln!(out, "```text\n{}\n```\n", e.state.trim_end())?;
                }
            }
        },
    }
    Ok(())
}

/// The 0-based index of rule `number` (from 1).
fn index(learning: &Learning, number: usize) -> Result<usize, RulesError> {
    if number == 0 || number > learning.rules.len() {
        return Err(RulesError::NoSuchRule {
            number,
            count: learning.rules.len(),
        });
    }
    Ok(number - 1)
}

/// The rule text tidied to one line, refused when empty or a repeat of another rule.
fn checked(learning: &Learning, text: &str, except: Option<usize>) -> Result<String, RulesError> {
    let text = tidy_rule(text);
    if text.is_empty() {
        return Err(RulesError::EmptyRule);
    }
    if let Some(i) = learning
        .rules
        .iter()
        .enumerate()
        .position(|(i, r)| Some(i) != except && same_rule(r, &text))
    {
        return Err(RulesError::Duplicate(i + 1));
    }
    Ok(text)
}

fn write_examples(out: &mut impl Write, learning: &Learning) -> std::io::Result<()> {
    for (k, e) in learning.examples.iter().enumerate() {
        writeln!(out, "\nExample {}: {}", k + 1, e.answer())?;
        for line in e.state.lines() {
            writeln!(out, "    {line}")?;
        }
    }
    Ok(())
}

/// Other tasks with a rule file for this participant, to hint at a mistyped task name.
fn saved_tasks(data_dir: &Path, participant: &str, task: &str) -> Vec<String> {
    let dir: PathBuf = learning::path(data_dir, participant, task)
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut names: Vec<String> = entries
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let p = e.path();
            (p.extension()? == "json").then(|| p.file_stem()?.to_str().map(str::to_owned))?
        })
        .filter(|n| n != task)
        .collect();
    names.sort();
    names
}

/// `lams rules` from the command line: the task defaults to the config's, the rule files are in
/// the data folder.
pub fn command(mut a: RulesArgs) -> color_eyre::eyre::Result<()> {
    use color_eyre::eyre::eyre;
    if a.task.is_none() {
        let (config, _) = crate::store::config::Config::load(None)?;
        a.task = Some(config.task);
    }
    let data =
        crate::store::config::data_dir().ok_or_else(|| eyre!("no data folder (is HOME set?)"))?;
    let mut out = super::edge::Stdout;
    run(&a, &data, &mut out).map_err(|e| eyre!(e))?;
    Ok(())
}
