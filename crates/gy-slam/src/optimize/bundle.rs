//! Bundle adjustment of keyframe poses and map points: sparse Levenberg–Marquardt whose normal
//! equations are reduced to the poses by the Schur complement (points are eliminated block by
//! block, 3x3 each), as g2o's BlockSolver does for ORB-SLAM's local BA. The reduced system is
//! dense (6 x poses, at most a few hundred unknowns in a local window) and solved by Cholesky.
//!
//! Written by hand: the Rust solvers measured or considered (argmin: no sparse Schur; factrs /
//! tiny-solver: young, generic residual machinery at a far higher cost per edge) do not offer
//! the fixed-structure reprojection BA that this needs, and the whole solver is ~200 lines.

use std::collections::HashMap;

use gy_geom::{Se3, Vec3};
use nalgebra::{DMatrix, DVector, Matrix3, Matrix3x6, Matrix6, Matrix6x3, Vector3, Vector6};

use super::pose::retract;
use super::reprojection::{
    chi2_threshold, huber_cost, huber_weight, point_jacobian_pose, project_stereo, project_stereo_point,
};
use crate::rig::Rig;

/// Information of a depth-backed observation's disparity relative to its pixel coordinates.
///
/// ORB-SLAM's stereo edge compares `(u, v, u_right)` with one variance for all three, so the
/// depth enters through `u_right = u - bf / z`, correlated with the u error and only as precise
/// as the keypoint. An RGB-D camera's depth is far more precise than that: 1.5 mm x z² of depth
/// noise is bf x 1.5e-3 = 0.06 px of disparity at any distance (TUM's Kinect, the simulator).
/// With ORB-SLAM's weighting, local BA contracted the simulator trajectories by 4-7% and made
/// them worse than no BA at all (the optimum fitted pixel noise along a weakly determined
/// rotation-translation direction: 8% lower cost than the true poses on the same inliers); with
/// the disparity decorrelated and weighted 30x (sigma ~0.18 px, a conservative 3x the sensor's)
/// the scale stays within 0.7% and LBA lowers the mean ATE of four sequences from 3.9 to 3.5 mm.
/// Measured in docs/BENCHMARKS.md.
pub const DISPARITY_INFORMATION: f64 = 30.0;

#[derive(Debug, Clone, Copy)]
pub struct BaCamera {
    /// World-to-camera.
    pub pose: Se3,
    /// Fixed cameras anchor the gauge: they constrain points but do not move.
    pub fixed: bool,
}

#[derive(Debug, Clone, Copy)]
pub struct BaObservation {
    pub camera: usize,
    pub point: usize,
    pub u: f64,
    pub v: f64,
    /// For depth-backed keypoints: the virtual right coordinate.
    pub right_u: Option<f64>,
    pub inv_sigma2: f64,
}

impl BaObservation {
    pub fn threshold(&self) -> f64 {
        chi2_threshold(self.right_u.is_some())
    }
}

#[derive(Debug, Clone, Default)]
pub struct BaProblem {
    pub cameras: Vec<BaCamera>,
    pub points: Vec<Vec3>,
    pub observations: Vec<BaObservation>,
}

/// Residual, information-weighted chi-square and Jacobians (pose, point) of one observation.
type Linearised = (Vector3<f64>, f64, Matrix3x6<f64>, Matrix3<f64>);

impl BaProblem {
    fn linearise(&self, o: &BaObservation, pose: &Se3, point: &Vec3, rig: &Rig) -> Option<Linearised> {
        let pc = pose.transform_point(&(*point).into()).coords;
        let (pred, jp) = project_stereo(&pc, rig)?;
        let (e, chi2) = residual(o, pred);
        let mut j_pose = -(jp * point_jacobian_pose(&pc));
        let mut j_point = -(jp * pose.rotation.to_rotation_matrix().matrix());
        if o.right_u.is_none() {
            j_pose.row_mut(2).fill(0.0);
            j_point.row_mut(2).fill(0.0);
        } else {
            // The disparity row, as in `residual`.
            let w = DISPARITY_INFORMATION.sqrt();
            let (jp0, jp2) = (j_pose.row(0).into_owned(), j_pose.row(2).into_owned());
            j_pose.set_row(2, &((jp0 - jp2) * w));
            let (jl0, jl2) = (j_point.row(0).into_owned(), j_point.row(2).into_owned());
            j_point.set_row(2, &((jl0 - jl2) * w));
        }
        Some((e, chi2, j_pose, j_point))
    }

