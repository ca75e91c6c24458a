//! yolov5's AutoAnchor (utils/autoanchor.py, v7.0): before training, check how well the
//! model's anchors fit the dataset's boxes; below 0.98 best possible recall, compute new ones
//! by k-means on the (whitened) box sizes and a genetic refinement, and keep them if they
//! recall more.
//!
//! A box fits an anchor when neither side ratio exceeds `anchor_t` (4): the loss assigns
//! targets only to such anchors, so a box no anchor fits is never learnt. The fit metric is
//! yolov5's `min(r, 1/r)` over width and height, the worse side, of the best anchor.
//! scipy's k-means and numpy's random streams are not reproduced bit for bit (the run is
//! seeded with the training seed instead); the procedure, thresholds and counts are yolov5's.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::data::Sample;

/// Below this best possible recall the anchors are recomputed (check_anchors).
pub const BPR_THRESHOLD: f64 = 0.98;
/// Generations of the genetic refinement (kmean_anchors' `gen`).
const GENERATIONS: usize = 1000;
/// k-means restarts (scipy's `kmeans(..., iter=30)`).
const KMEANS_RUNS: usize = 30;

/// How well anchors fit a set of box sizes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnchorFit {
    /// Best possible recall: the share of boxes that some anchor fits.
    pub bpr: f64,
    /// Anchors above threshold: the mean number of anchors that fit a box.
    pub aat: f64,
}

/// What the check found and did.
#[derive(Debug, Clone, PartialEq)]
pub struct AnchorCheck {
    pub before: AnchorFit,
    /// New anchors (pixels per level, as a YAML writes them) and their fit, when the old ones
    /// fitted poorly and the new ones recall more.
    pub replaced: Option<(Vec<Vec<f64>>, AnchorFit)>,
    /// The old anchors fitted poorly but k-means found nothing better.
    pub kept_poor: bool,
}

/// The label sizes (w, h) in pixels of the training size: each image scaled so that its
/// longest side is `imgsz`, as the letterbox does.
pub fn label_sizes(samples: &[Sample], imgsz: usize) -> Vec<[f64; 2]> {
    let mut wh = Vec::new();
    for s in samples {
        let (w, h) = s.image.dimensions();
        let scale = imgsz as f64 / w.max(h).max(1) as f64;
        for o in &s.objects {
            let [x1, y1, x2, y2] = o.bbox;
            wh.push([(x2 - x1) as f64 * scale, (y2 - y1) as f64 * scale]);
        }
    }
    wh
}

/// yolov5's ratio metric of one box against one anchor: the worse of min(r, 1/r) over the
/// two sides.
fn ratio(wh: &[f64; 2], anchor: &[f64; 2]) -> f64 {
    let rw = wh[0] / anchor[0];
    let rh = wh[1] / anchor[1];
    rw.min(1.0 / rw).min(rh.min(1.0 / rh))
}

/// The fit of `anchors` (pixels) to box sizes `wh` at `anchor_t` (yolov5's thr, 4).
pub fn fit(wh: &[[f64; 2]], anchors: &[[f64; 2]], anchor_t: f64) -> AnchorFit {
    if wh.is_empty() {
        return AnchorFit { bpr: 1.0, aat: 0.0 };
    }
    let thr = 1.0 / anchor_t;
    let (mut recalled, mut above) = (0usize, 0usize);
    for b in wh {
        let mut best = 0.0f64;
        for a in anchors {
            let x = ratio(b, a);
            above += (x > thr) as usize;
            best = best.max(x);
        }
        recalled += (best > thr) as usize;
    }
    AnchorFit {
        bpr: recalled as f64 / wh.len() as f64,
        aat: above as f64 / wh.len() as f64,
    }
}

/// kmean_anchors' fitness: the mean best ratio, counting only boxes above threshold.
fn fitness(wh: &[[f64; 2]], anchors: &[[f64; 2]], thr: f64) -> f64 {
    let total: f64 = wh
        .iter()
        .map(|b| {
            let best = anchors.iter().map(|a| ratio(b, a)).fold(0.0, f64::max);
            if best > thr {
                best
            } else {
                0.0
            }
        })
        .sum();
    total / wh.len().max(1) as f64
}

