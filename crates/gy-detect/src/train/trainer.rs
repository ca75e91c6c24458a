//! The training loop of yolov5 v7.0's train.py: shuffled batches of augmented samples, the
//! loss and its gradient, accumulation to a nominal batch of 64, gradient-norm clipping at 10,
//! SGD, the EMA, validation of the EMA weights after every epoch, `results.csv`, and the
//! checkpoints `last.safetensors` / `best.safetensors` (EMA weights under PyTorch names, with
//! the model name, class names and image size in the metadata) plus `last_state.safetensors`
//! (raw weights, momentum, pending gradients and counters) from which `--resume` continues the
//! run exactly.

use super::augment::{sample_rng, train_sample, Hyp};
use super::data::Sample;
use super::graph::{Batch, Graph};
use super::loss_grad::loss_and_grad;
use super::model::TrainModel;
use super::optim::{Ema, EmaHyp, OptimHyp, Schedule, Sgd};
use super::val::{validate, ValOptions, ValResult};
use crate::arch::Architecture;
use crate::loss::{LossConfig, LossGains, LossValue, Target};
use crate::nn::{Network, Weights, WeightsError};
use rand::seq::SliceRandom;
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// train.py's `clip_grad_norm_(max_norm=10.0)`.
pub const MAX_GRAD_NORM: f64 = 10.0;

#[derive(Debug, Clone)]
pub struct TrainConfig {
    /// Shipped model name or YAML path (recorded in the checkpoints).
    pub model_name: String,
    pub names: Vec<String>,
    pub epochs: usize,
    pub batch: usize,
    pub imgsz: usize,
    pub seed: u64,
    pub out: PathBuf,
    pub hyp: Hyp,
    pub optim: OptimHyp,
    pub loss: LossGains,
    /// The EMA's schedule (yolov5's by default).
    pub ema: EmaHyp,
    /// Stop after this many epochs of this invocation, as an interruption would.
    pub stop_after: Option<usize>,
}

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Weights(#[from] WeightsError),
    #[error("{path}: {message}")]
    Io { path: String, message: String },
    #[error("{0}")]
    Resume(String),
}

fn io_err(path: &Path, e: impl std::fmt::Display) -> TrainError {
    TrainError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// What the caller sees after every batch.
#[derive(Debug, Clone, Copy)]
pub struct BatchReport {
    pub epoch: usize,
    pub batch: usize,
    pub batches: usize,
    /// Running means over the epoch of (box, obj, cls).
    pub mean_loss: [f64; 3],
    pub images_per_s: f64,
    pub targets: usize,
}

#[derive(Debug, Clone)]
pub struct EpochReport {
    pub epoch: usize,
    pub train_loss: [f64; 3],
    pub val: ValResult,
    pub lr: [f64; 3],
    pub fitness: f64,
    pub best: bool,
    pub seconds: f64,
}

/// yolov5's `fitness`: 0.1 mAP@0.5 + 0.9 mAP@0.5:0.95.
pub fn fitness(v: &ValResult) -> f64 {
    0.1 * v.metrics.map50 + 0.9 * v.metrics.map
}

pub trait Monitor {
    fn batch(&mut self, r: &BatchReport);
    fn epoch(&mut self, r: &EpochReport);
}

/// The counters a resumed run needs besides the tensors.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Counters {
    next_epoch: usize,
    ni: usize,
    last_opt_step: i64,
    best_fitness: f64,
}

pub struct Trainer {
    pub cfg: TrainConfig,
    pub model: TrainModel,
    pub ema: Ema,
    sgd: Sgd,
    schedule: Schedule,
    loss_cfg: LossConfig,
    counters: Counters,
}

pub const RESULTS_HEADER: &str = "epoch,train/box_loss,train/obj_loss,train/cls_loss,metrics/precision,metrics/recall,metrics/mAP_0.5,metrics/mAP_0.5:0.95,val/box_loss,val/obj_loss,val/cls_loss,x/lr0,x/lr1,x/lr2";

