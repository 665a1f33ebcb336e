//! From stick deflection to a robot velocity: deadzone, inversion, speeds, and the mode.

use super::action::{Action, Direction, Mode, Motion, PitchConvention};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// A joystick reading: x to the right, y up, each in [-1, 1].
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Stick {
    pub x: f64,
    pub y: f64,
}

impl Stick {
    pub const NEUTRAL: Stick = Stick { x: 0.0, y: 0.0 };

    pub fn new(x: f64, y: f64) -> Stick {
        let clean = |v: f64| {
            if v.is_finite() {
                v.clamp(-1.0, 1.0)
            } else {
                0.0
            }
        };
        Stick {
            x: clean(x),
            y: clean(y),
        }
    }

    pub fn is_neutral(&self) -> bool {
        self.x == 0.0 && self.y == 0.0
    }

    /// How far the stick pushes each direction, after shaping: `[up, down, left, right]`.
    pub fn per_direction(&self) -> [f64; 4] {
        [
            self.y.max(0.0),
            (-self.y).max(0.0),
            (-self.x).max(0.0),
            self.x.max(0.0),
        ]
    }

    /// The directions pushed, strongest first.
    pub fn pushed(&self) -> Vec<(Direction, f64)> {
        let mut v: Vec<_> = Direction::ALL
            .into_iter()
            .zip(self.per_direction())
            .filter(|(_, m)| *m > 0.0)
            .collect();
        v.sort_by(|a, b| b.1.total_cmp(&a.1));
        v
    }
}

/// How raw stick readings become commands.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StickResponse {
    /// Readings below this (per axis) are zero; above it the response is rescaled so it
    /// rises from 0 at the threshold to 1 at full deflection, without a jump.
    pub deadzone: f64,
    pub invert_x: bool,
    pub invert_y: bool,
}

impl Default for StickResponse {
    fn default() -> Self {
        StickResponse {
            deadzone: 0.1,
            invert_x: false,
            invert_y: false,
        }
    }
}

/// A dead zone that would swallow the stick (named as in `[stick]`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("deadzone = {0} must be at least 0 and below 0.95")]
pub struct DeadzoneError(pub f64);

impl StickResponse {
    pub fn validate(&self) -> Result<(), DeadzoneError> {
        if (0.0..0.95).contains(&self.deadzone) {
            Ok(())
        } else {
            Err(DeadzoneError(self.deadzone))
        }
    }

    pub fn shape(&self, raw: Stick) -> Stick {
        let sx = if self.invert_x { -1.0 } else { 1.0 };
        let sy = if self.invert_y { -1.0 } else { 1.0 };
        Stick {
            x: sx * deadzone(raw.x, self.deadzone),
            y: sy * deadzone(raw.y, self.deadzone),
        }
    }
}

/// The rescaled deadzone curve: 0 inside `dz`, linear from 0 to 1 between `dz` and 1.
pub fn deadzone(v: f64, dz: f64) -> f64 {
    let v = if v.is_finite() {
        v.clamp(-1.0, 1.0)
    } else {
        0.0
    };
    let dz = dz.clamp(0.0, 0.95);
    let m = v.abs();
    if m <= dz {
        0.0
    } else {
        v.signum() * (m - dz) / (1.0 - dz)
    }
}

/// Speeds at full deflection (the config's `[speeds]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FullSpeeds {
    /// `v_tr`, metres per second.
    pub translation: f64,
    /// `v_ro` for pitch and yaw, degrees per second.
    pub rotation: f64,
    /// Roll, degrees per second (the published code rolls twice as fast as it pitches).
    pub roll: f64,
    /// `v_gr`, the gripper's speed command as a fraction of its full speed. The published
    /// study (and Kinova's gripper example) sends 0.1, and so does lams by default; at 1.0 a
    /// 2F-85 slams shut in about half a second, too fast for a grasp a person can judge.
    pub gripper: f64,
}

impl Default for FullSpeeds {
    fn default() -> Self {
        FullSpeeds {
            translation: 0.08,
            rotation: 8.0,
            roll: 16.0,
            gripper: 0.1,
        }
    }
}

