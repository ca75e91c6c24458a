//! The map: keyframes and map points stored by id (no reference cycles: a keyframe names its
//! points by id and a point names its observers by id), the covisibility graph (keyframes
//! weighted by the map points they share) and the spanning tree of keyframes.

use std::collections::HashMap;

use gy_geom::{Se3, Vec3};
use gy_orb::{hamming, Descriptor, FeatureGrid, KeyPoint};

use crate::frame::Frame;
use crate::optimize::chi2_threshold;
use crate::rig::Rig;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct KeyFrameId(pub u32);

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct MapPointId(pub u32);

/// Covisibility edges need at least this many shared points (ORB-SLAM's threshold).
const COVISIBILITY_MIN_SHARED: usize = 15;

#[derive(Debug, Clone)]
pub struct MapPoint {
    pub position: Vec3,
    /// The observation descriptor with the least median distance to the others.
    pub descriptor: Descriptor,
    /// Mean viewing direction (unit) from the observing keyframes.
    pub normal: Vec3,
    /// The point is seen at scales for distances in [min_distance, max_distance].
    pub min_distance: f64,
    pub max_distance: f64,
    /// Observing keyframes and the keypoint index in each.
    pub observations: Vec<(KeyFrameId, usize)>,
    pub reference: KeyFrameId,
    /// The keyframe that created it (recent points are culled if rarely found).
    pub first_keyframe: KeyFrameId,
    /// Frames in whose view it was predicted, and frames that matched it.
    pub visible: u32,
    pub found: u32,
}

impl MapPoint {
    pub fn found_ratio(&self) -> f64 {
        self.found as f64 / self.visible.max(1) as f64
    }
}

#[derive(Debug, Clone)]
pub struct KeyFrame {
    pub id: KeyFrameId,
    pub frame_id: u64,
    pub timestamp: f64,
    /// World-to-camera.
    pub pose: Se3,
    pub keypoints: Vec<KeyPoint>,
    pub positions: Vec<(f32, f32)>,
    pub descriptors: Vec<Descriptor>,
    pub depth: Vec<f32>,
    pub right_u: Vec<f32>,
    pub grid: FeatureGrid,
    pub points: Vec<Option<MapPointId>>,
    /// Covisible keyframes by shared points, most shared first.
    pub covisibility: Vec<(KeyFrameId, usize)>,
    pub parent: Option<KeyFrameId>,
    /// The dynamic-object boxes of this keyframe (for the dense mapping thread), `x0 y0 x1 y1`.
    pub boxes: Vec<[f32; 4]>,
    /// Keypoints on moving objects by the motion check: never matched to or made map points.
    pub moved: Vec<bool>,
}

impl KeyFrame {
    pub fn from_frame(id: KeyFrameId, frame: &Frame, pose: Se3) -> KeyFrame {
        KeyFrame {
            id,
            frame_id: frame.id,
            timestamp: frame.timestamp,
            pose,
            keypoints: frame.keypoints.clone(),
            positions: frame.positions.clone(),
            descriptors: frame.descriptors.clone(),
            depth: frame.depth.clone(),
            right_u: frame.right_u.clone(),
            grid: frame.grid.clone(),
            points: vec![None; frame.len()],
            covisibility: Vec::new(),
            parent: None,
            boxes: frame.boxes.clone(),
            moved: frame.moved.clone(),
        }
    }

    /// Whether a predicted `(u, v, u_right)` fits keypoint `i` within the chi-square bound
    /// (the right coordinate counts where the keypoint has depth).
    pub fn fits(&self, i: usize, (u, v, ur): (f64, f64, f64), rig: &Rig) -> bool {
        let (ku, kv) = self.positions[i];
        let sigma2 = rig.level_sigma2[self.keypoints[i].level as usize];
        let mut e2 = (u - ku as f64).powi(2) + (v - kv as f64).powi(2);
        let stereo = self.right_u[i] >= 0.0;
        if stereo {
            e2 += (ur - self.right_u[i] as f64).powi(2);
        }
        e2 <= chi2_threshold(stereo) * sigma2
    }

    pub fn camera_centre(&self) -> Vec3 {
        self.pose.inverse().translation.vector
    }

