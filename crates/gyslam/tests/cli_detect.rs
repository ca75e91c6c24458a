//! The `gyslam detect info` command-line contract.

use serde_json::Value;
use std::process::Command;

fn info(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_gyslam"))
        .args(["detect", "info"])
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn table_4_through_the_cli() {
    // (model, fused params = the paper's, GFLOPs to three decimals = the paper's)
    for (model, fused, gflops) in [
        ("yolov5s", 7_018_216, 15.774),
        ("ghost", 3_681_120, 8.046),
        ("ghost-coord", 3_759_008, 8.144),
        ("ghost-carafe", 3_821_224, 8.315),
        ("ghost-coord-carafe", 3_899_112, 8.414),
        ("ghost-se", 3_713_888, 8.073),
        ("ghost-coord-se", 3_791_776, 8.171),
        ("gy", 3_931_880, 8.441),
    ] {
        let out = info(&["--model", model, "--json"]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let j: Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(j["params_fused"], fused, "{model}");
        assert_eq!(
            format!("{:.3}", j["gflops"].as_f64().unwrap()),
            format!("{gflops:.3}"),
            "{model}"
        );
        assert!(j["params"].as_u64().unwrap() > fused);
        assert!(j["weight_mb"].as_f64().unwrap() > 7.0);
    }
}

#[test]
fn nc_override_and_yaml_files() {
    let j: Value = serde_json::from_slice(&info(&["--model", "yolov5s", "--nc", "80", "--json"]).stdout).unwrap();
    // yolov5s with COCO's 80 classes: 7,235,389 parameters (yolov5's own model summary).
    assert_eq!(j["params"], 7_235_389);
    let tmp = tempfile::tempdir().unwrap();
    let yaml = tmp.path().join("m.yaml");
    std::fs::write(&yaml, gy_detect::SHIPPED_MODELS[7].1).unwrap();
    let j: Value = serde_json::from_slice(&info(&["--model", yaml.to_str().unwrap(), "--json"]).stdout).unwrap();
    assert_eq!(j["params_fused"], 3_931_880);
    std::fs::write(&yaml, "nc: 3\nanchors: [[1, 2]]\n").unwrap();
    let out = info(&["--model", yaml.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("m.yaml: missing or malformed `backbone`"));
    assert_eq!(info(&["--model", "nope"]).status.code(), Some(2));
    assert_eq!(info(&["--model", "gy", "--nc", "0"]).status.code(), Some(2));
}

#[test]
fn raw_outputs_and_detection_through_the_cli() {
    let Some(dir) = gy_testdata::shared!("fixtures/detector") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("raw.safetensors");
    let d = |f: &str| dir.join(f).to_string_lossy().into_owned();
    let r = Command::new(env!("CARGO_BIN_EXE_gyslam"))
        .args([
            "detect",
            "raw",
            "--model",
            "gy",
            "--nc",
            "3",
            "--weights",
            &d("gy_nc3.safetensors"),
            "--input",
            &d("gy_nc3_io.safetensors"),
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let ours = gy_detect::nn::Weights::load(&out).unwrap();
    let theirs = gy_detect::nn::Weights::load(&dir.join("gy_nc3_io.safetensors")).unwrap();
    for k in ["p3", "p4", "p5"] {
        let ((sa, a), (sb, b)) = (&ours.tensors[k], &theirs.tensors[k]);
        assert_eq!(sa, sb);
        let max_ref = b.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        let err = a.iter().zip(b).fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
        assert!(err <= 1e-3 * max_ref, "{k}: {err}");
    }
    // Wrong weights for the model: the first mismatches are listed, exit 2.
    let r = Command::new(env!("CARGO_BIN_EXE_gyslam"))
        .args([
            "detect",
            "raw",
            "--model",
            "gy",
            "--weights",
            &d("yolov5s_nc3.safetensors"),
            "--input",
            &d("gy_nc3_io.safetensors"),
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{err}");
    assert!(err.contains("do not fit") && err.contains("model.1."), "{err}");
    // Detection on an image, with an annotated copy and JSON.
    let save = tmp.path().join("annotated");
    let img = gy_testdata::shared!("images/bus.jpg").unwrap();
    let r = Command::new(env!("CARGO_BIN_EXE_gyslam"))
        .args([
            "detect",
            "--model",
            "gy",
            "--weights",
            &d("gy_nc3.safetensors"),
            "--imgsz",
            "320",
            "--json",
            "--source",
        ])
        .arg(&img)
        .arg("--save")
        .arg(&save)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let j: Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!(j[0]["width"], 810);
    assert!(j[0]["detections"].is_array());
    assert!(save.join("bus.png").is_file());
    let bad = Command::new(env!("CARGO_BIN_EXE_gyslam"))
        .args([
            "detect",
            "--model",
            "gy",
            "--weights",
            &d("gy_nc3.safetensors"),
            "--imgsz",
            "100",
            "--source",
        ])
        .arg(&img)
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("multiple of 32"));
}

#[test]
fn the_shipped_model_is_the_default_and_carries_its_settings() {
    if !gy_detect::shipped::available() {
        eprintln!("skipped: models/gy-sim.safetensors was absent at build time");
        return;
    }
    let w = gy_detect::shipped::shipped_weights().unwrap();
    assert_eq!(w.metadata["model"], "gy");
    assert_eq!(w.metadata["names"], "person,robot,package");
    assert_eq!(w.metadata["imgsz"], "320");
    let tmp = tempfile::tempdir().unwrap();
    let seq = tmp.path().join("seq");
    let r = Command::new(env!("CARGO_BIN_EXE_gyslam"))
        .args([
            "sim", "--camera", "static", "--agents", "walking", "--frames", "2", "--seed", "4", "--out",
        ])
        .arg(&seq)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let img = std::fs::read_dir(seq.join("rgb"))
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    let r = Command::new(env!("CARGO_BIN_EXE_gyslam"))
        .args(["detect", "--json", "--source"])
        .arg(&img)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let j: Value = serde_json::from_slice(&r.stdout).unwrap();
    let dets = j[0]["detections"].as_array().unwrap();
    assert!(dets.iter().any(|d| d["name"] == "person"), "a walker is found: {j}");
}

/// `bench detect` times either arithmetic and says which; bf16 without AMX is bad input.
#[test]
fn bench_detect_reports_its_precision() {
    let bench = |precision: &str| {
        Command::new(env!("CARGO_BIN_EXE_gyslam"))
            .args([
                "bench", "detect", "--model", "gy", "--nc", "3", "--imgsz", "64x64", "--runs", "1",
            ])
            .args(["--precision", precision, "--json"])
            .output()
            .unwrap()
    };
    let fp32 = bench("fp32");
    assert!(fp32.status.success(), "{}", String::from_utf8_lossy(&fp32.stderr));
    let j: Value = serde_json::from_slice(&fp32.stdout).unwrap();
    assert_eq!(j["precision"], "fp32");
    assert!(j["ms_median"].as_f64().unwrap() > 0.0);
    let bf16 = bench("bf16");
    if bf16.status.success() {
        let j: Value = serde_json::from_slice(&bf16.stdout).unwrap();
        assert_eq!(j["precision"], "bf16");
    } else {
        assert_eq!(bf16.status.code(), Some(2));
        assert!(String::from_utf8_lossy(&bf16.stderr).contains("AMX"));
    }
}

/// `bench detect --weights --image` times the shipped (trained) network on a letterboxed image
/// and says so; a missing image is bad input naming it.
#[test]
fn bench_detect_times_trained_weights_on_an_image() {
    let tmp = tempfile::tempdir().unwrap();
    let img = tmp.path().join("frame.png");
    image::RgbImage::from_fn(160, 120, |x, y| image::Rgb([(x * 3) as u8, (y * 2) as u8, 90]))
        .save(&img)
        .unwrap();
    let weights = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/gy-sim.safetensors");
    let bench = |image: &std::path::Path| {
        Command::new(env!("CARGO_BIN_EXE_gyslam"))
            .args([
                "bench",
                "detect",
                "--imgsz",
                "64x64",
                "--runs",
                "1",
                "--json",
                "--weights",
                weights,
            ])
            .arg("--image")
            .arg(image)
            .output()
            .unwrap()
    };
    let out = bench(&img);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j: Value = serde_json::from_slice(&out.stdout).unwrap();
    // 160x120 letterboxed to a longest side of 64: 64x48, padded to 64 (multiples of 32).
    assert_eq!((j["width"].as_u64(), j["height"].as_u64()), (Some(64), Some(64)));
    assert!(j["weights"].as_str().unwrap().ends_with("gy-sim.safetensors"), "{j}");
    assert!(j["image"].as_str().unwrap().ends_with("frame.png"), "{j}");
    let missing = bench(&tmp.path().join("none.png"));
    assert_eq!(missing.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&missing.stderr).contains("none.png"));
}
