//! Reads the answer letters out of a [`Completion`] and turns the token alternatives at each
//! letter's position into a probability for every action of that group (docs/ARCHITECTURE.md,
//! "The method's numbers": the answer). Pure: no I/O.
//!
//! The token texts are joined with their byte offsets and scanned tolerantly: the JSON may sit
//! in ```json fences or among other text, keys may be spaced or cased oddly, and the letter is
//! the first character of the value that is neither a space nor a quote. At that token, every
//! alternative that spells the same letter (`C`, ` C`, `"C`, `C:` — not `Close`) adds to it;
//! letters outside the group and non-letters are dropped, and what is left is renormalised.

use super::completion::{Completion, to_prob};
use crate::core::{Action, Direction};
use serde::{Deserialize, Serialize};

/// What the answer said for one direction, with the probability the model gave each action.
/// Serialisable, so session logs can carry it and `shadow` can replay it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroupReading {
    pub direction: Direction,
    /// Every action of the group, in group order, summing to 1.
    pub probabilities: Vec<(Action, f64)>,
    /// The probability that went to the group's valid letters at the letter position, before
    /// renormalising: near 1 means the model had no other kind of answer in mind; low means
    /// much of its mass was on tokens that are no answer (`{`, `E`, `Close`, …). 0 when the
    /// server's numbers put nothing on a valid letter (the text's letter then gets 1).
    /// 1 when `from_text_only`.
    pub covered_mass: f64,
    /// The action whose letter the text has.
    pub chosen: Action,
    /// No log-probabilities were available for this letter: the text's letter has
    /// probability 1 and the others 0, which says nothing about the model's doubt.
    pub from_text_only: bool,
}

impl GroupReading {
    /// The probability of `action` (0 for an action outside the group).
    pub fn probability(&self, action: Action) -> f64 {
        self.probabilities
            .iter()
            .find(|(a, _)| *a == action)
            .map_or(0.0, |(_, p)| *p)
    }

    /// The group's actions, most likely first (ties in group order).
    pub fn ranked(&self) -> Vec<(Action, f64)> {
        let mut r = self.probabilities.clone();
        r.sort_by(|a, b| b.1.total_cmp(&a.1));
        r
    }

    fn one_hot(direction: Direction, chosen: Action, covered_mass: f64, text_only: bool) -> Self {
        GroupReading {
            direction,
            probabilities: direction
                .group()
                .iter()
                .map(|a| (*a, if *a == chosen { 1.0 } else { 0.0 }))
                .collect(),
            covered_mass,
            chosen,
            from_text_only: text_only,
        }
    }
}

/// Why one group of the answer could not be read. The direction keeps its mapping.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, thiserror::Error)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum ReadError {
    #[error("the answer has no \"Group {group}\" ({} direction)", direction_name(*group))]
    MissingGroup { group: usize },
    #[error(
        "the answer was cut off before \"Group {group}\" was complete ({} direction); raise \
         max_tokens",
        direction_name(*group)
    )]
    Truncated { group: usize },
    #[error(
        "\"Group {group}\" answered '{letter}', which is not one of its letters A–{}",
        last_letter(*group)
    )]
    InvalidLetter { group: usize, letter: char },
    #[error(
        "\"Group {group}\" has no answer letter (it says {found:?}); expected e.g. \"C: Pitch up\""
    )]
    NoLetter { group: usize, found: String },
}

fn direction_of(group: usize) -> Option<Direction> {
    Direction::ALL.get(group.wrapping_sub(1)).copied()
}

fn direction_name(group: usize) -> &'static str {
    direction_of(group).map_or("unknown", Direction::name)
}

fn last_letter(group: usize) -> char {
    let n = direction_of(group).map_or(1, |d| d.group().len());
    (b'A' + n as u8 - 1) as char
}

/// The action a letter names in direction `d`'s group, if it names one.
fn action_for(d: Direction, letter: char) -> Option<Action> {
    let i = (letter as u32).checked_sub('A' as u32)? as usize;
    d.group().get(i).copied()
}

