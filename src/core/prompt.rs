//! The prompt templates (`prompts/*.md`) and how they are filled: the mode-prediction prompt
//! `[l_pre, l_rule, l_pose]` and the rule-writing prompt. The templates are embedded; the
//! user's replacements in `<config dir>/prompts/` are read by `store` (`Prompts::load`, in
//! `store::assets`) and handed in as text.

use crate::core::action::{Action, Direction, PitchConvention};
use crate::core::grounding::{AngleRange, GroundingConfig, Style};
pub use crate::core::learning::Example;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The extension of a template's file: `prompts/<name>.md`.
pub const TEMPLATE_EXT: &str = "md";

/// The templates of the default prompt set, by name (the file name without `.md`). Every
/// prompt set has these names; one that leaves a template out uses this one.
pub const TEMPLATES: [(&str, &str); 8] = [
    ("predict", include_str!("../../prompts/predict.md")),
    (
        "legend-phrases",
        include_str!("../../prompts/legend-phrases.md"),
    ),
    (
        "legend-numbers",
        include_str!("../../prompts/legend-numbers.md"),
    ),
    (
        "rules-header",
        include_str!("../../prompts/rules-header.md"),
    ),
    (
        "examples-header",
        include_str!("../../prompts/examples-header.md"),
    ),
    ("example", include_str!("../../prompts/example.md")),
    ("state", include_str!("../../prompts/state.md")),
    ("rule-writer", include_str!("../../prompts/rule-writer.md")),
];

/// The name of the prompt set in `prompts/`.
pub const DEFAULT_SET: &str = "default";

/// The built-in prompt sets besides the default: each a folder of templates under
/// `profiles/<set>/`, replacing the default's of the same name.
pub const BUILTIN_SETS: [(&str, &[(&str, &str)]); 1] = [(
    "paper",
    &[
        ("predict", include_str!("../../profiles/paper/predict.md")),
        (
            "legend-phrases",
            include_str!("../../profiles/paper/legend-phrases.md"),
        ),
        (
            "legend-numbers",
            include_str!("../../profiles/paper/legend-numbers.md"),
        ),
        (
            "rules-header",
            include_str!("../../profiles/paper/rules-header.md"),
        ),
        (
            "examples-header",
            include_str!("../../profiles/paper/examples-header.md"),
        ),
        ("example", include_str!("../../profiles/paper/example.md")),
        ("state", include_str!("../../profiles/paper/state.md")),
        (
            "rule-writer",
            include_str!("../../profiles/paper/rule-writer.md"),
        ),
    ],
)];

/// The built-in templates of prompt set `set` that differ from the default's, or `None` when
/// no such set is built in.
pub fn builtin_set(set: &str) -> Option<&'static [(&'static str, &'static str)]> {
    if set == DEFAULT_SET {
        return Some(&[]);
    }
    BUILTIN_SETS
        .iter()
        .find(|(name, _)| *name == set)
        .map(|(_, t)| *t)
}

/// A chat prompt: the system part is the stable prefix (instructions, then rules), the user
/// part the state, so servers' prompt caches can reuse the prefix.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Prompt {
    pub system: String,
    pub user: String,
}

impl Prompt {
    /// A stable 64-bit FNV-1a hash of the whole prompt, for caches and logs.
    pub fn hash(&self) -> u64 {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for b in self.system.bytes().chain([0u8]).chain(self.user.bytes()) {
            h ^= b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
        h
    }

    /// The stable part alone: the system part, with an empty user part.
    pub fn prefix(&self) -> Prompt {
        Prompt {
            system: self.system.clone(),
            user: String::new(),
        }
    }

    pub fn len(&self) -> usize {
        self.system.len() + self.user.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[derive(Debug, thiserror::Error)]
pub enum PromptError {
    #[error("cannot read prompt template {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error(
        "prompt template {name}: unknown placeholder {{{{{placeholder}}}}}; known here: {known}"
    )]
    UnknownPlaceholder {
        name: String,
        placeholder: String,
        known: String,
    },
    #[error("prompt template {name}: a '{{{{' is not closed")]
    Unclosed { name: String },
    #[error("unknown prompt set '{set}'; prompt sets: {known}")]
    UnknownSet { set: String, known: String },
}

#[derive(Debug, Clone)]
pub struct Prompts {
    templates: BTreeMap<&'static str, String>,
}

impl Prompts {
    pub fn builtin() -> Prompts {
        Prompts {
            templates: TEMPLATES.iter().map(|(n, t)| (*n, t.to_string())).collect(),
        }
    }

