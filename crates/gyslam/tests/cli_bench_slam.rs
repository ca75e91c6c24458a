//! `gyslam bench slam`: the paper-layout tables from a small suite, and bad input.

use std::path::Path;
use std::process::{Command, Output};

fn gyslam(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gyslam"))
        .args(args)
        .output()
        .expect("gyslam runs")
}

fn simulate(dir: &Path, camera: &str, frames: usize) {
    let r = gyslam(&[
        "sim",
        "--camera",
        camera,
        "--agents",
        "walking",
        "--frames",
        &frames.to_string(),
        "--seed",
        "5",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
}

#[test]
fn a_suite_gives_tables_7_8_9_12_csvs_and_plots() {
    let tmp = tempfile::tempdir().unwrap();
    let suite = tmp.path().join("suite");
    simulate(&suite.join("walk_half"), "halfsphere", 40);
    simulate(&suite.join("walk_rpy"), "rpy", 40);
    std::fs::create_dir_all(suite.join("not_a_sequence")).unwrap();
    let report = tmp.path().join("report");
    let r = gyslam(&[
        "bench",
        "slam",
        "--suite",
        suite.to_str().unwrap(),
        "--runs",
        "1",
        "--modes",
        "none,box",
        "--out",
        report.to_str().unwrap(),
        "--sequential",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let md = std::fs::read_to_string(report.join("report.md")).unwrap();
    for title in [
        "Table 7: ATE",
        "Table 8: translational RPE",
        "Table 9: rotational RPE",
        "Table 12",
    ] {
        assert!(md.contains(title), "{title} missing:\n{md}");
    }
    assert!(md.contains("| walk_rpy |") && md.contains("| walk_half |"));
    let ate = std::fs::read_to_string(report.join("table7_ate.csv")).unwrap();
    let lines: Vec<&str> = ate.lines().collect();
    assert_eq!(
        lines[0],
        "sequence,none RMSE,none mean,box RMSE,box mean,box RMSE improvement %,box mean improvement %"
    );
    assert_eq!(lines.len(), 3, "two sequences: {ate}");
    // The numbers are evo's: the box run's RMSE equals `eval ape -a` on its trajectory.
    let half = lines.iter().find(|l| l.starts_with("walk_half")).unwrap();
    let box_rmse: f64 = half.split(',').nth(3).unwrap().parse().unwrap();
    let e = gyslam(&[
        "eval",
        "ape",
        suite.join("walk_half/groundtruth.txt").to_str().unwrap(),
        report.join("runs/walk_half/box/0/trajectory.txt").to_str().unwrap(),
        "-a",
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&e.stdout).unwrap();
    assert!(
        (v["rmse"].as_f64().unwrap() - box_rmse).abs() < 1e-5,
        "{v} vs {box_rmse}"
    );
    let runs = std::fs::read_to_string(report.join("runs.csv")).unwrap();
    assert_eq!(runs.lines().count(), 1 + 4);
    assert!(
        runs.lines()
            .any(|l| l.starts_with("walk_rpy,") && l.contains(",origin,")),
        "{runs}"
    );
    for f in [
        "table8_rpe_trans.csv",
        "table9_rpe_rot.csv",
        "table12_timing.csv",
        "moving_inliers.csv",
        "plots/walk_half_box_ate.png",
    ] {
        assert!(report.join(f).is_file(), "{f}");
    }
    // Simulator sequences: every run counts its inliers on moving objects, and those on
    // their rims.
    let header: Vec<&str> = runs.lines().next().unwrap().split(',').collect();
    let column = |name: &str| {
        header
            .iter()
            .position(|&h| h == name)
            .unwrap_or_else(|| panic!("{name}: {runs}"))
    };
    let (inliers, on_moving, rim) = (
        column("inliers"),
        column("inliers_on_moving"),
        column("inliers_at_moving_rim"),
    );
    for l in runs.lines().skip(1) {
        let fields: Vec<u64> = l.split(',').map(|f| f.parse().unwrap_or(u64::MAX)).collect();
        let (inliers, on_moving, rim) = (fields[inliers], fields[on_moving], fields[rim]);
        assert!(inliers > 0 && on_moving + rim <= inliers, "{l}");
    }
    assert!(md.contains("Tracking inliers on moving objects"), "{md}");
    // Across the suite: box against none, from the same medians as Table 7. One run a mode,
    // so the medians are runs.csv's figures (6 decimals; Table 7's 5 decimals of a metre
    // would leave the ratio of two 3-mm figures uncertain by 0.3%).
    assert!(md.contains("Across sequences"), "{md}");
    let run_rmse = |sequence: &str, mode: &str| -> f64 {
        let l = runs
            .lines()
            .find(|l| l.starts_with(&format!("{sequence},{mode},0,")))
            .unwrap_or_else(|| panic!("{sequence} {mode} in {runs}"));
        l.split(',').nth(3).unwrap().parse().unwrap()
    };
    let ratios: Vec<f64> = lines[1..]
        .iter()
        .map(|l| {
            let sequence = l.split(',').next().unwrap();
            run_rmse(sequence, "box") / run_rmse(sequence, "none")
        })
        .collect();
    let want = (ratios.iter().map(|r| r.ln()).sum::<f64>() / 2.0).exp();
    let across = std::fs::read_to_string(report.join("across_sequences.csv")).unwrap();
    let row = across
        .lines()
        .find(|l| l.starts_with("box,none,"))
        .expect("box against none");
    let f: Vec<&str> = row.split(',').collect();
    assert!((f[2].parse::<f64>().unwrap() - want).abs() < 1e-3, "{row} vs {want}");
    let wins = ratios.iter().filter(|&&r| r < 1.0).count();
    assert_eq!((f[3], f[4]), (wins.to_string().as_str(), "2"), "{across}");
    assert_eq!(across.lines().count(), 3, "two ordered pairs: {across}");
    // The runs' spread: one run, so its median is Table 7's figure; and one rank test per
    // sequence (box against none), which one run a side cannot make significant.
    let spread = std::fs::read_to_string(report.join("ate_spread.csv")).unwrap();
    assert_eq!(spread.lines().count(), 1 + 4, "{spread}");
    let half_box = spread
        .lines()
        .find(|l| l.starts_with("walk_half,box,1,"))
        .expect("walk_half box");
    let median: f64 = half_box.split(',').nth(3).unwrap().parse().unwrap();
    assert!((median - box_rmse).abs() < 1e-5, "{half_box} vs {box_rmse}");
    let tests = std::fs::read_to_string(report.join("ate_rank_tests.csv")).unwrap();
    assert_eq!(
        tests.lines().next(),
        Some("sequence,mode,against,median_ratio,u,p,verdict")
    );
    assert_eq!(tests.lines().count(), 1 + 2, "{tests}");
    assert!(
        tests
            .lines()
            .skip(1)
            .all(|l| l.contains(",box,none,") && l.ends_with(",1.0000,within the spread")),
        "{tests}"
    );
    assert!(
        md.contains("ATE RMSE over the runs (mm)") && md.contains("smallest p the test can give is 1.0000"),
        "{md}"
    );
    // Its picture: every run of the two sequences and two modes.
    let png = image::open(report.join("ate_spread.png")).expect("ate_spread.png");
    assert!(png.width() >= 640 && png.height() > 400);
}

#[test]
fn bad_modes_and_empty_suites_are_bad_input() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("r");
    for (suite, extra) in [
        (tmp.path().to_path_buf(), vec![]),
        (tmp.path().to_path_buf(), vec!["--modes", "none,magic"]),
        (tmp.path().join("missing"), vec![]),
    ] {
        let mut args = vec![
            "bench",
            "slam",
            "--suite",
            suite.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend(extra);
        let r = gyslam(&args);
        assert_eq!(r.status.code(), Some(2), "{}", String::from_utf8_lossy(&r.stderr));
    }
}

/// The shipped detector's "simulator only" warning comes once for a sequence that is not
/// simulated, however many runs the benchmark makes of it.
#[test]
fn the_simulator_only_warning_comes_once_per_sequence() {
    if !gy_detect::shipped::available() {
        eprintln!("skipped: models/gy-sim.safetensors was absent at build time");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let suite = tmp.path().join("suite");
    let seq = suite.join("walk_rpy");
    simulate(&seq, "rpy", 12);
    std::fs::remove_file(seq.join("instances.txt")).unwrap();
    let r = gyslam(&[
        "bench",
        "slam",
        "--suite",
        suite.to_str().unwrap(),
        "--runs",
        "2",
        "--modes",
        "box",
        "--detector",
        "gy",
        "--out",
        tmp.path().join("report").to_str().unwrap(),
        "--sequential",
    ]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{err}");
    assert_eq!(err.matches("trained on gyslam's simulator only").count(), 1, "{err}");
}
