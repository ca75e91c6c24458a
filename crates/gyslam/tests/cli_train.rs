//! The `gyslam train` and `gyslam val` command-line contract: outputs of a run, exact resume,
//! and bad datasets reported (never a panic mid-epoch).

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn gyslam(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gyslam")).args(args).output().unwrap()
}

fn ok(out: &Output) {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

/// A small simulator dataset (images at 160x120 so a run takes a few seconds).
fn dataset(dir: &Path, images: usize) -> PathBuf {
    let out = dir.join("data");
    ok(&gyslam(&[
        "sim",
        "detection-dataset",
        "--seed",
        "3",
        "--images",
        &images.to_string(),
        "--size",
        "160x120",
        "--out",
        out.to_str().unwrap(),
    ]));
    out.join("data.yaml")
}

fn train(data: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "train",
        "--data",
        data.to_str().unwrap(),
        "--batch",
        "4",
        "--imgsz",
        "64",
        "--out",
        out.to_str().unwrap(),
        "--workers",
        "2",
    ];
    args.extend_from_slice(extra);
    gyslam(&args)
}

#[test]
fn a_run_writes_results_checkpoints_and_validates() {
    let tmp = tempfile::tempdir().unwrap();
    let data = dataset(tmp.path(), 20);
    let out = tmp.path().join("run");
    ok(&train(&data, &out, &["--epochs", "2"]));
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 3, "{csv}");
    assert!(lines[0].starts_with("epoch,train/box_loss,train/obj_loss,train/cls_loss,metrics/precision"));
    let first: Vec<f64> = lines[1].split(',').map(|v| v.parse().unwrap()).collect();
    assert_eq!(first.len(), 14);
    assert!(first[1] > 0.0 && first[2] > 0.0 && first[3] > 0.0, "{csv}");
    for f in [
        "best.safetensors",
        "last.safetensors",
        "last_state.safetensors",
        "results.png",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    let w = gy_detect::nn::Weights::load(&out.join("last.safetensors")).unwrap();
    assert_eq!(w.metadata["model"], "gy");
    assert_eq!(w.metadata["names"], "person,robot,package");
    assert_eq!(w.metadata["imgsz"], "64");
    assert!(w.tensors.contains_key("model.0.conv.weight") && w.tensors.contains_key("model.0.bn.running_var"));
    // val takes model and size from the metadata; the JSON is eval map's.
    let v = gyslam(&[
        "val",
        "--data",
        data.to_str().unwrap(),
        "--weights",
        out.join("last.safetensors").to_str().unwrap(),
        "--json",
    ]);
    ok(&v);
    let j: Value = serde_json::from_slice(&v.stdout).unwrap();
    assert!(j["map50"].as_f64().unwrap() >= 0.0 && j["map"].as_f64().unwrap() <= j["map50"].as_f64().unwrap());
    assert_eq!(j["per_class"].as_array().unwrap().len(), 3);
    // Fine-tuning from the run's weights: every tensor fits; weights of another model do not.
    let fine = tmp.path().join("fine");
    let r = train(
        &data,
        &fine,
        &[
            "--epochs",
            "1",
            "--weights",
            out.join("last.safetensors").to_str().unwrap(),
        ],
    );
    ok(&r);
    assert!(
        String::from_utf8_lossy(&r.stderr).contains("transferred"),
        "{}",
        String::from_utf8_lossy(&r.stderr)
    );
    // Keeping the anchors still says how well they fit: a box no anchor fits is never learnt.
    let r = train(&data, &fine, &["--epochs", "1", "--noautoanchor"]);
    ok(&r);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        err.contains("anchors kept (--noautoanchor)") && err.contains("Best Possible Recall"),
        "{err}"
    );
    // The initial weights' anchors come with them (yolov5 without --cfg): the head was trained
    // for those. Weights whose anchors are 1.5 times the run's keep theirs through a fine-tune.
    let mut w = gy_detect::nn::Weights::load(&out.join("last.safetensors")).unwrap();
    let name = w.tensors.keys().find(|k| k.ends_with(".anchors")).unwrap().clone();
    let scaled: Vec<f32> = w.tensors[&name].1.iter().map(|v| v * 1.5).collect();
    w.tensors.get_mut(&name).unwrap().1 = scaled.clone();
    let wide = tmp.path().join("wide.safetensors");
    w.save_all(&wide).unwrap();
    let kept = tmp.path().join("kept");
    let r = train(
        &data,
        &kept,
        &["--epochs", "1", "--noautoanchor", "--weights", wide.to_str().unwrap()],
    );
    ok(&r);
    assert!(String::from_utf8_lossy(&r.stderr).contains("anchors from"));
    let after = gy_detect::nn::Weights::load(&kept.join("last.safetensors")).unwrap();
    // (Equal up to the f32 rounding of the grid-unit <-> pixel round trip.)
    for (a, b) in after.tensors[&name].1.iter().zip(&scaled) {
        assert!((a - b).abs() <= 1e-5 * b.abs(), "{a} vs {b}");
    }
    let foreign = tmp.path().join("foreign.safetensors");
    gy_detect::nn::Weights::save(&foreign, &[("x.weight", vec![2], &[1.0, 2.0])]).unwrap();
    let r = train(&data, &fine, &["--epochs", "1", "--weights", foreign.to_str().unwrap()]);
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("no tensor fits"));
    // The detector reads the trained weights.
    let img = std::fs::read_dir(tmp.path().join("data/images/val"))
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    ok(&gyslam(&[
        "detect",
        "--weights",
        out.join("best.safetensors").to_str().unwrap(),
        "--source",
        img.to_str().unwrap(),
        "--imgsz",
        "64",
        "--json",
    ]));
}

