//! Detection metrics exactly as YOLOv5 v7.0's val.py computes them: `process_batch` (which
//! predictions are true positives at IoU 0.50:0.05:0.95) and `ap_per_class` (precision-recall
//! curves per class, AP by 101-point interpolation of the precision envelope integrated with the
//! trapezoid rule, P and R read at the confidence of the best smoothed mean F1).
//!
//! The quirks are kept on purpose, because users compare these numbers with yolov5's: a
//! detection keeps only its best-IoU label, a label goes to the lowest-index (highest-confidence)
//! detection among those, and a detection that loses its label is not re-matched. NumPy's
//! `interp`, `linspace`, `trapz` and the box filter `smooth` are reproduced operation by operation.

/// val.py's `iouv = torch.linspace(0.5, 0.95, 10)` (float32 values).
pub const IOU_THRESHOLDS: [f64; 10] = [
    0.5,
    0.550000011920929,
    0.6000000238418579,
    0.6499999761581421,
    0.699999988079071,
    0.75,
    0.800000011920929,
    0.8500000238418579,
    0.8999999761581421,
    0.949999988079071,
];

/// A box `x1 y1 x2 y2` (any units, the same for every box of an image).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Box2 {
    pub x1: f64,
    pub y1: f64,
    pub x2: f64,
    pub y2: f64,
}

impl Box2 {
    /// From a YOLO `cx cy w h` box.
    pub fn from_xywh(cx: f64, cy: f64, w: f64, h: f64) -> Box2 {
        Box2 {
            x1: cx - w / 2.0,
            y1: cy - h / 2.0,
            x2: cx + w / 2.0,
            y2: cy + h / 2.0,
        }
    }

    fn area(&self) -> f64 {
        (self.x2 - self.x1) * (self.y2 - self.y1)
    }
}

/// yolov5's `box_iou` (eps 1e-7 in the denominator). Axis-aligned IoU does not change when x
/// and y are scaled, so normalised YOLO coordinates give the pixel IoU.
pub fn box_iou(a: &Box2, b: &Box2) -> f64 {
    let w = (a.x2.min(b.x2) - a.x1.max(b.x1)).max(0.0);
    let h = (a.y2.min(b.y2) - a.y1.max(b.y1)).max(0.0);
    let inter = w * h;
    inter / (a.area() + b.area() - inter + 1e-7)
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Label {
    pub class: usize,
    pub bbox: Box2,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    pub bbox: Box2,
    pub conf: f64,
    pub class: usize,
}

/// val.py's `process_batch`: for each prediction (in the given order, which should be NMS's:
/// by descending confidence) whether it is a true positive at each IoU threshold.
pub fn match_predictions(predictions: &[Prediction], labels: &[Label]) -> Vec<[bool; 10]> {
    let mut correct = vec![[false; 10]; predictions.len()];
    let iou: Vec<Vec<f64>> = labels
        .iter()
        .map(|l| predictions.iter().map(|p| box_iou(&l.bbox, &p.bbox)).collect())
        .collect();
    for (k, &threshold) in IOU_THRESHOLDS.iter().enumerate() {
        // (label, detection, iou) candidates.
        let mut matches: Vec<(usize, usize, f64)> = Vec::new();
        for (li, l) in labels.iter().enumerate() {
            for (di, p) in predictions.iter().enumerate() {
                if iou[li][di] >= threshold && l.class == p.class {
                    matches.push((li, di, iou[li][di]));
                }
            }
        }
        if matches.len() > 1 {
            // Highest IoU first; then each detection's first (best) candidate, ordered by
            // detection index (np.unique); then each label's first candidate in that order.
            matches.sort_by(|a, b| b.2.total_cmp(&a.2));
            let mut by_detection: Vec<(usize, usize, f64)> = Vec::new();
            for m in &matches {
                if !by_detection.iter().any(|d| d.1 == m.1) {
                    by_detection.push(*m);
                }
            }
            by_detection.sort_by_key(|m| m.1);
            let mut by_label: Vec<(usize, usize, f64)> = Vec::new();
            for m in &by_detection {
                if !by_label.iter().any(|l| l.0 == m.0) {
                    by_label.push(*m);
                }
            }
            matches = by_label;
        }
        for (_, di, _) in matches {
            correct[di][k] = true;
        }
    }
    correct
}

/// The figures of one class.
#[derive(Debug, Clone, PartialEq)]
pub struct ClassMetrics {
    pub class: usize,
    pub n_gt: usize,
    pub p: f64,
    pub r: f64,
    pub f1: f64,
    pub ap50: f64,
    /// Mean AP over the ten thresholds (AP@0.5:0.95).
    pub ap: f64,
    pub ap_per_iou: [f64; 10],
    pub tp: f64,
    pub fp: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct MapMetrics {
    /// The classes present in the labels, in ascending order.
    pub per_class: Vec<ClassMetrics>,
    pub mp: f64,
    pub mr: f64,
    pub map50: f64,
    pub map: f64,
    /// Index into `linspace(0, 1, 1000)` of the confidence at which P and R are read.
    pub max_f1_index: usize,
}

/// NumPy's `linspace(0, 1, n)`.
fn linspace01(n: usize) -> Vec<f64> {
    let step = 1.0 / (n - 1) as f64;
    let mut v: Vec<f64> = (0..n).map(|k| k as f64 * step).collect();
    v[n - 1] = 1.0;
    v
}

/// NumPy's `interp(x, xp, fp, left, right)` for non-decreasing `xp`, case by case as its C code.
fn interp(x: f64, xp: &[f64], fp: &[f64], left: f64, right: f64) -> f64 {
    let n = xp.len();
    if x < xp[0] {
        return left;
    }
    if x > xp[n - 1] {
        return right;
    }
    let j = xp.partition_point(|&v| v <= x) - 1;
    if j == n - 1 || xp[j] == x {
        return fp[j];
    }
    let slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j]);
    slope * (x - xp[j]) + fp[j]
}

