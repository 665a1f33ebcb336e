//! The offline `memory` method: no LLM. At each trigger it finds the stored correction whose
//! grounded state is nearest the current one and applies its actions; with nothing near, the
//! mapping stays as it is.

use super::{Context, Correction, Decision, Method, ModeSwitcher, Trigger, ground};
use crate::core::action::PitchConvention;
use crate::core::grounding::{GroundedState, GroundingConfig, Style};
use crate::core::learning::Learning;
use crate::core::{Initiator, Mode};

/// States further apart than this (in mismatches) are not "near".
pub const MAX_DISTANCE: u32 = 6;

pub struct Memory {
    grounding: GroundingConfig,
    /// Which rotation "Pitch up" is, for the state's offsets.
    pitch: PitchConvention,
    learning: Learning,
    last: Option<(String, GroundedState)>,
    dirty: bool,
}

impl Memory {
    pub fn new(grounding: GroundingConfig, pitch: PitchConvention, learning: Learning) -> Memory {
        Memory {
            grounding,
            pitch,
            learning,
            last: None,
            dirty: false,
        }
    }

    fn state(&self, cx: &Context) -> (String, GroundedState) {
        ground(cx, &self.grounding, self.pitch, Style::Phrases)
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
    fn method(&self) -> Method {
        Method::Memory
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

    fn panel_lines(&self) -> Vec<String> {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arm::ArmState;
    use crate::core::task::Task;
    use crate::core::{Action, Direction, Pose, Twist};
    use std::time::Duration;

    fn arm(pose: [f64; 6]) -> ArmState {
        let pose = Pose::from_kinova(pose);
        ArmState {
            time: Duration::ZERO,
            pose,
            gripper: 0.0,
            twist: Twist::ZERO,
            faults: vec![],
        }
    }

    #[test]
    fn repeats_the_nearest_correction_and_keeps_the_mode_when_nothing_is_near() {
        let task = Task::load("water-pouring", None).unwrap();
        let scene = task.scene(0).unwrap();
        let mut m = Memory::new(
            GroundingConfig::default(),
            PitchConvention::default(),
            Learning::default(),
        );
        let none = [None; 4];
        let above_cap = arm([40.0, 35.0, 20.0, 180.0, 0.0, 90.0]);
        let mode = Mode::TRANSLATE;
        let cx = Context {
            now: Duration::ZERO,
            task: &task,
            scene: &scene,
            arm: Some(&above_cap),
            mode: &mode,
            last_executed: &none,
        };
        // Nothing remembered yet: keep.
        assert_eq!(m.on_trigger(&cx, &Trigger::Pause), Decision::Keep);
        // Above the cap the user wanted Move down on Down.
        let mut after = mode;
        after.set(Direction::Down, Some(Action::MoveDown));
        let correction = Correction {
            before: mode,
            after,
            changed: vec![(Direction::Down, Some(Action::MoveDown))],
        };
        assert_eq!(m.on_correction(&cx, &correction), Decision::Keep);
        assert_eq!(m.take_learning().unwrap().examples.len(), 1);
        // A little off the same spot, the same correction comes back, as the memory's.
        let near = arm([41.0, 34.0, 21.0, 180.0, 0.0, 90.0]);
        let cx = Context {
            arm: Some(&near),
            ..cx
        };
        assert_eq!(
            m.on_trigger(&cx, &Trigger::Pause),
            Decision::switch(after, Initiator::Memory)
        );
        // Far away, holding nothing near, with the gripper turned: nothing is near enough.
        let far = arm([80.0, -30.0, 60.0, 90.0, 0.0, 0.0]);
        let cx = Context {
            arm: Some(&far),
            ..cx
        };
        assert_eq!(m.on_trigger(&cx, &Trigger::Pause), Decision::Keep);
    }
}
