//! The extractor on real images (../shared/data) and on a synthetic texture that needs no
//! shared data: budgets, spread, determinism, threads, masks, rotation invariance.

use gy_orb::matcher::match_brute_force;
use gy_orb::{FeatureMask, Features, GrayImage, OrbExtractor, OrbParams};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn tum_frame() -> Option<GrayImage> {
    let dir = gy_testdata::shared!("data/tum_fr3_frame")?;
    let img = image::open(dir.join("TUM_color.png")).unwrap();
    Some(GrayImage::from_dynamic(&img).unwrap())
}

/// Overlapping random rectangles (sharp corners at many scales) over smooth blobs:
/// texture everywhere, deterministic.
fn synthetic_texture(w: usize, h: usize, seed: u64) -> GrayImage {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut rnd = || rng.gen::<f64>();
    let mut data: Vec<f64> = (0..w * h)
        .map(|i| 100.0 + 40.0 * ((i % w) as f64 / 37.0).sin() * ((i / w) as f64 / 23.0).cos())
        .collect();
    for _ in 0..1500 {
        let (cx, cy) = (rnd() * w as f64, rnd() * h as f64);
        let size = 3.0 + rnd().powi(2) * 60.0;
        let (rw, rh) = (size * (0.5 + rnd()), size * (0.5 + rnd()));
        let v = rnd() * 255.0;
        let (x0, x1) = ((cx - rw / 2.0).max(0.0) as usize, ((cx + rw / 2.0) as usize).min(w));
        let (y0, y1) = ((cy - rh / 2.0).max(0.0) as usize, ((cy + rh / 2.0) as usize).min(h));
        for y in y0..y1 {
            for x in x0..x1 {
                data[y * w + x] = 0.3 * data[y * w + x] + 0.7 * v;
            }
        }
    }
    GrayImage::from_raw(w, h, data.into_iter().map(|v| v.clamp(0.0, 255.0) as u8).collect())
}

fn quarters_filled(f: &Features, w: f32, h: f32) -> [usize; 4] {
    let mut q = [0usize; 4];
    for k in &f.keypoints {
        q[(k.x >= w / 2.0) as usize + 2 * (k.y >= h / 2.0) as usize] += 1;
    }
    q
}

/// `min_per_quarter`: ORB-SLAM's own selection spreads corners evenly; the default
/// (Harris-ranked pool) follows the texture and may leave a quarter sparse, never empty.
fn check_basic(img: &GrayImage, params: OrbParams, min_per_quarter: usize) {
    let ex = OrbExtractor::new(params).unwrap();
    let f = ex.extract(img, None, 1).unwrap();
    assert_eq!(f.keypoints.len(), f.descriptors.len());
    assert!(
        f.keypoints.len() >= 900 && f.keypoints.len() <= 1010,
        "{} keypoints",
        f.keypoints.len()
    );
    let mut per_level = [0usize; 8];
    for k in &f.keypoints {
        per_level[k.level as usize] += 1;
        assert!(k.x >= 0.0 && k.y >= 0.0 && k.x < img.width as f32 && k.y < img.height as f32);
        assert!((0.0..360.0).contains(&k.angle));
        assert!((k.size - 31.0 * 1.2f32.powi(k.level as i32)).abs() < 1e-3);
    }
    for (l, (&n, &budget)) in per_level.iter().zip(ex.features_per_level()).enumerate() {
        assert!(n <= budget + 3, "level {l}: {n} > budget {budget}");
    }
    let q = quarters_filled(&f, img.width as f32, img.height as f32);
    assert!(
        q.iter().all(|&n| n >= min_per_quarter),
        "every quarter has keypoints: {q:?}"
    );
    // Deterministic, and the same with the levels spread over threads.
    assert_eq!(ex.extract(img, None, 1).unwrap(), f);
    assert_eq!(ex.extract(img, None, 2).unwrap(), f);
}

#[test]
fn synthetic_texture_budgets_spread_and_determinism() {
    let img = synthetic_texture(640, 480, 3);
    check_basic(&img, OrbParams::default(), 100);
    check_basic(&img, OrbParams::default().orb_slam(), 150);
}

#[test]
fn real_tum_frame_budgets_spread_and_determinism() {
    let Some(img) = tum_frame() else { return };
    // The real frame's lower half is mostly floor and chair: the default keeps [276, 634, 15, 75].
    check_basic(&img, OrbParams::default(), 10);
    check_basic(&img, OrbParams::default().orb_slam(), 100);
}

#[test]
fn masked_pixels_get_no_features() {
    let img = synthetic_texture(640, 480, 5);
    let ex = OrbExtractor::new(OrbParams::default()).unwrap();
    let mut mask = FeatureMask::new(640, 480);
    mask.forbid_box(100.0, 50.0, 400.0, 300.0);
    let f = ex.extract(&img, Some(&mask), 1).unwrap();
    assert!(
        f.keypoints.len() > 800,
        "the budget moves to the allowed area: {}",
        f.keypoints.len()
    );
    for k in &f.keypoints {
        assert!(
            !mask.forbidden(k.x, k.y),
            "keypoint at ({}, {}) inside the mask",
            k.x,
            k.y
        );
    }
}

/// Rotate by 90 degrees clockwise exactly (no interpolation).
fn rotate90(img: &GrayImage) -> GrayImage {
    let (w, h) = (img.width, img.height);
    let mut out = GrayImage::new(h, w);
    for y in 0..h {
        for x in 0..w {
            out.data[x * h + (h - 1 - y)] = img.get(x, y);
        }
    }
    out
}

fn rotation_invariance(img: &GrayImage) {
    let ex = OrbExtractor::new(OrbParams::default()).unwrap();
    let a = ex.extract(img, None, 1).unwrap();
    let rot = rotate90(img);
    let b = ex.extract(&rot, None, 1).unwrap();
    let m = match_brute_force(&a.descriptors, &b.descriptors, 0.8, true, 64);
    let h = img.height as f32;
    let correct = m
        .iter()
        .filter(|m| {
            let (ka, kb) = (&a.keypoints[m.query], &b.keypoints[m.train]);
            // (x, y) -> (h - 1 - y, x) under the rotation.
            ((h - 1.0 - ka.y) - kb.x).abs() < 3.0 && (ka.x - kb.y).abs() < 3.0
        })
        .count();
    assert!(
        correct as f32 > 0.25 * a.keypoints.len() as f32,
        "{correct} correct of {} matches, {} keypoints",
        m.len(),
        a.keypoints.len()
    );
    assert!(
        correct as f32 > 0.85 * m.len() as f32,
        "{correct} correct of {} ratio-test matches",
        m.len()
    );
}

#[test]
fn descriptors_are_rotation_invariant_synthetic() {
    rotation_invariance(&synthetic_texture(640, 480, 11));
}

#[test]
fn descriptors_are_rotation_invariant_real() {
    let Some(img) = tum_frame() else { return };
    rotation_invariance(&img);
}
