//! The reprojection model shared by the optimisers: an RGB-D observation is `(u, v, u_right)`
//! (stereo, depth-backed) or `(u, v)` (monocular, no trusted depth), compared with the
//! projection of the point in the camera; the chi-square thresholds (95%, 3 and 2 degrees of
//! freedom) that classify outliers and set the Huber width are ORB-SLAM's.

use gy_geom::Vec3;
use nalgebra::{Matrix3x6, SMatrix, Vector3};

use crate::rig::Rig;

/// 95% chi-square quantile for 2 degrees of freedom (u, v).
pub const CHI2_MONO: f64 = 5.991;
/// 95% chi-square quantile for 3 degrees of freedom (u, v, u_right).
pub const CHI2_STEREO: f64 = 7.815;

/// The chi-square bound of an observation: stereo (depth-backed) or monocular.
#[inline]
pub fn chi2_threshold(stereo: bool) -> f64 {
    if stereo {
        CHI2_STEREO
    } else {
        CHI2_MONO
    }
}

/// The Huber cost of a squared (information-weighted) error `chi2` with threshold `delta2`:
/// quadratic inside, linear outside.
#[inline]
pub fn huber_cost(chi2: f64, delta2: f64) -> f64 {
    if chi2 <= delta2 {
        chi2
    } else {
        2.0 * (delta2 * chi2).sqrt() - delta2
    }
}

/// Huber weight for a squared (information-weighted) error `chi2` with threshold `delta2`:
/// 1 inside, `delta / |e|` outside.
#[inline]
pub fn huber_weight(chi2: f64, delta2: f64) -> f64 {
    if chi2 <= delta2 {
        1.0
    } else {
        (delta2 / chi2).sqrt()
    }
}

/// The predicted `(u, v, u_right)` of camera point `pc` and its Jacobian with respect to `pc`;
/// `None` when the point is (nearly) behind the camera.
#[inline]
pub fn project_stereo(pc: &Vec3, rig: &Rig) -> Option<(Vector3<f64>, SMatrix<f64, 3, 3>)> {
    let pred = project_stereo_point(pc, rig)?;
    let c = &rig.camera;
    let iz = 1.0 / pc.z;
    let iz2 = iz * iz;
    #[rustfmt::skip]
    let j = SMatrix::<f64, 3, 3>::new(
        c.fx * iz, 0.0, -c.fx * pc.x * iz2,
        0.0, c.fy * iz, -c.fy * pc.y * iz2,
        c.fx * iz, 0.0, -c.fx * pc.x * iz2 + rig.bf * iz2,
    );
    Some((pred, j))
}

/// [`project_stereo`]'s `(u, v, u_right)` alone, for costs that need no Jacobian.
#[inline]
pub fn project_stereo_point(pc: &Vec3, rig: &Rig) -> Option<Vector3<f64>> {
    if pc.z <= 1e-6 {
        return None;
    }
    let c = &rig.camera;
    let iz = 1.0 / pc.z;
    let u = c.fx * pc.x * iz + c.cx;
    let v = c.fy * pc.y * iz + c.cy;
    Some(Vector3::new(u, v, u - rig.bf * iz))
}

/// Jacobian of the camera point with respect to a left perturbation `exp(d) * T` of the pose,
/// `d = (rotation, translation)`: `[-[pc]x | I]`.
#[inline]
pub fn point_jacobian_pose(pc: &Vec3) -> Matrix3x6<f64> {
    #[rustfmt::skip]
    let j = Matrix3x6::new(
        0.0, pc.z, -pc.y, 1.0, 0.0, 0.0,
        -pc.z, 0.0, pc.x, 0.0, 1.0, 0.0,
        pc.y, -pc.x, 0.0, 0.0, 0.0, 1.0,
    );
    j
}
