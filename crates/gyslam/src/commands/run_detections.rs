//! Where `gyslam run` gets its dynamic-object boxes (the detection slot of the pipeline:
//! precomputed labels, or a YOLOv5-family network on every frame) and how it turns them into a
//! feature mask (`--dynamic-filter box`, GY-SLAM's method: no feature
//! is extracted inside a dynamic box, so none reaches pose estimation or the map).

use std::path::{Path, PathBuf};

use gy_dense::dynamic::{background_limits, mark_objects};
use gy_detect::yolo_files::parse_detections;
use gy_detect::{DetectOptions, Detector, YoloDetector};
use gy_io::{DetectorSettings, TumSequence};
use gy_orb::FeatureMask;
use image::RgbImage;
use std::sync::Arc;
use std::time::Duration;

/// Where boxes come from. Which classes are dynamic and the confidence threshold come from the
/// settings (`Detector.DynamicClasses`, default person and robot; `Detector.ConfThreshold`,
/// default 0.25): a package is static unless carried, and a carried package lies inside its
/// carrier's box, so leaving packages out loses nothing.
pub enum BoxSource {
    None,
    /// Precomputed detections in `DIR/labels/<rgb stem>.txt` (YOLO format, optional confidence).
    Labels {
        dir: PathBuf,
        select: DetectorSettings,
    },
    /// A YOLOv5-family network (`gy:WEIGHTS`, or `MODEL:WEIGHTS` for another shipped model or
    /// a model YAML) run on every frame.
    Model {
        detector: Arc<YoloDetector>,
        select: DetectorSettings,
        /// How long a frame's detection may take (`None`: wait, as `--sequential` does).
        timeout: Option<Duration>,
        /// One one-thread pool per detection worker (`Detector.Workers`): frame `i` is
        /// detected on pool `i % pools.len()`, so that several frames are in flight at once,
        /// each on one thread (on two cores, splitting one frame's layers over a busy pool
        /// made it slower, docs/BENCHMARKS.md).
        pools: Vec<rayon::ThreadPool>,
        /// What the products run in, as resolved on this CPU: `Bf16` (AMX tiles) or `Fp32`.
        precision: gy_io::DetectorPrecision,
    },
}

/// The network input's longest side for `--detector MODEL:WEIGHTS` whose metadata names no
/// training size (640x480 frames become 320x256 after the letterbox): GY at this size fits
/// beside the rest of a 30 FPS pipeline.
pub const MODEL_IMGSZ: usize = 320;

/// Run the detector on its pool. A network that panics costs the frame its boxes; so does one
/// that takes longer than `timeout` (its late result is dropped, and frames queued behind it
/// wait their own timeout).
fn detect_in_pool(
    detector: &Arc<YoloDetector>,
    pool: &rayon::ThreadPool,
    rgb: &RgbImage,
    timeout: Option<Duration>,
) -> Result<Vec<gy_detect::Detection>, String> {
    let run = |d: &YoloDetector, img: &RgbImage| {
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| d.detect(img)))
            .map_err(|_| "the detector failed".to_string())
    };
    let Some(limit) = timeout else {
        return pool.install(|| run(detector, rgb));
    };
    let (tx, rx) = std::sync::mpsc::sync_channel(1);
    let (det, img) = (Arc::clone(detector), rgb.clone());
    pool.spawn(move || {
        let _ = tx.send(run(&det, &img));
    });
    match rx.recv_timeout(limit) {
        Ok(r) => r,
        Err(std::sync::mpsc::RecvTimeoutError::Timeout) => Err(format!(
            "the detector took longer than {} ms (Detector.TimeoutMs)",
            limit.as_secs_f64() * 1e3
        )),
        Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => Err("the detector failed".into()),
    }
}

/// The shipped weights have seen only the simulator's images; on other images they report
/// furniture as people and robots (docs/BENCHMARKS.md, "The shipped detector on images that are
/// not the simulator's"), which starves tracking. Printed when `--detector gy` runs them on a
/// sequence without the simulator's `instances.txt`.
const SIMULATOR_ONLY_WARNING: &str = "warning: --detector gy: the shipped models/gy-sim.safetensors is trained on \
gyslam's simulator only and this sequence is not one of its (no instances.txt); on other images it \
reports furniture as people and robots (on the ICL living room, no people in it: boxes on 210 of 211 \
frames, 93 tracked, ATE 0.83 m against 0.012 m without a detector). Use weights trained on your \
camera's images (`gyslam train`, then --detector gy:best.safetensors) or another detector's boxes \
(--detector labels; scripts/yolox_labels.py writes them from a COCO YOLOX model)";

