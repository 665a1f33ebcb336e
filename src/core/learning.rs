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

/// Reads the rule writer's answer as rule writers write it. Rules come as numbered ("1. ",
/// "2) ", "Rule 3:") or bulleted ("- ", "* ", "• ") list items, or, in an answer with no list,
/// as lines of prose. Markdown emphasis and code marks are dropped from the text and the text
/// is kept ("**Pitch first:** pitch up…" → "Pitch first: pitch up…"). The lines under an item —
/// indented sub-bullets or text, or the bullets under a numbered lead-in such as
/// "1. **Lifting:**" — are joined to it as one rule. Headings are no rules: markdown headings,
/// a line ending in ':' with nothing after ("Here are the updated rules:"), a line in bold
/// alone, a short title ("Updated rules"), a lead-in with nothing under it. Nor are code
/// fences, JSON, blank lines, or remarks around a list: prose before or after it that speaks
/// of the rules ("These rules should help…"), or after it past a blank line. A rule copied
/// from `given` — the examples the writer was shown, which a small model tends to echo — is
/// not a rule, nor is [`NO_RULES_YET`]. Duplicates (ignoring case, spacing and a final full
/// stop) are dropped and at most `max` rules are kept.
pub fn parse_rules(text: &str, max: usize, given: &str) -> Vec<String> {
    let copied: Vec<String> = given
        .lines()
        .chain([NO_RULES_YET])
        .filter_map(|l| AnswerLine::read(l).text().map(|t| rule_identity(&t)))
        .collect();
    let mut rules: Vec<String> = Vec::new();
    let mut seen: Vec<String> = Vec::new();
    for rule in written_rules(text, &copied) {
        let key = rule_identity(&rule);
        if seen.contains(&key) || copied.contains(&key) {
            continue;
        }
        seen.push(key);
        rules.push(rule);
        if rules.len() >= max {
            break;
        }
    }
    rules
}

/// One line of the rule writer's answer, as read. Texts are plain: markup dropped, spacing
/// tidied.
#[derive(Debug, Clone, PartialEq)]
enum AnswerLine {
    Blank,
    /// Never part of a rule: a code fence, JSON, a horizontal rule.
    Markup,
    /// A markdown heading (no text), or a line that heads what follows (its text).
    Heading {
        indent: usize,
        text: Option<String>,
    },
    /// A numbered or bulleted list item, without its number or bullet.
    Item {
        indent: usize,
        numbered: bool,
        text: String,
    },
    /// Any other line.
    Prose {
        indent: usize,
        text: String,
    },
}

impl AnswerLine {
    fn read(line: &str) -> AnswerLine {
        let indent = line
            .chars()
            .take_while(|c| c.is_whitespace())
            .map(|c| if c == '\t' { 4 } else { 1 })
            .sum();
        let l = line.trim();
        if l.is_empty() {
            return AnswerLine::Blank;
        }
        if l.starts_with("```")
            || l.starts_with("~~~")
            || l.starts_with(['{', '[', '}', ']'])
            || is_horizontal_rule(l)
        {
            return AnswerLine::Markup;
        }
        if l.starts_with('#') {
            return AnswerLine::Heading { indent, text: None };
        }
        let bullet = strip_bullet(l);
        let rest = bullet.unwrap_or(l);
        let text = plain(rest);
        // Numbers are read from the plain text, so "**1.** …" and "**Rule 1:** …" are numbered.
        if let Some(after) = strip_number(&text) {
            return AnswerLine::Item {
                indent,
                numbered: bullet.is_none(),
                text: after.to_string(),
            };
        }
        if bullet.is_some() {
            return AnswerLine::Item {
                indent,
                numbered: false,
                text,
            };
        }
        let bold_alone = rest.len() > 2
            && rest.starts_with(['*', '_'])
            && rest.ends_with(['*', '_'])
            && !ends_with_one_of(&text, &['.', '!', '?']);
        if text.ends_with(':') || bold_alone || is_title(&text) {
            return AnswerLine::Heading {
                indent,
                text: Some(text),
            };
        }
        AnswerLine::Prose { indent, text }
    }

    /// The line's text, if it has any.
    fn text(self) -> Option<String> {
        match self {
            AnswerLine::Item { text, .. } | AnswerLine::Prose { text, .. } => Some(text),
            AnswerLine::Heading { text, .. } => text,
            AnswerLine::Blank | AnswerLine::Markup => None,
        }
    }
}

