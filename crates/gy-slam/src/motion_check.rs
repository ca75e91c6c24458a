//! Geometric motion check of keypoints: features on things that move without a detector box
//! (a missed person, a pushed trolley) are found by depth, not by class.
//!
//! A tracked frame's keypoint with depth is moved, with the two tracked poses, into a frame
//! [`MotionCheckParams::lag`] tracked frames earlier. If the point now lies clearly *in front of*
//! everything that frame saw around the same pixel, something arrived there in between: the
//! keypoint is on a moving object. The test is one-sided on purpose: a point *behind* the
//! earlier depth is background that a mover uncovered (or an occlusion by the camera's own
//! motion), which is static and must stay. Comparing against the nearest reading of a small
//! neighbourhood keeps static depth edges (where a pixel of pose error swaps foreground and
//! background) from looking like arrivals.
//!
//! Keypoints inside a dynamic box (those a depth-separated mask let through: background
//! beside a person, a chair) are held to the stricter two-sided test: they count as static only
//! where their depth agrees with the earlier frame's, so a seated person's slowly moving arm
//! is left out while the desk behind it stays.
//!
//! The check needs the depth images of the last `lag` tracked frames (one copy each); it runs
//! after the frame's pose is known and before the keyframe decision, so flagged keypoints
//! neither constrain the pose nor become map points.

use std::collections::VecDeque;

use gy_geom::{PinholeCamera, Se3};
use nalgebra::{Point3, Vector2};

use crate::frame::{DepthView, Frame};

/// Tunables of the motion check.
#[derive(Debug, Clone, Copy)]
pub struct MotionCheckParams {
    /// Tracked frames between the two compared depth images: a walking person moves ~60 cm in
    /// 20 frames at 30 FPS, far more than depth noise, a seated one's arm several centimetres.
    /// (On the simulator suite 20 was better than 5, 10, 15 and 30.)
    pub lag: usize,
    /// A point is an arrival when it is this much closer than the earlier depth (m)...
    pub min_margin: f64,
    /// ...or this share of its depth, if more (depth noise grows with distance).
    pub relative_margin: f64,
    /// Half size of the neighbourhood whose nearest earlier reading is compared (pixels).
    pub radius: usize,
}

impl Default for MotionCheckParams {
    fn default() -> Self {
        MotionCheckParams {
            lag: 20,
            min_margin: 0.05,
            relative_margin: 0.03,
            radius: 2,
        }
    }
}

/// A past tracked frame: world-to-camera pose and depth in metres.
struct PastDepth {
    pose: Se3,
    width: usize,
    height: usize,
    metres: Vec<f32>,
}

/// The depth history and the check itself.
pub struct MotionCheck {
    params: MotionCheckParams,
    camera: PinholeCamera,
    history: VecDeque<PastDepth>,
}

impl MotionCheck {
    pub fn new(camera: PinholeCamera, params: MotionCheckParams) -> MotionCheck {
        MotionCheck {
            params,
            camera,
            history: VecDeque::new(),
        }
    }

    pub fn params(&self) -> &MotionCheckParams {
        &self.params
    }

    /// Whether a full `lag` of history is there to compare against.
    pub fn ready(&self) -> bool {
        self.history.len() >= self.params.lag.max(1)
    }

    /// Which keypoints of `frame` (tracked at world-to-camera `pose`) are on moving objects.
    /// Outside the frame's dynamic boxes: those that arrived in front of what the frame `lag`
    /// tracked frames earlier saw. Inside a box (where a depth-separated mask kept them):
    /// all but those whose depth agrees with that frame's within the margin, so only static
    /// things in a box are kept. Until the history is full nothing outside boxes is flagged and
    /// everything inside is.
    pub fn moved(&self, frame: &Frame, pose: &Se3) -> Vec<bool> {
        let in_box = |i: usize| {
            let k = &frame.keypoints[i];
            frame
                .boxes
                .iter()
                .any(|b| k.x >= b[0] && k.x <= b[2] && k.y >= b[1] && k.y <= b[3])
        };
        let mut moved: Vec<bool> = (0..frame.len()).map(in_box).collect();
        if !self.ready() {
            return moved;
        }
        let old = &self.history[0];
        let to_old = old.pose * pose.inverse();
        for (i, flag) in moved.iter_mut().enumerate() {
            let suspect = *flag;
            let z = frame.depth[i];
            if z <= 0.0 {
                continue;
            }
            let (u, v) = frame.positions[i];
            // The point's pixel and depth as the earlier camera saw it, were it static.
            let Some((uv, z_then)) = warp(&self.camera, &to_old, (u as f64, v as f64), z as f64) else {
                continue;
            };
            let margin = self.params.min_margin.max(self.params.relative_margin * z_then);
            let r = self.params.radius;
            *flag = if suspect {
                !readings(old, uv.x, uv.y, r).any(|d| (d as f64 - z_then).abs() <= margin)
            } else {
                readings(old, uv.x, uv.y, r)
                    .min_by(f32::total_cmp)
                    .is_some_and(|nearest| z_then < nearest as f64 - margin)
            };
        }
        moved
    }

