//! `--dynamic-filter box-still`: GY-SLAM's box filter, except for boxes whose content has not
//! moved. GY-SLAM drops every feature in a person's box, so scenes of sitting people starve;
//! here each tracked frame's boxes are checked by geometry: the box's depth readings, moved
//! into the frame `LAG` frames earlier with the two tracked poses, must agree with that frame's
//! depth. A box that has agreed [`STILL_CHECKS`] times in a row (a person sitting still, a
//! parked robot) is left unmasked in the next frames (matched by overlap), so its features help
//! tracking; a box that moved is masked again at once.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

use gy_detect::detector::iou;
use gy_geom::{PinholeCamera, Se3};
use gy_slam::motion_check::warp;

/// The earlier frame compared against (frames): a walking person moves ~30 cm in 10 frames at
/// 30 FPS, a seated one a few centimetres.
pub const LAG: usize = 10;
/// A reading agrees when it is within this distance (m) of the earlier frame's.
const AGREE: f64 = 0.03;
/// A box is still when this share of its comparable readings agree...
const STILL_SHARE: f64 = 0.85;
/// ...out of at least this many.
const MIN_READINGS: usize = 40;
/// Boxes of consecutive frames are the same object above this overlap.
const SAME_BOX_IOU: f32 = 0.5;
/// A box is left unmasked only after this many consecutive still checks (one moving check
/// starts the count again): a person who sits still for a moment is not yet scenery.
pub const STILL_CHECKS: usize = 30;

/// One tracked frame: its world-to-camera pose and depth.
struct Past {
    pose: Se3,
    depth: Vec<f32>,
    width: usize,
    height: usize,
}

pub struct StillBoxes {
    camera: PinholeCamera,
    history: VecDeque<Past>,
    /// The boxes found still in the latest tracked frame (shared with the extraction stage).
    pub latest: Arc<Mutex<Vec<[f32; 4]>>>,
    /// Boxes checked, and found still.
    pub checked: usize,
    pub found_still: usize,
    /// The latest frame's boxes with their runs of consecutive still checks.
    tracks: Vec<([f32; 4], usize)>,
    required: usize,
}

impl StillBoxes {
    pub fn new(camera: PinholeCamera) -> StillBoxes {
        StillBoxes {
            camera,
            history: VecDeque::new(),
            latest: Arc::new(Mutex::new(Vec::new())),
            checked: 0,
            found_still: 0,
            tracks: Vec::new(),
            required: STILL_CHECKS,
        }
    }

    /// After tracking a frame: classify its boxes against the frame `LAG` tracked frames
    /// earlier, and remember it. An untracked frame clears what is known.
    pub fn observe(&mut self, pose: Option<Se3>, depth: &[f32], (width, height): (usize, usize), boxes: &[[f32; 4]]) {
        let Some(pose) = pose else {
            self.history.clear();
            self.tracks.clear();
            self.set(Vec::new());
            return;
        };
        if self.history.len() >= LAG {
            let old = &self.history[0];
            let tracks: Vec<([f32; 4], usize)> = boxes
                .iter()
                .map(|b| {
                    let before = self
                        .tracks
                        .iter()
                        .filter(|(t, _)| iou(b, t) > SAME_BOX_IOU)
                        .map(|&(_, run)| run)
                        .max()
                        .unwrap_or(0);
                    let run = if self.is_still(b, &pose, depth, width, old) {
                        before + 1
                    } else {
                        0
                    };
                    (*b, run)
                })
                .collect();
            let still: Vec<[f32; 4]> = tracks
                .iter()
                .filter(|(_, run)| *run >= self.required)
                .map(|(b, _)| *b)
                .collect();
            self.checked += boxes.len();
            self.found_still += still.len();
            self.tracks = tracks;
            self.set(still);
        }
        self.history.push_back(Past {
            pose,
            depth: depth.to_vec(),
            width,
            height,
        });
        while self.history.len() > LAG {
            self.history.pop_front();
        }
    }

    fn set(&self, still: Vec<[f32; 4]>) {
        *self.latest.lock().unwrap_or_else(|p| p.into_inner()) = still;
    }

