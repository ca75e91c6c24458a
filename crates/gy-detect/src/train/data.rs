//! YOLO-format datasets as yolov5's `LoadImagesAndLabels` reads them: `data.yaml` (`path`,
//! `train`, `val`, `nc`, `names`), images under the split's folder, labels at the same path
//! with `images` replaced by `labels` and the extension by `.txt`. Images are decoded once and
//! kept resized so their long side is the training size (yolov5's `load_image` cache).
//!
//! Bad data never stops a run half-way: every problem is found while loading. A missing or
//! empty label file is a background image (valid); an unreadable image, or labels outside
//! [0, 1], skip that image with a warning (counted); class ids >= nc and malformed lines are
//! errors naming the file and line.

use crate::yolo_files::{parse_data_yaml, parse_labels, DataYaml};
use image::RgbImage;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("{path}: {message}")]
    File { path: String, message: String },
    #[error(transparent)]
    Yolo(#[from] crate::yolo_files::YoloFileError),
}

fn file_err(path: &Path, message: impl Into<String>) -> DataError {
    DataError::File {
        path: path.display().to_string(),
        message: message.into(),
    }
}

/// One object: class and box `x1 y1 x2 y2` in the stored image's pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Object {
    pub class: usize,
    pub bbox: [f32; 4],
}

#[derive(Debug, Clone)]
pub struct Sample {
    pub path: PathBuf,
    pub image: RgbImage,
    pub objects: Vec<Object>,
}

/// What loading skipped or assumed, reported as yolov5 reports its label cache.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LoadReport {
    pub found: usize,
    pub background: usize,
    pub missing_labels: usize,
    pub corrupt: usize,
    pub warnings: Vec<String>,
}

#[derive(Debug, Clone)]
pub struct Split {
    pub samples: Vec<Sample>,
    pub report: LoadReport,
}

/// A parsed data.yaml with its splits' folders resolved.
#[derive(Debug, Clone)]
pub struct DataConfig {
    pub yaml: DataYaml,
    pub train: PathBuf,
    pub val: PathBuf,
    pub nc: usize,
    pub names: Vec<String>,
}

impl DataConfig {
    pub fn load(path: &Path) -> Result<DataConfig, DataError> {
        let text = std::fs::read_to_string(path).map_err(|e| file_err(path, e.to_string()))?;
        let yaml = parse_data_yaml(path, &text)?;
        let dir = path.parent().unwrap_or(Path::new("."));
        // yolov5: `path` is the dataset root (relative ones to the working directory in yolov5;
        // here to the yaml's folder, so a dataset can be moved); splits relative to it.
        let root = match &yaml.path {
            Some(p) if Path::new(p).is_absolute() => PathBuf::from(p),
            Some(p) => dir.join(p),
            None => dir.to_path_buf(),
        };
        let split = |key: &str, v: &Option<String>| -> Result<PathBuf, DataError> {
            let v = v.as_ref().ok_or_else(|| file_err(path, format!("no `{key}` split")))?;
            let p = Path::new(v);
            Ok(if p.is_absolute() { p.to_path_buf() } else { root.join(p) })
        };
        let names = yaml.names.clone();
        let nc = yaml
            .nc
            .or((!names.is_empty()).then_some(names.len()))
            .ok_or_else(|| file_err(path, "neither `nc` nor `names` is given"))?;
        let names = if names.is_empty() {
            (0..nc).map(|k| format!("class{k}")).collect()
        } else {
            names
        };
        Ok(DataConfig {
            train: split("train", &yaml.train)?,
            val: split("val", &yaml.val)?,
            yaml,
            nc,
            names,
        })
    }
}

const IMAGE_EXTENSIONS: [&str; 6] = ["png", "jpg", "jpeg", "bmp", "tif", "tiff"];

/// yolov5's `img2label_paths`: the last `images` folder becomes `labels`, extension `.txt`.
pub fn label_path(image: &Path) -> PathBuf {
    let parts: Vec<_> = image.components().collect();
    let at = parts.iter().rposition(|c| c.as_os_str() == "images");
    let mut out = PathBuf::new();
    for (k, c) in parts.iter().enumerate() {
        if Some(k) == at {
            out.push("labels");
        } else {
            out.push(c.as_os_str());
        }
    }
    out.set_extension("txt");
    out
}

