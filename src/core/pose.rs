//! End-effector and object poses, and the one place the Euler convention is stated.
//!
//! Convention (Kinova's): a pose is reported as x, y, z in centimetres in the base frame
//! (x forward, y left, z up) and theta_x, theta_y, theta_z in degrees, extrinsic X-Y-Z Euler
//! angles, i.e. `R = Rz(theta_z) * Ry(theta_y) * Rx(theta_x)`. Internally a pose is an
//! isometry in metres.

use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose(pub Isometry3<f64>);

impl Pose {
    /// From Kinova's six numbers: centimetres and degrees.
    pub fn from_kinova(k: [f64; 6]) -> Pose {
        let [x, y, z, tx, ty, tz] = k;
        let rot = Rotation3::from_euler_angles(tx.to_radians(), ty.to_radians(), tz.to_radians());
        Pose(Isometry3::from_parts(
            Translation3::new(x / 100.0, y / 100.0, z / 100.0),
            UnitQuaternion::from_rotation_matrix(&rot),
        ))
    }

    /// To Kinova's six numbers: centimetres, and degrees wrapped to (-180, 180].
    pub fn to_kinova(&self) -> [f64; 6] {
        let p = self.position_cm();
        let t = self.theta_deg();
        // Rounding noise (-1e-15) would show as "-0.0".
        [p.x, p.y, p.z, t[0], t[1], t[2]].map(|v| if v.abs() < 1e-9 { 0.0 } else { v })
    }

    /// Every number of the pose is finite: a pose lams may steer by.
    pub fn is_finite(&self) -> bool {
        self.0.translation.vector.iter().all(|v| v.is_finite())
            && self.0.rotation.coords.iter().all(|v| v.is_finite())
    }

    pub fn position(&self) -> Vector3<f64> {
        self.0.translation.vector
    }

    pub fn position_cm(&self) -> Vector3<f64> {
        self.position() * 100.0
    }

    /// theta_x, theta_y, theta_z in degrees, each wrapped to (-180, 180].
    pub fn theta_deg(&self) -> [f64; 3] {
        let (r, p, y) = self.0.rotation.euler_angles();
        [
            wrap_deg(r.to_degrees()),
            wrap_deg(p.to_degrees()),
            wrap_deg(y.to_degrees()),
        ]
    }

    pub fn rotation(&self) -> &UnitQuaternion<f64> {
        &self.0.rotation
    }

    /// A tool axis (0 = x, 1 = y, 2 = z: the approach) expressed in the base frame.
    pub fn tool_axis(&self, axis: usize) -> Vector3<f64> {
        let mut v = Vector3::zeros();
        v[axis] = 1.0;
        self.0.rotation * v
    }

    /// Applies a MIXED-frame velocity for `dt` seconds: `linear` in m/s in the base frame,
    /// `angular_deg` in deg/s about the tool's own axes.
    pub fn moved(&self, linear: &Vector3<f64>, angular_deg: &Vector3<f64>, dt: f64) -> Pose {
        let translation = Translation3::from(self.position() + linear * dt);
        let step = UnitQuaternion::from_scaled_axis(angular_deg.map(f64::to_radians) * dt);
        Pose(Isometry3::from_parts(translation, self.0.rotation * step))
    }

    /// The angle in degrees of the rotation between two orientations (0 to 180).
    pub fn angle_to_deg(&self, other: &Pose) -> f64 {
        self.0.rotation.angle_to(&other.0.rotation).to_degrees()
    }

    /// Distance between the two positions in centimetres.
    pub fn distance_cm(&self, other: &Pose) -> f64 {
        (self.position() - other.position()).norm() * 100.0
    }
}

/// Wraps an angle in degrees to (-180, 180].
pub fn wrap_deg(a: f64) -> f64 {
    let mut w = a % 360.0;
    if w <= -180.0 {
        w += 360.0;
    } else if w > 180.0 {
        w -= 360.0;
    }
    // Keep -0.0 and the rounding residue of 180 from showing as -180.
    if (w + 180.0).abs() < 1e-9 {
        180.0
    } else {
        w + 0.0
    }
}

/// Poses are written in task files as Kinova's six numbers.
impl Serialize for Pose {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.to_kinova().serialize(s)
    }
}

impl<'de> Deserialize<'de> for Pose {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let k = <[f64; 6]>::deserialize(d)?;
        if k.iter().any(|v| !v.is_finite()) {
            return Err(serde::de::Error::custom(
                "a pose's six numbers must be finite",
            ));
        }
        Ok(Pose::from_kinova(k))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: [f64; 6], b: [f64; 6]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6)
    }

    #[test]
    fn kinova_numbers_round_trip() {
        for k in [
            [40.0, 35.0, 20.0, 180.0, 0.0, 90.0],
            [40.05, 34.77, 3.0, 90.0, 0.0, 90.0],
            [85.28, -1.42, 10.0, 90.0, 0.0, 60.0],
            [10.0, -20.0, 5.0, -30.0, 45.0, -150.0],
        ] {
            assert!(close(Pose::from_kinova(k).to_kinova(), k), "{k:?}");
        }
    }

    #[test]
    fn gripper_down_pose_points_the_tool_axes_as_stated() {
        // theta (180, 0, 90): the approach axis points down, the tool's x to the base's left.
        let p = Pose::from_kinova([40.0, 35.0, 20.0, 180.0, 0.0, 90.0]);
        assert!((p.tool_axis(2) - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-9);
        assert!((p.tool_axis(0) - Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-9);
        assert!((p.tool_axis(1) - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-9);
        // theta (90, 0, 90): pointing forward, top up.
        let h = Pose::from_kinova([40.0, 0.0, 20.0, 90.0, 0.0, 90.0]);
        assert!((h.tool_axis(2) - Vector3::x()).norm() < 1e-9);
        assert!((h.tool_axis(1) - Vector3::z()).norm() < 1e-9);
    }

    #[test]
    fn wrap_keeps_angles_in_the_half_open_range() {
        assert_eq!(wrap_deg(190.0), -170.0);
        assert_eq!(wrap_deg(-180.0), 180.0);
        assert_eq!(wrap_deg(180.0), 180.0);
        assert_eq!(wrap_deg(540.0), 180.0);
        assert_eq!(wrap_deg(-10.0), -10.0);
        assert_eq!(wrap_deg(350.0), -10.0);
    }
}
