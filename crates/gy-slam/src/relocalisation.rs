//! Relocalisation after tracking is lost (ORB-SLAM's `Relocalization`): rank the map's
//! keyframes by descriptor matches with the frame, then for the best candidates find a pose by
//! RANSAC and refine it with the pose optimiser; success needs 50 inliers.
//!
//! Hypotheses are EPnP poses from four random matches (as ORB-SLAM's PnPsolver), scored by
//! reprojection inliers, then EPnP on all inliers and the pose optimiser (which also uses the
//! depth-backed right coordinate). One deviation: candidates are ranked by brute-force
//! descriptor matching against every keyframe (no bag-of-words vocabulary yet; it runs only
//! while lost, and its cost grows with the map: a vocabulary is the fix for large maps).

use gy_geom::{epnp, Se3, Vec3};
use gy_orb::matcher::match_brute_force;
use gy_orb::Descriptor;

use crate::frame::Frame;
use crate::map::{KeyFrameId, Map, MapPointId};
use crate::optimize::{optimize_pose, PoseObservation, CHI2_MONO};
use crate::rig::Rig;

/// Candidates tried, best first.
const CANDIDATES: usize = 5;
const RANSAC_ITERATIONS: usize = 300;
/// Matches a candidate needs to be tried, and inliers a pose needs to be accepted.
const MIN_MATCHES: usize = 15;
const MIN_INLIERS: usize = 50;

/// A small deterministic generator (runs must be reproducible).
struct Lcg(u64);

impl Lcg {
    fn below(&mut self, n: usize) -> usize {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 33) % n as u64) as usize
    }
}

/// Matches of a frame with map points: `(frame keypoint, point)`.
type Matches = Vec<(usize, MapPointId)>;

/// Matches of the frame with a keyframe's map points.
fn matches_with(frame: &Frame, map: &Map, keyframe: KeyFrameId) -> Matches {
    let Some(kf) = map.keyframe(keyframe) else {
        return Vec::new();
    };
    let with_points: Vec<MapPointId> = kf
        .points
        .iter()
        .flatten()
        .copied()
        .filter(|&p| map.point(p).is_some())
        .collect();
    let train: Vec<Descriptor> = with_points
        .iter()
        .map(|&p| map.point(p).expect("live").descriptor)
        .collect();
    match_brute_force(&frame.descriptors, &train, 0.75, false, gy_orb::matcher::TH_LOW)
        .into_iter()
        .map(|m| (m.query, with_points[m.train]))
        .collect()
}

/// Try to place `frame` in `map`. On success the frame has its pose and its inlier matches.
pub fn relocalise(frame: &mut Frame, map: &Map, rig: &Rig) -> bool {
    let mut ranked: Vec<(usize, KeyFrameId, Matches)> = map
        .keyframes()
        .map(|kf| {
            let m = matches_with(frame, map, kf.id);
            (m.len(), kf.id, m)
        })
        .filter(|(n, ..)| *n >= MIN_MATCHES)
        .collect();
    ranked.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)));
    let mut rng = Lcg(frame.id.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1);
    for (_, _, matches) in ranked.into_iter().take(CANDIDATES) {
        let world: Vec<Vec3> = matches
            .iter()
            .map(|&(_, p)| map.point(p).expect("live").position)
            .collect();
        let c = &rig.camera;
        let image: Vec<(f64, f64)> = matches
            .iter()
            .map(|&(i, _)| {
                let (u, v) = frame.positions[i];
                ((u as f64 - c.cx) / c.fx, (v as f64 - c.cy) / c.fy)
            })
            .collect();
        let inliers_of = |pose: &Se3| -> Vec<usize> {
            (0..matches.len())
                .filter(|&k| {
                    let pc = pose.transform_point(&world[k].into()).coords;
                    let Some((u, v)) = rig.project(&pc) else { return false };
                    let (ku, kv) = frame.positions[matches[k].0];
                    let sigma2 = rig.level_sigma2[frame.keypoints[matches[k].0].level as usize];
                    (u - ku as f64).powi(2) + (v - kv as f64).powi(2) <= CHI2_MONO * sigma2
                })
                .collect()
        };
        let mut best: (Vec<usize>, Se3) = (Vec::new(), Se3::identity());
        for _ in 0..RANSAC_ITERATIONS {
            let pick: [usize; 4] = std::array::from_fn(|_| rng.below(matches.len()));
            if (0..4).any(|a| (a + 1..4).any(|b| pick[a] == pick[b])) {
                continue;
            }
            let x: Vec<Vec3> = pick.iter().map(|&k| world[k]).collect();
            let y: Vec<(f64, f64)> = pick.iter().map(|&k| image[k]).collect();
            let Some(pose) = epnp(&x, &y) else { continue };
            let inliers = inliers_of(&pose);
            if inliers.len() > best.0.len() {
                best = (inliers, pose);
            }
        }
        // Refit on every inlier.
        if best.0.len() >= 6 {
            let x: Vec<Vec3> = best.0.iter().map(|&k| world[k]).collect();
            let y: Vec<(f64, f64)> = best.0.iter().map(|&k| image[k]).collect();
            if let Some(pose) = epnp(&x, &y) {
                let inliers = inliers_of(&pose);
                if inliers.len() >= best.0.len() {
                    best = (inliers, pose);
                }
            }
        }
        if best.0.len() < MIN_MATCHES {
            continue;
        }
        let observations: Vec<PoseObservation> = best
            .0
            .iter()
            .map(|&k| frame.pose_observation(matches[k].0, world[k], rig))
            .collect();
        let result = optimize_pose(&best.1, &observations, rig);
        if result.inlier_count < MIN_INLIERS {
            continue;
        }
        frame.points.fill(None);
        frame.outlier.fill(false);
        for (&k, &inlier) in best.0.iter().zip(&result.inliers) {
            if inlier {
                frame.points[matches[k].0] = Some(matches[k].1);
            }
        }
        frame.pose = Some(result.pose);
        return true;
    }
    false
}