    /// [`BaProblem::linearise`]'s chi-square alone (costs and outlier tests need no Jacobians).
    fn chi2(&self, o: &BaObservation, pose: &Se3, point: &Vec3, rig: &Rig) -> Option<f64> {
        let pc = pose.transform_point(&(*point).into()).coords;
        Some(residual(o, project_stereo_point(&pc, rig)?).1)
    }
}

/// Residual and information-weighted chi-square of one observation given its prediction
/// `(u, v, u_right)`.
#[inline]
fn residual(o: &BaObservation, pred: Vector3<f64>) -> (Vector3<f64>, f64) {
    let mut e = Vector3::new(o.u, o.v, o.right_u.unwrap_or(0.0)) - pred;
    if o.right_u.is_none() {
        e.z = 0.0;
    } else {
        // The depth as a disparity residual (u - u_right), decorrelated from the u error and
        // weighted by the depth sensor's precision; see DISPARITY_INFORMATION.
        e.z = (e.x - e.z) * DISPARITY_INFORMATION.sqrt();
    }
    (e, e.norm_squared() * o.inv_sigma2)
}

/// A problem bound to its camera model.
pub struct BundleAdjuster<'a> {
    pub problem: BaProblem,
    rig: &'a Rig,
}

impl<'a> BundleAdjuster<'a> {
    pub fn new(problem: BaProblem, rig: &'a Rig) -> Self {
        BundleAdjuster { problem, rig }
    }

    /// Chi-square of observation `k` at the current estimates (`None`: behind the camera).
    pub fn chi2(&self, k: usize) -> Option<f64> {
        let o = &self.problem.observations[k];
        self.problem.chi2(
            o,
            &self.problem.cameras[o.camera].pose,
            &self.problem.points[o.point],
            self.rig,
        )
    }

    fn cost(&self, cameras: &[BaCamera], points: &[Vec3], active: &[bool], robust: bool) -> f64 {
        let mut total = 0.0;
        for (o, _) in self.problem.observations.iter().zip(active).filter(|(_, &a)| a) {
            match self
                .problem
                .chi2(o, &cameras[o.camera].pose, &points[o.point], self.rig)
            {
                Some(chi2) if robust => total += huber_cost(chi2, o.threshold()),
                Some(chi2) => total += chi2,
                None => total += 1e6,
            }
        }
        total
    }