/// A standard normal sample (Box-Muller; `rand` 0.8 has no normal distribution without
/// `rand_distr`, and one formula does not warrant a dependency).
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.gen_range(f64::EPSILON..1.0);
    let u2: f64 = rng.gen();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// k-means on whitened points as scipy.cluster.vq.kmeans: `KMEANS_RUNS` runs from `n`
/// distinct random observations, Lloyd iterations until the mean distance improves by less
/// than 1e-5, the run with the least mean distance kept. `None` when there are fewer
/// distinct points than `n`.
fn kmeans(points: &[[f64; 2]], n: usize, rng: &mut ChaCha8Rng) -> Option<Vec<[f64; 2]>> {
    let mut best: Option<(f64, Vec<[f64; 2]>)> = None;
    let d2 = |a: &[f64; 2], b: &[f64; 2]| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2);
    for _ in 0..KMEANS_RUNS {
        let picks = rand::seq::index::sample(rng, points.len(), n);
        let mut codes: Vec<[f64; 2]> = picks.iter().map(|i| points[i]).collect();
        let mut last = f64::INFINITY;
        loop {
            let mut sums = vec![[0.0f64; 2]; n];
            let mut counts = vec![0usize; n];
            let mut distortion = 0.0;
            for p in points {
                let (k, dist) = codes
                    .iter()
                    .enumerate()
                    .map(|(k, c)| (k, d2(p, c)))
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                    .expect("n > 0");
                distortion += dist.sqrt();
                sums[k][0] += p[0];
                sums[k][1] += p[1];
                counts[k] += 1;
            }
            distortion /= points.len() as f64;
            // scipy drops codes that lost all their points.
            let kept: Vec<[f64; 2]> = (0..n)
                .filter(|&k| counts[k] > 0)
                .map(|k| [sums[k][0] / counts[k] as f64, sums[k][1] / counts[k] as f64])
                .collect();
            let converged = last - distortion <= 1e-5;
            codes = kept;
            last = distortion;
            if converged || codes.len() < n {
                break;
            }
        }
        if codes.len() == n && best.as_ref().is_none_or(|(d, _)| last < *d) {
            best = Some((last, codes));
        }
    }
    best.map(|(_, c)| c)
}

/// yolov5's kmean_anchors: `n` anchors for the box sizes `wh0` (pixels), sorted small to
/// large by area.
pub fn kmean_anchors(wh0: &[[f64; 2]], n: usize, anchor_t: f64, seed: u64) -> Vec<[f64; 2]> {
    let thr = 1.0 / anchor_t;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xA11C_0A11);
    // Boxes of 2 pixels and more in some side (smaller ones are label noise).
    let wh: Vec<[f64; 2]> = wh0.iter().copied().filter(|b| b[0] >= 2.0 || b[1] >= 2.0).collect();
    let whiten = std_dev(&wh);
    let scaled: Vec<[f64; 2]> = wh.iter().map(|b| [b[0] / whiten[0], b[1] / whiten[1]]).collect();
    let mut k = match (n <= wh.len()).then(|| kmeans(&scaled, n, &mut rng)).flatten() {
        Some(c) => c
            .iter()
            .map(|c| [c[0] * whiten[0], c[1] * whiten[1]])
            .collect::<Vec<_>>(),
        // kmean_anchors' fallback: random anchors over the image size.
        None => {
            let size = wh.iter().flatten().fold(1.0f64, |m, &v| m.max(v));
            let mut v: Vec<f64> = (0..2 * n).map(|_| rng.gen::<f64>() * size).collect();
            v.sort_by(f64::total_cmp);
            v.chunks(2).map(|p| [p[0], p[1]]).collect()
        }
    };
    let sort = |k: &mut Vec<[f64; 2]>| k.sort_by(|a, b| (a[0] * a[1]).total_cmp(&(b[0] * b[1])));
    sort(&mut k);
    // Genetic refinement: mutate with probability 0.9 by a normal factor (sigma 0.1 times a
    // uniform scale), keep what improves the fitness.
    let (mp, sigma) = (0.9, 0.1);
    let mut f = fitness(&wh, &k, thr);
    for _ in 0..GENERATIONS {
        let mut v = vec![[1.0f64; 2]; k.len()];
        while v.iter().flatten().all(|&x| x == 1.0) {
            let scale: f64 = rng.gen();
            for x in v.iter_mut().flatten() {
                let mutate = rng.gen::<f64>() < mp;
                let g = normal(&mut rng);
                *x = if mutate {
                    (scale * g * sigma + 1.0).clamp(0.3, 3.0)
                } else {
                    1.0
                };
            }
        }
        let kg: Vec<[f64; 2]> = k
            .iter()
            .zip(&v)
            .map(|(a, m)| [(a[0] * m[0]).max(2.0), (a[1] * m[1]).max(2.0)])
            .collect();
        let fg = fitness(&wh, &kg, thr);
        if fg > f {
            f = fg;
            k = kg;
        }
    }
    sort(&mut k);
    k
}

