//! ComputeLoss (yolov5 v7.0) with its gradient with respect to the raw head outputs. The value
//! is the one [`crate::loss::compute_loss`] computes (a test holds them equal); the target
//! assignment is its `build_targets`. The CIoU term is differentiated with forward-mode dual
//! numbers over the four box logits (alpha detached, as `bbox_iou` computes it under
//! `torch.no_grad()`); the objectness target (the CIoU) is detached too.

use super::graph::Batch;
use crate::loss::{bce_with_logits, build_targets, sigmoid, LossConfig, LossValue, Target};

/// A value with its derivatives with respect to the four box logits.
#[derive(Debug, Clone, Copy)]
struct Dual {
    v: f64,
    d: [f64; 4],
}

impl Dual {
    fn c(v: f64) -> Dual {
        Dual { v, d: [0.0; 4] }
    }
    fn var(v: f64, k: usize) -> Dual {
        let mut d = [0.0; 4];
        d[k] = 1.0;
        Dual { v, d }
    }
    fn map(self, v: f64, dv: f64) -> Dual {
        Dual {
            v,
            d: self.d.map(|x| x * dv),
        }
    }
    fn add(self, o: Dual) -> Dual {
        Dual {
            v: self.v + o.v,
            d: std::array::from_fn(|k| self.d[k] + o.d[k]),
        }
    }
    fn sub(self, o: Dual) -> Dual {
        Dual {
            v: self.v - o.v,
            d: std::array::from_fn(|k| self.d[k] - o.d[k]),
        }
    }
    fn mul(self, o: Dual) -> Dual {
        Dual {
            v: self.v * o.v,
            d: std::array::from_fn(|k| self.d[k] * o.v + o.d[k] * self.v),
        }
    }
    fn div(self, o: Dual) -> Dual {
        Dual {
            v: self.v / o.v,
            d: std::array::from_fn(|k| (self.d[k] * o.v - o.d[k] * self.v) / (o.v * o.v)),
        }
    }
    fn scale(self, s: f64) -> Dual {
        self.map(self.v * s, s)
    }
    fn min(self, o: Dual) -> Dual {
        if self.v <= o.v {
            self
        } else {
            o
        }
    }
    fn max(self, o: Dual) -> Dual {
        if self.v >= o.v {
            self
        } else {
            o
        }
    }
    fn clamp0(self) -> Dual {
        if self.v > 0.0 {
            self
        } else {
            Dual::c(0.0)
        }
    }
    fn atan(self) -> Dual {
        self.map(self.v.atan(), 1.0 / (1.0 + self.v * self.v))
    }
    fn sigmoid(self) -> Dual {
        let s = 1.0 / (1.0 + (-self.v).exp());
        self.map(s, s * (1.0 - s))
    }
}

/// `bbox_iou(xywh, CIoU)` with the predicted box as duals (same formula as [`crate::loss::ciou`]);
/// `alpha` given replaces the computed (detached) one, for tests.
fn ciou_dual(b1: [Dual; 4], b2: [f64; 4], alpha: Option<f64>) -> Dual {
    const EPS: f64 = 1e-7;
    let [x1, y1, w1, h1] = b1;
    let [x2, y2, w2, h2] = b2.map(Dual::c);
    let half = |v: Dual| v.scale(0.5);
    let (b1x1, b1x2, b1y1, b1y2) = (x1.sub(half(w1)), x1.add(half(w1)), y1.sub(half(h1)), y1.add(half(h1)));
    let (b2x1, b2x2, b2y1, b2y2) = (x2.sub(half(w2)), x2.add(half(w2)), y2.sub(half(h2)), y2.add(half(h2)));
    let inter = b1x2
        .min(b2x2)
        .sub(b1x1.max(b2x1))
        .clamp0()
        .mul(b1y2.min(b2y2).sub(b1y1.max(b2y1)).clamp0());
    let union = w1.mul(h1).add(w2.mul(h2)).sub(inter).add(Dual::c(EPS));
    let iou = inter.div(union);
    let cw = b1x2.max(b2x2).sub(b1x1.min(b2x1));
    let ch = b1y2.max(b2y2).sub(b1y1.min(b2y1));
    let c2 = cw.mul(cw).add(ch.mul(ch)).add(Dual::c(EPS));
    let dx = b2x1.add(b2x2).sub(b1x1).sub(b1x2);
    let dy = b2y1.add(b2y2).sub(b1y1).sub(b1y2);
    let rho2 = dx.mul(dx).add(dy.mul(dy)).scale(0.25);
    let t = w2.div(h2).atan().sub(w1.div(h1).atan());
    let v = t.mul(t).scale(4.0 / (std::f64::consts::PI * std::f64::consts::PI));
    let alpha = alpha.unwrap_or(v.v / (v.v - iou.v + (1.0 + EPS)));
    iou.sub(rho2.div(c2).add(v.scale(alpha)))
}