    /// Remember a tracked frame's depth; the oldest beyond `lag` is dropped.
    pub fn push(&mut self, pose: Se3, depth: DepthView) {
        let lag = self.params.lag.max(1);
        let mut past = if self.history.len() >= lag {
            self.history.pop_front().expect("a full history")
        } else {
            PastDepth {
                pose,
                width: 0,
                height: 0,
                metres: Vec::new(),
            }
        };
        past.pose = pose;
        past.width = depth.width;
        past.height = depth.height;
        past.metres.clear();
        past.metres.extend_from_slice(depth.metres);
        self.history.push_back(past);
    }

    /// Forget the history (tracking was lost: the poses no longer relate).
    pub fn clear(&mut self) {
        self.history.clear();
    }
}

/// An undistorted pixel `(u, v)` with depth `z`, moved by `to_other` (camera to camera) into
/// another view of the same camera: its pixel there and its depth in that camera; `None` when
/// it lands behind that camera. (Also `box-still`'s box check.)
pub fn warp(camera: &PinholeCamera, to_other: &Se3, (u, v): (f64, f64), z: f64) -> Option<(Vector2<f64>, f64)> {
    let q = to_other * Point3::from(camera.unproject_undistorted(u, v, z));
    camera.project(&q.coords).map(|uv| (uv, q.z))
}

