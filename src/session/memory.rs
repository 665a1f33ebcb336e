//! The offline `memory` method: no LLM. At each trigger it finds the stored correction whose
//! grounded state is nearest the current one and applies its actions; with nothing near, the
//! mapping stays as it is.

use super::switcher::{Context, Correction, Decision, ModeSwitcher, Trigger, ground};
use crate::core::grounding::{GroundedState, GroundingConfig, Style};
use crate::core::learning::Learning;
use crate::core::{Initiator, Mode};

/// States further apart than this (in mismatches) are not "near".
pub const MAX_DISTANCE: u32 = 6;

pub struct Memory {
    grounding: GroundingConfig,
    learning: Learning,
    last: Option<(String, GroundedState)>,
    dirty: bool,
}

impl Memory {
    pub fn new(grounding: GroundingConfig, learning: Learning) -> Memory {
        Memory {
            grounding,
            learning,
            last: None,
            dirty: false,
        }
    }

    fn state(&self, cx: &Context) -> (String, GroundedState) {
        ground(cx, &self.grounding, Style::Phrases)
    }
}

/// How unlike two grounded states are: one per differing relation, two for the gripper, three
/// for what is held.
pub fn distance(a: &GroundedState, b: &GroundedState) -> u32 {
    let mut d = if a.gripper_closed != b.gripper_closed {
        2
    } else {
        0
    };
    for o in &a.objects {
        match b.objects.iter().find(|p| p.name == o.name) {
            Some(p) => {
                d += o
                    .relations
                    .iter()
                    .zip(p.relations.iter())
                    .filter(|(x, y)| x != y)
                    .count() as u32;
                if o.held != p.held {
                    d += 3;
                }
                if o.dropped != p.dropped {
                    d += 1;
                }
            }
            None => d += 6,
        }
    }
    d
}

impl ModeSwitcher for Memory {
    fn name(&self) -> &'static str {
        "memory"
    }

    fn start_mode(&self) -> Mode {
        Mode::TRANSLATE
    }

    fn on_trigger(&mut self, cx: &Context, _trigger: &Trigger) -> Decision {
        let (text, now) = self.state(cx);
        let nearest = self
            .learning
            .examples
            .iter()
            .enumerate()
            .filter_map(|(i, e)| e.grounded.as_ref().map(|g| (distance(&now, g), i, e)))
            // The nearest; among equals the latest.
            .min_by_key(|(d, i, _)| (*d, usize::MAX - i));
        self.last = Some((text, now));
        match nearest {
            Some((d, _, e)) if d <= MAX_DISTANCE => {
                let mut mode = *cx.mode;
                for (dir, a) in &e.corrections {
                    mode.set(*dir, Some(*a));
                }
                Decision::switch(mode, Initiator::Memory)
            }
            _ => Decision::Keep,
        }
    }

    fn on_correction(&mut self, cx: &Context, correction: &Correction) -> Decision {
        let state = self.last.clone().unwrap_or_else(|| self.state(cx));
        let Some(example) = correction.example(state) else {
            return Decision::Keep;
        };
        self.learning.examples.push(example);
        self.dirty = true;
        Decision::Keep
    }

    fn prefetches_or_asks(&self) -> bool {
        false
    }

    fn rules(&self) -> Vec<String> {
        self.learning
            .examples
            .iter()
            .rev()
            .take(20)
            .map(|e| format!("remembered: {}", e.answer()))
            .collect()
    }

    fn take_learning(&mut self) -> Option<Learning> {
        std::mem::take(&mut self.dirty).then(|| self.learning.clone())
    }
}
