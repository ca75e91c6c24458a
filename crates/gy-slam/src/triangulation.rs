//! New map points from a new keyframe and its neighbours (ORB-SLAM's `CreateNewMapPoints`):
//! unmatched keypoints are paired across keyframes (by projection where the keypoint has depth,
//! along the epipolar line otherwise), then placed by linear triangulation when the rays'
//! parallax beats what depth gives, else from the better depth, and kept only if they reproject
//! within the chi-square bounds in both keyframes at consistent scales.
//!
//! ORB-SLAM pairs keypoints through its bag-of-words vocabulary; here depth-backed keypoints
//! are searched in a window around their predicted position and the others against every free
//! keypoint with the epipolar test first (cheap) and the descriptor second.

use gy_geom::{Se3, Vec3};
use gy_orb::hamming;
use gy_orb::matcher::{rotation_consistent, TH_LOW};
use nalgebra::{Matrix4, Vector3};

use crate::map::{KeyFrame, KeyFrameId, Map, MapPointId};
use crate::rig::Rig;

/// Neighbours triangulated against (ORB-SLAM: 10 for stereo and RGB-D).
const NEIGHBOURS: usize = 10;
/// Search radius, at level 0, around a depth-backed keypoint's predicted position.
const WINDOW: f64 = 10.0;

/// Linear (DLT) triangulation of a point seen at normalised image coordinates `x1` in camera 1
/// and `x2` in camera 2 (world-to-camera poses).
pub fn triangulate(pose1: &Se3, x1: (f64, f64), pose2: &Se3, x2: (f64, f64)) -> Option<Vec3> {
    let p1 = pose1.to_homogeneous();
    let p2 = pose2.to_homogeneous();
    let mut a = Matrix4::<f64>::zeros();
    a.set_row(0, &(p1.row(2) * x1.0 - p1.row(0)));
    a.set_row(1, &(p1.row(2) * x1.1 - p1.row(1)));
    a.set_row(2, &(p2.row(2) * x2.0 - p2.row(0)));
    a.set_row(3, &(p2.row(2) * x2.1 - p2.row(1)));
    let svd = a.svd(false, true);
    let v = svd.v_t?;
    // The right singular vector of the smallest singular value.
    let (k, _) = svd
        .singular_values
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let h = v.row(k);
    (h[3].abs() > 1e-12).then(|| Vec3::new(h[0] / h[3], h[1] / h[3], h[2] / h[3]))
}

fn normalised(rig: &Rig, (u, v): (f32, f32)) -> (f64, f64) {
    let c = &rig.camera;
    ((u as f64 - c.cx) / c.fx, (v as f64 - c.cy) / c.fy)
}

/// Whether the point reprojects into keypoint `i` of `kf` within the chi-square bound.
fn reprojects(kf: &KeyFrame, i: usize, x: &Vec3, rig: &Rig) -> bool {
    let pc = kf.pose.transform_point(&(*x).into()).coords;
    let Some((u, v)) = rig.project(&pc) else { return false };
    kf.fits(i, (u, v, u - rig.bf / pc.z), rig)
}