impl Trainer {
    pub fn new(cfg: TrainConfig, arch: Architecture, train_images: usize) -> Trainer {
        let model = TrainModel::new(arch, cfg.seed);
        let batches_per_epoch = train_images.div_ceil(cfg.batch);
        let schedule = Schedule {
            hyp: cfg.optim,
            epochs: cfg.epochs,
            batch: cfg.batch,
            batches_per_epoch,
        };
        let sgd = Sgd::new(&model.params, schedule.weight_decay());
        let loss_cfg = LossConfig::scaled(&cfg.loss, model.arch.anchors.len(), model.arch.nc, cfg.imgsz);
        Trainer {
            ema: Ema::new(&model.params, cfg.ema),
            model,
            sgd,
            schedule,
            loss_cfg,
            counters: Counters {
                next_epoch: 0,
                ni: 0,
                last_opt_step: -1,
                best_fitness: 0.0,
            },
            cfg,
        }
    }

    /// Start from given weights (a pretrained or earlier model), as train.py does: the tensors
    /// whose names and shapes fit are copied (Detect's differ when the class count does).
    /// Returns (copied, total); none copied is an error.
    ///
    /// `keep_anchors`: take the Detect anchor buffer too, as yolov5's train.py does when the
    /// model comes from the checkpoint (no `--cfg`): the head's weights were trained for those
    /// anchors, evolved by AutoAnchor or not. Without it (a model YAML, yolov5's `--cfg`), the
    /// YAML's anchors stay and AutoAnchor checks them.
    pub fn load_initial(&mut self, w: &Weights, keep_anchors: bool) -> Result<(usize, usize), TrainError> {
        let (copied, total) = self
            .model
            .params
            .load_matching(w, |name| keep_anchors || !name.ends_with(".anchors"));
        if keep_anchors {
            self.model.anchors_from_buffer();
        }
        if copied == 0 {
            return Err(TrainError::Weights(WeightsError::Mismatch(
                "no tensor fits this model (names and shapes as yolov5's state dict)".into(),
            )));
        }
        self.ema = Ema::new(&self.model.params, self.cfg.ema);
        Ok((copied, total))
    }

    /// New anchors (pixels per level) for the model and its EMA, before the first epoch
    /// (AutoAnchor).
    pub fn set_anchors(&mut self, pixels: Vec<Vec<f64>>) {
        self.model.set_anchors(pixels);
        super::model::write_anchor_buffer(&mut self.ema.model, &self.model.arch);
    }

    pub fn next_epoch(&self) -> usize {
        self.counters.next_epoch
    }

    fn metadata(&self, epoch: usize) -> BTreeMap<String, String> {
        let mut m = BTreeMap::new();
        m.insert("model".into(), self.cfg.model_name.clone());
        m.insert("names".into(), self.cfg.names.join(","));
        m.insert("nc".into(), self.model.arch.nc.to_string());
        m.insert("imgsz".into(), self.cfg.imgsz.to_string());
        m.insert("epoch".into(), epoch.to_string());
        m.insert("bn_eps".into(), crate::nn::net::BN_EPS.to_string());
        m.insert("format".into(), "gyslam-yolov5 state_dict (EMA)".into());
        m
    }

    /// The EMA network for inference.
    pub fn ema_network(&self) -> Result<Network, WeightsError> {
        Network::new(self.model.arch.clone(), &self.ema.model)
    }

