//! gy-dense's octree against OctoMap 1.9 itself: the same scans inserted by OctoMap
//! (tests/octomap/reference.cpp, compiled here against liboctomap-dev) and by gy-dense give
//! byte-identical `.bt` files; OctoMap reads gy-dense's files, and octomap-tools'
//! convert_octree reads them too. Skipped, with a message, where g++ or OctoMap is missing
//! (.ci/run installs liboctomap-dev and octomap-tools).

use std::path::{Path, PathBuf};
use std::process::Command;

use gy_dense::OcTree;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn reference_binary(dir: &Path) -> Option<PathBuf> {
    if !Path::new("/usr/include/octomap/octomap.h").is_file() {
        eprintln!("skipped: OctoMap headers not installed (apt-get install liboctomap-dev)");
        return None;
    }
    let source = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/octomap/reference.cpp");
    let out = dir.join("reference");
    let status = Command::new("g++")
        .args(["-O1", "-std=c++14"])
        .arg(&source)
        .arg("-o")
        .arg(&out)
        .args(["-loctomap", "-loctomath"])
        .status();
    match status {
        Ok(s) if s.success() => Some(out),
        other => {
            eprintln!("skipped: cannot compile the OctoMap reference ({other:?})");
            None
        }
    }
}

/// Scans of a box-shaped room with clutter from a few camera positions (seeded).
fn scans() -> Vec<([f32; 3], f64, Vec<[f32; 3]>)> {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut out = Vec::new();
    for s in 0..4 {
        let origin = [0.3 * s as f32, -0.2 + 0.1 * s as f32, 0.05 * s as f32];
        let mut points = Vec::new();
        for _ in 0..3000 {
            let u: f32 = rng.gen_range(-2.0..2.0);
            let v: f32 = rng.gen_range(-1.0..1.5);
            let p = match rng.gen_range(0..4) {
                0 => [u, v, 3.0],                        // far wall
                1 => [-2.0, v, rng.gen_range(0.0..3.0)], // side wall
                2 => [u, 1.5, rng.gen_range(0.0..3.0)],  // floor
                _ => [
                    rng.gen_range(-0.5..0.5),
                    rng.gen_range(0.5..1.5),
                    rng.gen_range(1.0..1.6),
                ], // a crate
            };
            points.push(p);
        }
        // One scan with a range limit, as a depth cut-off does.
        let max_range = if s == 2 { 2.5 } else { -1.0 };
        out.push((origin, max_range, points));
    }
    out
}

#[test]
fn bt_files_are_byte_identical_to_octomaps() {
    let dir = tempfile::tempdir().unwrap();
    let Some(reference) = reference_binary(dir.path()) else {
        return;
    };
    let resolution = 0.05;
    let mut text = format!("res {resolution}\n");
    let mut ours = OcTree::new(resolution);
    for (origin, max_range, points) in scans() {
        // {:e} prints the shortest text that reads back as the same f32.
        text += &format!(
            "scan {:e} {:e} {:e} {max_range} {}\n",
            origin[0],
            origin[1],
            origin[2],
            points.len()
        );
        for p in &points {
            text += &format!("{:e} {:e} {:e}\n", p[0], p[1], p[2]);
        }
        ours.insert_point_cloud(&points, origin, max_range);
    }
    let scans_path = dir.path().join("scans.txt");
    std::fs::write(&scans_path, text).unwrap();
    let theirs_path = dir.path().join("octomap.bt");
    let status = Command::new(&reference)
        .arg("build")
        .arg(&scans_path)
        .arg(&theirs_path)
        .status()
        .unwrap();
    assert!(status.success());
    let theirs = std::fs::read(&theirs_path).unwrap();
    let mine = ours.bt_bytes();
    assert!(mine.len() > 1000, "a real tree: {} bytes", mine.len());
    assert_eq!(
        String::from_utf8_lossy(&mine[..mine.iter().position(|&b| b == b'\n').unwrap()]),
        "# Octomap OcTree binary file"
    );
    if mine != theirs {
        let first = mine.iter().zip(&theirs).position(|(a, b)| a != b);
        panic!(
            "bt files differ: ours {} bytes, OctoMap's {} bytes, first difference at byte {first:?}",
            mine.len(),
            theirs.len()
        );
    }

    // OctoMap reads our file and finds the leaves we have.
    let ours_path = dir.path().join("ours.bt");
    ours.write_bt(&ours_path).unwrap();
    let out = Command::new(&reference).arg("read").arg(&ours_path).output().unwrap();
    assert!(out.status.success());
    let pruned = gy_dense::octree::parse_bt(&mine, Path::new("ours.bt")).unwrap();
    let leaves = pruned.leaves();
    let occupied = leaves
        .iter()
        .filter(|l| pruned.is_occupied_log_odds(l.log_odds))
        .count();
    assert_eq!(
        String::from_utf8_lossy(&out.stdout).trim(),
        format!("size {} leaves {} occupied {occupied}", pruned.size(), leaves.len())
    );

    // octomap-tools' convert_octree reads it too.
    if Command::new("convert_octree").arg("--help").output().is_ok() {
        let ot = dir.path().join("ours.ot");
        let out = Command::new("convert_octree")
            .arg(&ours_path)
            .arg(&ot)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        assert!(ot.is_file());
    } else {
        eprintln!("convert_octree not installed (apt-get install octomap-tools): not run");
    }
}
