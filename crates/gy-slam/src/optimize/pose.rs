//! Motion-only bundle adjustment (ORB-SLAM's `PoseOptimization`): the pose that best explains
//! the matched map points, robust to wrong matches. Four rounds of ten Levenberg–Marquardt
//! iterations on the observations currently classed as inliers, each round restarting from the
//! initial pose; after each round every observation is re-classified by its chi-square against
//! 5.991 (monocular) or 7.815 (stereo); the Huber kernel is dropped for the last round. A round
//! ends early when a step no longer lowers the cost measurably ([`CONVERGED`]).

use gy_geom::{Se3, Vec3};
use nalgebra::{Matrix6, SMatrix, Translation3, UnitQuaternion, Vector3, Vector6};

use super::reprojection::{
    chi2_threshold, huber_cost, huber_weight, point_jacobian_pose, project_stereo, project_stereo_point,
};
use crate::rig::Rig;

/// One matched map point as the pose optimiser sees it.
#[derive(Debug, Clone, Copy)]
pub struct PoseObservation {
    pub point: Vec3,
    pub u: f64,
    pub v: f64,
    /// The virtual right coordinate for a depth-backed (close) keypoint.
    pub right_u: Option<f64>,
    /// `1 / sigma²` of the keypoint's pyramid level.
    pub inv_sigma2: f64,
}

#[derive(Debug, Clone)]
pub struct PoseResult {
    pub pose: Se3,
    /// Per observation: inlier after the last round.
    pub inliers: Vec<bool>,
    pub inlier_count: usize,
}

const ROUNDS: usize = 4;
const ITERATIONS: usize = 10;
/// A round stops early once a step lowers the cost by no more than this fraction: the pose has
/// converged, and the remaining iterations (g2o runs all ten) only move it by rounding noise.
/// Measured on a walking sequence: ~30 Jacobian and ~87 cost passes per optimisation before,
/// about 19 of the accepted steps changing the cost by under 1e-6 of itself.
const CONVERGED: f64 = 1e-6;

/// Information-weighted squared error and residual rows of one observation at `pose`.
fn error(o: &PoseObservation, pose: &Se3, rig: &Rig) -> Option<(f64, Vector3<f64>, SMatrix<f64, 3, 6>)> {
    let pc = pose.transform_point(&o.point.into()).coords;
    let (pred, jp) = project_stereo(&pc, rig)?;
    let (chi2, e) = weighted_residual(o, pred);
    let mut j = -(jp * point_jacobian_pose(&pc));
    if o.right_u.is_none() {
        j.row_mut(2).fill(0.0);
    }
    Some((chi2, e, j))
}

/// [`error`]'s squared error alone (costs and inlier tests need no Jacobian: about half of all
/// evaluations).
fn chi2(o: &PoseObservation, pose: &Se3, rig: &Rig) -> Option<f64> {
    let pc = pose.transform_point(&o.point.into()).coords;
    Some(weighted_residual(o, project_stereo_point(&pc, rig)?).0)
}

#[inline]
fn weighted_residual(o: &PoseObservation, pred: Vector3<f64>) -> (f64, Vector3<f64>) {
    let obs = Vector3::new(o.u, o.v, o.right_u.unwrap_or(0.0));
    let mut e = obs - pred;
    if o.right_u.is_none() {
        e.z = 0.0;
    }
    (e.norm_squared() * o.inv_sigma2, e)
}

fn threshold(o: &PoseObservation) -> f64 {
    chi2_threshold(o.right_u.is_some())
}

/// Robust cost of the inliers at `pose`.
fn cost(obs: &[PoseObservation], inliers: &[bool], pose: &Se3, rig: &Rig, robust: bool) -> f64 {
    obs.iter()
        .zip(inliers)
        .filter(|(_, &keep)| keep)
        .map(|(o, _)| match chi2(o, pose, rig) {
            Some(chi2) if robust => huber_cost(chi2, threshold(o)),
            Some(chi2) => chi2,
            // Behind the camera: as bad as a far outlier.
            None => 1e6,
        })
        .sum()
}

pub(super) fn retract(pose: &Se3, d: &Vector6<f64>) -> Se3 {
    let step = Se3::from_parts(
        Translation3::new(d[3], d[4], d[5]),
        UnitQuaternion::from_scaled_axis(Vector3::new(d[0], d[1], d[2])),
    );
    let mut next = step * pose;
    // Products of unit quaternions drift off the unit sphere, and the motion model compounds
    // the drift geometrically from frame to frame (seen: |q| = 21 after 50 frames).
    next.rotation.renormalize();
    next
}

