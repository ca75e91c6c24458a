//! One tracked image: its ORB features, undistorted positions, a depth for each keypoint and the
//! virtual right-image coordinate derived from it (ORB-SLAM's `ComputeStereoFromRGBD`), the
//! search grid, and the map points matched to its keypoints.

use gy_geom::{Se3, Vec3};
use gy_orb::{undistort_keypoints, undistorted_bounds, Descriptor, FeatureGrid, Features, KeyPoint};

use crate::map::MapPointId;
use crate::optimize::{PoseObservation, CHI2_STEREO};
use crate::rig::Rig;

/// A depth map in metres (0 or non-finite = no reading), row-major.
#[derive(Debug, Clone, Copy)]
pub struct DepthView<'a> {
    pub width: usize,
    pub height: usize,
    pub metres: &'a [f32],
}

#[derive(Debug, Clone)]
pub struct Frame {
    pub id: u64,
    pub timestamp: f64,
    pub keypoints: Vec<KeyPoint>,
    /// Undistorted keypoint positions (what tracking projects to and matches against).
    pub positions: Vec<(f32, f32)>,
    pub descriptors: Vec<Descriptor>,
    /// Depth at each keypoint in metres, or a negative value where there is none.
    pub depth: Vec<f32>,
    /// The virtual right-image coordinate `u - bf / depth`, or negative without depth.
    pub right_u: Vec<f32>,
    /// Keypoints with depth whose 5 x 5 readings spread by more than `rig.depth_edge_ratio` of
    /// it (all false with the check off): read once here, so that a travelling camera's frame
    /// can drop them ([`Frame::forget_depth_on_every_edge`]) without the depth image.
    pub on_depth_edge: Vec<bool>,
    pub grid: FeatureGrid,
    /// Matched map point of each keypoint.
    pub points: Vec<Option<MapPointId>>,
    /// Keypoints whose match the last pose optimisation rejected.
    pub outlier: Vec<bool>,
    /// World-to-camera pose, once tracked.
    pub pose: Option<Se3>,
    /// Boxes of dynamic objects in this image, `x0 y0 x1 y1` pixels (features inside were
    /// filtered before extraction; keyframes keep the boxes for dense mapping).
    pub boxes: Vec<[f32; 4]>,
    /// Keypoints the geometric motion check found on moving objects
    /// ([`crate::motion_check`]): they neither constrain the pose nor become map points.
    pub moved: Vec<bool>,
}

impl Frame {
    /// Depth is read at the keypoint's (distorted) pixel, as ORB-SLAM does; readings that are
    /// not finite or not positive count as missing.
    pub fn new(id: u64, timestamp: f64, features: Features, depth: DepthView, rig: &Rig) -> Frame {
        let Features { keypoints, descriptors } = features;
        let positions = undistort_keypoints(&keypoints, &rig.camera);
        let (min_x, max_x, min_y, max_y) = undistorted_bounds(&rig.camera);
        let grid = FeatureGrid::new(&positions, min_x, max_x, min_y, max_y);
        let mut depth_at = Vec::with_capacity(keypoints.len());
        let mut right_u = Vec::with_capacity(keypoints.len());
        let mut on_depth_edge = Vec::with_capacity(keypoints.len());
        for (k, &(u, _)) in keypoints.iter().zip(&positions) {
            let (x, y) = (k.x.round() as isize, k.y.round() as isize);
            let d = if x >= 0 && y >= 0 && (x as usize) < depth.width && (y as usize) < depth.height {
                depth.metres[y as usize * depth.width + x as usize]
            } else {
                0.0
            };
            let readable = d.is_finite() && d > 0.0 && (d as f64) <= rig.max_feature_depth;
            match readable.then(|| depth_edge(&depth, x, y, d, k.level, rig)) {
                Some(edge @ (DepthEdge::None | DepthEdge::Policed)) => {
                    depth_at.push(d);
                    right_u.push(u - (rig.bf / d as f64) as f32);
                    on_depth_edge.push(edge == DepthEdge::Policed);
                }
                Some(DepthEdge::Ambiguous) | None => {
                    depth_at.push(-1.0);
                    right_u.push(-1.0);
                    on_depth_edge.push(false);
                }
            }
        }
        let n = keypoints.len();
        Frame {
            id,
            timestamp,
            keypoints,
            positions,
            descriptors,
            depth: depth_at,
            right_u,
            on_depth_edge,
            grid,
            points: vec![None; n],
            outlier: vec![false; n],
            pose: None,
            boxes: Vec::new(),
            moved: vec![false; n],
        }
    }

