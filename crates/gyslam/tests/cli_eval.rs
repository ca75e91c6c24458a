//! The `gyslam eval` and `gyslam demo` command-line contract, run as a user would run it.

use serde_json::Value;
use std::path::Path;
use std::process::{Command, Output};

fn gyslam(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gyslam"))
        .args(args)
        .output()
        .expect("gyslam runs")
}

fn json_of(out: &Output) -> Value {
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("one JSON object on stdout")
}

fn assert_close(ours: &Value, evo: &Value, what: &str) {
    for key in ["rmse", "mean", "median", "std", "min", "max", "sse"] {
        let (a, b) = (ours[key].as_f64().unwrap(), evo[key].as_f64().unwrap());
        assert!((a - b).abs() <= 1e-6 * b.abs(), "{what} {key}: {a} vs evo {b}");
    }
}

#[test]
fn ape_and_rpe_json_reproduce_evo() {
    let Some(dir) = gy_testdata::shared!("fixtures/eval") else {
        return;
    };
    let expected: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("expected.json")).unwrap()).unwrap();
    let p = |f: &str| dir.join(f).to_string_lossy().into_owned();
    let (gt, est) = (p("fr2_desk_groundtruth.txt"), p("fr2_desk_ORB.txt"));
    let e = &expected["fr2_desk_ORB.txt"];

    let out = json_of(&gyslam(&["eval", "ape", &gt, &est, "-a", "--json"]));
    assert_close(&out, &e["ape_trans_se3"], "ape -a");
    assert_eq!(out["pairs"], e["pairs"]);
    let out = json_of(&gyslam(&["eval", "ape", &gt, &est, "-a", "-s", "--json"]));
    assert_close(&out, &e["ape_trans_sim3"], "ape -a -s");
    let out = json_of(&gyslam(&["eval", "ape", &gt, &est, "-as", "--json"]));
    assert_close(&out, &e["ape_trans_sim3"], "ape -as");
    let out = json_of(&gyslam(&["eval", "ape", &gt, &est, "--json"]));
    assert_close(&out, &e["ape_trans_none"], "ape");
    let out = json_of(&gyslam(&[
        "eval",
        "ape",
        &gt,
        &est,
        "-a",
        "--relation",
        "angle_deg",
        "--json",
    ]));
    assert_close(&out, &e["ape_angle_deg_se3"], "ape angle_deg");

    let out = json_of(&gyslam(&[
        "eval",
        "rpe",
        &gt,
        &est,
        "-a",
        "--delta",
        "10",
        "--delta-unit",
        "f",
        "--json",
    ]));
    assert_close(&out, &e["rpe_trans_10f"], "rpe 10 f");
    assert_eq!(out["pairs"], e["rpe_trans_10f"]["n"]);
    let out = json_of(&gyslam(&[
        "eval",
        "rpe",
        &gt,
        &est,
        "-a",
        "--delta",
        "1",
        "--delta-unit",
        "m",
        "--relation",
        "angle_deg",
        "--json",
    ]));
    assert_close(&out, &e["rpe_angle_deg_1m"], "rpe 1 m angle");
    assert_eq!(out["pairs"], e["rpe_angle_deg_1m"]["n"]);
}

#[test]
fn table_plot_and_aligned_trajectory() {
    let Some(dir) = gy_testdata::shared!("fixtures/eval") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let png = tmp.path().join("ape.png");
    let aligned = tmp.path().join("aligned.txt");
    let gt = dir.join("freiburg1_xyz-groundtruth.txt");
    let est = dir.join("freiburg1_xyz-rgbdslam.txt");
    let out = Command::new(env!("CARGO_BIN_EXE_gyslam"))
        .args(["eval", "ape"])
        .args([&gt, &est])
        .args(["-a", "--plot"])
        .arg(&png)
        .arg("--save-aligned")
        .arg(&aligned)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let table = String::from_utf8(out.stdout).unwrap();
    assert!(
        table.starts_with("APE w.r.t. translation part (m)\n(with SE(3) Umeyama alignment)"),
        "{table}"
    );
    assert!(table.contains("      rmse\t0.013470"), "{table}");
    let img = image_size(&png);
    assert_eq!(img, (1280, 1100));
    // The saved estimate is already aligned: evaluating it without alignment gives the same rmse.
    let again = json_of(
        &Command::new(env!("CARGO_BIN_EXE_gyslam"))
            .args(["eval", "ape"])
            .arg(&gt)
            .arg(&aligned)
            .arg("--json")
            .output()
            .unwrap(),
    );
    assert!((again["rmse"].as_f64().unwrap() - 0.013470088849733695).abs() < 1e-9);
}

fn image_size(path: &Path) -> (u32, u32) {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "a PNG file");
    let w = u32::from_be_bytes(bytes[16..20].try_into().unwrap());
    let h = u32::from_be_bytes(bytes[20..24].try_into().unwrap());
    (w, h)
}

