//! Choosing each direction's action from the LLM's letter probabilities: the most likely
//! action `d*`, or the second `d**` when `d*` is what the user just did in that direction and
//! `d**` is likely enough (the pause said "I want something else").

use super::Initiator;
use super::action::{Action, Direction, Mode};
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// The probability of each of a direction's actions, in group order, summing to 1.
pub type Distribution = Vec<(Action, f64)>;

/// A prediction as the session receives it: per direction (`Direction::ALL` order) the
/// probability of each action of its group, or why that direction could not be read.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Prediction {
    pub distributions: [Option<Distribution>; 4],
    pub errors: [Option<String>; 4],
    /// Time from request to answer.
    pub latency: Duration,
    /// Tokens the call used (prompt and completion), when the server said.
    pub tokens: Option<u32>,
    /// Served from the cache of identical prompts, without a call.
    pub cached: bool,
    /// The answer's text as the server sent it (logged beside the prediction, not in it).
    #[serde(skip)]
    pub reply: String,
}

impl Prediction {
    /// A prediction that puts all probability on one mode (the `memory` method, tests).
    pub fn certain(mode: &Mode) -> Prediction {
        let mut p = Prediction::default();
        for a in Direction::ALL.into_iter().filter_map(|d| mode.get(d)) {
            p.set_certain(a);
        }
        p
    }

    /// Puts all of `action`'s direction's probability on `action` (mock and oracle answers).
    pub fn set_certain(&mut self, action: Action) {
        let d = action.direction();
        self.distributions[d.index()] = Some(
            d.group()
                .iter()
                .map(|g| (*g, if *g == action { 1.0 } else { 0.0 }))
                .collect(),
        );
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SelectionConfig {
    /// `d**` is taken when its probability is above this (paper: 0.2; the published code's
    /// configs: 0.1).
    pub second_choice_threshold: f64,
    /// The Top-Action ablation: always take `d*`.
    pub top_action: bool,
}

impl Default for SelectionConfig {
    fn default() -> Self {
        SelectionConfig {
            second_choice_threshold: 0.2,
            top_action: false,
        }
    }
}

impl SelectionConfig {
    pub fn validate(&self) -> Result<(), ThresholdError> {
        let t = self.second_choice_threshold;
        if (0.0..1.0).contains(&t) {
            Ok(())
        } else {
            Err(ThresholdError(t))
        }
    }
}

/// A second-choice threshold that is not a probability below 1.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("second_choice_threshold = {0} must be at least 0 and below 1")]
pub struct ThresholdError(pub f64);

/// One direction's choice.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Choice {
    pub action: Action,
    pub probability: f64,
    /// `Initiator::Llm` for `d*`, `Initiator::SecondChoice` for `d**`.
    pub initiator: Initiator,
}

/// The action with the highest probability, then the runner-up (ties go to group order).
fn ranked(dist: &Distribution) -> Vec<(Action, f64)> {
    let mut v: Vec<(Action, f64)> = dist
        .iter()
        .copied()
        .filter(|(_, p)| p.is_finite())
        .collect();
    v.sort_by(|a, b| b.1.total_cmp(&a.1));
    v
}

/// Chooses for one direction. `just_executed` is the action the user last executed with this
/// direction before the call.
pub fn choose(
    dist: &Distribution,
    just_executed: Option<Action>,
    cfg: &SelectionConfig,
) -> Option<Choice> {
    let r = ranked(dist);
    let (best, p_best) = *r.first()?;
    if !cfg.top_action
        && just_executed == Some(best)
        && let Some(&(second, p_second)) = r.get(1)
        && p_second > cfg.second_choice_threshold
    {
        return Some(Choice {
            action: second,
            probability: p_second,
            initiator: Initiator::SecondChoice,
        });
    }
    Some(Choice {
        action: best,
        probability: p_best,
        initiator: Initiator::Llm,
    })
}

/// Chooses for all four directions. A direction without a distribution keeps its mapping.
pub fn select(
    current: &Mode,
    dists: &[Option<Distribution>; 4],
    just_executed: &[Option<Action>; 4],
    cfg: &SelectionConfig,
) -> (Mode, [Option<Choice>; 4]) {
    let mut mode = *current;
    let mut choices = [None; 4];
    for d in Direction::ALL {
        let i = d.index();
        if let Some(dist) = &dists[i]
            && let Some(c) = choose(dist, just_executed[i], cfg)
            && c.action.direction() == d
        {
            mode.set(d, Some(c.action));
            choices[i] = Some(c);
        }
    }
    (mode, choices)
}

#[cfg(test)]
mod tests {
    use super::*;
    use Action::*;

