//! Every frame's pose as ORB-SLAM keeps it: relative to its reference keyframe, so that the
//! trajectory follows the keyframes when their poses are corrected later; composed into
//! camera-to-world poses for the TUM file (`SaveTrajectoryTUM`).

use gy_geom::Se3;

use crate::map::{KeyFrameId, Map};
use crate::tracking::TrackOutcome;

#[derive(Debug, Clone)]
struct Record {
    timestamp: f64,
    map_index: usize,
    /// `(reference, T_frame_reference)`, or the absolute world-to-camera pose when the
    /// reference is unknown.
    relative: Option<(KeyFrameId, Se3)>,
    absolute: Se3,
}

#[derive(Debug, Clone, Default)]
pub struct FramePoses {
    records: Vec<Option<Record>>,
}

impl FramePoses {
    /// Record a tracked frame (untracked frames are counted but have no pose).
    pub fn push(&mut self, timestamp: f64, outcome: &TrackOutcome, map: &Map) {
        let record = outcome.pose.map(|pose| Record {
            timestamp,
            map_index: outcome.map_index,
            relative: outcome
                .reference
                .and_then(|k| map.keyframe_pose(k).map(|p| (k, pose * p.inverse()))),
            absolute: pose,
        });
        self.records.push(record);
    }

    pub fn len(&self) -> usize {
        self.records.len()
    }

    pub fn is_empty(&self) -> bool {
        self.records.is_empty()
    }

    /// `(timestamp, camera-to-world)` of every tracked frame. Frames of the active map
    /// (`active`) follow their reference keyframe's current pose (through its parents where
    /// keyframe culling erased it, as ORB-SLAM's `SaveTrajectoryTUM`); older maps keep the
    /// poses they were tracked with.
    pub fn camera_to_world(&self, map: &Map, active: usize) -> Vec<(f64, Se3)> {
        self.records
            .iter()
            .flatten()
            .map(|r| {
                let tcw = match r.relative {
                    Some((k, rel)) if r.map_index == active => map.keyframe_pose(k).map_or(r.absolute, |p| rel * p),
                    _ => r.absolute,
                };
                (r.timestamp, tcw.inverse())
            })
            .collect()
    }
}
