//! Directions, the 14 robot actions, their four groups and the modes built from them.
//!
//! The group order is the published method's (docs/ARCHITECTURE.md): it is both the D-pad
//! cycling order and the A–D letters the LLM answers with, so it must never be reordered.

use serde::{Deserialize, Serialize};
use std::fmt;

/// One of the four joystick directions. Index order is `Up, Down, Left, Right`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Direction {
    Up,
    Down,
    Left,
    Right,
}

impl Direction {
    pub const ALL: [Direction; 4] = [
        Direction::Up,
        Direction::Down,
        Direction::Left,
        Direction::Right,
    ];

    pub fn index(self) -> usize {
        self as usize
    }

    /// The group this direction draws its actions from ("Group 1" … "Group 4" in prompts).
    pub fn group(self) -> &'static [Action] {
        match self {
            Direction::Up => &UP_GROUP,
            Direction::Down => &DOWN_GROUP,
            Direction::Left => &LEFT_GROUP,
            Direction::Right => &RIGHT_GROUP,
        }
    }

    /// 1-based group number, as the prompts name it.
    pub fn group_number(self) -> usize {
        self.index() + 1
    }

    pub fn name(self) -> &'static str {
        match self {
            Direction::Up => "up",
            Direction::Down => "down",
            Direction::Left => "left",
            Direction::Right => "right",
        }
    }
}

impl fmt::Display for Direction {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A robot action a joystick direction can mean.
///
/// Translations are in the arm's base frame (x forward, y left, z up). Rotations are about the
/// tool frame (z along the gripper's approach, x to the gripper's left and y to its top when the
/// gripper points forward), as Kinova's MIXED twist frame applies them:
/// pitch up tips the gripper's tip towards its top, yaw left turns the tip to its left, roll
/// left turns the top to its left (seen from behind the gripper).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Action {
    MoveForward,
    MoveBackward,
    MoveUp,
    MoveDown,
    MoveLeft,
    MoveRight,
    PitchUp,
    PitchDown,
    RollLeft,
    RollRight,
    YawLeft,
    YawRight,
    OpenGripper,
    CloseGripper,
}

const UP_GROUP: [Action; 4] = [
    Action::MoveForward,
    Action::MoveUp,
    Action::PitchUp,
    Action::OpenGripper,
];
const DOWN_GROUP: [Action; 4] = [
    Action::MoveBackward,
    Action::MoveDown,
    Action::PitchDown,
    Action::CloseGripper,
];
const LEFT_GROUP: [Action; 3] = [Action::MoveLeft, Action::RollLeft, Action::YawLeft];
const RIGHT_GROUP: [Action; 3] = [Action::MoveRight, Action::RollRight, Action::YawRight];

/// Which rotation "Pitch up" names. The twist, the grounding's pitch phrase and the prompt's
/// description of pitch all follow this one setting, so they cannot disagree.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub enum PitchConvention {
    /// lams' reading: pitch up tips the gripper's tip towards its top (a negative rotation
    /// about the tool's x axis).
    #[default]
    #[serde(rename = "tip-up")]
    TipUp,
    /// The published study's: pitch up is a positive rotation about the tool's x axis (Kortex
    /// angular x), which increases theta_x as Kortex reports it; the tip turns towards the
    /// gripper's bottom.
    #[serde(rename = "theta-x")]
    ThetaX,
}

impl PitchConvention {
    /// The sign of the tool-x rotation that "Pitch up" commands.
    pub fn pitch_up_sign(self) -> f64 {
        match self {
            PitchConvention::TipUp => -1.0,
            PitchConvention::ThetaX => 1.0,
        }
    }