    /// The `n` most covisible keyframes.
    pub fn best_covisible(&self, n: usize) -> impl Iterator<Item = KeyFrameId> + '_ {
        self.covisibility.iter().take(n).map(|&(k, _)| k)
    }

    /// How many of its points have at least `min_observations` (weighted as ORB-SLAM's
    /// `TrackedMapPoints`: depth-backed observations count twice).
    pub fn tracked_points(&self, map: &Map, min_observations: usize) -> usize {
        self.points
            .iter()
            .flatten()
            .filter(|&&p| map.weighted_observations(p) >= min_observations)
            .count()
    }
}

#[derive(Debug, Clone, Default)]
pub struct Map {
    /// Which map of the run this is (0, 1, ... as tracking starts new ones).
    pub epoch: usize,
    keyframes: Vec<Option<KeyFrame>>,
    points: Vec<Option<MapPoint>>,
    live_keyframes: usize,
    live_points: usize,
    /// Each erased keyframe's `(parent, T_keyframe_parent)` at erasure, ORB-SLAM's `mTcp` of a
    /// bad keyframe: frames tracked against a keyframe that keyframe culling later removed
    /// still follow their parent's later corrections (`SaveTrajectoryTUM` walks up the same
    /// links), instead of keeping the pose they were tracked with.
    erased_links: HashMap<KeyFrameId, (KeyFrameId, Se3)>,
}

impl Map {
    /// An empty map, the run's `epoch`-th.
    pub fn new(epoch: usize) -> Map {
        Map {
            epoch,
            ..Map::default()
        }
    }

    pub fn keyframe(&self, id: KeyFrameId) -> Option<&KeyFrame> {
        self.keyframes.get(id.0 as usize).and_then(Option::as_ref)
    }

    /// The current world-to-camera pose of keyframe `id`; for an erased keyframe, its pose
    /// relative to its parent at erasure composed with the parent's current pose (up the
    /// links until a live keyframe). `None` for an id never added or erased without a parent.
    pub fn keyframe_pose(&self, id: KeyFrameId) -> Option<Se3> {
        let mut relative = Se3::identity();
        let mut k = id;
        // Each link points to a keyframe erased later or still live, so the walk ends; the
        // bound only guards against a corrupted map.
        for _ in 0..=self.erased_links.len() {
            if let Some(kf) = self.keyframe(k) {
                return Some(relative * kf.pose);
            }
            let &(parent, t_kp) = self.erased_links.get(&k)?;
            relative *= t_kp;
            k = parent;
        }
        None
    }

    pub fn keyframe_mut(&mut self, id: KeyFrameId) -> Option<&mut KeyFrame> {
        self.keyframes.get_mut(id.0 as usize).and_then(Option::as_mut)
    }

    pub fn point(&self, id: MapPointId) -> Option<&MapPoint> {
        self.points.get(id.0 as usize).and_then(Option::as_ref)
    }

    /// Whether a keypoint's match `point` is a map point that keyframes observe: what tracking
    /// counts as an inlier, and what makes a keypoint no longer free for the searches.
    pub fn observed(&self, point: Option<MapPointId>) -> bool {
        point
            .and_then(|p| self.point(p))
            .is_some_and(|mp| !mp.observations.is_empty())
    }

    pub fn point_mut(&mut self, id: MapPointId) -> Option<&mut MapPoint> {
        self.points.get_mut(id.0 as usize).and_then(Option::as_mut)
    }

    pub fn keyframe_count(&self) -> usize {
        self.live_keyframes
    }

    pub fn point_count(&self) -> usize {
        self.live_points
    }

    /// Points this map ever made (by keyframes and by triangulation), the culled and fused
    /// ones included: ids are never reused.
    pub fn points_created(&self) -> usize {
        self.points.len()
    }

    pub fn keyframes(&self) -> impl Iterator<Item = &KeyFrame> {
        self.keyframes.iter().flatten()
    }

    pub fn points(&self) -> impl Iterator<Item = (MapPointId, &MapPoint)> {
        self.points
            .iter()
            .enumerate()
            .filter_map(|(i, p)| p.as_ref().map(|p| (MapPointId(i as u32), p)))
    }

    /// The id the next keyframe will get.
    pub fn next_keyframe_id(&self) -> KeyFrameId {
        KeyFrameId(self.keyframes.len() as u32)
    }