/// Write `text` to a file in `dir` and return its path as a string.
fn file(dir: &Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.to_string_lossy().into_owned()
}

/// A bad-input run: exit code 2, one line on stderr that contains `needle`, nothing on stdout.
fn assert_bad_input(args: &[&str], needle: &str) {
    let out = gyslam(args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "args {args:?}: stderr {stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "one line: {stderr}");
    assert!(stderr.contains(needle), "expected `{needle}` in: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(out.stdout.is_empty());
}

const GOOD: &str = "1.0 0 0 0 0 0 0 1\n2.0 1 0 0 0 0 0 1\n3.0 1 1 0 0 0 0 1\n4.0 0 1 1 0 0 0 1\n";

#[test]
fn bad_input_exits_2_with_one_line() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let good = file(d, "good.txt", GOOD);
    // (file name, content, what the error must say); each is given as the estimate.
    let cases = [
        (
            "malformed.txt",
            "1.0 0 0 0 0 0 0 1\n2.0 1 0 0 0 0 1\n",
            "malformed.txt:2: expected 8 values",
        ),
        (
            "word.txt",
            "1.0 0 0 0 0 0 0 1\n2.0 1 zero 0 0 0 0 1\n",
            "word.txt:2: ty: `zero` is not a number",
        ),
        (
            "backwards.txt",
            "1.0 0 0 0 0 0 0 1\n3.0 1 0 0 0 0 0 1\n2.0 1 1 0 0 0 0 1\n",
            "backwards.txt:3: timestamps must increase",
        ),
        (
            "repeated.txt",
            "1.0 0 0 0 0 0 0 1\n1.0 1 0 0 0 0 0 1\n2.0 1 1 0 0 0 0 1\n",
            "repeated.txt:2: timestamps must increase",
        ),
        (
            "later.txt",
            "100.0 0 0 0 0 0 0 1\n101.0 1 0 0 0 0 0 1\n",
            "found no matching timestamps",
        ),
        (
            "zeroq.txt",
            "1.0 0 0 0 0 0 0 1\n2.0 1 0 0 0 0 0 0\n",
            "zeroq.txt:2: quaternion (0, 0, 0, 0) has (near) zero norm",
        ),
        ("empty.txt", "# nothing here\n\n", "empty.txt: trajectory has no poses"),
    ];
    let missing = d.join("missing.txt").to_string_lossy().into_owned();
    let dir_path = d.to_string_lossy().into_owned();
    for metric in ["ape", "rpe"] {
        assert_bad_input(&["eval", metric, &good, &missing], "missing.txt");
        assert_bad_input(&["eval", metric, &missing, &good], "missing.txt");
        assert_bad_input(&["eval", metric, &good, &dir_path], &dir_path);
        for (name, content, needle) in cases {
            let bad = file(d, name, content);
            assert_bad_input(&["eval", metric, &good, &bad], needle);
        }
        // As the reference, the same files fail alike, except that a repeated stamp is allowed.
        for (name, content, needle) in cases.iter().filter(|c| c.0 != "repeated.txt" && c.0 != "later.txt") {
            let bad = file(d, name, content);
            assert_bad_input(&["eval", metric, &bad, &good], needle);
        }
    }
    // Degenerate alignment: all poses at one point.
    let still = file(
        d,
        "still.txt",
        "1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 0 1\n3.0 0 0 0 0 0 0 1\n",
    );
    assert_bad_input(
        &["eval", "ape", &still, &still, "-a"],
        "alignment failed: degenerate covariance rank",
    );
    assert_bad_input(&["eval", "ape", &still, &still, "-a"], "--align-origin");
    assert_bad_input(
        &["eval", "rpe", &good, &good, "--delta", "10"],
        "produced an empty index list",
    );
    assert_bad_input(
        &["eval", "rpe", &good, &good, "--delta", "0.5", "--delta-unit", "f"],
        "positive integer",
    );
    assert_bad_input(&["eval", "ape", &good, &good, "--t-max-diff", "-1"], "--t-max-diff");
    // Usage errors are clap's, also exit code 2.
    assert_eq!(gyslam(&["eval", "ape", &good]).status.code(), Some(2));
    assert_eq!(
        gyslam(&["eval", "ape", &good, &good, "--relation", "full"])
            .status
            .code(),
        Some(2)
    );
}

#[test]
fn repeated_reference_stamps_are_kept_with_a_warning() {
    let tmp = tempfile::tempdir().unwrap();
    let gt = file(
        tmp.path(),
        "gt.txt",
        "1.0 0 0 0 0 0 0 1\n2.0 1 0 0 0 0 0 1\n2.0 1 0 0 0 0 0 1\n3.0 1 1 0 0 0 0 1\n",
    );
    let est = file(tmp.path(), "est.txt", GOOD);
    let out = gyslam(&["eval", "ape", &gt, &est, "--json"]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("warning:"));
    assert_eq!(json_of(&out)["pairs"], 3);
}

#[test]
fn t_offset_shifts_the_estimate() {
    let tmp = tempfile::tempdir().unwrap();
    let gt = file(tmp.path(), "gt.txt", GOOD);
    let shifted = file(
        tmp.path(),
        "est.txt",
        &GOOD
            .replace("1.0 0", "11.0 0")
            .replace("2.0 1", "12.0 1")
            .replace("3.0 1", "13.0 1")
            .replace("4.0 0", "14.0 0"),
    );
    let out = json_of(&gyslam(&["eval", "ape", &gt, &shifted, "--t-offset", "-10", "--json"]));
    assert_eq!(out["pairs"], 4);
    assert_eq!(out["rmse"], 0.0);
    // evo's spelling of the flags gives the same result, so evo command lines carry over.
    let evo = json_of(&gyslam(&[
        "eval",
        "ape",
        &gt,
        &shifted,
        "--t_offset",
        "-10",
        "--t_max_diff",
        "0.01",
        "--pose_relation",
        "trans",
        "--json",
    ]));
    assert_eq!(evo, out);
    let rpe = |flags: &[&str]| {
        let mut args = vec!["eval", "rpe", gt.as_str(), shifted.as_str(), "--json"];
        args.extend_from_slice(flags);
        json_of(&gyslam(&args))
    };
    assert_eq!(
        rpe(&["--t_offset", "-10", "--delta_unit", "f", "--all_pairs"]),
        rpe(&["--t-offset", "-10", "--delta-unit", "f", "--all-pairs"])
    );
}

#[test]
fn the_shipped_example_pair_evaluates_as_evo_does() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/demo");
    let out = Command::new(env!("CARGO_BIN_EXE_gyslam"))
        .args(["eval", "ape"])
        .arg(root.join("groundtruth.txt"))
        .arg(root.join("estimate.txt"))
        .arg("-a")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    // evo 1.38.1 on examples/demo with -a gives rmse 0.039834 (docs/BENCHMARKS.md).
    assert!(text.contains("      rmse\t0.039834"), "{text}");
}