/// What the scan found for one group.
#[derive(Debug, Clone, PartialEq)]
enum Slot {
    /// The letter and its byte offset in the scanned text.
    Letter {
        offset: usize,
        letter: char,
    },
    /// The key is there but its value starts with something that is no letter.
    NoLetter(String),
    /// The text ends inside the key or before the value.
    Cut,
    Absent,
}

/// Finds each group's answer letter in `text`. A quoted key (`"Group 1":`) beats an unquoted
/// one (prose such as `Group 1: C`), a complete value beats one the text ends in, and among
/// equals the last wins: a model that drafts or corrects its answer (or reasons first, as
/// thinking models do) gives its final word last.
fn scan(text: &str) -> [Slot; 4] {
    let b = text.as_bytes();
    // (quoted, slot) per group
    let mut best: [Option<(bool, Slot)>; 4] = Default::default();
    let mut i = 0;
    while i + 5 <= b.len() {
        if !b[i..i + 5].eq_ignore_ascii_case(b"group")
            || (i > 0 && b[i - 1].is_ascii_alphanumeric())
        {
            i += 1;
            continue;
        }
        let quoted = b[..i]
            .iter()
            .rev()
            .find(|c| !c.is_ascii_whitespace())
            .is_some_and(|c| *c == b'"' || *c == b'\'');
        let found = key_at(text, i + 5);
        i += 5;
        let Some((group, slot)) = found else {
            continue;
        };
        let entry = &mut best[group - 1];
        let rank = |quoted: bool, slot: &Slot| (quoted, *slot != Slot::Cut);
        let better = match entry {
            None => true,
            Some((q, s)) => rank(quoted, &slot) >= rank(*q, s),
        };
        if better {
            *entry = Some((quoted, slot));
        }
    }
    best.map(|e| e.map_or(Slot::Absent, |(_, s)| s))
}

/// After the word "group" at byte `at`: the group number and what its value starts with, or
/// `None` if this is no key (`Group 5`, `group of`, no colon).
fn key_at(text: &str, at: usize) -> Option<(usize, Slot)> {
    let b = text.as_bytes();
    let mut j = at;
    let skip = |j: &mut usize, set: &dyn Fn(u8) -> bool| {
        while *j < b.len() && set(b[*j]) {
            *j += 1;
        }
    };
    skip(&mut j, &|c| c == b' ' || c == b'_' || c == b'-');
    let &digit = b.get(j)?;
    if !(b'1'..=b'4').contains(&digit) || b.get(j + 1).is_some_and(u8::is_ascii_digit) {
        return None;
    }
    let group = (digit - b'0') as usize;
    j += 1;
    skip(&mut j, &|c| {
        c.is_ascii_whitespace() || c == b'"' || c == b'\''
    });
    match b.get(j) {
        None => return Some((group, Slot::Cut)),
        Some(b':') => j += 1,
        Some(_) => return None,
    }
    skip(&mut j, &|c| {
        c.is_ascii_whitespace() || c == b'"' || c == b'\''
    });
    let Some(&c) = b.get(j) else {
        return Some((group, Slot::Cut));
    };
    let next_is_word = b.get(j + 1).is_some_and(u8::is_ascii_alphanumeric);
    if c.is_ascii_uppercase() && !next_is_word {
        Some((
            group,
            Slot::Letter {
                offset: j,
                letter: c as char,
            },
        ))
    } else {
        let found: String = text[j..]
            .chars()
            .take_while(|c| *c != '"' && *c != '\n' && *c != ',')
            .take(24)
            .collect();
        Some((group, Slot::NoLetter(found)))
    }
}