/// The rules of the answer as written, each as one line (before the echo and repeat filters).
fn written_rules(text: &str, copied: &[String]) -> Vec<String> {
    /// A rule being read: its lead and the lines joined to it.
    struct Draft {
        pieces: Vec<String>,
        item: bool,
        /// Prose after a blank line that followed a list item.
        past_gap: bool,
    }
    /// The list item the lines below it may join.
    struct Open {
        draft: usize,
        indent: usize,
        numbered: bool,
        /// Its text ends in ':' or it is a bare number ("**Rule 2:**"): the bullets that
        /// follow belong to it, and so does the next line of prose if nothing else came.
        lead_in: bool,
    }
    let mut drafts: Vec<Draft> = Vec::new();
    let mut open: Option<Open> = None;
    let mut listed = false;
    let mut gap = false;
    for line in text.lines() {
        let line = AnswerLine::read(line);
        let below = |indent: usize| open.as_ref().filter(|o| indent > o.indent).map(|o| o.draft);
        let awaited = open
            .as_ref()
            .filter(|o| o.lead_in && drafts[o.draft].pieces.len() == 1)
            .map(|o| o.draft);
        match line {
            AnswerLine::Blank => gap = listed,
            AnswerLine::Markup => {}
            AnswerLine::Heading { indent, text } => match (below(indent), text) {
                (Some(draft), Some(text)) => drafts[draft].pieces.push(text),
                _ => open = None,
            },
            AnswerLine::Item {
                indent,
                numbered,
                text,
            } => {
                let under = open
                    .as_ref()
                    .filter(|o| indent > o.indent || (o.numbered && o.lead_in && !numbered))
                    .map(|o| o.draft);
                match under {
                    Some(draft) => {
                        // A small model's echo of the examples is not part of a rule either.
                        if !copied.contains(&rule_identity(&text)) {
                            drafts[draft].pieces.push(text);
                        }
                    }
                    None => {
                        open = Some(Open {
                            draft: drafts.len(),
                            indent,
                            numbered,
                            lead_in: text.is_empty() || text.ends_with(':'),
                        });
                        drafts.push(Draft {
                            pieces: vec![text],
                            item: true,
                            past_gap: false,
                        });
                    }
                }
                listed = true;
                gap = false;
            }
            AnswerLine::Prose { indent, text } => match below(indent).or(awaited) {
                Some(draft) => drafts[draft].pieces.push(text),
                None => {
                    open = None;
                    drafts.push(Draft {
                        pieces: vec![text],
                        item: false,
                        past_gap: gap,
                    });
                }
            },
        }
    }
    let first_item = drafts.iter().position(|d| d.item);
    let last_item = drafts.iter().rposition(|d| d.item);
    drafts
        .iter()
        .enumerate()
        .filter(|(i, d)| {
            let outside = match (first_item, last_item) {
                (Some(first), Some(last)) => !d.item && (*i < first || *i > last),
                _ => false,
            };
            let remark = outside && d.pieces.iter().any(|p| speaks_of_rules(p));
            let closing = outside && d.past_gap;
            !remark && !closing
        })
        .filter_map(|(_, d)| joined(&d.pieces))
        .collect()
}

/// A rule from its lead and the lines joined to it; `None` when it says nothing (a lead-in
/// with nothing under it, a stray mark).
fn joined(pieces: &[String]) -> Option<String> {
    let mut rule = String::new();
    for (i, piece) in pieces.iter().enumerate() {
        if piece.is_empty() {
            continue;
        }
        if !rule.is_empty() {
            let separator = if ends_with_one_of(&rule, &['.', '!', '?', ':', ';', ',']) {
                " "
            } else if i == 1 {
                ": "
            } else {
                "; "
            };
            rule.push_str(separator);
        }
        rule.push_str(piece);
    }
    let rule = tidy_rule(&rule);
    (rule.len() >= 3 && !rule.ends_with(':')).then_some(rule)
}

/// `- `, `* `, `+ `, `• `, `a. `, `b) `, and a dash or dot close to the text ("-Pitch up"):
/// the line after its bullet.
fn strip_bullet(l: &str) -> Option<&str> {
    let mut chars = l.chars();
    let first = chars.next()?;
    let second = chars.next();
    let spaced = |c: Option<char>| c.is_some_and(char::is_whitespace);
    let width = match first {
        '-' | '•' | '–' | '◦' | '▪' | '‣' if second != Some('-') => first.len_utf8(),
        '*' | '+' if spaced(second) => 1,
        'a'..='z' if matches!(second, Some('.' | ')')) && spaced(chars.next()) => 2,
        _ => return None,
    };
    Some(l[width..].trim_start())
}

