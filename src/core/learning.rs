//! What a method learns from the user: examples (corrections in context) and the rules an LLM
//! writes from them, kept bounded and free of duplicates.

use super::action::{Action, Direction};
use super::grounding::GroundedState;
use serde::{Deserialize, Serialize};

/// A user correction: the state of the prediction that was corrected and the actions the user
/// chose for the directions they changed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Example {
    /// `l_pose` of the prediction that was corrected.
    pub state: String,
    /// The same state as data, for methods that compare states (`memory`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grounded: Option<GroundedState>,
    pub corrections: Vec<(Direction, Action)>,
}

impl Example {
    /// The corrections as the answer format writes them: `{"Group 1": "C: Pitch up"}`.
    pub fn answer(&self) -> String {
        let parts: Vec<String> = self
            .corrections
            .iter()
            .map(|(d, a)| {
                format!(
                    "\"Group {}\": \"{}: {}\"",
                    d.group_number(),
                    a.letter(),
                    a.label()
                )
            })
            .collect();
        format!("{{{}}}", parts.join(", "))
    }
}

/// A method's learned state for one participant and task.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Learning {
    pub examples: Vec<Example>,
    /// The rules R, in the order they were written.
    pub rules: Vec<String>,
}

/// What the rule-writing prompt says in place of a rule list when there are no rules yet.
pub const NO_RULES_YET: &str = "(none yet)";

/// Reads the rule writer's answer: one rule per line, numbered ("1. ", "2) ") or bulleted
/// ("- ", "* "); other lines that look like prose are taken as rules too, headings and empty
/// lines are skipped. A line copied from `given` — the examples the writer was shown, which a
/// small model tends to echo — is not a rule, nor is [`NO_RULES_YET`]. Duplicates (ignoring
/// case, spacing and a final full stop) are dropped and at most `max` rules are kept.
pub fn parse_rules(text: &str, max: usize, given: &str) -> Vec<String> {
    let copied: Vec<String> = given
        .lines()
        .chain([NO_RULES_YET])
        .filter_map(rule_line)
        .map(|l| rule_identity(&l))
        .collect();
    let mut rules: Vec<String> = Vec::new();
    let mut seen: Vec<String> = Vec::new();
    for l in text.lines().filter_map(rule_line) {
        let key = rule_identity(&l);
        if seen.contains(&key) || copied.contains(&key) {
            continue;
        }
        seen.push(key);
        rules.push(l);
        if rules.len() >= max {
            break;
        }
    }
    rules
}

/// A line of the rule writer's answer as a rule, without its number or bullet; `None` for
/// lines that are no rule (empty, fences, headings, JSON).
fn rule_line(line: &str) -> Option<String> {
    let mut l = line.trim();
    if l.is_empty()
        || l.starts_with("```")
        || l.ends_with(':')
        || l.starts_with(['#', '{', '[', '}', ']'])
    {
        return None;
    }
    // Strip "12. ", "12) ", "- ", "* ", "• ".
    let digits = l.chars().take_while(|c| c.is_ascii_digit()).count();
    if digits > 0 && l[digits..].starts_with(['.', ')']) {
        l = l[digits + 1..].trim_start();
    } else if let Some(rest) = l.strip_prefix(['-', '*', '•']) {
        l = rest.trim_start();
    }
    let l = l.trim().trim_matches('*').trim();
    (l.len() >= 3).then(|| l.to_string())
}

/// A rule's text as it is kept: one line of words, spacing tidied.
pub fn tidy_rule(text: &str) -> String {
    text.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// What makes two rules the same: case, spacing and final full stops aside. The rule parser
/// drops a repeat by it, and `lams rules` and the rule editor refuse one.
pub fn rule_identity(rule: &str) -> String {
    tidy_rule(rule.trim().trim_end_matches('.')).to_lowercase()
}

/// The two rules say the same ([`rule_identity`]).
pub fn same_rule(a: &str, b: &str) -> bool {
    rule_identity(a) == rule_identity(b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbered_and_bulleted_rules_are_read_and_bounded() {
        let text = "Here are the rules:\n\n1. Pitch up before grasping the bottle.\n2) Use Move down near the cap.\n- Roll right to align with the book.\n* **Yaw left** when the shelf is to the left\n3. pitch up before grasping  the bottle\n";
        let r = parse_rules(text, 10, "");
        assert_eq!(
            r,
            vec![
                "Pitch up before grasping the bottle.",
                "Use Move down near the cap.",
                "Roll right to align with the book.",
                "Yaw left** when the shelf is to the left",
            ]
        );
        assert_eq!(parse_rules(text, 2, "").len(), 2);
        assert!(parse_rules("", 10, "").is_empty());
        assert!(parse_rules("```\n```", 10, "").is_empty());
        assert!(parse_rules("{\"Group 1\": \"A: Move forward\"}", 10, "").is_empty());
    }

    #[test]
    fn lines_copied_from_the_examples_are_not_rules() {
        // The shape of a real answer from a 135M-parameter model: the examples echoed, a
        // placeholder, one sentence of its own.
        let given = "Example 1:\nTask: Open the cap of a bottle.\nObjects, relative to the gripper:\n\
                     - bottle: x forward, y left, z below.\nCorrected: {\"Group 1\": \"C: Pitch up\"}\n";
        let answer = "The corrected rules are:\n(none yet)\n\nExample 2:\nTask: Open the cap of a bottle.\n\
                      - bottle: x forward, y left, z below\nCorrected: {\"Group 1\": \"C: Pitch up\"}\n\
                      1. Pitch up when the bottle is below.\n";
        assert_eq!(
            parse_rules(answer, 12, given),
            vec!["Pitch up when the bottle is below."]
        );
        // Without the examples, the echo would have been taken for rules.
        assert_eq!(parse_rules(answer, 12, "").len(), 4);
    }

    #[test]
    fn rules_are_the_same_whatever_their_case_spacing_and_final_stop() {
        assert!(same_rule(
            "Pitch up near the bottle.",
            "pitch up  near the Bottle"
        ));
        assert!(same_rule("  Move up..  ", "move up"));
        // A stop before trailing spaces (a hand-edited rule file) is still a final stop.
        assert!(same_rule("Move up. ", "Move up"));
        assert!(!same_rule("Pitch up", "Pitch down"));
        assert!(!same_rule("Move up.", "Move up. now"));
        assert_eq!(rule_identity("  Pitch\tup   near.. "), "pitch up near");
        assert_eq!(tidy_rule("  Pitch\tup\n near. "), "Pitch up near.");
    }

    #[test]
    fn an_example_answers_in_the_prompt_format() {
        let e = Example {
            state: String::new(),
            grounded: None,
            corrections: vec![
                (Direction::Up, Action::PitchUp),
                (Direction::Right, Action::RollRight),
            ],
        };
        assert_eq!(
            e.answer(),
            "{\"Group 1\": \"C: Pitch up\", \"Group 4\": \"B: Roll right\"}"
        );
    }
}