impl FullSpeeds {
    /// Every speed above 0 and at most its ceiling.
    pub fn validate(&self) -> Result<(), SpeedsError> {
        for (name, value, max) in [
            ("translation", self.translation, 0.5),
            ("rotation", self.rotation, 90.0),
            ("roll", self.roll, 90.0),
            ("gripper", self.gripper, 1.0),
        ] {
            if !(value.is_finite() && value > 0.0 && value <= max) {
                return Err(SpeedsError { name, value, max });
            }
        }
        Ok(())
    }
}

/// A speed out of its range (named as in `[speeds]`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{name} = {value} is out of range: it must be above 0 and at most {max}")]
pub struct SpeedsError {
    pub name: &'static str,
    pub value: f64,
    pub max: f64,
}

/// How an action becomes a velocity: the speeds at full deflection, and which rotation
/// "Pitch up" commands (the config's `pitch_up`, which `Config::speeds` puts beside its
/// `[speeds]`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Speeds {
    pub full: FullSpeeds,
    pub pitch: PitchConvention,
}

/// A MIXED-frame velocity command: `linear` in m/s in the base frame, `angular` in deg/s about
/// the tool's axes, `gripper` a speed in [-1, 1] where positive opens.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Twist {
    pub linear: Vector3<f64>,
    pub angular: Vector3<f64>,
    pub gripper: f64,
}

impl Twist {
    pub const ZERO: Twist = Twist {
        linear: Vector3::new(0.0, 0.0, 0.0),
        angular: Vector3::new(0.0, 0.0, 0.0),
        gripper: 0.0,
    };

    /// No component is NaN or infinite.
    pub fn is_finite(&self) -> bool {
        self.linear
            .iter()
            .chain(self.angular.iter())
            .all(|v| v.is_finite())
            && self.gripper.is_finite()
    }

    pub fn is_zero(&self) -> bool {
        self.linear == Vector3::zeros() && self.angular == Vector3::zeros() && self.gripper == 0.0
    }

    /// The command for one action at `magnitude` (0 to 1) of full speed.
    pub fn for_action(action: Action, magnitude: f64, speeds: &Speeds) -> Twist {
        let mut t = Twist::ZERO;
        let full = &speeds.full;
        match action.motion_with(speeds.pitch) {
            Motion::Linear { axis, sign } => t.linear[axis] = sign * magnitude * full.translation,
            Motion::Angular { axis, sign } => {
                let speed = if axis == 2 { full.roll } else { full.rotation };
                t.angular[axis] = sign * magnitude * speed;
            }
            Motion::Gripper { sign } => t.gripper = sign * magnitude * full.gripper,
        }
        t
    }

    pub fn plus(&self, o: &Twist) -> Twist {
        Twist {
            linear: self.linear + o.linear,
            angular: self.angular + o.angular,
            gripper: (self.gripper + o.gripper).clamp(-1.0, 1.0),
        }
    }
}

