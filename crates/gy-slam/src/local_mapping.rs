//! Local mapping (ORB-SLAM's `LocalMapping`), run after each new keyframe: fold the keyframe's
//! observations into its points, update the covisibility graph, cull recently created points
//! that tracking rarely finds, local bundle adjustment of the keyframe, its covisible
//! neighbours and their points, and cull keyframes whose points are 90% seen elsewhere.
//!
//! New points come from depth when tracking makes the keyframe and from triangulation against
//! the neighbours here (`triangulation.rs`); duplicates are fused (`fusion.rs`).

use std::collections::{HashMap, HashSet};

use crate::map::{KeyFrameId, Map, MapPointId};
use crate::optimize::{BaCamera, BaObservation, BaProblem, BundleAdjuster};
use crate::rig::Rig;

/// A recent point with at most this many observations (depth-backed ones count twice, as in
/// ORB-SLAM) by its creator's second successor is culled; keyframe culling uses the same
/// number (ORB-SLAM: 3 for stereo and RGB-D).
const MIN_OBSERVATIONS: usize = 3;
/// A keyframe is redundant when this share of its close points is seen by at least three other
/// keyframes at the same or a finer scale.
const REDUNDANCY: f64 = 0.9;

/// Which steps local mapping runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LocalMappingOptions {
    /// Triangulate new points against the neighbours and fuse duplicates.
    pub triangulate: bool,
    /// Local bundle adjustment (with depth as a decorrelated disparity residual, see
    /// `optimize::bundle::DISPARITY_INFORMATION`).
    pub bundle_adjust: bool,
}

impl Default for LocalMappingOptions {
    fn default() -> Self {
        LocalMappingOptions {
            triangulate: true,
            bundle_adjust: true,
        }
    }
}

#[derive(Debug, Clone, Default)]
pub struct LocalMapping {
    pub options: LocalMappingOptions,
    /// Points created by recent keyframes, still on probation.
    recent: Vec<MapPointId>,
    pub culled_points: usize,
    pub culled_keyframes: usize,
    /// Observations local BA found to be wrong matches and removed.
    pub ba_outliers: usize,
    /// Points triangulated between keyframes, and points fused with a duplicate or a new view.
    pub triangulated: usize,
    pub fused: usize,
}

impl LocalMapping {
    pub fn new(options: LocalMappingOptions) -> Self {
        LocalMapping {
            options,
            ..LocalMapping::default()
        }
    }

    /// Everything for one keyframe, in line (the map stays borrowed throughout).
    pub fn process(&mut self, map: &mut Map, keyframe: KeyFrameId, rig: &Rig) {
        let mut ba = self.before_adjustment(map, keyframe, rig, false);
        if let Some(ba) = &mut ba {
            ba.optimise(rig);
        }
        self.after_adjustment(map, keyframe, ba, rig, false);
    }

    /// The first half of [`LocalMapping::process`], under the map's lock: point upkeep,
    /// covisibility, culling, triangulation and fusion; returns the local bundle adjustment
    /// to run, which needs no lock (its problem is a copy).
    ///
    /// `catching_up`: more keyframes wait behind this one. As ORB-SLAM3's `LocalMapping::Run`
    /// (`if(!CheckNewKeyFrames())`), fusion and the bundle adjustment are then left to the
    /// last keyframe of the backlog (whose window holds these keyframes too), so that a
    /// mapping thread that fell behind (detection on both cores) catches up in one step instead
    /// of adjusting every queued keyframe's window in turn while tracking waits for new points.
    pub fn before_adjustment(
        &mut self,
        map: &mut Map,
        keyframe: KeyFrameId,
        rig: &Rig,
        catching_up: bool,
    ) -> Option<LocalBa> {
        let kf = map.keyframe(keyframe)?;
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
        if self.options.triangulate {
            let created = crate::triangulation::create_new_points(map, keyframe, rig);
            self.triangulated += created.len();
            self.recent.extend(created);
            if !catching_up {
                self.fused += crate::fusion::search_in_neighbours(map, keyframe, rig);
            }
        }
        if self.options.bundle_adjust && !catching_up && map.keyframe_count() > 2 {
            LocalBa::prepare(map, keyframe, rig)
        } else {
            None
        }
    }

