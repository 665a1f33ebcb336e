//! Task success: the conditions a task file lists (held, released, detached, over, tilted,
//! at) and whether each holds in the scene now.

use super::{GraspTolerance, Scene, SceneObject};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::fmt;

/// A part of a task's success: every condition of a task must hold at once.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Condition {
    /// The object is in the gripper.
    Held { object: String },
    /// The object is not in the gripper.
    Released { object: String },
    /// The object's offset from `from` differs from the layout's by at least `min_cm` (the
    /// cap is off the bottle).
    Detached {
        object: String,
        from: String,
        min_cm: f64,
    },
    /// The object is within `radius_cm` of the target horizontally and at least
    /// `min_height_cm` above it.
    Over {
        object: String,
        target: String,
        radius_cm: f64,
        min_height_cm: f64,
    },
    /// The object's "up" of the layout has turned at least `min_deg` away from vertical (the
    /// bottle is tipped to pour).
    Tilted { object: String, min_deg: f64 },
    /// The object's pose is within these tolerances of the target's pose (the book in the
    /// shelf).
    At {
        object: String,
        target: String,
        position_cm: f64,
        angle_deg: f64,
    },
}

impl Condition {
    /// The condition's `kind`, as task files write it.
    pub fn kind(&self) -> &'static str {
        match self {
            Condition::Held { .. } => "held",
            Condition::Released { .. } => "released",
            Condition::Detached { .. } => "detached",
            Condition::Over { .. } => "over",
            Condition::Tilted { .. } => "tilted",
            Condition::At { .. } => "at",
        }
    }

    /// The objects the condition names, its own object first.
    pub fn objects(&self) -> Vec<&str> {
        match self {
            Condition::Held { object }
            | Condition::Released { object }
            | Condition::Tilted { object, .. } => vec![object],
            Condition::Detached { object, from, .. } => vec![object, from],
            Condition::Over { object, target, .. } | Condition::At { object, target, .. } => {
                vec![object, target]
            }
        }
    }
}

/// The line shown to the experimenter next to the condition's tick.
impl fmt::Display for Condition {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Condition::Held { object } => write!(f, "the {object} is held"),
            Condition::Released { object } => write!(f, "the {object} is released"),
            Condition::Detached {
                object,
                from,
                min_cm,
            } => write!(f, "the {object} is at least {min_cm} cm off the {from}"),
            Condition::Over {
                object,
                target,
                radius_cm,
                min_height_cm,
            } => write!(
                f,
                "the {object} is over the {target} (within {radius_cm} cm, at least \
                 {min_height_cm} cm above)"
            ),
            Condition::Tilted { object, min_deg } => {
                write!(f, "the {object} is tilted at least {min_deg}°")
            }
            Condition::At {
                object,
                target,
                position_cm,
                angle_deg,
            } => write!(
                f,
                "the {object} is at the {target} (within {position_cm} cm and {angle_deg}°)"
            ),
        }
    }
}

impl Scene {
    /// Whether one condition holds now. A condition naming an object the scene lacks does
    /// not hold.
    pub fn holds(&self, condition: &Condition) -> bool {
        self.try_holds(condition).unwrap_or(false)
    }

    fn try_holds(&self, condition: &Condition) -> Option<bool> {
        let now = |name: &str| self.index(name).map(|i| &self.objects[i]);
        let then = |name: &str| self.index(name).map(|i| &self.layout[i]);
        Some(match condition {
            Condition::Held { object } => now(object)?.held,
            Condition::Released { object } => !now(object)?.held,
            Condition::Detached {
                object,
                from,
                min_cm,
            } => {
                let offset =
                    |a: &SceneObject, b: &SceneObject| a.pose.position() - b.pose.position();
                let moved = offset(now(object)?, now(from)?) - offset(then(object)?, then(from)?);
                moved.norm() * 100.0 >= *min_cm
            }
            Condition::Over {
                object,
                target,
                radius_cm,
                min_height_cm,
            } => {
                let d = now(object)?.pose.position_cm() - now(target)?.pose.position_cm();
                d.xy().norm() <= *radius_cm && d.z >= *min_height_cm
            }
            Condition::Tilted { object, min_deg } => {
                let turned = now(object)?.pose.rotation() * then(object)?.pose.rotation().inverse();
                let up = turned * Vector3::z();
                up.z.clamp(-1.0, 1.0).acos().to_degrees() >= *min_deg
            }
            Condition::At {
                object,
                target,
                position_cm,
                angle_deg,
            } => GraspTolerance {
                position_cm: *position_cm,
                angle_deg: *angle_deg,
            }
            .contains(&now(object)?.pose, &now(target)?.pose),
        })
    }

    /// Whether the task is done: every condition holds.
    pub fn success(&self, conditions: &[Condition]) -> bool {
        conditions.iter().all(|c| self.holds(c))
    }

