//! The `gyslam sim` command-line contract.

use std::process::{Command, Output};

fn gyslam(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gyslam"))
        .args(args)
        .output()
        .expect("gyslam runs")
}

/// `gyslam sim ARGS --out DIR/NAME`, which must succeed: the sequence and its ground truth's
/// header.
fn simulate(dir: &std::path::Path, name: &str, args: &[&str]) -> (gy_io::TumSequence, String) {
    let out = dir.join(name);
    let mut all = vec!["sim"];
    all.extend_from_slice(args);
    all.extend_from_slice(&["--out", out.to_str().unwrap()]);
    let r = gyslam(&all);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let header = std::fs::read_to_string(out.join("groundtruth.txt")).unwrap();
    (
        gy_io::TumSequence::open(&out, gy_io::SequenceOptions::default()).unwrap(),
        header,
    )
}

/// [`simulate`] with `base` and one more option, in a folder named by its value.
fn simulate_with(dir: &std::path::Path, base: &[&str], flag: &str, value: &str) -> (gy_io::TumSequence, String) {
    simulate(dir, value, &[base, &[flag, value]].concat())
}

fn lines(path: &std::path::Path) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(String::from)
        .collect()
}

#[test]
fn a_sequence_in_tum_layout() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("seq");
    let o = out.to_str().unwrap();
    let r = gyslam(&[
        "sim",
        "--scene",
        "plant-factory",
        "--camera",
        "wheeled-slow",
        "--agents",
        "walking",
        "--seed",
        "4",
        "--frames",
        "6",
        "--size",
        "160x120",
        "--out",
        o,
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert_eq!(lines(&out.join("rgb.txt")).len(), 6);
    assert_eq!(lines(&out.join("depth.txt")).len(), 6);
    assert_eq!(lines(&out.join("associations.txt")).len(), 6);
    assert_eq!(lines(&out.join("groundtruth.txt")).len(), 17, "5/30 s at 100 Hz");
    for sub in ["rgb", "depth", "masks", "labels"] {
        assert_eq!(std::fs::read_dir(out.join(sub)).unwrap().count(), 6, "{sub}");
    }
    let settings = gy_io::Settings::load(out.join("settings.yaml")).unwrap();
    assert_eq!((settings.camera.width, settings.camera.height), (160, 120));
    assert!(out.join("scene_static.pcd").is_file() && out.join("instances.txt").is_file());
    // The same folder opens as a TUM sequence.
    let seq = gy_io::TumSequence::open(&out, gy_io::SequenceOptions::default()).unwrap();
    assert_eq!(seq.len(), 6);
    assert!(seq.load_frame(3).unwrap().depth.data.iter().any(|&d| d > 0));
}

/// `--depth-model kinect` changes the depth images only: the same colour images, depth read in
/// 1/8-pixel disparity steps, and the option recorded in the ground truth's header (from which
/// bench/empty_twin.py remakes a sequence).
#[test]
fn kinect_depth_differs_from_the_default_in_depth_only() {
    let tmp = tempfile::tempdir().unwrap();
    let base = ["--camera", "rpy", "--seed", "3", "--frames", "2", "--size", "160x120"];
    let (gaussian, gaussian_header) = simulate(tmp.path(), "gaussian", &base);
    let (kinect, kinect_header) = simulate(
        tmp.path(),
        "kinect",
        &[&base[..], &["--depth-model", "kinect"]].concat(),
    );
    assert!(
        kinect_header.contains("--size 160x120 --depth-model kinect'"),
        "{kinect_header}"
    );
    assert!(!gaussian_header.contains("--depth-model"), "the default is not written");
    // The Kinect v1's f b at 160 columns: 580 / 4 px x 7.5 cm.
    let fb = 580.0 / 4.0 * 0.075;
    for i in 0..2 {
        let (g, k) = (gaussian.load_frame(i).unwrap(), kinect.load_frame(i).unwrap());
        assert_eq!(g.rgb, k.rgb, "frame {i}: the colour images are the same");
        let (gd, kd) = (g.depth.to_metres(), k.depth.to_metres());
        assert_ne!(gd, kd, "frame {i}: the depth differs");
        let on_step = |z: f32| {
            let eighths = 8.0 * fb / z as f64;
            (fb / (eighths.round() / 8.0) - z as f64).abs() < 1.1e-4
        };
        let read: Vec<f32> = kd.iter().copied().filter(|&z| z > 0.0).collect();
        assert!(read.len() > 160 * 120 / 2, "frame {i}: {} readings", read.len());
        assert!(
            read.iter().all(|&z| on_step(z)),
            "frame {i}: Kinect depth off its steps"
        );
        let gaussian_on_steps = gd.iter().filter(|&&z| z > 0.0 && on_step(z)).count();
        assert!(
            gaussian_on_steps < read.len() / 2,
            "frame {i}: Gaussian depth is not stepped"
        );
    }
}

/// `--texture-filter mipmap` changes how far surfaces look and nothing else: the depth maps are
/// byte-identical, and the header records the option (the default is not written).
#[test]
fn mipmapped_textures_differ_from_the_default_in_colour_only() {
    let tmp = tempfile::tempdir().unwrap();
    let base: Vec<&str> = "--scene plant-factory --camera handheld --seed 4 --frames 2 --size 160x120"
        .split(' ')
        .collect();
    let (bilinear, plain_header) = simulate_with(tmp.path(), &base, "--texture-filter", "bilinear");
    let (mipmap, header) = simulate_with(tmp.path(), &base, "--texture-filter", "mipmap");
    assert!(header.contains("--size 160x120 --texture-filter mipmap'"), "{header}");
    assert!(!plain_header.contains("--texture-filter"), "the default is not written");
    for i in 0..2 {
        let (b, m) = (bilinear.load_frame(i).unwrap(), mipmap.load_frame(i).unwrap());
        assert_eq!(
            b.depth.to_metres(),
            m.depth.to_metres(),
            "frame {i}: the depth is the same"
        );
        let changed = b
            .rgb
            .as_raw()
            .iter()
            .zip(m.rgb.as_raw())
            .filter(|(x, y)| x != y)
            .count();
        assert!(
            changed > b.rgb.as_raw().len() / 50,
            "frame {i}: {changed} colour values changed"
        );
    }
}

/// `--depth-edge-dropout` changes which pixels beside silhouettes read depth: the TUM-like
/// value reads more of them, and the images differ only in their noise (the noise generator
/// is shared, so it draws differently once a different pixel is dropped).
#[test]
fn depth_edge_dropout_changes_the_depth_beside_silhouettes() {
    let tmp = tempfile::tempdir().unwrap();
    let base: Vec<&str> = "--seed 4 --frames 2 --size 160x120 --depth-model kinect"
        .split(' ')
        .collect();
    let (suite, plain_header) = simulate_with(tmp.path(), &base, "--depth-edge-dropout", "0.7");
    let (tum, header) = simulate_with(tmp.path(), &base, "--depth-edge-dropout", "0.05");
    assert!(
        header.contains("--depth-model kinect --depth-edge-dropout 0.05'"),
        "{header}"
    );
    assert!(
        !plain_header.contains("--depth-edge-dropout"),
        "the default is not written"
    );
    for i in 0..2 {
        let (s, t) = (suite.load_frame(i).unwrap(), tum.load_frame(i).unwrap());
        let (s_rgb, t_rgb) = (s.rgb.as_raw(), t.rgb.as_raw());
        let colour_change = s_rgb
            .iter()
            .zip(t_rgb)
            .map(|(&a, &b)| (a as f64 - b as f64).abs())
            .sum::<f64>()
            / s_rgb.len() as f64;
        assert!(
            colour_change < 3.0,
            "frame {i}: colour {colour_change:.2} grey levels apart, more than two draws of 2-level noise"
        );
        let read = |d: &[f32]| d.iter().filter(|&&z| z > 0.0).count();
        let (s, t) = (s.depth.to_metres(), t.depth.to_metres());
        assert!(
            read(&t) > read(&s) + s.len() / 100,
            "frame {i}: {} readings against the suite's {}",
            read(&t),
            read(&s)
        );
    }
}

/// A dataset written to a relative `--out` names its root absolutely, so `gyslam train` and
/// yolov5 find it from any working directory.
#[test]
fn a_detection_dataset_at_a_relative_path_names_its_root_absolutely() {
    let tmp = tempfile::tempdir().unwrap();
    let r = Command::new(env!("CARGO_BIN_EXE_gyslam"))
        .args([
            "sim",
            "detection-dataset",
            "--images",
            "10",
            "--size",
            "160x120",
            "--out",
            "det",
        ])
        .current_dir(tmp.path())
        .output()
        .expect("gyslam runs");
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let yaml = std::fs::read_to_string(tmp.path().join("det/data.yaml")).unwrap();
    let root = yaml
        .lines()
        .find_map(|l| l.strip_prefix("path: "))
        .expect("a path line");
    let root = std::path::Path::new(root);
    assert!(root.is_absolute(), "{yaml}");
    assert_eq!(root, std::fs::canonicalize(tmp.path().join("det")).unwrap());
}

/// A 20-image 160x120 detection dataset (seed 2) in `det`, with `extra` options.
fn small_dataset(det: &std::path::Path, extra: &[&str]) {
    let mut args = vec![
        "sim",
        "detection-dataset",
        "--seed",
        "2",
        "--images",
        "20",
        "--size",
        "160x120",
    ];
    args.extend_from_slice(extra);
    args.extend(["--out", det.to_str().unwrap()]);
    let r = gyslam(&args);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
}

#[test]
fn detection_dataset_and_suite() {
    let tmp = tempfile::tempdir().unwrap();
    let det = tmp.path().join("det");
    small_dataset(&det, &[]);
    let yaml = std::fs::read_to_string(det.join("data.yaml")).unwrap();
    assert!(
        yaml.contains("nc: 3")
            && yaml.contains("names: [person, robot, package]")
            && yaml.contains("train: images/train")
    );
    assert_eq!(std::fs::read_dir(det.join("images/val")).unwrap().count(), 2);
    assert_eq!(std::fs::read_dir(det.join("labels/train")).unwrap().count(), 18);

    let suite = tmp.path().join("suite");
    let r = gyslam(&["sim", "suite", "--out", suite.to_str().unwrap(), "--frames", "2"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let mut names: Vec<String> = std::fs::read_dir(&suite)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "sim_fr3_sitting_halfsphere",
            "sim_fr3_sitting_static",
            "sim_fr3_walking_halfsphere",
            "sim_fr3_walking_rpy",
            "sim_fr3_walking_static",
            "sim_fr3_walking_xyz",
            "sim_pf_handheld",
            "sim_pf_wheeled_fast",
            "sim_pf_wheeled_slow",
            "sim_static_xyz"
        ]
    );
}

/// `--visibility` adds visibility/{train,val}/<stem>.txt, a `share visible silhouette in_frame
/// projected` line for each label line, and is what bench/map_by_visibility.py reads.
#[test]
fn a_detection_dataset_with_visibility_has_a_line_per_label() {
    let tmp = tempfile::tempdir().unwrap();
    let det = tmp.path().join("det");
    small_dataset(&det, &["--visibility"]);
    let mut labels = 0;
    for split in ["train", "val"] {
        for e in std::fs::read_dir(det.join("labels").join(split)).unwrap() {
            let path = e.unwrap().path();
            let vis = det.join("visibility").join(split).join(path.file_name().unwrap());
            let (l, v) = (lines(&path), lines(&vis));
            assert_eq!(l.len(), v.len(), "{}", vis.display());
            for line in &v {
                let f: Vec<f64> = line.split_whitespace().map(|x| x.parse().unwrap()).collect();
                assert_eq!(f.len(), 5, "{line}");
                assert!(f[0] > 0.0 && f[0] <= 1.0 && f[3] > 0.0 && f[3] <= 1.0, "{line}");
            }
            labels += l.len();
        }
    }
    assert!(labels > 0);
}

#[test]
fn more_worlds_draw_images_from_more_worlds_and_the_default_is_unchanged() {
    let tmp = tempfile::tempdir().unwrap();
    let make = |name: &str, worlds: Option<&str>| {
        let out = tmp.path().join(name);
        let mut args = vec![
            "sim",
            "detection-dataset",
            "--seed",
            "5",
            "--images",
            "3",
            "--size",
            "96x72",
        ];
        if let Some(w) = worlds {
            args.extend(["--worlds", w]);
        }
        args.extend(["--out", out.to_str().unwrap()]);
        let r = gyslam(&args);
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        out
    };
    let (default, eight, one) = (make("default", None), make("eight", Some("8")), make("one", Some("1")));
    let image = |dir: &std::path::Path, name: &str| std::fs::read(dir.join(name)).unwrap();
    for name in [
        "images/val/000000.png",
        "images/train/000001.png",
        "images/train/000002.png",
    ] {
        assert_eq!(
            image(&default, name),
            image(&eight, name),
            "{name}: the default is 8 worlds"
        );
    }
    // Image 0 comes from world 0 in both; image 1 from world 1 (the plant factory) with 8
    // worlds and from world 0 (the room) again with one.
    assert_eq!(
        image(&one, "images/val/000000.png"),
        image(&eight, "images/val/000000.png")
    );
    assert_ne!(
        image(&one, "images/train/000001.png"),
        image(&eight, "images/train/000001.png")
    );
    assert!(std::fs::read_to_string(one.join("data.yaml"))
        .unwrap()
        .contains("--worlds 1"));
}

#[test]
fn bad_options_exit_2() {
    let tmp = tempfile::tempdir().unwrap();
    let o = tmp.path().join("x");
    let o = o.to_str().unwrap();
    for (args, needle) in [
        (vec!["sim", "--size", "10x10", "--frames", "1", "--out", o], "64x48"),
        (vec!["sim", "--size", "big", "--out", o], "--size must be WIDTHxHEIGHT"),
        (vec!["sim", "--frames", "0", "--out", o], "frames > 0"),
        (vec!["sim", "--frames", "1"], "--out DIR is required"),
        (
            vec!["sim", "detection-dataset", "--images", "0", "--out", o],
            "at least 1",
        ),
        (
            vec!["sim", "detection-dataset", "--images", "2", "--worlds", "0", "--out", o],
            "--worlds must be at least 1",
        ),
        (
            vec!["sim", "--depth-edge-dropout", "1.5", "--out", o],
            "\"1.5\" is not a share between 0 and 1",
        ),
        (
            vec!["sim", "suite", "--depth-edge-dropout", "most", "--out", o],
            "--depth-edge-dropout",
        ),
    ] {
        let r = gyslam(&args);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
    assert_eq!(gyslam(&["sim", "--camera", "drone", "--out", o]).status.code(), Some(2));
}
