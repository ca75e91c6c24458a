//! Rotation angles, computed the way evo does (through scipy's quaternion), so that angular
//! errors agree with evo to machine precision even for tiny rotations, where the textbook
//! `acos((trace - 1) / 2)` loses half of its significant digits.

use nalgebra::{Matrix3, UnitQuaternion};

/// Angle of a rotation in radians, in `[0, pi]`.
///
/// `2 * atan2(|v|, |w|)` is exact to the last bit for small and large angles alike.
pub fn rotation_angle(q: &UnitQuaternion<f64>) -> f64 {
    let q = q.quaternion();
    2.0 * q.imag().norm().atan2(q.w.abs())
}

/// Angle of a rotation matrix in radians, in `[0, pi]`.
///
/// The matrix is turned into a quaternion with the method scipy's `Rotation.from_matrix` uses
/// (Markley: pick the largest of the diagonal and the trace for a stable pivot), which is what
/// evo's `so3_log_angle` goes through.
pub fn rotation_angle_of_matrix(m: &Matrix3<f64>) -> f64 {
    let decision = [m[(0, 0)], m[(1, 1)], m[(2, 2)], m.trace()];
    let mut choice = 0;
    for (k, value) in decision.iter().enumerate() {
        if *value > decision[choice] {
            choice = k;
        }
    }
    // q = [x, y, z, w] as scipy stores it.
    let mut q = [0.0f64; 4];
    if choice != 3 {
        let i = choice;
        let j = (i + 1) % 3;
        let k = (j + 1) % 3;
        q[i] = 1.0 - decision[3] + 2.0 * m[(i, i)];
        q[j] = m[(j, i)] + m[(i, j)];
        q[k] = m[(k, i)] + m[(i, k)];
        q[3] = m[(k, j)] - m[(j, k)];
    } else {
        q[0] = m[(2, 1)] - m[(1, 2)];
        q[1] = m[(0, 2)] - m[(2, 0)];
        q[2] = m[(1, 0)] - m[(0, 1)];
        q[3] = 1.0 + decision[3];
    }
    let imag = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt();
    2.0 * imag.atan2(q[3].abs())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn angle_of_axis_angle_rotations() {
        for &angle in &[0.0, 1e-9, 1e-4, 0.3, 1.5, 3.0, std::f64::consts::PI] {
            let axis = Vector3::new(0.3, -0.5, 0.8).normalize();
            let q = UnitQuaternion::from_scaled_axis(axis * angle);
            let from_q = rotation_angle(&q);
            let from_m = rotation_angle_of_matrix(q.to_rotation_matrix().matrix());
            let tol = 1e-12 * angle.max(1e-300) + 1e-15;
            assert!((from_q - angle).abs() <= tol, "quaternion: {from_q} vs {angle}");
            assert!(
                (from_m - angle).abs() <= 1e-9 * angle + 1e-15,
                "matrix: {from_m} vs {angle}"
            );
        }
    }

    #[test]
    fn tiny_angles_keep_their_digits() {
        // acos-based formulas return 0 or ~1.5e-8 here; the quaternion route keeps 1e-10.
        let q = UnitQuaternion::from_scaled_axis(Vector3::new(1e-10, 0.0, 0.0));
        let m = q.to_rotation_matrix();
        let a = rotation_angle_of_matrix(m.matrix());
        assert!((a - 1e-10).abs() < 1e-16, "{a}");
    }
}
