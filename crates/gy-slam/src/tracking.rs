//! Tracking (ORB-SLAM3's `Tracking` for RGB-D): initialise a map from the first frame with
//! enough depth; then per frame a first pose from the constant-velocity motion model (search by
//! projection from the last frame) or, failing that, from the reference keyframe (descriptor
//! matching), refined against the local map; the keyframe decision; and, when tracking is lost,
//! recovery attempts against recent keyframes before a new map is started.

use std::collections::{HashMap, HashSet};

use gy_geom::Se3;

use crate::frame::{DepthView, Frame};
use std::sync::{Arc, RwLock};

use crate::local_mapping::LocalMappingOptions;
use crate::map::{KeyFrame, KeyFrameId, Map, MapPointId};
use crate::mapper::{Mapper, MappingStats, SharedMap};
use crate::motion_check::{MotionCheck, MotionCheckParams};
use crate::optimize::{optimize_pose, PoseObservation};
use crate::rig::Rig;
use crate::search::{predict_in_view, search_from_last_frame, search_keyframe, search_local_points};

/// The turn from its reference keyframe after which a keyframe that has not travelled makes
/// far points (see [`TrackingParams::far_points_on_turn`]): the moved-camera rule's default turn.
const FAR_POINTS_MIN_TURN_DEG: f64 = 2.0;

/// Tunables with ORB-SLAM3's values for RGB-D.
#[derive(Debug, Clone)]
pub struct TrackingParams {
    /// Frames per second: the most frames between keyframes, and the relocalisation window.
    pub fps: f64,
    /// Keypoints a frame needs to initialise a map (ORB-SLAM: 500).
    pub min_init_keypoints: usize,
    /// Search window of the motion model, in pixels at level 0 (ORB-SLAM: 15 for RGB-D).
    pub motion_window: f64,
    /// Search window factor of the local map search (ORB-SLAM: 3 for RGB-D).
    pub local_window: f64,
    /// Frames of failed tracking after which a new map is started: ORB-SLAM3's 3 s of
    /// relocalisation attempts for visual-only sensors (its `RECENTLY_LOST` state), long enough
    /// for a person who fills the view for a moment to step out of it again.
    pub lost_frames_before_new_map: u64,
    /// The geometric motion check of keypoints ([`crate::motion_check`]; beyond ORB-SLAM),
    /// used by [`Tracker::track_checked`]; `None`: off.
    pub motion_check: Option<MotionCheckParams>,
    /// Fill [`TrackOutcome::inlier_pixels`] (for evaluations against instance masks; off, a
    /// frame's outcome carries no copy of its inliers).
    pub report_inlier_pixels: bool,
    /// The moved-camera keyframe rule (beyond ORB-SLAM); `None`: ORB-SLAM's rule alone.
    pub moved_keyframe: Option<MovedKeyFrameRule>,
    /// A keyframe taken after the camera turned on the spot makes map points for unmatched
    /// keypoints at every depth, as the first keyframe does (beyond ORB-SLAM, whose later
    /// keyframes stop at `ThDepth` once they have 100 points, leaving far points to
    /// triangulation, which a camera that does not travel never gets); `false`: ORB-SLAM's
    /// rule for every keyframe.
    pub far_points_on_turn: bool,
}

/// A camera that tracks well still takes a keyframe `after_frames` frames after the last one
/// once it has turned `rotation` radians or travelled `translation` metres from its reference
/// keyframe. ORB-SLAM's rule waits until tracking weakens, which a slow camera in a
/// well-mapped room may not do for hundreds of frames: no new points reach the map and local
/// bundle adjustment has nothing new to correct, so slow drift builds up. A still camera
/// never meets this rule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MovedKeyFrameRule {
    pub after_frames: u64,
    pub rotation: f64,
    pub translation: f64,
}

impl MovedKeyFrameRule {
    /// Whether a camera at `pose` has moved far enough from its reference keyframe at
    /// `reference` (both world-to-camera).
    pub fn moved(&self, pose: &Se3, reference: &Se3) -> bool {
        let relative = pose * reference.inverse();
        relative.rotation.angle() > self.rotation || relative.translation.vector.norm() > self.translation
    }
}

