//! The LLM methods: LAMS (rules learned from corrections), its ablations (Top-Action,
//! Num-State, Direct-Examples) and the Static LLM baseline, all one `ModeSwitcher` that differs
//! only in what it puts in the prompt, how it selects, and what it learns.

use super::{Context, Correction, Decision, Method, ModeSwitcher, RulesError, Trigger, ground};
use crate::core::action::PitchConvention;
use crate::core::grounding::{GroundedState, GroundingConfig, Style};
use crate::core::learning::{Example, Learning, parse_rules};
use crate::core::prompt::Prompts;
use crate::core::selection::{Prediction, SelectionConfig, select};
use crate::core::{Initiator, Mode};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// Which of the LLM methods.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// The full method: rules from corrections, second choice, phrases.
    Lams,
    /// No rules: never learns.
    StaticLlm,
    /// Always the most likely action (no second choice).
    TopAction,
    /// Signed numbers instead of phrases in the state.
    NumState,
    /// The examples themselves in the prompt instead of rules.
    DirectExamples,
}

impl Variant {
    fn style(self) -> Style {
        if self == Variant::NumState {
            Style::Numbers
        } else {
            Style::Phrases
        }
    }

    fn writes_rules(self) -> bool {
        matches!(self, Variant::Lams | Variant::TopAction | Variant::NumState)
    }

    fn learns(self) -> bool {
        self != Variant::StaticLlm
    }
}

/// Settings of the LLM methods.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LamsConfig {
    pub grounding: GroundingConfig,
    pub selection: SelectionConfig,
    /// How the rule writer's answer changes the rule list R.
    pub rule_update: RuleUpdate,
    /// The rule list R never grows beyond this (with `append`, the oldest rules give way).
    pub max_rules: usize,
    /// The rule writer sees at most this many of the latest examples.
    pub max_examples_for_rules: usize,
    /// Seeds the shuffles of rules and examples, so a run can be repeated.
    pub seed: u64,
}

impl Default for LamsConfig {
    fn default() -> Self {
        LamsConfig {
            grounding: GroundingConfig::default(),
            selection: SelectionConfig::default(),
            rule_update: RuleUpdate::default(),
            max_rules: 12,
            max_examples_for_rules: 40,
            seed: 0x1a45,
        }
    }
}

impl LamsConfig {
    pub fn validate(&self) -> Result<(), LamsConfigError> {
        self.selection.validate()?;
        self.grounding.validate()?;
        if self.max_rules == 0 || self.max_rules > 100 {
            return Err(LamsConfigError::MaxRules(self.max_rules));
        }
        Ok(())
    }
}

/// A `[lams]` setting out of range (named as under `[lams]`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LamsConfigError {
    #[error("selection.{0}")]
    Selection(#[from] crate::core::selection::ThresholdError),
    #[error("grounding.{0}")]
    Grounding(#[from] crate::core::grounding::GroundingError),
    #[error("max_rules = {0} must be between 1 and 100")]
    MaxRules(usize),
}

/// How the rule writer's answer changes the rule list R.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RuleUpdate {
    /// lams: the writer sees the current rules and the examples and returns the revised list,
    /// which replaces R (bounded by `max_rules`).
    #[default]
    Revise,
    /// The published system: the writer sees only the examples, and the rules it returns are
    /// added to R.
    Append,
}

/// Identical prompts are answered from here, without a call.
const CACHE_SIZE: usize = 256;

pub struct Lams {
    variant: Variant,
    prompts: Prompts,
    cfg: LamsConfig,
    /// Which rotation "Pitch up" is, for the state's offsets and the prompt's words.
    pitch: PitchConvention,
    learning: Learning,
    /// The order the rules (or, for Direct-Examples, the examples) stand in the prompt. It
    /// changes only when they change, so the prompt's prefix stays byte-identical between
    /// predictions and servers' prompt caches hit.
    order: Vec<usize>,
    rng: u64,
    /// The state of the last prediction: corrections become examples with it.
    last_state: Option<(String, GroundedState)>,
    /// The lines the last two states began with alike (the task, say): what the next state
    /// most likely begins with too, and so worth having in the server's cache.
    stable_state: String,
    /// The hash of the prompt whose answer is awaited.
    asked: Option<u64>,
    cache: HashMap<u64, Prediction>,
    dirty: bool,
}