#[test]
fn resume_continues_exactly() {
    let tmp = tempfile::tempdir().unwrap();
    let data = dataset(tmp.path(), 12);
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    ok(&train(&data, &a, &["--epochs", "2"]));
    ok(&train(&data, &b, &["--epochs", "2", "--stop-after", "1"]));
    assert_eq!(
        std::fs::read_to_string(b.join("results.csv")).unwrap().lines().count(),
        2
    );
    ok(&train(&data, &b, &["--epochs", "2", "--resume"]));
    // Tensors compared (safetensors writes its metadata map in no fixed order).
    let load = |d: &Path| gy_detect::nn::Weights::load(&d.join("last.safetensors")).unwrap();
    let (wa, wb) = (load(&a), load(&b));
    assert_eq!(wa.tensors.len(), wb.tensors.len());
    for (name, (shape, v)) in &wa.tensors {
        let (sb, vb) = &wb.tensors[name];
        assert!(
            shape == sb && v == vb,
            "{name}: the resumed run must end with the uninterrupted run's weights"
        );
    }
    assert_eq!(wa.metadata, wb.metadata);
    assert_eq!(
        std::fs::read_to_string(a.join("results.csv")).unwrap(),
        std::fs::read_to_string(b.join("results.csv")).unwrap()
    );
    // Finished runs and changed settings are refused.
    let again = train(&data, &b, &["--epochs", "2", "--resume"]);
    assert_eq!(again.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&again.stderr).contains("already finished"));
    let other = train(&data, &b, &["--epochs", "3", "--resume", "--seed", "9"]);
    assert_eq!(other.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&other.stderr).contains("seed"));
    let other = train(&data, &b, &["--epochs", "3", "--resume", "--ema-decay", "0.99"]);
    assert_eq!(other.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&other.stderr).contains("--ema-decay 0.9999"));
}

