//! `ate_spread.png` of `gyslam bench slam`: every run's ATE RMSE per sequence and mode, the
//! picture of the spread table. One column per sequence, the modes side by side in it, each run
//! a dot and the median a bar; a log scale, because plain SLAM's walking runs sit two orders of
//! magnitude above the box modes' and a linear axis would flatten the modes that matter.

use anyhow::{Context, Result};
use plotters::prelude::*;
use std::path::Path;

/// One sequence's runs: `(mode name, ATE RMSE of each run in metres)`.
pub struct SequenceRuns {
    pub sequence: String,
    pub modes: Vec<(String, Vec<f64>)>,
}

/// Colours of the modes in the order given (matplotlib's tab10, readable on white).
fn mode_colour(k: usize) -> RGBColor {
    const COLOURS: [RGBColor; 6] = [
        RGBColor(214, 39, 40),
        RGBColor(31, 119, 180),
        RGBColor(44, 160, 44),
        RGBColor(148, 103, 189),
        RGBColor(255, 127, 14),
        RGBColor(23, 190, 207),
    ];
    COLOURS[k % COLOURS.len()]
}

/// "sim_fr3_walking_halfsphere" -> ("walking", "halfsphere"): two short lines under a column.
fn short_name(sequence: &str) -> (String, String) {
    let s = sequence.trim_start_matches("sim_").trim_start_matches("fr3_");
    match s.split_once('_') {
        Some((a, b)) => (a.to_string(), b.replace('_', " ")),
        None => (s.to_string(), String::new()),
    }
}

