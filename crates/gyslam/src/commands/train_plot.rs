//! `results.png` of a training run, in the layout of yolov5's `plot_results` (and the paper's
//! Figure 5): train box / obj / cls loss, precision, recall on the top row; val losses, mAP@0.5
//! and mAP@0.5:0.95 below, one point per epoch.

use anyhow::{Context, Result};
use plotters::prelude::*;
use std::path::Path;

/// Plot the columns of `results.csv` (as written by the trainer) into `png`.
pub fn plot_results(csv: &Path, png: &Path) -> Result<()> {
    let text = std::fs::read_to_string(csv).with_context(|| format!("reading {}", csv.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let rows: Vec<Vec<f64>> = lines
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split(',').map(|v| v.trim().parse().unwrap_or(f64::NAN)).collect())
        .collect();
    if rows.is_empty() {
        return Ok(());
    }
    gy_eval::plot::ensure_font()?;
    let panels = [1, 2, 3, 4, 5, 8, 9, 10, 6, 7];
    let (w, h) = (1500u32, 600u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE)?;
        let cells = root.split_evenly((2, 5));
        for (cell, &col) in cells.iter().zip(&panels) {
            let pts: Vec<(f64, f64)> = rows
                .iter()
                .filter(|r| r.len() > col && r[col].is_finite())
                .map(|r| (r[0], r[col]))
                .collect();
            let (x0, x1) = (0.0, rows.last().map_or(1.0, |r| r[0]).max(1.0));
            let (lo, hi) = pts
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
            let (lo, hi) = if lo.is_finite() {
                (lo, if hi > lo { hi } else { lo + 1.0 })
            } else {
                (0.0, 1.0)
            };
            let pad = (hi - lo) * 0.05;
            let mut chart = ChartBuilder::on(cell)
                .caption(header.get(col).copied().unwrap_or(""), ("sans-serif", 16))
                .margin(8)
                .x_label_area_size(24)
                .y_label_area_size(48)
                .build_cartesian_2d(x0..x1, (lo - pad)..(hi + pad))?;
            // Whole epochs, at most six labels: plotters' default ("10.0", "15.0", ...) ran
            // together in a 300-pixel cell once runs passed 40 epochs.
            chart
                .configure_mesh()
                .light_line_style(WHITE)
                .x_labels(6)
                .x_label_formatter(&|x| format!("{x:.0}"))
                .x_desc("epoch")
                .draw()?;
            chart.draw_series(LineSeries::new(pts.iter().copied(), BLUE.stroke_width(2)))?;
            chart.draw_series(pts.iter().map(|&p| Circle::new(p, 3, BLUE.filled())))?;
        }
        root.present()?;
    }
    let img = image::RgbImage::from_raw(w, h, buf).context("plot buffer")?;
    img.save_with_format(png, image::ImageFormat::Png)
        .with_context(|| format!("writing {}", png.display()))?;
    Ok(())
}