/// The CIoU of a predicted box (its four logits, decoded as ComputeLoss decodes them) with
/// its target, with derivatives with respect to the logits.
fn box_ciou(logits: [f64; 4], anchor: [f64; 2], target: [f64; 4], alpha: Option<f64>) -> Dual {
    let s: [Dual; 4] = std::array::from_fn(|k| Dual::var(logits[k], k).sigmoid());
    let px = s[0].scale(2.0).sub(Dual::c(0.5));
    let py = s[1].scale(2.0).sub(Dual::c(0.5));
    let pw = s[2].scale(2.0).mul(s[2].scale(2.0)).scale(anchor[0]);
    let ph = s[3].scale(2.0).mul(s[3].scale(2.0)).scale(anchor[1]);
    ciou_dual([px, py, pw, ph], target, alpha)
}

/// The loss of a batch and `d total / d output` for every head level, in the head's layout
/// (`n x (na * no) x ny x nx`). `anchors` are per level in grid units.
pub fn loss_and_grad(
    outputs: &[(&Batch, usize, usize)],
    targets: &[Target],
    anchors: &[Vec<[f64; 2]>],
    config: &LossConfig,
) -> (LossValue, Vec<Batch>) {
    let grids: Vec<(usize, usize)> = outputs.iter().map(|(b, _, _)| (b.w, b.h)).collect();
    let assigned = build_targets(targets, anchors, &grids, config.anchor_t);
    let bs = outputs.first().map_or(0, |o| o.0.n);
    let (mut lbox, mut lobj, mut lcls) = (0.0, 0.0, 0.0);
    let mut grads = Vec::with_capacity(outputs.len());
    for (level, ((out, na, no), lt)) in outputs.iter().zip(&assigned).enumerate() {
        let (na, no) = (*na, *no);
        let (ny, nx) = (out.h, out.w);
        let plane = ny * nx;
        let nc = no - 5;
        // Element (b, a, o, gj, gi) of the head map.
        let at = |b: usize, a: usize, o: usize, gj: usize, gi: usize| ((b * na + a) * no + o) * plane + gj * nx + gi;
        let mut grad = Batch::zeros(out.n, out.c, ny, nx);
        let mut tobj = vec![0.0f64; out.n * na * plane];
        let n = lt.indices.len();
        // Gradients first in d(loss component)/d(logit), scaled by gains and bs at the end.
        let (box_scale, cls_scale) = if n > 0 {
            (
                config.box_gain / n as f64 * bs as f64,
                config.cls_gain / (n * nc.max(1)) as f64 * bs as f64,
            )
        } else {
            (0.0, 0.0)
        };
        let (mut box_sum, mut cls_sum) = (0.0, 0.0);
        for r in 0..n {
            let [b, a, gj, gi] = lt.indices[r];
            let p: Vec<f64> = (0..no).map(|o| out.data[at(b, a, o, gj, gi)] as f64).collect();
            let iou = box_ciou([p[0], p[1], p[2], p[3]], lt.anchor[r], lt.tbox[r], None);
            box_sum += 1.0 - iou.v;
            for k in 0..4 {
                grad.data[at(b, a, k, gj, gi)] += (-iou.d[k] * box_scale) as f32;
            }
            tobj[((b * na + a) * ny + gj) * nx + gi] = iou.v.max(0.0);
            if nc > 1 {
                for c in 0..nc {
                    let y = if c == lt.class[r] { 1.0 } else { 0.0 };
                    cls_sum += bce_with_logits(p[5 + c], y);
                    grad.data[at(b, a, 5 + c, gj, gi)] += ((sigmoid(p[5 + c]) - y) * cls_scale) as f32;
                }
            }
        }
        if n > 0 {
            lbox += box_sum / n as f64;
            if nc > 1 {
                lcls += cls_sum / (n * nc) as f64;
            }
        }
        let obj_scale = config.obj_gain * config.balance[level] / tobj.len() as f64 * bs as f64;
        let mut obj_sum = 0.0;
        for b in 0..out.n {
            for a in 0..na {
                for cell in 0..plane {
                    let t = tobj[(b * na + a) * plane + cell];
                    let idx = at(b, a, 4, 0, 0) + cell;
                    let x = out.data[idx] as f64;
                    obj_sum += bce_with_logits(x, t);
                    grad.data[idx] += ((sigmoid(x) - t) * obj_scale) as f32;
                }
            }
        }
        lobj += obj_sum / tobj.len() as f64 * config.balance[level];
        grads.push(grad);
    }
    (LossValue::with_gains(lbox, lobj, lcls, config, bs), grads)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::loss::{compute_loss, LevelOutput};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_outputs(seed: u64, bs: usize, na: usize, no: usize, sizes: &[(usize, usize)]) -> Vec<Batch> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut rnd = move || rng.gen_range(-2.0f32..2.0);
        sizes
            .iter()
            .map(|&(ny, nx)| {
                let mut b = Batch::zeros(bs, na * no, ny, nx);
                b.data.iter_mut().for_each(|v| *v = rnd());
                b
            })
            .collect()
    }

    /// The head layout to ComputeLoss's `[bs, na, ny, nx, no]`.
    fn to_level(b: &Batch, na: usize, no: usize) -> Vec<f32> {
        let plane = b.h * b.w;
        let mut out = vec![0.0; b.data.len()];
        for i in 0..b.n {
            for a in 0..na {
                for o in 0..no {
                    for p in 0..plane {
                        out[((i * na + a) * plane + p) * no + o] = b.data[((i * na + a) * no + o) * plane + p];
                    }
                }
            }
        }
        out
    }

    fn total(outs: &[Batch], targets: &[Target], anchors: &[Vec<[f64; 2]>], cfg: &LossConfig) -> LossValue {
        let levels: Vec<Vec<f32>> = outs.iter().map(|b| to_level(b, 3, 8)).collect();
        let lo: Vec<LevelOutput> = outs
            .iter()
            .zip(&levels)
            .map(|(b, d)| LevelOutput {
                data: d,
                bs: b.n,
                na: 3,
                ny: b.h,
                nx: b.w,
                no: 8,
            })
            .collect();
        compute_loss(&lo, targets, anchors, cfg)
    }

    #[test]
    fn value_matches_compute_loss_and_gradient_matches_finite_differences() {
        let sizes = [(8, 10), (4, 5), (2, 3)];
        let outs = random_outputs(3, 2, 3, 8, &sizes);
        let anchors: Vec<Vec<[f64; 2]>> = vec![
            vec![[1.25, 1.625], [2.0, 3.75], [4.125, 2.875]],
            vec![[1.875, 3.8125], [3.875, 2.8125], [3.6875, 7.4375]],
            vec![[3.625, 2.8125], [4.875, 6.1875], [11.65625, 10.1875]],
        ];
        let targets = vec![
            Target {
                image: 0,
                class: 1,
                cx: 0.31,
                cy: 0.42,
                w: 0.2,
                h: 0.3,
            },
            Target {
                image: 1,
                class: 2,
                cx: 0.7,
                cy: 0.55,
                w: 0.45,
                h: 0.6,
            },
            Target {
                image: 1,
                class: 0,
                cx: 0.12,
                cy: 0.8,
                w: 0.06,
                h: 0.1,
            },
        ];
        let cfg = LossConfig::scratch_low(3, 3, 320);
        let inputs: Vec<(&Batch, usize, usize)> = outs.iter().map(|b| (b, 3, 8)).collect();
        let (value, grads) = loss_and_grad(&inputs, &targets, &anchors, &cfg);
        let reference = total(&outs, &targets, &anchors, &cfg);
        for (a, b) in [
            (value.lbox, reference.lbox),
            (value.lobj, reference.lobj),
            (value.lcls, reference.lcls),
            (value.total, reference.total),
        ] {
            assert!((a - b).abs() <= 1e-9 * b.abs().max(1e-12), "{a} vs {b}");
        }
        // Central differences on the elements with the largest gradients and some others.
        let mut checked = 0;
        for (level, g) in grads.iter().enumerate() {
            let mut order: Vec<usize> = (0..g.data.len()).collect();
            order.sort_by(|&a, &b| g.data[b].abs().total_cmp(&g.data[a].abs()));
            for &idx in order.iter().take(12).chain(order.iter().step_by(97).take(4)) {
                let h = 1e-2f32;
                let mut plus = outs.clone();
                plus[level].data[idx] += h;
                let mut minus = outs.clone();
                minus[level].data[idx] -= h;
                // Box logits' gradients hold detached terms (alpha, the objectness target);
                // `box_gradient_detaches_alpha` checks them.
                if (idx / (g.h * g.w)) % 8 < 4 {
                    continue;
                }
                let numeric = (total(&plus, &targets, &anchors, &cfg).total
                    - total(&minus, &targets, &anchors, &cfg).total)
                    / (2.0 * h as f64);
                let analytic = g.data[idx] as f64;
                assert!(
                    (numeric - analytic).abs() <= 2e-3 * analytic.abs().max(1e-2),
                    "level {level} element {idx}: analytic {analytic} numeric {numeric}"
                );
                checked += 1;
            }
        }
        assert!(checked >= 20);
    }

    #[test]
    fn box_gradient_detaches_alpha() {
        const EPS: f64 = 1e-7;
        for (logits, anchor, target) in [
            ([0.3, -0.2, 0.5, -0.4], [2.0, 3.75], [0.6, 0.4, 3.1, 4.2]),
            ([-1.2, 0.9, -0.3, 0.8], [4.125, 2.875], [0.2, 0.9, 2.5, 5.5]),
            ([2.0, 1.5, 1.1, 0.2], [1.25, 1.625], [0.5, 0.5, 1.0, 1.0]),
        ] {
            let at = box_ciou(logits, anchor, target, None);
            // alpha at the point itself, held fixed under the finite differences.
            let v = |b: [f64; 4]| {
                4.0 / (std::f64::consts::PI.powi(2)) * ((target[2] / target[3]).atan() - (b[2] / b[3]).atan()).powi(2)
            };
            let sg = |x: f64| 1.0 / (1.0 + (-x).exp());
            let decoded = [
                sg(logits[0]) * 2.0 - 0.5,
                sg(logits[1]) * 2.0 - 0.5,
                (sg(logits[2]) * 2.0).powi(2) * anchor[0],
                (sg(logits[3]) * 2.0).powi(2) * anchor[1],
            ];
            let iou_plain = crate::loss::ciou(decoded, target);
            assert!((iou_plain - at.v).abs() < 1e-12, "value {iou_plain} vs {}", at.v);
            // Recover the IoU to get alpha exactly as bbox_iou does.
            let (b1, b2) = (decoded, target);
            let inter = ((b1[0] + b1[2] / 2.0).min(b2[0] + b2[2] / 2.0)
                - (b1[0] - b1[2] / 2.0).max(b2[0] - b2[2] / 2.0))
            .max(0.0)
                * ((b1[1] + b1[3] / 2.0).min(b2[1] + b2[3] / 2.0) - (b1[1] - b1[3] / 2.0).max(b2[1] - b2[3] / 2.0))
                    .max(0.0);
            let iou = inter / (b1[2] * b1[3] + b2[2] * b2[3] - inter + EPS);
            let alpha = v(decoded) / (v(decoded) - iou + (1.0 + EPS));
            for k in 0..4 {
                let h = 1e-6;
                let mut plus = logits;
                plus[k] += h;
                let mut minus = logits;
                minus[k] -= h;
                let numeric = (box_ciou(plus, anchor, target, Some(alpha)).v
                    - box_ciou(minus, anchor, target, Some(alpha)).v)
                    / (2.0 * h);
                assert!((numeric - at.d[k]).abs() < 1e-6, "logit {k}: {} vs {numeric}", at.d[k]);
            }
        }
    }
}