impl TrackingParams {
    pub fn new(fps: f64) -> Self {
        TrackingParams {
            fps,
            min_init_keypoints: 500,
            motion_window: 15.0,
            local_window: 3.0,
            lost_frames_before_new_map: (3.0 * fps).round().max(1.0) as u64,
            motion_check: None,
            report_inlier_pixels: false,
            moved_keyframe: None,
            far_points_on_turn: false,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrackState {
    NotInitialised,
    Ok,
    /// Tracking failed since this frame id.
    Lost(u64),
}

/// What tracking made of one frame.
#[derive(Debug, Clone)]
pub struct TrackOutcome {
    /// World-to-camera pose in the active map's frame; `None` when the frame was not tracked.
    pub pose: Option<Se3>,
    /// Index of the map (0, 1, ... as maps are started) the pose belongs to.
    pub map_index: usize,
    pub reference: Option<KeyFrameId>,
    pub new_keyframe: Option<KeyFrameId>,
    pub inliers: usize,
    pub state: TrackState,
    /// Image positions (raw pixels) of the keypoints whose matches constrained this frame's
    /// pose, after the motion check: for evaluations that know which pixels move (the
    /// simulator's instance masks), with [`TrackingParams::report_inlier_pixels`]. Empty
    /// otherwise, and when the frame was not tracked or started a map.
    pub inlier_pixels: Vec<(f32, f32)>,
}

pub struct Tracker {
    pub rig: Rig,
    pub params: TrackingParams,
    map: SharedMap,
    mapper: Mapper,
    /// Maps started so far (the active one included).
    pub maps: usize,
    state: TrackState,
    last_frame: Option<Frame>,
    /// `T_cur_w * T_w_last` of the last two tracked frames.
    velocity: Option<Se3>,
    reference: Option<KeyFrameId>,
    last_keyframe_frame: u64,
    last_relocalisation_frame: u64,
    /// The last good pose, which seeds a new map so that the trajectory stays continuous.
    last_good_pose: Option<Se3>,
    local_keyframes: Vec<KeyFrameId>,
    local_points: Vec<MapPointId>,
    inliers: usize,
    motion_check: Option<MotionCheck>,
    /// Keypoints the motion check found moving, and how many of them had been matched.
    pub moved_keypoints: usize,
    pub moved_matches: usize,
}

impl Tracker {
    /// A tracker whose local mapping runs in line (`threaded == false`: one thread,
    /// bit-reproducible) or in its own thread.
    pub fn new(rig: Rig, params: TrackingParams, options: LocalMappingOptions, threaded: bool) -> Tracker {
        let map: SharedMap = Arc::new(RwLock::new(Map::default()));
        let mapper = if threaded {
            Mapper::thread(options, Arc::clone(&map), rig.clone())
        } else {
            Mapper::inline(options)
        };
        let motion_check = params.motion_check.map(|p| MotionCheck::new(rig.camera, p));
        Tracker {
            rig,
            params,
            map,
            mapper,
            maps: 0,
            state: TrackState::NotInitialised,
            last_frame: None,
            velocity: None,
            reference: None,
            last_keyframe_frame: 0,
            last_relocalisation_frame: 0,
            last_good_pose: None,
            local_keyframes: Vec::new(),
            local_points: Vec::new(),
            inliers: 0,
            motion_check,
            moved_keypoints: 0,
            moved_matches: 0,
        }
    }

    pub fn state(&self) -> TrackState {
        self.state
    }

    /// The active map (read access; tracking and local mapping take it for writing).
    pub fn map(&self) -> std::sync::RwLockReadGuard<'_, Map> {
        self.map.read().unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// Stop local mapping after what it has queued; its counters.
    pub fn finish(&mut self) -> MappingStats {
        self.mapper.finish()
    }

    pub fn track(&mut self, frame: Frame) -> TrackOutcome {
        self.track_checked(frame, None)
    }

    /// Track a frame whose depth image is at hand: with the motion check on
    /// ([`TrackingParams::motion_check`]), keypoints on moving objects are found against the
    /// depth of an earlier frame and left out of the pose and the map.
    pub fn track_checked(&mut self, mut frame: Frame, depth: Option<DepthView>) -> TrackOutcome {
        // The motion model's last step says whether the camera travels (Rig::with_depth_edge_travel).
        if let Some(v) = self.velocity.as_ref() {
            if v.translation.vector.norm() > self.rig.depth_edge_travel {
                frame.forget_depth_on_every_edge();
            }
        }
        let shared = Arc::clone(&self.map);
        let mut map = shared.write().unwrap_or_else(|poisoned| poisoned.into_inner());
        let outcome = self.track_with(&mut map, frame);
        if let Some(check) = self.motion_check.as_mut() {
            match (outcome.pose, depth) {
                (Some(pose), Some(depth)) => check.push(pose, depth),
                _ => check.clear(),
            }
        }
        outcome
    }

    fn track_with(&mut self, map: &mut Map, mut frame: Frame) -> TrackOutcome {
        let map_index = self.maps.saturating_sub(1);
        if self.state == TrackState::NotInitialised {
            return self.initialise(map, frame);
        }
        let tracked = self.track_frame(map, &mut frame);
        let mut new_keyframe = None;
        let mut inlier_pixels = Vec::new();
        if tracked {
            self.discard_moved(map, &mut frame);
            if self.params.report_inlier_pixels {
                inlier_pixels = (0..frame.len())
                    .filter(|&i| frame.has_kept_match(i))
                    .map(|i| (frame.keypoints[i].x, frame.keypoints[i].y))
                    .collect();
            }
            if let Some(last) = &self.last_frame {
                let (cur, prev) = (frame.pose.expect("tracked"), last.pose);
                self.velocity = prev.map(|p| {
                    let mut v = cur * p.inverse();
                    v.rotation.renormalize();
                    v
                });
            }
            self.state = TrackState::Ok;
            self.last_good_pose = frame.pose;
            if self.need_new_keyframe(map, &frame) {
                new_keyframe = Some(self.create_keyframe(map, &mut frame));
            }
            // Outliers found by the optimiser do not carry to the next frame.
            for i in 0..frame.len() {
                if frame.outlier[i] {
                    frame.points[i] = None;
                }
            }
        } else {
            self.velocity = None;
            let since = match self.state {
                TrackState::Lost(since) => since,
                _ => frame.id,
            };
            self.state = TrackState::Lost(since);
            if frame.id - since >= self.params.lost_frames_before_new_map {
                // Give up on this map and go on in a new one, seeded at the last good pose.
                return self.initialise(map, frame);
            }
        }
        let outcome = TrackOutcome {
            pose: frame.pose.filter(|_| tracked),
            map_index,
            reference: self.reference,
            new_keyframe,
            inliers: self.inliers,
            state: self.state,
            inlier_pixels,
        };
        if tracked {
            self.last_frame = Some(frame);
        }
        outcome
    }

    /// Start a map from a frame with enough depth: every keypoint with depth becomes a point.
    fn initialise(&mut self, map: &mut Map, mut frame: Frame) -> TrackOutcome {
        let with_depth = frame.depth.iter().filter(|&&d| d > 0.0).count();
        let map_index = self.maps.saturating_sub(1);
        if frame.len() < self.params.min_init_keypoints || with_depth < 50 {
            return TrackOutcome {
                pose: None,
                map_index,
                reference: None,
                new_keyframe: None,
                inliers: 0,
                state: self.state,
                inlier_pixels: Vec::new(),
            };
        }
        *map = Map::new(self.maps);
        self.maps += 1;
        let pose = self.last_good_pose.unwrap_or_else(Se3::identity);
        frame.pose = Some(pose);
        let id = map.next_keyframe_id();
        map.add_keyframe(KeyFrame::from_frame(id, &frame, pose));
        for i in 0..frame.len() {
            if let Some(x) = frame.unproject(i, &pose, &self.rig) {
                let p = map.add_point(x, id, i, &self.rig);
                frame.points[i] = Some(p);
            }
        }
        self.mapper.keyframe(map, id, &self.rig);
        self.reference = Some(id);
        self.last_keyframe_frame = frame.id;
        self.velocity = None;
        self.state = TrackState::Ok;
        self.last_good_pose = Some(pose);
        self.inliers = frame.points.iter().flatten().count();
        self.local_keyframes = vec![id];
        self.local_points = frame.points.iter().flatten().copied().collect();
        let outcome = TrackOutcome {
            pose: Some(pose),
            map_index: self.maps - 1,
            reference: Some(id),
            new_keyframe: Some(id),
            inliers: self.inliers,
            state: self.state,
            inlier_pixels: Vec::new(),
        };
        self.last_frame = Some(frame);
        outcome
    }

    /// First pose (motion model, else reference keyframe, else recent keyframes when lost), then
    /// the local map. Leaves the pose and matches in `frame`.
    fn track_frame(&mut self, map: &mut Map, frame: &mut Frame) -> bool {
        let lost = matches!(self.state, TrackState::Lost(_));
        let mut ok = !lost && self.velocity.is_some() && self.track_motion_model(map, frame);
        if !ok && !lost {
            ok = self.track_reference_keyframe(map, frame, self.reference);
        }
        if !ok && lost {
            ok = self.recover(map, frame);
            if ok {
                self.last_relocalisation_frame = frame.id;
            }
        }
        ok && self.track_local_map(map, frame)
    }

    fn track_motion_model(&mut self, map: &mut Map, frame: &mut Frame) -> bool {
        let Some(last) = &self.last_frame else { return false };
        let Some(last_pose) = last.pose else { return false };
        let predicted = self.velocity.expect("checked by the caller") * last_pose;
        frame.pose = Some(predicted);
        frame.points.fill(None);
        let th = self.params.motion_window;
        let mut n = search_from_last_frame(frame, last, &predicted, th, map, &self.rig);
        if n < 20 {
            frame.points.fill(None);
            n = search_from_last_frame(frame, last, &predicted, 2.0 * th, map, &self.rig);
        }
        n >= 20 && self.optimise_and_discard(map, frame, &predicted) >= 10
    }

    fn track_reference_keyframe(&mut self, map: &mut Map, frame: &mut Frame, keyframe: Option<KeyFrameId>) -> bool {
        let Some(kf) = keyframe.and_then(|k| map.keyframe(k)) else {
            return false;
        };
        frame.points.fill(None);
        let n = search_keyframe(frame, kf, map);
        if n < 15 {
            return false;
        }
        let start = self.last_frame.as_ref().and_then(|f| f.pose).unwrap_or(kf.pose);
        self.optimise_and_discard(map, frame, &start) >= 10
    }

    /// The motion check on a tracked frame: keypoints on moving objects lose their matches,
    /// and if any of those counted, the pose is optimised again without them.
    fn discard_moved(&mut self, map: &mut Map, frame: &mut Frame) {
        let (Some(check), Some(pose)) = (self.motion_check.as_ref(), frame.pose) else {
            return;
        };
        frame.moved = check.moved(frame, &pose);
        let mut dropped = 0;
        for i in 0..frame.len() {
            if !frame.moved[i] {
                continue;
            }
            self.moved_keypoints += 1;
            if let Some(p) = frame.points[i].take() {
                self.moved_matches += 1;
                if !frame.outlier[i] {
                    dropped += 1;
                    if let Some(mp) = map.point_mut(p) {
                        mp.found = mp.found.saturating_sub(1);
                    }
                }
            }
            frame.outlier[i] = false;
        }
        if dropped > 0 {
            let (inliers, outliers) = self.optimise_matches(map, frame, &pose);
            for &i in &outliers {
                frame.outlier[i] = true;
            }
            for &i in &inliers {
                frame.outlier[i] = false;
            }
            self.inliers = inliers.iter().filter(|&&i| map.observed(frame.points[i])).count();
        }
    }

    /// Optimise the frame's pose from `start` over its matches (sets `frame.pose`); returns
    /// the matched keypoints' indices as inliers and outliers, for the caller to apply its
    /// policy (mark or drop the outliers, count the inliers).
    fn optimise_matches(&self, map: &Map, frame: &mut Frame, start: &Se3) -> (Vec<usize>, Vec<usize>) {
        let (indices, observations) = self.observations(map, frame);
        let result = optimize_pose(start, &observations, &self.rig);
        frame.pose = Some(result.pose);
        let (mut inliers, mut outliers) = (Vec::new(), Vec::new());
        for (&i, &inlier) in indices.iter().zip(&result.inliers) {
            if inlier {
                inliers.push(i);
            } else {
                outliers.push(i);
            }
        }
        (inliers, outliers)
    }

    /// Lost: relocalise against the whole map (candidate keyframes, RANSAC, pose
    /// optimisation); the local map tracking that follows confirms it.
    fn recover(&mut self, map: &mut Map, frame: &mut Frame) -> bool {
        crate::relocalisation::relocalise(frame, map, &self.rig)
    }

    /// Optimise from `start`; drop the outliers' matches. Returns the inliers that are map
    /// points with observers.
    fn optimise_and_discard(&mut self, map: &mut Map, frame: &mut Frame, start: &Se3) -> usize {
        let (inliers, outliers) = self.optimise_matches(map, frame, start);
        frame.outlier.fill(false);
        for i in outliers {
            frame.points[i] = None;
        }
        inliers.iter().filter(|&&i| map.observed(frame.points[i])).count()
    }

    /// The frame's matches as pose-optimiser observations, with their keypoint indices.
    fn observations(&self, map: &Map, frame: &Frame) -> (Vec<usize>, Vec<PoseObservation>) {
        let mut indices = Vec::new();
        let mut observations = Vec::new();
        for (i, p) in frame.points.iter().enumerate() {
            let Some(mp) = p.and_then(|p| map.point(p)) else {
                continue;
            };
            indices.push(i);
            observations.push(frame.pose_observation(i, mp.position, &self.rig));
        }
        (indices, observations)
    }

    /// Local keyframes (observers of the frame's points, their best covisible neighbours and
    /// parents), local points, search them by projection, optimise again.
    fn track_local_map(&mut self, map: &mut Map, frame: &mut Frame) -> bool {
        self.update_local_keyframes(map, frame);
        self.update_local_points(map);
        let pose = frame.pose.expect("a first pose");
        let matched: HashSet<MapPointId> = frame.points.iter().flatten().copied().collect();
        for &p in &matched {
            if let Some(mp) = map.point_mut(p) {
                mp.visible += 1;
            }
        }
        let mut predicted = Vec::new();
        for &p in &self.local_points {
            if matched.contains(&p) {
                continue;
            }
            if let Some(pr) = predict_in_view(p, map, &pose, &self.rig) {
                predicted.push(pr);
            }
        }
        for pr in &predicted {
            if let Some(mp) = map.point_mut(pr.point) {
                mp.visible += 1;
            }
        }
        let recently_relocalised = frame.id < self.last_relocalisation_frame + self.params.fps as u64;
        let th = if recently_relocalised {
            5.0
        } else {
            self.params.local_window
        };
        search_local_points(frame, &predicted, th, map, &self.rig);
        let (matched_inliers, outliers) = self.optimise_matches(map, frame, &pose);
        frame.outlier.fill(false);
        for i in outliers {
            frame.outlier[i] = true;
        }
        let mut inliers = 0;
        for i in matched_inliers {
            let p = frame.points[i].expect("an observation has a point");
            if let Some(mp) = map.point_mut(p) {
                mp.found += 1;
                inliers += (!mp.observations.is_empty()) as usize;
            }
        }
        self.inliers = inliers;
        if recently_relocalised && inliers < 50 {
            return false;
        }
        inliers >= 30
    }

    fn update_local_keyframes(&mut self, map: &Map, frame: &Frame) {
        let mut counts: HashMap<KeyFrameId, usize> = HashMap::new();
        for p in frame.points.iter().flatten() {
            if let Some(mp) = map.point(*p) {
                for &(k, _) in &mp.observations {
                    *counts.entry(k).or_default() += 1;
                }
            }
        }
        let mut first: Vec<(KeyFrameId, usize)> = counts.into_iter().collect();
        first.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        if let Some(&(best, _)) = first.first() {
            self.reference = Some(best);
        }
        let mut local: Vec<KeyFrameId> = first.iter().map(|&(k, _)| k).collect();
        let mut seen: HashSet<KeyFrameId> = local.iter().copied().collect();
        for &(k, _) in &first {
            if local.len() >= 80 {
                break;
            }
            let Some(kf) = map.keyframe(k) else { continue };
            for n in kf.best_covisible(10).chain(kf.parent) {
                if seen.insert(n) {
                    local.push(n);
                    break;
                }
            }
        }
        self.local_keyframes = local;
    }

    fn update_local_points(&mut self, map: &Map) {
        let mut seen = HashSet::new();
        self.local_points.clear();
        for &k in &self.local_keyframes {
            let Some(kf) = map.keyframe(k) else { continue };
            for p in kf.points.iter().flatten() {
                if map.point(*p).is_some() && seen.insert(*p) {
                    self.local_points.push(*p);
                }
            }
        }
    }

    /// ORB-SLAM3's `NeedNewKeyFrame` for RGB-D (local mapping is always idle when it runs in
    /// the tracking thread), then, where it says no, the moved-camera rule if it is set.
    fn need_new_keyframe(&self, map: &Map, frame: &Frame) -> bool {
        let keyframes = map.keyframe_count();
        let max_frames = self.params.fps.round() as u64;
        if frame.id < self.last_relocalisation_frame + max_frames && keyframes as u64 > max_frames {
            return false;
        }
        let min_observations = if keyframes <= 2 { 2 } else { 3 };
        let reference = self.reference.and_then(|k| map.keyframe(k));
        let reference_matches = reference.map_or(0, |kf| kf.tracked_points(map, min_observations));
        let (mut tracked_close, mut untracked_close) = (0, 0);
        for i in 0..frame.len() {
            if frame.is_close(i, &self.rig) {
                if frame.has_kept_match(i) {
                    tracked_close += 1;
                } else {
                    untracked_close += 1;
                }
            }
        }
        let need_close = tracked_close < 100 && untracked_close > 70;
        let ratio = if keyframes < 2 { 0.4 } else { 0.75 };
        let since = frame.id - self.last_keyframe_frame;
        let c1a = since >= max_frames;
        let idle = self.mapper.queued() == 0;
        let c1b = since >= 1 && idle; // min frames 0
        let c1c = (self.inliers as f64) < reference_matches as f64 * 0.25 || need_close;
        let c2 = ((self.inliers as f64) < reference_matches as f64 * ratio || need_close) && self.inliers > 15;
        let mapping_free = idle || self.mapper.queued() < 3;
        // ORB-SLAM for RGB-D: a busy local mapping still takes keyframes while fewer than
        // three wait.
        if (c1a || c1b || c1c) && c2 && mapping_free {
            return true;
        }
        let Some(rule) = self.params.moved_keyframe else {
            return false;
        };
        let moved = match (frame.pose, reference) {
            (Some(pose), Some(kf)) => rule.moved(&pose, &kf.pose),
            _ => false,
        };
        since >= rule.after_frames && self.inliers > 15 && mapping_free && moved
    }

    /// Whether a keyframe at `pose` has turned from its reference keyframe without travelling
    /// a baseline from any local keyframe. Local mapping triangulates only between keyframes a
    /// baseline apart, so such a keyframe gets no new far points from it: what it sees beyond
    /// `ThDepth` for the first time reaches the map only if the keyframe makes those points
    /// from depth. A still camera has not turned and sees nothing new, so it keeps ORB-SLAM's
    /// rule (on walking static, far points made by a still camera's keyframes were mostly
    /// walkers', and plain SLAM got 4x worse: docs/BENCHMARKS.md).
    fn turned_on_the_spot(&self, map: &Map, pose: &Se3) -> bool {
        let centre = pose.inverse().translation.vector;
        let baseline = self.rig.baseline();
        let within_baseline = |k: &KeyFrameId| {
            map.keyframe(*k)
                .is_none_or(|kf| (kf.camera_centre() - centre).norm() < baseline)
        };
        let turned = self
            .reference
            .and_then(|r| map.keyframe(r))
            .is_some_and(|kf| (pose * kf.pose.inverse()).rotation.angle() > FAR_POINTS_MIN_TURN_DEG.to_radians());
        turned && self.local_keyframes.iter().all(within_baseline)
    }

    /// A keyframe from the frame: its matches become observations, and its closest keypoints
    /// with depth but no point become new points, until 100 points and past the close/far
    /// threshold (ORB-SLAM's `CreateNewKeyFrame` for RGB-D); after a turn on the spot (with
    /// `far_points_on_turn`), every such keypoint at any depth.
    fn create_keyframe(&mut self, map: &mut Map, frame: &mut Frame) -> KeyFrameId {
        let pose = frame.pose.expect("tracked");
        let id = map.next_keyframe_id();
        map.add_keyframe(KeyFrame::from_frame(id, frame, pose));
        for i in 0..frame.len() {
            if let Some(p) = frame.points[i] {
                if !frame.outlier[i] {
                    map.add_observation(p, id, i);
                }
            }
        }
        let mut by_depth: Vec<usize> = (0..frame.len()).filter(|&i| frame.depth[i] > 0.0).collect();
        by_depth.sort_by(|&a, &b| frame.depth[a].total_cmp(&frame.depth[b]).then(a.cmp(&b)));
        let mut points = 0;
        let far_points = self.params.far_points_on_turn && self.turned_on_the_spot(map, &pose);
        for i in by_depth {
            if frame.moved[i] {
                continue;
            }
            let has_point = frame.has_kept_match(i);
            if !has_point {
                if let Some(x) = frame.unproject(i, &pose, &self.rig) {
                    let p = map.add_point(x, id, i, &self.rig);
                    frame.points[i] = Some(p);
                    frame.outlier[i] = false;
                }
            }
            points += 1;
            if !far_points && frame.depth[i] as f64 > self.rig.th_depth && points > 100 {
                break;
            }
        }
        self.mapper.keyframe(map, id, &self.rig);
        self.reference = Some(id);
        self.last_keyframe_frame = frame.id;
        id
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    #[test]
    fn the_moved_rule_measures_turn_and_travel_from_the_reference() {
        let rule = MovedKeyFrameRule {
            after_frames: 30,
            rotation: 2f64.to_radians(),
            translation: 0.02,
        };
        let reference = Se3::from_parts(
            Translation3::new(0.3, -0.2, 1.0),
            UnitQuaternion::from_euler_angles(0.1, 0.4, -0.2),
        );
        // Camera motion in the reference camera's frame: T_cur_w = delta * T_ref_w.
        let after = |axis: Vector3<f64>, degrees: f64, travel: Vector3<f64>| {
            let turn = UnitQuaternion::from_scaled_axis(axis.normalize() * degrees.to_radians());
            Se3::from_parts(Translation3::from(travel), turn) * reference
        };
        let none = Vector3::zeros();
        assert!(!rule.moved(&reference, &reference));
        assert!(!rule.moved(&after(Vector3::y(), 1.9, none), &reference));
        assert!(rule.moved(&after(Vector3::y(), 2.1, none), &reference));
        assert!(rule.moved(&after(Vector3::new(1.0, 1.0, 0.0), 2.1, none), &reference));
        assert!(!rule.moved(&after(Vector3::x(), 0.0, Vector3::new(0.0, 0.019, 0.0)), &reference));
        assert!(rule.moved(&after(Vector3::x(), 0.0, Vector3::new(0.015, 0.0, 0.015)), &reference));
    }
}