    fn batch_of(&self, samples: &[Sample], epoch: usize, indices: &[usize]) -> (Batch, Vec<Target>) {
        let s = self.cfg.imgsz;
        let augmented: Vec<_> = indices
            .par_iter()
            .map(|&i| train_sample(samples, i, s, &self.cfg.hyp, &mut sample_rng(self.cfg.seed, epoch, i)))
            .collect();
        let mut batch = Batch::zeros(indices.len(), 3, s, s);
        let plane = s * s;
        let mut targets = Vec::new();
        for (k, a) in augmented.iter().enumerate() {
            let dst = &mut batch.data[k * 3 * plane..][..3 * plane];
            for (p, px) in a.image.pixels().enumerate() {
                for c in 0..3 {
                    dst[c * plane + p] = px[c] as f32 / 255.0;
                }
            }
            for o in &a.objects {
                let [x1, y1, x2, y2] = o.bbox;
                targets.push(Target {
                    image: k,
                    class: o.class,
                    cx: ((x1 + x2) / 2.0 / s as f32) as f64,
                    cy: ((y1 + y2) / 2.0 / s as f32) as f64,
                    w: ((x2 - x1) / s as f32) as f64,
                    h: ((y2 - y1) / s as f32) as f64,
                });
            }
        }
        (batch, targets)
    }

    /// One batch: forward, loss, backward (gradients accumulate in the model's parameters).
    fn train_batch(&mut self, batch: Batch, targets: &[Target]) -> LossValue {
        let mut g = Graph::new(true);
        let heads = self.model.forward(&mut g, batch);
        let anchors = self.model.grid_anchors();
        let outs: Vec<(&Batch, usize, usize)> = heads.iter().map(|h| (g.value(h.id), h.na, h.no)).collect();
        let (loss, grads) = loss_and_grad(&outs, targets, &anchors, &self.loss_cfg);
        let seeds = heads.iter().zip(grads).map(|(h, gr)| (h.id, gr)).collect();
        g.backward(&mut self.model.params, seeds);
        g.apply_running_stats(&mut self.model.params);
        loss
    }

    fn clip_gradients(&mut self) {
        let norm: f64 = self
            .model
            .params
            .params
            .iter()
            .flat_map(|p| &p.grad)
            .map(|&g| (g as f64) * (g as f64))
            .sum::<f64>()
            .sqrt();
        if norm > MAX_GRAD_NORM {
            let scale = (MAX_GRAD_NORM / (norm + 1e-6)) as f32;
            for p in &mut self.model.params.params {
                p.grad.iter_mut().for_each(|g| *g *= scale);
            }
        }
    }