impl Lams {
    pub fn new(
        variant: Variant,
        prompts: Prompts,
        cfg: LamsConfig,
        pitch: PitchConvention,
        learning: Learning,
    ) -> Lams {
        let mut lams = Lams {
            variant,
            prompts,
            pitch,
            rng: cfg.seed ^ 0x9e37_79b9_7f4a_7c15,
            cfg,
            learning,
            order: Vec::new(),
            last_state: None,
            stable_state: String::new(),
            asked: None,
            cache: HashMap::new(),
            dirty: false,
        };
        if !variant.learns() {
            lams.learning = Learning::default();
        }
        lams.learning.rules.truncate(cfg.max_rules);
        lams.reshuffle();
        lams
    }

    pub fn learning(&self) -> &Learning {
        &self.learning
    }

    /// The seeded generator of the shuffles.
    fn next_u64(&mut self) -> u64 {
        crate::core::splitmix64(&mut self.rng)
    }

    fn shuffled(&mut self, n: usize) -> Vec<usize> {
        let mut v: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            let j = (self.next_u64() % (i as u64 + 1)) as usize;
            v.swap(i, j);
        }
        v
    }

    fn reshuffle(&mut self) {
        let n = if self.variant == Variant::DirectExamples {
            self.learning.examples.len()
        } else {
            self.learning.rules.len()
        };
        self.order = self.shuffled(n);
    }

    fn prompt_rules(&self) -> Vec<String> {
        if !self.variant.writes_rules() {
            return Vec::new();
        }
        self.order
            .iter()
            .filter_map(|i| self.learning.rules.get(*i).cloned())
            .collect()
    }

    fn prompt_examples(&self) -> Vec<Example> {
        if self.variant != Variant::DirectExamples {
            return Vec::new();
        }
        self.order
            .iter()
            .filter_map(|i| self.learning.examples.get(*i).cloned())
            .collect()
    }

    /// The prediction prompt for a state's text, with the rules (or examples) as they stand.
    fn prompt_for(
        &self,
        state: &str,
    ) -> Result<crate::core::prompt::Prompt, crate::core::prompt::PromptError> {
        self.prompts.prediction(
            self.variant.style(),
            &self.cfg.grounding,
            self.pitch,
            &self.prompt_rules(),
            &self.prompt_examples(),
            state,
        )
    }

    fn state(&self, cx: &Context) -> (String, GroundedState) {
        ground(cx, &self.cfg.grounding, self.pitch, self.variant.style())
    }

    fn decide(&self, cx: &Context, prediction: &Prediction) -> Decision {
        let mut selection = self.cfg.selection;
        if self.variant == Variant::TopAction {
            selection.top_action = true;
        }
        let (mode, choices) = select(
            cx.mode,
            &prediction.distributions,
            cx.last_executed,
            &selection,
        );
        let initiators = choices.map(|c| c.map_or(Initiator::Llm, |c| c.initiator));
        Decision::Switch { mode, initiators }
    }
}

/// The longest run of whole lines that `a` and `b` both begin with.
fn common_lines<'a>(a: &'a str, b: &str) -> &'a str {
    let same = a.bytes().zip(b.bytes()).take_while(|(x, y)| x == y).count();
    // A newline is a character of its own: cutting after one never splits a character.
    match a.as_bytes()[..same].iter().rposition(|c| *c == b'\n') {
        Some(end) => &a[..=end],
        None => "",
    }
}

impl ModeSwitcher for Lams {
    fn method(&self) -> Method {
        self.variant.into()
    }

    fn start_mode(&self) -> Mode {
        Mode::TRANSLATE
    }

    fn on_trigger(&mut self, cx: &Context, _trigger: &Trigger) -> Decision {
        let (text, grounded) = self.state(cx);
        let prompt = match self.prompt_for(&text) {
            Ok(p) => p,
            // Templates are checked at start-up; should one still fail, keep the mode.
            Err(e) => {
                tracing::error!("cannot build the prompt: {e}");
                return Decision::Keep;
            }
        };
        if let Some((previous, _)) = &self.last_state {
            self.stable_state = common_lines(previous, &text).to_string();
        }
        self.last_state = Some((text, grounded));
        let hash = prompt.hash();
        if let Some(cached) = self.cache.get(&hash) {
            let mut p = cached.clone();
            p.cached = true;
            return self.decide(cx, &p);
        }
        self.asked = Some(hash);
        Decision::Ask(prompt)
    }

