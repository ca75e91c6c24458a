//! Searches that match map points to a frame's keypoints by projection, as ORB-SLAM's
//! `ORBmatcher::SearchByProjection` variants: from the last frame (motion model), from a set of
//! local map points (local map tracking), and by descriptor between a frame and a keyframe.

use gy_geom::{Se3, Vec3};
use gy_orb::matcher::{match_brute_force, rotation_consistent, TH_HIGH, TH_LOW};
use gy_orb::{hamming, Descriptor};

use crate::frame::Frame;
use crate::map::{KeyFrame, Map, MapPointId};
use crate::rig::Rig;

/// Bins of the rotation-consistency histogram (ORB-SLAM's HISTO_LENGTH).
const HISTOGRAM_BINS: usize = 30;

/// Whether a candidate keypoint of `frame` is free (no map point with observers yet).
fn free(frame: &Frame, map: &Map, i: usize) -> bool {
    !map.observed(frame.points[i])
}

/// The best free keypoint for a descriptor among `candidates`, with its distance and the
/// second-best distance at the best's level.
fn best_candidate(
    frame: &Frame,
    map: &Map,
    descriptor: &Descriptor,
    candidates: &[usize],
) -> Option<(usize, u32, u32, u8, u8)> {
    let mut best = (usize::MAX, u32::MAX, 0u8);
    let mut second = (u32::MAX, 0u8);
    for &j in candidates {
        if !free(frame, map, j) {
            continue;
        }
        let d = hamming(descriptor, &frame.descriptors[j]);
        let level = frame.keypoints[j].level;
        if d < best.1 {
            second = (best.1, best.2);
            best = (j, d, level);
        } else if d < second.0 {
            second = (d, level);
        }
    }
    (best.0 != usize::MAX).then_some((best.0, best.1, second.0, best.2, second.1))
}

/// Drop the matches whose orientation change disagrees with the dominant ones.
fn keep_rotation_consistent(frame: &mut Frame, matched: &mut Vec<(usize, f32)>) {
    let keep = rotation_consistent(&matched.iter().map(|m| m.1).collect::<Vec<_>>(), HISTOGRAM_BINS);
    for (m, k) in matched.iter().zip(&keep) {
        if !k {
            frame.points[m.0] = None;
        }
    }
    let mut k = keep.iter();
    matched.retain(|_| *k.next().expect("one flag per match"));
}

/// Project the last frame's matched points into `frame` at `pose` (world-to-camera) and match
/// them in windows of `th x scale` pixels. Returns the number of matches (written to
/// `frame.points`).
pub fn search_from_last_frame(frame: &mut Frame, last: &Frame, pose: &Se3, th: f64, map: &Map, rig: &Rig) -> usize {
    let last_pose = last.pose.expect("the last frame was tracked");
    // The current camera centre in the last camera's frame: moving forward or backward along
    // the optical axis changes the scale at which points are seen.
    let centre = pose.inverse().translation.vector;
    let in_last = last_pose.transform_point(&centre.into()).coords;
    let baseline = rig.baseline();
    let forward = in_last.z > baseline;
    let backward = -in_last.z > baseline;
    let max_level = rig.levels() - 1;
    let mut matched = Vec::new();
    for (i, p) in last.points.iter().enumerate() {
        let Some(p) = *p else { continue };
        if last.outlier[i] {
            continue;
        }
        let Some(mp) = map.point(p) else { continue };
        let pc = pose.transform_point(&mp.position.into()).coords;
        let Some((u, v)) = rig.project(&pc) else { continue };
        if !rig.in_image(u, v) {
            continue;
        }
        let last_level = last.keypoints[i].level as usize;
        let radius = th * rig.scale_factors[last_level];
        let (lo, hi) = if forward {
            (last_level, max_level)
        } else if backward {
            (0, last_level)
        } else {
            (last_level.saturating_sub(1), (last_level + 1).min(max_level))
        };
        let candidates = frame
            .grid
            .in_area(&frame.positions, u as f32, v as f32, radius as f32, |j| {
                let l = frame.keypoints[j].level as usize;
                l >= lo && l <= hi
            });
        let right = u - rig.bf / pc.z;
        let candidates: Vec<usize> = candidates
            .into_iter()
            .filter(|&j| frame.right_u[j] < 0.0 || ((right - frame.right_u[j] as f64).abs() <= radius))
            .collect();
        let Some((j, d, ..)) = best_candidate(frame, map, &mp.descriptor, &candidates) else {
            continue;
        };
        if d <= TH_HIGH {
            frame.points[j] = Some(p);
            matched.push((j, last.keypoints[i].angle - frame.keypoints[j].angle));
        }
    }
    keep_rotation_consistent(frame, &mut matched);
    matched.len()
}

