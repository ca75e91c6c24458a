//! Dataset input and output for gyslam.
//!
//! - [`trajectory`]: TUM trajectory files (`timestamp tx ty tz qx qy qz qw`), read and written at
//!   full precision.
//! - [`file_list`]: TUM `rgb.txt` / `depth.txt` lists and their association, exactly like the
//!   benchmark's own `associate.py`.
//! - [`sequence`]: a TUM RGB-D sequence folder, iterated frame by frame (lazily).
//! - [`depth`]: 16-bit depth images with a depth factor.
//! - [`settings`]: ORB-SLAM2 and ORB-SLAM3 (v1.0) settings files, and the TUM1/2/3 presets.

mod error;
mod text;

pub mod depth;
pub mod file_list;
pub mod opencv_yaml;
pub mod sequence;
pub mod settings;
pub mod trajectory;

pub use depth::DepthImage;
pub use error::IoError;
pub use sequence::{Frame, FrameRef, Frames, SequenceOptions, TumSequence};
pub use settings::{
    DetectorPrecision, DetectorSettings, KeyFrameSettings, OrbExtractorSettings, Settings, SettingsFormat,
};
pub use trajectory::{StampOrder, Trajectory};

pub type Result<T, E = IoError> = std::result::Result<T, E>;
