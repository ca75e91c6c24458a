//! `gyslam eval map`: mAP of YOLO-format predictions against YOLO labels, as val.py.

use std::collections::BTreeSet;
use std::path::Path;

use anyhow::{Context, Result};
use gy_detect::metrics::{evaluate, Label, MapMetrics, Prediction};
use gy_detect::yolo_files::{parse_data_yaml, parse_labels, parse_predictions};
use serde::Serialize;

use crate::cli::MapArgs;
use crate::exit::BadInput;

#[derive(Serialize)]
struct ClassJson {
    class: usize,
    name: Option<String>,
    labels: usize,
    p: f64,
    r: f64,
    ap50: f64,
    ap: f64,
}

#[derive(Serialize)]
struct MapJson {
    map50: f64,
    map: f64,
    mp: f64,
    mr: f64,
    images: usize,
    labels: usize,
    predictions: usize,
    per_class: Vec<ClassJson>,
}

/// The `.txt` stems in a folder.
fn stems(dir: &Path) -> Result<BTreeSet<String>> {
    let files = super::files_with_extensions(dir, &["txt"]).map_err(|e| BadInput(format!("{}: {e}", dir.display())))?;
    Ok(files
        .iter()
        .filter_map(|p| p.file_stem().and_then(|s| s.to_str()).map(str::to_string))
        .collect())
}

fn read(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| BadInput(format!("{}: {e}", path.display())).into())
}

pub fn run(args: MapArgs) -> Result<()> {
    let names = match &args.names {
        Some(p) => {
            parse_data_yaml(p, &read(p)?)
                .map_err(|e| BadInput(e.to_string()))?
                .names
        }
        None => Vec::new(),
    };
    let label_stems = stems(&args.labels)?;
    let pred_stems = stems(&args.pred)?;
    if label_stems.is_empty() {
        return Err(BadInput(format!("{}: no label files (*.txt)", args.labels.display())).into());
    }
    let mut images: Vec<(Vec<Prediction>, Vec<Label>)> = Vec::new();
    for stem in label_stems.union(&pred_stems) {
        let labels = if label_stems.contains(stem) {
            let path = args.labels.join(format!("{stem}.txt"));
            parse_labels(&path, &read(&path)?).map_err(|e| BadInput(e.to_string()))?
        } else {
            Vec::new()
        };
        let predictions = if pred_stems.contains(stem) {
            let path = args.pred.join(format!("{stem}.txt"));
            parse_predictions(&path, &read(&path)?).map_err(|e| BadInput(e.to_string()))?
        } else {
            Vec::new()
        };
        images.push((predictions, labels));
    }
    let n_labels: usize = images.iter().map(|(_, l)| l.len()).sum();
    let n_preds: usize = images.iter().map(|(p, _)| p.len()).sum();
    if n_labels == 0 {
        return Err(BadInput(format!("{}: the label files hold no boxes", args.labels.display())).into());
    }
    let m = evaluate(&images);
    if let Some(c) = m.per_class.iter().find(|c| !names.is_empty() && c.class >= names.len()) {
        return Err(BadInput(format!("class {} in the labels has no name in the data.yaml", c.class)).into());
    }
    report(&m, &names, images.len(), n_labels, n_preds, args.json)
}

/// Print mAP figures as a val.py-style table, or as JSON (`{"map50","map","mp","mr",...,"per_class"}`).
pub(crate) fn report(
    m: &MapMetrics,
    names: &[String],
    images: usize,
    labels: usize,
    predictions: usize,
    json: bool,
) -> Result<()> {
    let name = |c: usize| names.get(c).cloned();
    let out = MapJson {
        map50: m.map50,
        map: m.map,
        mp: m.mp,
        mr: m.mr,
        images,
        labels,
        predictions,
        per_class: m
            .per_class
            .iter()
            .map(|c| ClassJson {
                class: c.class,
                name: name(c.class),
                labels: c.n_gt,
                p: c.p,
                r: c.r,
                ap50: c.ap50,
                ap: c.ap,
            })
            .collect(),
    };
    if json {
        println!("{}", serde_json::to_string(&out).context("JSON")?);
    } else {
        println!(
            "{:>12} {:>7} {:>7} {:>9} {:>9} {:>9} {:>9}",
            "Class", "Images", "Labels", "P", "R", "mAP50", "mAP50-95"
        );
        println!(
            "{:>12} {:>7} {:>7} {:>9.3} {:>9.3} {:>9.3} {:>9.3}",
            "all", out.images, out.labels, out.mp, out.mr, out.map50, out.map
        );
        for c in &out.per_class {
            let label = c.name.clone().unwrap_or_else(|| c.class.to_string());
            println!(
                "{:>12} {:>7} {:>7} {:>9.3} {:>9.3} {:>9.3} {:>9.3}",
                label, out.images, c.labels, c.p, c.r, c.ap50, c.ap
            );
        }
    }
    Ok(())
}