    fn on_prediction(&mut self, cx: &Context, prediction: &Prediction) -> Decision {
        if let Some(hash) = self.asked.take()
            && prediction.errors.iter().all(Option::is_none)
        {
            if self.cache.len() >= CACHE_SIZE {
                self.cache.clear();
            }
            self.cache.insert(hash, prediction.clone());
        }
        self.decide(cx, prediction)
    }

    fn on_correction(&mut self, cx: &Context, correction: &Correction) -> Decision {
        if !self.variant.learns() {
            return Decision::Keep;
        }
        let state = self.last_state.clone().unwrap_or_else(|| self.state(cx));
        let Some(example) = correction.example(state) else {
            return Decision::Keep;
        };
        self.learning.examples.push(example);
        self.dirty = true;
        if !self.variant.writes_rules() {
            self.reshuffle();
            return Decision::Keep;
        }
        let start = self
            .learning
            .examples
            .len()
            .saturating_sub(self.cfg.max_examples_for_rules);
        let order = self.shuffled(self.learning.examples.len() - start);
        let shuffled: Vec<Example> = order
            .iter()
            .map(|i| self.learning.examples[start + *i].clone())
            .collect();
        let current = match self.cfg.rule_update {
            RuleUpdate::Revise => Some(self.learning.rules.as_slice()),
            RuleUpdate::Append => None,
        };
        match self.prompts.rule_writing(
            &self.cfg.grounding,
            self.pitch,
            current,
            &shuffled,
            self.cfg.max_rules,
        ) {
            Ok(prompt) => Decision::WriteRules(prompt),
            Err(e) => {
                tracing::error!("cannot build the rule-writing prompt: {e}");
                Decision::Keep
            }
        }
    }

    fn on_rules_written(&mut self, _cx: &Context, text: &str) -> Result<(), RulesError> {
        // What the writer was shown of the examples is never a rule, however it is echoed.
        let given = self
            .prompts
            .examples_text(&self.learning.examples)
            .unwrap_or_default();
        let written = parse_rules(text, self.cfg.max_rules, &given);
        if written.is_empty() {
            return Err(RulesError::NoRules);
        }
        let rules = match self.cfg.rule_update {
            RuleUpdate::Revise => written,
            RuleUpdate::Append => {
                let mut all = self.learning.rules.clone();
                all.extend(written);
                let over = all.len().saturating_sub(self.cfg.max_rules);
                all.drain(..over);
                all
            }
        };
        if rules != self.learning.rules {
            self.learning.rules = rules;
            self.reshuffle();
            self.dirty = true;
        }
        Ok(())
    }

    fn prompt_now(&self, cx: &Context) -> Option<crate::core::prompt::Prompt> {
        let (text, _) = self.state(cx);
        let prompt = self.prompt_for(&text).ok()?;
        // A state answered before is answered from the cache, with no call to prepare.
        (!self.cache.contains_key(&prompt.hash())).then_some(prompt)
    }

    fn prompt_prefix(&self) -> Option<crate::core::prompt::Prompt> {
        let mut prompt = self.prompt_for(&self.stable_state).ok()?;
        // Only as far as the state's stable lines: what follows them is not known yet.
        let stable = prompt
            .user
            .find(&self.stable_state)
            .filter(|_| !self.stable_state.is_empty())
            .map_or(0, |at| at + self.stable_state.len());
        prompt.user.truncate(stable);
        Some(prompt)
    }

    fn panel_lines(&self) -> Vec<String> {
        if self.variant == Variant::DirectExamples {
            return self
                .prompt_examples()
                .iter()
                .map(|e| format!("example: {}", e.answer()))
                .collect();
        }
        self.prompt_rules()
    }

    fn set_rules(&mut self, rules: Vec<String>) -> bool {
        if !self.variant.writes_rules() {
            return false;
        }
        let rules: Vec<String> = rules
            .into_iter()
            .map(|r| r.trim().to_string())
            .filter(|r| !r.is_empty())
            .take(self.cfg.max_rules)
            .collect();
        if rules != self.learning.rules {
            self.learning.rules = rules;
            self.reshuffle();
            self.dirty = true;
        }
        true
    }

