//! `gyslam run`: RGB-D SLAM over a TUM-layout sequence. Wiring only: frames are decoded and
//! their boxes found (labels or a detector) in one thread, their ORB features extracted in a
//! second (or both in line with `--sequential`), and the tracker (gy-slam) consumes them in
//! order; local mapping and dense mapping have their own threads.

use std::path::Path;
use std::sync::mpsc;
use std::time::Instant;

use anyhow::{Context, Result};
use gy_io::{SequenceOptions, Settings, Trajectory, TumSequence};
use gy_orb::{Features, GrayImage, OrbExtractor, OrbParams};
use gy_slam::{
    DepthView, Frame, FramePoses, LocalMappingOptions, MotionCheckParams, MovedKeyFrameRule, Rig, TrackState, Tracker,
    TrackingParams,
};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

use super::moving_inliers::{self, MovingInlierStats};
use super::run_dense;
use super::run_detections::{box_mask, object_mask, BoxSource, DynamicFilter};
use super::run_still::{moving_boxes, StillBoxes};
use crate::cli::RunArgs;
use crate::exit::BadInput;
use gy_dense::{DenseMapper, KeyframeInput};
use std::sync::{Arc, Mutex};

/// Frames decoded and extracted ahead of the tracker.
const PREFETCH: usize = 4;
/// A median depth beyond this (metres) means a wrong depth factor, not an indoor scene.
const MAX_PLAUSIBLE_DEPTH: f32 = 20.0;

/// Whether a depth map's median valid reading is implausible for an RGB-D camera.
fn implausible(depth: &[f32]) -> bool {
    let mut valid: Vec<f32> = depth
        .iter()
        .copied()
        .filter(|d| d.is_finite() && *d > 0.0)
        .step_by(16)
        .collect();
    if valid.is_empty() {
        return false;
    }
    let mid = valid.len() / 2;
    let (_, median, _) = valid.select_nth_unstable_by(mid, f32::total_cmp);
    *median > MAX_PLAUSIBLE_DEPTH
}

/// The settings for a sequence: the given file or preset, else DIR/settings.yaml, else the
/// TUM preset its folder name implies.
pub fn settings_for(sequence: &Path, given: Option<&str>) -> Result<Settings> {
    if let Some(spec) = given {
        return Ok(Settings::load_or_preset(spec)?);
    }
    let own = sequence.join("settings.yaml");
    if own.is_file() {
        return Ok(Settings::load(&own)?);
    }
    let name = sequence
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    for (tag, preset) in [("freiburg1", "TUM1"), ("freiburg2", "TUM2"), ("freiburg3", "TUM3")] {
        if name.contains(tag) {
            return Ok(Settings::preset(preset).expect("a shipped preset"));
        }
    }
    Err(BadInput(format!(
        "{}: no settings.yaml there and the folder name names no TUM camera (freiburg1/2/3); pass --settings FILE or a preset (TUM1, TUM2, TUM3)",
        sequence.display()
    ))
    .into())
}

/// The settings' `Camera.width` x `Camera.height` bound every projection (a map point is seen
/// only inside them): images of another size would be tracked against the wrong bounds without
/// a word, so the first image must have that size. An unreadable first image is left to the
/// pipeline, which skips it with a warning.
fn check_image_size(sequence: &TumSequence, settings: &Settings) -> Result<()> {
    let first = &sequence.frames[0].rgb;
    let Ok((w, h)) = image::image_dimensions(first) else {
        return Ok(());
    };
    let c = &settings.camera;
    if (w, h) != (c.width, c.height) {
        return Err(BadInput(format!(
            "{}: the images are {w}x{h} pixels, the settings' Camera.width x Camera.height {}x{}: pass the settings of this camera (--settings)",
            first.display(),
            c.width,
            c.height
        ))
        .into());
    }
    Ok(())
}

/// A frame ready for tracking: features, depth in metres, depth image size, and the colour
/// image (RGB8, row-major) when the dense mapper may need it.
type Decoded = (Features, Vec<f32>, (usize, usize), Option<Vec<u8>>);

