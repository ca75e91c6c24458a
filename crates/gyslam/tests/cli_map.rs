//! `gyslam eval map`: val.py's figures from YOLO files on disk (the fixture's scenario written
//! as label and prediction files), and bad input.

use std::process::Command;

fn gyslam(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_gyslam"))
        .args(args)
        .output()
        .expect("gyslam runs")
}

#[test]
fn the_fixture_scenario_from_files_gives_val_py_figures() {
    let Some(path) = gy_testdata::shared!("fixtures/train/map_fixture.json") else {
        return;
    };
    let f: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let (labels, pred) = (tmp.path().join("labels"), tmp.path().join("pred"));
    std::fs::create_dir_all(&labels).unwrap();
    std::fs::create_dir_all(&pred).unwrap();
    for im in f["images"].as_array().unwrap() {
        let (w, h) = (im["width"].as_f64().unwrap(), im["height"].as_f64().unwrap());
        let id = im["id"].as_u64().unwrap();
        let xywh = |b: &[serde_json::Value]| {
            let v: Vec<f64> = b.iter().map(|x| x.as_f64().unwrap()).collect();
            let (x1, y1, x2, y2) = (v[0], v[1], v[2], v[3]);
            format!(
                "{} {} {} {}",
                (x1 + x2) / 2.0 / w,
                (y1 + y2) / 2.0 / h,
                (x2 - x1) / w,
                (y2 - y1) / h
            )
        };
        let gt = im["gt"].as_array().unwrap();
        if !gt.is_empty() {
            let text: String = gt
                .iter()
                .map(|g| format!("{} {}\n", g[0].as_u64().unwrap(), xywh(&g.as_array().unwrap()[1..5])))
                .collect();
            std::fs::write(labels.join(format!("im{id:03}.txt")), text).unwrap();
        }
        let preds = im["pred"].as_array().unwrap();
        if !preds.is_empty() {
            let text: String = preds
                .iter()
                .map(|p| {
                    let p = p.as_array().unwrap();
                    format!(
                        "{} {} {}\n",
                        p[5].as_u64().unwrap(),
                        xywh(&p[0..4]),
                        p[4].as_f64().unwrap()
                    )
                })
                .collect();
            std::fs::write(pred.join(format!("im{id:03}.txt")), text).unwrap();
        }
    }
    let r = gyslam(&[
        "eval",
        "map",
        "--labels",
        labels.to_str().unwrap(),
        "--pred",
        pred.to_str().unwrap(),
        "--json",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let out: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    let e = &f["expected"];
    for key in ["map50", "map", "mp", "mr"] {
        let (a, b) = (out[key].as_f64().unwrap(), e[key].as_f64().unwrap());
        assert!((a - b).abs() < 1e-9, "{key}: {a} vs {b}");
    }
    let per_class = out["per_class"].as_array().unwrap();
    assert_eq!(per_class.len(), 3);
    for (k, c) in per_class.iter().enumerate() {
        for (key, want) in [("p", "P"), ("r", "R"), ("ap50", "AP50"), ("ap", "AP")] {
            let (a, b) = (c[key].as_f64().unwrap(), e[want][k].as_f64().unwrap());
            assert!((a - b).abs() < 1e-9, "class {k} {key}: {a} vs {b}");
        }
    }
    assert_eq!(out["labels"], e["n_gt"]);
    assert_eq!(out["predictions"], e["n_pred"]);
}

#[test]
fn malformed_files_are_bad_input_naming_file_and_line() {
    let tmp = tempfile::tempdir().unwrap();
    let (labels, pred) = (tmp.path().join("labels"), tmp.path().join("pred"));
    std::fs::create_dir_all(&labels).unwrap();
    std::fs::create_dir_all(&pred).unwrap();
    std::fs::write(labels.join("a.txt"), "0 0.5 0.5 0.2 0.2\n").unwrap();
    std::fs::write(pred.join("a.txt"), "0 0.5 0.5 0.2 0.2 0.9\n0 0.5 0.5 0.2\n").unwrap();
    let r = gyslam(&[
        "eval",
        "map",
        "--labels",
        labels.to_str().unwrap(),
        "--pred",
        pred.to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(stderr.contains("a.txt:2"), "{stderr}");
    // A perfect prediction: 0.995, yolov5's well-known ceiling (the interpolated envelope is 0 at
    // recall exactly 1, so the last trapezoid counts half).
    std::fs::write(pred.join("a.txt"), "0 0.5 0.5 0.2 0.2 0.9\n").unwrap();
    let r = gyslam(&[
        "eval",
        "map",
        "--labels",
        labels.to_str().unwrap(),
        "--pred",
        pred.to_str().unwrap(),
        "--json",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let out: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert!((out["map50"].as_f64().unwrap() - 0.995).abs() < 1e-12, "{out}");
    let r = gyslam(&[
        "eval",
        "map",
        "--labels",
        tmp.path().join("none").to_str().unwrap(),
        "--pred",
        pred.to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(2));
}