    /// The built-ins with some replaced by name (the user's files, which `store` reads), then
    /// checked: a broken template fails at start-up, not at the first prediction. A name that
    /// is not a template's is ignored.
    pub fn with_overrides(
        overrides: impl IntoIterator<Item = (&'static str, String)>,
    ) -> Result<Prompts, PromptError> {
        let mut p = Prompts::builtin();
        for (name, text) in overrides {
            if let Some(template) = p.templates.get_mut(name) {
                *template = text;
            }
        }
        p.check()?;
        Ok(p)
    }

    /// Renders every template with sample values, so a broken override is found early.
    pub fn check(&self) -> Result<(), PromptError> {
        let g = GroundingConfig::default();
        let example = Example {
            grounded: None,
            state: "s".into(),
            corrections: vec![],
        };
        self.prediction(
            Style::Phrases,
            &g,
            PitchConvention::default(),
            &["a rule".into()],
            &[],
            "state",
        )?;
        self.prediction(
            Style::Numbers,
            &g,
            PitchConvention::default(),
            &[],
            std::slice::from_ref(&example),
            "state",
        )?;
        self.rule_writing(
            &g,
            PitchConvention::default(),
            Some(&[]),
            std::slice::from_ref(&example),
            10,
        )?;
        self.rule_writing(&g, PitchConvention::default(), None, &[example], 10)?;
        Ok(())
    }

    /// The text of template `name`, as this set has it.
    pub fn template(&self, name: &str) -> Option<&str> {
        self.templates.get(name).map(String::as_str)
    }

    fn fill(&self, name: &'static str, vars: &[(&str, &str)]) -> Result<String, PromptError> {
        fill(name, &self.templates[name], vars)
    }

    /// The mode-prediction prompt: `l_pre` (with the state legend for `style`), then the rules
    /// (or, for Direct-Examples, the examples) in the order given, then the state.
    pub fn prediction(
        &self,
        style: Style,
        grounding: &GroundingConfig,
        pitch: PitchConvention,
        rules: &[String],
        examples: &[Example],
        state: &str,
    ) -> Result<Prompt, PromptError> {
        let legend_name = match style {
            Style::Phrases => "legend-phrases",
            Style::Numbers => "legend-numbers",
        };
        let close_cm = fmt_num(grounding.close_cm);
        let close_deg = fmt_num(grounding.close_deg);
        let step_cm = fmt_num(grounding.position_step_cm);
        let step_deg = fmt_num(grounding.angle_step_deg);
        let legend = self.fill(
            legend_name,
            &[
                ("close_cm", &close_cm),
                ("close_deg", &close_deg),
                ("position_step_cm", &step_cm),
                ("angle_step_deg", &step_deg),
                ("angle_range", angle_range(grounding)),
            ],
        )?;
        let mut system = self.fill(
            "predict",
            &[
                ("state_legend", legend.trim_end()),
                ("groups", &groups_text()),
                ("answer_example", &answer_example()),
                ("answer_format", &answer_format()),
                ("pitch", pitch.description()),
            ],
        )?;
        if !rules.is_empty() {
            let list: Vec<String> = rules
                .iter()
                .enumerate()
                .map(|(i, r)| format!("{}. {}", i + 1, r.trim()))
                .collect();
            system.push('\n');
            system.push_str(&self.fill("rules-header", &[("rules", &list.join("\n"))])?);
        }
        if !examples.is_empty() {
            system.push('\n');
            let text = self.examples_text(examples)?;
            system.push_str(&self.fill("examples-header", &[("examples", &text)])?);
        }
        let user = self.fill(
            "state",
            &[
                ("state", state),
                ("answer_format", &answer_format()),
                ("answer_example", &answer_example()),
            ],
        )?;
        Ok(Prompt {
            system: system.trim_end().to_string() + "\n",
            user,
        })
    }

    /// The rule-writing prompt (`l_pre-rule`): the current rules (`None`: the writer is not
    /// shown any, and its rules are added to the list) and the examples, in the order given
    /// (the caller shuffles).
    pub fn rule_writing(
        &self,
        grounding: &GroundingConfig,
        pitch: PitchConvention,
        rules: Option<&[String]>,
        examples: &[Example],
        max_rules: usize,
    ) -> Result<Prompt, PromptError> {
        let system = self.fill(
            "rule-writer",
            &[
                ("groups", &groups_text()),
                ("max_rules", &max_rules.to_string()),
                ("answer_format", &answer_format()),
                ("angle_range", angle_range(grounding)),
                ("pitch", pitch.description()),
            ],
        )?;
        let mut user = String::new();
        if let Some(rules) = rules {
            user.push_str("Current rules:\n");
            if rules.is_empty() {
                user.push_str(crate::core::learning::NO_RULES_YET);
                user.push('\n');
            }
            for (i, r) in rules.iter().enumerate() {
                user.push_str(&format!("{}. {}\n", i + 1, r.trim()));
            }
            user.push('\n');
        }
        user.push_str("Examples:\n");
        user.push_str(&self.examples_text(examples)?);
        Ok(Prompt { system, user })
    }

    /// The examples as the rule writer and Direct-Examples are shown them, each through the
    /// `example` template, a blank line between two.
    pub fn examples_text(&self, examples: &[Example]) -> Result<String, PromptError> {
        let mut out = Vec::with_capacity(examples.len());
        for (i, e) in examples.iter().enumerate() {
            out.push(self.fill(
                "example",
                &[
                    ("number", &(i + 1).to_string()),
                    ("state", e.state.trim_end()),
                    ("answer", &e.answer()),
                ],
            )?);
        }
        Ok(out.join("\n"))
    }
}

/// The range the state writes the arm's angles in, in words.
fn angle_range(grounding: &GroundingConfig) -> &'static str {
    match grounding.angles {
        AngleRange::Signed => "from -180 to 180",
        AngleRange::Full => "from 0 to 360",
    }
}

fn fmt_num(v: f64) -> String {
    if v.fract() == 0.0 {
        format!("{v:.0}")
    } else {
        format!("{v}")
    }
}

/// The four groups with their letters, as every prompt lists them.
pub fn groups_text() -> String {
    Direction::ALL
        .iter()
        .map(|d| {
            let opts: Vec<String> = d
                .group()
                .iter()
                .map(|a| format!("{}: {}", a.letter(), a.label()))
                .collect();
            format!(
                "Group {} ({}): {}",
                d.group_number(),
                d.name(),
                opts.join(", ")
            )
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// A complete, valid answer: the grouped "up/down + left/right" mode.
pub fn answer_example() -> String {
    let pick = [
        Action::MoveUp,
        Action::MoveDown,
        Action::MoveLeft,
        Action::MoveRight,
    ];
    let parts: Vec<String> = pick
        .iter()
        .map(|a| {
            format!(
                "\"Group {}\": \"{}: {}\"",
                a.direction().group_number(),
                a.letter(),
                a.label()
            )
        })
        .collect();
    format!("{{{}}}", parts.join(", "))
}

/// The shape of an answer, for the prompts that state it: each group's letters and a stand-in
/// for the action.
pub fn answer_format() -> String {
    let parts: Vec<String> = Direction::ALL
        .iter()
        .map(|d| {
            let letters: Vec<String> = d.group().iter().map(|a| a.letter().to_string()).collect();
            format!(
                "\"Group {n}\": \"{}: <the most likely action of group {n}>\"",
                letters.join("/"),
                n = d.group_number()
            )
        })
        .collect();
    format!("{{{}}}", parts.join(", "))
}

/// Replaces each `{{name}}` with its value; any other placeholder is an error, which names the
/// template by its file (`rules-header.md`), as the user knows it.
fn fill(name: &str, template: &str, vars: &[(&str, &str)]) -> Result<String, PromptError> {
    let file = || format!("{name}.{TEMPLATE_EXT}");
    let mut out = String::with_capacity(template.len() + 256);
    let mut rest = template;
    while let Some(start) = rest.find("{{") {
        out.push_str(&rest[..start]);
        let after = &rest[start + 2..];
        let end = after
            .find("}}")
            .ok_or_else(|| PromptError::Unclosed { name: file() })?;
        let key = after[..end].trim();
        match vars.iter().find(|(k, _)| *k == key) {
            Some((_, v)) => out.push_str(v),
            None => {
                return Err(PromptError::UnknownPlaceholder {
                    name: file(),
                    placeholder: key.into(),
                    known: vars.iter().map(|(k, _)| *k).collect::<Vec<_>>().join(", "),
                });
            }
        }
        rest = &after[end + 2..];
    }
    out.push_str(rest);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::action::PitchConvention;

    #[test]
    fn every_template_renders_without_leftover_placeholders() {
        let p = Prompts::builtin();
        p.check().unwrap();
        let g = GroundingConfig::default();
        let ex = Example {
            grounded: None,
            state: "Task: t\n".into(),
            corrections: vec![(Direction::Up, Action::PitchUp)],
        };
        for prompt in [
            p.prediction(
                Style::Phrases,
                &g,
                PitchConvention::default(),
                &["Pitch up before grasping the bottle.".into()],
                &[],
                "Task: t\n",
            )
            .unwrap(),
            p.prediction(
                Style::Numbers,
                &g,
                PitchConvention::default(),
                &[],
                std::slice::from_ref(&ex),
                "Task: t\n",
            )
            .unwrap(),
            p.rule_writing(
                &g,
                PitchConvention::default(),
                Some(&["Old rule.".into()]),
                std::slice::from_ref(&ex),
                12,
            )
            .unwrap(),
        ] {
            for text in [&prompt.system, &prompt.user] {
                assert!(!text.contains("{{") && !text.contains("}}"), "{text}");
            }
        }
        let pred = p
            .prediction(
                Style::Phrases,
                &g,
                PitchConvention::default(),
                &["Pitch up before grasping the bottle.".into()],
                &[],
                "S",
            )
            .unwrap();
        assert!(
            pred.system.contains(
                "Group 1 (up): A: Move forward, B: Move up, C: Pitch up, D: Open gripper"
            )
        );
        assert!(
            pred.system
                .contains("Group 4 (right): A: Move right, B: Roll right, C: Yaw right\n")
        );
        assert!(pred.system.contains("within 5 cm or 15 degrees"));
        assert!(
            pred.system
                .contains("\n1. Pitch up before grasping the bottle.")
        );
        assert_eq!(pred.user, "S");
        let num = p
            .prediction(
                Style::Numbers,
                &g,
                PitchConvention::default(),
                &[],
                &[ex],
                "S",
            )
            .unwrap();
        assert!(num.system.contains("signed numbers"));
        assert!(
            num.system
                .contains("Corrected: {\"Group 1\": \"C: Pitch up\"}")
        );
        let rw = p
            .rule_writing(&g, PitchConvention::default(), Some(&[]), &[], 12)
            .unwrap();
        assert!(rw.system.contains("at most 12 rules"));
        assert!(rw.user.contains("(none yet)"));
    }

    #[test]
    fn every_json_answer_in_the_prompts_is_valid_and_names_actions_one_way() {
        let p = Prompts::builtin();
        let pred = p
            .prediction(
                Style::Phrases,
                &GroundingConfig::default(),
                PitchConvention::default(),
                &[],
                &[],
                "S",
            )
            .unwrap();
        let example = answer_example();
        assert!(pred.system.contains(&example));
        let v: serde_json::Value = serde_json::from_str(&example).unwrap();
        let obj = v.as_object().unwrap();
        assert_eq!(obj.len(), 4);
        for (k, v) in obj {
            let n: usize = k.strip_prefix("Group ").unwrap().parse().unwrap();
            let s = v.as_str().unwrap();
            let (letter, label) = s.split_once(": ").unwrap();
            let a = Action::from_label(label).unwrap();
            assert_eq!(a.label(), label, "one name per action");
            assert_eq!(a.direction().group_number(), n);
            assert_eq!(a.letter().to_string(), letter);
        }
        let ex = Example {
            grounded: None,
            state: String::new(),
            corrections: vec![(Direction::Left, Action::YawLeft)],
        };
        let v: serde_json::Value = serde_json::from_str(&ex.answer()).unwrap();
        assert_eq!(v["Group 3"], "C: Yaw left");
        // No template uses another name for an action ("Rotate up" and the like).
        for (name, text) in TEMPLATES {
            for wrong in ["Rotate", "rotate up", "Turn left", "Increase"] {
                assert!(!text.contains(wrong), "{name} says {wrong}");
            }
        }
    }

    #[test]
    fn a_broken_override_is_named_by_its_file_and_only_templates_are_replaced() {
        let e = Prompts::with_overrides([("rules-header", "Rules: {{rulez}}".into())])
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "prompt template rules-header.md: unknown placeholder {{rulez}}; known here: rules"
        );
        let p = Prompts::with_overrides([("nonsense", "{{x}}".into())]).unwrap();
        assert_eq!(p.templates.len(), TEMPLATES.len());
        assert!(!p.templates.contains_key("nonsense"));
    }

    /// The default set with a built-in set's templates over it.
    fn set(name: &str) -> Prompts {
        Prompts::with_overrides(
            builtin_set(name)
                .unwrap()
                .iter()
                .map(|(n, t)| (*n, t.to_string())),
        )
        .unwrap()
    }

    #[test]
    fn the_published_set_has_the_papers_sections_and_repeats_the_format_after_the_state() {
        for (name, _) in BUILTIN_SETS {
            set(name).check().unwrap();
            for (template, _) in builtin_set(name).unwrap() {
                assert!(
                    TEMPLATES.iter().any(|(n, _)| n == template),
                    "{name}/{template} is not a template's name"
                );
            }
        }
        let p = set("paper");
        let g = GroundingConfig {
            angles: AngleRange::Full,
            ..GroundingConfig::default()
        };
        let pred = p
            .prediction(
                Style::Phrases,
                &g,
                PitchConvention::default(),
                &["Rule one.".into()],
                &[],
                "STATE\n",
            )
            .unwrap();
        let mut at = 0;
        for section in [
            "**Objective**",
            "**Data Structures**",
            "**Definition of Most Likely Actions**",
            "**Output Requirements**",
            "**Rules**",
        ] {
            let found = pred.system[at..]
                .find(section)
                .unwrap_or_else(|| panic!("{section} missing or out of order"));
            at += found;
        }
        assert!(pred.system.contains("from 0 to 360"));
        assert!(pred.system.contains(&answer_format()));
        assert!(pred.system.contains("1. Rule one."));
        // No phrase-to-action hints in the published legend.
        assert!(!pred.system.contains("brings the gripper to it"));
        let state_at = pred.user.find("STATE").unwrap();
        let format_at = pred.user.rfind(&answer_format()).unwrap();
        assert!(state_at < format_at, "the format follows the state");
        // The default set keeps its hints and asks for the state alone.
        let ours = Prompts::builtin()
            .prediction(
                Style::Phrases,
                &g,
                PitchConvention::default(),
                &[],
                &[],
                "STATE\n",
            )
            .unwrap();
        assert!(
            ours.system
                .contains("Move forward brings the gripper to it")
        );
        assert_eq!(ours.user, "STATE\n");
        // Examples read "Most likely action(s)" in the published set.
        let ex = Example {
            grounded: None,
            state: "S".into(),
            corrections: vec![(Direction::Left, Action::YawLeft)],
        };
        assert_eq!(
            p.examples_text(std::slice::from_ref(&ex)).unwrap(),
            "Example 1:\nS\nMost likely action(s): {\"Group 3\": \"C: Yaw left\"}\n"
        );
        assert_eq!(
            Prompts::builtin()
                .examples_text(std::slice::from_ref(&ex))
                .unwrap(),
            "Example 1:\nS\nCorrected: {\"Group 3\": \"C: Yaw left\"}\n"
        );
    }

    #[test]
    fn the_appending_rule_writer_sees_the_examples_only() {
        let g = GroundingConfig::default();
        let ex = Example {
            grounded: None,
            state: "S".into(),
            corrections: vec![(Direction::Up, Action::PitchUp)],
        };
        for p in [Prompts::builtin(), set("paper")] {
            let revise = p
                .rule_writing(
                    &g,
                    PitchConvention::default(),
                    Some(&["Old.".into()]),
                    std::slice::from_ref(&ex),
                    12,
                )
                .unwrap();
            assert!(revise.user.starts_with("Current rules:\n1. Old.\n"));
            let append = p
                .rule_writing(
                    &g,
                    PitchConvention::default(),
                    None,
                    std::slice::from_ref(&ex),
                    12,
                )
                .unwrap();
            assert!(
                append.user.starts_with("Examples:\nExample 1:\nS\n"),
                "{}",
                append.user
            );
            assert!(!append.user.contains("Old.") && !append.user.contains("(none yet)"));
        }
        let paper = set("paper")
            .rule_writing(&g, PitchConvention::default(), None, &[ex], 12)
            .unwrap();
        assert!(paper.system.contains("**Objective**"));
        assert!(paper.system.contains("Group 1 (up): A: Move forward"));
    }

    #[test]
    fn the_pitch_description_follows_the_convention() {
        let p = Prompts::builtin();
        for pitch in [PitchConvention::TipUp, PitchConvention::ThetaX] {
            let g = GroundingConfig::default();
            let pred = p
                .prediction(Style::Phrases, &g, pitch, &[], &[], "S")
                .unwrap();
            assert!(pred.system.contains(pitch.description()), "{pitch:?}");
        }
    }

    #[test]
    fn the_prefix_is_byte_identical_for_the_same_rules() {
        let p = Prompts::builtin();
        let g = GroundingConfig::default();
        let rules = vec!["A.".to_string(), "B.".to_string()];
        let ask = |state| {
            p.prediction(
                Style::Phrases,
                &g,
                PitchConvention::default(),
                &rules,
                &[],
                state,
            )
            .unwrap()
        };
        let (a, b) = (ask("state one"), ask("state two"));
        assert_eq!(a.system, b.system);
        assert_ne!(a.hash(), b.hash());
    }
}
