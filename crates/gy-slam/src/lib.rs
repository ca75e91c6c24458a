//! gy-slam: the RGB-D SLAM core of gyslam, after ORB-SLAM3 (Campos et al., 2021).
//!
//! - [`Rig`]: the RGB-D camera as tracking sees it (virtual stereo baseline, close/far depth).
//! - [`Frame`]: one image's ORB features, depths, search grid and matched map points.
//! - [`Map`]: keyframes and map points by id, covisibility graph, spanning tree.
//! - [`Tracker`]: motion model / reference keyframe / local map tracking, pose optimisation,
//!   keyframe decision, recovery and new maps when lost.
//! - [`MotionCheck`]: keypoints on moving objects found by depth against an earlier frame.
//! - [`LocalMapping`]: keyframe insertion, point and keyframe culling.
//! - [`Trajectory`](trajectory::FramePoses): every frame's pose, relative to its reference
//!   keyframe as ORB-SLAM stores it, for the TUM trajectory file.

pub mod frame;
pub mod fusion;
pub mod local_mapping;
pub mod map;
pub mod mapper;
pub mod motion_check;
pub mod optimize;
pub mod relocalisation;
pub mod rig;
pub mod search;
pub mod tracking;
pub mod trajectory;
pub mod triangulation;

pub use frame::{DepthView, Frame};
pub use local_mapping::{LocalMapping, LocalMappingOptions};
pub use map::{KeyFrame, KeyFrameId, Map, MapPoint, MapPointId};
pub use mapper::{Mapper, MappingStats, SharedMap};
pub use motion_check::{MotionCheck, MotionCheckParams};
pub use rig::Rig;
pub use tracking::{MovedKeyFrameRule, TrackOutcome, TrackState, Tracker, TrackingParams};
pub use trajectory::FramePoses;
