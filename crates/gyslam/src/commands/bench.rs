//! `gyslam bench orb`: extraction time per frame over a folder of images.

use crate::cli::{BenchCommand, BenchOrbArgs, Precision};
use crate::commands::files_with_extensions;
use crate::commands::orb::{extractor, load_gray};
use crate::exit::BadInput;
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use std::time::Instant;

pub fn run(command: BenchCommand) -> Result<()> {
    match command {
        BenchCommand::Orb(args) => orb(args),
        BenchCommand::Dense(args) => super::bench_dense::run(args),
        BenchCommand::Slam(args) => super::bench_slam::run(args),
        BenchCommand::Train(args) => super::bench_train::run(args),
        BenchCommand::Detect {
            model,
            nc,
            imgsz,
            threads,
            runs,
            precision,
            layers,
            weights,
            image,
            json,
        } => detect(
            &model,
            nc,
            &imgsz,
            (threads, runs),
            precision,
            (weights.as_deref(), image.as_deref()),
            layers,
            json,
        ),
    }
}

#[derive(Serialize)]
struct DetectBench {
    ms_median: f64,
    ms_p90: f64,
    model: String,
    width: usize,
    height: usize,
    threads: usize,
    runs: usize,
    precision: &'static str,
    /// The weights timed: `random` or the file.
    weights: String,
    /// The image timed, or `synthetic`.
    image: String,
    /// With `--layers`: each layer's median time.
    #[serde(skip_serializing_if = "Option::is_none")]
    layers: Option<Vec<LayerTime>>,
}

#[derive(Serialize)]
struct LayerTime {
    index: usize,
    module: String,
    ms_median: f64,
}

#[allow(clippy::too_many_arguments)]
fn detect(
    model: &str,
    nc: Option<usize>,
    imgsz: &str,
    (threads, runs): (usize, usize),
    precision: Precision,
    (weights, image): (Option<&std::path::Path>, Option<&std::path::Path>),
    layers: bool,
    json: bool,
) -> Result<()> {
    let bad = || {
        BadInput(format!(
            "--imgsz must be WIDTHxHEIGHT in multiples of 32, got `{imgsz}`"
        ))
    };
    let (w, h) = imgsz.split_once(['x', 'X']).ok_or_else(bad)?;
    let (w, h): (usize, usize) = (w.parse().map_err(|_| bad())?, h.parse().map_err(|_| bad())?);
    if w == 0 || h == 0 || !w.is_multiple_of(32) || !h.is_multiple_of(32) {
        return Err(bad().into());
    }
    if threads == 0 || runs == 0 {
        return Err(BadInput("--threads and --runs must be at least 1".into()).into());
    }
    let mut net = match weights {
        Some(path) => super::detect::network_with_defaults(Some(model), nc, Some(path))?.0,
        None => {
            let cfg = gy_detect::ModelConfig::load(model).map_err(|e| BadInput(e.to_string()))?;
            let arch = gy_detect::Architecture::from_config(&cfg, nc).map_err(|e| BadInput(e.to_string()))?;
            gy_detect::nn::Network::new(arch, &gy_detect::nn::RandomParams { seed: 0 })
                .map_err(|e| anyhow::anyhow!(e))?
        }
    };
    super::detect::set_precision(&mut net, precision)?;
    let input = match image {
        // The detector's own letterbox to the longest side: a 640x480 frame at 320x320
        // becomes 320x256, as in `gyslam run`.
        Some(path) => {
            let rgb = image::open(path)
                .map_err(|e| BadInput(format!("{}: {e}", path.display())))?
                .to_rgb8();
            gy_detect::detector::letterbox(&rgb, w.max(h), 32).input
        }
        None => gy_detect::nn::Tensor::from_vec(
            3,
            h,
            w,
            (0..3 * h * w).map(|i| ((i * 7919) % 255) as f32 / 255.0).collect(),
        ),
    };
    let (w, h) = (input.w, input.h);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
    // Per layer, its time in each run (only with --layers: the clock reads are cheap, but the
    // whole-pass figures stay those of the plain pass).
    let mut per_layer: Vec<Vec<f64>> = Vec::new();
    let mut ms = pool.install(|| {
        for _ in 0..2 {
            std::hint::black_box(net.forward(&input));
        }
        (0..runs)
            .map(|_| {
                let t = Instant::now();
                if layers {
                    let (maps, times) = net.forward_timed(&input);
                    std::hint::black_box(maps);
                    per_layer.resize(times.len(), Vec::new());
                    per_layer.iter_mut().zip(times).for_each(|(l, t)| l.push(t));
                } else {
                    std::hint::black_box(net.forward(&input));
                }
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect::<Vec<f64>>()
    });
    ms.sort_by(f64::total_cmp);
    let layer_times = layers.then(|| {
        per_layer
            .iter_mut()
            .zip(&net.arch.layers)
            .map(|(times, l)| {
                times.sort_by(f64::total_cmp);
                LayerTime {
                    index: l.index,
                    module: l.name.clone(),
                    ms_median: quantile(times, 0.5),
                }
            })
            .collect::<Vec<_>>()
    });
    let r = DetectBench {
        ms_median: quantile(&ms, 0.5),
        ms_p90: quantile(&ms, 0.9),
        model: model.to_string(),
        width: w,
        height: h,
        threads,
        runs,
        precision: super::detect::precision_name(precision),
        weights: weights.map_or_else(|| "random".into(), |p| p.display().to_string()),
        image: image.map_or_else(|| "synthetic".into(), |p| p.display().to_string()),
        layers: layer_times,
    };
    if json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        if let Some(layers) = &r.layers {
            println!("layer  module               ms (median)  share");
            let total: f64 = layers.iter().map(|l| l.ms_median).sum();
            for l in layers {
                println!(
                    "{:>5}  {:<20} {:>11.3}  {:>4.1}%",
                    l.index,
                    l.module,
                    l.ms_median,
                    100.0 * l.ms_median / total.max(1e-12)
                );
            }
        }
        println!(
            "{} at {w}x{h}, {threads} thread(s), {}: median {:.1} ms, p90 {:.1} ms over {runs} runs",
            r.model, r.precision, r.ms_median, r.ms_p90
        );
    }
    Ok(())
}

#[derive(Serialize)]
struct OrbBench {
    ms_per_frame_median: f64,
    ms_per_frame_p90: f64,
    features_mean: f64,
    frames: usize,
    threads: usize,
    warmup_frames: usize,
}

/// The value below which `q` of the sorted samples fall (nearest rank).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let idx = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1;
    sorted[idx]
}