/// `12. `, `12) `, `12: `, `(12) `, `Rule 12: ` (and `.`, `)`, `-` after the number): the
/// text after its number. A decimal ("1.5 s") or a time ("10:30") is no number.
fn strip_number(text: &str) -> Option<&str> {
    let (rest, word) = match text.get(..5) {
        Some(w) if w.eq_ignore_ascii_case("rule ") => (&text[5..], true),
        _ => (text.strip_prefix('(').unwrap_or(text), false),
    };
    let digits = rest.chars().take_while(char::is_ascii_digit).count();
    if digits == 0 || digits > 3 {
        return None;
    }
    let after = &rest[digits..];
    let marks: &[char] = if word {
        &[':', '.', ')', '-', '–']
    } else {
        &['.', ')', ':']
    };
    let after = after.strip_prefix(marks)?;
    (after.is_empty() || after.starts_with(char::is_whitespace)).then(|| after.trim_start())
}

/// The text without markdown emphasis (`**`, `*`, `__`, `_` around words) and code marks, its
/// spacing tidied. An underscore inside a word (`theta_x`) stays.
fn plain(s: &str) -> String {
    let chars: Vec<char> = s.chars().collect();
    let in_word = |i: Option<usize>| {
        i.and_then(|i| chars.get(i))
            .is_some_and(|c| c.is_alphanumeric())
    };
    let mut out = String::with_capacity(s.len());
    for (i, &c) in chars.iter().enumerate() {
        match c {
            '*' | '`' => {}
            '_' if !(in_word(i.checked_sub(1)) && in_word(Some(i + 1))) => {}
            _ => out.push(c),
        }
    }
    tidy_rule(&out)
}

/// `---`, `***`, `___`.
fn is_horizontal_rule(l: &str) -> bool {
    ['-', '*', '_'].into_iter().any(|mark| {
        let marks = l.chars().filter(|c| *c == mark).count();
        marks >= 3 && l.chars().all(|c| c == mark || c == ' ')
    })
}

/// A short line naming the list: "Updated rules", "Revised rule list", "Rules".
fn is_title(text: &str) -> bool {
    let words: Vec<&str> = text.split_whitespace().collect();
    let last = words.last().map(|w| {
        w.trim_matches(|c: char| !c.is_alphanumeric())
            .to_lowercase()
    });
    words.len() <= 6 && matches!(last.as_deref(), Some("rules" | "list"))
}

/// Whether the text mentions the rules themselves ("Here are the revised rules based on…").
fn speaks_of_rules(text: &str) -> bool {
    text.split(|c: char| !c.is_alphanumeric())
        .any(|w| w.eq_ignore_ascii_case("rule") || w.eq_ignore_ascii_case("rules"))
}

