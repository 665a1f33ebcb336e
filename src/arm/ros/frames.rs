//! From lams' MIXED twist to the frame a ROS controller reads, with the measured pose; and the
//! TF tree that gives that pose when it comes as a chain of transforms.

use super::config::{AngularUnit, TwistFrame};
use crate::core::{Pose, Twist};
use nalgebra::{Isometry3, Vector3};
use std::collections::HashMap;

/// `t`'s linear (m/s) and angular (in `unit`) parts in `frame`. lams' angular velocity turns
/// about the tool's own axes; in the base frame that is the tool's rotation applied to it, and
/// the base-frame linear velocity seen from the tool is the inverse rotation of it.
pub fn twist_in(
    t: &Twist,
    frame: TwistFrame,
    unit: AngularUnit,
    pose: &Pose,
) -> (Vector3<f64>, Vector3<f64>) {
    let r = pose.rotation();
    let (linear, angular_deg) = match frame {
        TwistFrame::Mixed => (t.linear, t.angular),
        TwistFrame::Base => (t.linear, r * t.angular),
        TwistFrame::Tool => (r.inverse() * t.linear, t.angular),
    };
    let angular = match unit {
        AngularUnit::DegPerS => angular_deg,
        AngularUnit::RadPerS => angular_deg.map(f64::to_radians),
    };
    (linear, angular)
}

/// The latest transform of every frame to its parent, as `/tf` and `/tf_static` tell them.
#[derive(Debug, Default)]
pub struct TfTree {
    /// child → (parent, child's pose in the parent)
    edges: HashMap<String, (String, Isometry3<f64>)>,
}

/// TF frame names, with ROS 1's leading slash dropped.
pub fn frame_name(s: &str) -> &str {
    s.trim_start_matches('/')
}

impl TfTree {
    pub fn set(&mut self, parent: &str, child: &str, pose: Isometry3<f64>) {
        self.edges.insert(
            frame_name(child).to_string(),
            (frame_name(parent).to_string(), pose),
        );
    }

    /// `tool`'s pose in `base`, when the chain between them is known and its pose is finite
    /// (links of 1e308 m each are finite; their sum is not).
    pub fn lookup(&self, base: &str, tool: &str) -> Option<Isometry3<f64>> {
        let (base, mut frame) = (frame_name(base), frame_name(tool));
        let mut acc = Isometry3::identity();
        // Bounded: a loop in a bad tree ends the walk.
        for _ in 0..64 {
            if frame == base {
                return Pose(acc).is_finite().then_some(acc);
            }
            let (parent, pose) = self.edges.get(frame)?;
            acc = pose * acc;
            frame = parent;
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn a_mixed_twist_in_base_and_tool_frames() {
        // Gripper pointing down, tool x towards the base's +y (theta 180, 0, 90).
        let pose = Pose::from_kinova([40.0, 35.0, 20.0, 180.0, 0.0, 90.0]);
        let t = Twist {
            linear: Vector3::new(0.08, 0.0, 0.0),
            angular: Vector3::new(0.0, 0.0, 16.0),
            gripper: 0.0,
        };
        let (l, a) = twist_in(&t, TwistFrame::Base, AngularUnit::DegPerS, &pose);
        assert!((l - t.linear).norm() < 1e-12);
        // Rolling about the tool's approach axis (down) is turning about the base's -z.
        assert!((a - Vector3::new(0.0, 0.0, -16.0)).norm() < 1e-9, "{a}");
        let (l, a) = twist_in(&t, TwistFrame::Tool, AngularUnit::RadPerS, &pose);
        // Base forward (+x) is the tool's +y here.
        assert!((l - Vector3::new(0.0, 0.08, 0.0)).norm() < 1e-9, "{l}");
        assert!((a.z - 16f64.to_radians()).abs() < 1e-12);
        let (l, a) = twist_in(&t, TwistFrame::Mixed, AngularUnit::DegPerS, &pose);
        assert_eq!((l, a), (t.linear, t.angular));
    }

    #[test]
    fn tf_chains_compose_from_base_to_tool() {
        let mut tf = TfTree::default();
        let up = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 0.5),
            UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2),
        );
        let out = Isometry3::translation(0.2, 0.0, 0.0);
        tf.set("/base_link", "link_1", up);
        tf.set("link_1", "tool_frame", out);
        let p = tf.lookup("base_link", "tool_frame").unwrap();
        // 0.2 along link_1's x, which is the base's y after the quarter turn.
        assert!((p.translation.vector - Vector3::new(0.0, 0.2, 0.5)).norm() < 1e-12);
        assert!(tf.lookup("base_link", "camera").is_none());
        assert!(tf.lookup("world", "tool_frame").is_none());
        tf.set("link_1", "base_link", out);
        tf.set("base_link", "link_1", out);
        assert!(tf.lookup("world", "tool_frame").is_none(), "a loop ends");
    }
}