/// Pairs of free keypoints `(i in kf1, j in kf2)`.
fn pair_keypoints(kf1: &KeyFrame, kf2: &KeyFrame, rig: &Rig) -> Vec<(usize, usize)> {
    let free = |kf: &KeyFrame, i: usize| kf.points[i].is_none() && !kf.moved[i];
    let free1: Vec<usize> = (0..kf1.points.len()).filter(|&i| free(kf1, i)).collect();
    let free2: Vec<bool> = (0..kf2.points.len()).map(|j| free(kf2, j)).collect();
    let free2_list: Vec<usize> = (0..kf2.points.len()).filter(|&j| free2[j]).collect();
    // Epipolar geometry: x2^T E x1 = 0 with E = [t]x R for T21 = T2w * T1w^-1.
    let t21 = kf2.pose * kf1.pose.inverse();
    let r = t21.rotation.to_rotation_matrix().into_inner();
    let t = t21.translation.vector;
    let tx = nalgebra::Matrix3::new(0.0, -t.z, t.y, t.z, 0.0, -t.x, -t.y, t.x, 0.0);
    let essential = tx * r;
    let c = &rig.camera;
    let mut best_for: Vec<Option<(usize, u32)>> = vec![None; kf2.points.len()];
    let mut pairs: Vec<(usize, usize, u32)> = Vec::new();
    for i in free1 {
        let d1 = &kf1.descriptors[i];
        let level1 = kf1.keypoints[i].level as usize;
        let candidates: Vec<usize> = if kf1.depth[i] > 0.0 {
            let (u, v) = kf1.positions[i];
            let pc1 = rig
                .camera
                .unproject_undistorted(u as f64, v as f64, kf1.depth[i] as f64);
            let pc2 = t21.transform_point(&pc1.into()).coords;
            let Some((u2, v2)) = rig.project(&pc2) else { continue };
            let radius = WINDOW * rig.scale_factors[level1];
            kf2.grid
                .in_area(&kf2.positions, u2 as f32, v2 as f32, radius as f32, |j| free2[j])
        } else {
            let (x1, y1) = normalised(rig, kf1.positions[i]);
            let line = essential * Vector3::new(x1, y1, 1.0);
            // The line in pixels: a u + b v + c = 0.
            let (a, b) = (line.x / c.fx, line.y / c.fy);
            let cc = line.z - line.x * c.cx / c.fx - line.y * c.cy / c.fy;
            let norm2 = a * a + b * b;
            free2_list
                .iter()
                .copied()
                .filter(|&j| {
                    let (u, v) = kf2.positions[j];
                    let d = a * u as f64 + b * v as f64 + cc;
                    d * d / norm2 < 3.84 * rig.level_sigma2[kf2.keypoints[j].level as usize]
                })
                .collect()
        };
        let mut best = (usize::MAX, u32::MAX);
        for j in candidates {
            let d = hamming(d1, &kf2.descriptors[j]);
            if d < best.1 {
                best = (j, d);
            }
        }
        if best.0 == usize::MAX || best.1 > TH_LOW {
            continue;
        }
        let j = best.0;
        match best_for[j] {
            Some((_, d)) if d <= best.1 => {}
            _ => {
                best_for[j] = Some((i, best.1));
                pairs.push((i, j, best.1));
            }
        }
    }
    // Each keypoint of kf2 keeps its best partner only; then the rotation histogram.
    pairs.retain(|&(i, j, _)| best_for[j].is_some_and(|(bi, _)| bi == i));
    let angles: Vec<f32> = pairs
        .iter()
        .map(|&(i, j, _)| kf1.keypoints[i].angle - kf2.keypoints[j].angle)
        .collect();
    let keep = rotation_consistent(&angles, 30);
    pairs
        .into_iter()
        .zip(keep)
        .filter_map(|((i, j, _), k)| k.then_some((i, j)))
        .collect()
}

