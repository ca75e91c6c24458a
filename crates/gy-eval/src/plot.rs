//! PNG plots of an evaluation, like evo's `--plot`: the trajectories seen from above (the
//! reference dashed, the estimate coloured by its error, with a colour bar) and the error over
//! time with its rmse, mean, median and standard-deviation band.

mod font;

use crate::metrics::{EvalResult, Metric};
use plotters::prelude::*;
use plotters::style::colors::colormaps::ViridisRGB;
use std::path::Path;
use thiserror::Error;

pub use font::ensure_font;

#[derive(Debug, Error)]
pub enum PlotError {
    #[error("no TrueType font for plot labels: {0}")]
    Font(String),
    #[error("drawing the plot failed: {0}")]
    Draw(String),
    #[error("{}: {source}", path.display())]
    Save {
        path: std::path::PathBuf,
        #[source]
        source: image::ImageError,
    },
}

fn draw_err(e: impl std::fmt::Display) -> PlotError {
    PlotError::Draw(e.to_string())
}

/// Which two axes the trajectory view shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PlotMode {
    Xy,
    Xz,
    Yz,
    /// The two axes along which the reference extends most (a top view for most recordings).
    #[default]
    Auto,
}

impl PlotMode {
    fn axes(&self, result: &EvalResult) -> (usize, usize) {
        match self {
            PlotMode::Xy => (0, 1),
            PlotMode::Xz => (0, 2),
            PlotMode::Yz => (1, 2),
            PlotMode::Auto => {
                let pos = result.reference.positions();
                let extent = |k: usize| {
                    let (lo, hi) = pos.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                        (lo.min(p[k]), hi.max(p[k]))
                    });
                    hi - lo
                };
                let mut axes = [0usize, 1, 2];
                axes.sort_by(|&a, &b| extent(b).total_cmp(&extent(a)));
                let (a, b) = (axes[0].min(axes[1]), axes[0].max(axes[1]));
                (a, b)
            }
        }
    }
}

#[derive(Debug, Clone, Copy)]
pub struct PlotOptions {
    pub mode: PlotMode,
    pub width: u32,
    pub height: u32,
}

impl Default for PlotOptions {
    fn default() -> Self {
        PlotOptions {
            mode: PlotMode::Auto,
            width: 1280,
            height: 1100,
        }
    }
}

/// A range padded by `pad` of its length (at least a millimetre, so a still camera still plots).
fn padded(lo: f64, hi: f64, pad: f64) -> (f64, f64) {
    let len = (hi - lo).max(1e-3);
    let mid = 0.5 * (lo + hi);
    (mid - len * (0.5 + pad), mid + len * (0.5 + pad))
}

