//! The `gyslam orb extract` and `gyslam bench orb` command-line contract.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::Value;
use std::path::Path;
use std::process::{Command, Output};

fn gyslam<I: AsRef<std::ffi::OsStr>>(args: impl IntoIterator<Item = I>) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gyslam"))
        .args(args)
        .output()
        .expect("gyslam runs")
}

/// A colour test image with sharp-cornered rectangles everywhere.
fn write_textured_png(path: &Path, w: u32, h: u32) {
    let mut img = image::RgbImage::from_pixel(w, h, image::Rgb([120, 110, 100]));
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let mut rnd = |n: u32| rng.gen_range(0..n);
    for _ in 0..900 {
        let (x, y, s) = (rnd(w), rnd(h), 3 + rnd(40));
        let c = image::Rgb([rnd(256) as u8, rnd(256) as u8, rnd(256) as u8]);
        for yy in y..(y + s).min(h) {
            for xx in x..(x + s * 2 / 3 + 2).min(w) {
                img.put_pixel(xx, yy, c);
            }
        }
    }
    img.save(path).unwrap();
}

fn assert_bad_input(out: &Output, needle: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "one line: {stderr}");
    assert!(stderr.contains(needle), "expected `{needle}` in {stderr}");
    assert!(!stderr.contains("panicked"));
}

#[test]
fn extract_json_and_drawing() {
    let tmp = tempfile::tempdir().unwrap();
    let img = tmp.path().join("tex.png");
    write_textured_png(&img, 640, 480);
    let drawn = tmp.path().join("drawn.png");
    let out = gyslam([
        "orb".as_ref(),
        "extract".as_ref(),
        img.as_os_str(),
        "--json".as_ref(),
        "--draw".as_ref(),
        drawn.as_os_str(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j: Value = serde_json::from_slice(&out.stdout).unwrap();
    let kps = j["keypoints"].as_array().unwrap();
    let descs = j["descriptors"].as_array().unwrap();
    assert!(kps.len() > 900 && kps.len() <= 1010, "{}", kps.len());
    assert_eq!(kps.len(), descs.len());
    for key in ["x", "y", "level", "angle", "response", "size"] {
        assert!(kps[0][key].is_number(), "keypoint key {key}");
    }
    for d in descs {
        let d = d.as_str().unwrap();
        assert_eq!(d.len(), 64);
        assert!(d.chars().all(|c| c.is_ascii_hexdigit() && !c.is_ascii_uppercase()));
    }
    let drawn_img = image::open(&drawn).unwrap();
    assert_eq!((drawn_img.width(), drawn_img.height()), (640, 480));

    // --features caps the count; --settings reads ORBextractor.* from a file or a preset.
    let out = gyslam([
        "orb".as_ref(),
        "extract".as_ref(),
        img.as_os_str(),
        "--features".as_ref(),
        "300".as_ref(),
        "--json".as_ref(),
    ]);
    let j: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(j["keypoints"].as_array().unwrap().len() <= 303);
    let out = gyslam([
        "orb".as_ref(),
        "extract".as_ref(),
        img.as_os_str(),
        "--settings".as_ref(),
        "TUM1".as_ref(),
    ]);
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("keypoints"));
}

#[test]
fn bench_orb_reports_json() {
    let tmp = tempfile::tempdir().unwrap();
    for k in 0..4 {
        write_textured_png(&tmp.path().join(format!("{k}.png")), 320, 240);
    }
    let out = gyslam([
        "bench".as_ref(),
        "orb".as_ref(),
        "--images".as_ref(),
        tmp.path().as_os_str(),
        "--json".as_ref(),
        "--features".as_ref(),
        "500".as_ref(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j: Value = serde_json::from_slice(&out.stdout).unwrap();
    for key in ["ms_per_frame_median", "ms_per_frame_p90", "features_mean"] {
        assert!(j[key].as_f64().unwrap() > 0.0, "{key}");
    }
    assert_eq!(j["frames"], 4);
}

#[test]
fn bad_images_exit_2() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let not_image = d.join("text.png");
    std::fs::write(&not_image, "not a png").unwrap();
    assert_bad_input(
        &gyslam(["orb".as_ref(), "extract".as_ref(), not_image.as_os_str()]),
        "text.png",
    );
    assert_bad_input(
        &gyslam(["orb".as_ref(), "extract".as_ref(), d.join("missing.png").as_os_str()]),
        "missing.png",
    );
    let small = d.join("small.png");
    image::GrayImage::new(60, 50).save(&small).unwrap();
    assert_bad_input(
        &gyslam(["orb".as_ref(), "extract".as_ref(), small.as_os_str()]),
        "too small",
    );
    assert_bad_input(
        &gyslam([
            "orb".as_ref(),
            "extract".as_ref(),
            small.as_os_str(),
            "--features".as_ref(),
            "0".as_ref(),
        ]),
        "--features must be at least 1",
    );
    let deep = d.join("depth16.png");
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::new(640, 480)
        .save(&deep)
        .unwrap();
    assert_bad_input(
        &gyslam(["orb".as_ref(), "extract".as_ref(), deep.as_os_str()]),
        "16-bit",
    );
    let empty_dir = d.join("empty");
    std::fs::create_dir(&empty_dir).unwrap();
    assert_bad_input(
        &gyslam([
            "bench".as_ref(),
            "orb".as_ref(),
            "--images".as_ref(),
            empty_dir.as_os_str(),
        ]),
        "no PNG/JPEG images",
    );
    assert_bad_input(
        &gyslam([
            "orb".as_ref(),
            "extract".as_ref(),
            small.as_os_str(),
            "--settings".as_ref(),
            "nope.yaml".as_ref(),
        ]),
        "nope.yaml",
    );
}