/// One decoded frame with its features, or why it was skipped.
struct Prepared {
    index: usize,
    timestamp: f64,
    result: std::result::Result<Decoded, String>,
    /// Dynamic boxes whose features were kept out (pixels).
    boxes: Vec<[f32; 4]>,
    /// Why the frame has no boxes although a detector is on (it is tracked without them).
    detection_error: Option<String>,
    load_ms: f64,
    /// Getting the boxes (reading labels, or running the detector).
    detect_ms: f64,
    orb_ms: f64,
}

/// A frame decoded (the first pipeline stage) and its boxes found (the second).
struct Loaded {
    index: usize,
    timestamp: f64,
    frame: std::result::Result<gy_io::Frame, String>,
    boxes: Vec<[f32; 4]>,
    detection_error: Option<String>,
    load_ms: f64,
    detect_ms: f64,
}

/// Decode frame `index`'s images (a decoding error travels with the frame: it is skipped).
fn load(sequence: &TumSequence, index: usize) -> Loaded {
    let start = Instant::now();
    let frame = sequence.load_frame(index).map_err(|e| e.to_string());
    Loaded {
        index,
        timestamp: sequence.frames[index].timestamp,
        frame,
        boxes: Vec::new(),
        detection_error: None,
        load_ms: ms(start),
        detect_ms: 0.0,
    }
}

/// Find a decoded frame's dynamic boxes. Its own stage in the threaded pipeline: decoding the
/// next frame then overlaps the detector instead of adding to it (on the 2-vCPU VM without
/// AMX, decode + detect in one thread was the pipeline's slowest stage, docs/BENCHMARKS.md).
fn detect(mut loaded: Loaded, sequence: &TumSequence, source: &BoxSource) -> Loaded {
    let start = Instant::now();
    if let Ok(f) = &loaded.frame {
        match source.boxes(sequence, loaded.index, &f.rgb) {
            Ok(b) => loaded.boxes = b,
            Err(e) => loaded.detection_error = Some(e),
        }
    }
    loaded.detect_ms = ms(start);
    loaded
}

/// The second stage: the feature mask from the boxes, and ORB extraction.
fn extract(
    loaded: Loaded,
    extractor: &OrbExtractor,
    filter: DynamicFilter,
    keep_rgb: bool,
    still: &Mutex<Vec<[f32; 4]>>,
) -> Prepared {
    let Loaded {
        index,
        timestamp,
        frame,
        boxes,
        detection_error,
        load_ms,
        detect_ms,
    } = loaded;
    let orb_start = Instant::now();
    let result = frame.and_then(|frame| {
        let size = frame.rgb.dimensions();
        let depth_size = (frame.depth.width as usize, frame.depth.height as usize);
        let depth = frame.depth.to_metres();
        let mut budget = extractor.params().n_features;
        let mask = match filter {
            DynamicFilter::Box => box_mask(&boxes, size),
            // The depth image is registered to the colour one (same size) in TUM layout; where
            // it is not, there is no per-pixel object and the whole box is masked.
            DynamicFilter::BoxDepth if depth_size == (size.0 as usize, size.1 as usize) => {
                object_mask(&boxes, &depth, depth_size).map(|object| {
                    budget = object.budget(budget);
                    object.mask
                })
            }
            DynamicFilter::BoxDepth => box_mask(&boxes, size),
            DynamicFilter::BoxStill => {
                let still = still.lock().unwrap_or_else(|p| p.into_inner());
                box_mask(&moving_boxes(&boxes, &still), size)
            }
        };
        let colour = image::DynamicImage::ImageRgb8(frame.rgb);
        let gray = GrayImage::from_dynamic(&colour).map_err(|e| e.to_string())?;
        // The colour buffer moves on to the dense mapper (no copy: it already is RGB8).
        let rgb = keep_rgb.then(|| colour.into_rgb8().into_raw());
        let features = extractor
            .extract_with_budget(&gray, mask.as_ref(), budget, 1)
            .map_err(|e| e.to_string())?;
        Ok((features, depth, depth_size, rgb))
    });
    Prepared {
        index,
        timestamp,
        result,
        boxes,
        detection_error,
        load_ms,
        detect_ms,
        orb_ms: ms(orb_start),
    }
}

fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

/// The median (mean of the middle two for an even count), 0 for no values.
pub fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Medians per frame (ms). `load`: decoding; `detect`: the boxes; `orb`: grey conversion,
/// mask and extraction; `track`: the tracker; `total`: the tracking thread's whole time per
/// frame, waits for the producer included (the pipeline's throughput: 1000 / total frames a
/// second); `latency`: a frame's own time from decoding to tracked (the sum of its stages),
/// what a live camera sees when the pipeline keeps up with it (offline runs decode ahead, and
/// their frames also wait in the queues between the stages).
#[derive(Debug, Clone, Serialize)]
pub struct MsPerFrame {
    pub load: f64,
    pub detect: f64,
    pub orb: f64,
    pub track: f64,
    pub total: f64,
    pub latency: f64,
}

#[derive(Serialize)]
struct LocalMappingStats {
    keyframes: usize,
    triangulated: usize,
    fused: usize,
    culled_points: usize,
    culled_keyframes: usize,
    ba_outliers: usize,
    /// Keyframes whose map was replaced (tracking lost) before local mapping reached them.
    stale: usize,
    /// Keyframes local mapping reached while more waited: their fusion, bundle adjustment and
    /// keyframe culling were left to the last of the backlog, as ORB-SLAM3 does.
    adjustments_deferred: usize,
}

#[derive(Serialize)]
struct MotionCheckStats {
    moved_keypoints: usize,
    moved_matches: usize,
}

#[derive(Serialize)]
pub struct Stats {
    pub frames: usize,
    pub tracked: usize,
    pub lost: usize,
    skipped: usize,
    /// Frames whose median depth was implausible (a wrong DepthMapFactor, most likely).
    implausible_depth: usize,
    pub maps: usize,
    keyframes: usize,
    map_points: usize,
    /// Points the last map ever made, culled and fused ones included (with `map_points`
    /// and `local_mapping.culled_points`: how much of what was made survived).
    map_points_created: usize,
    local_mapping: LocalMappingStats,
    pub ms_per_frame: MsPerFrame,
    wall_s: f64,
    sequential: bool,
    detector: String,
    /// The network's precision as it ran (`bf16` on AMX, else `fp32`); absent without one.
    #[serde(skip_serializing_if = "Option::is_none")]
    detector_precision: Option<&'static str>,
    /// The network's input size as it ran (`Detector.ImageSize`, else the weights' training
    /// size); absent without one.
    #[serde(skip_serializing_if = "Option::is_none")]
    detector_imgsz: Option<usize>,
    /// `box`: features inside dynamic boxes are never extracted; `box-depth`: only those on the
    /// object are dropped; `none` without a detector.
    dynamic_filter: &'static str,
    /// Frames the detector gave no boxes for (tracked without them).
    detection_failures: usize,
    frames_with_boxes: usize,
    /// Keypoints extracted per frame, median (`box-depth` raises the budget with the area it
    /// opens inside the boxes).
    keypoints_per_frame: f64,
    /// With `--motion-check`: keypoints found on moving objects, and how many had a match.
    #[serde(skip_serializing_if = "Option::is_none")]
    motion_check: Option<MotionCheckStats>,
    /// `box-still`: boxes checked against an earlier frame, and those found still (unmasked).
    boxes_checked: usize,
    boxes_still: usize,
    /// Simulator sequences: tracking inliers on moving objects, by the instance masks.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub inliers_on_moving: Option<MovingInlierStats>,
    /// The dense mapping thread (absent with --no-dense).
    dense: Option<gy_dense::DenseStats>,
}

pub fn run(args: RunArgs) -> Result<()> {
    let stats = run_sequence(&args)?;
    eprintln!(
        "{} frames: {} tracked, {} lost, {} skipped; {} map(s), {} keyframes, {} points; {:.1} ms/frame (median), {:.1} s; outputs in {}",
        stats.frames,
        stats.tracked,
        stats.lost,
        stats.skipped,
        stats.maps,
        stats.keyframes,
        stats.map_points,
        stats.ms_per_frame.total,
        stats.wall_s,
        args.out.display()
    );
    Ok(())
}