#[test]
fn demo_runs_the_pipeline_on_a_simulated_sequence() {
    let tmp = tempfile::tempdir().unwrap();
    let out_dir = tmp.path().join("demo");
    let out = Command::new(env!("CARGO_BIN_EXE_gyslam"))
        .arg("demo")
        .arg("--out")
        .arg(&out_dir)
        // Enough of the xyz motion for a well-posed alignment (60 frames are nearly a line).
        .arg("--frames")
        .arg("150")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("rmse"), "{text}");
    for f in [
        "ape.png",
        "rpe.png",
        "run/trajectory.txt",
        "run/stats.json",
        "sequence/rgb.txt",
    ] {
        assert!(out_dir.join(f).is_file(), "{f}");
    }
}

#[test]
fn align_origin_moves_the_first_pose_onto_the_reference() {
    let tmp = tempfile::tempdir().unwrap();
    // A pure rotation about a fixed centre, estimated in a frame turned and shifted from the
    // reference's: -a is degenerate here, --align-origin is exact.
    let mut reference = String::new();
    let mut estimate = String::new();
    let offset = nalgebra::Isometry3::new(
        nalgebra::Vector3::new(1.0, -2.0, 0.5),
        nalgebra::Vector3::new(0.1, 0.2, -0.3),
    );
    for k in 0..20 {
        let pose = nalgebra::Isometry3::new(
            nalgebra::Vector3::zeros(),
            nalgebra::Vector3::new(0.0, 0.05 * k as f64, 0.0),
        );
        let moved = offset * pose;
        for (text, p) in [(&mut reference, pose), (&mut estimate, moved)] {
            let (t, q) = (p.translation.vector, p.rotation.coords);
            text.push_str(&format!(
                "{k}.0 {} {} {} {} {} {} {}\n",
                t.x, t.y, t.z, q.x, q.y, q.z, q.w
            ));
        }
    }
    let (r, e) = (tmp.path().join("ref.txt"), tmp.path().join("est.txt"));
    std::fs::write(&r, reference).unwrap();
    std::fs::write(&e, estimate).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_gyslam"))
        .args(["eval", "ape"])
        .arg(&r)
        .arg(&e)
        .args(["--align-origin", "--json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["rmse"].as_f64().unwrap() < 1e-9, "{v}");
    assert_eq!(v["alignment"], "origin");
    let both = Command::new(env!("CARGO_BIN_EXE_gyslam"))
        .args(["eval", "ape"])
        .arg(&r)
        .arg(&e)
        .args(["--align-origin", "-a"])
        .output()
        .unwrap();
    assert_eq!(both.status.code(), Some(2), "--align-origin with -a is a usage error");
}
