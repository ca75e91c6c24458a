pub mod bench;
pub mod bench_dense;
pub mod bench_slam;
pub mod bench_slam_spread;
mod bench_slam_spread_plot;
pub mod bench_train;
pub mod cloud;
pub mod demo;
pub mod detect;
pub mod detect_run;
pub mod eval;
pub mod eval_cloud;
pub mod eval_map;
pub mod moving_inliers;
pub mod orb;
pub mod run;
pub mod run_dense;
pub mod run_detections;
pub mod run_still;
pub mod sim;
pub mod train;
pub mod train_plot;
pub mod val;

use std::path::{Path, PathBuf};

/// The files directly in `dir` whose extension (any case) is one of `extensions`, sorted by path
/// so that runs visit images in the same order on every machine.
pub(crate) fn files_with_extensions(dir: &Path, extensions: &[&str]) -> std::io::Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| extensions.contains(&e.to_ascii_lowercase().as_str()))
        })
        .collect();
    files.sort();
    Ok(files)
}
