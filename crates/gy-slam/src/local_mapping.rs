//! Local mapping (ORB-SLAM's `LocalMapping`), run after each new keyframe: fold the keyframe's
//! observations into its points, update the covisibility graph, cull recently created points
//! that tracking rarely finds, and cull keyframes whose points are 90% seen elsewhere.
//!
//! Not here yet: triangulation of new points between neighbours, fusion of duplicates, and
//! local bundle adjustment. With RGB-D every keyframe already creates its close points from
//! depth, which is what tracking runs on meanwhile.

use crate::map::{KeyFrameId, Map, MapPointId};
use crate::rig::Rig;

/// Observations a recent point needs by its creator's second successor (ORB-SLAM: 3 for
/// stereo and RGB-D).
const MIN_OBSERVATIONS: usize = 3;
/// A keyframe is redundant when this share of its close points is seen by at least three other
/// keyframes at the same or a finer scale.
const REDUNDANCY: f64 = 0.9;

#[derive(Debug, Clone, Default)]
pub struct LocalMapping {
    /// Points created by recent keyframes, still on probation.
    recent: Vec<MapPointId>,
    pub culled_points: usize,
    pub culled_keyframes: usize,
}

impl LocalMapping {
    pub fn process(&mut self, map: &mut Map, keyframe: KeyFrameId, rig: &Rig) {
        let Some(kf) = map.keyframe(keyframe) else { return };
        let points: Vec<(usize, MapPointId)> = kf
            .points
            .iter()
            .enumerate()
            .filter_map(|(i, p)| p.map(|p| (i, p)))
            .collect();
        for (_, p) in &points {
            let created_here = map.point(*p).is_some_and(|mp| mp.first_keyframe == keyframe);
            if created_here {
                self.recent.push(*p);
            } else {
                map.update_normal_and_depth(*p, rig);
                map.update_descriptor(*p);
            }
        }
        map.update_covisibility(keyframe);
        self.cull_points(map, keyframe);
        self.cull_keyframes(map, keyframe, rig);
    }

    /// ORB-SLAM's `MapPointCulling`: a recent point goes if tracking found it in under a quarter
    /// of the frames that should have seen it, or if two keyframes later it has fewer than three
    /// observers; after three keyframes it is no longer on probation.
    fn cull_points(&mut self, map: &mut Map, current: KeyFrameId) {
        let mut kept = Vec::with_capacity(self.recent.len());
        for &p in &self.recent {
            let Some(mp) = map.point(p) else { continue };
            let age = current.0.saturating_sub(mp.first_keyframe.0);
            if mp.found_ratio() < 0.25 || (age >= 2 && mp.observations.len() < MIN_OBSERVATIONS) {
                map.erase_point(p);
                self.culled_points += 1;
            } else if age < 3 {
                kept.push(p);
            }
        }
        self.recent = kept;
    }

    /// ORB-SLAM's `KeyFrameCulling` for RGB-D: among the current keyframe's covisible
    /// keyframes (never the map's first), erase those whose close points are 90% redundant.
    fn cull_keyframes(&mut self, map: &mut Map, current: KeyFrameId, rig: &Rig) {
        let Some(kf) = map.keyframe(current) else { return };
        let neighbours: Vec<KeyFrameId> = kf.covisibility.iter().map(|&(k, _)| k).collect();
        for k in neighbours {
            if k.0 == 0 || k == current {
                continue;
            }
            let Some(kf) = map.keyframe(k) else { continue };
            let (mut close, mut redundant) = (0usize, 0usize);
            for (i, p) in kf.points.iter().enumerate() {
                let Some(mp) = p.and_then(|p| map.point(p)) else {
                    continue;
                };
                let d = kf.depth[i] as f64;
                if d <= 0.0 || d > rig.th_depth {
                    continue;
                }
                close += 1;
                if mp.observations.len() <= MIN_OBSERVATIONS {
                    continue;
                }
                let level = kf.keypoints[i].level;
                let finer_elsewhere = mp
                    .observations
                    .iter()
                    .filter(|&&(o, j)| o != k && map.keyframe(o).is_some_and(|ok| ok.keypoints[j].level <= level + 1))
                    .count();
                if finer_elsewhere >= MIN_OBSERVATIONS {
                    redundant += 1;
                }
            }
            if close > 0 && redundant as f64 > REDUNDANCY * close as f64 {
                map.erase_keyframe(k, rig);
                self.culled_keyframes += 1;
            }
        }
    }
}