#[test]
fn bad_datasets_are_reported_not_panicked_on() {
    let tmp = tempfile::tempdir().unwrap();
    let data = dataset(tmp.path(), 12);
    let labels = tmp.path().join("data/labels/train");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&labels).unwrap().map(|e| e.unwrap().path()).collect();
    files.sort();
    // A label outside [0, 1] and a corrupt image: skipped with warnings, the run goes on.
    std::fs::write(&files[0], "0 1.5 0.5 0.2 0.2\n").unwrap();
    let images = tmp.path().join("data/images/train");
    let stem = files[1].file_stem().unwrap().to_str().unwrap().to_string();
    std::fs::write(images.join(format!("{stem}.png")), b"not a png").unwrap();
    // An empty label file is a background image.
    std::fs::write(&files[2], "").unwrap();
    let out = tmp.path().join("run");
    let r = train(&data, &out, &["--epochs", "1"]);
    ok(&r);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(err.contains("2 skipped"), "{err}");
    assert!(
        err.contains("outside [0, 1]") && err.contains("unreadable image"),
        "{err}"
    );
    // A class id >= nc is an error naming the file.
    std::fs::write(&files[3], "7 0.5 0.5 0.2 0.2\n").unwrap();
    let r = train(&data, &out, &["--epochs", "1"]);
    assert_eq!(r.status.code(), Some(2));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        err.contains(files[3].to_str().unwrap()) && err.contains("class 7"),
        "{err}"
    );
    std::fs::write(&files[3], "0 0.5 0.5 0.2 0.2\n").unwrap();
    // Options and paths.
    // `--device cuda` comes with a bad --imgsz: a build or a machine without the GPU path stops
    // at the device (exit 2, the reason); a cuda build on a machine with a GPU opens it and
    // then stops at the image size, before any training.
    for (extra, needle) in [
        (&["--imgsz", "100"][..], "multiple of 32"),
        (&["--ema-decay", "1.5"][..], "--ema-decay must be in [0, 1)"),
        (&["--ema-tau", "0"][..], "--ema-tau must be a positive"),
        (&["--device", "cuda", "--imgsz", "100"][..], "CUDA"),
    ] {
        let mut args = vec!["--epochs", "1"];
        args.extend(extra);
        let r = gyslam(
            &[
                &[
                    "train",
                    "--data",
                    data.to_str().unwrap(),
                    "--out",
                    out.to_str().unwrap(),
                ],
                &args[..],
            ]
            .concat(),
        );
        assert_eq!(r.status.code(), Some(2));
        let err = String::from_utf8_lossy(&r.stderr);
        let gpu_opened = cfg!(feature = "cuda") && err.contains("training on") && err.contains("multiple of 32");
        assert!(err.contains(needle) || gpu_opened, "{err}");
    }
    let hyp = tmp.path().join("hyp.yaml");
    std::fs::write(&hyp, "lr0: 0.01\nmixup: 0.2\n").unwrap();
    let r = train(&data, &out, &["--epochs", "1", "--hyp", hyp.to_str().unwrap()]);
    assert_eq!(r.status.code(), Some(2));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(err.contains("hyp.yaml") && err.contains("mixup"), "{err}");
    let missing = tmp.path().join("nope.yaml");
    let r = train(&missing, &out, &["--epochs", "1"]);
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("nope.yaml"));
}

/// The shipped model on a validation set from seeds it never saw. The goal is an
/// mAP@0.5 of at least 0.90; the shipped model reaches 0.822 (docs/BENCHMARKS.md, 300 unseen
/// images), so this is a regression guard at its level, not the goal.
#[test]
fn the_shipped_model_generalises_to_unseen_seeds() {
    if !gy_detect::shipped::available() {
        eprintln!("skipped: models/gy-sim.safetensors was absent at build time");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("unseen");
    ok(&gyslam(&[
        "sim",
        "detection-dataset",
        "--seed",
        "4242",
        "--images",
        "120",
        "--out",
        out.to_str().unwrap(),
    ]));
    // Score every image (the generator's own val split is a tenth of them).
    let yaml = tmp.path().join("unseen.yaml");
    std::fs::write(
        &yaml,
        format!(
            "path: {}\ntrain: images/train\nval: images/train\nnc: 3\nnames: [person, robot, package]\n",
            out.display()
        ),
    )
    .unwrap();
    let v = gyslam(&["val", "--data", yaml.to_str().unwrap(), "--json"]);
    ok(&v);
    let j: Value = serde_json::from_slice(&v.stdout).unwrap();
    let map50 = j["map50"].as_f64().unwrap();
    // 0.818 on these 108 images with the shipped model (0.818 for the one before it too, 0.802
    // for the one before that, 0.772 for the one fine-tuned 11 epochs to patterned shirts;
    // 0.741 for the 52-epoch model).
    assert!(map50 >= 0.72, "mAP@0.5 {map50} on unseen seeds: {j}");
}
