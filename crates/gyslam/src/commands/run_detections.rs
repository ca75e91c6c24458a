//! Where `gyslam run` gets its dynamic-object boxes (the detection slot of the pipeline) and
//! how it turns them into a feature mask (`--dynamic-filter box`, GY-SLAM's method: no feature
//! is extracted inside a dynamic box, so none reaches pose estimation or the map).

use std::path::{Path, PathBuf};

use gy_dense::dynamic::{background_limits, on_object};
use gy_detect::yolo_files::parse_detections;
use gy_io::TumSequence;
use gy_orb::FeatureMask;

/// Classes treated as dynamic: person and robot (the simulator's and the paper's ids 0 and 1).
/// A package (2) is static unless carried, and a carried package lies inside its carrier's
/// box, so leaving packages out loses nothing.
pub const DYNAMIC_CLASSES: [usize; 2] = [0, 1];
/// Boxes below this confidence are ignored (YOLOv5's detect.py default).
pub const MIN_CONFIDENCE: f64 = 0.25;

#[derive(Debug, Clone, PartialEq)]
pub enum BoxSource {
    None,
    /// Precomputed detections in `DIR/labels/<rgb stem>.txt` (YOLO format, optional confidence).
    Labels(PathBuf),
}

impl BoxSource {
    /// From `--detector`: `none` or `labels` (the model-backed `gy` arrives with the shipped
    /// weights and the detection thread).
    pub fn parse(spec: &str, sequence: &Path) -> Result<BoxSource, String> {
        match spec {
            "none" => Ok(BoxSource::None),
            "labels" => Ok(BoxSource::Labels(sequence.join("labels"))),
            other => Err(format!(
                "--detector {other}: available are `none` and `labels` (the GY model needs the shipped weights, not built yet)"
            )),
        }
    }

    /// The dynamic boxes of frame `index` in pixels (`x0 y0 x1 y1`), clipped to the image.
    /// `Err` names the file (and line) at fault; a missing file is an error too.
    pub fn boxes(&self, sequence: &TumSequence, index: usize, (w, h): (u32, u32)) -> Result<Vec<[f32; 4]>, String> {
        let BoxSource::Labels(dir) = self else {
            return Ok(Vec::new());
        };
        let stem = sequence.frames[index]
            .rgb
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or_default()
            .to_string();
        let path = dir.join(format!("{stem}.txt"));
        let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        let detections = parse_detections(&path, &text).map_err(|e| e.to_string())?;
        let (fw, fh) = (w as f64, h as f64);
        Ok(detections
            .into_iter()
            .filter(|d| DYNAMIC_CLASSES.contains(&d.class) && d.conf >= MIN_CONFIDENCE)
            .map(|d| {
                [
                    (d.bbox.x1 * fw).clamp(0.0, fw) as f32,
                    (d.bbox.y1 * fh).clamp(0.0, fh) as f32,
                    (d.bbox.x2 * fw).clamp(0.0, fw) as f32,
                    (d.bbox.y2 * fh).clamp(0.0, fh) as f32,
                ]
            })
            .collect())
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
    /// background seen around a person) are kept.
    BoxDepth,
}

impl DynamicFilter {
    pub fn name(self) -> &'static str {
        match self {
            DynamicFilter::Box => "box",
            DynamicFilter::BoxDepth => "box-depth",
        }
    }
}

/// `BoxDepth`: drop the keypoints on the objects of `boxes` (inside a box and not clearly behind
/// its object, or without depth). Returns the features kept.
pub fn drop_object_features(
    features: gy_orb::Features,
    boxes: &[[f32; 4]],
    depth: &[f32],
    (width, height): (usize, usize),
) -> gy_orb::Features {
    if boxes.is_empty() {
        return features;
    }
    let limits = background_limits(boxes, depth, width, height);
    let gy_orb::Features { keypoints, descriptors } = features;
    let mut kept = gy_orb::Features::default();
    for (k, d) in keypoints.into_iter().zip(descriptors) {
        let (x, y) = (k.x.round() as usize, k.y.round() as usize);
        let z = if x < width && y < height {
            depth[y * width + x]
        } else {
            0.0
        };
        let on_object = on_object(k.x, k.y, z, boxes, &limits);
        if !on_object {
            kept.keypoints.push(k);
            kept.descriptors.push(d);
        }
    }
    kept
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_depth_drops_the_object_and_keeps_the_background_behind_it() {
        let (w, h) = (40usize, 30usize);
        // Background at 3 m; a "person" at 1 m filling x 10..20 of the box x 5..25.
        let mut depth = vec![3.0f32; w * h];
        for y in 0..h {
            for x in 10..20 {
                depth[y * w + x] = 1.0;
            }
        }
        let kp = |x: f32, y: f32| gy_orb::KeyPoint {
            x,
            y,
            level: 0,
            angle: 0.0,
            response: 1.0,
            size: 31.0,
        };
        let features = gy_orb::Features {
            keypoints: vec![kp(15.0, 10.0), kp(7.0, 10.0), kp(30.0, 10.0)],
            descriptors: vec![[0u8; 32]; 3],
        };
        let kept = drop_object_features(features, &[[5.0, 0.0, 25.0, 30.0]], &depth, (w, h));
        let xs: Vec<f32> = kept.keypoints.iter().map(|k| k.x).collect();
        assert_eq!(
            xs,
            vec![7.0, 30.0],
            "the person's feature goes, the background's and the outside one stay"
        );
    }
}
