//! YOLOv5 v7.0's training loss (`utils/loss.py` ComputeLoss with hyp.scratch-low), forward in
//! float64: the target assignment (`build_targets`: anchors within a ratio of 4, the own cell
//! plus up to two neighbour cells), CIoU box loss, objectness BCE against the detached CIoU with
//! per-level balance, class BCE, and the gains scaled as train.py scales them.
//!
//! This is the reference the training path is checked against (and the target assignment it
//! uses: assignment has no gradient). Tested against ../shared/fixtures/train/loss_fixture.

/// One ground-truth box of a batch: `(image, class, cx, cy, w, h)`, xywh normalised.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    pub image: usize,
    pub class: usize,
    pub cx: f64,
    pub cy: f64,
    pub w: f64,
    pub h: f64,
}

/// The loss hyper-parameters after train.py's scaling.
#[derive(Debug, Clone, PartialEq)]
pub struct LossConfig {
    pub box_gain: f64,
    pub obj_gain: f64,
    pub cls_gain: f64,
    pub anchor_t: f64,
    /// Objectness weight per level (P3, P4, P5).
    pub balance: Vec<f64>,
}

impl LossConfig {
    /// hyp.scratch-low (box 0.05, cls 0.5, obj 1.0, anchor_t 4) scaled as train.py does for `nl`
    /// levels, `nc` classes and image size `imgsz`.
    pub fn scratch_low(nl: usize, nc: usize, imgsz: usize) -> LossConfig {
        LossConfig::scaled(&LossGains::default(), nl, nc, imgsz)
    }

    /// The gains of a hyp file scaled as train.py scales them for `nl` levels, `nc` classes
    /// and image size `imgsz`.
    pub fn scaled(g: &LossGains, nl: usize, nc: usize, imgsz: usize) -> LossConfig {
        let levels = 3.0 / nl as f64;
        LossConfig {
            box_gain: g.box_gain * levels,
            cls_gain: g.cls_gain * nc as f64 / 80.0 * levels,
            obj_gain: g.obj_gain * (imgsz as f64 / 640.0).powi(2) * levels,
            anchor_t: g.anchor_t,
            balance: if nl == 3 {
                vec![4.0, 1.0, 0.4]
            } else {
                vec![4.0, 1.0, 0.25, 0.06, 0.02]
            },
        }
    }
}

/// A hyp file's loss gains before train.py's scaling (hyp.scratch-low's by default).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LossGains {
    pub box_gain: f64,
    pub cls_gain: f64,
    pub obj_gain: f64,
    pub anchor_t: f64,
}

impl Default for LossGains {
    fn default() -> Self {
        LossGains {
            box_gain: 0.05,
            cls_gain: 0.5,
            obj_gain: 1.0,
            anchor_t: 4.0,
        }
    }
}

/// One level's raw head output, `[bs, na, ny, nx, no]` row-major, `no = 5 + nc` logits.
#[derive(Debug, Clone, Copy)]
pub struct LevelOutput<'a> {
    pub data: &'a [f32],
    pub bs: usize,
    pub na: usize,
    pub ny: usize,
    pub nx: usize,
    pub no: usize,
}

/// The rows build_targets assigns at one level.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LevelTargets {
    pub class: Vec<usize>,
    /// `(gx - gi, gy - gj, gw, gh)` in grid units.
    pub tbox: Vec<[f64; 4]>,
    /// `(image, anchor, gj, gi)`.
    pub indices: Vec<[usize; 4]>,
    /// The anchor of each row, grid units.
    pub anchor: Vec<[f64; 2]>,
}

/// yolov5's `build_targets`. `anchors[i]` are level i's anchors in grid units (pixel anchors
/// divided by the stride); `grids[i]` is `(nx, ny)`. Rows come in yolov5's order: offset block
/// (own cell, left, up, right, down), then anchor, then target.
pub fn build_targets(
    targets: &[Target],
    anchors: &[Vec<[f64; 2]>],
    grids: &[(usize, usize)],
    anchor_t: f64,
) -> Vec<LevelTargets> {
    const G: f64 = 0.5;
    let offsets: [(f64, f64); 5] = [(0.0, 0.0), (G, 0.0), (0.0, G), (-G, 0.0), (0.0, -G)];
    let mut out = Vec::with_capacity(anchors.len());
    for (anchors, &(nx, ny)) in anchors.iter().zip(grids) {
        let (fx, fy) = (nx as f64, ny as f64);
        // (anchor, target) pairs whose shapes fit, anchor-major as t[j] orders them.
        let mut kept: Vec<(usize, usize)> = Vec::new();
        for (a, an) in anchors.iter().enumerate() {
            for (k, t) in targets.iter().enumerate() {
                let (rw, rh) = (t.w * fx / an[0], t.h * fy / an[1]);
                if rw.max(1.0 / rw).max(rh.max(1.0 / rh)) < anchor_t {
                    kept.push((a, k));
                }
            }
        }
        let mut lt = LevelTargets::default();
        for (block, &(ox, oy)) in offsets.iter().enumerate() {
            for &(a, k) in &kept {
                let t = &targets[k];
                let (gx, gy) = (t.cx * fx, t.cy * fy);
                let (gxi, gyi) = (fx - gx, fy - gy);
                let take = match block {
                    0 => true,
                    1 => gx % 1.0 < G && gx > 1.0,
                    2 => gy % 1.0 < G && gy > 1.0,
                    3 => gxi % 1.0 < G && gxi > 1.0,
                    _ => gyi % 1.0 < G && gyi > 1.0,
                };
                if !take {
                    continue;
                }
                let gi = ((gx - ox).trunc() as i64).clamp(0, nx as i64 - 1);
                let gj = ((gy - oy).trunc() as i64).clamp(0, ny as i64 - 1);
                lt.class.push(t.class);
                lt.tbox.push([gx - gi as f64, gy - gj as f64, t.w * fx, t.h * fy]);
                lt.indices.push([t.image, a, gj as usize, gi as usize]);
                lt.anchor.push(anchors[a]);
            }
        }
        out.push(lt);
    }
    out
}

