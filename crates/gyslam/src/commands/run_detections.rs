//! Where `gyslam run` gets its dynamic-object boxes (the detection slot of the pipeline) and
//! how it turns them into a feature mask (`--dynamic-filter box`, GY-SLAM's method: no feature
//! is extracted inside a dynamic box, so none reaches pose estimation or the map).

use std::path::{Path, PathBuf};

use gy_dense::dynamic::{background_limits, on_object};
use gy_detect::yolo_files::parse_detections;
use gy_io::{DetectorSettings, TumSequence};
use gy_orb::FeatureMask;

/// Where boxes come from. Which classes are dynamic and the confidence threshold come from the
/// settings (`Detector.DynamicClasses`, default person and robot; `Detector.ConfThreshold`,
/// default 0.25): a package is static unless carried, and a carried package lies inside its
/// carrier's box, so leaving packages out loses nothing.
#[derive(Debug, Clone, PartialEq)]
pub enum BoxSource {
    None,
    /// Precomputed detections in `DIR/labels/<rgb stem>.txt` (YOLO format, optional confidence).
    Labels {
        dir: PathBuf,
        select: DetectorSettings,
    },
}

impl BoxSource {
    /// From `--detector`: `none` or `labels` (the model-backed `gy` arrives with the shipped
    /// weights and the detection thread).
    pub fn parse(spec: &str, sequence: &Path, select: &DetectorSettings) -> Result<BoxSource, String> {
        match spec {
            "none" => Ok(BoxSource::None),
            "labels" => Ok(BoxSource::Labels {
                dir: sequence.join("labels"),
                select: select.clone(),
            }),
            other => Err(format!(
                "--detector {other}: available are `none` and `labels` (the GY model needs the shipped weights, not built yet)"
            )),
        }
    }

    /// The dynamic boxes of frame `index` in pixels (`x0 y0 x1 y1`), clipped to the image.
    /// `Err` names the file (and line) at fault; a missing file is an error too.
    pub fn boxes(&self, sequence: &TumSequence, index: usize, (w, h): (u32, u32)) -> Result<Vec<[f32; 4]>, String> {
        let BoxSource::Labels { dir, select } = self else {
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
            .filter(|d| select.dynamic_classes.contains(&d.class) && d.conf >= select.conf_threshold)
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

/// Pixels around an object's silhouette that stay masked too (`BoxDepth`): an ORB descriptor
/// reads a 31-pixel patch, so a corner next to a person partly describes the person.
pub const SILHOUETTE_MARGIN: usize = 10;

/// `BoxDepth`'s mask: inside each box, the object's pixels (not clearly behind its depth, or
/// without depth) grown by [`SILHOUETTE_MARGIN`]; the background seen around the object stays
/// open. Masking before extraction lets the extractor spend its feature budget on what is
/// left. `None` without boxes.
pub fn object_mask(boxes: &[[f32; 4]], depth: &[f32], (width, height): (usize, usize)) -> Option<FeatureMask> {
    if boxes.is_empty() {
        return None;
    }
    let limits = background_limits(boxes, depth, width, height);
    let mut object = vec![0u8; width * height];
    for b in boxes {
        let (x0, y0) = (b[0].max(0.0) as usize, b[1].max(0.0) as usize);
        let (x1, y1) = (
            (b[2].ceil().max(0.0) as usize).min(width),
            (b[3].ceil().max(0.0) as usize).min(height),
        );
        for y in y0..y1 {
            for x in x0..x1 {
                if on_object(x as f32, y as f32, depth[y * width + x], boxes, &limits) {
                    object[y * width + x] = 1;
                }
            }
        }
    }
    let grown = dilate(&object, width, height, SILHOUETTE_MARGIN);
    let mut mask = FeatureMask::new(width, height);
    mask.data = grown;
    Some(mask)
}

/// Binary dilation by a (2r+1)-square, separably with running counts: O(pixels).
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
    for x in 0..w {
        let mut count: usize = (0..r.min(h)).map(|y| rows[y * w + x] as usize).sum();
        for y in 0..h {
            if y + r < h {
                count += rows[(y + r) * w + x] as usize;
            }
            if y > r {
                count -= rows[(y - r - 1) * w + x] as usize;
            }
            out[y * w + x] = (count > 0) as u8;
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
        let mask = object_mask(&[[10.0, 0.0, 70.0, 40.0]], &depth, (w, h)).unwrap();
        assert!(mask.forbidden(40.0, 20.0), "the person");
        assert!(mask.forbidden(21.0, 20.0) && mask.forbidden(59.0, 20.0), "its rim");
        assert!(
            !mask.forbidden(18.0, 20.0) && !mask.forbidden(62.0, 20.0),
            "the wall behind"
        );
        assert!(!mask.forbidden(75.0, 20.0), "outside the box");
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
