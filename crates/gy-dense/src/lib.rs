//! Dense mapping for gyslam: from keyframes (pose, colour, depth, dynamic boxes) to a purely
//! static point cloud, an occupancy octree and a 2D occupancy grid for navigation, in the
//! files robotics tools read (PCD/PLY for PCL, Open3D and CloudCompare; OctoMap `.bt` for
//! octovis and octomap_server; PGM + YAML for ROS map_server and nav2).

pub mod backproject;
pub mod cloud;
pub mod compare;
pub mod dynamic;
pub mod error;
pub mod floor;
pub mod grid;
mod lzf;
pub mod mapper;
pub mod octree;
pub mod pcd;
pub mod ply;
pub mod preview;
pub mod sor;
pub mod voxel;

pub use cloud::PointCloud;
pub use error::{DenseError, Result};
pub use mapper::{DenseMap, DenseMapper, DenseOptions, DenseResult, DenseStats, FloorSource, KeyframeInput};
pub use octree::{OcTree, OccupancyModel};
pub use pcd::{read_pcd, write_pcd};
pub use ply::{read_ply, write_ply};
pub use sor::{sor_inliers, statistical_outlier_removal};
pub use voxel::voxel_grid;

/// Read a cloud by its extension: `.pcd` or `.ply`.
pub fn read_cloud(path: impl AsRef<std::path::Path>) -> Result<PointCloud> {
    let path = path.as_ref();
    match extension(path).as_str() {
        "pcd" => read_pcd(path),
        "ply" => read_ply(path),
        other => Err(DenseError::format(
            path,
            format!("unknown cloud extension '{other}' (pcd, ply)"),
        )),
    }
}

/// Write a cloud by its extension: `.pcd` (binary) or `.ply` (binary little-endian).
pub fn write_cloud(path: impl AsRef<std::path::Path>, cloud: &PointCloud) -> Result<()> {
    let path = path.as_ref();
    match extension(path).as_str() {
        "pcd" => write_pcd(path, cloud),
        "ply" => write_ply(path, cloud),
        other => Err(DenseError::format(
            path,
            format!("unknown cloud extension '{other}' (pcd, ply)"),
        )),
    }
}

fn extension(path: &std::path::Path) -> String {
    path.extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase()
}
