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
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::frame::Frame;
use crate::map::{KeyFrameId, Map, MapPointId};
use crate::optimize::{optimize_pose, PoseObservation, CHI2_MONO};
use crate::rig::Rig;

/// Candidates tried, best first.
const CANDIDATES: usize = 5;
const RANSAC_ITERATIONS: usize = 300;
/// Correspondences per RANSAC hypothesis: EPnP's smallest reliable set (with 4, its minimum,
/// most hypotheses are wrong even from inliers; see [`epnp`]).
const SAMPLE: usize = 5;
/// Matches a candidate needs to be tried, and inliers a pose needs to be accepted.
const MIN_MATCHES: usize = 15;
const MIN_INLIERS: usize = 50;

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
    // Seeded by the frame: runs are reproducible.
    let mut rng = ChaCha8Rng::seed_from_u64(frame.id);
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
            let pick = rand::seq::index::sample(&mut rng, matches.len(), SAMPLE);
            let x: Vec<Vec3> = pick.iter().map(|k| world[k]).collect();
            let y: Vec<(f64, f64)> = pick.iter().map(|k| image[k]).collect();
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{test_keypoint, DepthView};
    use crate::map::KeyFrame;
    use gy_orb::Features;
    use nalgebra::{Translation3, UnitQuaternion};
    use rand::{Rng, SeedableRng};

    /// A frame of keypoints at `pixels` with `descriptors`, without depth (relocalisation
    /// works from the 2D positions alone).
    fn frame(id: u64, pixels: &[(f32, f32)], descriptors: Vec<Descriptor>, rig: &Rig) -> Frame {
        let (w, h) = (rig.camera.width as usize, rig.camera.height as usize);
        let metres = vec![0.0f32; w * h];
        let keypoints = pixels.iter().map(|&(x, y)| test_keypoint(x, y)).collect();
        let view = DepthView {
            width: w,
            height: h,
            metres: &metres,
        };
        Frame::new(id, 0.0, Features { keypoints, descriptors }, view, rig)
    }

    #[test]
    fn a_frame_seen_from_elsewhere_is_placed_and_wrong_matches_are_left_out() {
        let rig = crate::rig::test_rig();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let c = rig.camera;
        // 300 points 2-5 m in front of the keyframe (at the origin), each with its own
        // random descriptor.
        let world: Vec<Vec3> = (0..300)
            .map(|_| {
                let z = rng.gen_range(2.0..5.0);
                let u = rng.gen_range(40.0..600.0);
                let v = rng.gen_range(40.0..440.0);
                Vec3::new((u - c.cx) / c.fx * z, (v - c.cy) / c.fy * z, z)
            })
            .collect();
        let descriptors: Vec<Descriptor> = (0..world.len()).map(|_| rng.gen()).collect();
        let pixels: Vec<(f32, f32)> = world
            .iter()
            .map(|p| ((c.fx * p.x / p.z + c.cx) as f32, (c.fy * p.y / p.z + c.cy) as f32))
            .collect();
        let mut map = Map::new(0);
        let kf_frame = frame(0, &pixels, descriptors.clone(), &rig);
        let id = map.next_keyframe_id();
        map.add_keyframe(KeyFrame::from_frame(id, &kf_frame, Se3::identity()));
        for (i, p) in world.iter().enumerate() {
            map.add_point(*p, id, i, &rig);
        }

        // The lost frame: 25 cm to the side, 10 degrees of yaw; a third of its keypoints carry a
        // point's descriptor at the wrong place (repeated texture, a moved object).
        let truth = Se3::from_parts(
            Translation3::new(0.25, -0.05, 0.1),
            UnitQuaternion::from_euler_angles(0.02, 0.17, -0.03),
        );
        let mut seen = Vec::new();
        let mut seen_descriptors = Vec::new();
        let mut wrong = Vec::new();
        for (k, p) in world.iter().enumerate() {
            let pc = truth.transform_point(&(*p).into());
            let (u, v) = (c.fx * pc.x / pc.z + c.cx, c.fy * pc.y / pc.z + c.cy);
            if !(20.0..620.0).contains(&u) || !(20.0..460.0).contains(&v) {
                continue;
            }
            if k % 3 == 0 {
                wrong.push(seen.len());
                seen.push((rng.gen_range(20.0..620.0), rng.gen_range(20.0..460.0)));
            } else {
                seen.push((u as f32, v as f32));
            }
            seen_descriptors.push(descriptors[k]);
        }
        assert!(seen.len() > 150, "most points stay in view ({})", seen.len());
        let mut lost = frame(7, &seen, seen_descriptors, &rig);
        assert!(relocalise(&mut lost, &map, &rig));
        let pose = lost.pose.expect("placed");
        let dt = (pose.translation.vector - truth.translation.vector).norm();
        let dr = pose.rotation.angle_to(&truth.rotation).to_degrees();
        assert!(dt < 0.005 && dr < 0.1, "{dt} m, {dr} deg off");
        let inliers: Vec<usize> = (0..lost.len()).filter(|&i| lost.points[i].is_some()).collect();
        assert!(
            inliers.len() * 10 >= (seen.len() - wrong.len()) * 9,
            "{} inliers",
            inliers.len()
        );
        assert!(inliers.iter().all(|i| !wrong.contains(i)), "a wrong match kept");

        // Nothing in common with the map: not placed.
        let strangers: Vec<Descriptor> = (0..seen.len()).map(|_| rng.gen()).collect();
        let mut elsewhere = frame(8, &seen, strangers, &rig);
        assert!(!relocalise(&mut elsewhere, &map, &rig));
        assert!(elsewhere.pose.is_none());
    }
}
