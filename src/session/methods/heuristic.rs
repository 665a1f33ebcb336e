//! The heuristic switching baseline: the task split by hand into subtasks (declared in the
//! task file), each with a fixed best mode; the mode switches when the kinematic event that
//! ends a subtask happens (the gripper closing on an object, or letting it go).

use super::{Context, Decision, Method, ModeSwitcher, Trigger};
use crate::core::task::{Subtask, SubtaskEnd};
use crate::core::{Initiator, Mode};

pub struct Heuristic {
    subtasks: Vec<Subtask>,
    current: usize,
}

impl Heuristic {
    pub fn new(subtasks: Vec<Subtask>) -> Heuristic {
        Heuristic {
            subtasks,
            current: 0,
        }
    }

    /// The subtask in progress.
    pub fn current(&self) -> Option<&Subtask> {
        self.subtasks.get(self.current)
    }

    fn ends(until: &SubtaskEnd, trigger: &Trigger) -> bool {
        let named = |want: &Option<String>, got: &str| want.as_deref().is_none_or(|w| w == got);
        match (until, trigger) {
            (SubtaskEnd::Grasp { object }, Trigger::Grasp { object: got }) => named(object, got),
            (SubtaskEnd::Release { object }, Trigger::Release { object: got, .. }) => {
                named(object, got)
            }
            _ => false,
        }
    }
}

impl ModeSwitcher for Heuristic {
    fn method(&self) -> Method {
        Method::Heuristic
    }

    fn start_mode(&self) -> Mode {
        self.subtasks.first().map_or(Mode::TRANSLATE, |s| s.mode)
    }

    fn on_trigger(&mut self, _cx: &Context, trigger: &Trigger) -> Decision {
        if *trigger == Trigger::TaskStart {
            self.current = 0;
            return Decision::Keep;
        }
        let Some(until) = self.current().and_then(|s| s.until.as_ref()) else {
            return Decision::Keep;
        };
        if !Heuristic::ends(until, trigger) {
            return Decision::Keep;
        }
        self.current += 1;
        match self.current() {
            Some(next) => Decision::switch(next.mode, Initiator::Heuristic),
            None => Decision::Keep,
        }
    }

    fn panel_lines(&self) -> Vec<String> {
        // What the experimenter sees in the rules panel: the plan and where it stands.
        self.subtasks
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let mark = if i == self.current {
                    "▶"
                } else if i < self.current {
                    "✓"
                } else {
                    " "
                };
                format!("{mark} {}", s.name)
            })
            .collect()
    }
}