fn orb(args: BenchOrbArgs) -> Result<()> {
    let ex = extractor(&args.orb)?;
    let files = files_with_extensions(&args.images, &["png", "jpg", "jpeg", "bmp", "pgm"])
        .with_context(|| format!("reading {}", args.images.display()))
        .map_err(|e| BadInput(format!("{e:#}")))?;
    if files.is_empty() {
        return Err(BadInput(format!("{}: no PNG/JPEG images", args.images.display())).into());
    }
    // Decode first: only extraction is timed.
    let images = files
        .iter()
        .map(|p| load_gray(p).map(|(_, g)| g))
        .collect::<Result<Vec<_>>>()?;
    let warmup = images.len().min(3);
    for img in &images[..warmup] {
        ex.extract(img, None, args.orb.threads)
            .map_err(|e| BadInput(e.to_string()))?;
    }
    let bar = ProgressBar::new(images.len() as u64).with_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} frames {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut ms = Vec::with_capacity(images.len());
    let mut features = 0usize;
    for (img, path) in images.iter().zip(&files) {
        let t = Instant::now();
        let f = ex
            .extract(img, None, args.orb.threads)
            .map_err(|e| BadInput(format!("{}: {e}", path.display())))?;
        ms.push(t.elapsed().as_secs_f64() * 1e3);
        features += f.keypoints.len();
        bar.inc(1);
    }
    bar.finish_and_clear();
    ms.sort_by(f64::total_cmp);
    let report = OrbBench {
        ms_per_frame_median: quantile(&ms, 0.5),
        ms_per_frame_p90: quantile(&ms, 0.9),
        features_mean: features as f64 / images.len() as f64,
        frames: images.len(),
        threads: args.orb.threads,
        warmup_frames: warmup,
    };
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "ORB extraction over {} frames ({} thread(s)): median {:.2} ms, p90 {:.2} ms, {:.0} features per frame",
            report.frames, report.threads, report.ms_per_frame_median, report.ms_per_frame_p90, report.features_mean
        );
    }
    Ok(())
}