    fn up(p: [f64; 4]) -> Distribution {
        vec![
            (MoveForward, p[0]),
            (MoveUp, p[1]),
            (PitchUp, p[2]),
            (OpenGripper, p[3]),
        ]
    }

    #[test]
    fn the_most_likely_action_wins_when_it_was_not_just_executed() {
        let c = choose(
            &up([0.1, 0.6, 0.3, 0.0]),
            Some(MoveForward),
            &SelectionConfig::default(),
        )
        .unwrap();
        assert_eq!((c.action, c.initiator), (MoveUp, Initiator::Llm));
        let c = choose(&up([0.1, 0.6, 0.3, 0.0]), None, &SelectionConfig::default()).unwrap();
        assert_eq!(c.action, MoveUp);
    }

    #[test]
    fn second_choice_at_below_and_above_the_threshold() {
        let cfg = SelectionConfig::default();
        // Above 0.2: the second choice.
        let c = choose(&up([0.0, 0.7, 0.21, 0.09]), Some(MoveUp), &cfg).unwrap();
        assert_eq!((c.action, c.initiator), (PitchUp, Initiator::SecondChoice));
        assert!((c.probability - 0.21).abs() < 1e-12);
        // Exactly at 0.2: not above, so d* stays.
        let c = choose(&up([0.0, 0.8, 0.2, 0.0]), Some(MoveUp), &cfg).unwrap();
        assert_eq!((c.action, c.initiator), (MoveUp, Initiator::Llm));
        // Below: d* stays.
        let c = choose(&up([0.05, 0.8, 0.15, 0.0]), Some(MoveUp), &cfg).unwrap();
        assert_eq!(c.action, MoveUp);
        // The published code's threshold 0.1 takes it.
        let c = choose(
            &up([0.05, 0.8, 0.15, 0.0]),
            Some(MoveUp),
            &SelectionConfig {
                second_choice_threshold: 0.1,
                ..cfg
            },
        )
        .unwrap();
        assert_eq!(c.action, PitchUp);
    }

    #[test]
    fn top_action_always_takes_the_first() {
        let cfg = SelectionConfig {
            top_action: true,
            ..SelectionConfig::default()
        };
        let c = choose(&up([0.0, 0.5, 0.5, 0.0]), Some(MoveUp), &cfg).unwrap();
        assert_eq!((c.action, c.initiator), (MoveUp, Initiator::Llm));
    }

    #[test]
    fn a_missing_direction_keeps_its_mapping() {
        let dists = [Some(up([0.0, 0.0, 1.0, 0.0])), None, None, None];
        let (mode, choices) = select(
            &Mode::TRANSLATE,
            &dists,
            &[None; 4],
            &SelectionConfig::default(),
        );
        assert_eq!(mode.get(Direction::Up), Some(PitchUp));
        assert_eq!(mode.get(Direction::Down), Some(MoveBackward));
        assert!(choices[1].is_none());
        // A distribution naming another group's action is ignored, not applied.
        let wrong = [Some(vec![(MoveLeft, 1.0)]), None, None, None];
        let (mode, _) = select(
            &Mode::TRANSLATE,
            &wrong,
            &[None; 4],
            &SelectionConfig::default(),
        );
        assert_eq!(mode, Mode::TRANSLATE);
        // An empty or NaN distribution too.
        let bad = [Some(vec![]), Some(vec![(MoveDown, f64::NAN)]), None, None];
        assert_eq!(
            select(
                &Mode::TRANSLATE,
                &bad,
                &[None; 4],
                &SelectionConfig::default()
            )
            .0,
            Mode::TRANSLATE
        );
    }
}