/// [`SIMULATOR_ONLY_WARNING`] once for each sequence a process opens: `bench slam` builds a
/// detector for every run of a sequence, and one warning says it.
fn warn_once_per_sequence(sequence: &Path) {
    static WARNED: std::sync::Mutex<std::collections::BTreeSet<std::path::PathBuf>> =
        std::sync::Mutex::new(std::collections::BTreeSet::new());
    let first = WARNED
        .lock()
        .map(|mut warned| warned.insert(sequence.to_path_buf()))
        .unwrap_or(true);
    if first {
        eprintln!("{}", SIMULATOR_ONLY_WARNING);
    }
}

impl BoxSource {
    /// The network's precision on this CPU (`bf16` or `fp32`); `None` without a network.
    /// Recorded in stats.json: timings and boxes differ between the two.
    pub fn precision(&self) -> Option<&'static str> {
        match self {
            BoxSource::Model { precision, .. } => Some(precision.name()),
            _ => None,
        }
    }

    /// The network's input size (the longer side, pixels); `None` without a network. Recorded
    /// in stats.json beside the precision, for the same reason.
    pub fn imgsz(&self) -> Option<usize> {
        match self {
            BoxSource::Model { detector, .. } => Some(detector.options.imgsz),
            _ => None,
        }
    }

    /// From `--detector`: `none`, `labels`, `gy` (the shipped models/gy-sim.safetensors) or
    /// `MODEL:WEIGHTS.safetensors` (`gy:...`; nc 3: person, robot, package); a network runs at
    /// the settings' `Detector.ImageSize`, else at the size its weights were trained at.
    pub fn parse(
        spec: &str,
        sequence: &Path,
        select: &DetectorSettings,
        sequential: bool,
    ) -> Result<BoxSource, String> {
        let timeout = (!sequential).then(|| Duration::from_secs_f64(select.timeout_ms / 1e3));
        match spec {
            "none" => Ok(BoxSource::None),
            "labels" => Ok(BoxSource::Labels {
                dir: sequence.join("labels"),
                select: select.clone(),
            }),
            "gy" => {
                let shipped = gy_detect::shipped::shipped_model().map_err(|e| format!("--detector gy: {e}"))?;
                if !super::moving_inliers::is_simulated(sequence) {
                    warn_once_per_sequence(sequence);
                }
                BoxSource::model(shipped.net, shipped.imgsz, select, timeout, spec)
            }
            other => match other.split_once(':') {
                Some((model, weights)) if !model.is_empty() && !weights.is_empty() => {
                    let (net, trained) =
                        crate::commands::detect::network_with_defaults(Some(model), Some(3), Some(Path::new(weights)))
                            .map_err(|e| format!("--detector {other}: {e:#}"))?;
                    BoxSource::model(net, trained.unwrap_or(MODEL_IMGSZ), select, timeout, other)
                }
                _ => Err(format!(
                    "--detector {other}: available are `none`, `labels`, `gy` (the shipped model) and `gy:WEIGHTS.safetensors` (or MODEL:WEIGHTS)"
                )),
            },
        }
    }

    /// A network on `Detector.Workers` one-thread pools of its own, boxes at `conf_threshold`
    /// and above, at `Detector.ImageSize` where the settings name one, else at `trained_imgsz`
    /// (the weights' training size); bf16 where the CPU has AMX and the settings ask for it or leave it to `auto`
    /// (the default), else fp32 (with a warning where bf16 was asked for: settings files travel
    /// between machines).
    fn model(
        mut net: gy_detect::nn::Network,
        trained_imgsz: usize,
        select: &DetectorSettings,
        timeout: Option<Duration>,
        spec: &str,
    ) -> Result<BoxSource, String> {
        let bf16 = match select.precision {
            gy_io::DetectorPrecision::Fp32 => false,
            gy_io::DetectorPrecision::Auto => net.use_bf16(),
            gy_io::DetectorPrecision::Bf16 => {
                let on = net.use_bf16();
                if !on {
                    eprintln!(
                        "warning: Detector.Precision bf16 needs AMX, which this CPU (or kernel) lacks; running fp32"
                    );
                }
                on
            }
        };
        Ok(BoxSource::Model {
            timeout,
            precision: if bf16 {
                gy_io::DetectorPrecision::Bf16
            } else {
                gy_io::DetectorPrecision::Fp32
            },
            detector: Arc::new(YoloDetector {
                net,
                options: DetectOptions {
                    imgsz: select.imgsz.unwrap_or(trained_imgsz),
                    conf: select.conf_threshold as f32,
                    ..DetectOptions::default()
                },
            }),
            select: select.clone(),
            pools: (0..select.workers.max(1))
                .map(|w| {
                    rayon::ThreadPoolBuilder::new()
                        .num_threads(1)
                        .thread_name(move |_| format!("detector-{w}"))
                        .build()
                        .map_err(|e| format!("--detector {spec}: cannot start its thread: {e}"))
                })
                .collect::<Result<_, _>>()?,
        })
    }

    /// How many frames are detected at once (1 without a network).
    pub fn workers(&self) -> usize {
        match self {
            BoxSource::Model { pools, .. } => pools.len(),
            _ => 1,
        }
    }

    /// The detection worker (and pool) of frame `index`: the pipeline's routing and the pool
    /// choice in [`BoxSource::boxes`] follow this one rule.
    pub fn worker_of(&self, index: usize) -> usize {
        index % self.workers()
    }

    pub fn is_none(&self) -> bool {
        matches!(self, BoxSource::None)
    }

    /// The dynamic boxes of frame `index` (colour image `rgb`) in pixels (`x0 y0 x1 y1`),
    /// clipped to the image. `Err` names the file (and line) at fault; a missing labels file
    /// is an error too.
    pub fn boxes(&self, sequence: &TumSequence, index: usize, rgb: &RgbImage) -> Result<Vec<[f32; 4]>, String> {
        let (fw, fh) = (rgb.width() as f64, rgb.height() as f64);
        let clip = |b: [f64; 4]| {
            [
                b[0].clamp(0.0, fw) as f32,
                b[1].clamp(0.0, fh) as f32,
                b[2].clamp(0.0, fw) as f32,
                b[3].clamp(0.0, fh) as f32,
            ]
        };
        match self {
            BoxSource::None => Ok(Vec::new()),
            BoxSource::Model {
                detector,
                select,
                pools,
                timeout,
                ..
            } => Ok(detect_in_pool(detector, &pools[self.worker_of(index)], rgb, *timeout)?
                .into_iter()
                .filter(|d| select.dynamic_classes.contains(&d.class) && d.score as f64 >= select.conf_threshold)
                .map(|d| clip(d.bbox.map(|v| v as f64)))
                .collect()),
            BoxSource::Labels { dir, select } => {
                let stem = sequence.frames[index]
                    .rgb
                    .file_stem()
                    .and_then(|s| s.to_str())
                    .unwrap_or_default()
                    .to_string();
                let path = dir.join(format!("{stem}.txt"));
                let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
                let detections = parse_detections(&path, &text).map_err(|e| e.to_string())?;
                Ok(detections
                    .into_iter()
                    .filter(|d| select.dynamic_classes.contains(&d.class) && d.conf >= select.conf_threshold)
                    .map(|d| clip([d.bbox.x1 * fw, d.bbox.y1 * fh, d.bbox.x2 * fw, d.bbox.y2 * fh]))
                    .collect())
            }
        }
    }
}