/// The error, or the action, for one group's slot.
fn resolve(d: Direction, slot: &Slot, cut_off: bool) -> Result<(Action, usize), ReadError> {
    let group = d.group_number();
    match slot {
        Slot::Letter { offset, letter } => {
            action_for(d, *letter)
                .map(|a| (a, *offset))
                .ok_or(ReadError::InvalidLetter {
                    group,
                    letter: *letter,
                })
        }
        Slot::NoLetter(found) => Err(ReadError::NoLetter {
            group,
            found: found.clone(),
        }),
        Slot::Cut => Err(ReadError::Truncated { group }),
        Slot::Absent if cut_off => Err(ReadError::Truncated { group }),
        Slot::Absent => Err(ReadError::MissingGroup { group }),
    }
}

/// The four groups' actions from the answer text alone, in `Direction::ALL` order.
pub fn parse_answer(text: &str) -> [Result<Action, ReadError>; 4] {
    let slots = scan(text);
    Direction::ALL.map(|d| resolve(d, &slots[d.index()], false).map(|(a, _)| a))
}

/// The four groups' readings from a completion, in `Direction::ALL` order.
pub fn read_letters(c: &Completion) -> [Result<GroupReading, ReadError>; 4] {
    let cut_off = c.finish_reason.as_deref() == Some("length");
    let text_slots = scan(&c.text);
    let text_only = |d: Direction| {
        resolve(d, &text_slots[d.index()], cut_off)
            .map(|(a, _)| GroupReading::one_hot(d, a, 1.0, true))
    };
    if c.tokens.is_empty() {
        return Direction::ALL.map(text_only);
    }
    let mut stream = String::new();
    let mut starts = Vec::with_capacity(c.tokens.len());
    for t in &c.tokens {
        starts.push(stream.len());
        stream.push_str(&t.token);
    }
    let slots = scan(&stream);
    Direction::ALL.map(|d| {
        // Tokens that do not cover the group (a server listing only some) leave the text.
        if slots[d.index()] == Slot::Absent && text_slots[d.index()] != Slot::Absent {
            return text_only(d);
        }
        let (chosen, offset) = resolve(d, &slots[d.index()], cut_off)?;
        let i = starts.partition_point(|s| *s <= offset) - 1;
        Ok(reading_at(d, chosen, &c.tokens[i], offset - starts[i]))
    })
}

/// The reading at the letter's token; `within` is the letter's byte offset inside the token.
fn reading_at(
    d: Direction,
    chosen: Action,
    token: &super::completion::TokenLogprob,
    within: usize,
) -> GroupReading {
    let prefix = &token.token[..within];
    let chosen_listed = token.top.iter().any(|(t, _)| *t == token.token);
    if token.top.is_empty() && token.logprob.is_nan() {
        return GroupReading::one_hot(d, chosen, 1.0, true);
    }
    let alternatives = token
        .top
        .iter()
        .map(|(t, lp)| (t.as_str(), *lp))
        .chain((!chosen_listed).then_some((token.token.as_str(), token.logprob)));
    let mut mass = vec![0.0; d.group().len()];
    for (text, lp) in alternatives {
        if let Some(i) = letter_of(text, prefix)
            .and_then(|l| action_for(d, l))
            .and_then(|a| d.group().iter().position(|g| *g == a))
        {
            mass[i] += to_prob(lp);
        }
    }
    let covered: f64 = mass.iter().sum();
    if !(covered.is_finite() && covered > 0.0) {
        return GroupReading::one_hot(d, chosen, 0.0, false);
    }
    GroupReading {
        direction: d,
        probabilities: d
            .group()
            .iter()
            .zip(&mass)
            .map(|(a, m)| (*a, m / covered))
            .collect(),
        covered_mass: covered.min(1.0),
        chosen,
        from_text_only: false,
    }
}