    pub fn add_keyframe(&mut self, keyframe: KeyFrame) -> KeyFrameId {
        let id = self.next_keyframe_id();
        assert_eq!(keyframe.id, id, "keyframes are added in id order");
        self.keyframes.push(Some(keyframe));
        self.live_keyframes += 1;
        id
    }

    /// A new point observed by keypoint `index` of `keyframe` (its descriptor, normal and
    /// distances are computed from that observation).
    pub fn add_point(&mut self, position: Vec3, keyframe: KeyFrameId, index: usize, rig: &Rig) -> MapPointId {
        let id = MapPointId(self.points.len() as u32);
        let kf = self.keyframes[keyframe.0 as usize].as_mut().expect("a live keyframe");
        kf.points[index] = Some(id);
        let descriptor = kf.descriptors[index];
        self.points.push(Some(MapPoint {
            position,
            descriptor,
            normal: Vec3::z(),
            min_distance: 0.0,
            max_distance: 0.0,
            observations: vec![(keyframe, index)],
            reference: keyframe,
            first_keyframe: keyframe,
            visible: 1,
            found: 1,
        }));
        self.live_points += 1;
        self.update_normal_and_depth(id, rig);
        id
    }

    /// ORB-SLAM's `Observations()`: a depth-backed (stereo) observation counts twice.
    pub fn weighted_observations(&self, point: MapPointId) -> usize {
        self.point(point).map_or(0, |mp| {
            mp.observations
                .iter()
                .map(|&(k, i)| match self.keyframe(k) {
                    Some(kf) if kf.right_u[i] >= 0.0 => 2,
                    Some(_) => 1,
                    None => 0,
                })
                .sum()
        })
    }

    /// Record that keypoint `index` of `keyframe` observes `point`.
    pub fn add_observation(&mut self, point: MapPointId, keyframe: KeyFrameId, index: usize) {
        let Some(kf) = self.keyframes.get_mut(keyframe.0 as usize).and_then(Option::as_mut) else {
            return;
        };
        let Some(mp) = self.points.get_mut(point.0 as usize).and_then(Option::as_mut) else {
            return;
        };
        if mp.observations.iter().any(|&(k, _)| k == keyframe) {
            return;
        }
        kf.points[index] = Some(point);
        mp.observations.push((keyframe, index));
    }

    /// Remove one observation (a wrong match); a point left with no observer goes too.
    pub fn erase_observation(&mut self, point: MapPointId, keyframe: KeyFrameId) {
        let Some(mp) = self.point_mut(point) else { return };
        let Some(at) = mp.observations.iter().position(|&(k, _)| k == keyframe) else {
            return;
        };
        let (_, index) = mp.observations.remove(at);
        let empty = mp.observations.is_empty();
        if mp.reference == keyframe {
            if let Some(&(k, _)) = mp.observations.first() {
                mp.reference = k;
            }
        }
        if let Some(kf) = self.keyframe_mut(keyframe) {
            if kf.points[index] == Some(point) {
                kf.points[index] = None;
            }
        }
        if empty {
            self.erase_point(point);
        }
    }

    /// Merge `old` into `keep`: every observation of `old` by a keyframe that does not see
    /// `keep` yet moves to `keep`; then `old` is erased.
    pub fn replace_point(&mut self, old: MapPointId, keep: MapPointId) {
        if old == keep || self.point(keep).is_none() {
            return;
        }
        let Some(observations) = self.point(old).map(|m| m.observations.clone()) else {
            return;
        };
        let (visible, found) = self.point(old).map_or((0, 0), |m| (m.visible, m.found));
        for (k, i) in observations {
            let sees_keep = self
                .point(keep)
                .is_some_and(|m| m.observations.iter().any(|&(o, _)| o == k));
            if let Some(kf) = self.keyframe_mut(k) {
                kf.points[i] = None;
            }
            if !sees_keep {
                self.add_observation(keep, k, i);
            }
        }
        if let Some(m) = self.point_mut(keep) {
            m.visible += visible;
            m.found += found;
        }
        self.erase_point(old);
    }