/// The mask that keeps features out of the boxes, or `None` without boxes.
pub fn box_mask(boxes: &[[f32; 4]], (w, h): (u32, u32)) -> Option<FeatureMask> {
    if boxes.is_empty() {
        return None;
    }
    let mut mask = FeatureMask::new(w as usize, h as usize);
    for b in boxes {
        mask.forbid_box(b[0], b[1], b[2], b[3]);
    }
    Some(mask)
}

/// How features in dynamic boxes are treated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DynamicFilter {
    /// GY-SLAM's method: no feature is extracted inside a box.
    Box,
    /// Inside a box, only the object is dropped: features clearly behind its depth (the
    /// background seen around a person) are kept, except in the box's bottom quarter (legs and
    /// feet, at the floor's depth). The feature budget grows with the background so kept, up
    /// to twice the settings' (`box`'s density of features over what is open).
    BoxDepth,
    /// As `box`, but boxes whose content has not moved (checked by geometry against an earlier
    /// frame) are not masked: a person sitting still helps tracking.
    BoxStill,
}

impl DynamicFilter {
    pub fn name(self) -> &'static str {
        match self {
            DynamicFilter::Box => "box",
            DynamicFilter::BoxDepth => "box-depth",
            DynamicFilter::BoxStill => "box-still",
        }
    }
}