    /// Each condition's description and whether it holds, for display.
    pub fn progress(&self, conditions: &[Condition]) -> Vec<(String, bool)> {
        conditions
            .iter()
            .map(|c| (c.to_string(), self.holds(c)))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::{DOWN, close_at, pose, scene};
    use super::*;
    use crate::core::pose::Pose;

    fn water() -> Scene {
        scene(vec![
            SceneObject::new("cap", pose([40.0, 30.0, 12.5], DOWN), true),
            SceneObject::new("bottle", pose([40.0, 30.0, 3.0], [90.0, 0.0, 90.0]), true),
            SceneObject::new("bowl", pose([66.0, 5.0, 6.0], [90.0, 0.0, 90.0]), false),
        ])
    }

    fn set(s: &mut Scene, name: &str, p: Pose) {
        let i = s.index(name).unwrap();
        s.objects[i].pose = p;
    }

    fn held(o: &str) -> Condition {
        Condition::Held { object: o.into() }
    }

    #[test]
    fn held_and_released() {
        let mut s = water();
        let released = Condition::Released {
            object: "bottle".into(),
        };
        assert!(!s.holds(&held("bottle")) && s.holds(&released));
        close_at(&mut s, &pose([40.0, 30.0, 3.0], [90.0, 0.0, 90.0]));
        assert!(s.holds(&held("bottle")) && !s.holds(&released));
        assert!(!s.holds(&held("cap")));
        // Unknown objects never satisfy a condition.
        assert!(!s.holds(&held("kettle")));
        assert!(!s.holds(&Condition::Released {
            object: "kettle".into()
        }));
    }

    #[test]
    fn detached_measures_from_the_layout_offset() {
        let mut s = water();
        let off = Condition::Detached {
            object: "cap".into(),
            from: "bottle".into(),
            min_cm: 5.0,
        };
        assert!(!s.holds(&off));
        // Cap and bottle moved together: still on.
        set(&mut s, "cap", pose([50.0, 30.0, 12.5], DOWN));
        set(&mut s, "bottle", pose([50.0, 30.0, 3.0], [90.0, 0.0, 90.0]));
        assert!(!s.holds(&off));
        set(&mut s, "cap", pose([50.0, 34.0, 12.5], DOWN));
        assert!(!s.holds(&off));
        set(&mut s, "cap", pose([50.0, 34.0, 15.5], DOWN));
        assert!(s.holds(&off));
    }

    #[test]
    fn over_needs_radius_and_height() {
        let mut s = water();
        let over = Condition::Over {
            object: "bottle".into(),
            target: "bowl".into(),
            radius_cm: 10.0,
            min_height_cm: 5.0,
        };
        assert!(!s.holds(&over));
        let horizontal = [90.0, 0.0, 90.0];
        set(&mut s, "bottle", pose([72.0, 13.0, 11.0], horizontal));
        assert!(s.holds(&over));
        set(&mut s, "bottle", pose([72.0, 13.0, 10.9], horizontal));
        assert!(!s.holds(&over));
        set(&mut s, "bottle", pose([73.0, 13.0, 20.0], horizontal));
        assert!(!s.holds(&over));
    }

    #[test]
    fn tilted_measures_the_layout_up_against_vertical() {
        let mut s = water();
        let tilted = Condition::Tilted {
            object: "bottle".into(),
            min_deg: 60.0,
        };
        assert!(!s.holds(&tilted));
        let upright = s.object("bottle").unwrap().pose;
        // Turning about the vertical does not tip it.
        set(
            &mut s,
            "bottle",
            upright.moved(&Vector3::zeros(), &Vector3::new(0.0, 90.0, 0.0), 1.0),
        );
        assert!(!s.holds(&tilted));
        // Rolling about the approach axis tips it, as pouring does.
        for (deg, tipped) in [(55.0, false), (65.0, true), (-65.0, true), (180.0, true)] {
            let p = upright.moved(&Vector3::zeros(), &Vector3::new(0.0, 0.0, deg), 1.0);
            set(&mut s, "bottle", p);
            assert_eq!(s.holds(&tilted), tipped, "{deg}");
        }
    }

    #[test]
    fn at_needs_position_and_angle() {
        let book = SceneObject::new("book", pose([60.0, 15.0, 10.0], [180.0, 0.0, 15.0]), true);
        let shelf = SceneObject::new("shelf", pose([85.0, -1.0, 10.0], [90.0, 0.0, 60.0]), false);
        let mut s = scene(vec![book, shelf]);
        let at = Condition::At {
            object: "book".into(),
            target: "shelf".into(),
            position_cm: 6.0,
            angle_deg: 20.0,
        };
        assert!(!s.holds(&at));
        set(&mut s, "book", pose([80.0, 4.0, 15.0], [90.0, 0.0, 75.0]));
        assert!(s.holds(&at));
        set(&mut s, "book", pose([80.0, 4.0, 15.0], [90.0, 0.0, 85.0]));
        assert!(!s.holds(&at));
        set(&mut s, "book", pose([78.0, 4.0, 15.0], [90.0, 0.0, 60.0]));
        assert!(!s.holds(&at));
    }

    #[test]
    fn success_needs_every_condition_and_progress_says_which() {
        let mut s = water();
        let conditions = [
            held("bottle"),
            Condition::Tilted {
                object: "bottle".into(),
                min_deg: 60.0,
            },
        ];
        close_at(&mut s, &pose([40.0, 30.0, 3.0], [90.0, 0.0, 90.0]));
        assert!(!s.success(&conditions));
        assert_eq!(
            s.progress(&conditions),
            vec![
                ("the bottle is held".to_string(), true),
                ("the bottle is tilted at least 60°".to_string(), false),
            ]
        );
        let poured = pose([40.0, 30.0, 3.0], [90.0, 0.0, 90.0]).moved(
            &Vector3::zeros(),
            &Vector3::new(0.0, 0.0, 90.0),
            1.0,
        );
        s.update(&poured, 1.0);
        assert!(s.success(&conditions));
    }

    #[test]
    fn condition_descriptions_read_as_sentences() {
        let over = Condition::Over {
            object: "bottle".into(),
            target: "bowl".into(),
            radius_cm: 10.0,
            min_height_cm: 5.0,
        };
        assert_eq!(
            over.to_string(),
            "the bottle is over the bowl (within 10 cm, at least 5 cm above)"
        );
        assert_eq!(over.objects(), vec!["bottle", "bowl"]);
    }
}
