//! `gyslam train`: yolov5 v7.0's training recipe (hyp.scratch-low) on a YOLO dataset, with a
//! progress bar of the loss components and speed, validation after every epoch, results.csv,
//! results.png and checkpoints in --out.

use crate::cli::{TrainArgs, TrainDevice};
use crate::exit::BadInput;
use anyhow::{Context, Result};
use gy_detect::train::autoanchor::{check_anchors, fit, flat_anchors, label_sizes, BPR_THRESHOLD};
use gy_detect::train::data::{load_split, DataConfig, Sample};
use gy_detect::train::hyp::{parse_hyp, HypFile};
use gy_detect::train::optim::EmaHyp;
use gy_detect::train::trainer::{BatchReport, EpochReport, Monitor, TrainConfig, Trainer};
use gy_detect::{Architecture, ModelConfig};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;

struct BarMonitor {
    bar: ProgressBar,
    epochs: usize,
    out: PathBuf,
}

impl BarMonitor {
    /// A line above the bar, or on stderr when there is no bar (not a terminal: logs keep
    /// the epoch summaries).
    fn line(&self, text: String) {
        if self.bar.is_hidden() {
            eprintln!("{text}");
        } else {
            self.bar.println(text);
        }
    }
}

impl Monitor for BarMonitor {
    fn batch(&mut self, r: &BatchReport) {
        if r.batch == 1 {
            self.bar.reset();
            self.bar.set_length(r.batches as u64);
        }
        self.bar.set_position(r.batch as u64);
        self.bar.set_message(format!(
            "epoch {}/{} box {:.4} obj {:.4} cls {:.4} targets {:>3} {:.2} img/s",
            r.epoch + 1,
            self.epochs,
            r.mean_loss[0],
            r.mean_loss[1],
            r.mean_loss[2],
            r.targets,
            r.images_per_s
        ));
    }

    fn epoch(&mut self, r: &EpochReport) {
        let m = &r.val.metrics;
        self.line(format!(
            "epoch {}/{}: loss {:.4} {:.4} {:.4} | val P {:.3} R {:.3} mAP50 {:.3} mAP50-95 {:.3}{} ({:.0} s)",
            r.epoch + 1,
            self.epochs,
            r.train_loss[0],
            r.train_loss[1],
            r.train_loss[2],
            m.mp,
            m.mr,
            m.map50,
            m.map,
            if r.best { " best" } else { "" },
            r.seconds
        ));
        if let Err(e) = super::train_plot::plot_results(&self.out.join("results.csv"), &self.out.join("results.png")) {
            self.line(format!("warning: results.png not drawn: {e:#}"));
        }
    }
}

/// Opens the GPU for `--device cuda` (training and `bench train`): the device's name, or bad
/// input naming the flag where the binary was built without CUDA or no GPU answers.
pub(super) fn open_cuda() -> Result<String, BadInput> {
    gy_detect::device::select(gy_detect::device::Device::Cuda).map_err(|e| BadInput(format!("--device cuda: {e}")))
}

pub fn run(args: TrainArgs) -> Result<()> {
    if args.device == TrainDevice::Cuda {
        let name = open_cuda()?;
        eprintln!(
            "training on {name}: dense convolutions as cuBLAS products; depthwise filters, CARAFE, \
             the loss and the optimiser on the CPU"
        );
    }
    if args.imgsz == 0 || !args.imgsz.is_multiple_of(32) {
        return Err(BadInput(format!("--imgsz {} is not a positive multiple of 32", args.imgsz)).into());
    }
    if args.batch == 0 || args.epochs == 0 {
        return Err(BadInput("--batch and --epochs must be at least 1".into()).into());
    }
    if !(0.0..1.0).contains(&args.ema_decay) {
        return Err(BadInput(format!("--ema-decay must be in [0, 1), found {}", args.ema_decay)).into());
    }
    if !(args.ema_tau.is_finite() && args.ema_tau > 0.0) {
        return Err(BadInput(format!(
            "--ema-tau must be a positive number of steps, found {}",
            args.ema_tau
        ))
        .into());
    }
    let threads = args.workers.unwrap_or(0);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("starting the worker threads")?;
    pool.install(|| train(args))
}

