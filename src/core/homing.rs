//! Bringing the arm back to a trial's start pose between trials: the MIXED-frame twist that
//! moves the gripper straight toward the target position and turns it about the shortest axis
//! toward the target orientation, slowly, slowing further near the target. The caller sends it
//! only while the experimenter holds the key, through the safety layer, so the arm never moves
//! on its own.

use super::pose::Pose;
use super::twist::Twist;
use nalgebra::Vector3;

/// How fast homing may go, and when the arm counts as arrived.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Homing {
    /// m/s at most.
    pub max_linear: f64,
    /// deg/s at most.
    pub max_angular: f64,
    /// Gripper speed at most (positive opens).
    pub max_gripper: f64,
    /// Within this, position counts as reached (cm).
    pub position_cm: f64,
    /// Within this, orientation counts as reached (degrees).
    pub angle_deg: f64,
    /// Within this, the gripper counts as reached (0 to 1).
    pub gripper: f64,
}

impl Default for Homing {
    /// A third of the study's teleoperation speeds: 0.03 m/s, 5 deg/s.
    fn default() -> Self {
        Homing {
            max_linear: 0.03,
            max_angular: 5.0,
            max_gripper: 0.5,
            position_cm: 0.5,
            angle_deg: 1.0,
            gripper: 0.02,
        }
    }
}

/// Time constant of the slow-down near the target: the speed is the error over this, capped.
const APPROACH_S: f64 = 1.0;

impl Homing {
    /// Whether the arm stands at `target` (with the gripper at `target_gripper`).
    pub fn arrived(&self, pose: &Pose, gripper: f64, target: &Pose, target_gripper: f64) -> bool {
        pose.distance_cm(target) <= self.position_cm
            && pose.angle_to_deg(target) <= self.angle_deg
            && (gripper - target_gripper).abs() <= self.gripper
    }

    /// The twist toward `target` from `pose`; zero once arrived. Non-finite input gives zero.
    pub fn twist(&self, pose: &Pose, gripper: f64, target: &Pose, target_gripper: f64) -> Twist {
        if self.arrived(pose, gripper, target, target_gripper) {
            return Twist::ZERO;
        }
        let cap = |v: Vector3<f64>, max: f64| {
            let n = v.norm();
            if n > max && n > 0.0 { v * (max / n) } else { v }
        };
        let linear = cap(
            (target.position() - pose.position()) / APPROACH_S,
            self.max_linear.max(0.0),
        );
        // The rotation from the current orientation to the target's, about the tool's axes.
        let error = pose.rotation().inverse() * target.rotation();
        let angular = cap(
            error.scaled_axis().map(f64::to_degrees) / APPROACH_S,
            self.max_angular.max(0.0),
        );
        let gripper_speed = ((gripper - target_gripper) / APPROACH_S)
            .clamp(-self.max_gripper.abs(), self.max_gripper.abs());
        let t = Twist {
            linear,
            angular,
            gripper: gripper_speed,
        };
        if t.is_finite() { t } else { Twist::ZERO }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn homing_reaches_the_start_pose_slowly() {
        let h = Homing::default();
        let target = Pose::from_kinova([30.0, 10.0, 30.0, 180.0, 0.0, 90.0]);
        let mut pose = Pose::from_kinova([55.0, -20.0, 12.0, 150.0, 20.0, 60.0]);
        let mut gripper = 0.8;
        let dt = 0.02;
        let mut steps = 0;
        while !h.arrived(&pose, gripper, &target, 0.0) {
            let t = h.twist(&pose, gripper, &target, 0.0);
            assert!(t.linear.norm() <= h.max_linear + 1e-12);
            assert!(t.angular.norm() <= h.max_angular + 1e-9);
            pose = pose.moved(&t.linear, &t.angular, dt);
            // Positive opens: the gripper closes less.
            gripper = (gripper - t.gripper * dt).clamp(0.0, 1.0);
            steps += 1;
            assert!(steps < 200_000, "never arrived: {:?}", pose.to_kinova());
        }
        assert!(pose.distance_cm(&target) <= 0.5);
        assert!(pose.angle_to_deg(&target) <= 1.0);
        assert_eq!(h.twist(&pose, gripper, &target, 0.0), Twist::ZERO);
    }

    #[test]
    fn bad_numbers_give_no_motion() {
        let h = Homing::default();
        let target = Pose::from_kinova([30.0, 10.0, 30.0, 180.0, 0.0, 90.0]);
        let pose = Pose::from_kinova([30.0, 10.0, 40.0, 180.0, 0.0, 90.0]);
        assert_eq!(h.twist(&pose, f64::NAN, &target, 0.0), Twist::ZERO);
    }
}