/// Pixels around an object's silhouette that stay masked too (`BoxDepth`): an ORB descriptor
/// reads a 31-pixel patch, so a corner next to a person partly describes the person.
pub const SILHOUETTE_MARGIN: usize = 10;

/// The most `box-depth` raises the extractor's budget by (see [`ObjectMask::budget`]): with
/// boxes over most of the view, keeping `box`'s density there would cost the tracker several
/// times its usual features.
pub const MAX_BUDGET_GAIN: f64 = 2.0;

/// `BoxDepth`'s mask, and how much of the image it opens against the whole boxes.
pub struct ObjectMask {
    pub mask: FeatureMask,
    /// Open pixels under `mask` over open pixels under `box`'s mask (1 or more).
    pub open_gain: f64,
}

impl ObjectMask {
    /// The extractor's budget for this frame, given the settings' `n_features`: as many features
    /// per open pixel as `box` would extract, so the background kept inside the boxes is
    /// added to the features outside them rather than drawn from them. With a fixed budget,
    /// `box-depth` moved features from the rest of the image to the background behind the
    /// people, often beyond `ThDepth`, and on a moving camera (which sees that background
    /// from outside the boxes anyway) came out 2-5% worse than `box` on three of ten sitting
    /// halfsphere seeds (docs/BENCHMARKS.md).
    pub fn budget(&self, n_features: usize) -> usize {
        (n_features as f64 * self.open_gain.clamp(1.0, MAX_BUDGET_GAIN)).round() as usize
    }
}

/// `BoxDepth`'s mask: inside each box, the object's pixels (not clearly behind its depth, or
/// without depth) and the box's bottom [`gy_dense::dynamic::FEET_SHARE`], grown by [`SILHOUETTE_MARGIN`] but not
/// beyond the boxes; the background seen around the object stays open. `None` without boxes.
///
/// The mask is a subset of `box`'s on purpose: growing the object out of its box took the
/// chairs and desk edges right around a seated person, the nearest static structure and so
/// the one that pins the camera's translation best, and doubled the ATE of still-camera
/// sitting sequences against `box` (4.70 vs 2.38 mm; 2.42 with the growth kept in the box).
pub fn object_mask(boxes: &[[f32; 4]], depth: &[f32], (width, height): (usize, usize)) -> Option<ObjectMask> {
    if boxes.is_empty() {
        return None;
    }
    let limits = background_limits(boxes, depth, width, height);
    let inside = box_mask(boxes, (width as u32, height as u32))?;
    let mut object = vec![0u8; width * height];
    mark_objects(boxes, &limits, depth, width, height, &mut object);
    let mut grown = dilate(&object, width, height, SILHOUETTE_MARGIN);
    // One pass keeps the object inside its boxes and counts what each mask leaves open.
    let (mut open_object, mut open_boxes) = (0usize, 0usize);
    for (g, &i) in grown.iter_mut().zip(&inside.data) {
        *g &= i;
        open_object += (*g == 0) as usize;
        open_boxes += (i == 0) as usize;
    }
    let open_gain = open_object as f64 / open_boxes.max(1) as f64;
    let mut mask = FeatureMask::new(width, height);
    mask.data = grown;
    Some(ObjectMask { mask, open_gain })
}