/// yolov5's `compute_ap`: 101-point interpolation of the precision envelope, trapezoid rule.
fn compute_ap(recall: &[f64], precision: &[f64]) -> f64 {
    let mut mrec = Vec::with_capacity(recall.len() + 2);
    mrec.push(0.0);
    mrec.extend_from_slice(recall);
    mrec.push(1.0);
    let mut mpre = Vec::with_capacity(precision.len() + 2);
    mpre.push(1.0);
    mpre.extend_from_slice(precision);
    mpre.push(0.0);
    for k in (0..mpre.len() - 1).rev() {
        mpre[k] = mpre[k].max(mpre[k + 1]);
    }
    let x = linspace01(101);
    let y: Vec<f64> = x
        .iter()
        .map(|&v| interp(v, &mrec, &mpre, mpre[0], mpre[mpre.len() - 1]))
        .collect();
    (0..x.len() - 1)
        .map(|k| (x[k + 1] - x[k]) * (y[k] + y[k + 1]) / 2.0)
        .sum()
}

/// yolov5's `smooth(y, f)`: box filter of `round(len * f * 2) // 2 + 1` taps, edges padded.
fn smooth(y: &[f64], f: f64) -> Vec<f64> {
    let nf = ((y.len() as f64 * f * 2.0).round() as usize) / 2 + 1;
    let pad = nf / 2;
    let mut padded = vec![y[0]; pad];
    padded.extend_from_slice(y);
    padded.extend(std::iter::repeat_n(y[y.len() - 1], pad));
    let w = 1.0 / nf as f64;
    (0..y.len())
        .map(|i| padded[i..i + nf].iter().fold(0.0, |acc, &v| acc + v * w))
        .collect()
}