    pub fn len(&self) -> usize {
        self.keypoints.len()
    }

    pub fn is_empty(&self) -> bool {
        self.keypoints.is_empty()
    }

    /// Whether keypoint `i` has a match the pose optimisation kept (a map point, not an
    /// outlier).
    pub fn has_kept_match(&self, i: usize) -> bool {
        self.points[i].is_some() && !self.outlier[i]
    }

    /// The world point of keypoint `i` from its depth, given the pose; `None` without depth.
    pub fn unproject(&self, i: usize, pose: &Se3, rig: &Rig) -> Option<Vec3> {
        let z = self.depth[i];
        if z <= 0.0 {
            return None;
        }
        let (u, v) = self.positions[i];
        let pc = rig.camera.unproject_undistorted(u as f64, v as f64, z as f64);
        Some(pose.inverse_transform_point(&pc.into()).coords)
    }

    /// Keypoint `i` matched to the world point `point`, as the pose optimiser takes it: its
    /// undistorted position, the right coordinate where it has depth, its level's information.
    pub fn pose_observation(&self, i: usize, point: Vec3, rig: &Rig) -> PoseObservation {
        let (u, v) = self.positions[i];
        PoseObservation {
            point,
            u: u as f64,
            v: v as f64,
            right_u: (self.right_u[i] >= 0.0).then_some(self.right_u[i] as f64),
            inv_sigma2: 1.0 / rig.level_sigma2[self.keypoints[i].level as usize],
        }
    }

    /// Forget the depth of every keypoint on a depth edge (its 5 x 5 readings spreading by more
    /// than `rig.depth_edge_ratio` of its depth), near ones too: for a translating camera, where
    /// a corner made by a silhouette against the background slides along the edge.
    pub fn forget_depth_on_every_edge(&mut self) {
        for i in 0..self.len() {
            if std::mem::take(&mut self.on_depth_edge[i]) {
                self.depth[i] = -1.0;
                self.right_u[i] = -1.0;
            }
        }
    }

    /// Keypoints with a depth reading closer than the close/far threshold.
    pub fn is_close(&self, i: usize, rig: &Rig) -> bool {
        self.depth[i] > 0.0 && (self.depth[i] as f64) < rig.th_depth
    }
}

/// Where a keypoint's depth reading stands against the depth edges around it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum DepthEdge {
    /// No edge within 2 pixels, or the check is off.
    None,
    /// An edge whose two surfaces' disparities differ by more than the stereo chi-square bound
    /// at the keypoint's level: a reading of the wrong surface fails the stereo residual.
    Policed,
    /// An edge the stereo residual cannot police (a far one): a wrong reading fits `u_right`.
    Ambiguous,
}

/// Whether keypoint depth `d` at `(x, y)` sits on a depth edge (the valid readings within 2
/// pixels spread by more than `rig.depth_edge_ratio` x `d`) and whether the stereo residual
/// can police it. On an ambiguous one, a reading of the wrong surface fits `u_right` and stays
/// an inlier, so the keypoint gets no depth. On a policed one (a near silhouette), a wrong
/// reading is rejected as an outlier, and a right one is worth keeping.
fn depth_edge(depth: &DepthView, x: isize, y: isize, d: f32, level: u8, rig: &Rig) -> DepthEdge {
    if rig.depth_edge_ratio <= 0.0 {
        return DepthEdge::None;
    }
    let (lo, hi) = depth_extremes(depth, x, y, d);
    if (hi - lo) as f64 <= rig.depth_edge_ratio * d as f64 {
        return DepthEdge::None;
    }
    let disparity_gap = rig.bf * (1.0 / lo as f64 - 1.0 / hi as f64);
    if disparity_gap.powi(2) < CHI2_STEREO * rig.level_sigma2[level as usize] {
        DepthEdge::Ambiguous
    } else {
        DepthEdge::Policed
    }
}

/// The least and greatest valid readings within 2 pixels of `(x, y)`, and `d`.
fn depth_extremes(depth: &DepthView, x: isize, y: isize, d: f32) -> (f32, f32) {
    let (mut lo, mut hi) = (d, d);
    for yy in (y - 2).max(0)..(y + 3).min(depth.height as isize) {
        for xx in (x - 2).max(0)..(x + 3).min(depth.width as isize) {
            let z = depth.metres[yy as usize * depth.width + xx as usize];
            if z.is_finite() && z > 0.0 {
                (lo, hi) = (lo.min(z), hi.max(z));
            }
        }
    }
    (lo, hi)
}