/// Run SLAM as `args` say and write the outputs; the statistics are returned too.
pub fn run_sequence(args: &RunArgs) -> Result<Stats> {
    if args.viewer {
        eprintln!("warning: --viewer: no viewer in this build; running without one");
    }
    let wall = Instant::now();
    let settings = settings_for(&args.sequence, args.settings.as_deref())?;
    let source =
        BoxSource::parse(&args.detector, &args.sequence, &settings.detector, args.sequential).map_err(BadInput)?;
    let options = SequenceOptions {
        depth_factor: settings.depth_map_factor,
        ..SequenceOptions::default()
    };
    let sequence = TumSequence::open(&args.sequence, options)?;
    let count = args.max_frames.unwrap_or(usize::MAX).min(sequence.len());
    if count == 0 {
        return Err(BadInput(format!("{}: no frames", args.sequence.display())).into());
    }
    check_image_size(&sequence, &settings)?;
    let extractor = OrbExtractor::new(OrbParams::from(&settings.orb)).map_err(|e| BadInput(e.to_string()))?;
    let rig = Rig::from_settings(&settings);
    let options = LocalMappingOptions {
        bundle_adjust: !args.no_local_ba,
        ..LocalMappingOptions::default()
    };
    let dense_options = run_dense::dense_options(&args.dense, rig.th_depth)?;
    let mut dense = (!args.no_dense).then(|| DenseMapper::new(rig.camera, dense_options, !args.sequential));
    let keep_rgb = dense.is_some();
    let mut params = TrackingParams::new(settings.fps);
    // `box-depth` lets features inside boxes through (background beside the object); the
    // motion check is what keeps only the static ones among them, so it comes with the mode.
    let motion_check = args.motion_check || (args.dynamic_filter == DynamicFilter::BoxDepth && !source.is_none());
    params.motion_check = motion_check.then(MotionCheckParams::default);
    // Simulator sequences know which pixels move: each tracked frame's inlier pixels are kept
    // to count those on moving objects after the run.
    let know_moving = super::moving_inliers::is_simulated(&sequence.root);
    params.report_inlier_pixels = know_moving;
    let keyframes = &settings.keyframes;
    params.moved_keyframe = keyframes.moved_rule_on().then(|| MovedKeyFrameRule {
        after_frames: keyframes.moved_after_frames as u64,
        rotation: keyframes.moved_rotation_deg.to_radians(),
        translation: keyframes.moved_translation,
    });
    params.far_points_on_turn = keyframes.far_points_on_turn;
    let mut tracker = Tracker::new(rig, params, options, !args.sequential);
    let mut poses = FramePoses::default();
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;

    let bar = ProgressBar::new(count as u64);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} frames {msg}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    let (mut load_ms, mut detect_ms, mut orb_ms) = (Vec::new(), Vec::new(), Vec::new());
    let (mut track_ms, mut total_ms, mut latency_ms) = (Vec::new(), Vec::new(), Vec::new());
    let (mut tracked, mut lost, mut skipped) = (0, 0, 0);
    let (mut detection_failures, mut frames_with_boxes) = (0, 0);
    let mut implausible_depth = 0;
    let mut keypoints: Vec<f64> = Vec::new();
    let depth_factor = settings.depth_map_factor;
    let mut still = StillBoxes::new(tracker.rig.camera);
    let still_boxes = Arc::clone(&still.latest);
    let check_still = args.dynamic_filter == DynamicFilter::BoxStill && !source.is_none();
    let mut inlier_pixels: Vec<(usize, Vec<(f32, f32)>)> = Vec::new();
    let mut consume = |p: Prepared, since: Instant, tracker: &mut Tracker, poses: &mut FramePoses| {
        load_ms.push(p.load_ms);
        detect_ms.push(p.detect_ms);
        orb_ms.push(p.orb_ms);
        if let Some(e) = &p.detection_error {
            if detection_failures < 5 {
                bar.suspend(|| eprintln!("warning: frame {}: no boxes ({e}); tracked without them", p.index));
            }
            detection_failures += 1;
        }
        frames_with_boxes += (!p.boxes.is_empty()) as usize;
        match p.result {
            Err(e) => {
                bar.suspend(|| eprintln!("warning: frame {} skipped: {e}", p.index));
                skipped += 1;
            }
            Ok((features, depth, (w, h), rgb)) => {
                keypoints.push(features.keypoints.len() as f64);
                if implausible(&depth) {
                    if implausible_depth == 0 {
                        bar.suspend(|| {
                            eprintln!(
                                "warning: frame {}: median depth beyond {MAX_PLAUSIBLE_DEPTH} m; is DepthMapFactor ({depth_factor}) right? (TUM: 5000)",
                                p.index
                            )
                        });
                    }
                    implausible_depth += 1;
                }
                let start = Instant::now();
                let view = DepthView {
                    width: w,
                    height: h,
                    metres: &depth,
                };
                let mut frame = Frame::new(p.index as u64, p.timestamp, features, view, &tracker.rig);
                frame.boxes = p.boxes.clone();
                let outcome = tracker.track_checked(frame, Some(view));
                track_ms.push(ms(start));
                latency_ms.push(p.load_ms + p.detect_ms + p.orb_ms + ms(start));
                if check_still {
                    still.observe(outcome.pose, &depth, (w, h), &p.boxes);
                }
                if let (Some(mapper), Some(id), Some(pose), Some(rgb)) =
                    (dense.as_mut(), outcome.new_keyframe, outcome.pose, rgb)
                {
                    mapper.submit(KeyframeInput {
                        map: outcome.map_index,
                        id: id.0,
                        camera_to_world: pose.inverse(),
                        width: w,
                        height: h,
                        rgb,
                        depth,
                        boxes: p.boxes,
                    });
                }
                poses.push(p.timestamp, &outcome, &tracker.map());
                if know_moving && outcome.pose.is_some() {
                    inlier_pixels.push((p.index, outcome.inlier_pixels));
                }
                if outcome.pose.is_some() {
                    tracked += 1;
                } else {
                    lost += 1;
                }
                if let TrackState::Lost(_) = outcome.state {
                    bar.set_message("lost");
                } else {
                    bar.set_message(format!("{} keyframes", tracker.map().keyframe_count()));
                }
            }
        }
        total_ms.push(ms(since));
        bar.inc(1);
    };
    if args.sequential {
        for index in 0..count {
            let since = Instant::now();
            let loaded = detect(load(&sequence, index), &sequence, &source);
            let p = extract(loaded, &extractor, args.dynamic_filter, keep_rgb, &still_boxes);
            consume(p, since, &mut tracker, &mut poses);
        }
    } else {
        // Four stages, each in its own thread: decode, detect, mask + ORB, track. The
        // detector of frame i runs while frame i+1 is decoded, frame i-1's features are
        // extracted and frame i-2 is tracked; each stage waits only for what it needs. The
        // detection stage has `workers` threads: frame i goes to `source.worker_of(i)`, and
        // extraction takes the frames back in order from the workers in turn.
        let workers = source.workers();
        let (decoded_tx, decoded_rx): (Vec<_>, Vec<_>) =
            (0..workers).map(|_| mpsc::sync_channel::<Loaded>(PREFETCH)).unzip();
        let (loaded_tx, loaded_rx): (Vec<_>, Vec<_>) =
            (0..workers).map(|_| mpsc::sync_channel::<Loaded>(PREFETCH)).unzip();
        let (tx, rx) = mpsc::sync_channel::<Prepared>(PREFETCH);
        std::thread::scope(|scope| {
            let (sequence, extractor, source, filter) = (&sequence, &extractor, &source, args.dynamic_filter);
            let still_boxes = &still_boxes;
            scope.spawn(move || {
                for index in 0..count {
                    if decoded_tx[source.worker_of(index)].send(load(sequence, index)).is_err() {
                        break; // the next stage stopped
                    }
                }
            });
            for (decoded_rx, loaded_tx) in decoded_rx.into_iter().zip(loaded_tx) {
                scope.spawn(move || {
                    for decoded in decoded_rx {
                        if loaded_tx.send(detect(decoded, sequence, source)).is_err() {
                            break;
                        }
                    }
                });
            }
            scope.spawn(move || {
                for index in 0..count {
                    let Ok(loaded) = loaded_rx[source.worker_of(index)].recv() else {
                        break; // an earlier stage stopped
                    };
                    if tx
                        .send(extract(loaded, extractor, filter, keep_rgb, still_boxes))
                        .is_err()
                    {
                        break; // the tracker stopped
                    }
                }
            });
            let mut since = Instant::now();
            for p in rx {
                consume(p, since, &mut tracker, &mut poses);
                since = Instant::now();
            }
        });
    }
    bar.finish_and_clear();
    let (boxes_checked, boxes_still) = (still.checked, still.found_still);
    // Local mapping finishes its queue before the outputs are written.
    let mapping = tracker.finish();
    write_outputs(&args.out, &tracker, &poses)?;
    let dense_stats = match dense {
        Some(mapper) => {
            let active = tracker.maps.saturating_sub(1);
            let result = mapper.finish(&run_dense::final_keyframe_poses(&tracker), active);
            run_dense::write_map(&args.out, &result, &dense_options)?;
            Some(result.stats)
        }
        None => None,
    };
    let inliers_on_moving = match moving_inliers::count(&sequence, &inlier_pixels) {
        Ok(stats) => stats,
        Err(e) => {
            eprintln!("warning: inliers on moving objects not counted: {e}");
            None
        }
    };
    let map = tracker.map();
    let stats = Stats {
        frames: count,
        tracked,
        lost,
        skipped,
        implausible_depth,
        maps: tracker.maps,
        keyframes: map.keyframe_count(),
        map_points: map.point_count(),
        map_points_created: map.points_created(),
        local_mapping: LocalMappingStats {
            keyframes: mapping.keyframes_processed,
            triangulated: mapping.triangulated,
            fused: mapping.fused,
            culled_points: mapping.culled_points,
            culled_keyframes: mapping.culled_keyframes,
            ba_outliers: mapping.ba_outliers,
            stale: mapping.stale,
            adjustments_deferred: mapping.adjustments_deferred,
        },
        ms_per_frame: MsPerFrame {
            load: median(&mut load_ms),
            detect: median(&mut detect_ms),
            orb: median(&mut orb_ms),
            track: median(&mut track_ms),
            total: median(&mut total_ms),
            latency: median(&mut latency_ms),
        },
        wall_s: wall.elapsed().as_secs_f64(),
        sequential: args.sequential,
        detector: args.detector.clone(),
        detector_precision: source.precision(),
        detector_imgsz: source.imgsz(),
        dynamic_filter: if source.is_none() {
            "none"
        } else {
            args.dynamic_filter.name()
        },
        detection_failures,
        frames_with_boxes,
        keypoints_per_frame: median(&mut keypoints),
        motion_check: motion_check.then_some(MotionCheckStats {
            moved_keypoints: tracker.moved_keypoints,
            moved_matches: tracker.moved_matches,
        }),
        boxes_checked,
        boxes_still,
        inliers_on_moving,
        dense: dense_stats,
    };
    let path = args.out.join("stats.json");
    std::fs::write(&path, serde_json::to_string_pretty(&stats)? + "\n")
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(stats)
}

/// OUT/trajectory.txt (every tracked frame) and OUT/keyframes.txt, TUM format, camera-to-world,
/// as ORB-SLAM3's SaveTrajectoryTUM and SaveKeyFrameTrajectoryTUM.
fn write_outputs(out: &Path, tracker: &Tracker, poses: &FramePoses) -> Result<()> {
    let active = tracker.maps.saturating_sub(1);
    let map = tracker.map();
    let frames = poses.camera_to_world(&map, active);
    let keyframes: Vec<(f64, gy_geom::Se3)> = map.keyframes().map(|kf| (kf.timestamp, kf.pose.inverse())).collect();
    for (name, poses) in [("trajectory.txt", frames), ("keyframes.txt", keyframes)] {
        let (stamps, poses) = poses.into_iter().unzip();
        Trajectory::new(stamps, poses).write_tum(out.join(name))?;
    }
    Ok(())
}