fn std_dev(wh: &[[f64; 2]]) -> [f64; 2] {
    let n = wh.len().max(1) as f64;
    let mut out = [1.0; 2];
    for (d, o) in out.iter_mut().enumerate() {
        let mean = wh.iter().map(|b| b[d]).sum::<f64>() / n;
        let var = wh.iter().map(|b| (b[d] - mean).powi(2)).sum::<f64>() / n;
        *o = if var > 0.0 { var.sqrt() } else { 1.0 };
    }
    out
}

/// Anchors per level (pixels, `w h w h ...` as a YAML writes them) as one list of (w, h).
pub fn flat_anchors(anchors: &[Vec<f64>]) -> Vec<[f64; 2]> {
    anchors.iter().flat_map(|l| l.chunks(2).map(|p| [p[0], p[1]])).collect()
}

/// check_anchors: the fit of `anchors` (pixels per level) to the training boxes, each image's
/// boxes scaled by a random 0.9-1.1 as the augmentation does; below [`BPR_THRESHOLD`], new
/// anchors by [`kmean_anchors`], kept if they recall more.
pub fn check_anchors(samples: &[Sample], anchors: &[Vec<f64>], imgsz: usize, anchor_t: f64, seed: u64) -> AnchorCheck {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xA11C_0A12);
    let mut wh = Vec::new();
    for s in samples {
        let jitter = rng.gen_range(0.9..1.1);
        wh.extend(
            label_sizes(std::slice::from_ref(s), imgsz)
                .into_iter()
                .map(|b| [b[0] * jitter, b[1] * jitter]),
        );
    }
    let flat = flat_anchors(anchors);
    let before = fit(&wh, &flat, anchor_t);
    if before.bpr > BPR_THRESHOLD || flat.is_empty() {
        return AnchorCheck {
            before,
            replaced: None,
            kept_poor: false,
        };
    }
    let new = kmean_anchors(&label_sizes(samples, imgsz), flat.len(), anchor_t, seed);
    let after = fit(&wh, &new, anchor_t);
    if after.bpr > before.bpr {
        // Smallest anchors to the finest level (check_anchor_order), as many per level as before.
        let na = flat.len() / anchors.len();
        let levels = new
            .chunks(na)
            .map(|c| c.iter().flat_map(|a| [round1(a[0]), round1(a[1])]).collect())
            .collect();
        AnchorCheck {
            before,
            replaced: Some((levels, after)),
            kept_poor: false,
        }
    } else {
        AnchorCheck {
            before,
            replaced: None,
            kept_poor: true,
        }
    }
}

