//! The simulator's Kinect depth model against a real TUM fr3 depth image (../shared): the
//! depths a Kinect v1 can report lie on its 1/8-pixel disparity steps, so the gap between two
//! consecutive distinct depths of a frame is z^2 / (8 f b). The model's f b must give the real
//! frame's gaps. And at silhouettes a real Kinect reads nearly every pixel, which the
//! simulator's `TUM_EDGE_DROPOUT` reproduces and the suite's edge dropout does not.

use gy_io::depth::TUM_DEPTH_FACTOR;
use gy_io::DepthImage;
use gy_sim::sensor::{
    depth_to_raw, DepthModel, DEFAULT_EDGE_DROPOUT, KINECT_BASELINE_M, KINECT_DISPARITY_STEPS_PER_PX, KINECT_FOCAL_PX,
    TUM_EDGE_DROPOUT,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The median of gap / z^2 over consecutive distinct depths between 1.5 and 4 m (nearer, the
/// real frame's whole millimetres blur the gaps; farther, it has few values).
fn gap_over_depth_squared(raw: &[u16]) -> f64 {
    let mut distinct: Vec<u16> = raw.iter().copied().filter(|&r| r > 0).collect();
    distinct.sort_unstable();
    distinct.dedup();
    let metres: Vec<f64> = distinct.iter().map(|&r| r as f64 / TUM_DEPTH_FACTOR).collect();
    let mut ratios: Vec<f64> = metres
        .windows(2)
        .filter(|w| w[0] >= 1.5 && w[1] < 4.0)
        .map(|w| (w[1] - w[0]) / (0.5 * (w[0] + w[1])).powi(2))
        .collect();
    assert!(ratios.len() >= 50, "only {} distinct depths in 1.5-4 m", ratios.len());
    ratios.sort_by(f64::total_cmp);
    ratios[ratios.len() / 2]
}

#[test]
fn kinect_model_steps_like_a_real_tum_depth_frame() {
    let Some(dir) = gy_testdata::shared!("data/tum_fr3_frame") else {
        return;
    };
    let real = DepthImage::load(dir.join("TUM_depth.png"), TUM_DEPTH_FACTOR).unwrap();
    let real = gap_over_depth_squared(&real.data);
    let model = 1.0 / (KINECT_DISPARITY_STEPS_PER_PX * KINECT_FOCAL_PX * KINECT_BASELINE_M) as f64;
    // Measured 2.92e-3 / m against the constants' 2.87e-3 (f b = 42.8 against 43.5 px m).
    assert!(
        (real / model - 1.0).abs() < 0.04,
        "real {real:.3e} / m, model {model:.3e} / m"
    );
    // The simulated sensor on a frontal ramp through the same depths (each column one depth).
    let (width, height) = (640, 480);
    let depth: Vec<f32> = (0..width * height)
        .map(|i| 1.4 + 2.7 * (i % width) as f32 / (width - 1) as f32)
        .collect();
    let facing = vec![1.0; depth.len()];
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let kinect = depth_to_raw(
        &depth,
        &facing,
        width,
        height,
        DepthModel::Kinect,
        DEFAULT_EDGE_DROPOUT,
        &mut rng,
    );
    let simulated = gap_over_depth_squared(&kinect);
    assert!(
        (simulated / real - 1.0).abs() < 0.04,
        "simulated {simulated:.3e} / m, real {real:.3e} / m"
    );
    // The Gaussian model has no steps: consecutive depths are the raw unit, 0.2 mm, apart.
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let gaussian = depth_to_raw(
        &depth,
        &facing,
        width,
        height,
        DepthModel::Gaussian,
        DEFAULT_EDGE_DROPOUT,
        &mut rng,
    );
    assert!(gap_over_depth_squared(&gaussian) < 0.1 * real);
}

/// The share of pixels near a depth edge that hold a reading: pixels whose 5 x 5 window has
/// two or more readings spreading by more than 10% of the nearest.
fn read_near_depth_edges(raw: &[u16], width: usize, height: usize) -> f64 {
    let (mut near_edge, mut read) = (0usize, 0usize);
    for y in 0..height {
        for x in 0..width {
            let (mut lo, mut hi, mut n) = (u16::MAX, 0u16, 0);
            for yy in y.saturating_sub(2)..(y + 3).min(height) {
                for xx in x.saturating_sub(2)..(x + 3).min(width) {
                    let r = raw[yy * width + xx];
                    if r > 0 {
                        (lo, hi, n) = (lo.min(r), hi.max(r), n + 1);
                    }
                }
            }
            if n >= 2 && (hi - lo) as f64 > 0.1 * lo as f64 {
                near_edge += 1;
                read += (raw[y * width + x] > 0) as usize;
            }
        }
    }
    read as f64 / near_edge.max(1) as f64
}

#[test]
fn tum_edge_dropout_reads_silhouettes_like_a_real_tum_depth_frame() {
    let Some(dir) = gy_testdata::shared!("data/tum_fr3_frame") else {
        return;
    };
    let real = DepthImage::load(dir.join("TUM_depth.png"), TUM_DEPTH_FACTOR).unwrap();
    let real = read_near_depth_edges(&real.data, real.width as usize, real.height as usize);
    // Measured: 95.8% of the real frame's pixels near a depth edge hold a reading.
    assert!(real > 0.9, "{real}");
    // Boxes 1.5 m away in front of a wall at 2.5 m, as the simulator's sensor reads them.
    let (width, height) = (640, 480);
    let depth: Vec<f32> = (0..width * height)
        .map(|i| {
            let (x, y) = (i % width, i / width);
            if (x / 40) % 2 == 1 && (y / 60) % 2 == 1 {
                1.5
            } else {
                2.5
            }
        })
        .collect();
    let facing = vec![1.0; depth.len()];
    let simulated = |dropout| {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let raw = depth_to_raw(&depth, &facing, width, height, DepthModel::Kinect, dropout, &mut rng);
        read_near_depth_edges(&raw, width, height)
    };
    let tum_like = simulated(TUM_EDGE_DROPOUT);
    assert!((tum_like - real).abs() < 0.03, "TUM-like {tum_like:.3}, real {real:.3}");
    // The suite's sensor withholds far more depth at silhouettes than a Kinect does.
    let suite = simulated(DEFAULT_EDGE_DROPOUT);
    assert!(suite < real - 0.2, "the suite's {suite:.3}, real {real:.3}");
}
