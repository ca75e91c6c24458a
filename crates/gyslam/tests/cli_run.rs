//! The `gyslam run` contract: outputs, accuracy on a static simulator sequence, bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn gyslam(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gyslam"))
        .args(args)
        .output()
        .expect("gyslam runs")
}

/// `gyslam run --sequence SEQ --out OUT EXTRA...`.
fn run_in(seq: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "run",
        "--sequence",
        seq.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    gyslam(&args)
}

fn simulate(dir: &Path, camera: &str, frames: usize) {
    let r = gyslam(&[
        "sim",
        "--camera",
        camera,
        "--agents",
        "none",
        "--frames",
        &frames.to_string(),
        "--seed",
        "3",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
}

/// The file names (second column) of a TUM list file of the sequence.
fn files(seq: &Path, list: &str) -> Vec<String> {
    std::fs::read_to_string(seq.join(list))
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| l.split_whitespace().nth(1).unwrap().to_string())
        .collect()
}

/// ATE RMSE (metres, SE(3)-aligned) of OUT/trajectory.txt against SEQ's ground truth.
fn ate(seq: &Path, out: &Path) -> f64 {
    ape_json(&seq.join("groundtruth.txt"), out)["rmse"].as_f64().unwrap()
}

/// `gyslam eval ape REFERENCE OUT/trajectory.txt -a --json`.
fn ape_json(reference: &Path, out: &Path) -> serde_json::Value {
    ape_json_aligned(reference, out, "-a")
}

/// `gyslam eval ape REFERENCE OUT/trajectory.txt ALIGNMENT --json`.
fn ape_json_aligned(reference: &Path, out: &Path, alignment: &str) -> serde_json::Value {
    let e = gyslam(&[
        "eval",
        "ape",
        reference.to_str().unwrap(),
        out.join("trajectory.txt").to_str().unwrap(),
        alignment,
        "--json",
    ]);
    assert!(e.status.success(), "{}", String::from_utf8_lossy(&e.stderr));
    serde_json::from_slice(&e.stdout).unwrap()
}

fn stats(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("stats.json")).unwrap()).unwrap()
}

#[test]
fn a_static_sequence_is_tracked_to_under_a_centimetre() {
    let tmp = tempfile::tempdir().unwrap();
    let (seq, out) = (tmp.path().join("seq"), tmp.path().join("out"));
    simulate(&seq, "xyz", 120);
    let r = run_in(&seq, &out, &[]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let s = stats(&out);
    assert_eq!(s["frames"], 120);
    assert_eq!(s["tracked"], 120, "{s}");
    assert_eq!(s["lost"], 0);
    assert_eq!(s["maps"], 1);
    for key in ["keyframes", "map_points", "wall_s"] {
        assert!(s[key].as_f64().unwrap() > 0.0, "{key}: {s}");
    }
    let (live, created) = (
        s["map_points"].as_u64().unwrap(),
        s["map_points_created"].as_u64().unwrap(),
    );
    // Every culled point was made and is no longer live (fused ones are gone too).
    let culled = s["local_mapping"]["culled_points"].as_u64().unwrap();
    assert!(
        created >= live + culled,
        "{created} created, {live} live, {culled} culled: {s}"
    );
    for key in ["orb", "track", "total"] {
        assert!(
            s["ms_per_frame"][key].as_f64().unwrap() > 0.0,
            "ms_per_frame.{key}: {s}"
        );
    }
    let trajectory = std::fs::read_to_string(out.join("trajectory.txt")).unwrap();
    assert_eq!(trajectory.lines().filter(|l| !l.starts_with('#')).count(), 120);
    assert!(
        std::fs::read_to_string(out.join("keyframes.txt"))
            .unwrap()
            .lines()
            .count()
            >= 2
    );
    let rmse = ate(&seq, &out);
    assert!(rmse < 0.01, "ATE RMSE {rmse} m");
}

#[test]
fn sequential_runs_are_bit_reproducible() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = tmp.path().join("seq");
    simulate(&seq, "halfsphere", 40);
    let mut trajectories = Vec::new();
    for name in ["a", "b"] {
        let out = tmp.path().join(name);
        let r = run_in(&seq, &out, &["--sequential"]);
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        let files = ["trajectory.txt", "map/cloud.pcd", "map/octree.bt", "map/grid.pgm"];
        trajectories.push(files.map(|f| std::fs::read(out.join(f)).unwrap()));
    }
    assert!(
        trajectories[0] == trajectories[1],
        "trajectory or dense map differ between runs"
    );
}