/// yolov5's `ap_per_class` followed by val.py's summary. `tp[i]`, `conf[i]`, `pred_class[i]`
/// describe every prediction of the data set; `label_classes` holds the class of every label.
pub fn ap_per_class(tp: &[[bool; 10]], conf: &[f64], pred_class: &[usize], label_classes: &[usize]) -> MapMetrics {
    let mut order: Vec<usize> = (0..conf.len()).collect();
    order.sort_by(|&a, &b| conf[b].total_cmp(&conf[a]));
    let mut classes: Vec<usize> = label_classes.to_vec();
    classes.sort_unstable();
    classes.dedup();
    let px = linspace01(1000);
    let mut p_curves = vec![vec![0.0; 1000]; classes.len()];
    let mut r_curves = vec![vec![0.0; 1000]; classes.len()];
    let mut aps = vec![[0.0f64; 10]; classes.len()];
    let mut n_gts = vec![0usize; classes.len()];
    for (ci, &c) in classes.iter().enumerate() {
        let idx: Vec<usize> = order.iter().copied().filter(|&i| pred_class[i] == c).collect();
        let n_l = label_classes.iter().filter(|&&l| l == c).count();
        n_gts[ci] = n_l;
        if idx.is_empty() || n_l == 0 {
            continue;
        }
        let neg_conf: Vec<f64> = idx.iter().map(|&i| -conf[i]).collect();
        for k in 0..10 {
            let (mut tpc, mut fpc) = (0.0f64, 0.0f64);
            let mut recall = Vec::with_capacity(idx.len());
            let mut precision = Vec::with_capacity(idx.len());
            for &i in &idx {
                if tp[i][k] {
                    tpc += 1.0;
                } else {
                    fpc += 1.0;
                }
                recall.push(tpc / (n_l as f64 + 1e-16));
                precision.push(tpc / (tpc + fpc));
            }
            if k == 0 {
                for (j, &x) in px.iter().enumerate() {
                    r_curves[ci][j] = interp(-x, &neg_conf, &recall, 0.0, recall[recall.len() - 1]);
                    p_curves[ci][j] = interp(-x, &neg_conf, &precision, 1.0, precision[precision.len() - 1]);
                }
            }
            aps[ci][k] = compute_ap(&recall, &precision);
        }
    }
    let f1: Vec<Vec<f64>> = p_curves
        .iter()
        .zip(&r_curves)
        .map(|(p, r)| p.iter().zip(r).map(|(&p, &r)| 2.0 * p * r / (p + r + 1e-16)).collect())
        .collect();
    let nc = classes.len().max(1) as f64;
    let mean_f1: Vec<f64> = (0..1000).map(|j| f1.iter().map(|c| c[j]).sum::<f64>() / nc).collect();
    let smoothed = smooth(&mean_f1, 0.1);
    // argmax: the first maximum, as NumPy's.
    let mut best = 0;
    for (j, &v) in smoothed.iter().enumerate() {
        if v > smoothed[best] {
            best = j;
        }
    }
    let per_class: Vec<ClassMetrics> = classes
        .iter()
        .enumerate()
        .map(|(ci, &c)| {
            let (p, r) = (p_curves[ci][best], r_curves[ci][best]);
            let tp = (r * n_gts[ci] as f64).round_ties_even();
            ClassMetrics {
                class: c,
                n_gt: n_gts[ci],
                p,
                r,
                f1: f1[ci][best],
                ap50: aps[ci][0],
                ap: aps[ci].iter().sum::<f64>() / 10.0,
                ap_per_iou: aps[ci],
                tp,
                fp: (tp / (p + 1e-16) - tp).round_ties_even(),
            }
        })
        .collect();
    let mean = |f: &dyn Fn(&ClassMetrics) -> f64| per_class.iter().map(f).sum::<f64>() / nc;
    MapMetrics {
        mp: mean(&|c| c.p),
        mr: mean(&|c| c.r),
        map50: mean(&|c| c.ap50),
        map: mean(&|c| c.ap),
        per_class,
        max_f1_index: best,
    }
}

/// Metrics of a data set given per image `(predictions sorted by descending confidence, labels)`.
pub fn evaluate(images: &[(Vec<Prediction>, Vec<Label>)]) -> MapMetrics {
    let (mut tp, mut conf, mut pred_class, mut label_classes) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (predictions, labels) in images {
        label_classes.extend(labels.iter().map(|l| l.class));
        if predictions.is_empty() {
            continue;
        }
        tp.extend(match_predictions(predictions, labels));
        conf.extend(predictions.iter().map(|p| p.conf));
        pred_class.extend(predictions.iter().map(|p| p.class));
    }
    ap_per_class(&tp, &conf, &pred_class, &label_classes)
}
