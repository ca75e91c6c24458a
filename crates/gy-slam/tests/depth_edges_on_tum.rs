//! The depth-edge check (`RGBD.DepthEdgeRatio`, `RGBD.DepthEdgeTravelSpeed`) on a real TUM fr3
//! frame (../shared) with TUM3's settings and the keys' defaults: the simulator's frames are
//! where it was tuned, so this is where it meets a real Kinect's depth.

use gy_io::{DepthImage, Settings};
use gy_orb::{GrayImage, OrbExtractor, OrbParams};
use gy_slam::{DepthView, Frame, Rig};

/// The valid readings within 2 pixels of a keypoint (the window the check reads).
fn window(view: &DepthView, x: f32, y: f32) -> Vec<f32> {
    let (x, y) = (x.round() as isize, y.round() as isize);
    let mut readings = Vec::new();
    for yy in (y - 2).max(0)..(y + 3).min(view.height as isize) {
        for xx in (x - 2).max(0)..(x + 3).min(view.width as isize) {
            let z = view.metres[yy as usize * view.width + xx as usize];
            if z > 0.0 {
                readings.push(z);
            }
        }
    }
    readings
}

#[test]
fn the_depth_edge_check_on_a_real_tum_frame_drops_few_keypoints_all_on_silhouettes() {
    let Some(dir) = gy_testdata::shared!("data/tum_fr3_frame") else {
        return;
    };
    let settings = Settings::preset("TUM3").unwrap();
    let colour = image::open(dir.join("TUM_color.png")).unwrap();
    let depth = DepthImage::load(dir.join("TUM_depth.png"), settings.depth_map_factor).unwrap();
    let metres = depth.to_metres();
    let view = DepthView {
        width: depth.width as usize,
        height: depth.height as usize,
        metres: &metres,
    };
    let extractor = OrbExtractor::new(OrbParams::from(&settings.orb)).unwrap();
    let features = extractor
        .extract(&GrayImage::from_dynamic(&colour).unwrap(), None, 1)
        .unwrap();
    // The rig as `gyslam run` makes it, with the keys' defaults, and without the check.
    let rig = Rig::from_settings(&settings);
    let plain = Frame::new(0, 0.0, features.clone(), view, &rig.clone().with_depth_edge_ratio(0.0));
    let checked = Frame::new(0, 0.0, features, view, &rig);
    let with_depth = plain.depth.iter().filter(|&&d| d > 0.0).count();
    let dropped: Vec<usize> = (0..plain.len())
        .filter(|&i| plain.depth[i] > 0.0 && checked.depth[i] < 0.0)
        .collect();
    // Measured: 936 of 1000 keypoints have depth; 46 lose it (4.9%), nearly all on the desk's
    // edges at 2.1-2.7 m against 2.3-3.1 m behind, 10-15% apart: there 2 px of disparity
    // or less, which no level's stereo residual can police.
    let share = dropped.len() as f64 / with_depth as f64;
    assert!(
        (0.01..0.10).contains(&share),
        "{} of {with_depth} keypoints with depth lose it",
        dropped.len()
    );
    // They see two surfaces, not a noisy reading: two or more readings of the window lie
    // within 3% of its nearest one and two or more within 3% of its farthest. Measured: 45 of
    // 46; the other sits beside a hole (10 valid readings), one of them 24 cm behind the rest.
    let two_surfaces = dropped
        .iter()
        .filter(|&&i| {
            let k = &plain.keypoints[i];
            let readings = window(&view, k.x, k.y);
            let lo = readings.iter().copied().fold(f32::INFINITY, f32::min);
            let hi = readings.iter().copied().fold(0.0, f32::max);
            let near = readings.iter().filter(|&&z| z <= lo * 1.03).count();
            let far = readings.iter().filter(|&&z| z >= hi * 0.97).count();
            near >= 2 && far >= 2
        })
        .count();
    assert!(
        two_surfaces as f64 >= 0.9 * dropped.len() as f64,
        "{two_surfaces} of {} see two surfaces",
        dropped.len()
    );
    // A travelling camera drops the other edge keypoints too (measured: 9, 1%).
    let edges = checked.on_depth_edge.iter().filter(|&&e| e).count();
    assert!(
        edges as f64 / with_depth as f64 <= 0.05,
        "{edges} more keypoints on policed edges"
    );
    let mut travelling = checked.clone();
    travelling.forget_depth_on_every_edge();
    assert_eq!(
        travelling.depth.iter().filter(|&&d| d > 0.0).count(),
        with_depth - dropped.len() - edges
    );
}
