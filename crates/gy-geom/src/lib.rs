//! Rigid-body geometry shared by every gyslam crate.
//!
//! Poses are `nalgebra::Isometry3<f64>` (unit quaternion + translation), called [`Se3`] here.
//! The convention everywhere in gyslam is the one of TUM RGB-D and ORB-SLAM3's
//! `SaveTrajectoryTUM`: a pose maps camera coordinates into world coordinates (camera-to-world).

mod camera;
mod pnp;
mod rotation;
mod sim3;
mod umeyama;

pub use camera::{Distortion, PinholeCamera};
pub use pnp::epnp;
pub use rotation::{rotation_angle, rotation_angle_of_matrix};
pub use sim3::Sim3;
pub use umeyama::{umeyama_alignment, GeometryError};

/// A rigid transformation (rotation + translation).
pub type Se3 = nalgebra::Isometry3<f64>;
/// A 3-vector of `f64`.
pub type Vec3 = nalgebra::Vector3<f64>;
/// A 3x3 matrix of `f64`.
pub type Mat3 = nalgebra::Matrix3<f64>;
