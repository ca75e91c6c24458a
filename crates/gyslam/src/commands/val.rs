//! `gyslam val`: a detector on a dataset's val split, as yolov5's val.py (conf 0.001, IoU 0.6).

use crate::cli::ValArgs;
use crate::exit::BadInput;
use anyhow::Result;
use gy_detect::train::data::{load_split, DataConfig};
use gy_detect::train::val::{validate, ValOptions};

pub fn run(args: ValArgs) -> Result<()> {
    let data = DataConfig::load(&args.data).map_err(|e| BadInput(e.to_string()))?;
    let (mut net, trained_size) =
        super::detect::network_with_defaults(args.model.as_deref(), Some(data.nc), args.weights.as_deref())?;
    super::detect::set_precision(&mut net, args.precision)?;
    let imgsz = args.imgsz.or(trained_size).unwrap_or(640);
    if imgsz == 0 || !imgsz.is_multiple_of(32) {
        return Err(BadInput(format!("--imgsz {imgsz} is not a positive multiple of 32")).into());
    }
    let split = load_split(&data.val, data.nc, imgsz, &|_, _| {}).map_err(|e| BadInput(e.to_string()))?;
    for w in split.report.warnings.iter().take(10) {
        eprintln!("warning: {w}");
    }
    let options = ValOptions {
        conf: args.conf,
        iou: args.iou,
        ..ValOptions::val_py(imgsz)
    };
    let bar = indicatif::ProgressBar::new(split.samples.len() as u64).with_style(
        indicatif::ProgressStyle::with_template("val {bar:40} {pos}/{len} images ({per_sec})")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let r = validate(&net, &split.samples, &options, &|done| bar.set_position(done as u64));
    bar.finish_and_clear();
    if r.labels == 0 {
        return Err(BadInput(format!(
            "{}: the val split holds no labelled objects",
            data.val.display()
        ))
        .into());
    }
    super::eval_map::report(&r.metrics, &data.names, r.images, r.labels, r.predictions, args.json)
}