/// Draw the runs of every sequence into `png`. Runs without a finite, positive ATE are left out
/// (a log axis has no place for them); nothing is written when no run has one.
pub fn plot_spread(sequences: &[SequenceRuns], png: &Path) -> Result<()> {
    let values_mm = || {
        sequences
            .iter()
            .flat_map(|s| s.modes.iter().flat_map(|(_, v)| v.iter()))
            .map(|v| v * 1e3)
            .filter(|v| v.is_finite() && *v > 0.0)
    };
    let (lo, hi) = values_mm().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if !lo.is_finite() {
        return Ok(());
    }
    let (lo, hi) = (lo / 1.5, (hi * 1.5).max(lo * 2.0));
    let mode_names: Vec<String> = sequences
        .iter()
        .flat_map(|s| s.modes.iter().map(|(m, _)| m.clone()))
        .fold(Vec::new(), |mut names, m| {
            if !names.contains(&m) {
                names.push(m);
            }
            names
        });
    gy_eval::plot::ensure_font()?;
    let n = sequences.len().max(1);
    let (w, h) = ((160 * n as u32 + 120).max(640), 620u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE)?;
        // The caption and the legend get a strip of their own, so neither covers a dot.
        let (top, area) = root.split_vertically(64);
        top.draw(&Text::new(
            "ATE RMSE of every run (dots) and the median (bars), mm",
            (16, 8),
            ("sans-serif", 20).into_font(),
        ))?;
        for (k, m) in mode_names.iter().enumerate() {
            let (x, y) = (90 + 150 * k as i32, 48);
            top.draw(&Circle::new((x, y), 5, mode_colour(k).filled()))?;
            top.draw(&Text::new(m.clone(), (x + 10, y - 8), ("sans-serif", 16).into_font()))?;
        }
        // The y axis holds log10(mm), with ticks drawn here at 1, 2 and 5 of each decade:
        // plotters' own log axis labels only some decades on short ranges.
        let (ylo, yhi) = (lo.log10(), hi.log10());
        let mut chart = ChartBuilder::on(&area)
            .margin(12)
            .x_label_area_size(48)
            .y_label_area_size(64)
            .build_cartesian_2d(-0.5f64..(n as f64 - 0.5), ylo..yhi)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_labels(0)
            .y_labels(0)
            .y_desc("ATE RMSE (mm)")
            .draw()?;
        let decades = (ylo.floor() as i32)..=(yhi.ceil() as i32);
        for tick in decades.flat_map(|d| [1.0, 2.0, 5.0].map(|m| m * 10f64.powi(d))) {
            let y = tick.log10();
            if y < ylo || y > yhi {
                continue;
            }
            chart.draw_series(std::iter::once(PathElement::new(
                vec![(-0.5, y), (n as f64 - 0.5, y)],
                RGBColor(225, 225, 225),
            )))?;
            // Backend coordinates are the whole picture's: labels go on the root.
            let (px, py) = chart.backend_coord(&(-0.5, y));
            let label = if tick >= 10.0 {
                format!("{tick:.0}")
            } else {
                format!("{tick}")
            };
            root.draw(&Text::new(
                label.clone(),
                (px - 10 - 7 * label.len() as i32, py - 7),
                ("sans-serif", 14).into_font(),
            ))?;
        }
        let width = 0.7 / mode_names.len().max(1) as f64;
        for (i, s) in sequences.iter().enumerate() {
            for (m, runs) in &s.modes {
                let k = mode_names.iter().position(|x| x == m).unwrap_or(0);
                let x = i as f64 - 0.35 + width * (k as f64 + 0.5);
                let colour = mode_colour(k);
                let mm: Vec<f64> = runs
                    .iter()
                    .map(|v| v * 1e3)
                    .filter(|v| v.is_finite() && *v > 0.0)
                    .collect();
                if mm.is_empty() {
                    continue;
                }
                chart.draw_series(
                    mm.iter()
                        .map(|&v| Circle::new((x, v.log10()), 4, colour.mix(0.75).filled())),
                )?;
                let median = gy_eval::Statistics::from_errors(&mm).median.log10();
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![(x - width * 0.45, median), (x + width * 0.45, median)],
                    colour.stroke_width(3),
                )))?;
            }
            // Column separators and the sequence's name under its column.
            if i + 1 < n {
                let sep = i as f64 + 0.5;
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![(sep, ylo), (sep, yhi)],
                    RGBColor(200, 200, 200),
                )))?;
            }
            let (first, second) = short_name(&s.sequence);
            let (px, py) = chart.backend_coord(&(i as f64, ylo));
            let style = ("sans-serif", 15).into_font().color(&BLACK);
            let centred = |t: &str| px - (t.len() as i32 * 7) / 2;
            root.draw(&Text::new(first.clone(), (centred(&first), py + 8), style.clone()))?;
            root.draw(&Text::new(second.clone(), (centred(&second), py + 26), style))?;
        }
        root.present()?;
    }
    let img = image::RgbImage::from_raw(w, h, buf).context("plot buffer")?;
    img.save_with_format(png, image::ImageFormat::Png)
        .with_context(|| format!("writing {}", png.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sequence_names_split_into_two_lines() {
        assert_eq!(
            short_name("sim_fr3_walking_halfsphere"),
            ("walking".to_string(), "halfsphere".to_string())
        );
        assert_eq!(
            short_name("sim_pf_wheeled_fast"),
            ("pf".to_string(), "wheeled fast".to_string())
        );
        assert_eq!(short_name("office"), ("office".to_string(), String::new()));
    }

    #[test]
    fn the_plot_is_written_and_runs_without_an_ate_are_left_out() {
        let dir = std::env::temp_dir().join(format!("gyslam-spread-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let png = dir.join("ate_spread.png");
        let seqs = vec![
            SequenceRuns {
                sequence: "sim_fr3_walking_xyz".into(),
                modes: vec![
                    ("none".into(), vec![0.038, 0.041, 0.12]),
                    ("box-depth".into(), vec![0.0036, f64::NAN, 0.0037]),
                ],
            },
            SequenceRuns {
                sequence: "sim_static_xyz".into(),
                modes: vec![("none".into(), vec![0.0026])],
            },
        ];
        plot_spread(&seqs, &png).unwrap();
        let img = image::open(&png).unwrap().to_rgb8();
        assert_eq!(img.width(), 640);
        // Some pixels carry the modes' colours (dots drawn), not only white and grey.
        let red = img.pixels().filter(|p| p[0] > 150 && p[1] < 120 && p[2] < 120).count();
        assert!(red > 20, "{red} red pixels");
        // Nothing to draw: no file.
        let empty = dir.join("empty.png");
        plot_spread(
            &[SequenceRuns {
                sequence: "s".into(),
                modes: vec![("none".into(), vec![f64::NAN])],
            }],
            &empty,
        )
        .unwrap();
        assert!(!empty.exists());
        std::fs::remove_dir_all(&dir).ok();
    }
}
