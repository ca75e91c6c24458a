//! Relocalisation after tracking is lost (ORB-SLAM's `Relocalization`): rank the map's
//! keyframes by descriptor matches with the frame, then for the best candidates find a pose by
//! RANSAC and refine it with the pose optimiser; success needs 50 inliers.
//!
//! Deviations from ORB-SLAM, measured or forced: candidates are ranked by brute-force matching
//! (no bag-of-words vocabulary yet; ~1 ms per keyframe, and it runs only while lost), and the
//! RANSAC hypothesis comes from three matches whose keypoints have depth, aligned 3D to 3D
//! (Umeyama without scale) instead of EPnP on image points: an RGB-D frame has depth for most
//! keypoints, and the minimal set is three instead of four. Matches without depth still take
//! part in the inlier count and in the refinement.

use gy_geom::{umeyama_alignment, Se3, Vec3};
use gy_orb::matcher::match_brute_force;
use gy_orb::Descriptor;
use nalgebra::{Rotation3, Translation3, UnitQuaternion};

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

fn se3_from(sim: &gy_geom::Sim3) -> Se3 {
    Se3::from_parts(
        Translation3::from(sim.translation),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(sim.rotation)),
    )
}

fn observation(frame: &Frame, i: usize, point: Vec3, rig: &Rig) -> PoseObservation {
    let (u, v) = frame.positions[i];
    PoseObservation {
        point,
        u: u as f64,
        v: v as f64,
        right_u: (frame.right_u[i] >= 0.0).then_some(frame.right_u[i] as f64),
        inv_sigma2: 1.0 / rig.level_sigma2[frame.keypoints[i].level as usize],
    }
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
        let with_depth: Vec<usize> = (0..matches.len())
            .filter(|&k| frame.depth[matches[k].0] > 0.0)
            .collect();
        if with_depth.len() < 3 {
            continue;
        }
        let camera: Vec<Option<Vec3>> = matches
            .iter()
            .map(|&(i, _)| {
                let (u, v) = frame.positions[i];
                (frame.depth[i] > 0.0).then(|| {
                    rig.camera
                        .unproject_undistorted(u as f64, v as f64, frame.depth[i] as f64)
                })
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
            let pick: Vec<usize> = (0..3).map(|_| with_depth[rng.below(with_depth.len())]).collect();
            if pick[0] == pick[1] || pick[1] == pick[2] || pick[0] == pick[2] {
                continue;
            }
            let x: Vec<Vec3> = pick.iter().map(|&k| world[k]).collect();
            let y: Vec<Vec3> = pick.iter().map(|&k| camera[k].expect("picked with depth")).collect();
            let Ok(sim) = umeyama_alignment(&x, &y, false) else {
                continue;
            };
            let pose = se3_from(&sim);
            let inliers = inliers_of(&pose);
            if inliers.len() > best.0.len() {
                best = (inliers, pose);
            }
        }
        if best.0.len() < MIN_MATCHES {
            continue;
        }
        let observations: Vec<PoseObservation> = best
            .0
            .iter()
            .map(|&k| observation(frame, matches[k].0, world[k], rig))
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
