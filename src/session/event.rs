//! What goes into the session and what comes out of it: events (input, the arm, the clock, LLM
//! answers, the experimenter), effects (arm commands, LLM requests, saving, the record), and
//! the errors events carry.

use super::record::LogRecord;
use crate::arm::{ArmCommand, ArmState};
use crate::core::learning::Learning;
use crate::core::prompt::Prompt;
use crate::core::selection::Prediction;
use crate::core::{Direction, Stick, Time};
use serde::Serialize;

/// Identifies an LLM request, so its answer finds its question (and a late one is dropped).
pub type RequestId = u64;

/// Where a stick reading came from. Each source is watched on its own, and their pushes add.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum InputSource {
    Keyboard,
    Gamepad,
    Script,
}

impl InputSource {
    pub(super) const ALL: [InputSource; 3] = [
        InputSource::Keyboard,
        InputSource::Gamepad,
        InputSource::Script,
    ];
    pub(super) fn index(self) -> usize {
        self as usize
    }
}

#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// Begin the trial: the method's start mode, then its task-start trigger.
    Start,
    /// The clock advanced.
    Tick(Time),
    /// A raw stick reading; sources send them continually while connected.
    Stick(InputSource, Stick),
    /// A D-pad press: cycle that direction's action.
    DPad(Direction),
    /// X: the next whole mode (Grouped Mapping).
    CycleGroup,
    EStop,
    ReleaseStop,
    InputConnected(InputSource, String),
    InputLost(InputSource, String),
    Arm(ArmState),
    ArmLost(String),
    /// The arm refused a command (it is still connected).
    ArmRefused(String),
    /// Something to tell the user (from outside the session: a file that could not be read).
    Notice(String),
    /// The experimenter's controls.
    Experimenter(Command),
    /// The answer to `Effect::Predict`: the letter probabilities, or what went wrong.
    Predicted {
        id: RequestId,
        result: Result<Prediction, String>,
    },
    /// The answer to `Effect::WriteRules`: the rule writer's text, or what went wrong.
    RulesWritten {
        id: RequestId,
        result: Result<String, String>,
    },
    Quit,
}

#[derive(Debug, Clone, PartialEq)]
pub enum Effect {
    Arm(ArmCommand),
    /// Ask the LLM for a mode; answer with `Event::Predicted` carrying the same id.
    Predict {
        id: RequestId,
        prompt: Prompt,
    },
    /// Ask the LLM to rewrite the rules; answer with `Event::RulesWritten`.
    WriteRules {
        id: RequestId,
        prompt: Prompt,
    },
    /// The answer to this request is no longer wanted.
    Cancel(RequestId),
    /// Save what the method learned (rules and examples) for this participant and task.
    SaveLearning(Learning),
    Log(LogRecord),
    Redraw,
    Quit,
}

/// What the experimenter can do during a trial.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Command {
    /// The rules as edited in the rule editor; used from the next prediction on.
    SetRules(Vec<String>),
    EndTrial,
    /// The detection missed a grasp: the nearest graspable object is now held.
    MarkGrasp,
    /// The detection missed a release: the held object is let go.
    MarkRelease,
    /// Put the objects back where the layout has them.
    ResetLayout,
}
