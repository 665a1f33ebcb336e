//! The methods that choose modes, behind one trait: the session asks them at its triggers,
//! hands them the LLM's answers, and tells them about the user's corrections. This module has
//! the trait and what it speaks of; `registry` names the methods and builds them, `baselines`
//! has the two without a predictor (Manual and Grouped Mapping).

pub mod baselines;
pub mod heuristic;
pub mod lams;
pub mod memory;
pub mod registry;

pub use baselines::{Grouped, Manual};
pub use registry::{Method, MethodError, MethodSetup, Switching, Traits, UnknownMethod, method};

use crate::arm::ArmState;
use crate::core::action::PitchConvention;
use crate::core::grounding::{GroundedState, GroundingConfig, Style};
use crate::core::learning::{Example, Learning};
use crate::core::prompt::Prompt;
use crate::core::scene::Scene;
use crate::core::selection::Prediction;
use crate::core::task::Task;
use crate::core::{Action, Direction, Initiator, Mode, Time};
use serde::{Deserialize, Serialize};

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
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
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

/// The state as a method grounds it: `l_pose` (in `style`, its offsets signed as `pitch`
/// names the pitch) and the same as data. Before the arm has reported, the task's start stands
/// in for it.
pub fn ground(
    cx: &Context,
    cfg: &GroundingConfig,
    pitch: PitchConvention,
    style: Style,
) -> (String, GroundedState) {
    let (pose, gripper) = cx.arm.map_or((cx.task.start, cx.task.start_gripper), |a| {
        (a.pose, a.gripper)
    });
    let grounded = GroundedState::new(cx.scene, &pose, gripper, cfg, pitch);
    (grounded.text(&cx.task.description, style, cfg), grounded)
}

impl Correction {
    /// The example this correction makes in `state` (the state of the prediction it
    /// corrected): only the changed directions, each with the action the user chose. `None`
    /// when nothing was changed to an action.
    pub fn example(&self, (state, grounded): (String, GroundedState)) -> Option<Example> {
        let corrections: Vec<(Direction, Action)> = self
            .changed
            .iter()
            .filter_map(|(d, a)| a.map(|a| (*d, a)))
            .collect();
        (!corrections.is_empty()).then_some(Example {
            state,
            grounded: Some(grounded),
            corrections,
        })
    }
}

/// A method's answer.
#[derive(Debug, Clone, PartialEq)]
pub enum Decision {
    Keep,
    /// Set this mode; `initiators` says who chose each direction (`Direction::ALL` order).
    Switch {
        mode: Mode,
        initiators: [Initiator; 4],
    },
    /// Ask the LLM for a mode with this prompt; the answer comes to `on_prediction`.
    Ask(Prompt),
    /// Ask the LLM to rewrite the rules with this prompt; the answer comes to
    /// `on_rules_written`.
    WriteRules(Prompt),
}

impl Decision {
    /// A switch in which one initiator chose every direction.
    pub fn switch(mode: Mode, initiator: Initiator) -> Decision {
        Decision::Switch {
            mode,
            initiators: [initiator; 4],
        }
    }
}

/// Why a rule writer's answer was not used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RulesError {
    #[error("the rule writer's answer held no rules")]
    NoRules,
}

/// A method at work. What kind of method it is (how the user switches with it, whether it asks
/// an LLM, whether it prefetches) is not the switcher's to say: `Method::traits` says it.
pub trait ModeSwitcher: Send {
    /// Which method this is: its traits are `Method::traits`.
    fn method(&self) -> Method;
    fn start_mode(&self) -> Mode;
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
    /// The LLM answered an `Ask`. Returns the mode to set (or `Keep`).
    fn on_prediction(&mut self, _cx: &Context, _prediction: &Prediction) -> Decision {
        Decision::Keep
    }
    /// The rule writer answered a `WriteRules` with this text. An error says why the answer
    /// was not used (the rules stay as they were).
    fn on_rules_written(&mut self, _cx: &Context, _text: &str) -> Result<(), RulesError> {
        Ok(())
    }
    /// The prediction prompt as far as it will stay as it is: the system part (instructions,
    /// rules) and the lines the state is expected to begin with, for the server to cache
    /// before the next prediction; `None` for a method that asks no LLM.
    fn prompt_prefix(&self) -> Option<Prompt> {
        None
    }
    /// The prediction prompt for the state as it is now, for the server to cache while the
    /// arm comes to rest (the pause's request, asked a moment later, then mostly finds it
    /// there); `None` for a method that asks no LLM, or that would not ask for this state.
    fn prompt_now(&self, _cx: &Context) -> Option<Prompt> {
        None
    }
    /// The rule panel's lines: the rules the method has learned, in prompt order, or what it
    /// shows there instead (the heuristic's plan, memory's remembered corrections). Not rules
    /// to edit: those are `stored_rules`.
    fn panel_lines(&self) -> Vec<String> {
        Vec::new()
    }
    /// What the method learned, when it changed since the last call: the session saves it.
    fn take_learning(&mut self) -> Option<Learning> {
        None
    }
    /// The experimenter edited the rules: use these from the next prediction on. Returns
    /// whether the method has rules at all.
    fn set_rules(&mut self, _rules: Vec<String>) -> bool {
        false
    }
    /// The examples the method learned from, for the experimenter to look at.
    fn examples(&self) -> Vec<Example> {
        Vec::new()
    }
    /// The rules as stored (not in prompt order), for the rule editor; `None` when the method
    /// has no rules to edit (then `set_rules` refuses an edit).
    fn stored_rules(&self) -> Option<Vec<String>> {
        None
    }
}

/// The method's traits, asked of the switcher at work; they are read from `Method::traits`, so
/// no switcher can say otherwise.
impl dyn ModeSwitcher {
    /// Whether the D-pad may change single directions (Grouped Mapping uses X only).
    pub fn uses_dpad(&self) -> bool {
        self.method().uses_dpad()
    }
    /// Whether the method may be asked as soon as the stick is let go.
    pub fn prefetches(&self) -> bool {
        self.method().traits().prefetches
    }
    /// Whether the method asks an LLM (the screen then shows the predictor's state).
    pub fn prefetches_or_asks(&self) -> bool {
        self.method().uses_llm()
    }
}