/// The images of a split folder (sorted, so runs are reproducible).
pub fn list_images(dir: &Path) -> Result<Vec<PathBuf>, DataError> {
    let entries = std::fs::read_dir(dir).map_err(|e| file_err(dir, format!("cannot list images: {e}")))?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
        })
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(file_err(dir, "no images (png, jpg, bmp, tif) in this folder"));
    }
    Ok(files)
}

/// Load a split, resizing each image so its long side is `size` (bilinear; the boxes follow).
pub fn load_split(
    dir: &Path,
    nc: usize,
    size: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Split, DataError> {
    use rayon::prelude::*;
    let files = list_images(dir)?;
    let done = std::sync::atomic::AtomicUsize::new(0);
    let loaded: Vec<Result<Result<Sample, String>, DataError>> = files
        .par_iter()
        .map(|path| {
            let r = load_sample(path, nc, size);
            progress(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1, files.len());
            r
        })
        .collect();
    let mut report = LoadReport::default();
    let mut samples = Vec::new();
    for (path, r) in files.iter().zip(loaded) {
        match r? {
            Ok(s) => {
                if s.objects.is_empty() {
                    report.background += 1;
                } else {
                    report.found += 1;
                }
                if !label_path(path).exists() {
                    report.missing_labels += 1;
                }
                samples.push(s);
            }
            Err(warning) => {
                report.corrupt += 1;
                report.warnings.push(warning);
            }
        }
    }
    if samples.is_empty() {
        return Err(file_err(dir, "no usable images"));
    }
    Ok(Split { samples, report })
}

/// `Ok(Err(warning))` for an image to skip, `Err` for a dataset error.
fn load_sample(path: &Path, nc: usize, size: usize) -> Result<Result<Sample, String>, DataError> {
    let labels_file = label_path(path);
    let labels = match std::fs::read_to_string(&labels_file) {
        Ok(text) => parse_labels(&labels_file, &text)?,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
        Err(e) => return Err(file_err(&labels_file, e.to_string())),
    };
    for (k, l) in labels.iter().enumerate() {
        if l.class >= nc {
            return Err(file_err(
                &labels_file,
                format!("label {} has class {} but the dataset has nc = {nc}", k + 1, l.class),
            ));
        }
        let b = l.bbox;
        const SLACK: f64 = 1e-6;
        if [b.x1, b.y1, b.x2, b.y2].iter().any(|v| *v < -SLACK || *v > 1.0 + SLACK) {
            return Ok(Err(format!(
                "{}: label {} is outside [0, 1] (not normalised?); image skipped",
                labels_file.display(),
                k + 1
            )));
        }
    }
    let image = match image::open(path) {
        Ok(i) => i.to_rgb8(),
        Err(e) => return Ok(Err(format!("{}: unreadable image ({e}); skipped", path.display()))),
    };
    let (w0, h0) = (image.width(), image.height());
    let r = size as f64 / w0.max(h0) as f64;
    let image = if (r - 1.0).abs() > 1e-9 {
        let (w, h) = (
            ((w0 as f64 * r).round() as u32).max(1),
            ((h0 as f64 * r).round() as u32).max(1),
        );
        image::imageops::resize(&image, w, h, image::imageops::FilterType::Triangle)
    } else {
        image
    };
    let (w, h) = (image.width() as f32, image.height() as f32);
    let objects = labels
        .iter()
        .map(|l| Object {
            class: l.class,
            bbox: [
                l.bbox.x1.clamp(0.0, 1.0) as f32 * w,
                l.bbox.y1.clamp(0.0, 1.0) as f32 * h,
                l.bbox.x2.clamp(0.0, 1.0) as f32 * w,
                l.bbox.y2.clamp(0.0, 1.0) as f32 * h,
            ],
        })
        .collect();
    Ok(Ok(Sample {
        path: path.to_path_buf(),
        image,
        objects,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn label_paths_follow_yolov5() {
        assert_eq!(
            label_path(Path::new("/d/images/train/a.png")),
            PathBuf::from("/d/labels/train/a.txt")
        );
        assert_eq!(
            label_path(Path::new("images/x/images/val/b.jpg")),
            PathBuf::from("images/x/labels/val/b.txt")
        );
    }
}
