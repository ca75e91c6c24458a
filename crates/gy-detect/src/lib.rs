//! YOLOv5-family detectors for gyslam: the GY network of GY-SLAM (YOLOv5s with a GhostNet
//! backbone, CoordConv in the FPN, CARAFE up-sampling and SE attention; classes person, robot,
//! package) and its ablations, described by YOLOv5-style model YAML.
//!
//! This crate knows nothing of SLAM: it turns images into boxes. So far it holds the model
//! description ([`config`]), the architecture built from it ([`arch`], as yolov5's
//! `parse_model` builds it) and exact complexity figures ([`complexity`], as yolov5's
//! `model_info` reports them).

pub mod arch;
pub mod complexity;
pub mod config;
pub mod detector;
pub mod device;
pub mod loss;
pub mod metrics;
pub mod nn;
pub mod shipped;
pub mod train;
pub mod yolo_files;

pub use arch::{Architecture, LayerSpec, ModuleSpec};
pub use complexity::{complexity, Complexity};
pub use config::{ModelConfig, SHIPPED_MODELS};
pub use detector::{DetectOptions, Detection, Detector, YoloDetector};

#[derive(Debug, thiserror::Error)]
pub enum DetectError {
    #[error("{source_name}: {message}")]
    Config { source_name: String, message: String },
    #[error("{0}: no such model file, and not a shipped model ({shipped})", shipped = SHIPPED_MODELS.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", "))]
    UnknownModel(String),
}