/// A local map point predicted in the frame's view (ORB-SLAM's `isInFrustum` results).
#[derive(Debug, Clone, Copy)]
pub struct Predicted {
    pub point: MapPointId,
    pub u: f64,
    pub v: f64,
    pub right_u: f64,
    pub level: usize,
    pub view_cos: f64,
}

/// Whether `point` should be visible from `pose`, and where: in front of the camera, inside the
/// image, within its scale-invariance distances, seen at less than 60 degrees from its mean
/// viewing direction.
pub fn predict_in_view(point: MapPointId, map: &Map, pose: &Se3, rig: &Rig) -> Option<Predicted> {
    let mp = map.point(point)?;
    let pc = pose.transform_point(&mp.position.into()).coords;
    let (u, v) = rig.project(&pc)?;
    if !rig.in_image(u, v) {
        return None;
    }
    let centre: Vec3 = pose.inverse().translation.vector;
    let offset = mp.position - centre;
    let distance = offset.norm();
    if distance < 0.8 * mp.min_distance || distance > 1.2 * mp.max_distance {
        return None;
    }
    let view_cos = offset.dot(&mp.normal) / distance;
    if view_cos < 0.5 {
        return None;
    }
    Some(Predicted {
        point,
        u,
        v,
        right_u: u - rig.bf / pc.z,
        level: rig.predict_level(mp.max_distance, distance),
        view_cos,
    })
}

/// Match predicted local map points to free keypoints: window `th x (2.5 or 4) x scale` by
/// viewing angle, levels `[level - 1, level]`, best under TH_HIGH and below 0.8 x the second
/// best at the same level.
pub fn search_local_points(frame: &mut Frame, predicted: &[Predicted], th: f64, map: &Map, rig: &Rig) -> usize {
    let mut count = 0;
    for p in predicted {
        let Some(mp) = map.point(p.point) else { continue };
        let radius = th * if p.view_cos > 0.998 { 2.5 } else { 4.0 } * rig.scale_factors[p.level];
        let (lo, hi) = (p.level.saturating_sub(1), p.level);
        let candidates = frame
            .grid
            .in_area(&frame.positions, p.u as f32, p.v as f32, radius as f32, |j| {
                let l = frame.keypoints[j].level as usize;
                l >= lo && l <= hi
            });
        let candidates: Vec<usize> = candidates
            .into_iter()
            .filter(|&j| frame.right_u[j] < 0.0 || (p.right_u - frame.right_u[j] as f64).abs() <= radius)
            .collect();
        let Some((j, d, second, level, second_level)) = best_candidate(frame, map, &mp.descriptor, &candidates) else {
            continue;
        };
        if d > TH_HIGH {
            continue;
        }
        if level == second_level && second != u32::MAX && d as f64 > 0.8 * second as f64 {
            continue;
        }
        frame.points[j] = Some(p.point);
        count += 1;
    }
    count
}

/// Match a frame against a keyframe's map points by descriptor alone (no pose needed): nearest
/// neighbour under TH_LOW, ratio 0.7, rotation-consistent. ORB-SLAM does this through its
/// bag-of-words vocabulary; brute force over the keyframe's matched descriptors runs only when
/// the motion model fails (not timed separately yet).
pub fn search_keyframe(frame: &mut Frame, keyframe: &KeyFrame, map: &Map) -> usize {
    let with_points: Vec<(usize, MapPointId)> = keyframe
        .points
        .iter()
        .enumerate()
        .filter_map(|(i, p)| p.filter(|&p| map.point(p).is_some()).map(|p| (i, p)))
        .collect();
    let train: Vec<Descriptor> = with_points.iter().map(|&(i, _)| keyframe.descriptors[i]).collect();
    let matches = match_brute_force(&frame.descriptors, &train, 0.7, false, TH_LOW);
    let mut matched = Vec::new();
    let mut taken = std::collections::HashSet::new();
    for m in matches {
        let (ki, p) = with_points[m.train];
        if !taken.insert(p) {
            continue;
        }
        frame.points[m.query] = Some(p);
        matched.push((m.query, keyframe.keypoints[ki].angle - frame.keypoints[m.query].angle));
    }
    keep_rotation_consistent(frame, &mut matched);
    matched.len()
}
