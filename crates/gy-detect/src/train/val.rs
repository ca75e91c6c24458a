//! Validation as yolov5's val.py runs it during and after training: each image letterboxed
//! (long side `imgsz`, padded to a multiple of 32), the inference network, multi-label NMS at
//! conf 0.001 and IoU 0.6 (max 300 boxes), matched against the labels at IoU 0.50:0.05:0.95,
//! `ap_per_class`; and the validation losses from the same raw head maps.

use super::data::Sample;
use crate::detector::{decode, letterbox, non_max_suppression, Detection};
use crate::loss::{compute_loss, LevelOutput, LossConfig, LossGains, Target};
use crate::metrics::{evaluate, Box2, Label, MapMetrics, Prediction};
use crate::nn::Network;
use rayon::prelude::*;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValOptions {
    pub imgsz: usize,
    pub conf: f32,
    pub iou: f32,
    pub max_det: usize,
    /// Gains of the validation losses (the training run's).
    pub loss: LossGains,
}

impl ValOptions {
    /// val.py's defaults.
    pub fn val_py(imgsz: usize) -> ValOptions {
        ValOptions {
            imgsz,
            conf: 0.001,
            iou: 0.6,
            max_det: 300,
            loss: LossGains::default(),
        }
    }
}

#[derive(Debug, Clone)]
pub struct ValResult {
    pub metrics: MapMetrics,
    /// Mean (box, obj, cls) loss per image.
    pub loss: [f64; 3],
    pub images: usize,
    pub labels: usize,
    pub predictions: usize,
}

/// One image's predictions and labels, as `evaluate` takes them.
type ImageResult = (Vec<Prediction>, Vec<Label>);

/// One image's detections (network-input pixels) with val.py's multi-label candidates: every
/// class whose obj x class score passes `conf` is a candidate of its own.
fn multi_label_candidates(rows: &[Vec<f32>], conf: f32) -> Vec<Detection> {
    let mut out = Vec::new();
    for r in rows {
        if r[4] <= conf {
            continue;
        }
        let bbox = [
            r[0] - r[2] / 2.0,
            r[1] - r[3] / 2.0,
            r[0] + r[2] / 2.0,
            r[1] + r[3] / 2.0,
        ];
        for (class, &c) in r[5..].iter().enumerate() {
            let score = r[4] * c;
            if score > conf {
                out.push(Detection { bbox, class, score });
            }
        }
    }
    // val.py keeps at most max_nms = 30000 candidates, the most confident.
    if out.len() > 30000 {
        out.sort_by(|a, b| b.score.total_cmp(&a.score));
        out.truncate(30000);
    }
    out
}

/// Run `net` over `samples` (images already at their stored size) and score it.
pub fn validate(
    net: &Network,
    samples: &[Sample],
    options: &ValOptions,
    progress: &(dyn Fn(usize) + Sync),
) -> ValResult {
    let nl = net.arch.anchors.len();
    let loss_cfg = LossConfig::scaled(&options.loss, nl, net.arch.nc, options.imgsz);
    let anchors = net.arch.grid_anchors();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let per_image: Vec<(ImageResult, [f64; 3])> = samples
        .par_iter()
        .map(|s| {
            let lb = letterbox(&s.image, options.imgsz, 32);
            let (h, w) = (lb.input.h, lb.input.w);
            let maps = net.forward(&lb.input);
            let rows = decode(&maps, &net.arch.anchors, h);
            let dets = non_max_suppression(
                multi_label_candidates(&rows, options.conf),
                options.iou,
                options.max_det,
            );
            // Boxes in the letterboxed input's pixels on both sides: IoU does not care.
            let to_input = |v: f32, pad: f32| v * lb.gain + pad;
            let labels: Vec<Label> = s
                .objects
                .iter()
                .map(|o| Label {
                    class: o.class,
                    bbox: Box2 {
                        x1: to_input(o.bbox[0], lb.pad.0) as f64,
                        y1: to_input(o.bbox[1], lb.pad.1) as f64,
                        x2: to_input(o.bbox[2], lb.pad.0) as f64,
                        y2: to_input(o.bbox[3], lb.pad.1) as f64,
                    },
                })
                .collect();
            let predictions: Vec<Prediction> = dets
                .iter()
                .map(|d| Prediction {
                    bbox: Box2 {
                        x1: d.bbox[0] as f64,
                        y1: d.bbox[1] as f64,
                        x2: d.bbox[2] as f64,
                        y2: d.bbox[3] as f64,
                    },
                    conf: d.score as f64,
                    class: d.class,
                })
                .collect();
            let targets: Vec<Target> = labels
                .iter()
                .map(|l| Target {
                    image: 0,
                    class: l.class,
                    cx: (l.bbox.x1 + l.bbox.x2) / 2.0 / w as f64,
                    cy: (l.bbox.y1 + l.bbox.y2) / 2.0 / h as f64,
                    w: (l.bbox.x2 - l.bbox.x1) / w as f64,
                    h: (l.bbox.y2 - l.bbox.y1) / h as f64,
                })
                .collect();
            let levels: Vec<LevelOutput> = maps
                .iter()
                .map(|m| LevelOutput {
                    data: &m.data,
                    bs: 1,
                    na: m.na,
                    ny: m.h,
                    nx: m.w,
                    no: m.no,
                })
                .collect();
            let l = compute_loss(&levels, &targets, &anchors, &loss_cfg);
            progress(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1);
            ((predictions, labels), [l.lbox, l.lobj, l.lcls])
        })
        .collect();
    let n = per_image.len().max(1) as f64;
    let mut loss = [0.0; 3];
    for (_, l) in &per_image {
        for k in 0..3 {
            loss[k] += l[k] / n;
        }
    }
    let labels = per_image.iter().map(|((_, l), _)| l.len()).sum();
    let predictions = per_image.iter().map(|((p, _), _)| p.len()).sum();
    let pairs: Vec<(Vec<Prediction>, Vec<Label>)> = per_image.into_iter().map(|(p, _)| p).collect();
    ValResult {
        metrics: evaluate(&pairs),
        loss,
        images: pairs.len(),
        labels,
        predictions,
    }
}
