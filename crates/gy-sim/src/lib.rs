//! gy-sim: a synthetic dynamic RGB-D benchmark with exact ground truth.
//!
//! A small z-buffer rasteriser renders procedurally textured scenes (an office-like room, a
//! plant-factory aisle) with articulated people (most in striped, plaid, checked or printed
//! shirts, which give ORB corners as real clothes do), transport robots and packages, from camera
//! motions that mimic the TUM RGB-D recordings and the GY-SLAM transport robot. Output is a TUM
//! RGB-D folder (rgb/, depth/, lists, ground truth at 100 Hz, ORB-SLAM3 settings) plus YOLO
//! labels, instance masks and the static scene as a point cloud.
//!
//! SLAM code never reads this crate: only the files it writes.

pub mod agents;
pub mod camera_motion;
pub mod dataset;
pub mod labels;
pub mod mesh;
pub mod raster;
pub mod render;
pub mod scene;
pub mod sensor;
pub mod sequence;
pub mod texture;

pub use dataset::{write_detection_dataset, DatasetSpec, DEFAULT_WORLDS};
pub use sensor::DepthModel;
pub use sequence::{write_sequence, AgentsKind, CameraKind, SceneKind, SimConfig};
pub use texture::TextureFilter;

/// YOLO class ids of the benchmark (and of the GY detector).
pub const CLASS_PERSON: u8 = 0;
pub const CLASS_ROBOT: u8 = 1;
pub const CLASS_PACKAGE: u8 = 2;
/// Class names in id order.
pub const CLASS_NAMES: [&str; 3] = ["person", "robot", "package"];

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("{}: {source}", path.display())]
    Write {
        path: std::path::PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: {source}", path.display())]
    Image {
        path: std::path::PathBuf,
        #[source]
        source: image::ImageError,
    },
    #[error("invalid simulator option: {0}")]
    Invalid(String),
}