/// Binary dilation by a (2r+1)-square, separably with running counts: O(pixels). The vertical
/// pass keeps one count per column and walks the image row by row (walking it column by
/// column, a cache line per pixel, was most of `box-depth`'s mask time: ~6% of a run's CPU).
fn dilate(src: &[u8], w: usize, h: usize, r: usize) -> Vec<u8> {
    let mut rows = vec![0u8; w * h];
    for y in 0..h {
        let line = &src[y * w..(y + 1) * w];
        let mut count: usize = line[..r.min(w)].iter().map(|&v| v as usize).sum();
        for x in 0..w {
            if x + r < w {
                count += line[x + r] as usize;
            }
            if x > r {
                count -= line[x - r - 1] as usize;
            }
            rows[y * w + x] = (count > 0) as u8;
        }
    }
    let mut out = vec![0u8; w * h];
    // counts[x]: set pixels of column x in rows [y - r, y + r].
    let mut counts = vec![0u32; w];
    for row in rows.chunks_exact(w).take(r.min(h)) {
        counts.iter_mut().zip(row).for_each(|(c, &v)| *c += v as u32);
    }
    for y in 0..h {
        if y + r < h {
            let enter = &rows[(y + r) * w..(y + r + 1) * w];
            counts.iter_mut().zip(enter).for_each(|(c, &v)| *c += v as u32);
        }
        if y > r {
            let leave = &rows[(y - r - 1) * w..(y - r) * w];
            counts.iter_mut().zip(leave).for_each(|(c, &v)| *c -= v as u32);
        }
        for (o, &c) in out[y * w..(y + 1) * w].iter_mut().zip(&counts) {
            *o = (c > 0) as u8;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_object_mask_covers_the_person_and_its_rim_not_the_wall_behind() {
        let (w, h) = (80usize, 40usize);
        let mut depth = vec![3.0f32; w * h];
        // A person at 1 m filling a third of its box's width, a wall at 3 m around it.
        for y in 0..h {
            for x in 30..50 {
                depth[y * w + x] = 1.0;
            }
        }
        let object = object_mask(&[[10.0, 0.0, 70.0, 40.0]], &depth, (w, h)).unwrap();
        let mask = &object.mask;
        assert!(mask.forbidden(40.0, 10.0), "the person");
        assert!(mask.forbidden(21.0, 10.0) && mask.forbidden(59.0, 10.0), "its rim");
        assert!(
            !mask.forbidden(18.0, 10.0) && !mask.forbidden(62.0, 10.0),
            "the wall behind"
        );
        assert!(!mask.forbidden(75.0, 10.0), "outside the box");
        // The box's bottom quarter (rows 30..40), where legs stand at the floor's depth, is
        // masked whole, and grown by the rim like the object.
        assert!(
            mask.forbidden(12.0, 35.0) && mask.forbidden(68.0, 31.0),
            "the feet band"
        );
        assert!(mask.forbidden(12.0, 21.0) && !mask.forbidden(12.0, 19.0), "its rim");
        assert!(!mask.forbidden(75.0, 35.0), "outside the box");
        // The box leaves 800 of the 3200 pixels open; the object mask 1200 (the wall beside
        // the person in the top 20 rows): the budget grows by half, up to its cap.
        assert_eq!(object.open_gain, 1.5);
        assert_eq!(object.budget(1000), 1500);
        let wide = ObjectMask {
            mask: FeatureMask::new(1, 1),
            open_gain: 7.0,
        };
        assert_eq!(wide.budget(1000), 2000);
        // An object at the box's edge does not grow out of it: what lies outside the boxes
        // is open, as with `box`.
        let at_edge = object_mask(&[[30.0, 0.0, 50.0, 40.0]], &depth, (w, h)).unwrap().mask;
        assert!(at_edge.forbidden(30.0, 20.0) && at_edge.forbidden(49.0, 20.0));
        assert!(!at_edge.forbidden(29.0, 20.0) && !at_edge.forbidden(50.0, 20.0));
        assert!(object_mask(&[], &depth, (w, h)).is_none());
        // Dilation agrees with the direct definition.
        let mut src = vec![0u8; 12 * 9];
        src[4 * 12 + 5] = 1;
        src[12 + 1] = 1;
        let d = dilate(&src, 12, 9, 2);
        for y in 0..9i64 {
            for x in 0..12i64 {
                let near = [(5i64, 4i64), (1, 1)]
                    .iter()
                    .any(|&(px, py)| (x - px).abs() <= 2 && (y - py).abs() <= 2);
                assert_eq!(d[(y * 12 + x) as usize] == 1, near, "({x}, {y})");
            }
        }
    }
}