fn train(args: TrainArgs) -> Result<()> {
    let data = DataConfig::load(&args.data).map_err(|e| BadInput(e.to_string()))?;
    let hyp = match &args.hyp {
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| BadInput(format!("{}: {e}", p.display())))?;
            parse_hyp(p, &text).map_err(BadInput)?
        }
        None => HypFile::default(),
    };
    let cfg = ModelConfig::load(&args.model).map_err(|e| BadInput(e.to_string()))?;
    let arch = Architecture::from_config(&cfg, Some(data.nc)).map_err(|e| BadInput(e.to_string()))?;
    let load = |name: &str, dir: &std::path::Path| -> Result<_> {
        let bar = ProgressBar::new(0).with_style(
            ProgressStyle::with_template("{msg} {bar:40} {pos}/{len} images")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        bar.set_message(format!("loading {name}"));
        let split = load_split(dir, data.nc, args.imgsz, &|done, total| {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        })
        .map_err(|e| BadInput(e.to_string()))?;
        bar.finish_and_clear();
        let r = &split.report;
        eprintln!(
            "{name}: {} images with objects, {} backgrounds ({} without a label file), {} skipped",
            r.found, r.background, r.missing_labels, r.corrupt
        );
        for w in r.warnings.iter().take(10) {
            eprintln!("warning: {w}");
        }
        Ok(split)
    };
    let train_split = load("train", &data.train)?;
    let val_split = load("val", &data.val)?;
    let config = TrainConfig {
        model_name: args.model.clone(),
        names: data.names.clone(),
        epochs: args.epochs,
        batch: args.batch,
        imgsz: args.imgsz,
        seed: args.seed,
        out: args.out.clone(),
        hyp: hyp.augment,
        optim: hyp.optim,
        loss: hyp.loss,
        ema: EmaHyp {
            decay: args.ema_decay,
            tau: args.ema_tau,
        },
        stop_after: args.stop_after,
    };
    let mut trainer = Trainer::new(config, arch, train_split.samples.len());
    if args.resume {
        trainer.resume().map_err(|e| BadInput(e.to_string()))?;
        eprintln!("resuming at epoch {}", trainer.next_epoch() + 1);
    } else if let Some(w) = &args.weights {
        let weights = gy_detect::nn::Weights::load(w).map_err(|e| BadInput(e.to_string()))?;
        // A shipped model name is the weights' own architecture (yolov5 without --cfg): their
        // anchors come with them. A model YAML is yolov5's --cfg: its anchors stay.
        let keep_anchors = gy_detect::config::SHIPPED_MODELS
            .iter()
            .any(|(name, _)| *name == args.model);
        let before = trainer.model.arch.anchors.clone();
        let (copied, total) = trainer
            .load_initial(&weights, keep_anchors)
            .map_err(|e| BadInput(format!("{}: {e}", w.display())))?;
        eprintln!("transferred {copied}/{total} tensors from {}", w.display());
        if trainer.model.arch.anchors != before {
            eprintln!(
                "anchors from {}: {:?} (the model's own: {before:?})",
                w.display(),
                trainer.model.arch.anchors
            );
        }
    }
    if !args.resume && !args.noautoanchor {
        autoanchor(
            &mut trainer,
            &train_split.samples,
            args.imgsz,
            hyp.loss.anchor_t,
            args.seed,
        );
    } else if !args.resume {
        report_anchor_fit(&trainer, &train_split.samples, args.imgsz, hyp.loss.anchor_t);
    }
    let bar = ProgressBar::new(1).with_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} {msg} [{elapsed_precise}, eta {eta}]")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut monitor = BarMonitor {
        bar,
        epochs: args.epochs,
        out: args.out.clone(),
    };
    trainer
        .run(&train_split.samples, &val_split.samples, &mut monitor)
        .context("training")?;
    monitor.bar.finish_and_clear();
    eprintln!(
        "done: {} (best), {} (last), results.csv, results.png in {}",
        args.out.join("best.safetensors").display(),
        args.out.join("last.safetensors").display(),
        args.out.display()
    );
    Ok(())
}

/// With `--noautoanchor`, what the kept anchors miss: a training box no anchor fits within
/// anchor_t never gets a target, so the network cannot learn it (on the simulator's 64-world
/// datasets at 320 px, 2.4% of the boxes: docs/BENCHMARKS.md).
fn report_anchor_fit(trainer: &Trainer, samples: &[Sample], imgsz: usize, anchor_t: f64) {
    let anchors = flat_anchors(&trainer.model.arch.anchors);
    let f = fit(&label_sizes(samples, imgsz), &anchors, anchor_t);
    let advice = if f.bpr > BPR_THRESHOLD {
        "a good fit"
    } else {
        "below AutoAnchor's threshold: without --noautoanchor new ones would be evolved"
    };
    eprintln!(
        "anchors kept (--noautoanchor): {:.2} anchors/target, {:.3} Best Possible Recall ({:.1}% of the training boxes fit no anchor), {advice}",
        f.aat,
        f.bpr,
        100.0 * (1.0 - f.bpr)
    );
}

/// yolov5's AutoAnchor before the first epoch, reported as check_anchors does.
fn autoanchor(trainer: &mut Trainer, samples: &[Sample], imgsz: usize, anchor_t: f64, seed: u64) {
    let check = check_anchors(samples, &trainer.model.arch.anchors, imgsz, anchor_t, seed);
    let b = check.before;
    let head = format!(
        "AutoAnchor: {:.2} anchors/target, {:.3} Best Possible Recall (BPR).",
        b.aat, b.bpr
    );
    match (&check.replaced, check.kept_poor) {
        (Some((anchors, after)), _) => {
            eprintln!("{head} Anchors are a poor fit to the dataset, new anchors evolved:");
            eprintln!(
                "AutoAnchor: {:.2} anchors/target, {:.3} BPR with anchors {anchors:?} (saved in the checkpoints)",
                after.aat, after.bpr
            );
            trainer.set_anchors(anchors.clone());
        }
        (None, true) => eprintln!("{head} Anchors are a poor fit, but the evolved ones are no better: kept"),
        (None, false) => eprintln!("{head} Current anchors are a good fit to the dataset"),
    }
}