/// Whether the text ends with one of `stops`, closing quotes and brackets aside.
fn ends_with_one_of(text: &str, stops: &[char]) -> bool {
    text.trim_end_matches(['"', '\'', '”', '’', ')'])
        .ends_with(stops)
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
                "Yaw left when the shelf is to the left",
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
    fn bold_lead_ins_keep_their_text_and_the_remarks_around_the_list_are_dropped() {
        // The shape GPT-4o-like models answer in: a preamble, numbered rules with a bold
        // lead-in, a closing remark.
        let answer = "Here are the updated rules:\n\n\
            1. **Pitch first:** When the bottle cap is below the gripper, map Up to \"Pitch up\" before moving down.\n\
            2. **Grasping the cap**: When the gripper is close to the bottle cap, map Down to \"Close gripper\".\n\
            3. **After a grasp:** Once the robot arm is holding the bottle cap, map Up to `Move up`.\n\
            4. *Pouring:* When holding the bottle above the bowl, map Left to \"Roll left\".\n\n\
            These rules should reduce the need for manual corrections.\n";
        assert_eq!(
            parse_rules(answer, 12, ""),
            [
                "Pitch first: When the bottle cap is below the gripper, map Up to \"Pitch up\" before moving down.",
                "Grasping the cap: When the gripper is close to the bottle cap, map Down to \"Close gripper\".",
                "After a grasp: Once the robot arm is holding the bottle cap, map Up to Move up.",
                "Pouring: When holding the bottle above the bowl, map Left to \"Roll left\".",
            ]
        );
    }

    #[test]
    fn sub_bullets_under_a_numbered_rule_are_part_of_it() {
        // Headed sections with sub-bullets (GPT-4o-like), blank lines between the items.
        let answer = "### Updated Rules\n\n\
            1. **Approaching the bottle cap:**\n   \
               - When the cap is below the gripper, map Down to \"Move down\".\n   \
               - When the cap is forward, map Up to \"Move forward\".\n\n\
            2. **Grasping:**\n\n   \
               - When the gripper is close to the cap in all directions, map Down to \"Close gripper\".\n\
            3. **Lifting:** After grasping the cap, map Up to \"Move up\".\n\
            4. **Opening the cap**\n   \
               - roll left while holding the cap\n   \
               - yaw stays on Left\n";
        assert_eq!(
            parse_rules(answer, 12, ""),
            [
                "Approaching the bottle cap: When the cap is below the gripper, map Down to \"Move down\". When the cap is forward, map Up to \"Move forward\".",
                "Grasping: When the gripper is close to the cap in all directions, map Down to \"Close gripper\".",
                "Lifting: After grasping the cap, map Up to \"Move up\".",
                "Opening the cap: roll left while holding the cap; yaw stays on Left",
            ]
        );
        // Bullets under a numbered lead-in join it unindented too; one with nothing under it,
        // and an unindented bullet after a whole rule, stand on their own.
        let answer = "1. **When approaching the bottle:**\n\
            - Map Up to \"Pitch up\" if the bottle is pitched more up.\n\
            - Map Down to \"Move down\" if the bottle is below.\n\
            2. **When holding the cap:**\n\
            3. Map Up to \"Move up\" when holding the cap.\n\
            - Map Left to \"Roll left\" to open the cap.\n";
        assert_eq!(
            parse_rules(answer, 12, ""),
            [
                "When approaching the bottle: Map Up to \"Pitch up\" if the bottle is pitched more up. Map Down to \"Move down\" if the bottle is below.",
                "Map Up to \"Move up\" when holding the cap.",
                "Map Left to \"Roll left\" to open the cap.",
            ]
        );
        // A bare number or a lead-in takes the line of prose after it, blank line or not.
        let answer = "**Rule 1:**\nPitch up when the bottle is below.\n\n**Rule 2:**\n\n\
                      Move down near the cap.\n3. **Lifting:**\nMap Up to Move up.\nYaw left near the shelf.\n";
        assert_eq!(
            parse_rules(answer, 12, ""),
            [
                "Pitch up when the bottle is below.",
                "Move down near the cap.",
                "Lifting: Map Up to Move up.",
                "Yaw left near the shelf.",
            ]
        );
        // Indented text and lettered items under a rule continue it.
        let answer = "1. Pitch first:\n   Pitch up before grasping the bottle.\n\
                      2. Near the shelf:\n    a. yaw left when the shelf is more left\n    b) move forward last\n";
        assert_eq!(
            parse_rules(answer, 12, ""),
            [
                "Pitch first: Pitch up before grasping the bottle.",
                "Near the shelf: yaw left when the shelf is more left; move forward last",
            ]
        );
    }

    #[test]
    fn small_models_shapes_are_read_too() {
        // A 7B-class local model: a chatty preamble, a bold heading, "Rule N:" bullets with
        // emphasis, a closing line.
        let answer = "Sure! Here are the revised rules based on the examples.\n\n**Rules:**\n\n\
            * Rule 1: If the bottle cap is below the gripper, use Move down for Group 2.\n\
            * **Rule 2:** If the gripper is close to the cap, use Close gripper for Group 2.\n\
            * _Rule 3_: Pitch up when theta_x of the bottle is more up.\n\nI hope this helps!\n";
        assert_eq!(
            parse_rules(answer, 12, ""),
            [
                "If the bottle cap is below the gripper, use Move down for Group 2.",
                "If the gripper is close to the cap, use Close gripper for Group 2.",
                "Pitch up when theta_x of the bottle is more up.",
            ]
        );
        // The list in a code fence, with a title and a rule line; other numberings.
        let answer = "```\nRevised rule list\n---\n1) Move down when the cap is below.\n\
                      2: Move up at 10:30 when holding the cap.\n\
                      Rule 4. Yaw right when the shelf is more right.\n```\n";
        assert_eq!(
            parse_rules(answer, 12, ""),
            [
                "Move down when the cap is below.",
                "Move up at 10:30 when holding the cap.",
                "Yaw right when the shelf is more right."
            ]
        );
        // No list at all: each line of prose is a rule; a decimal is no number.
        let answer = "Pitch up when the bottle is below the gripper.\n\n\
                      1.5 s after a grasp, map Up to Move up.\n**Updated rules**\n";
        assert_eq!(
            parse_rules(answer, 12, ""),
            [
                "Pitch up when the bottle is below the gripper.",
                "1.5 s after a grasp, map Up to Move up.",
            ]
        );
    }

    #[test]
    fn an_echoed_example_under_a_rule_is_not_joined_to_it() {
        let given = "Example 1:\nTask: Open the cap of a bottle.\nObjects, relative to the gripper:\n\
                     - bottle: x forward, y left, z below.\nCorrected: {\"Group 1\": \"C: Pitch up\"}\n";
        let answer = "1. **Pitch first:**\n   - bottle: x forward, y left, z below.\n   \
                      - Pitch up when the bottle is below.\n2. Task: Open the cap of a bottle.\n";
        assert_eq!(
            parse_rules(answer, 12, given),
            ["Pitch first: Pitch up when the bottle is below."]
        );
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