    /// Remove a point and every keyframe's reference to it.
    pub fn erase_point(&mut self, point: MapPointId) {
        let Some(mp) = self.points.get_mut(point.0 as usize).and_then(Option::take) else {
            return;
        };
        self.live_points -= 1;
        for (k, i) in mp.observations {
            if let Some(kf) = self.keyframes.get_mut(k.0 as usize).and_then(Option::as_mut) {
                if kf.points[i] == Some(point) {
                    kf.points[i] = None;
                }
            }
        }
    }

    /// Remove a keyframe: its observations leave the points (points left with no observer go
    /// too), its children are re-parented to its parent, and the covisibility is rebuilt for
    /// its neighbours.
    pub fn erase_keyframe(&mut self, id: KeyFrameId, rig: &Rig) {
        let Some(kf) = self.keyframes.get_mut(id.0 as usize).and_then(Option::take) else {
            return;
        };
        self.live_keyframes -= 1;
        if let Some((parent, parent_pose)) = kf.parent.and_then(|p| Some((p, self.keyframe_pose(p)?))) {
            self.erased_links.insert(id, (parent, kf.pose * parent_pose.inverse()));
        }
        for (i, p) in kf.points.iter().enumerate() {
            let Some(p) = *p else { continue };
            let empty = match self.point_mut(p) {
                Some(mp) => {
                    mp.observations.retain(|&(k, j)| !(k == id && j == i));
                    if mp.reference == id {
                        if let Some(&(k, _)) = mp.observations.first() {
                            mp.reference = k;
                        }
                    }
                    mp.observations.is_empty()
                }
                None => false,
            };
            if empty {
                self.erase_point(p);
            } else {
                self.update_normal_and_depth(p, rig);
            }
        }
        for other in self.keyframes.iter_mut().flatten() {
            if other.parent == Some(id) {
                other.parent = kf.parent;
            }
        }
        for (neighbour, _) in kf.covisibility {
            self.update_covisibility(neighbour);
        }
    }

    /// Mean viewing direction and the scale-invariance distance range, from the observations
    /// (ORB-SLAM's `UpdateNormalAndDepth`).
    pub fn update_normal_and_depth(&mut self, point: MapPointId, rig: &Rig) {
        let Some(mp) = self.point(point) else { return };
        let mut normal = Vec3::zeros();
        for &(k, _) in &mp.observations {
            if let Some(kf) = self.keyframe(k) {
                let d = mp.position - kf.camera_centre();
                normal += d / d.norm().max(1e-12);
            }
        }
        let Some(reference) = self.keyframe(mp.reference) else {
            return;
        };
        let Some(&(_, index)) = mp.observations.iter().find(|&&(k, _)| k == mp.reference) else {
            return;
        };
        let distance = (mp.position - reference.camera_centre()).norm();
        let level = reference.keypoints[index].level as usize;
        let max_distance = distance * rig.scale_factors[level];
        let min_distance = max_distance / rig.scale_factors[rig.levels() - 1];
        let mp = self.point_mut(point).expect("checked above");
        mp.normal = normal / normal.norm().max(1e-12);
        mp.max_distance = max_distance;
        mp.min_distance = min_distance;
    }

    /// Pick the observation descriptor with the least median distance to the others.
    pub fn update_descriptor(&mut self, point: MapPointId) {
        let Some(mp) = self.point(point) else { return };
        let descriptors: Vec<Descriptor> = mp
            .observations
            .iter()
            .filter_map(|&(k, i)| self.keyframe(k).map(|kf| kf.descriptors[i]))
            .collect();
        if descriptors.len() < 2 {
            return;
        }
        let mut best = (u32::MAX, 0);
        for (i, a) in descriptors.iter().enumerate() {
            let mut d: Vec<u32> = descriptors.iter().map(|b| hamming(a, b)).collect();
            d.sort_unstable();
            let median = d[(d.len() - 1) / 2];
            if median < best.0 {
                best = (median, i);
            }
        }
        self.point_mut(point).expect("checked above").descriptor = descriptors[best.1];
    }

