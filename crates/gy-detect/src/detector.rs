//! Detection on images: letterbox (keep the aspect ratio, pad with grey 114 to a multiple of
//! 32), the network, YOLOv5 decoding, per-class non-maximum suppression, boxes back in the
//! original image's pixels. The [`Detector`] trait is all a user of detections needs.

use crate::nn::net::HeadMap;
use crate::nn::ops::sigmoid;
use crate::nn::{Network, Tensor};
use image::RgbImage;

/// One detected object, in the original image's pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// `[x1, y1, x2, y2]`.
    pub bbox: [f32; 4],
    pub class: usize,
    pub score: f32,
}

/// Anything that finds objects in an RGB image.
pub trait Detector {
    fn detect(&self, image: &RgbImage) -> Vec<Detection>;
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectOptions {
    /// Longest side of the network input (a multiple of 32).
    pub imgsz: usize,
    pub conf: f32,
    pub iou: f32,
    pub max_det: usize,
}

impl Default for DetectOptions {
    fn default() -> Self {
        DetectOptions {
            imgsz: 640,
            conf: 0.25,
            iou: 0.45,
            max_det: 300,
        }
    }
}

/// A YOLOv5-family network used as a [`Detector`].
pub struct YoloDetector {
    pub net: Network,
    pub options: DetectOptions,
}

/// The letterboxed network input and how to map boxes back.
pub struct Letterbox {
    pub input: Tensor,
    pub gain: f32,
    pub pad: (f32, f32),
}

/// yolov5's `letterbox(auto=True)`: resize to fit `size`, pad with 114 to the smallest multiple
/// of `stride` on each side, centred; RGB scaled to 0..1, CHW.
pub fn letterbox(image: &RgbImage, size: usize, stride: usize) -> Letterbox {
    let (w0, h0) = (image.width() as f32, image.height() as f32);
    let r = (size as f32 / h0).min(size as f32 / w0);
    let (nw, nh) = ((w0 * r).round() as usize, (h0 * r).round() as usize);
    let (dw, dh) = (
        ((size - nw.min(size)) % stride) as f32 / 2.0,
        ((size - nh.min(size)) % stride) as f32 / 2.0,
    );
    let (left, top) = ((dw - 0.1).round() as usize, (dh - 0.1).round() as usize);
    let (right, bottom) = ((dw + 0.1).round() as usize, (dh + 0.1).round() as usize);
    let (w, h) = (nw + left + right, nh + top + bottom);
    let mut t = Tensor::from_vec(3, h, w, vec![114.0 / 255.0; 3 * h * w]);
    // Bilinear at pixel centres (OpenCV's INTER_LINEAR). Each output column's two source
    // columns and weight are the same on every row: computed once (per-pixel `get_pixel` with
    // clamping was 5% of a detection on a 2-vCPU Skylake VM).
    let (sx, sy) = (w0 / nw as f32, h0 / nh as f32);
    let (iw, ih) = (image.width() as usize, image.height() as usize);
    let columns: Vec<(usize, usize, f32)> = (0..nw)
        .map(|x| {
            let fx = ((x as f32 + 0.5) * sx - 0.5).max(0.0);
            let (x0, tx) = (fx.floor() as usize, fx - fx.floor());
            (x0.min(iw - 1), (x0 + 1).min(iw - 1), tx)
        })
        .collect();
    let raw = image.as_raw();
    let plane = h * w;
    for y in 0..nh {
        let fy = ((y as f32 + 0.5) * sy - 0.5).max(0.0);
        let (y0, ty) = (fy.floor() as usize, fy - fy.floor());
        let (r0, r1) = (y0.min(ih - 1) * iw * 3, (y0 + 1).min(ih - 1) * iw * 3);
        let out = (y + top) * w + left;
        for (x, &(x0, x1, tx)) in columns.iter().enumerate() {
            for c in 0..3 {
                let px = |row: usize, col: usize| raw[row + col * 3 + c] as f32;
                let v = (px(r0, x0) * (1.0 - tx) + px(r0, x1) * tx) * (1.0 - ty)
                    + (px(r1, x0) * (1.0 - tx) + px(r1, x1) * tx) * ty;
                t.data[c * plane + out + x] = v / 255.0;
            }
        }
    }
    Letterbox {
        input: t,
        gain: r,
        pad: (left as f32, top as f32),
    }
}

/// Intersection over union of two `[x1, y1, x2, y2]` boxes (0 for empty ones).
pub fn iou(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    let iw = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let ih = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = iw * ih;
    let union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter;
    if union > 0.0 {
        inter / union
    } else {
        0.0
    }
}

/// yolov5's `non_max_suppression` (single label per box): score = obj x best class score,
/// boxes above `conf`, greedy suppression within each class above `iou`, best `max_det`.
pub fn non_max_suppression(mut candidates: Vec<Detection>, iou_thres: f32, max_det: usize) -> Vec<Detection> {
    candidates.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut keep: Vec<Detection> = Vec::new();
    for c in candidates {
        if keep
            .iter()
            .all(|k| k.class != c.class || iou(&k.bbox, &c.bbox) <= iou_thres)
        {
            keep.push(c);
            if keep.len() == max_det {
                break;
            }
        }
    }
    keep
}

/// yolov5's decoding of raw head maps for an input of height `input_h`: one row per anchor and
/// cell, `[cx, cy, w, h, obj, class scores...]` in input pixels, sigmoid applied, ordered P3
/// (anchor, y, x), then P4, then P5 — the layout of yolov5's `pred`.
pub fn decode(maps: &[HeadMap], anchors: &[Vec<f64>], input_h: usize) -> Vec<Vec<f32>> {
    let mut rows = Vec::new();
    for (level, m) in maps.iter().enumerate() {
        let stride = (input_h / m.h) as f32;
        for a in 0..m.na {
            let (aw, ah) = (anchors[level][2 * a] as f32, anchors[level][2 * a + 1] as f32);
            for y in 0..m.h {
                for x in 0..m.w {
                    let v = &m.data[((a * m.h + y) * m.w + x) * m.no..][..m.no];
                    let mut r: Vec<f32> = v.iter().map(|&t| sigmoid(t)).collect();
                    r[0] = (2.0 * r[0] - 0.5 + x as f32) * stride;
                    r[1] = (2.0 * r[1] - 0.5 + y as f32) * stride;
                    r[2] = (2.0 * r[2]).powi(2) * aw;
                    r[3] = (2.0 * r[3]).powi(2) * ah;
                    rows.push(r);
                }
            }
        }
    }
    rows
}

impl YoloDetector {
    /// Decoded candidates (network-input pixels) whose obj x best class score is above the
    /// confidence threshold.
    pub fn candidates(&self, input: &Tensor) -> Vec<Detection> {
        let maps = self.net.forward(input);
        decode(&maps, &self.net.arch.anchors, input.h)
            .into_iter()
            .filter(|r| r[4] > self.options.conf)
            .filter_map(|r| {
                let (class, cls) = r[5..]
                    .iter()
                    .enumerate()
                    .fold((0, f32::MIN), |b, (k, &s)| if s > b.1 { (k, s) } else { b });
                let score = r[4] * cls;
                (score > self.options.conf).then(|| Detection {
                    bbox: [
                        r[0] - r[2] / 2.0,
                        r[1] - r[3] / 2.0,
                        r[0] + r[2] / 2.0,
                        r[1] + r[3] / 2.0,
                    ],
                    class,
                    score,
                })
            })
            .collect()
    }
}

impl Detector for YoloDetector {
    fn detect(&self, image: &RgbImage) -> Vec<Detection> {
        let lb = letterbox(image, self.options.imgsz, 32);
        let dets = non_max_suppression(self.candidates(&lb.input), self.options.iou, self.options.max_det);
        let (w, h) = (image.width() as f32, image.height() as f32);
        dets.into_iter()
            .map(|d| {
                let b = d.bbox;
                let unpad = |v: f32, pad: f32, max: f32| ((v - pad) / lb.gain).clamp(0.0, max);
                Detection {
                    bbox: [
                        unpad(b[0], lb.pad.0, w),
                        unpad(b[1], lb.pad.1, h),
                        unpad(b[2], lb.pad.0, w),
                        unpad(b[3], lb.pad.1, h),
                    ],
                    ..d
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn letterbox_pads_to_a_multiple_of_32() {
        let img = RgbImage::from_pixel(810, 1080, image::Rgb([255, 0, 0]));
        let lb = letterbox(&img, 640, 32);
        assert_eq!((lb.input.w, lb.input.h), (480, 640));
        assert!((lb.gain - 640.0 / 1080.0).abs() < 1e-6);
        // Left pad is grey, the image is red.
        assert!((lb.input.data[0] - 114.0 / 255.0).abs() < 1e-6 || lb.pad.0 == 0.0);
        assert!((lb.input.data[(lb.pad.1 as usize) * 480 + lb.pad.0 as usize + 5] - 1.0).abs() < 1e-6);
    }

    /// The bilinear resize written per pixel, as it was first written (the definition the
    /// row-wise one must reproduce exactly).
    fn bilinear_per_pixel(image: &RgbImage, (nw, nh): (usize, usize), c: usize, x: usize, y: usize) -> f32 {
        let (w0, h0) = (image.width() as f32, image.height() as f32);
        let (sx, sy) = (w0 / nw as f32, h0 / nh as f32);
        let px = |x: i64, y: i64| {
            image
                .get_pixel(x.clamp(0, w0 as i64 - 1) as u32, y.clamp(0, h0 as i64 - 1) as u32)
                .0[c] as f32
        };
        let fy = ((y as f32 + 0.5) * sy - 0.5).max(0.0);
        let (y0, ty) = (fy.floor() as i64, fy - fy.floor());
        let fx = ((x as f32 + 0.5) * sx - 0.5).max(0.0);
        let (x0, tx) = (fx.floor() as i64, fx - fx.floor());
        let v = (px(x0, y0) * (1.0 - tx) + px(x0 + 1, y0) * tx) * (1.0 - ty)
            + (px(x0, y0 + 1) * (1.0 - tx) + px(x0 + 1, y0 + 1) * tx) * ty;
        v / 255.0
    }

    #[test]
    fn the_letterbox_resize_equals_bilinear_per_pixel() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        // Down- and up-scaling, odd sizes, a single row.
        for (iw, ih, size) in [(640, 480, 320), (97, 61, 320), (300, 1, 64), (33, 47, 32)] {
            let img = RgbImage::from_fn(iw, ih, |_, _| image::Rgb([rng.gen(), rng.gen(), rng.gen()]));
            let lb = letterbox(&img, size, 32);
            let (nw, nh) = (
                (iw as f32 * lb.gain).round() as usize,
                (ih as f32 * lb.gain).round() as usize,
            );
            let (left, top) = (lb.pad.0 as usize, lb.pad.1 as usize);
            for c in 0..3 {
                for y in 0..nh {
                    for x in 0..nw {
                        let got = lb.input.data[(c * lb.input.h + y + top) * lb.input.w + x + left];
                        assert_eq!(
                            got,
                            bilinear_per_pixel(&img, (nw, nh), c, x, y),
                            "{iw}x{ih} at ({x}, {y}, {c})"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn nms_keeps_the_best_per_class_overlap() {
        let d = |x: f32, c: usize, s: f32| Detection {
            bbox: [x, 0.0, x + 10.0, 10.0],
            class: c,
            score: s,
        };
        let kept = non_max_suppression(
            vec![d(0.0, 0, 0.5), d(1.0, 0, 0.9), d(1.0, 1, 0.8), d(30.0, 0, 0.3)],
            0.45,
            300,
        );
        assert_eq!(kept, vec![d(1.0, 0, 0.9), d(1.0, 1, 0.8), d(30.0, 0, 0.3)]);
        assert_eq!(
            non_max_suppression(vec![d(0.0, 0, 0.5), d(50.0, 0, 0.4)], 0.45, 1).len(),
            1
        );
    }
}
