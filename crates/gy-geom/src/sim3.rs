//! Similarity transformations (scale, rotation, translation), as produced by Umeyama's method.

use crate::{Mat3, Se3, Vec3};
use nalgebra::{Rotation3, Translation3, UnitQuaternion};

/// `x -> scale * R * x + t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sim3 {
    pub rotation: Mat3,
    pub translation: Vec3,
    pub scale: f64,
}

impl Sim3 {
    pub fn identity() -> Self {
        Sim3 {
            rotation: Mat3::identity(),
            translation: Vec3::zeros(),
            scale: 1.0,
        }
    }

    /// Transform a point.
    pub fn transform_point(&self, p: &Vec3) -> Vec3 {
        self.rotation * (p * self.scale) + self.translation
    }

    /// Apply to a camera-to-world pose the way evo's `PosePath3D.align` does: first the positions
    /// are scaled, then the rigid part is multiplied from the left. The orientation is only rotated.
    pub fn transform_pose(&self, pose: &Se3) -> Se3 {
        let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(self.rotation));
        let t = self.transform_point(&pose.translation.vector);
        Se3::from_parts(Translation3::from(t), rot * pose.rotation)
    }

    /// Only the scale part, as evo applies with `--correct_scale` without `--align`.
    pub fn scale_only(scale: f64) -> Self {
        Sim3 {
            scale,
            ..Sim3::identity()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transform_pose_scales_position_and_rotates_orientation() {
        let r = UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3);
        let s = Sim3 {
            rotation: *r.to_rotation_matrix().matrix(),
            translation: Vec3::new(1.0, 2.0, 3.0),
            scale: 2.0,
        };
        let pose = Se3::from_parts(
            Translation3::new(0.5, -1.0, 0.25),
            UnitQuaternion::from_euler_angles(-0.3, 0.0, 0.7),
        );
        let out = s.transform_pose(&pose);
        let expected_t = r * (Vec3::new(0.5, -1.0, 0.25) * 2.0) + Vec3::new(1.0, 2.0, 3.0);
        assert!((out.translation.vector - expected_t).norm() < 1e-12);
        assert!(out.rotation.angle_to(&(r * pose.rotation)) < 1e-12);
    }
}