#[test]
fn bad_frames_are_skipped_or_lost_and_the_run_goes_on() {
    let tmp = tempfile::tempdir().unwrap();
    let (seq, out) = (tmp.path().join("seq"), tmp.path().join("out"));
    simulate(&seq, "xyz", 30);
    let rgb: Vec<String> = files(&seq, "rgb.txt");
    // A missing file, a corrupt PNG, a black frame, a frame without depth.
    std::fs::remove_file(seq.join(&rgb[5])).unwrap();
    std::fs::write(seq.join(&rgb[10]), b"not a png").unwrap();
    let black = image::RgbImage::new(640, 480);
    black.save(seq.join(&rgb[20])).unwrap();
    // And a frame whose depth image has no valid reading at all.
    let depth: Vec<String> = files(&seq, "depth.txt");
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::new(640, 480)
        .save(seq.join(&depth[15]))
        .unwrap();
    let r = run_in(&seq, &out, &[]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(
        stderr.contains("frame 5 skipped") && stderr.contains("frame 10 skipped"),
        "{stderr}"
    );
    let s = stats(&out);
    assert_eq!(s["skipped"], 2, "{s}");
    assert_eq!(s["tracked"].as_u64().unwrap() + s["lost"].as_u64().unwrap(), 28, "{s}");
    assert!(s["tracked"].as_u64().unwrap() >= 26, "{s}");
}

#[test]
fn a_sequence_without_settings_is_bad_input() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = tmp.path().join("seq");
    simulate(&seq, "xyz", 3);
    std::fs::remove_file(seq.join("settings.yaml")).unwrap();
    let r = gyslam(&[
        "run",
        "--sequence",
        seq.to_str().unwrap(),
        "--out",
        tmp.path().join("o").to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(stderr.contains("--settings"), "{stderr}");
    // A preset by name works.
    let r = gyslam(&[
        "run",
        "--sequence",
        seq.to_str().unwrap(),
        "--settings",
        "TUM1",
        "--out",
        tmp.path().join("o").to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let r = gyslam(&[
        "run",
        "--sequence",
        tmp.path().join("missing").to_str().unwrap(),
        "--out",
        "x",
    ]);
    assert_eq!(r.status.code(), Some(2));
}

#[test]
fn icl_living_room_follows_open3d_to_within_five_centimetres() {
    let Some(seq) = gy_testdata::shared!("data/icl_livingroom1_micro") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let r = run_in(&seq, &out, &[]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert_eq!(stats(&out)["lost"], 0);
    // Open3D's reconstruction is a peer's result, not ground truth (the file says so).
    let ape = ape_json(&seq.join("trajectory_open3d_reconstruction.txt"), &out);
    assert_eq!(ape["pairs"], 211);
    let rmse = ape["rmse"].as_f64().unwrap();
    assert!(rmse < 0.05, "ATE RMSE against Open3D {rmse} m");
}

#[test]
fn after_black_frames_tracking_relocalises_in_the_same_map() {
    let tmp = tempfile::tempdir().unwrap();
    let (seq, out) = (tmp.path().join("seq"), tmp.path().join("out"));
    simulate(&seq, "xyz", 150);
    let rgb: Vec<String> = files(&seq, "rgb.txt");
    // Half a second of black frames (lens covered): tracking is lost, then must come back by
    // relocalisation (well inside the three seconds after which a new map would start).
    for name in &rgb[70..85] {
        image::RgbImage::new(640, 480).save(seq.join(name)).unwrap();
    }
    let r = run_in(&seq, &out, &[]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let s = stats(&out);
    assert_eq!(s["maps"], 1, "{s}");
    assert_eq!(s["lost"], 15, "{s}");
    assert_eq!(s["tracked"], 135, "{s}");
    let rmse = ate(&seq, &out);
    assert!(rmse < 0.01, "ATE RMSE {rmse} m");
}

#[test]
fn after_three_seconds_in_an_unknown_place_a_new_map_is_started() {
    let tmp = tempfile::tempdir().unwrap();
    let (seq, elsewhere, out) = (
        tmp.path().join("seq"),
        tmp.path().join("elsewhere"),
        tmp.path().join("out"),
    );
    simulate(&seq, "xyz", 170);
    // From frame 60 on, the plant factory instead of the room (same timestamps, so the same
    // file names): relocalisation against the room's map cannot succeed, and after ORB-SLAM3's
    // 3 s (90 frames) of trying, tracking goes on in a second map.
    let r = gyslam(&[
        "sim",
        "--scene",
        "plant-factory",
        "--camera",
        "xyz",
        "--agents",
        "none",
        "--frames",
        "170",
        "--seed",
        "3",
        "--out",
        elsewhere.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    for list in ["rgb.txt", "depth.txt"] {
        assert_eq!(files(&seq, list), files(&elsewhere, list));
        for name in &files(&seq, list)[60..] {
            std::fs::copy(elsewhere.join(name), seq.join(name)).unwrap();
        }
    }
    let r = run_in(&seq, &out, &["--sequential"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let s = stats(&out);
    assert_eq!(s["maps"], 2, "{s}");
    assert_eq!(s["lost"], 90, "{s}");
    assert_eq!(s["tracked"], 80, "{s}");
}

#[test]
fn a_wrong_depth_factor_is_warned_about_and_the_run_goes_on() {
    let tmp = tempfile::tempdir().unwrap();
    let (seq, out) = (tmp.path().join("seq"), tmp.path().join("out"));
    simulate(&seq, "xyz", 20);
    // DepthMapFactor 1 instead of 5000: every depth is 5000 times too large.
    let settings = std::fs::read_to_string(seq.join("settings.yaml")).unwrap();
    let wrong = settings.replace("RGBD.DepthMapFactor: 5000.0", "RGBD.DepthMapFactor: 1.0");
    assert_ne!(settings, wrong, "the settings name the depth factor");
    std::fs::write(seq.join("settings.yaml"), wrong).unwrap();
    let r = run_in(&seq, &out, &[]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(stderr.contains("DepthMapFactor"), "{stderr}");
    let s = stats(&out);
    assert_eq!(s["implausible_depth"], 20, "{s}");
    assert_eq!(s["frames"], 20);
}

#[test]
fn settings_for_another_image_size_are_bad_input() {
    // The settings' size bounds every projection: a 640x480 camera's settings on 320x240
    // images would track against the wrong bounds, so the run refuses to start.
    let tmp = tempfile::tempdir().unwrap();
    let (seq, out) = (tmp.path().join("seq"), tmp.path().join("out"));
    simulate(&seq, "xyz", 3);
    let settings = std::fs::read_to_string(seq.join("settings.yaml")).unwrap();
    let wrong = settings.replace("Camera.width: 640", "Camera.width: 752");
    assert_ne!(settings, wrong, "the settings name the image width");
    std::fs::write(seq.join("settings.yaml"), wrong).unwrap();
    let r = run_in(&seq, &out, &[]);
    assert_eq!(r.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(
        stderr.contains("the images are 640x480 pixels") && stderr.contains("752x480"),
        "{stderr}"
    );
}

/// A settings file's text with the simulator's `Detector.TimeoutMs: 250.0` replaced by `ms`.
fn with_detector_timeout(text: &str, ms: &str) -> String {
    assert!(text.contains("Detector.TimeoutMs: 250.0"), "{text}");
    text.replace("Detector.TimeoutMs: 250.0", &format!("Detector.TimeoutMs: {ms}"))
}

/// Give the detector of `seq`'s settings a minute per frame instead of 250 ms. The tests that
/// check the threaded network path count its failures: on a slow CPU without AMX (fp32
/// detection ~90 ms) with other tests beside it on 2 cores, 250 ms is sometimes exceeded, which
/// is the timeout working, not the thread failing (the timeout has its own test).
fn patient_detector(seq: &Path) {
    let settings = seq.join("settings.yaml");
    let text = std::fs::read_to_string(&settings).unwrap();
    std::fs::write(&settings, with_detector_timeout(&text, "60000.0")).unwrap();
}

fn simulate_walking(dir: &Path, frames: usize) {
    let r = gyslam(&[
        "sim",
        "--camera",
        "halfsphere",
        "--agents",
        "walking",
        "--frames",
        &frames.to_string(),
        "--seed",
        "2",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
}

#[test]
fn boxes_from_labels_or_the_motion_check_keep_walking_people_out_of_tracking() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = tmp.path().join("seq");
    simulate_walking(&seq, 240);
    let (plain, filtered) = (tmp.path().join("none"), tmp.path().join("labels"));
    for (out, detector) in [(&plain, "none"), (&filtered, "labels")] {
        let r = run_in(
            &seq,
            out,
            &["--detector", detector, "--dynamic-filter", "box", "--sequential"],
        );
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    }
    let s = stats(&filtered);
    assert_eq!(s["detector"], "labels");
    assert!(s.get("detector_precision").is_none(), "no network, no precision: {s}");
    assert_eq!(s["dynamic_filter"], "box");
    assert!(s.get("motion_check").is_none(), "box runs without the check: {s}");
    assert_eq!(s["detection_failures"], 0);
    assert!(s["frames_with_boxes"].as_u64().unwrap() > 100, "{s}");
    let (a, b) = (ate(&seq, &plain), ate(&seq, &filtered));
    assert!(b < 0.01 && b < a, "ATE without boxes {a} m, with {b} m");
    // The simulator's masks tell which inliers lie on the walkers: the exact boxes leave
    // (next to) none, plain SLAM some.
    let on_moving = |s: &serde_json::Value| {
        let m = &s["inliers_on_moving"];
        assert_eq!(m["frames"].as_u64(), s["tracked"].as_u64(), "{s}");
        (m["on_moving"].as_u64().unwrap(), m["share"].as_f64().unwrap())
    };
    let ((plain_n, plain_share), (boxed_n, _)) = (on_moving(&stats(&plain)), on_moving(&s));
    assert!(
        plain_n > 0 && boxed_n * 10 <= plain_n,
        "on walkers: {plain_n} without boxes, {boxed_n} with"
    );
    assert!(plain_share > 0.0 && plain_share < 1.0);

    // Without any detector, the geometric motion check finds the walkers' keypoints by depth
    // and tracking improves too; in a static scene (below) it finds next to nothing.
    let checked = tmp.path().join("check");
    let r = run_in(
        &seq,
        &checked,
        &["--detector", "none", "--motion-check", "--sequential"],
    );
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let s = stats(&checked);
    let moved = s["motion_check"]["moved_keypoints"].as_u64().unwrap();
    assert!(moved > 240, "{s}");
    assert!(s["motion_check"]["moved_matches"].as_u64().unwrap() > 0, "{s}");
    let c = ate(&seq, &checked);
    assert!(c < a, "ATE without boxes {a} m, with the motion check {c} m");
    assert!(stats(&plain).get("motion_check").is_none());

    let (still, still_out) = (tmp.path().join("static"), tmp.path().join("static_out"));
    simulate(&still, "xyz", 60);
    let r = run_in(&still, &still_out, &["--motion-check", "--sequential", "--no-dense"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let s = stats(&still_out);
    assert!(s["motion_check"]["moved_keypoints"].as_u64().unwrap() < 30, "{s}");
}

#[test]
fn a_bad_labels_file_is_reported_and_the_frame_tracked_without_boxes() {
    let tmp = tempfile::tempdir().unwrap();
    let (seq, out) = (tmp.path().join("seq"), tmp.path().join("out"));
    simulate_walking(&seq, 20);
    let rgb: Vec<String> = files(&seq, "rgb.txt");
    let stem = Path::new(&rgb[7]).file_stem().unwrap().to_str().unwrap().to_string();
    let bad = seq.join("labels").join(format!("{stem}.txt"));
    std::fs::write(&bad, "0 0.5 0.5 0.2 0.2\n0 0.5 oops 0.2 0.2\n").unwrap();
    let r = run_in(&seq, &out, &["--detector", "labels"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(stderr.contains(&format!("{stem}.txt:2")), "{stderr}");
    let s = stats(&out);
    assert_eq!(s["detection_failures"], 1, "{s}");
    assert_eq!(s["tracked"], 20, "{s}");
    let r = run_in(&seq, &out, &["--detector", "yolo9000"]);
    assert_eq!(r.status.code(), Some(2));
}

#[test]
fn a_detector_network_runs_on_every_frame_in_its_own_thread() {
    let Some(weights) = gy_testdata::shared!("fixtures/detector/gy_nc3.safetensors") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let (seq, out) = (tmp.path().join("seq"), tmp.path().join("out"));
    simulate_walking(&seq, 12);
    patient_detector(&seq);
    let spec = format!("gy:{}", weights.display());
    let settings = seq.join("settings.yaml");
    let text = std::fs::read_to_string(&settings).unwrap();
    assert!(
        text.contains("Detector.Workers: 2"),
        "two detection workers by default: {text}"
    );
    let mut with_boxes = Vec::new();
    // Threaded with one and with two frames in detection at once, and sequential.
    for (sequential, workers) in [(false, 1), (false, 2), (true, 2)] {
        let workers_line = format!("Detector.Workers: {workers}");
        std::fs::write(&settings, text.replace("Detector.Workers: 2", &workers_line)).unwrap();
        let mut args = vec![
            "run",
            "--sequence",
            seq.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--detector",
            &spec,
            "--no-dense",
        ];
        if sequential {
            args.push("--sequential");
        }
        let r = gyslam(&args);
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        let s = stats(&out);
        assert_eq!(s["detector"], spec.as_str());
        // `Detector.Precision: auto` (the default): bf16 where the CPU has AMX, fp32 elsewhere,
        // and the run says which.
        let expected = if gy_detect::nn::ops::amx::available() {
            "bf16"
        } else {
            "fp32"
        };
        assert_eq!(s["detector_precision"], expected, "{s}");
        assert_eq!(s["detection_failures"], 0);
        assert!(
            s["ms_per_frame"]["detect"].as_f64().unwrap() > 1.0,
            "the network ran: {s}"
        );
        let m = &s["ms_per_frame"];
        let stages: f64 = ["load", "detect", "orb", "track"]
            .iter()
            .map(|k| m[*k].as_f64().unwrap())
            .sum();
        let latency = m["latency"].as_f64().unwrap();
        assert!(latency > 0.0 && latency < 2.0 * stages, "a frame's own time: {m}");
        with_boxes.push(s["frames_with_boxes"].as_u64().unwrap());
    }
    // Every frame reaches its stage in order and gets its own boxes, however many workers.
    assert!(with_boxes.iter().all(|&n| n == with_boxes[0]), "{with_boxes:?}");
    std::fs::write(&settings, &text).unwrap();
    // Missing weights and a bad model name: bad input.
    for bad in ["gy:/no/such.safetensors", "nomodel:x.safetensors", "gy:"] {
        let r = run_in(&seq, &out, &["--detector", bad]);
        assert_eq!(
            r.status.code(),
            Some(2),
            "{bad}: {}",
            String::from_utf8_lossy(&r.stderr)
        );
    }
}

#[test]
fn plain_gy_runs_the_shipped_model() {
    if !gy_detect::shipped::available() {
        eprintln!("skipped: models/gy-sim.safetensors was absent at build time");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let (seq, out) = (tmp.path().join("seq"), tmp.path().join("out"));
    simulate_walking(&seq, 10);
    let original = std::fs::read_to_string(seq.join("settings.yaml")).unwrap();
    patient_detector(&seq);
    let r = run_in(&seq, &out, &["--detector", "gy", "--no-dense"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let simulator_only = "trained on gyslam's simulator only";
    assert!(!String::from_utf8_lossy(&r.stderr).contains(simulator_only));
    let s = stats(&out);
    assert_eq!(s["detector"], "gy");
    assert_eq!(s["detection_failures"], 0);
    assert!(
        s["ms_per_frame"]["detect"].as_f64().unwrap() > 1.0,
        "the network ran: {s}"
    );
    // The simulated walkers are found: most frames have dynamic boxes.
    assert!(s["frames_with_boxes"].as_u64().unwrap() >= 7, "{s}");
    // At the size the weights were trained at, unless the settings name another.
    let trained = gy_detect::shipped::shipped_model().unwrap().imgsz;
    assert_eq!(s["detector_imgsz"], trained, "{s}");
    let patient = std::fs::read_to_string(seq.join("settings.yaml")).unwrap();
    let sized = tmp.path().join("sized.yaml");
    std::fs::write(&sized, format!("{patient}Detector.ImageSize: 416\n")).unwrap();
    let r = run_in(
        &seq,
        &out,
        &["--detector", "gy", "--no-dense", "--settings", sized.to_str().unwrap()],
    );
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let s = stats(&out);
    assert_eq!(s["detector_imgsz"], 416, "{s}");
    assert!(s["frames_with_boxes"].as_u64().unwrap() >= 7, "{s}");
    std::fs::write(&sized, format!("{patient}Detector.ImageSize: 400\n")).unwrap();
    let r = run_in(
        &seq,
        &out,
        &["--detector", "gy", "--no-dense", "--settings", sized.to_str().unwrap()],
    );
    assert_eq!(r.status.code(), Some(2));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        err.contains("Detector.ImageSize") && err.contains("sized.yaml"),
        "{err}"
    );
    // A detection slower than Detector.TimeoutMs costs its frame the boxes, not the tracking.
    let slow = tmp.path().join("timeout.yaml");
    std::fs::write(&slow, with_detector_timeout(&original, "0.01")).unwrap();
    let r = run_in(
        &seq,
        &out,
        &["--detector", "gy", "--no-dense", "--settings", slow.to_str().unwrap()],
    );
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(String::from_utf8_lossy(&r.stderr).contains("Detector.TimeoutMs"));
    let s = stats(&out);
    assert!(s["detection_failures"].as_u64().unwrap() >= 8, "{s}");
    assert_eq!(s["tracked"], 10, "{s}");
    // On a sequence that is not the simulator's, the shipped weights come with a warning.
    std::fs::remove_file(seq.join("instances.txt")).unwrap();
    let r = run_in(&seq, &out, &["--detector", "gy", "--no-dense", "--max-frames", "2"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        err.contains(simulator_only) && err.contains("--detector labels"),
        "{err}"
    );
}

#[test]
fn box_still_unmasks_people_who_sit_still_and_keeps_walkers_masked() {
    let tmp = tempfile::tempdir().unwrap();
    let mut share = Vec::new();
    for agents in ["sitting", "walking"] {
        let (seq, out) = (tmp.path().join(agents), tmp.path().join(format!("{agents}_out")));
        let r = gyslam(&[
            "sim",
            "--camera",
            "static",
            "--agents",
            agents,
            "--frames",
            "100",
            "--seed",
            "1",
            "--out",
            seq.to_str().unwrap(),
        ]);
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        let r = run_in(
            &seq,
            &out,
            &[
                "--detector",
                "labels",
                "--dynamic-filter",
                "box-still",
                "--sequential",
                "--no-dense",
            ],
        );
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        let s = stats(&out);
        assert_eq!(s["dynamic_filter"], "box-still");
        let checked = s["boxes_checked"].as_u64().unwrap();
        assert!(checked > 20, "{s}");
        share.push(s["boxes_still"].as_u64().unwrap() as f64 / checked as f64);
    }
    // A box is unmasked after 10 + 30 tracked frames of stillness: at most 2/3 of the checks
    // of 100 frames, fewer as seated people fidget.
    assert!(
        share[0] > 0.25 && share[1] < 0.05,
        "still share: sitting {}, walking {}",
        share[0],
        share[1]
    );
}

/// Lines of OUT/keyframes.txt (one keyframe each).
fn keyframe_count(out: &Path) -> usize {
    std::fs::read_to_string(out.join("keyframes.txt"))
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#'))
        .count()
}

/// Runs `seq` (`--sequential --no-dense`) with the settings it was written with, and again
/// with its settings line `from` (which must be there) replaced by `to`; returns the two output
/// folders, beside `seq`: as written, then changed.
fn run_with_setting_changed(seq: &Path, from: &str, to: &str) -> (PathBuf, PathBuf) {
    let text = std::fs::read_to_string(seq.join("settings.yaml")).unwrap();
    assert!(text.contains(from), "{text}");
    let name = seq.file_name().unwrap().to_str().unwrap();
    let beside = |suffix: &str| seq.with_file_name(format!("{name}_{suffix}"));
    let changed_settings = beside("changed.yaml");
    std::fs::write(&changed_settings, text.replace(from, to)).unwrap();
    let (as_written, changed) = (beside("as_written"), beside("changed"));
    let r = run_in(seq, &as_written, &["--sequential", "--no-dense"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let settings = changed_settings.to_str().unwrap();
    let r = run_in(seq, &changed, &["--sequential", "--no-dense", "--settings", settings]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    (as_written, changed)
}

#[test]
fn a_moving_camera_that_tracks_well_still_takes_keyframes_and_a_still_one_does_not() {
    let tmp = tempfile::tempdir().unwrap();
    for (camera, more) in [("halfsphere", true), ("static", false)] {
        let seq = tmp.path().join(camera);
        simulate(&seq, camera, 150);
        // The same settings with the moved-camera rule off: ORB-SLAM's keyframes alone.
        let (moved, plain) =
            run_with_setting_changed(&seq, "KeyFrame.MovedAfterFrames: 30", "KeyFrame.MovedAfterFrames: 0");
        let (n_moved, n_plain) = (keyframe_count(&moved), keyframe_count(&plain));
        if more {
            // The empty room tracks well all along the half sphere: ORB-SLAM's rule alone takes
            // few keyframes there (5 of 150 frames), the rule adds some.
            assert!(
                n_moved > n_plain,
                "{camera}: {n_moved} keyframes with the rule, {n_plain} without"
            );
            assert!(ate(&seq, &moved) < 0.01, "{camera}: ATE RMSE {} m", ate(&seq, &moved));
        } else {
            assert_eq!(n_moved, n_plain, "{camera}");
            let same = std::fs::read(moved.join("trajectory.txt")).unwrap()
                == std::fs::read(plain.join("trajectory.txt")).unwrap();
            assert!(same, "{camera}: a still camera's trajectory changed with the rule");
        }
    }
}

#[test]
fn keyframes_map_the_far_wall_a_camera_turning_on_the_spot_sees_only_later() {
    // A camera turning on the spot in the empty room: the far wall (about 4 m, beyond ThDepth's
    // 3 m) enters the view as it turns, with no baseline to triangulate it. ORB-SLAM's rule
    // (`KeyFrame.FarPointsOnTurn: 0`) leaves it to the first keyframe; with the key on, the
    // keyframes of the turn map what they see.
    let tmp = tempfile::tempdir().unwrap();
    let seq = tmp.path().join("rpy");
    simulate(&seq, "rpy", 120);
    let (far, close) = run_with_setting_changed(&seq, "KeyFrame.FarPointsOnTurn: 1", "KeyFrame.FarPointsOnTurn: 0");
    let (s_far, s_close) = (stats(&far), stats(&close));
    let created = |s: &serde_json::Value| s["map_points_created"].as_u64().unwrap();
    let live = |s: &serde_json::Value| s["map_points"].as_u64().unwrap();
    assert!(
        created(&s_far) > created(&s_close) + 200 && live(&s_far) > live(&s_close),
        "far points: {s_far}\nclose only: {s_close}"
    );
    // A rotation on the spot does not fix an SE(3) alignment: align the first poses.
    for out in [&far, &close] {
        let rmse = ape_json_aligned(&seq.join("groundtruth.txt"), out, "--align-origin")["rmse"]
            .as_f64()
            .unwrap();
        assert!(rmse < 0.01, "{}: ATE RMSE {rmse} m", out.display());
    }
}