/// Write the plot of `result` to a PNG file.
pub fn plot_result(result: &EvalResult, path: &Path, opts: &PlotOptions) -> Result<(), PlotError> {
    ensure_font()?;
    let (w, h) = (opts.width, opts.height);
    let mut buf = vec![0u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        let (top, bottom) = root.split_vertically(h * 64 / 100);
        draw_trajectories(result, &top, opts.mode)?;
        draw_error_over_time(result, &bottom)?;
        root.present().map_err(draw_err)?;
    }
    let img = image::RgbImage::from_raw(w, h, buf).ok_or_else(|| PlotError::Draw("buffer size".into()))?;
    img.save_with_format(path, image::ImageFormat::Png)
        .map_err(|source| PlotError::Save {
            path: path.to_path_buf(),
            source,
        })
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;

/// Per-pose colour values for the estimate: APE errors directly; for RPE each pair's error is
/// given to the pair's second pose, as evo does.
fn estimate_path_with_errors(result: &EvalResult) -> Vec<(usize, f64)> {
    match result.metric {
        Metric::Ape => result.errors.iter().copied().enumerate().collect(),
        Metric::Rpe => {
            let mut v: Vec<(usize, f64)> = Vec::with_capacity(result.id_pairs.len() + 1);
            if let Some(&(i, _)) = result.id_pairs.first() {
                v.push((i, result.errors[0]));
            }
            v.extend(result.id_pairs.iter().zip(&result.errors).map(|(&(_, j), &e)| (j, e)));
            v
        }
    }
}

fn draw_trajectories(result: &EvalResult, area: &Area, mode: PlotMode) -> Result<(), PlotError> {
    let (ax, ay) = mode.axes(result);
    let axis_name = ["x", "y", "z"];
    let (area, bar_area) = area.split_horizontally(area.dim_in_pixel().0.saturating_sub(150));
    let reference: Vec<(f64, f64)> = result
        .reference
        .poses
        .iter()
        .map(|p| (p.translation.vector[ax], p.translation.vector[ay]))
        .collect();
    let estimate: Vec<(f64, f64)> = result
        .estimate
        .poses
        .iter()
        .map(|p| (p.translation.vector[ax], p.translation.vector[ay]))
        .collect();
    let all = reference.iter().chain(&estimate);
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, y) in all {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    // Equal metric scale on both axes: widen the narrower range to the area's aspect ratio.
    let (pw, ph) = area.dim_in_pixel();
    let aspect = (pw.saturating_sub(100)) as f64 / (ph.saturating_sub(120)).max(1) as f64;
    let (mut xr, mut yr) = (padded(x0, x1, 0.05), padded(y0, y1, 0.05));
    let (xl, yl) = (xr.1 - xr.0, yr.1 - yr.0);
    if xl / yl < aspect {
        xr = padded(xr.0, xr.0 + yl * aspect, 0.0);
        let shift = 0.5 * (x0 + x1) - 0.5 * (xr.0 + xr.1);
        xr = (xr.0 + shift, xr.1 + shift);
    } else {
        yr = padded(yr.0, yr.0 + xl / aspect, 0.0);
        let shift = 0.5 * (y0 + y1) - 0.5 * (yr.0 + yr.1);
        yr = (yr.0 + shift, yr.1 + shift);
    }
    let mut title = format!("{} {}", result.title(), result.alignment.description());
    if let Some(d) = &result.delta_description {
        title = format!("{title}, {d}");
    }
    let mut chart = ChartBuilder::on(&area)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .x_desc(format!("{} (m)", axis_name[ax]))
        .y_desc(format!("{} (m)", axis_name[ay]))
        .label_style(("sans-serif", 16))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(draw_err)?;
    chart
        .draw_series(DashedLineSeries::new(
            reference.iter().copied(),
            8,
            5,
            RGBColor(90, 90, 90).stroke_width(2),
        ))
        .map_err(draw_err)?
        .label("reference")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], RGBColor(90, 90, 90).stroke_width(2)));

    if result.metric == Metric::Rpe {
        // The pairs skip poses: show the whole estimate faintly beneath them.
        chart
            .draw_series(LineSeries::new(
                estimate.iter().copied(),
                RGBColor(170, 170, 220).stroke_width(1),
            ))
            .map_err(draw_err)?
            .label("estimate (all poses)")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], RGBColor(170, 170, 220).stroke_width(1)));
    }
    let coloured = estimate_path_with_errors(result);
    let (emin, emax) = (result.stats.min, result.stats.max.max(result.stats.min + 1e-12));
    chart
        .draw_series(coloured.windows(2).map(|w| {
            let (a, b) = (estimate[w[0].0], estimate[w[1].0]);
            let c: RGBColor = ViridisRGB.get_color_normalized(w[1].1, emin, emax);
            PathElement::new(vec![a, b], c.stroke_width(3))
        }))
        .map_err(draw_err)?
        .label("estimate (colour: error)")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], ViridisRGB.get_color(0.6).stroke_width(3)));
    if let (Some(first), Some(last)) = (estimate.first(), estimate.last()) {
        chart
            .draw_series([Circle::new(*first, 6, GREEN.filled())])
            .map_err(draw_err)?
            .label("start")
            .legend(|(x, y)| Circle::new((x + 12, y), 5, GREEN.filled()));
        chart
            .draw_series([TriangleMarker::new(*last, 8, RED.filled())])
            .map_err(draw_err)?
            .label("end")
            .legend(|(x, y)| TriangleMarker::new((x + 12, y), 6, RED.filled()));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 16))
        .draw()
        .map_err(draw_err)?;

    // Colour bar.
    let mut bar = ChartBuilder::on(&bar_area)
        .margin_top(60)
        .margin_bottom(57)
        .margin_right(10)
        .set_label_area_size(LabelAreaPosition::Right, 80)
        .build_cartesian_2d(0.0..1.0, emin..emax)
        .map_err(draw_err)?;
    bar.configure_mesh()
        .disable_x_mesh()
        .disable_y_mesh()
        .disable_x_axis()
        .y_desc(format!("error ({})", result.relation.unit()))
        .label_style(("sans-serif", 15))
        .draw()
        .map_err(draw_err)?;
    let steps = 200;
    bar.draw_series((0..steps).map(|k| {
        let lo = emin + (emax - emin) * k as f64 / steps as f64;
        let hi = emin + (emax - emin) * (k + 1) as f64 / steps as f64;
        let c: RGBColor = ViridisRGB.get_color_normalized(lo, emin, emax);
        Rectangle::new([(0.0, lo), (1.0, hi)], c.filled())
    }))
    .map_err(draw_err)?;
    Ok(())
}

