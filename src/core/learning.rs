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

/// Reads the rule writer's answer: one rule per line, numbered ("1. ", "2) ") or bulleted
/// ("- ", "* "); other lines that look like prose are taken as rules too, headings and empty
/// lines are skipped. Duplicates (ignoring case, spacing and a final full stop) are dropped and
/// at most `max` rules are kept.
pub fn parse_rules(text: &str, max: usize) -> Vec<String> {
    let mut rules: Vec<String> = Vec::new();
    let mut seen: Vec<String> = Vec::new();
    for line in text.lines() {
        let mut l = line.trim();
        // Fences, headings, JSON and the like are not rules.
        if l.is_empty()
            || l.starts_with("```")
            || l.ends_with(':')
            || l.starts_with(['#', '{', '[', '}', ']'])
        {
            continue;
        }
        // Strip "12. ", "12) ", "- ", "* ", "• ".
        let digits = l.chars().take_while(|c| c.is_ascii_digit()).count();
        if digits > 0 && l[digits..].starts_with(['.', ')']) {
            l = l[digits + 1..].trim_start();
        } else if let Some(rest) = l.strip_prefix(['-', '*', '•']) {
            l = rest.trim_start();
        }
        let l = l.trim().trim_matches('*').trim();
        if l.len() < 3 {
            continue;
        }
        let key: String = l
            .trim_end_matches('.')
            .split_whitespace()
            .collect::<Vec<_>>()
            .join(" ")
            .to_lowercase();
        if seen.contains(&key) {
            continue;
        }
        seen.push(key);
        rules.push(l.to_string());
        if rules.len() >= max {
            break;
        }
    }
    rules
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbered_and_bulleted_rules_are_read_and_bounded() {
        let text = "Here are the rules:\n\n1. Pitch up before grasping the bottle.\n2) Use Move down near the cap.\n- Roll right to align with the book.\n* **Yaw left** when the shelf is to the left\n3. pitch up before grasping  the bottle\n";
        let r = parse_rules(text, 10);
        assert_eq!(
            r,
            vec![
                "Pitch up before grasping the bottle.",
                "Use Move down near the cap.",
                "Roll right to align with the book.",
                "Yaw left** when the shelf is to the left",
            ]
        );
        assert_eq!(parse_rules(text, 2).len(), 2);
        assert!(parse_rules("", 10).is_empty());
        assert!(parse_rules("```\n```", 10).is_empty());
        assert!(parse_rules("{\"Group 1\": \"A: Move forward\"}", 10).is_empty());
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