/// Levenberg–Marquardt on the inliers from `start`.
fn solve(obs: &[PoseObservation], inliers: &[bool], start: &Se3, rig: &Rig, robust: bool) -> Se3 {
    let mut pose = *start;
    let mut current = cost(obs, inliers, &pose, rig, robust);
    let mut lambda = 1e-3;
    for _ in 0..ITERATIONS {
        let mut h = Matrix6::<f64>::zeros();
        let mut g = Vector6::<f64>::zeros();
        for (o, _) in obs.iter().zip(inliers).filter(|(_, &keep)| keep) {
            let Some((chi2, e, j)) = error(o, &pose, rig) else {
                continue;
            };
            let w = if robust { huber_weight(chi2, threshold(o)) } else { 1.0 } * o.inv_sigma2;
            h += j.transpose() * j * w;
            g += j.transpose() * e * w;
        }
        let (mut improved, mut converged) = (false, false);
        for _ in 0..10 {
            let mut damped = h;
            for k in 0..6 {
                damped[(k, k)] += lambda * h[(k, k)].max(1e-9);
            }
            let Some(chol) = damped.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let step = -chol.solve(&g);
            let candidate = retract(&pose, &step);
            let c = cost(obs, inliers, &candidate, rig, robust);
            if c < current {
                converged = current - c <= CONVERGED * current;
                pose = candidate;
                current = c;
                lambda = (lambda / 3.0).max(1e-9);
                improved = true;
                break;
            }
            lambda *= 4.0;
        }
        if !improved || converged {
            break;
        }
    }
    pose
}

/// Optimise `initial` against `observations`. Fewer than 3 observations leave it unchanged.
pub fn optimize_pose(initial: &Se3, observations: &[PoseObservation], rig: &Rig) -> PoseResult {
    let n = observations.len();
    let mut inliers = vec![true; n];
    if n < 3 {
        return PoseResult {
            pose: *initial,
            inlier_count: n,
            inliers,
        };
    }
    let mut pose = *initial;
    for round in 0..ROUNDS {
        let robust = round < ROUNDS - 1;
        pose = solve(observations, &inliers, initial, rig, robust);
        let mut count = 0;
        for (o, keep) in observations.iter().zip(inliers.iter_mut()) {
            *keep = matches!(chi2(o, &pose, rig), Some(chi2) if chi2 <= threshold(o));
            count += *keep as usize;
        }
        if count < 10 {
            break;
        }
    }
    let inlier_count = inliers.iter().filter(|&&k| k).count();
    PoseResult {
        pose,
        inliers,
        inlier_count,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn rig() -> Rig {
        crate::rig::test_rig()
    }

    #[test]
    fn recovers_the_pose_and_flags_the_wrong_matches() {
        let rig = rig();
        let truth = Se3::from_parts(
            Translation3::new(0.1, -0.05, 0.2),
            UnitQuaternion::from_euler_angles(0.02, -0.03, 0.05),
        );
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut rnd = || rng.gen::<f64>();
        let mut observations = Vec::new();
        let mut wrong = Vec::new();
        for i in 0..200 {
            let pc = Vec3::new(rnd() * 4.0 - 2.0, rnd() * 3.0 - 1.5, 1.0 + rnd() * 4.0);
            let world = truth.inverse_transform_point(&pc.into()).coords;
            let (mut u, mut v) = rig.project(&pc).unwrap();
            let bad = i % 5 == 0;
            if bad {
                // A wrong match: tens of pixels off.
                u += 30.0 + rnd() * 40.0;
                v -= 25.0 + rnd() * 40.0;
            } else {
                u += rnd() - 0.5;
                v += rnd() - 0.5;
            }
            let close = pc.z < rig.th_depth;
            observations.push(PoseObservation {
                point: world,
                u,
                v,
                right_u: close.then(|| u - rig.bf / pc.z),
                inv_sigma2: 1.0,
            });
            wrong.push(bad);
        }
        let start = Se3::from_parts(
            Translation3::new(0.13, -0.02, 0.17),
            UnitQuaternion::from_euler_angles(0.0, -0.01, 0.06),
        );
        let r = optimize_pose(&start, &observations, &rig);
        let dt = (r.pose.translation.vector - truth.translation.vector).norm();
        let dr = r.pose.rotation.angle_to(&truth.rotation).to_degrees();
        assert!(
            dt < 5e-3 && dr < 0.1,
            "translation error {dt} m, rotation error {dr} deg"
        );
        for (i, (&inlier, &bad)) in r.inliers.iter().zip(&wrong).enumerate() {
            assert_eq!(inlier, !bad, "observation {i}");
        }
        assert_eq!(r.inlier_count, 160);
    }
}