    /// Run up to `iterations` Levenberg–Marquardt steps over the `active` observations; returns
    /// the final cost.
    pub fn optimise(&mut self, iterations: usize, active: &[bool], robust: bool) -> f64 {
        let free: Vec<usize> = (0..self.problem.cameras.len())
            .filter(|&c| !self.problem.cameras[c].fixed)
            .collect();
        let slot: HashMap<usize, usize> = free.iter().enumerate().map(|(s, &c)| (c, s)).collect();
        let (np, nl) = (free.len(), self.problem.points.len());
        let mut current = self.cost(&self.problem.cameras, &self.problem.points, active, robust);
        let mut lambda = 1e-4;
        for _ in 0..iterations {
            // Normal equations, block by block.
            let mut hpp = vec![Matrix6::<f64>::zeros(); np];
            let mut bp = vec![Vector6::<f64>::zeros(); np];
            let mut hll = vec![Matrix3::<f64>::zeros(); nl];
            let mut bl = vec![Vector3::<f64>::zeros(); nl];
            // (observation, pose slot) -> Hpl block, for the observations of free cameras.
            let mut hpl: Vec<Option<(usize, Matrix6x3<f64>)>> = vec![None; self.problem.observations.len()];
            for (k, o) in self.problem.observations.iter().enumerate() {
                if !active[k] {
                    continue;
                }
                let cam = &self.problem.cameras[o.camera];
                let Some((e, chi2, jc, jl)) =
                    self.problem
                        .linearise(o, &cam.pose, &self.problem.points[o.point], self.rig)
                else {
                    continue;
                };
                let w = if robust { huber_weight(chi2, o.threshold()) } else { 1.0 } * o.inv_sigma2;
                hll[o.point] += jl.transpose() * jl * w;
                bl[o.point] -= jl.transpose() * e * w;
                if let Some(&s) = slot.get(&o.camera) {
                    hpp[s] += jc.transpose() * jc * w;
                    bp[s] -= jc.transpose() * e * w;
                    hpl[k] = Some((s, jc.transpose() * jl * w));
                }
            }
            // Observations of each point by free cameras.
            let mut by_point: Vec<Vec<usize>> = vec![Vec::new(); nl];
            for (k, h) in hpl.iter().enumerate() {
                if h.is_some() {
                    by_point[self.problem.observations[k].point].push(k);
                }
            }
            let mut accepted = false;
            for _ in 0..10 {
                let damp3 = |m: &Matrix3<f64>| {
                    let mut d = *m;
                    for i in 0..3 {
                        d[(i, i)] += lambda * m[(i, i)].max(1e-6);
                    }
                    d
                };
                let hll_inv: Vec<Option<Matrix3<f64>>> = hll.iter().map(|m| damp3(m).try_inverse()).collect();
                // The reduced camera system, block by block in fixed-size 6x6 blocks (dynamic
                // matrix views made the Schur complement the slowest part of a large window),
                // then copied into one dense matrix for the Cholesky factorisation.
                let mut blocks = vec![Matrix6::<f64>::zeros(); np * np];
                let mut rhs_blocks = bp.clone();
                for (i, h) in hpp.iter().enumerate() {
                    let mut d = *h;
                    for j in 0..6 {
                        d[(j, j)] += lambda * h[(j, j)].max(1e-6);
                    }
                    blocks[i * np + i] = d;
                }
                let elimination = Elimination {
                    by_point: &by_point,
                    hll_inv: &hll_inv,
                    hpl: &hpl,
                    bl: &bl,
                    np,
                };
                reduce_points(&elimination, &mut blocks, &mut rhs_blocks);
                let mut s = DMatrix::<f64>::zeros(6 * np, 6 * np);
                let mut rhs = DVector::<f64>::zeros(6 * np);
                for i in 0..np {
                    rhs.rows_mut(6 * i, 6).copy_from(&rhs_blocks[i]);
                    for j in 0..np {
                        s.view_mut((6 * i, 6 * j), (6, 6)).copy_from(&blocks[i * np + j]);
                    }
                }
                let dp = if np > 0 {
                    match s.clone().cholesky() {
                        Some(c) => c.solve(&rhs),
                        None => {
                            lambda *= 10.0;
                            continue;
                        }
                    }
                } else {
                    DVector::zeros(0)
                };
                // Back-substitution for the points.
                let mut points = self.problem.points.clone();
                for (l, p) in points.iter_mut().enumerate() {
                    let Some(inv) = hll_inv[l] else { continue };
                    let mut r = bl[l];
                    for &k in &by_point[l] {
                        let (s_, w) = hpl[k].expect("listed");
                        r -= w.transpose() * dp.rows(6 * s_, 6);
                    }
                    *p += inv * r;
                }
                let mut cameras = self.problem.cameras.clone();
                for (s_, &c) in free.iter().enumerate() {
                    let d = Vector6::from_iterator(dp.rows(6 * s_, 6).iter().copied());
                    cameras[c].pose = retract(&cameras[c].pose, &d);
                }
                let candidate = self.cost(&cameras, &points, active, robust);
                if candidate < current {
                    self.problem.cameras = cameras;
                    self.problem.points = points;
                    current = candidate;
                    lambda = (lambda / 3.0).max(1e-9);
                    accepted = true;
                    break;
                }
                lambda *= 4.0;
            }
            if !accepted {
                break;
            }
        }
        current
    }
}

/// What the point elimination reads: per point its observations by free cameras, its damped
/// inverse information block and its right-hand side; per observation its pose slot and `W`.
struct Elimination<'a> {
    by_point: &'a [Vec<usize>],
    hll_inv: &'a [Option<Matrix3<f64>>],
    hpl: &'a [Option<(usize, Matrix6x3<f64>)>],
    bl: &'a [Vector3<f64>],
    np: usize,
}