    fn is_still(&self, b: &[f32; 4], pose: &Se3, depth: &[f32], width: usize, old: &Past) -> bool {
        let to_old = old.pose * pose.inverse();
        let (x0, y0) = (b[0].max(0.0) as usize, b[1].max(0.0) as usize);
        let height = depth.len() / width.max(1);
        let (x1, y1) = (
            (b[2].max(0.0) as usize).min(width),
            (b[3].max(0.0) as usize).min(height),
        );
        let (mut agree, mut total) = (0usize, 0usize);
        for y in (y0..y1).step_by(4) {
            for x in (x0..x1).step_by(4) {
                let z = depth[y * width + x];
                if !(z.is_finite() && z > 0.0) {
                    continue;
                }
                let p = self.camera.undistort_pixel(x as f64, y as f64);
                let Some((uv, z_then)) = warp(&self.camera, &to_old, (p.x, p.y), z as f64) else {
                    continue;
                };
                let (u, v) = (uv.x.round(), uv.y.round());
                if u < 0.0 || v < 0.0 || u as usize >= old.width || v as usize >= old.height {
                    continue;
                }
                let z_old = old.depth[v as usize * old.width + u as usize];
                if !(z_old.is_finite() && z_old > 0.0) {
                    continue;
                }
                total += 1;
                agree += ((z_old as f64 - z_then).abs() <= AGREE) as usize;
            }
        }
        total >= MIN_READINGS && agree as f64 >= STILL_SHARE * total as f64
    }
}

/// The boxes still to mask: those that do not overlap a box found still.
pub fn moving_boxes(boxes: &[[f32; 4]], still: &[[f32; 4]]) -> Vec<[f32; 4]> {
    boxes
        .iter()
        .copied()
        .filter(|b| !still.iter().any(|s| iou(b, s) > SAME_BOX_IOU))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use gy_geom::Distortion;
    use nalgebra::{Translation3, UnitQuaternion};

    fn camera() -> PinholeCamera {
        PinholeCamera {
            fx: 100.0,
            fy: 100.0,
            cx: 40.0,
            cy: 30.0,
            width: 80,
            height: 60,
            distortion: Distortion::default(),
        }
    }

    /// A wall at z = 3 (world) and a block at z = 1.5 in x 20..40 (pixels of the first camera);
    /// `shift` moves the block sideways (m). The camera moves sideways by `cam` (m).
    fn depth(cam: f64, shift: f64) -> Vec<f32> {
        let c = camera();
        let mut d = vec![0.0f32; 80 * 60];
        for y in 0..60 {
            for x in 0..80 {
                let dir_x = (x as f64 - c.cx) / c.fx;
                // Ray x(z) = cam + dir_x * z; the block spans world x -0.3+shift..-0.05+shift.
                let bx = cam + dir_x * 1.5;
                let on_block = bx >= -0.3 + shift && bx <= -0.05 + shift;
                d[y * 80 + x] = if on_block { 1.5 } else { 3.0 };
            }
        }
        d
    }

    fn pose(cam: f64) -> Se3 {
        // World-to-camera of a camera at world x = cam.
        Se3::from_parts(Translation3::new(-cam, 0.0, 0.0), UnitQuaternion::identity())
    }

    #[test]
    fn a_block_that_stays_is_still_one_that_moves_is_not() {
        let boxes = [[15.0, 0.0, 40.0, 60.0]];
        for (shift_per_frame, expect_still) in [(0.0, true), (0.02, false)] {
            let mut s = StillBoxes::new(camera());
            for i in 0..LAG + STILL_CHECKS {
                let cam = 0.01 * i as f64;
                let d = depth(cam, shift_per_frame * i as f64);
                s.observe(Some(pose(cam)), &d, (80, 60), &boxes);
            }
            let still = s.latest.lock().unwrap().clone();
            assert_eq!(!still.is_empty(), expect_still, "shift {shift_per_frame} m/frame");
        }
        assert_eq!(moving_boxes(&boxes, &boxes), Vec::<[f32; 4]>::new());
        assert_eq!(moving_boxes(&boxes, &[[60.0, 0.0, 80.0, 60.0]]), boxes.to_vec());
    }
}