    /// Train epochs from `next_epoch` to `cfg.epochs`, validating and saving after each.
    pub fn run(&mut self, train: &[Sample], val: &[Sample], monitor: &mut dyn Monitor) -> Result<(), TrainError> {
        std::fs::create_dir_all(&self.cfg.out).map_err(|e| io_err(&self.cfg.out, e))?;
        let results = self.cfg.out.join("results.csv");
        if self.counters.next_epoch == 0 || !results.exists() {
            std::fs::write(&results, format!("{RESULTS_HEADER}\n")).map_err(|e| io_err(&results, e))?;
        }
        let bs = self.cfg.batch;
        let first = self.counters.next_epoch;
        let end = self
            .cfg
            .stop_after
            .map_or(self.cfg.epochs, |n| (first + n).min(self.cfg.epochs));
        for epoch in first..end {
            let started = std::time::Instant::now();
            let mut order: Vec<usize> = (0..train.len()).collect();
            order.shuffle(&mut sample_rng(self.cfg.seed ^ 0x5EED, epoch, usize::MAX));
            let batches: Vec<&[usize]> = order.chunks(bs).collect();
            let mut sums = [0.0f64; 3];
            let mut last_lr = [0.0; 3];
            for (bi, idx) in batches.iter().enumerate() {
                let ni = self.counters.ni;
                let step = self.schedule.at(ni, epoch);
                last_lr = step.lr;
                let (batch, targets) = self.batch_of(train, epoch, idx);
                let loss = self.train_batch(batch, &targets);
                if ni as i64 - self.counters.last_opt_step >= step.accumulate as i64 {
                    self.clip_gradients();
                    self.sgd.step(&mut self.model.params, &step);
                    self.model.params.zero_grad();
                    self.ema.update(&self.model.params);
                    self.counters.last_opt_step = ni as i64;
                }
                self.counters.ni += 1;
                for (s, v) in sums.iter_mut().zip([loss.lbox, loss.lobj, loss.lcls]) {
                    *s += v;
                }
                let done = (bi + 1) as f64;
                monitor.batch(&BatchReport {
                    epoch,
                    batch: bi + 1,
                    batches: batches.len(),
                    mean_loss: sums.map(|s| s / done),
                    images_per_s: ((bi * bs + idx.len()) as f64) / started.elapsed().as_secs_f64(),
                    targets: targets.len(),
                });
            }
            let net = self.ema_network()?;
            let options = ValOptions {
                loss: self.cfg.loss,
                ..ValOptions::val_py(self.cfg.imgsz)
            };
            let val_result = validate(&net, val, &options, &|_| {});
            let fit = fitness(&val_result);
            let best = fit >= self.counters.best_fitness;
            if best {
                self.counters.best_fitness = fit;
            }
            self.counters.next_epoch = epoch + 1;
            let nb = batches.len().max(1) as f64;
            let train_loss = sums.map(|s| s / nb);
            let m = &val_result.metrics;
            let line = format!(
                "{epoch},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.8},{:.8},{:.8}\n",
                train_loss[0],
                train_loss[1],
                train_loss[2],
                m.mp,
                m.mr,
                m.map50,
                m.map,
                val_result.loss[0],
                val_result.loss[1],
                val_result.loss[2],
                last_lr[2],
                last_lr[0],
                last_lr[1],
            );
            std::fs::OpenOptions::new()
                .append(true)
                .open(&results)
                .and_then(|mut f| f.write_all(line.as_bytes()))
                .map_err(|e| io_err(&results, e))?;
            let meta = self.metadata(epoch);
            self.ema.model.save(&self.cfg.out.join("last.safetensors"), &meta)?;
            if best {
                self.ema.model.save(&self.cfg.out.join("best.safetensors"), &meta)?;
            }
            self.save_state()?;
            monitor.epoch(&EpochReport {
                epoch,
                train_loss,
                val: val_result,
                lr: last_lr,
                fitness: fit,
                best,
                seconds: started.elapsed().as_secs_f64(),
            });
        }
        Ok(())
    }

    fn state_path(&self) -> PathBuf {
        self.cfg.out.join("last_state.safetensors")
    }

    /// Raw weights, gradients pending accumulation, momentum, EMA and counters.
    fn save_state(&self) -> Result<(), TrainError> {
        let mut w = Weights::default();
        for p in &self.model.params.params {
            w.tensors
                .insert(format!("model/{}", p.name), (p.shape.clone(), p.value.clone()));
            w.tensors
                .insert(format!("grad/{}", p.name), (p.shape.clone(), p.grad.clone()));
        }
        for b in &self.model.params.buffers {
            w.tensors
                .insert(format!("model/{}", b.name), (b.shape.clone(), b.value.clone()));
        }
        for (p, m) in self.model.params.params.iter().zip(&self.sgd.momentum_buffers) {
            w.tensors
                .insert(format!("momentum/{}", p.name), (p.shape.clone(), m.clone()));
        }
        for (name, shape, v) in self.ema.model.tensors() {
            w.tensors.insert(format!("ema/{name}"), (shape, v.to_vec()));
        }
        let c = &self.counters;
        w.metadata = self.metadata(c.next_epoch.saturating_sub(1));
        for (k, v) in [
            ("next_epoch", c.next_epoch.to_string()),
            ("ni", c.ni.to_string()),
            ("last_opt_step", c.last_opt_step.to_string()),
            ("ema_updates", self.ema.updates.to_string()),
            ("ema_decay", format!("{:e}", self.cfg.ema.decay)),
            ("ema_tau", format!("{:e}", self.cfg.ema.tau)),
            ("best_fitness", format!("{:e}", c.best_fitness)),
            ("epochs", self.cfg.epochs.to_string()),
            ("batch", self.cfg.batch.to_string()),
            ("seed", self.cfg.seed.to_string()),
        ] {
            w.metadata.insert(k.into(), v);
        }
        let path = self.state_path();
        let tmp = path.with_extension("tmp");
        w.save_all(&tmp)?;
        std::fs::rename(&tmp, &path).map_err(|e| io_err(&path, e))
    }

