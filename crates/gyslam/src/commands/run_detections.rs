//! Where `gyslam run` gets its dynamic-object boxes (the detection slot of the pipeline) and
//! how it turns them into a feature mask (`--dynamic-filter box`, GY-SLAM's method: no feature
//! is extracted inside a dynamic box, so none reaches pose estimation or the map).

use std::path::{Path, PathBuf};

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