/// Where to put the point of a pair, or `None` when neither parallax nor depth suffices.
fn place(kf1: &KeyFrame, i: usize, kf2: &KeyFrame, j: usize, rig: &Rig) -> Option<Vec3> {
    let ray = |kf: &KeyFrame, k: usize| {
        let (x, y) = normalised(rig, kf.positions[k]);
        let r = kf.pose.rotation.inverse() * Vector3::new(x, y, 1.0);
        r / r.norm()
    };
    let cos_rays = ray(kf1, i).dot(&ray(kf2, j));
    let baseline = rig.baseline();
    let stereo_cos =
        |kf: &KeyFrame, k: usize| (kf.depth[k] > 0.0).then(|| (2.0 * (baseline / 2.0).atan2(kf.depth[k] as f64)).cos());
    let (s1, s2) = (stereo_cos(kf1, i), stereo_cos(kf2, j));
    let cos_stereo = s1.unwrap_or(2.0).min(s2.unwrap_or(2.0)).min(1.0);
    let x = if cos_rays > 0.0 && cos_rays < cos_stereo && (s1.is_some() || s2.is_some() || cos_rays < 0.9998) {
        triangulate(
            &kf1.pose,
            normalised(rig, kf1.positions[i]),
            &kf2.pose,
            normalised(rig, kf2.positions[j]),
        )?
    } else {
        let from = |kf: &KeyFrame, k: usize| {
            let (u, v) = kf.positions[k];
            let pc = rig.camera.unproject_undistorted(u as f64, v as f64, kf.depth[k] as f64);
            kf.pose.inverse_transform_point(&pc.into()).coords
        };
        match (s1, s2) {
            (Some(a), Some(b)) if a <= b => from(kf1, i),
            (Some(_), None) => from(kf1, i),
            (_, Some(_)) => from(kf2, j),
            _ => return None,
        }
    };
    let z1 = kf1.pose.transform_point(&x.into()).z;
    let z2 = kf2.pose.transform_point(&x.into()).z;
    if z1 <= 0.0 || z2 <= 0.0 || !reprojects(kf1, i, &x, rig) || !reprojects(kf2, j, &x, rig) {
        return None;
    }
    // Scale consistency: the distance ratio must match the pyramid levels' ratio.
    let (d1, d2) = ((x - kf1.camera_centre()).norm(), (x - kf2.camera_centre()).norm());
    if d1 == 0.0 || d2 == 0.0 {
        return None;
    }
    let ratio_dist = d2 / d1;
    let ratio_octave =
        rig.scale_factors[kf1.keypoints[i].level as usize] / rig.scale_factors[kf2.keypoints[j].level as usize];
    let factor = 1.5 * rig.scale_factors.get(1).copied().unwrap_or(1.2);
    if ratio_dist * factor < ratio_octave || ratio_dist > ratio_octave * factor {
        return None;
    }
    Some(x)
}

/// Triangulate new points between `current` and its best covisible neighbours; returns the
/// points created (observed by both keyframes of their pair).
pub fn create_new_points(map: &mut Map, current: KeyFrameId, rig: &Rig) -> Vec<MapPointId> {
    let Some(kf) = map.keyframe(current) else {
        return Vec::new();
    };
    let neighbours: Vec<KeyFrameId> = kf.best_covisible(NEIGHBOURS).collect();
    let baseline = rig.baseline();
    let mut created = Vec::new();
    for n in neighbours {
        let (Some(kf1), Some(kf2)) = (map.keyframe(current), map.keyframe(n)) else {
            continue;
        };
        if (kf1.camera_centre() - kf2.camera_centre()).norm() < baseline {
            continue;
        }
        let placed: Vec<(usize, usize, Vec3)> = pair_keypoints(kf1, kf2, rig)
            .into_iter()
            .filter_map(|(i, j)| place(kf1, i, kf2, j, rig).map(|x| (i, j, x)))
            .collect();
        for (i, j, x) in placed {
            // An earlier neighbour may have taken either keypoint meanwhile.
            let taken = map.keyframe(current).is_none_or(|k| k.points[i].is_some())
                || map.keyframe(n).is_none_or(|k| k.points[j].is_some());
            if taken {
                continue;
            }
            let p = map.add_point(x, current, i, rig);
            map.add_observation(p, n, j);
            map.update_descriptor(p);
            map.update_normal_and_depth(p, rig);
            created.push(p);
        }
    }
    created
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn linear_triangulation_recovers_a_point() {
        let x = Vec3::new(0.3, -0.2, 3.0);
        let pose1 = Se3::identity();
        let pose2 = Se3::from_parts(
            Translation3::new(-0.2, 0.01, 0.05),
            UnitQuaternion::from_euler_angles(0.01, 0.05, 0.0),
        );
        let n = |p: &Se3| {
            let c = p.transform_point(&x.into());
            (c.x / c.z, c.y / c.z)
        };
        let y = triangulate(&pose1, n(&pose1), &pose2, n(&pose2)).unwrap();
        assert!((y - x).norm() < 1e-9, "{y}");
    }
}
