//! The dense mapping outputs of `gyslam run` (OUT/map/): a static cloud without ghosts of the
//! walking people, files that our readers and the real tools (OctoMap's, PCL's) read, a floor
//! where the simulator put it, and bad input. Tool checks are skipped, with a message, where
//! the tools are absent (.ci/run installs them).

use std::path::Path;
use std::process::{Command, Output};

fn gyslam(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gyslam"))
        .args(args)
        .output()
        .expect("gyslam runs")
}

fn ok(out: &Output) {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

fn tool(name: &str) -> bool {
    let present = Command::new(name).output().is_ok();
    if !present {
        eprintln!("skipped: {name} not installed (apt-get install octomap-tools pcl-tools)");
    }
    present
}

fn simulate_walking(dir: &Path, frames: usize) {
    ok(&gyslam(&[
        "sim",
        "--camera",
        "xyz",
        "--agents",
        "walking",
        "--frames",
        &frames.to_string(),
        "--seed",
        "4",
        "--out",
        dir.to_str().unwrap(),
    ]));
}

/// `gyslam run --sequence SEQ --out OUT --sequential EXTRA...`.
fn run_output(seq: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "run",
        "--sequence",
        seq.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--sequential",
    ];
    args.extend_from_slice(extra);
    gyslam(&args)
}

/// A successful run's stats.json.
fn run(seq: &Path, out: &Path, extra: &[&str]) -> serde_json::Value {
    ok(&run_output(seq, out, extra));
    serde_json::from_str(&std::fs::read_to_string(out.join("stats.json")).unwrap()).unwrap()
}

/// `gyslam eval cloud` of OUT/map/cloud.pcd against the scene's static surfaces.
fn accuracy(seq: &Path, out: &Path) -> serde_json::Value {
    let e = gyslam(&[
        "eval",
        "cloud",
        "--cloud",
        out.join("map/cloud.pcd").to_str().unwrap(),
        "--reference",
        seq.join("scene_static.pcd").to_str().unwrap(),
        "--est",
        out.join("trajectory.txt").to_str().unwrap(),
        "--gt",
        seq.join("groundtruth.txt").to_str().unwrap(),
        "--json",
    ]);
    ok(&e);
    serde_json::from_slice(&e.stdout).unwrap()
}

