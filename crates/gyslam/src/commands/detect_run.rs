//! `gyslam detect --model NAME --weights W --source IMG|DIR`: detections on images, annotated
//! copies and JSON.

use crate::cli::DetectRunArgs;
use crate::commands::files_with_extensions;
use crate::exit::BadInput;
use anyhow::{Context, Result};
use gy_detect::{DetectOptions, Detection, Detector, YoloDetector};
use plotters::prelude::*;
use serde::Serialize;
use std::path::{Path, PathBuf};

const NAMES: [&str; 3] = ["person", "robot", "package"];
const COLOURS: [RGBColor; 6] = [
    RGBColor(255, 56, 56),
    RGBColor(72, 249, 10),
    RGBColor(255, 178, 29),
    RGBColor(0, 194, 255),
    RGBColor(207, 210, 49),
    RGBColor(146, 204, 23),
];

fn class_name(k: usize) -> String {
    NAMES.get(k).map_or_else(|| format!("class{k}"), |s| s.to_string())
}

#[derive(Serialize)]
struct JsonDetection {
    bbox: [f32; 4],
    class: usize,
    name: String,
    score: f32,
}

#[derive(Serialize)]
struct JsonImage {
    image: String,
    width: u32,
    height: u32,
    detections: Vec<JsonDetection>,
}

fn images_of(source: &Path) -> Result<Vec<PathBuf>> {
    if source.is_dir() {
        let v = files_with_extensions(source, &["png", "jpg", "jpeg", "bmp"])
            .with_context(|| format!("reading {}", source.display()))?;
        if v.is_empty() {
            return Err(BadInput(format!("{}: no images", source.display())).into());
        }
        Ok(v)
    } else if source.is_file() {
        Ok(vec![source.to_path_buf()])
    } else {
        Err(BadInput(format!("{}: no such image or folder", source.display())).into())
    }
}

/// Draw boxes with class names and scores.
fn annotate(img: &image::RgbImage, dets: &[Detection], out: &Path) -> Result<()> {
    gy_eval::plot::ensure_font()?;
    let (w, h) = img.dimensions();
    let mut buf = img.as_raw().clone();
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let thick = ((w.max(h) as f32 / 400.0).round() as u32).max(2);
        for d in dets {
            let c = COLOURS[d.class % COLOURS.len()];
            let [x1, y1, x2, y2] = d.bbox.map(|v| v.round() as i32);
            root.draw(&Rectangle::new([(x1, y1), (x2, y2)], c.stroke_width(thick)))
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            let label = format!("{} {:.2}", class_name(d.class), d.score);
            let size = (h as f64 / 35.0).max(12.0);
            let ty = (y1 - size as i32 - 2).max(0);
            root.draw(&Rectangle::new(
                [
                    (x1, ty),
                    (x1 + (label.len() as f64 * size * 0.55) as i32, ty + size as i32 + 2),
                ],
                c.filled(),
            ))
            .map_err(|e| anyhow::anyhow!("{e}"))?;
            root.draw(&Text::new(
                label,
                (x1 + 2, ty + 1),
                ("sans-serif", size).into_font().color(&WHITE),
            ))
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    image::RgbImage::from_raw(w, h, buf)
        .context("image buffer")?
        .save(out)
        .with_context(|| format!("writing {}", out.display()))
}

pub fn run(a: DetectRunArgs) -> Result<()> {
    let source = a
        .source
        .clone()
        .ok_or_else(|| BadInput("--source IMG|DIR is required".into()))?;
    if let Some(s) = a.imgsz {
        if s == 0 || !s.is_multiple_of(32) {
            return Err(BadInput(format!("--imgsz must be a positive multiple of 32, got {s}")).into());
        }
    }
    if !(0.0..=1.0).contains(&a.conf) || !(0.0..=1.0).contains(&a.iou) {
        return Err(BadInput("--conf and --iou must lie in [0, 1]".into()).into());
    }
    let files = images_of(&source)?;
    let (mut net, trained_size) =
        crate::commands::detect::network_with_defaults(a.model.as_deref(), a.nc, a.weights.as_deref())?;
    crate::commands::detect::set_precision(&mut net, a.precision)?;
    let det = YoloDetector {
        net,
        options: DetectOptions {
            imgsz: a.imgsz.or(trained_size).unwrap_or(640),
            conf: a.conf,
            iou: a.iou,
            max_det: a.max_det,
        },
    };
    if let Some(dir) = &a.save {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut all = Vec::new();
    for f in &files {
        let img = image::open(f)
            .map_err(|e| BadInput(format!("{}: {e}", f.display())))?
            .to_rgb8();
        let dets = det.detect(&img);
        if let Some(dir) = &a.save {
            annotate(
                &img,
                &dets,
                &dir.join(f.file_name().unwrap_or_default()).with_extension("png"),
            )?;
        }
        if !a.json {
            println!(
                "{}: {} detections{}",
                f.display(),
                dets.len(),
                dets.iter()
                    .map(|d| format!(", {} {:.2}", class_name(d.class), d.score))
                    .collect::<String>()
            );
        }
        all.push(JsonImage {
            image: f.display().to_string(),
            width: img.width(),
            height: img.height(),
            detections: dets
                .iter()
                .map(|d| JsonDetection {
                    bbox: d.bbox,
                    class: d.class,
                    name: class_name(d.class),
                    score: d.score,
                })
                .collect(),
        });
    }
    if a.json {
        println!("{}", serde_json::to_string(&all)?);
    }
    Ok(())
}