/// The valid readings in the (2r+1)-square around the pixel nearest to (u, v) (a distorted
/// camera's pixels are close enough at this scale); none outside the image.
fn readings(depth: &PastDepth, u: f64, v: f64, r: usize) -> impl Iterator<Item = f32> + '_ {
    let (x, y) = (u.round(), v.round());
    let inside = x >= 0.0 && y >= 0.0 && (x as usize) < depth.width && (y as usize) < depth.height;
    let (x, y) = if inside { (x as usize, y as usize) } else { (0, 0) };
    let (x0, x1) = (x.saturating_sub(r), (x + r).min(depth.width.saturating_sub(1)));
    let (y0, y1) = (y.saturating_sub(r), (y + r).min(depth.height.saturating_sub(1)));
    let rows = if inside { y0..y1 + 1 } else { 0..0 };
    rows.flat_map(move |yy| {
        depth.metres[yy * depth.width + x0..=yy * depth.width + x1]
            .iter()
            .copied()
    })
    .filter(|d| d.is_finite() && *d > 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::test_keypoint;
    use crate::rig::Rig;
    use gy_geom::Distortion;
    use gy_orb::Features;
    use nalgebra::{Translation3, UnitQuaternion};

    const W: usize = 80;
    const H: usize = 60;

    fn camera() -> PinholeCamera {
        PinholeCamera {
            fx: 100.0,
            fy: 100.0,
            cx: 40.0,
            cy: 30.0,
            width: W as u32,
            height: H as u32,
            distortion: Distortion::default(),
        }
    }

    /// A wall at z = 3 (world) and a 0.25 m wide block at z = 1.5 whose left edge is at world
    /// x = `block_x`, seen by a camera at world x = `cam` looking along +z.
    fn depth(cam: f64, block_x: f64) -> Vec<f32> {
        let c = camera();
        let mut d = vec![3.0f32; W * H];
        for y in 0..H {
            for x in 0..W {
                let bx = cam + (x as f64 - c.cx) / c.fx * 1.5;
                if bx >= block_x && bx <= block_x + 0.25 {
                    d[y * W + x] = 1.5;
                }
            }
        }
        d
    }

    fn pose(cam: f64) -> Se3 {
        Se3::from_parts(Translation3::new(-cam, 0.0, 0.0), UnitQuaternion::identity())
    }

    /// A frame with one keypoint per listed pixel, depth read from `d`.
    fn frame(pixels: &[(f32, f32)], d: &[f32]) -> Frame {
        let rig = Rig::new(camera(), 40.0, 40.0, 1.2, 8);
        let keypoints = pixels.iter().map(|&(x, y)| test_keypoint(x, y)).collect::<Vec<_>>();
        let descriptors = vec![[0u8; 32]; keypoints.len()];
        let view = DepthView {
            width: W,
            height: H,
            metres: d,
        };
        Frame::new(0, 0.0, Features { keypoints, descriptors }, view, &rig)
    }

    #[test]
    fn a_block_that_arrived_is_moved_the_wall_it_uncovered_and_a_still_block_are_not() {
        let params = MotionCheckParams {
            lag: 3,
            ..MotionCheckParams::default()
        };
        // The camera moves 1 cm per frame to the right in both runs; the block either stays
        // (left edge at world x -0.3) or moves 8 cm per frame to the right.
        for (speed, expect_block_moved) in [(0.0, false), (0.08, true)] {
            let mut check = MotionCheck::new(camera(), params);
            let mut last = None;
            for i in 0..=params.lag {
                let cam = 0.01 * i as f64;
                let d = depth(cam, -0.3 + speed * i as f64);
                if i == params.lag {
                    last = Some((cam, d));
                    break;
                }
                let view = DepthView {
                    width: W,
                    height: H,
                    metres: &d,
                };
                check.push(pose(cam), view);
            }
            let (cam, d) = last.expect("the last frame");
            // The block's right part (now at world x ~ -0.3 + 3 speed + 0.2), a wall pixel
            // far from the block, and (moving run) the wall just uncovered at the block's old
            // left edge.
            let block_right = (-0.3 + 3.0 * speed + 0.2 - cam) / 1.5 * 100.0 + 40.0;
            let uncovered = (-0.25 - cam) / 3.0 * 100.0 + 40.0;
            let pixels = [(block_right as f32, 30.0), (75.0, 30.0), (uncovered as f32, 30.0)];
            let f = frame(&pixels, &d);
            assert!(f.depth[0] < 2.0, "keypoint 0 is on the block");
            let moved = check.moved(&f, &pose(cam));
            assert_eq!(moved[0], expect_block_moved, "the block at speed {speed}");
            assert!(!moved[1], "the wall far from the block");
            assert!(!moved[2], "the wall where the block was (uncovered, behind)");
        }
    }

    #[test]
    fn inside_a_box_only_what_agrees_with_the_earlier_depth_is_static() {
        let params = MotionCheckParams {
            lag: 2,
            ..MotionCheckParams::default()
        };
        // A still camera; the block moves 3 cm per frame to the right, 6 cm over the lag.
        let mut check = MotionCheck::new(camera(), params);
        for i in 0..params.lag {
            let d = depth(0.0, -0.3 + 0.03 * i as f64);
            let view = DepthView {
                width: W,
                height: H,
                metres: &d,
            };
            check.push(pose(0.0), view);
        }
        let d = depth(0.0, -0.3 + 0.03 * params.lag as f64);
        // Block pixels span x = 40 + 100 bx / 1.5: 20..36.7 then, 24..40.7 now. Keypoints: the
        // wall inside the box (x 60), the block's middle (x 32: the block was there), the wall
        // the block uncovered (x 23: behind the block's earlier depth, which the one-sided test
        // outside boxes lets pass, but it does not agree), the wall outside the box (x 75).
        let mut f = frame(&[(60.0, 30.0), (32.0, 30.0), (23.0, 30.0), (75.0, 30.0)], &d);
        f.boxes = vec![[15.0, 0.0, 65.0, 60.0]];
        assert!(f.depth[2] > 2.0 && f.depth[1] < 2.0, "{:?}", f.depth);
        let moved = check.moved(&f, &pose(0.0));
        assert_eq!(moved, vec![false, false, true, false]);
        // Out of the box, the uncovered wall is static background.
        f.boxes.clear();
        assert!(!check.moved(&f, &pose(0.0))[2]);
        f.boxes = vec![[15.0, 0.0, 65.0, 60.0]];
        // Without history, everything in the box counts as moving, nothing outside.
        let fresh = MotionCheck::new(camera(), params);
        assert_eq!(fresh.moved(&f, &pose(0.0)), vec![true, true, true, false]);
    }

    #[test]
    fn nothing_is_flagged_before_the_history_is_full_and_after_a_clear() {
        let d = depth(0.0, 0.0);
        let view = DepthView {
            width: W,
            height: H,
            metres: &d,
        };
        let mut check = MotionCheck::new(camera(), MotionCheckParams::default());
        let f = frame(&[(40.0, 30.0)], &d);
        assert_eq!(check.moved(&f, &pose(0.0)), vec![false]);
        for _ in 0..check.params().lag {
            check.push(pose(0.0), view);
        }
        assert!(check.ready());
        check.clear();
        assert!(!check.ready());
    }
}