/// The velocity a shaped stick asks for through `mode`: each pushed direction contributes its
/// action at its deflection, so a diagonal push combines two actions.
pub fn twist_for(mode: &Mode, stick: Stick, speeds: &Speeds) -> Twist {
    Direction::ALL.into_iter().zip(stick.per_direction()).fold(
        Twist::ZERO,
        |acc, (d, m)| match mode.get(d) {
            Some(a) if m > 0.0 => acc.plus(&Twist::for_action(a, m, speeds)),
            _ => acc,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::action::GROUPED_MODES;

    #[test]
    fn every_action_has_its_sign_and_frame() {
        let s = Speeds::default();
        let cases: [(Action, [f64; 7]); 14] = [
            (Action::MoveForward, [0.08, 0., 0., 0., 0., 0., 0.]),
            (Action::MoveBackward, [-0.08, 0., 0., 0., 0., 0., 0.]),
            (Action::MoveLeft, [0., 0.08, 0., 0., 0., 0., 0.]),
            (Action::MoveRight, [0., -0.08, 0., 0., 0., 0., 0.]),
            (Action::MoveUp, [0., 0., 0.08, 0., 0., 0., 0.]),
            (Action::MoveDown, [0., 0., -0.08, 0., 0., 0., 0.]),
            (Action::PitchUp, [0., 0., 0., -8., 0., 0., 0.]),
            (Action::PitchDown, [0., 0., 0., 8., 0., 0., 0.]),
            (Action::YawLeft, [0., 0., 0., 0., 8., 0., 0.]),
            (Action::YawRight, [0., 0., 0., 0., -8., 0., 0.]),
            (Action::RollLeft, [0., 0., 0., 0., 0., -16., 0.]),
            (Action::RollRight, [0., 0., 0., 0., 0., 16., 0.]),
            (Action::OpenGripper, [0., 0., 0., 0., 0., 0., 0.1]),
            (Action::CloseGripper, [0., 0., 0., 0., 0., 0., -0.1]),
        ];
        for (a, want) in cases {
            let t = Twist::for_action(a, 1.0, &s);
            let got = [
                t.linear.x,
                t.linear.y,
                t.linear.z,
                t.angular.x,
                t.angular.y,
                t.angular.z,
                t.gripper,
            ];
            assert_eq!(got, want, "{a}");
        }
    }

    #[test]
    fn deadzone_is_continuous_and_reaches_full_scale() {
        let dz = 0.1;
        assert_eq!(deadzone(0.05, dz), 0.0);
        assert_eq!(deadzone(dz, dz), 0.0);
        // Just above the threshold the output is just above zero: no jump.
        let eps = 1e-6;
        assert!(deadzone(dz + eps, dz) > 0.0 && deadzone(dz + eps, dz) < 1e-5);
        assert_eq!(deadzone(1.0, dz), 1.0);
        assert_eq!(deadzone(-1.0, dz), -1.0);
        // Monotone and continuous everywhere: small input steps give small output steps.
        let mut prev = deadzone(-1.0, dz);
        for i in 1..=2000 {
            let v = -1.0 + i as f64 * 0.001;
            let out = deadzone(v, dz);
            assert!(out >= prev - 1e-12, "not monotone at {v}");
            assert!(out - prev <= 0.001 / (1.0 - dz) + 1e-9, "jump at {v}");
            prev = out;
        }
        assert_eq!(deadzone(f64::NAN, dz), 0.0);
        assert_eq!(deadzone(7.0, dz), 1.0);
    }

    #[test]
    fn inversion_flips_one_axis() {
        let r = StickResponse {
            deadzone: 0.0,
            invert_x: false,
            invert_y: true,
        };
        assert_eq!(r.shape(Stick::new(0.5, 0.5)), Stick { x: 0.5, y: -0.5 });
        let r = StickResponse {
            deadzone: 0.0,
            invert_x: true,
            invert_y: false,
        };
        assert_eq!(r.shape(Stick::new(0.5, 0.5)), Stick { x: -0.5, y: 0.5 });
    }

    #[test]
    fn a_diagonal_push_combines_two_actions() {
        let s = Speeds::default();
        let t = twist_for(&Mode::TRANSLATE, Stick::new(-0.5, 1.0), &s);
        assert!((t.linear.x - 0.08).abs() < 1e-12);
        assert!((t.linear.y - 0.04).abs() < 1e-12);
        let t = twist_for(&GROUPED_MODES[1], Stick::new(1.0, -1.0), &s);
        assert!((t.linear.z + 0.08).abs() < 1e-12);
        assert!((t.angular.z - 16.0).abs() < 1e-12);
        // Gripper mode has no lateral actions: pushing sideways does nothing.
        assert!(twist_for(&GROUPED_MODES[3], Stick::new(1.0, 0.0), &s).is_zero());
        let t = twist_for(&GROUPED_MODES[3], Stick::new(0.0, -0.5), &s);
        // Half deflection, half the study's gripper speed of 0.1.
        assert!((t.gripper + 0.05).abs() < 1e-12);
    }
}