    /// The setting's value as written in the config.
    pub fn name(self) -> &'static str {
        match self {
            PitchConvention::TipUp => "tip-up",
            PitchConvention::ThetaX => "theta-x",
        }
    }

    /// One line for the key help: what Pitch up does.
    pub fn help(self) -> &'static str {
        match self {
            PitchConvention::TipUp => "Pitch up tips the gripper's tip towards its top",
            PitchConvention::ThetaX => "Pitch up turns +theta_x: the tip towards its bottom",
        }
    }

    /// How the prompt describes Pitch up and Pitch down under this convention.
    pub fn description(self) -> &'static str {
        match self {
            PitchConvention::TipUp => {
                "Pitch up and Pitch down tip the gripper's tip towards its top or its bottom."
            }
            PitchConvention::ThetaX => {
                "Pitch up and Pitch down turn the gripper about its own x axis: Pitch up increases theta_x and tips the gripper's tip towards its bottom, Pitch down decreases theta_x and tips it towards its top."
            }
        }
    }
}

/// What an action does to the arm, as a unit command along one axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Motion {
    /// Base-frame translation along axis 0 (x), 1 (y) or 2 (z), with sign.
    Linear { axis: usize, sign: f64 },
    /// Tool-frame rotation about axis 0 (x: pitch), 1 (y: yaw) or 2 (z: roll), with sign.
    Angular { axis: usize, sign: f64 },
    /// Gripper speed sign: +1 opens, -1 closes (Kortex speed-command convention).
    Gripper { sign: f64 },
}

impl Action {
    pub const ALL: [Action; 14] = [
        Action::MoveForward,
        Action::MoveBackward,
        Action::MoveUp,
        Action::MoveDown,
        Action::MoveLeft,
        Action::MoveRight,
        Action::PitchUp,
        Action::PitchDown,
        Action::RollLeft,
        Action::RollRight,
        Action::YawLeft,
        Action::YawRight,
        Action::OpenGripper,
        Action::CloseGripper,
    ];

    /// The name used on screen, in prompts and in logs ("Pitch up"). One name per action
    /// everywhere.
    pub fn label(self) -> &'static str {
        match self {
            Action::MoveForward => "Move forward",
            Action::MoveBackward => "Move backward",
            Action::MoveUp => "Move up",
            Action::MoveDown => "Move down",
            Action::MoveLeft => "Move left",
            Action::MoveRight => "Move right",
            Action::PitchUp => "Pitch up",
            Action::PitchDown => "Pitch down",
            Action::RollLeft => "Roll left",
            Action::RollRight => "Roll right",
            Action::YawLeft => "Yaw left",
            Action::YawRight => "Yaw right",
            Action::OpenGripper => "Open gripper",
            Action::CloseGripper => "Close gripper",
        }
    }

    /// Parses a label in any letter case ("pitch up", "Pitch up", "pitch-up").
    pub fn from_label(s: &str) -> Option<Action> {
        let norm: String = s
            .trim()
            .chars()
            .map(|c| {
                if c == '-' || c == '_' {
                    ' '
                } else {
                    c.to_ascii_lowercase()
                }
            })
            .collect();
        Action::ALL
            .into_iter()
            .find(|a| a.label().to_ascii_lowercase() == norm)
    }

    /// The direction whose group holds this action.
    pub fn direction(self) -> Direction {
        Direction::ALL
            .into_iter()
            .find(|d| d.group().contains(&self))
            .expect("every action belongs to exactly one group")
    }

    /// The action's letter within its group: 'A' for the first.
    pub fn letter(self) -> char {
        let pos = self
            .direction()
            .group()
            .iter()
            .position(|a| *a == self)
            .unwrap_or(0);
        (b'A' + pos as u8) as char
    }

    /// The motion under lams' default pitch convention ([`PitchConvention::TipUp`]); the arm
    /// is driven through [`Action::motion_with`].
    pub fn motion(self) -> Motion {
        use Motion::*;
        match self {
            Action::MoveForward => Linear { axis: 0, sign: 1.0 },
            Action::MoveBackward => Linear {
                axis: 0,
                sign: -1.0,
            },
            Action::MoveLeft => Linear { axis: 1, sign: 1.0 },
            Action::MoveRight => Linear {
                axis: 1,
                sign: -1.0,
            },
            Action::MoveUp => Linear { axis: 2, sign: 1.0 },
            Action::MoveDown => Linear {
                axis: 2,
                sign: -1.0,
            },
            // A positive rotation about tool x turns the approach axis (z) towards -y, i.e.
            // the tip goes down; pitch up is therefore negative.
            Action::PitchUp => Angular {
                axis: 0,
                sign: -1.0,
            },
            Action::PitchDown => Angular { axis: 0, sign: 1.0 },
            // A positive rotation about tool y turns the approach axis towards +x (the
            // gripper's left).
            Action::YawLeft => Angular { axis: 1, sign: 1.0 },
            Action::YawRight => Angular {
                axis: 1,
                sign: -1.0,
            },
            // A positive rotation about tool z turns the top (+y) towards -x (the gripper's
            // right); roll left is therefore negative.
            Action::RollLeft => Angular {
                axis: 2,
                sign: -1.0,
            },
            Action::RollRight => Angular { axis: 2, sign: 1.0 },
            Action::OpenGripper => Gripper { sign: 1.0 },
            Action::CloseGripper => Gripper { sign: -1.0 },
        }
    }

    /// `motion`, with "Pitch up" as `pitch` names it.
    pub fn motion_with(self, pitch: PitchConvention) -> Motion {
        match (self, self.motion()) {
            (Action::PitchUp | Action::PitchDown, Motion::Angular { axis, sign }) => {
                Motion::Angular {
                    axis,
                    sign: sign * pitch.pitch_up_sign() * PitchConvention::TipUp.pitch_up_sign(),
                }
            }
            (_, m) => m,
        }
    }

    pub fn is_gripper(self) -> bool {
        matches!(self.motion(), Motion::Gripper { .. })
    }
}

