//! Plain types and pure functions of teleoperation: actions, modes, velocities, poses and the
//! scene. No I/O and no async here; most unit tests live in this module.

pub mod action;
pub mod grounding;
pub mod homing;
pub mod learning;
pub mod pose;
pub mod prompt;
pub mod scene;
pub mod selection;
pub mod twist;

pub use action::{Action, Direction, GROUPED_MODES, Mode};
pub use pose::Pose;
pub use twist::{Speeds, Stick, StickResponse, Twist};

use serde::{Deserialize, Serialize};

/// A point in time on the run's clock: the time since the clock started. The runtime's clock
/// is the wall clock; tests and `bench` advance a virtual one.
pub type Time = std::time::Duration;

/// Who changed a direction's mapping: colours the highlight and is written to session logs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Initiator {
    /// The LLM's most likely action.
    Llm,
    /// The LLM's second choice, taken because the first was what the user just did.
    SecondChoice,
    /// The user, with the D-pad.
    Manual,
    /// The user, with X in Grouped Mapping.
    Grouped,
    /// The heuristic baseline, at a kinematic event.
    Heuristic,
    /// The offline `memory` method: the nearest stored example.
    Memory,
}

impl Initiator {
    /// Whether the user made this change (it counts as a manual switch).
    pub fn is_user(self) -> bool {
        matches!(self, Initiator::Manual | Initiator::Grouped)
    }
}
