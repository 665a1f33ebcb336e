//! The methods that choose modes, behind one trait: the session asks them at its triggers and
//! tells them about the user's corrections. This module ships the baselines without a
//! predictor: Manual (D-pad only) and Grouped Mapping (X cycles four fixed modes).

use crate::arm::ArmState;
use crate::core::scene::Scene;
use crate::core::{Action, Direction, GROUPED_MODES, Initiator, Mode, Time};
use crate::store::task::Task;
use serde::Serialize;

/// What the session knows when it asks a method.
pub struct Context<'a> {
    pub now: Time,
    pub task: &'a Task,
    pub scene: &'a Scene,
    pub arm: Option<&'a ArmState>,
    pub mode: &'a Mode,
    /// Per direction (`Direction::ALL` order), the action the user last executed with it since
    /// the last automatic switch: the second-choice rule needs it.
    pub last_executed: &'a [Option<Action>; 4],
}

/// Why the session asks for a mode.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Trigger {
    /// The trial started.
    TaskStart,
    /// The stick has been neutral for the pause time after a movement.
    Pause,
    /// The gripper closed on an object.
    Grasp { object: String },
    /// The gripper let an object go.
    Release { object: String, dropped: bool },
}

/// A user's manual correction, committed at the movement that followed it.
#[derive(Debug, Clone, PartialEq)]
pub struct Correction {
    /// The mode the method had set.
    pub before: Mode,
    /// The mode the user moved with.
    pub after: Mode,
    /// The changed directions and their new actions.
    pub changed: Vec<(Direction, Option<Action>)>,
}

/// A method's answer.
#[derive(Debug, Clone, PartialEq)]
pub enum Decision {
    Keep,
    Switch { mode: Mode, initiator: Initiator },
}

pub trait ModeSwitcher: Send {
    /// The method's name as the command line and the logs spell it.
    fn name(&self) -> &'static str;
    fn start_mode(&self) -> Mode;
    /// Whether the D-pad may change single directions (Grouped Mapping uses X only).
    fn uses_dpad(&self) -> bool {
        true
    }
    /// X was pressed: the next whole mode, for methods that cycle groups.
    fn on_cycle(&mut self, _current: &Mode) -> Option<Mode> {
        None
    }
    fn on_trigger(&mut self, _cx: &Context, _trigger: &Trigger) -> Decision {
        Decision::Keep
    }
    fn on_correction(&mut self, _cx: &Context, _correction: &Correction) -> Decision {
        Decision::Keep
    }
    /// The rules the method has learned, in prompt order.
    fn rules(&self) -> Vec<String> {
        Vec::new()
    }
}

/// No automatic switching: a fixed start mode and the D-pad.
pub struct Manual {
    pub start: Mode,
}

impl ModeSwitcher for Manual {
    fn name(&self) -> &'static str {
        "manual"
    }
    fn start_mode(&self) -> Mode {
        self.start
    }
}

/// Grouped Mapping: X cycles METHOD's four fixed modes; the D-pad is not used.
#[derive(Default)]
pub struct Grouped {
    index: usize,
}

impl ModeSwitcher for Grouped {
    fn name(&self) -> &'static str {
        "grouped"
    }
    fn start_mode(&self) -> Mode {
        GROUPED_MODES[0]
    }
    fn uses_dpad(&self) -> bool {
        false
    }
    fn on_cycle(&mut self, current: &Mode) -> Option<Mode> {
        // Resynchronise if the mode was set from elsewhere.
        if GROUPED_MODES[self.index] != *current
            && let Some(i) = GROUPED_MODES.iter().position(|m| m == current)
        {
            self.index = i;
        }
        self.index = (self.index + 1) % GROUPED_MODES.len();
        Some(GROUPED_MODES[self.index])
    }
}

/// The methods lams knows, by name.
pub const METHODS: &[&str] = &["manual", "grouped"];

pub fn method(name: &str) -> Result<Box<dyn ModeSwitcher>, String> {
    match name {
        "manual" => Ok(Box::new(Manual {
            start: Mode::TRANSLATE,
        })),
        "grouped" => Ok(Box::new(Grouped::default())),
        other => Err(format!(
            "unknown method '{other}'; methods: {}",
            METHODS.join(", ")
        )),
    }
}