#[test]
fn walking_people_leave_no_ghosts_and_the_maps_open_in_their_tools() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = tmp.path().join("seq");
    simulate_walking(&seq, 200);
    let (plain, labels) = (tmp.path().join("none"), tmp.path().join("labels"));
    run(&seq, &plain, &["--detector", "none"]);
    let stats = run(&seq, &labels, &["--detector", "labels"]);
    let dense = &stats["dense"];
    assert!(dense["keyframes_mapped"].as_u64().unwrap() >= 5, "{dense}");
    assert_eq!(dense["keyframes_dropped"], 0, "sequential runs drop nothing");
    assert!(dense["dynamic_pixels"].as_u64().unwrap() > 0, "{dense}");

    let (a, b) = (accuracy(&seq, &plain), accuracy(&seq, &labels));
    let (ghosted, clean) = (
        a["fraction_within"].as_f64().unwrap(),
        b["fraction_within"].as_f64().unwrap(),
    );
    assert!(
        clean >= 0.97,
        "with boxes only {clean} of the cloud lies within 5 cm: {b}"
    );
    assert!(ghosted < clean, "without boxes {ghosted}, with {clean}");

    // The floor: the simulator's camera starts at the height of its first ground-truth pose.
    let gt = std::fs::read_to_string(seq.join("groundtruth.txt")).unwrap();
    let first = gt.lines().find(|l| !l.starts_with('#')).unwrap();
    let z: f64 = first.split_whitespace().nth(3).unwrap().parse().unwrap();
    assert_eq!(dense["floor"], "fitted");
    let offset = dense["floor_offset"].as_f64().unwrap();
    assert!(
        (offset - z).abs() < 0.03,
        "camera {offset} m above the fitted floor, {z} m in truth"
    );

    // Our readers, and the files agree with each other.
    let map = labels.join("map");
    let pcd = gy_dense::read_pcd(map.join("cloud.pcd")).unwrap();
    let ply = gy_dense::read_ply(map.join("cloud.ply")).unwrap();
    assert_eq!(pcd.points, ply.points);
    assert_eq!(pcd.colors, ply.colors);
    assert_eq!(pcd.len() as u64, dense["cloud_points"].as_u64().unwrap());
    let tree = gy_dense::octree::read_bt(map.join("octree.bt")).unwrap();
    assert_eq!(tree.resolution(), 0.05);
    let occupied = tree
        .leaves()
        .iter()
        .filter(|l| tree.is_occupied_log_odds(l.log_odds))
        .count();
    assert!(occupied > 100);
    let (w, h, cells) = gy_dense::grid::read_pgm(&map.join("grid.pgm")).unwrap();
    assert_eq!(
        (w as u64, h as u64),
        (
            dense["grid_width"].as_u64().unwrap(),
            dense["grid_height"].as_u64().unwrap()
        )
    );
    assert!(cells.iter().all(|c| [0u8, 205, 254].contains(c)), "trinary values only");
    assert!(cells.contains(&0) && cells.contains(&254));
    let yaml = std::fs::read_to_string(map.join("grid.yaml")).unwrap();
    for line in [
        "image: grid.pgm",
        "resolution: 0.05",
        "negate: 0",
        "occupied_thresh: 0.65",
        "free_thresh: 0.196",
    ] {
        assert!(yaml.lines().any(|l| l == line), "{line} missing from\n{yaml}");
    }
    for png in ["grid.png", "cloud_top.png"] {
        let img = image::open(map.join(png)).unwrap();
        assert!(img.width() > 10 && img.height() > 10, "{png}");
    }

    // OctoMap's tools: bt2vrml reads the binary tree and finds our occupied voxels.
    if tool("bt2vrml") {
        let out = Command::new("bt2vrml").arg(map.join("octree.bt")).output().unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(
            text.contains(&format!("Finished writing {occupied} voxels")),
            "bt2vrml: {text}"
        );
    }
    if tool("convert_octree") {
        let ot = tmp.path().join("octree.ot");
        let out = Command::new("convert_octree")
            .arg(map.join("octree.bt"))
            .arg(&ot)
            .output()
            .unwrap();
        assert!(
            out.status.success() && ot.is_file(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    // PCL reads the cloud with all its points.
    if tool("pcl_pcd2ply") {
        let out = Command::new("pcl_pcd2ply")
            .arg(map.join("cloud.pcd"))
            .arg(tmp.path().join("pcl.ply"))
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(
            text.contains(&format!(": {} points]", pcd.len())),
            "pcl_pcd2ply: {text}"
        );
    }
}

#[test]
fn no_dense_writes_no_map_and_bad_dense_flags_are_bad_input() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = tmp.path().join("seq");
    simulate_walking(&seq, 12);
    let out = tmp.path().join("out");
    let stats = run(&seq, &out, &["--no-dense"]);
    assert!(stats["dense"].is_null());
    assert!(!out.join("map").exists());
    for bad in [
        &["--dense-stride", "0"][..],
        &["--octree-res", "-1"],
        &["--grid-min-height", "1.5", "--grid-max-height", "1.0"],
        &["--camera-height", "nan"],
    ] {
        let r = run_output(&seq, &out, bad);
        assert_eq!(
            r.status.code(),
            Some(2),
            "{bad:?}: {}",
            String::from_utf8_lossy(&r.stderr)
        );
    }
    // A given camera height is the floor.
    let given = tmp.path().join("given");
    let stats = run(&seq, &given, &["--camera-height", "1.25"]);
    assert_eq!(stats["dense"]["floor"], "given");
    assert!((stats["dense"]["floor_offset"].as_f64().unwrap() - 1.25).abs() < 1e-9);
}

#[test]
fn eval_cloud_counts_points_near_the_reference_and_refuses_bad_clouds() {
    let tmp = tempfile::tempdir().unwrap();
    let reference = tmp.path().join("ref.pcd");
    let mut plane = gy_dense::PointCloud::new();
    for i in 0..100 {
        for j in 0..100 {
            plane.points.push([i as f32 * 0.01, j as f32 * 0.01, 0.0]);
        }
    }
    gy_dense::write_pcd(&reference, &plane).unwrap();
    let cloud = tmp.path().join("cloud.ply");
    let points = vec![
        [0.5, 0.5, 0.01],
        [0.2, 0.3, -0.04],
        [0.5, 0.5, 0.2],
        [f32::NAN, 0.0, 0.0],
    ];
    gy_dense::write_ply(&cloud, &gy_dense::PointCloud::from_points(points)).unwrap();
    let e = gyslam(&[
        "eval",
        "cloud",
        "--cloud",
        cloud.to_str().unwrap(),
        "--reference",
        reference.to_str().unwrap(),
        "--json",
    ]);
    ok(&e);
    let v: serde_json::Value = serde_json::from_slice(&e.stdout).unwrap();
    assert_eq!((v["points"].as_u64(), v["within"].as_u64()), (Some(3), Some(2)), "{v}");
    assert_eq!(v["aligned"], false);

    let truncated = tmp.path().join("truncated.pcd");
    let bytes = std::fs::read(&reference).unwrap();
    std::fs::write(&truncated, &bytes[..bytes.len() - 7]).unwrap();
    for (c, r) in [
        (&truncated, &reference),
        (&cloud, &truncated),
        (&cloud, &tmp.path().join("missing.pcd")),
    ] {
        let e = gyslam(&[
            "eval",
            "cloud",
            "--cloud",
            c.to_str().unwrap(),
            "--reference",
            r.to_str().unwrap(),
        ]);
        assert_eq!(e.status.code(), Some(2), "{}", String::from_utf8_lossy(&e.stderr));
        assert!(String::from_utf8_lossy(&e.stderr).contains(".pcd"));
    }
}