    /// The second half, under the lock again: the adjustment's results written back (to what
    /// still exists), then keyframe culling (which ORB-SLAM3 also leaves to the backlog's last
    /// keyframe: `catching_up` as in [`LocalMapping::before_adjustment`]).
    pub fn after_adjustment(
        &mut self,
        map: &mut Map,
        keyframe: KeyFrameId,
        ba: Option<LocalBa>,
        rig: &Rig,
        catching_up: bool,
    ) {
        if let Some(ba) = ba {
            self.ba_outliers += ba.apply(map, rig);
        }
        if !catching_up && map.keyframe(keyframe).is_some() {
            self.cull_keyframes(map, keyframe, rig);
        }
    }

    /// ORB-SLAM's `MapPointCulling`: a recent point goes if tracking found it in under a quarter
    /// of the frames that should have seen it, or if two keyframes later it has fewer than three
    /// observers; after three keyframes it is no longer on probation.
    fn cull_points(&mut self, map: &mut Map, current: KeyFrameId) {
        let mut kept = Vec::with_capacity(self.recent.len());
        for &p in &self.recent {
            let Some(mp) = map.point(p) else { continue };
            let age = current.0.saturating_sub(mp.first_keyframe.0);
            if mp.found_ratio() < 0.25 || (age >= 2 && map.weighted_observations(p) <= MIN_OBSERVATIONS) {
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
                if map.weighted_observations(p.expect("a live point")) <= MIN_OBSERVATIONS {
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

/// Keyframes that move in one local bundle adjustment: the current one and its most covisible
/// neighbours. ORB-SLAM's RGB-D window has no cap, but its keyframe culling usually keeps the
/// window small; where a camera keeps looking at one place with people walking through it
/// (the simulator's walking halfsphere: 80+ mutually covisible keyframes), the reduced system
/// grows with the square of the window per point and one adjustment took minutes. The others
/// still constrain the window as fixed observers.
pub const MAX_LOCAL_KEYFRAMES: usize = 20;

/// ORB-SLAM's `LocalBundleAdjustment`: the keyframe and its covisible neighbours (the
/// [`MAX_LOCAL_KEYFRAMES`] most covisible) move, the other observers of their points are fixed
/// (and so is the map's first keyframe); five robust iterations, then the wrong matches are
/// set aside and ten plain iterations follow; observations still wrong afterwards are removed
/// from the map. Built from the map ([`LocalBa::prepare`]), optimised on its own copy of the
/// poses and points ([`LocalBa::optimise`], no lock needed: tracking goes on meanwhile), then
/// written back ([`LocalBa::apply`]).
pub struct LocalBa {
    problem: BaProblem,
    cameras: Vec<KeyFrameId>,
    points: Vec<MapPointId>,
    owners: Vec<(MapPointId, KeyFrameId)>,
    /// Observations still wrong after the optimisation.
    wrong: Vec<usize>,
}

impl LocalBa {
    /// The problem around `current`, or `None` when there is nothing to adjust.
    pub fn prepare(map: &Map, current: KeyFrameId, rig: &Rig) -> Option<LocalBa> {
        let kf = map.keyframe(current)?;
        let mut local: Vec<KeyFrameId> = vec![current];
        local.extend(
            kf.covisibility
                .iter()
                .map(|&(k, _)| k)
                .filter(|&k| k != current)
                .take(MAX_LOCAL_KEYFRAMES - 1),
        );
        let local_set: HashSet<KeyFrameId> = local.iter().copied().collect();
        let mut points: Vec<MapPointId> = Vec::new();
        let mut seen = HashSet::new();
        for &k in &local {
            if let Some(kf) = map.keyframe(k) {
                points.extend(
                    kf.points
                        .iter()
                        .flatten()
                        .filter(|&&p| map.point(p).is_some() && seen.insert(p)),
                );
            }
        }
        let mut problem = BaProblem::default();
        let mut camera_of: HashMap<KeyFrameId, usize> = HashMap::new();
        let mut cameras: Vec<KeyFrameId> = Vec::new();
        let mut owners: Vec<(MapPointId, KeyFrameId)> = Vec::new();
        for (j, &p) in points.iter().enumerate() {
            let mp = map.point(p).expect("listed live");
            problem.points.push(mp.position);
            for &(k, i) in &mp.observations {
                let Some(kf) = map.keyframe(k) else { continue };
                let c = *camera_of.entry(k).or_insert_with(|| {
                    cameras.push(k);
                    problem.cameras.push(BaCamera {
                        pose: kf.pose,
                        fixed: !local_set.contains(&k) || k.0 == 0,
                    });
                    problem.cameras.len() - 1
                });
                let (u, v) = kf.positions[i];
                problem.observations.push(BaObservation {
                    camera: c,
                    point: j,
                    u: u as f64,
                    v: v as f64,
                    right_u: (kf.right_u[i] >= 0.0).then_some(kf.right_u[i] as f64),
                    inv_sigma2: 1.0 / rig.level_sigma2[kf.keypoints[i].level as usize],
                });
                owners.push((p, k));
            }
        }
        if problem.cameras.iter().all(|c| c.fixed) || problem.observations.is_empty() {
            return None;
        }
        if !problem.cameras.iter().any(|c| c.fixed) {
            // Every observer is in the window: without an anchor the window's pose is free (a
            // gauge freedom), and it drifts. Fix the oldest keyframe.
            let oldest = (0..cameras.len()).min_by_key(|&c| cameras[c]).expect("cameras");
            problem.cameras[oldest].fixed = true;
        }
        Some(LocalBa {
            problem,
            cameras,
            points,
            owners,
            wrong: Vec::new(),
        })
    }

    /// Five robust iterations, the wrong matches set aside, ten plain ones.
    pub fn optimise(&mut self, rig: &Rig) {
        let n = self.problem.observations.len();
        let mut ba = BundleAdjuster::new(std::mem::take(&mut self.problem), rig);
        ba.optimise(5, &vec![true; n], true);
        let good =
            |ba: &BundleAdjuster, k: usize| ba.chi2(k).is_some_and(|c| c <= ba.problem.observations[k].threshold());
        let inliers: Vec<bool> = (0..n).map(|k| good(&ba, k)).collect();
        ba.optimise(10, &inliers, false);
        self.wrong = (0..n).filter(|&k| !good(&ba, k)).collect();
        self.problem = ba.problem;
    }

    /// Write the adjusted poses and points back, to the keyframes and points that still exist
    /// (tracking or culling may have changed the map meanwhile), and remove the wrong
    /// observations. Returns how many were removed.
    pub fn apply(self, map: &mut Map, rig: &Rig) -> usize {
        for (c, &k) in self.cameras.iter().enumerate() {
            if !self.problem.cameras[c].fixed {
                if let Some(kf) = map.keyframe_mut(k) {
                    kf.pose = self.problem.cameras[c].pose;
                }
            }
        }
        for (j, &p) in self.points.iter().enumerate() {
            if let Some(mp) = map.point_mut(p) {
                mp.position = self.problem.points[j];
            }
        }
        for &k in &self.wrong {
            let (p, kf) = self.owners[k];
            map.erase_observation(p, kf);
        }
        for &p in &self.points {
            if map.point(p).is_some() {
                map.update_normal_and_depth(p, rig);
            }
        }
        self.wrong.len()
    }
}