    fn examples(&self) -> Vec<Example> {
        self.learning.examples.clone()
    }

    fn stored_rules(&self) -> Option<Vec<String>> {
        // The methods that write rules are the ones whose rules can be edited.
        self.variant
            .writes_rules()
            .then(|| self.learning.rules.clone())
    }

    fn take_learning(&mut self) -> Option<Learning> {
        std::mem::take(&mut self.dirty).then(|| self.learning.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arm::ArmState;
    use crate::core::task::Task;
    use crate::core::{Action, Direction, Pose, Twist};
    use crate::session::methods::Correction;
    use std::time::Duration;

    /// A correction made and the rules written for it, under `rule_update`: the rule-writing
    /// prompt the method asked with and its rules afterwards.
    fn correct_then_write(
        lams: &mut Lams,
        cx: &Context,
        answer: &str,
    ) -> crate::core::prompt::Prompt {
        let mut after = *cx.mode;
        after.set(Direction::Up, Some(Action::PitchUp));
        let correction = Correction {
            before: *cx.mode,
            after,
            changed: vec![(Direction::Up, Some(Action::PitchUp))],
        };
        let Decision::WriteRules(prompt) = lams.on_correction(cx, &correction) else {
            panic!("a correction asks for rules");
        };
        lams.on_rules_written(cx, answer).unwrap();
        prompt
    }

    #[test]
    fn the_stable_state_is_the_whole_lines_two_states_share() {
        assert_eq!(
            common_lines("Task: pour.\nArm: 40\n", "Task: pour.\nArm: 41\n"),
            "Task: pour.\n"
        );
        assert_eq!(common_lines("same\n", "same\n"), "same\n");
        assert_eq!(common_lines("Task: a", "Task: b"), "");
        assert_eq!(common_lines("", "x\n"), "");
        // Characters that differ only in their last byte are never split.
        assert_eq!(common_lines("x\né\n", "x\nè\n"), "x\n");
    }

    #[test]
    fn revising_replaces_the_list_and_appending_adds_to_it_without_showing_it() {
        let task = Task::load("water-pouring", None).unwrap();
        let scene = task.scene(0).unwrap();
        let arm = ArmState {
            time: Duration::ZERO,
            pose: Pose::from_kinova([40.0, 35.0, 20.0, 180.0, 0.0, 90.0]),
            gripper: 0.0,
            twist: Twist::ZERO,
            faults: vec![],
        };
        let none = [None; 4];
        let mode = Mode::TRANSLATE;
        let cx = Context {
            now: Duration::ZERO,
            task: &task,
            scene: &scene,
            arm: Some(&arm),
            mode: &mode,
            last_executed: &none,
        };
        for update in [RuleUpdate::Revise, RuleUpdate::Append] {
            let cfg = LamsConfig {
                rule_update: update,
                max_rules: 3,
                ..LamsConfig::default()
            };
            let mut lams = Lams::new(
                Variant::Lams,
                Prompts::builtin(),
                cfg,
                PitchConvention::default(),
                Learning::default(),
            );
            let first = correct_then_write(&mut lams, &cx, "1. Rule A.\n2. Rule B.");
            let second = correct_then_write(&mut lams, &cx, "1. Rule C.\n2. Rule D.");
            let rules = lams.learning().rules.clone();
            match update {
                RuleUpdate::Revise => {
                    assert!(first.user.starts_with("Current rules:\n(none yet)"));
                    assert!(second.user.contains("1. Rule A.\n2. Rule B.\n"));
                    assert_eq!(rules, ["Rule C.", "Rule D."]);
                }
                RuleUpdate::Append => {
                    for p in [&first, &second] {
                        assert!(p.user.starts_with("Examples:\n"), "{}", p.user);
                        assert!(!p.user.contains("Rule A."));
                    }
                    assert!(second.user.contains("Example 2:"), "all examples");
                    // Added to the list; the oldest gives way beyond max_rules.
                    assert_eq!(rules, ["Rule B.", "Rule C.", "Rule D."]);
                }
            }
        }
    }
}
