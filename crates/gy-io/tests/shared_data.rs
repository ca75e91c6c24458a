//! Real data from ../shared/data: a TUM fr3 frame and the ICL living-room frames in TUM layout.

use gy_io::depth::TUM_DEPTH_FACTOR;
use gy_io::file_list::read_file_list;
use gy_io::{DepthImage, SequenceOptions, Settings, SettingsFormat, TumSequence};

#[test]
fn real_tum_depth_frame_reads_in_metres() {
    let Some(dir) = gy_testdata::shared!("data/tum_fr3_frame") else {
        return;
    };
    let depth = DepthImage::load(dir.join("TUM_depth.png"), TUM_DEPTH_FACTOR).unwrap();
    assert_eq!((depth.width, depth.height), (640, 480));
    let mut valid: Vec<f32> = depth.to_metres().into_iter().filter(|&z| z > 0.0).collect();
    assert!(valid.len() > 640 * 480 / 2, "most pixels have depth");
    valid.sort_by(f32::total_cmp);
    let median = valid[valid.len() / 2];
    assert!((0.4..6.0).contains(&median), "an indoor scene, median depth {median} m");
    let rgb = image::open(dir.join("TUM_color.png")).unwrap().to_rgb8();
    assert_eq!(rgb.dimensions(), (640, 480));
}

#[test]
fn icl_sequence_associates_like_its_associations_file() {
    let Some(dir) = gy_testdata::shared!("data/icl_livingroom1_micro") else {
        return;
    };
    let seq = TumSequence::open(&dir, SequenceOptions::default()).unwrap();
    let expected = read_file_list(dir.join("associations.txt")).unwrap();
    assert_eq!(seq.len(), expected.len());
    assert_eq!(seq.len(), 211);
    for (frame, e) in seq.frames.iter().zip(&expected) {
        assert_eq!(frame.timestamp, e.stamp);
        assert_eq!(frame.rgb, dir.join(&e.fields[0]));
        assert_eq!(frame.depth, dir.join(&e.fields[2]));
    }
    // Frames decode one at a time (JPEG colour, 16-bit depth).
    let last = seq.frames().nth(210).unwrap().unwrap();
    assert_eq!(last.rgb.dimensions(), (640, 480));
    assert!(last.depth.data.iter().filter(|&&v| v > 0).count() > 100_000);

    let s = Settings::load(dir.join("settings.yaml")).unwrap();
    assert_eq!(s.format, SettingsFormat::OrbSlam3);
    assert_eq!((s.camera.fx, s.camera.cx, s.depth_map_factor), (525.0, 319.5, 5000.0));
}