impl fmt::Display for Action {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.label())
    }
}

/// A mode: what each of the four directions means right now. `None` means the direction does
/// nothing (Grouped Mapping's gripper mode has no lateral actions).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Mode(pub [Option<Action>; 4]);

impl Mode {
    /// The mode every direction starts in when nothing else is said: letter A of each group
    /// (forward/backward, left/right).
    pub const TRANSLATE: Mode = Mode([
        Some(Action::MoveForward),
        Some(Action::MoveBackward),
        Some(Action::MoveLeft),
        Some(Action::MoveRight),
    ]);

    /// Builds a mode from four actions, checking each sits in its direction's group.
    pub fn new(up: Action, down: Action, left: Action, right: Action) -> Result<Mode, ModeError> {
        let mode = Mode([Some(up), Some(down), Some(left), Some(right)]);
        for d in Direction::ALL {
            if let Some(a) = mode.get(d)
                && a.direction() != d
            {
                return Err(ModeError::WrongGroup {
                    direction: d,
                    action: a,
                });
            }
        }
        Ok(mode)
    }

    pub fn get(&self, d: Direction) -> Option<Action> {
        self.0[d.index()]
    }

    pub fn set(&mut self, d: Direction, a: Option<Action>) {
        self.0[d.index()] = a;
    }

    /// The D-pad's cycling: the next action of the direction's group, wrapping around. A
    /// direction that did nothing starts at the group's first action.
    pub fn cycled(&self, d: Direction) -> Mode {
        let group = d.group();
        let next = match self.get(d) {
            Some(a) => {
                let i = group
                    .iter()
                    .position(|g| *g == a)
                    .unwrap_or(group.len() - 1);
                group[(i + 1) % group.len()]
            }
            None => group[0],
        };
        let mut m = *self;
        m.set(d, Some(next));
        m
    }

    /// The directions whose meaning differs between two modes.
    pub fn changed_directions(&self, other: &Mode) -> Vec<Direction> {
        Direction::ALL
            .into_iter()
            .filter(|d| self.get(*d) != other.get(*d))
            .collect()
    }
}