/// The letter an alternative token spells at the letter position: after the chosen token's
/// own prefix (if it shares it) and any spaces and quotes, one uppercase letter not followed by
/// another letter or digit.
fn letter_of(alt: &str, prefix: &str) -> Option<char> {
    let rest = alt.strip_prefix(prefix).unwrap_or(alt);
    let rest = rest.trim_start_matches(|c: char| c.is_whitespace() || c == '"' || c == '\'');
    let mut chars = rest.chars();
    let c = chars.next().filter(char::is_ascii_uppercase)?;
    match chars.next() {
        Some(n) if n.is_ascii_alphanumeric() => None,
        _ => Some(c),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alternatives_spell_letters_or_not() {
        for (alt, want) in [
            ("C", Some('C')),
            (" C", Some('C')),
            ("\"C", Some('C')),
            (" \"C", Some('C')),
            ("C:", Some('C')),
            ("C\"", Some('C')),
            ("Close", None),
            ("Cap", None),
            ("C1", None),
            ("c", None),
            ("{", None),
            ("", None),
            ("\"", None),
        ] {
            assert_eq!(letter_of(alt, ""), want, "{alt:?}");
        }
        assert_eq!(letter_of(": \"B", ": \""), Some('B'));
        assert_eq!(letter_of(":B", ": \""), None);
    }

    #[test]
    fn scan_is_tolerant_of_spacing_fences_and_prose() {
        let text = "Sure! Group 1: B is what I'd pick.\n```json\n{ \"group1\" :\"C: Pitch up\",\n\
                    \"Group  2\": \" C: Pitch down\", 'Group 3': 'A: Move left', \"Group 4\": \"A\"}\n```";
        let got = parse_answer(text);
        assert_eq!(got[0], Ok(Action::PitchUp));
        assert_eq!(got[1], Ok(Action::PitchDown));
        assert_eq!(got[2], Ok(Action::MoveLeft));
        assert_eq!(got[3], Ok(Action::MoveRight));
        // Unquoted prose counts when there is nothing better.
        assert_eq!(parse_answer("Group 3: B")[2], Ok(Action::RollLeft));
        // A corrected answer: the last complete one counts.
        let text = r#"<think>maybe {"Group 1": "A: Move forward"}</think> {"Group 1": "B: Move up"} {"Group 1": "#;
        assert_eq!(parse_answer(text)[0], Ok(Action::MoveUp));
    }

    #[test]
    fn bad_answers_are_errors() {
        let got = parse_answer(
            r#"{"Group 1": "E: Fly", "Group 2": "Close gripper", "Group 3": "D: Move left"}"#,
        );
        assert_eq!(
            got[0],
            Err(ReadError::InvalidLetter {
                group: 1,
                letter: 'E'
            })
        );
        assert_eq!(
            got[1],
            Err(ReadError::NoLetter {
                group: 2,
                found: "Close gripper".into()
            })
        );
        assert_eq!(
            got[2],
            Err(ReadError::InvalidLetter {
                group: 3,
                letter: 'D'
            })
        );
        assert_eq!(got[3], Err(ReadError::MissingGroup { group: 4 }));
        assert!(got[2].as_ref().unwrap_err().to_string().contains("A–C"));
        assert_eq!(
            parse_answer(r#"{"Group 1": ""#)[0],
            Err(ReadError::Truncated { group: 1 })
        );
        assert_eq!(
            parse_answer(r#"{"Group 1"#)[0],
            Err(ReadError::Truncated { group: 1 })
        );
        assert_eq!(
            parse_answer("Group 5: A")[0],
            Err(ReadError::MissingGroup { group: 1 })
        );
        assert_eq!(
            parse_answer("Group 12: A")[0],
            Err(ReadError::MissingGroup { group: 1 })
        );
        assert_eq!(
            parse_answer("")[3],
            Err(ReadError::MissingGroup { group: 4 })
        );
    }

    #[test]
    fn readings_and_errors_round_trip_through_json_logs() {
        let r = GroupReading::one_hot(Direction::Left, Action::YawLeft, 0.5, false);
        let back: GroupReading = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
        assert_eq!(back, r);
        let e = ReadError::InvalidLetter {
            group: 3,
            letter: 'D',
        };
        let json = serde_json::to_string(&e).unwrap();
        assert!(json.contains("invalid-letter"), "{json}");
        assert_eq!(serde_json::from_str::<ReadError>(&json).unwrap(), e);
    }
}