    /// Rebuild the covisibility edges of `keyframe` (both directions), and give it a parent in
    /// the spanning tree (its most covisible keyframe) if it has none.
    pub fn update_covisibility(&mut self, keyframe: KeyFrameId) {
        let Some(kf) = self.keyframe(keyframe) else { return };
        let mut counts: HashMap<KeyFrameId, usize> = HashMap::new();
        for p in kf.points.iter().flatten() {
            if let Some(mp) = self.point(*p) {
                for &(k, _) in &mp.observations {
                    if k != keyframe {
                        *counts.entry(k).or_default() += 1;
                    }
                }
            }
        }
        let mut edges: Vec<(KeyFrameId, usize)> = counts.into_iter().collect();
        // Most shared first; ties by id so that runs are reproducible.
        edges.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        let strongest = edges.first().copied();
        let mut kept: Vec<(KeyFrameId, usize)> = edges
            .iter()
            .copied()
            .filter(|&(_, n)| n >= COVISIBILITY_MIN_SHARED)
            .collect();
        if kept.is_empty() {
            // ORB-SLAM keeps the strongest edge even below the threshold.
            kept.extend(strongest);
        }
        for &(other, n) in &edges {
            if let Some(o) = self.keyframe_mut(other) {
                o.covisibility.retain(|&(k, _)| k != keyframe);
                if n >= COVISIBILITY_MIN_SHARED || Some((other, n)) == strongest {
                    o.covisibility.push((keyframe, n));
                    o.covisibility.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
                }
            }
        }
        let kf = self.keyframe_mut(keyframe).expect("checked above");
        kf.covisibility = kept;
        if kf.parent.is_none() && keyframe.0 > 0 {
            kf.parent = strongest.map(|(k, _)| k);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{test_keypoint, DepthView};
    use gy_orb::Features;
    use nalgebra::{Translation3, UnitQuaternion};

    /// Keyframe `id` at `pose` with one keypoint and no map points.
    fn keyframe(id: KeyFrameId, pose: Se3, rig: &Rig) -> KeyFrame {
        let (w, h) = (rig.camera.width as usize, rig.camera.height as usize);
        let metres = vec![0.0f32; w * h];
        let view = DepthView {
            width: w,
            height: h,
            metres: &metres,
        };
        let features = Features {
            keypoints: vec![test_keypoint(100.0, 100.0)],
            descriptors: vec![[0u8; 32]],
        };
        KeyFrame::from_frame(id, &Frame::new(id.0 as u64, 0.0, features, view, rig), pose)
    }

    fn pose(x: f64, yaw: f64) -> Se3 {
        Se3::from_parts(
            Translation3::new(x, 0.1, -0.2),
            UnitQuaternion::from_euler_angles(0.0, yaw, 0.0),
        )
    }

    #[test]
    fn an_erased_keyframe_follows_its_parent_up_the_links() {
        let rig = crate::rig::test_rig();
        let mut map = Map::new(0);
        let poses = [pose(0.0, 0.0), pose(0.3, 0.1), pose(0.5, 0.25)];
        for (i, &p) in poses.iter().enumerate() {
            let id = map.next_keyframe_id();
            let mut kf = keyframe(id, p, &rig);
            kf.parent = (i > 0).then(|| KeyFrameId(i as u32 - 1));
            map.add_keyframe(kf);
        }
        // Culling erases the middle keyframe, then the last one (its child, re-parented to 0).
        map.erase_keyframe(KeyFrameId(1), &rig);
        assert_eq!(map.keyframe(KeyFrameId(2)).unwrap().parent, Some(KeyFrameId(0)));
        map.erase_keyframe(KeyFrameId(2), &rig);
        let close = |a: Se3, b: Se3| {
            (a.inverse() * b).translation.vector.norm() < 1e-12 && (a.inverse() * b).rotation.angle() < 1e-12
        };
        // Nothing moved: the erased keyframes keep their poses.
        for (i, &p) in poses.iter().enumerate() {
            assert!(close(map.keyframe_pose(KeyFrameId(i as u32)).unwrap(), p), "{i}");
        }
        // Bundle adjustment moves the root: the erased ones move with it, rigidly.
        let correction = pose(0.05, -0.02);
        map.keyframe_mut(KeyFrameId(0)).unwrap().pose = poses[0] * correction;
        for (i, &p) in poses.iter().enumerate() {
            assert!(
                close(map.keyframe_pose(KeyFrameId(i as u32)).unwrap(), p * correction),
                "{i}"
            );
        }
        assert!(map.keyframe_pose(KeyFrameId(7)).is_none());
    }
}
