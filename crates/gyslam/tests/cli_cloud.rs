//! `gyslam cloud sor|voxel|info` against PCL's own tools (pcl_outlier_removal,
//! pcl_voxel_grid from Debian's pcl-tools; .ci/run installs them) on the same seeded cloud,
//! and bad input. The PCL comparisons are skipped, with a message, where the tools are absent.

use std::path::Path;
use std::process::Command;

use gy_dense::{read_pcd, write_pcd, PointCloud};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn gyslam(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_gyslam"))
        .args(args)
        .output()
        .expect("gyslam runs")
}

/// Three noisy planes of a room corner, a box, and uniform outliers; seeded, so the cloud is
/// the same on every machine.
fn room_cloud() -> PointCloud {
    let mut rng = ChaCha8Rng::seed_from_u64(12345);
    let mut next = || rng.gen::<f32>();
    let mut cloud = PointCloud::colored();
    for i in 0..60000 {
        let (u, v, n) = (next() * 4.0, next() * 3.0, (next() - 0.5) * 0.01);
        let p = match i % 4 {
            0 => [u, v, n],
            1 => [u, n, v],
            2 => [n, u * 0.75, v],
            _ => [
                1.0 + next() * 0.4,
                1.0 + next() * 0.4,
                if i % 8 == 3 { 0.5 } else { 0.1 + next() * 0.4 },
            ],
        };
        cloud.push(p, [(u * 60.0) as u8, (v * 80.0) as u8, 128]);
    }
    for _ in 0..600 {
        cloud.push([next() * 4.0, next() * 3.0, next() * 3.0], [255, 0, 0]);
    }
    cloud
}

fn pcl_tool(name: &str) -> bool {
    let present = Command::new(name).arg("-h").output().is_ok();
    if !present {
        eprintln!("skipped: {name} not installed (apt-get install pcl-tools)");
    }
    present
}

fn points_of(path: &Path) -> usize {
    let out = gyslam(&["cloud", "info", path.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    v["points"].as_u64().unwrap() as usize
}

fn close(ours: usize, theirs: usize) -> bool {
    (ours as f64 - theirs as f64).abs() <= 0.005 * theirs as f64
}

#[test]
fn sor_keeps_the_points_pcl_keeps() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("room.pcd");
    write_pcd(&input, &room_cloud()).unwrap();
    let ours = dir.path().join("ours.pcd");
    let out = gyslam(&[
        "cloud",
        "sor",
        input.to_str().unwrap(),
        ours.to_str().unwrap(),
        "--mean-k",
        "50",
        "--std-mul",
        "1.0",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let kept = read_pcd(&ours).unwrap();
    assert!(kept.len() < 60600 && kept.len() > 50000, "{}", kept.len());
    // A negative multiplier is PCL's too: a threshold below the mean keeps fewer points.
    let strict = dir.path().join("strict.pcd");
    let out = gyslam(&[
        "cloud",
        "sor",
        input.to_str().unwrap(),
        strict.to_str().unwrap(),
        "--std-mul",
        "-0.5",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(read_pcd(&strict).unwrap().len() < kept.len());
    if !pcl_tool("pcl_outlier_removal") {
        return;
    }
    let theirs = dir.path().join("pcl.pcd");
    let status = Command::new("pcl_outlier_removal")
        .args([input.to_str().unwrap(), theirs.to_str().unwrap()])
        .args(["-method", "statistical", "-mean_k", "50", "-std_dev_mul", "1.0"])
        .output()
        .unwrap();
    assert!(status.status.success());
    // PCL writes binary_compressed: reading it is part of the check.
    let pcl = points_of(&theirs);
    assert!(close(kept.len(), pcl), "ours {} vs PCL {pcl}", kept.len());
}

#[test]
fn voxel_grid_gives_pcls_voxels() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("room.pcd");
    write_pcd(&input, &room_cloud()).unwrap();
    let ours = dir.path().join("ours.ply");
    let out = gyslam(&[
        "cloud",
        "voxel",
        input.to_str().unwrap(),
        ours.to_str().unwrap(),
        "--leaf",
        "0.05",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let mine = gy_dense::read_ply(&ours).unwrap();
    if !pcl_tool("pcl_voxel_grid") {
        return;
    }
    let theirs = dir.path().join("pcl.pcd");
    let status = Command::new("pcl_voxel_grid")
        .args([
            input.to_str().unwrap(),
            theirs.to_str().unwrap(),
            "-leaf",
            "0.05,0.05,0.05",
        ])
        .output()
        .unwrap();
    assert!(status.status.success());
    let pcl = read_pcd(&theirs).unwrap();
    assert!(close(mine.len(), pcl.len()), "ours {} vs PCL {}", mine.len(), pcl.len());
    // Same voxels in the same order: centroids agree to float rounding.
    if mine.len() == pcl.len() {
        for (a, b) in mine.points.iter().zip(&pcl.points) {
            assert!((0..3).all(|k| (a[k] - b[k]).abs() < 1e-5), "{a:?} vs {b:?}");
        }
    }
}

#[test]
fn bad_clouds_are_reported_with_exit_code_2() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("cut.pcd");
    let bytes = gy_dense::pcd::pcd_bytes(&room_cloud());
    std::fs::write(&input, &bytes[..bytes.len() / 2]).unwrap();
    let out_path = dir.path().join("o.pcd");
    let out = gyslam(&["cloud", "voxel", input.to_str().unwrap(), out_path.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("cut.pcd") && err.contains("truncated"), "{err}");
    let empty = dir.path().join("empty.pcd");
    write_pcd(&empty, &PointCloud::new()).unwrap();
    let out = gyslam(&["cloud", "sor", empty.to_str().unwrap(), out_path.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("at least 2 finite points"));
    let out = gyslam(&[
        "cloud",
        "voxel",
        input.to_str().unwrap(),
        out_path.to_str().unwrap(),
        "--leaf",
        "a,b",
    ]);
    assert_eq!(out.status.code(), Some(2));
    let out = gyslam(&["cloud", "info", dir.path().join("x.xyz").to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));

    // NaN points (as organised PCL clouds carry) are dropped; a cloud of nothing else is bad input.
    let mut cloud = room_cloud();
    let finite = cloud.len();
    cloud.push([f32::NAN, 0.0, 0.0], [0, 0, 0]);
    cloud.push([1.0, f32::INFINITY, 0.0], [0, 0, 0]);
    let with_nan = dir.path().join("nan.pcd");
    write_pcd(&with_nan, &cloud).unwrap();
    for tool in ["sor", "voxel"] {
        let out = gyslam(&["cloud", tool, with_nan.to_str().unwrap(), out_path.to_str().unwrap()]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let kept = read_pcd(&out_path).unwrap();
        assert!(kept.points.iter().all(|p| p.iter().all(|v| v.is_finite())));
        assert!(kept.len() < finite);
    }
    let only_nan = dir.path().join("only_nan.pcd");
    write_pcd(&only_nan, &PointCloud::from_points(vec![[f32::NAN; 3]; 10])).unwrap();
    for tool in ["sor", "voxel"] {
        let out = gyslam(&["cloud", tool, only_nan.to_str().unwrap(), out_path.to_str().unwrap()]);
        assert_eq!(
            out.status.code(),
            Some(2),
            "{tool}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(String::from_utf8_lossy(&out.stderr).contains("only_nan.pcd"));
    }
}