/// Eliminate the points from the normal equations: for each point, subtract `W V^-1 W^T` from
/// the camera blocks and `W V^-1 b_l` from their right-hand sides. This is most of a local BA's
/// time (a point seen by m free cameras costs m(m+1)/2 6x6 blocks), so it is compiled for AVX2 +
/// FMA where the CPU has them: the crate is built for baseline x86-64, whose SSE2 does these
/// products two doubles at a time. The arithmetic is the same on both paths (no contraction
/// into FMA), so results do not depend on the CPU.
fn reduce_points(e: &Elimination, blocks: &mut [Matrix6<f64>], rhs_blocks: &mut [Vector6<f64>]) {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2,fma")]
        unsafe fn wide(e: &Elimination, blocks: &mut [Matrix6<f64>], rhs_blocks: &mut [Vector6<f64>]) {
            reduce_points_body(e, blocks, rhs_blocks)
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has AVX2 and FMA (checked just above).
            return unsafe { wide(e, blocks, rhs_blocks) };
        }
    }
    reduce_points_body(e, blocks, rhs_blocks)
}

/// `block -= a * b^T` for 6x3 `a`, `b`, written out so that it inlines into the caller's
/// target features (nalgebra's product is a separate, baseline-compiled function).
#[inline(always)]
fn sub_a_bt(block: &mut Matrix6<f64>, a: &Matrix6x3<f64>, b: &Matrix6x3<f64>) {
    for c in 0..6 {
        let (b0, b1, b2) = (b[(c, 0)], b[(c, 1)], b[(c, 2)]);
        for r in 0..6 {
            block[(r, c)] -= a[(r, 0)] * b0 + a[(r, 1)] * b1 + a[(r, 2)] * b2;
        }
    }
}