impl Default for Mode {
    fn default() -> Self {
        Mode::TRANSLATE
    }
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ModeError {
    #[error("\"{action}\" is not in the {direction} direction's group")]
    WrongGroup {
        direction: Direction,
        action: Action,
    },
}

/// Grouped Mapping's four fixed modes, in the order X cycles them.
pub const GROUPED_MODES: [Mode; 4] = [
    Mode::TRANSLATE,
    Mode([
        Some(Action::MoveUp),
        Some(Action::MoveDown),
        Some(Action::RollLeft),
        Some(Action::RollRight),
    ]),
    Mode([
        Some(Action::PitchUp),
        Some(Action::PitchDown),
        Some(Action::YawLeft),
        Some(Action::YawRight),
    ]),
    Mode([
        Some(Action::OpenGripper),
        Some(Action::CloseGripper),
        None,
        None,
    ]),
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn groups_are_methods_order_with_letters() {
        assert_eq!(Direction::Up.group(), &UP_GROUP);
        assert_eq!(Action::MoveForward.letter(), 'A');
        assert_eq!(Action::MoveUp.letter(), 'B');
        assert_eq!(Action::PitchUp.letter(), 'C');
        assert_eq!(Action::OpenGripper.letter(), 'D');
        assert_eq!(Action::CloseGripper.letter(), 'D');
        assert_eq!(Action::YawRight.letter(), 'C');
        // Every action is in exactly one group.
        let total: usize = Direction::ALL.iter().map(|d| d.group().len()).sum();
        assert_eq!(total, Action::ALL.len());
        for a in Action::ALL {
            assert_eq!(
                Direction::ALL
                    .iter()
                    .filter(|d| d.group().contains(&a))
                    .count(),
                1
            );
        }
    }

    #[test]
    fn dpad_cycles_within_the_group_and_wraps() {
        let mut m = Mode::TRANSLATE;
        let mut seen = vec![];
        for _ in 0..4 {
            m = m.cycled(Direction::Up);
            seen.push(m.get(Direction::Up).unwrap());
        }
        assert_eq!(
            seen,
            vec![
                Action::MoveUp,
                Action::PitchUp,
                Action::OpenGripper,
                Action::MoveForward
            ]
        );
        let mut m = Mode::TRANSLATE;
        let mut seen = vec![];
        for _ in 0..3 {
            m = m.cycled(Direction::Left);
            seen.push(m.get(Direction::Left).unwrap());
        }
        assert_eq!(
            seen,
            vec![Action::RollLeft, Action::YawLeft, Action::MoveLeft]
        );
        // Cycling one direction leaves the others alone.
        assert_eq!(m.get(Direction::Up), Some(Action::MoveForward));
        assert_eq!(m.get(Direction::Right), Some(Action::MoveRight));
        // A direction that did nothing starts at A.
        let g = GROUPED_MODES[3].cycled(Direction::Left);
        assert_eq!(g.get(Direction::Left), Some(Action::MoveLeft));
    }

    #[test]
    fn labels_round_trip() {
        for a in Action::ALL {
            assert_eq!(Action::from_label(a.label()), Some(a));
            assert_eq!(Action::from_label(&a.label().to_uppercase()), Some(a));
        }
        assert_eq!(Action::from_label("pitch-up"), Some(Action::PitchUp));
        assert_eq!(Action::from_label("rotate up"), None);
    }

    #[test]
    fn mode_new_rejects_cross_group_actions() {
        assert!(
            Mode::new(
                Action::MoveUp,
                Action::MoveDown,
                Action::YawLeft,
                Action::YawRight
            )
            .is_ok()
        );
        assert_eq!(
            Mode::new(
                Action::MoveLeft,
                Action::MoveDown,
                Action::YawLeft,
                Action::YawRight
            ),
            Err(ModeError::WrongGroup {
                direction: Direction::Up,
                action: Action::MoveLeft
            })
        );
    }

    #[test]
    fn grouped_modes_are_the_four_of_method() {
        assert_eq!(GROUPED_MODES[0], Mode::TRANSLATE);
        assert_eq!(GROUPED_MODES[3].get(Direction::Left), None);
        for m in GROUPED_MODES {
            for d in Direction::ALL {
                if let Some(a) = m.get(d) {
                    assert_eq!(a.direction(), d);
                }
            }
        }
    }
}