/// v7.0's `bbox_iou(xywh=True, CIoU=True, eps=1e-7)`.
pub fn ciou(b1: [f64; 4], b2: [f64; 4]) -> f64 {
    const EPS: f64 = 1e-7;
    let [x1, y1, w1, h1] = b1;
    let [x2, y2, w2, h2] = b2;
    let (b1x1, b1x2, b1y1, b1y2) = (x1 - w1 / 2.0, x1 + w1 / 2.0, y1 - h1 / 2.0, y1 + h1 / 2.0);
    let (b2x1, b2x2, b2y1, b2y2) = (x2 - w2 / 2.0, x2 + w2 / 2.0, y2 - h2 / 2.0, y2 + h2 / 2.0);
    let inter = (b1x2.min(b2x2) - b1x1.max(b2x1)).max(0.0) * (b1y2.min(b2y2) - b1y1.max(b2y1)).max(0.0);
    let union = w1 * h1 + w2 * h2 - inter + EPS;
    let iou = inter / union;
    let cw = b1x2.max(b2x2) - b1x1.min(b2x1);
    let ch = b1y2.max(b2y2) - b1y1.min(b2y1);
    let c2 = cw * cw + ch * ch + EPS;
    let rho2 = ((b2x1 + b2x2 - b1x1 - b1x2).powi(2) + (b2y1 + b2y2 - b1y1 - b1y2).powi(2)) / 4.0;
    let v = 4.0 / (std::f64::consts::PI * std::f64::consts::PI) * ((w2 / h2).atan() - (w1 / h1).atan()).powi(2);
    let alpha = v / (v - iou + (1.0 + EPS));
    iou - (rho2 / c2 + v * alpha)
}

pub(crate) fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// `BCEWithLogits(x, y)` for one element, in its numerically stable form.
pub(crate) fn bce_with_logits(x: f64, y: f64) -> f64 {
    x.max(0.0) - x * y + (-x.abs()).exp().ln_1p()
}

/// The loss components as ComputeLoss returns them (`loss_items`, gains applied, not times
/// the batch size) and its total (`(lbox + lobj + lcls) * bs`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LossValue {
    pub lbox: f64,
    pub lobj: f64,
    pub lcls: f64,
    pub total: f64,
}

impl LossValue {
    /// The summed components with the gains applied, and their total times the batch size.
    pub(crate) fn with_gains(lbox: f64, lobj: f64, lcls: f64, config: &LossConfig, bs: usize) -> LossValue {
        let (lbox, lobj, lcls) = (lbox * config.box_gain, lobj * config.obj_gain, lcls * config.cls_gain);
        LossValue {
            lbox,
            lobj,
            lcls,
            total: (lbox + lobj + lcls) * bs as f64,
        }
    }
}

/// ComputeLoss's forward pass on one batch.
pub fn compute_loss(
    outputs: &[LevelOutput],
    targets: &[Target],
    anchors: &[Vec<[f64; 2]>],
    config: &LossConfig,
) -> LossValue {
    let grids: Vec<(usize, usize)> = outputs.iter().map(|o| (o.nx, o.ny)).collect();
    let assigned = build_targets(targets, anchors, &grids, config.anchor_t);
    let (mut lbox, mut lobj, mut lcls) = (0.0, 0.0, 0.0);
    let bs = outputs.first().map_or(0, |o| o.bs);
    for (level, (o, lt)) in outputs.iter().zip(&assigned).enumerate() {
        let nc = o.no - 5;
        let cell = |b: usize, a: usize, gj: usize, gi: usize| {
            &o.data[(((b * o.na + a) * o.ny + gj) * o.nx + gi) * o.no..][..o.no]
        };
        let mut tobj = vec![0.0f64; o.bs * o.na * o.ny * o.nx];
        let n = lt.indices.len();
        if n > 0 {
            let mut box_sum = 0.0;
            let mut cls_sum = 0.0;
            for r in 0..n {
                let [b, a, gj, gi] = lt.indices[r];
                let p = cell(b, a, gj, gi);
                let px = sigmoid(p[0] as f64) * 2.0 - 0.5;
                let py = sigmoid(p[1] as f64) * 2.0 - 0.5;
                let pw = (sigmoid(p[2] as f64) * 2.0).powi(2) * lt.anchor[r][0];
                let ph = (sigmoid(p[3] as f64) * 2.0).powi(2) * lt.anchor[r][1];
                let iou = ciou([px, py, pw, ph], lt.tbox[r]);
                box_sum += 1.0 - iou;
                // Later rows at the same cell overwrite earlier ones, as the tensor write does.
                tobj[((b * o.na + a) * o.ny + gj) * o.nx + gi] = iou.max(0.0);
                if nc > 1 {
                    for c in 0..nc {
                        let y = if c == lt.class[r] { 1.0 } else { 0.0 };
                        cls_sum += bce_with_logits(p[5 + c] as f64, y);
                    }
                }
            }
            lbox += box_sum / n as f64;
            if nc > 1 {
                lcls += cls_sum / (n * nc) as f64;
            }
        }
        let mut obj_sum = 0.0;
        for (k, &t) in tobj.iter().enumerate() {
            obj_sum += bce_with_logits(o.data[k * o.no + 4] as f64, t);
        }
        lobj += obj_sum / tobj.len() as f64 * config.balance[level];
    }
    LossValue::with_gains(lbox, lobj, lcls, config, bs)
}