#[inline(always)]
fn reduce_points_body(e: &Elimination, blocks: &mut [Matrix6<f64>], rhs_blocks: &mut [Vector6<f64>]) {
    let Elimination {
        by_point,
        hll_inv,
        hpl,
        bl,
        np,
    } = *e;
    let mut w_inv: Vec<(usize, Matrix6x3<f64>, Matrix6x3<f64>)> = Vec::new();
    for (l, obs) in by_point.iter().enumerate() {
        let Some(inv) = hll_inv[l] else { continue };
        // W_a V^-1, once per observation.
        w_inv.clear();
        for &a in obs {
            let (sa, wa) = hpl[a].expect("listed");
            let mut wi = Matrix6x3::<f64>::zeros();
            for c in 0..3 {
                for r in 0..6 {
                    wi[(r, c)] = wa[(r, 0)] * inv[(0, c)] + wa[(r, 1)] * inv[(1, c)] + wa[(r, 2)] * inv[(2, c)];
                }
            }
            w_inv.push((sa, wa, wi));
        }
        let b = bl[l];
        for (i, &(sa, wa, wa_inv)) in w_inv.iter().enumerate() {
            let rhs = &mut rhs_blocks[sa];
            for r in 0..6 {
                rhs[r] -= wa_inv[(r, 0)] * b[0] + wa_inv[(r, 1)] * b[1] + wa_inv[(r, 2)] * b[2];
            }
            sub_a_bt(&mut blocks[sa * np + sa], &wa_inv, &wa);
            // The system is symmetric: each pair once, its transpose for the other.
            for &(sb, wb, _) in &w_inv[i + 1..] {
                let mut block = Matrix6::<f64>::zeros();
                sub_a_bt(&mut block, &wa_inv, &wb);
                blocks[sa * np + sb] += block;
                blocks[sb * np + sa] += block.transpose();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn rig() -> Rig {
        crate::rig::test_rig()
    }

    /// Seeded noise in [-0.5, 0.5).
    struct Noise(ChaCha8Rng);
    impl Noise {
        fn next(&mut self) -> f64 {
            self.0.gen::<f64>() - 0.5
        }
    }

    /// Five cameras sliding sideways in front of a wall of points: the analytic optimum is the
    /// truth (noise-free observations), so BA must return to it from perturbed estimates.
    #[test]
    fn returns_to_the_true_poses_and_points_and_flags_outliers() {
        let rig = rig();
        let mut rng = Noise(ChaCha8Rng::seed_from_u64(7));
        let truth_cams: Vec<Se3> = (0..5)
            .map(|i| {
                let twc = Se3::from_parts(
                    Translation3::new(0.15 * i as f64, 0.02 * i as f64, 0.0),
                    UnitQuaternion::from_euler_angles(0.0, 0.03 * i as f64, 0.0),
                );
                twc.inverse()
            })
            .collect();
        let truth_points: Vec<Vec3> = (0..300)
            .map(|_| Vec3::new(rng.next() * 3.0 + 0.3, rng.next() * 2.0, 2.0 + rng.next() * 3.0))
            .collect();
        let mut problem = BaProblem::default();
        for (i, &pose) in truth_cams.iter().enumerate() {
            problem.cameras.push(BaCamera { pose, fixed: i == 0 });
        }
        let mut outlier = Vec::new();
        for (j, p) in truth_points.iter().enumerate() {
            let seen_by = |pose: &Se3| {
                let pc = pose.transform_point(&(*p).into()).coords;
                rig.project(&pc).is_some_and(|(u, v)| rig.in_image(u, v))
            };
            // One wrong match on some points that all five cameras see (with fewer observers a
            // wrong one cannot be told from the right ones).
            let corrupt = truth_cams.iter().all(seen_by) && j % 7 == 0;
            for (i, pose) in truth_cams.iter().enumerate() {
                let pc = pose.transform_point(&(*p).into()).coords;
                let Some((mut u, mut v)) = rig.project(&pc) else {
                    continue;
                };
                if !rig.in_image(u, v) {
                    continue;
                }
                let bad = corrupt && i == j % 5;
                if bad {
                    u += 40.0;
                    v -= 35.0;
                }
                let right_u = (j % 2 == 0).then(|| u - rig.bf / pc.z);
                problem.observations.push(BaObservation {
                    camera: i,
                    point: j,
                    u,
                    v,
                    right_u,
                    inv_sigma2: 1.0,
                });
                outlier.push(bad);
            }
        }
        // Perturb everything but the fixed camera.
        for c in problem.cameras.iter_mut().skip(1) {
            let d = Vector6::new(
                rng.next() * 0.01,
                rng.next() * 0.01,
                rng.next() * 0.01,
                rng.next() * 0.02,
                rng.next() * 0.02,
                rng.next() * 0.02,
            );
            c.pose = retract(&c.pose, &d);
        }
        problem.points = truth_points.clone();
        for p in problem.points.iter_mut() {
            *p += Vec3::new(rng.next(), rng.next(), rng.next()) * 0.02;
        }
        let n = problem.observations.len();
        let mut ba = BundleAdjuster::new(problem, &rig);
        let all = vec![true; n];
        let before = ba.cost(&ba.problem.cameras, &ba.problem.points, &all, true);
        ba.optimise(10, &all, true);
        // ORB-SLAM's schedule: classify, then optimise the inliers without the robust kernel.
        let active: Vec<bool> = (0..n)
            .map(|k| ba.chi2(k).is_some_and(|c| c <= ba.problem.observations[k].threshold()))
            .collect();
        assert!(
            outlier.iter().filter(|&&b| b).count() >= 10,
            "the test has wrong matches"
        );
        for (k, (&a, &bad)) in active.iter().zip(&outlier).enumerate() {
            assert_eq!(a, !bad, "observation {k}");
        }
        let after = ba.optimise(10, &active, false);
        assert!(after < 1e-6 * before.max(1.0), "cost {before} -> {after}");
        for (est, truth) in ba.problem.cameras.iter().zip(&truth_cams) {
            let dt = (est.pose.translation.vector - truth.translation.vector).norm();
            let dr = est.pose.rotation.angle_to(&truth.rotation);
            assert!(dt < 1e-5 && dr < 1e-6, "camera off by {dt} m, {dr} rad");
        }
        for (j, (est, truth)) in ba.problem.points.iter().zip(&truth_points).enumerate() {
            // A point seen once without depth may slide along its ray: skip those.
            let obs: Vec<&BaObservation> = ba.problem.observations.iter().filter(|o| o.point == j).collect();
            if obs.len() >= 2 || obs.iter().any(|o| o.right_u.is_some()) {
                assert!((est - truth).norm() < 1e-4, "point {j} off by {}", (est - truth).norm());
            }
        }
    }
}
