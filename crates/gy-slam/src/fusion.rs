//! Duplicate map points merged across neighbouring keyframes (ORB-SLAM's `SearchInNeighbors`
//! and `ORBmatcher::Fuse`): a keyframe's points are projected into its neighbours (and theirs
//! into it); where a point lands on a keypoint with a matching descriptor that reprojects
//! within the chi-square bound, it gains that observation, or, if the keypoint already has a
//! point, the one with fewer observations is replaced by the other.

use std::collections::HashSet;

use gy_orb::hamming;
use gy_orb::matcher::TH_LOW;

use crate::map::{KeyFrameId, Map, MapPointId};
use crate::rig::Rig;

/// Window factor of the fusion search (ORB-SLAM: 3).
const WINDOW: f64 = 3.0;

/// Fuse `points` into keyframe `target`; returns how many were fused or added.
pub fn fuse(map: &mut Map, target: KeyFrameId, points: &[MapPointId], rig: &Rig) -> usize {
    let mut fused = 0;
    for &p in points {
        let Some(kf) = map.keyframe(target) else { return fused };
        let Some(mp) = map.point(p) else { continue };
        if mp.observations.iter().any(|&(k, _)| k == target) {
            continue;
        }
        let pc = kf.pose.transform_point(&mp.position.into()).coords;
        let Some((u, v)) = rig.project(&pc) else { continue };
        if !rig.in_image(u, v) {
            continue;
        }
        let offset = mp.position - kf.camera_centre();
        let distance = offset.norm();
        if distance < 0.8 * mp.min_distance || distance > 1.2 * mp.max_distance {
            continue;
        }
        if offset.dot(&mp.normal) < 0.5 * distance {
            continue;
        }
        let level = rig.predict_level(mp.max_distance, distance);
        let radius = WINDOW * rig.scale_factors[level];
        let ur = u - rig.bf / pc.z;
        let candidates = kf.grid.in_area(&kf.positions, u as f32, v as f32, radius as f32, |j| {
            let l = kf.keypoints[j].level as usize;
            l + 1 >= level && l <= level && !kf.moved[j]
        });
        let mut best = (usize::MAX, u32::MAX);
        for j in candidates {
            if !kf.fits(j, (u, v, ur), rig) {
                continue;
            }
            let d = hamming(&mp.descriptor, &kf.descriptors[j]);
            if d < best.1 {
                best = (j, d);
            }
        }
        if best.0 == usize::MAX || best.1 > TH_LOW {
            continue;
        }
        let j = best.0;
        match kf.points[j] {
            Some(existing) if existing != p && map.point(existing).is_some() => {
                let (a, b) = (
                    map.point(existing).map_or(0, |m| m.observations.len()),
                    mp.observations.len(),
                );
                if a > b {
                    map.replace_point(p, existing);
                } else {
                    map.replace_point(existing, p);
                }
            }
            _ => map.add_observation(p, target, j),
        }
        fused += 1;
    }
    fused
}

/// ORB-SLAM's `SearchInNeighbors` for a new keyframe: fuse its points into its neighbours (10
/// best covisible, and 5 of each of theirs), theirs into it, then refresh descriptors, normals
/// and the covisibility.
pub fn search_in_neighbours(map: &mut Map, current: KeyFrameId, rig: &Rig) -> usize {
    let Some(kf) = map.keyframe(current) else { return 0 };
    let mut targets: Vec<KeyFrameId> = Vec::new();
    let mut seen: HashSet<KeyFrameId> = HashSet::from([current]);
    for n in kf.best_covisible(10).collect::<Vec<_>>() {
        if seen.insert(n) {
            targets.push(n);
        }
        if let Some(nk) = map.keyframe(n) {
            for m in nk.best_covisible(5).collect::<Vec<_>>() {
                if seen.insert(m) {
                    targets.push(m);
                }
            }
        }
    }
    let mut fused = 0;
    let own: Vec<MapPointId> = kf.points.iter().flatten().copied().collect();
    for &t in &targets {
        let live: Vec<MapPointId> = own.iter().copied().filter(|&p| map.point(p).is_some()).collect();
        fused += fuse(map, t, &live, rig);
    }
    let mut theirs: Vec<MapPointId> = Vec::new();
    let mut have: HashSet<MapPointId> = HashSet::new();
    for &t in &targets {
        if let Some(tk) = map.keyframe(t) {
            theirs.extend(
                tk.points
                    .iter()
                    .flatten()
                    .filter(|&&p| map.point(p).is_some() && have.insert(p)),
            );
        }
    }
    fused += fuse(map, current, &theirs, rig);
    if let Some(kf) = map.keyframe(current) {
        let now: Vec<MapPointId> = kf.points.iter().flatten().copied().collect();
        for p in now {
            map.update_descriptor(p);
            map.update_normal_and_depth(p, rig);
        }
    }
    map.update_covisibility(current);
    fused
}