/// yolov5 writes evolved anchors rounded to whole pixels in its logs but keeps the floats; a
/// tenth of a pixel keeps YAML-like values without changing the fit.
fn round1(v: f64) -> f64 {
    (v * 10.0).round() / 10.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::data::Object;
    use image::RgbImage;
    use std::path::PathBuf;

    const DEFAULT: [[f64; 6]; 3] = [
        [10., 13., 16., 30., 33., 23.],
        [30., 61., 62., 45., 59., 119.],
        [116., 90., 156., 198., 373., 326.],
    ];

    fn anchors() -> Vec<Vec<f64>> {
        DEFAULT.iter().map(|l| l.to_vec()).collect()
    }

    fn sample(boxes: &[[f32; 2]]) -> Sample {
        Sample {
            path: PathBuf::from("x.png"),
            image: RgbImage::new(640, 480),
            objects: boxes
                .iter()
                .map(|&[w, h]| Object {
                    class: 0,
                    bbox: [10.0, 10.0, 10.0 + w, 10.0 + h],
                })
                .collect(),
        }
    }

    #[test]
    fn the_fit_counts_boxes_within_four_times_an_anchor() {
        let a = [[10.0, 10.0], [100.0, 100.0]];
        // 10x10 fits the first exactly; 45x45 fits neither (4.5 and 2.2: the second); 500x5
        // fits none (50 and 0.05).
        let f = fit(&[[10.0, 10.0], [45.0, 45.0], [500.0, 5.0]], &a, 4.0);
        assert!((f.bpr - 2.0 / 3.0).abs() < 1e-12, "{f:?}");
        // Anchors above 1/4: 10x10 -> 1 (the 100 one is 0.1), 45x45 -> 1 (0.22 and 0.45).
        assert!((f.aat - 2.0 / 3.0).abs() < 1e-12, "{f:?}");
        assert_eq!(ratio(&[20.0, 5.0], &[10.0, 10.0]), 0.5);
    }

    #[test]
    fn boxes_the_default_anchors_miss_get_anchors_that_fit_them() {
        // Long thin boxes (shelf edges seen along an aisle, 16-24:1 wider than tall, 300-594
        // px at 640): the default anchors are at most 2:1.
        let boxes: Vec<[f32; 2]> = (0..300)
            .map(|i| {
                let w = 300.0 + (i % 50) as f32 * 6.0;
                [w, w / (16.0 + (i % 9) as f32)]
            })
            .collect();
        let samples: Vec<Sample> = boxes.chunks(10).map(sample).collect();
        let check = check_anchors(&samples, &anchors(), 640, 4.0, 0);
        assert!(check.before.bpr < 0.2, "{check:?}");
        let (levels, after) = check.replaced.clone().expect("new anchors");
        assert!(after.bpr > 0.99, "{check:?}");
        assert_eq!(levels.len(), 3);
        assert!(levels.iter().all(|l| l.len() == 6));
        let areas: Vec<f64> = levels.iter().flat_map(|l| l.chunks(2).map(|p| p[0] * p[1])).collect();
        assert!(areas.windows(2).all(|w| w[0] <= w[1]), "small to large: {areas:?}");
        // Seeded: the same anchors again.
        assert_eq!(check_anchors(&samples, &anchors(), 640, 4.0, 0), check);
    }

    #[test]
    fn boxes_the_default_anchors_fit_keep_them() {
        let boxes: Vec<[f32; 2]> = (0..200)
            .map(|i| {
                let s = 20.0 + (i % 40) as f32 * 8.0;
                [s, s * (0.6 + (i % 5) as f32 * 0.2)]
            })
            .collect();
        let samples: Vec<Sample> = boxes.chunks(10).map(sample).collect();
        let check = check_anchors(&samples, &anchors(), 640, 4.0, 0);
        assert!(check.before.bpr > BPR_THRESHOLD, "{check:?}");
        assert!(check.replaced.is_none() && !check.kept_poor);
    }

    #[test]
    fn sizes_follow_the_letterbox_scale_and_kmeans_falls_back_on_too_few_boxes() {
        let s = sample(&[[64.0, 32.0]]);
        assert_eq!(label_sizes(&[s], 320), vec![[32.0, 16.0]]);
        // Two boxes for nine anchors: random anchors, still nine, positive, sorted by area.
        let k = kmean_anchors(&[[30.0, 20.0], [60.0, 50.0]], 9, 4.0, 1);
        assert_eq!(k.len(), 9);
        assert!(k.iter().flatten().all(|&v| v > 0.0 && v.is_finite()), "{k:?}");
        assert!(k.windows(2).all(|w| w[0][0] * w[0][1] <= w[1][0] * w[1][1]), "{k:?}");
    }
}