fn draw_error_over_time(result: &EvalResult, area: &Area) -> Result<(), PlotError> {
    let t0 = result.reference.stamps.first().copied().unwrap_or(0.0);
    let points: Vec<(f64, f64)> = result
        .error_stamps
        .iter()
        .zip(&result.errors)
        .map(|(t, e)| (t - t0, *e))
        .collect();
    let s = &result.stats;
    let t_end = points
        .last()
        .map_or(1.0, |p| p.0)
        .max(points.first().map_or(0.0, |p| p.0) + 1e-3);
    let t_start = points.first().map_or(0.0, |p| p.0);
    let y_top = (s.max * 1.08).max(s.mean + s.std).max(1e-9);
    let mut chart = ChartBuilder::on(area)
        .margin(12)
        .margin_right(150)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(t_start..t_end, 0.0..y_top)
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc(format!("{} ({})", result.relation.name(), result.relation.unit()))
        .label_style(("sans-serif", 16))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(draw_err)?;
    let band = RGBColor(200, 200, 200).mix(0.5);
    chart
        .draw_series([Rectangle::new(
            [(t_start, (s.mean - s.std).max(0.0)), (t_end, s.mean + s.std)],
            band.filled(),
        )])
        .map_err(draw_err)?
        .label("std")
        .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 24, y + 5)], band.filled()));
    chart
        .draw_series(LineSeries::new(
            points.iter().copied(),
            RGBColor(60, 60, 60).stroke_width(1),
        ))
        .map_err(draw_err)?
        .label(match result.metric {
            Metric::Ape => "APE",
            Metric::Rpe => "RPE",
        })
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], RGBColor(60, 60, 60).stroke_width(1)));
    if points.len() <= 300 {
        chart
            .draw_series(points.iter().map(|&p| Circle::new(p, 3, RGBColor(60, 60, 60).filled())))
            .map_err(draw_err)?;
    }
    for (name, value, colour) in [
        ("rmse", s.rmse, RGBColor(214, 39, 40)),
        ("median", s.median, RGBColor(31, 119, 180)),
        ("mean", s.mean, RGBColor(44, 160, 44)),
    ] {
        chart
            .draw_series(LineSeries::new(
                [(t_start, value), (t_end, value)],
                colour.stroke_width(2),
            ))
            .map_err(draw_err)?
            .label(format!("{name} {value:.4}"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], colour.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 16))
        .draw()
        .map_err(draw_err)?;
    Ok(())
}