    /// Continue from `out/last_state.safetensors`; the run's settings must be the saved ones.
    pub fn resume(&mut self) -> Result<(), TrainError> {
        let path = self.state_path();
        let w = Weights::load(&path)?;
        let meta = |k: &str| -> Result<&String, TrainError> {
            w.metadata
                .get(k)
                .ok_or_else(|| TrainError::Resume(format!("{}: no `{k}` in the state", path.display())))
        };
        let num = |k: &str| -> Result<f64, TrainError> {
            meta(k)?
                .parse::<f64>()
                .map_err(|_| TrainError::Resume(format!("{}: `{k}` is not a number", path.display())))
        };
        for (k, want) in [
            ("batch", self.cfg.batch as f64),
            ("seed", self.cfg.seed as f64),
            ("imgsz", self.cfg.imgsz as f64),
        ] {
            if num(k)? != want {
                return Err(TrainError::Resume(format!(
                    "{}: the run was started with {k} {}, not {want}",
                    path.display(),
                    num(k)?
                )));
            }
        }
        // States written before the EMA's schedule was a setting used yolov5's.
        let saved_or = |k: &str, default: f64| -> Result<f64, TrainError> {
            if w.metadata.contains_key(k) {
                num(k)
            } else {
                Ok(default)
            }
        };
        let saved_ema = EmaHyp {
            decay: saved_or("ema_decay", EmaHyp::YOLOV5.decay)?,
            tau: saved_or("ema_tau", EmaHyp::YOLOV5.tau)?,
        };
        if saved_ema != self.cfg.ema {
            return Err(TrainError::Resume(format!(
                "{}: the run was started with --ema-decay {} --ema-tau {}, not {} and {}",
                path.display(),
                saved_ema.decay,
                saved_ema.tau,
                self.cfg.ema.decay,
                self.cfg.ema.tau
            )));
        }
        if meta("model")? != &self.cfg.model_name {
            return Err(TrainError::Resume(format!(
                "{}: the run trains `{}`, not `{}`",
                path.display(),
                meta("model")?,
                self.cfg.model_name
            )));
        }
        let get = |k: String, shape: &[usize]| w.get(&k, shape).map(|v| v.to_vec());
        for p in &mut self.model.params.params {
            p.value = get(format!("model/{}", p.name), &p.shape)?;
            p.grad = get(format!("grad/{}", p.name), &p.shape)?;
        }
        for b in &mut self.model.params.buffers {
            b.value = get(format!("model/{}", b.name), &b.shape)?;
        }
        for (p, m) in self
            .model
            .params
            .params
            .iter()
            .zip(self.sgd.momentum_buffers.iter_mut())
        {
            *m = get(format!("momentum/{}", p.name), &p.shape)?;
        }
        for p in &mut self.ema.model.params {
            p.value = get(format!("ema/{}", p.name), &p.shape)?;
        }
        for b in &mut self.ema.model.buffers {
            b.value = get(format!("ema/{}", b.name), &b.shape)?;
        }
        self.model.anchors_from_buffer();
        self.counters = Counters {
            next_epoch: num("next_epoch")? as usize,
            ni: num("ni")? as usize,
            last_opt_step: num("last_opt_step")? as i64,
            best_fitness: num("best_fitness")?,
        };
        self.ema.updates = num("ema_updates")? as u64;
        // The epoch count may be raised on resume (train longer); the schedule follows it.
        self.schedule.epochs = self.cfg.epochs;
        if self.counters.next_epoch >= self.cfg.epochs {
            return Err(TrainError::Resume(format!(
                "{}: the run already finished its {} epochs (raise --epochs to go on)",
                path.display(),
                self.counters.next_epoch
            )));
        }
        Ok(())
    }
}