/// A level-0 keypoint at pixel `(x, y)`, for tests that build frames by hand.
#[cfg(test)]
pub(crate) fn test_keypoint(x: f32, y: f32) -> KeyPoint {
    KeyPoint {
        x,
        y,
        level: 0,
        angle: 0.0,
        response: 1.0,
        size: 31.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::test_rig;

    #[test]
    fn keypoints_past_the_max_feature_depth_have_no_depth() {
        let (width, height) = (64, 48);
        // Left half 3 m away, right half 8 m.
        let metres: Vec<f32> = (0..width * height)
            .map(|i| if i % width < 32 { 3.0 } else { 8.0 })
            .collect();
        let view = DepthView {
            width,
            height,
            metres: &metres,
        };
        let features = || Features {
            keypoints: vec![test_keypoint(30.0, 20.0), test_keypoint(50.0, 20.0)],
            descriptors: vec![[0u8; 32]; 2],
        };
        let all = Frame::new(0, 0.0, features(), view, &test_rig());
        assert_eq!(all.depth, vec![3.0, 8.0], "no limit by default");
        assert!(all.right_u.iter().all(|&r| r > 0.0));
        let cut = Frame::new(0, 0.0, features(), view, &test_rig().with_max_feature_depth(6.0));
        assert_eq!(cut.depth[0], 3.0);
        assert!(
            cut.depth[1] < 0.0 && cut.right_u[1] < 0.0,
            "8 m is past the 6-m limit: monocular"
        );
        let off = Frame::new(0, 0.0, features(), view, &test_rig().with_max_feature_depth(0.0));
        assert_eq!(off.depth, all.depth, "0 is no limit");
    }

    #[test]
    fn keypoints_on_a_far_depth_edge_have_no_depth_when_asked() {
        let (width, height) = (96, 48);
        // Columns 0-39: a near box (1 m) in front of a wall at 2.5 m (columns 40-59); columns
        // 60-95: a far shelf (6 m) in front of a far wall (9 m, from column 80) that slopes
        // gently (1% a pixel) and reads noisily, as a smooth far surface does.
        let metres: Vec<f32> = (0..width * height)
            .map(|i| {
                let (x, y) = (i % width, i / width);
                match x {
                    0..40 => 1.0,
                    40..60 => 2.5,
                    60..80 => 6.0,
                    _ => 9.0 * (1.0 + 0.01 * (x - 80) as f32) + if (x + y) % 2 == 0 { 0.05 } else { -0.05 },
                }
            })
            .collect();
        let view = DepthView {
            width,
            height,
            metres: &metres,
        };
        let xs = [20.0, 39.0, 79.0, 88.0];
        let features = || Features {
            keypoints: xs.iter().map(|&x| test_keypoint(x, 20.0)).collect(),
            descriptors: vec![[0u8; 32]; xs.len()],
        };
        let plain = Frame::new(0, 0.0, features(), view, &test_rig());
        assert!(
            plain.depth.iter().all(|&d| d > 0.0),
            "no check by default: {:?}",
            plain.depth
        );
        let checked = Frame::new(0, 0.0, features(), view, &test_rig().with_depth_edge_ratio(0.1));
        assert_eq!(checked.depth[0], 1.0, "inside the near box");
        assert_eq!(
            checked.depth[1], 1.0,
            "the near silhouette: 1 m against 2.5 m is 24 px of disparity, which the stereo \
             residual rejects when the reading is the wrong surface's, so the depth stays"
        );
        assert!(
            checked.depth[2] < 0.0 && checked.right_u[2] < 0.0,
            "the far silhouette: 6 m against 9 m is 2.2 px, a wrong reading would fit, so none"
        );
        assert_eq!(
            checked.depth[3], plain.depth[3],
            "the sloping, noisy far wall is smooth enough"
        );
        assert!(plain.on_depth_edge.iter().all(|&e| !e), "no check, no edges");
        assert_eq!(
            checked.on_depth_edge,
            vec![false, true, false, false],
            "only the near silhouette is an edge that keeps its depth"
        );
        // A travelling camera forgets the near silhouette's depth too, and nothing else.
        let mut travelling = checked.clone();
        travelling.forget_depth_on_every_edge();
        assert!(
            travelling.depth[1] < 0.0 && travelling.right_u[1] < 0.0,
            "the near silhouette"
        );
        assert_eq!(
            (travelling.depth[0], travelling.depth[3]),
            (checked.depth[0], checked.depth[3]),
            "off the edges"
        );
    }
}
