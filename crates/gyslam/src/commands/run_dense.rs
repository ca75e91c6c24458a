//! The dense mapping slot of `gyslam run`: its options from the command line, and OUT/map/ —
//! cloud.pcd (binary), cloud.ply (colour), octree.bt (OctoMap), grid.pgm + grid.yaml (ROS
//! map_server), grid.png and cloud_top.png (previews).

use std::collections::HashMap;
use std::path::Path;

use anyhow::{Context, Result};
use gy_dense::backproject::{BackProjection, Masking};
use gy_dense::grid::GridOptions;
use gy_dense::preview::{cloud_top_image, grid_image, write_png};
use gy_dense::{DenseOptions, DenseResult, FloorSource};
use gy_geom::Se3;
use gy_slam::Tracker;

use crate::cli::{DenseArgs, DenseMasking};
use crate::exit::BadInput;

impl Default for DenseArgs {
    /// The command line's defaults (for callers that build a run without parsing one).
    fn default() -> Self {
        DenseArgs {
            dense_stride: 4,
            dense_max_depth: None,
            dense_masking: DenseMasking::Box,
            dense_leaf: 0.02,
            octree_res: 0.05,
            grid_min_height: 0.1,
            grid_max_height: 1.1,
            robot_radius: 0.15,
            camera_height: None,
        }
    }
}

/// The mapper's options; `th_depth` (m) is the default depth limit. Bad values are bad input.
pub fn dense_options(args: &DenseArgs, th_depth: f64) -> Result<DenseOptions, BadInput> {
    let positive = |name: &str, v: f64| {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(BadInput(format!("--{name} must be a positive number, got {v}")))
        }
    };
    if args.dense_stride == 0 {
        return Err(BadInput("--dense-stride must be at least 1".into()));
    }
    let max_depth = args.dense_max_depth.unwrap_or(th_depth as f32);
    positive("dense-max-depth", max_depth as f64)?;
    positive("dense-leaf", args.dense_leaf as f64)?;
    positive("octree-res", args.octree_res)?;
    if !(args.grid_min_height.is_finite() && args.grid_max_height.is_finite())
        || args.grid_min_height >= args.grid_max_height
    {
        return Err(BadInput(format!(
            "--grid-min-height ({}) must be below --grid-max-height ({})",
            args.grid_min_height, args.grid_max_height
        )));
    }
    if !(args.robot_radius.is_finite() && args.robot_radius >= 0.0) {
        return Err(BadInput(format!(
            "--robot-radius must be 0 or more, got {}",
            args.robot_radius
        )));
    }
    let floor = match args.camera_height {
        Some(h) => {
            positive("camera-height", h)?;
            FloorSource::CameraHeight(h)
        }
        None => FloorSource::Fitted,
    };
    Ok(DenseOptions {
        back_projection: BackProjection {
            stride: args.dense_stride,
            max_depth,
            masking: match args.dense_masking {
                DenseMasking::Box => Masking::WholeBox,
                DenseMasking::BoxDepth => Masking::BoxDepth,
            },
            ..BackProjection::default()
        },
        cloud_leaf: args.dense_leaf,
        octree_resolution: args.octree_res,
        grid: GridOptions {
            min_height: args.grid_min_height,
            max_height: args.grid_max_height,
            robot_radius: args.robot_radius,
            ..GridOptions::default()
        },
        floor,
        ..DenseOptions::default()
    })
}

/// The active map's keyframe poses (camera-to-world) after local mapping, by keyframe id.
pub fn final_keyframe_poses(tracker: &Tracker) -> HashMap<u32, Se3> {
    tracker
        .map()
        .keyframes()
        .map(|kf| (kf.id.0, kf.pose.inverse()))
        .collect()
}

/// Write OUT/map/; returns the folder.
pub fn write_map(out: &Path, result: &DenseResult, options: &DenseOptions) -> Result<std::path::PathBuf> {
    let dir = out.join("map");
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    gy_dense::write_pcd(dir.join("cloud.pcd"), &result.cloud)?;
    gy_dense::write_ply(dir.join("cloud.ply"), &result.cloud)?;
    result.octree.write_bt(dir.join("octree.bt"))?;
    if let Some(grid) = &result.grid {
        grid.write_map_server(&dir, "grid")?;
        write_png(&grid_image(grid, &result.keyframe_centres), &dir.join("grid.png"))?;
        let top = cloud_top_image(
            &result.cloud,
            &grid.floor,
            options.grid.max_height,
            options.cloud_leaf as f64,
        );
        write_png(&top, &dir.join("cloud_top.png"))?;
    }
    Ok(dir)
}
