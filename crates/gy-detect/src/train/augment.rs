//! yolov5 v7.0's training augmentation with hyp.scratch-low: 4-image mosaic (p = 1.0) on a
//! 2s x 2s grey canvas, `random_perspective` (scale 0.5, translate 0.1, no rotation, shear or
//! perspective) back to s x s with `box_candidates` filtering, HSV gains (0.015, 0.7, 0.4) as
//! OpenCV's 8-bit HSV look-up tables, horizontal flip 0.5. Validation images are letterboxed.
//!
//! Every sample draws from its own generator seeded by (run seed, epoch, index), so a batch is
//! the same whatever the thread count and a resumed run sees the images the first would have.

use super::data::{Object, Sample};
use image::RgbImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hyp {
    pub hsv_h: f32,
    pub hsv_s: f32,
    pub hsv_v: f32,
    pub translate: f32,
    pub scale: f32,
    pub fliplr: f32,
    pub mosaic: f32,
}

impl Hyp {
    /// hyp.scratch-low.yaml.
    pub fn scratch_low() -> Hyp {
        Hyp {
            hsv_h: 0.015,
            hsv_s: 0.7,
            hsv_v: 0.4,
            translate: 0.1,
            scale: 0.5,
            fliplr: 0.5,
            mosaic: 1.0,
        }
    }
}

/// A training image (s x s RGB) and its objects in its pixels.
pub struct Augmented {
    pub image: RgbImage,
    pub objects: Vec<Object>,
}

pub fn sample_rng(seed: u64, epoch: usize, index: usize) -> ChaCha8Rng {
    let mut s = [0u8; 32];
    s[..8].copy_from_slice(&seed.to_le_bytes());
    s[8..16].copy_from_slice(&(epoch as u64).to_le_bytes());
    s[16..24].copy_from_slice(&(index as u64).to_le_bytes());
    ChaCha8Rng::from_seed(s)
}

const GREY: [u8; 3] = [114, 114, 114];

/// `load_mosaic` + `random_perspective` + HSV + flip for sample `index` of `samples`.
pub fn train_sample(samples: &[Sample], index: usize, s: usize, hyp: &Hyp, rng: &mut ChaCha8Rng) -> Augmented {
    let (canvas, objects) = if rng.gen::<f32>() < hyp.mosaic {
        mosaic(samples, index, s, rng)
    } else {
        // A single image letterboxed into the s x s canvas, then the same affine (border 0).
        let lb = letterbox_into(&samples[index], s);
        (lb.0, lb.1)
    };
    let border = if canvas.width() as usize == 2 * s {
        s as f32 / 2.0
    } else {
        0.0
    };
    let (mut image, objects) = random_affine(&canvas, &objects, s, border, hyp, rng);
    augment_hsv(&mut image, hyp, rng);
    let mut objects = objects;
    if rng.gen::<f32>() < hyp.fliplr {
        image::imageops::flip_horizontal_in_place(&mut image);
        let w = image.width() as f32;
        for o in &mut objects {
            let [x1, y1, x2, y2] = o.bbox;
            o.bbox = [w - x2, y1, w - x1, y2];
        }
    }
    Augmented { image, objects }
}

fn paste(dst: &mut RgbImage, src: &RgbImage, a: (i64, i64, i64, i64), b: (i64, i64)) {
    let (x1a, y1a, x2a, y2a) = a;
    for y in y1a..y2a {
        for x in x1a..x2a {
            let p = src.get_pixel((b.0 + x - x1a) as u32, (b.1 + y - y1a) as u32);
            dst.put_pixel(x as u32, y as u32, *p);
        }
    }
}

/// yolov5's `load_mosaic` (4 images around a random centre in [s/2, 3s/2]).
fn mosaic(samples: &[Sample], index: usize, s: usize, rng: &mut ChaCha8Rng) -> (RgbImage, Vec<Object>) {
    let s_i = s as i64;
    let yc = rng.gen_range(s as f64 / 2.0..1.5 * s as f64) as i64;
    let xc = rng.gen_range(s as f64 / 2.0..1.5 * s as f64) as i64;
    let mut indices = [index, 0, 0, 0];
    for k in indices.iter_mut().skip(1) {
        *k = rng.gen_range(0..samples.len());
    }
    // random.shuffle
    for i in (1..4).rev() {
        let j = rng.gen_range(0..=i);
        indices.swap(i, j);
    }
    let mut canvas = RgbImage::from_pixel(2 * s as u32, 2 * s as u32, image::Rgb(GREY));
    let mut objects = Vec::new();
    for (i, &k) in indices.iter().enumerate() {
        let img = &samples[k].image;
        let (w, h) = (img.width() as i64, img.height() as i64);
        let (a, b) = match i {
            0 => {
                let a = ((xc - w).max(0), (yc - h).max(0), xc, yc);
                (a, (w - (a.2 - a.0), h - (a.3 - a.1)))
            }
            1 => {
                let a = (xc, (yc - h).max(0), (xc + w).min(2 * s_i), yc);
                (a, (0, h - (a.3 - a.1)))
            }
            2 => {
                let a = ((xc - w).max(0), yc, xc, (2 * s_i).min(yc + h));
                (a, (w - (a.2 - a.0), 0))
            }
            _ => {
                let a = (xc, yc, (xc + w).min(2 * s_i), (2 * s_i).min(yc + h));
                (a, (0, 0))
            }
        };
        paste(&mut canvas, img, a, b);
        let (padw, padh) = ((a.0 - b.0) as f32, (a.1 - b.1) as f32);
        for o in &samples[k].objects {
            let clip = |v: f32| v.clamp(0.0, 2.0 * s as f32);
            objects.push(Object {
                class: o.class,
                bbox: [
                    clip(o.bbox[0] + padw),
                    clip(o.bbox[1] + padh),
                    clip(o.bbox[2] + padw),
                    clip(o.bbox[3] + padh),
                ],
            });
        }
    }
    (canvas, objects)
}

fn letterbox_into(sample: &Sample, s: usize) -> (RgbImage, Vec<Object>) {
    let mut canvas = RgbImage::from_pixel(s as u32, s as u32, image::Rgb(GREY));
    let img = &sample.image;
    let (dx, dy) = (
        (s as i64 - img.width() as i64) / 2,
        (s as i64 - img.height() as i64) / 2,
    );
    paste(
        &mut canvas,
        img,
        (dx, dy, dx + img.width() as i64, dy + img.height() as i64),
        (0, 0),
    );
    let objects = sample
        .objects
        .iter()
        .map(|o| Object {
            class: o.class,
            bbox: [
                o.bbox[0] + dx as f32,
                o.bbox[1] + dy as f32,
                o.bbox[2] + dx as f32,
                o.bbox[3] + dy as f32,
            ],
        })
        .collect();
    (canvas, objects)
}

/// Python's `random.uniform(lo, hi)` as `random_perspective` draws its scale and translation:
/// `hi == lo` (a hyp file's `scale: 0` or `translate: 0`, augmentation off) gives `lo`, where
/// `gen_range` would panic on the empty range. The generator still advances, so switching one
/// augmentation off leaves the others' draws where they were.
fn uniform(rng: &mut ChaCha8Rng, lo: f32, hi: f32) -> f32 {
    if hi > lo {
        rng.gen_range(lo..hi)
    } else {
        let _ = rng.gen::<f32>();
        lo
    }
}

/// `random_perspective` with degrees, shear and perspective 0: `M = T . R(scale) . C`, the
/// output `s x s`, bilinear with grey borders; boxes through the corners, clipped, then
/// `box_candidates(wh_thr 2, ar_thr 100, area_thr 0.1)`.
fn random_affine(
    img: &RgbImage,
    objects: &[Object],
    s: usize,
    border: f32,
    hyp: &Hyp,
    rng: &mut ChaCha8Rng,
) -> (RgbImage, Vec<Object>) {
    let out = (img.height() as f32 - 2.0 * border).round() as usize;
    debug_assert_eq!(out, s);
    let (cx, cy) = (-(img.width() as f32) / 2.0, -(img.height() as f32) / 2.0);
    let scale = uniform(rng, 1.0 - hyp.scale, 1.0 + hyp.scale);
    let tx = uniform(rng, 0.5 - hyp.translate, 0.5 + hyp.translate) * out as f32;
    let ty = uniform(rng, 0.5 - hyp.translate, 0.5 + hyp.translate) * out as f32;
    // Forward map: x' = scale * (x + cx) + tx.
    let fwd = |x: f32, y: f32| (scale * (x + cx) + tx, scale * (y + cy) + ty);
    let mut dst = RgbImage::from_pixel(out as u32, out as u32, image::Rgb(GREY));
    let (w, h) = (img.width() as i64, img.height() as i64);
    let src = img.as_raw();
    for (oy, row) in dst.chunks_mut(out * 3).enumerate() {
        let sy = (oy as f32 - ty) / scale - cy;
        let y0 = sy.floor();
        let fy = sy - y0;
        for ox in 0..out {
            let sx = (ox as f32 - tx) / scale - cx;
            let x0 = sx.floor();
            let fx = sx - x0;
            let (x0, y0) = (x0 as i64, y0 as i64);
            if x0 < -1 || y0 < -1 || x0 >= w || y0 >= h {
                continue;
            }
            let px = |x: i64, y: i64, c: usize| -> f32 {
                if x < 0 || y < 0 || x >= w || y >= h {
                    GREY[c] as f32
                } else {
                    src[((y * w + x) * 3) as usize + c] as f32
                }
            };
            for c in 0..3 {
                let v = (1.0 - fy) * ((1.0 - fx) * px(x0, y0, c) + fx * px(x0 + 1, y0, c))
                    + fy * ((1.0 - fx) * px(x0, y0 + 1, c) + fx * px(x0 + 1, y0 + 1, c));
                row[ox * 3 + c] = v.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    let lim = out as f32;
    let kept = objects
        .iter()
        .filter_map(|o| {
            let [x1, y1, x2, y2] = o.bbox;
            let (a, b) = (fwd(x1, y1), fwd(x2, y2));
            let n = [
                a.0.clamp(0.0, lim),
                a.1.clamp(0.0, lim),
                b.0.clamp(0.0, lim),
                b.1.clamp(0.0, lim),
            ];
            let (w1, h1) = ((x2 - x1) * scale, (y2 - y1) * scale);
            let (w2, h2) = (n[2] - n[0], n[3] - n[1]);
            let ar = (w2 / (h2 + 1e-16)).max(h2 / (w2 + 1e-16));
            (w2 > 2.0 && h2 > 2.0 && w2 * h2 / (w1 * h1 + 1e-16) > 0.1 && ar < 100.0).then_some(Object {
                class: o.class,
                bbox: n,
            })
        })
        .collect();
    (dst, kept)
}

/// OpenCV's 8-bit RGB -> HSV (H in 0..180).
fn rgb_to_hsv(r: u8, g: u8, b: u8) -> (u8, u8, u8) {
    let (r, g, b) = (r as f32, g as f32, b as f32);
    let v = r.max(g).max(b);
    let min = r.min(g).min(b);
    let d = v - min;
    let s = if v > 0.0 { d * 255.0 / v } else { 0.0 };
    let mut h = if d == 0.0 {
        0.0
    } else if v == r {
        60.0 * (g - b) / d
    } else if v == g {
        120.0 + 60.0 * (b - r) / d
    } else {
        240.0 + 60.0 * (r - g) / d
    };
    if h < 0.0 {
        h += 360.0;
    }
    ((h / 2.0).round() as u8 % 180, s.round() as u8, v as u8)
}

fn hsv_to_rgb(h: u8, s: u8, v: u8) -> [u8; 3] {
    let (h, s, v) = (h as f32 * 2.0, s as f32 / 255.0, v as f32);
    let c = v * s;
    let hp = (h / 60.0) % 6.0;
    let x = c * (1.0 - ((hp % 2.0) - 1.0).abs());
    let (r, g, b) = match hp as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [r + m, g + m, b + m].map(|u| u.round().clamp(0.0, 255.0) as u8)
}

/// `augment_hsv`: random gains per channel as look-up tables in HSV space.
fn augment_hsv(img: &mut RgbImage, hyp: &Hyp, rng: &mut ChaCha8Rng) {
    let r = [hyp.hsv_h, hyp.hsv_s, hyp.hsv_v].map(|g| rng.gen_range(-1.0f32..1.0) * g + 1.0);
    let lut = |k: usize, x: usize| -> u8 {
        let v = x as f32 * r[k];
        if k == 0 {
            (v as u32 % 180) as u8
        } else {
            v.clamp(0.0, 255.0) as u8
        }
    };
    let luts: [Vec<u8>; 3] = std::array::from_fn(|k| (0..256).map(|x| lut(k, x)).collect());
    for p in img.pixels_mut() {
        let (h, s, v) = rgb_to_hsv(p[0], p[1], p[2]);
        p.0 = hsv_to_rgb(luts[0][h as usize], luts[1][s as usize], luts[2][v as usize]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(w: u32, h: u32, colour: [u8; 3], objects: Vec<Object>) -> Sample {
        Sample {
            path: "x.png".into(),
            image: RgbImage::from_pixel(w, h, image::Rgb(colour)),
            objects,
        }
    }

    #[test]
    fn hsv_round_trips() {
        for (r, g, b) in [
            (10u8, 200u8, 30u8),
            (255, 0, 0),
            (0, 0, 0),
            (128, 128, 128),
            (20, 40, 250),
        ] {
            let (h, s, v) = rgb_to_hsv(r, g, b);
            let back = hsv_to_rgb(h, s, v);
            for (a, b) in back.iter().zip([r, g, b]) {
                assert!((*a as i32 - b as i32).abs() <= 3, "{r},{g},{b} -> {back:?}");
            }
        }
    }

    #[test]
    fn mosaic_keeps_boxes_on_their_objects_and_is_seeded() {
        // Objects are white squares on black images: after augmentation every kept box must
        // still cover bright pixels, and the same seed gives the same sample.
        let mut samples = Vec::new();
        for k in 0..4u32 {
            let mut s = sample(320, 240, [0, 0, 0], Vec::new());
            let (x1, y1) = (40 + 30 * k, 50 + 10 * k);
            for y in y1..y1 + 60 {
                for x in x1..x1 + 80 {
                    s.image.put_pixel(x, y, image::Rgb([255, 255, 255]));
                }
            }
            s.objects.push(Object {
                class: k as usize % 3,
                bbox: [x1 as f32, y1 as f32, (x1 + 80) as f32, (y1 + 60) as f32],
            });
            samples.push(s);
        }
        let hyp = Hyp {
            hsv_h: 0.0,
            hsv_s: 0.0,
            hsv_v: 0.0,
            ..Hyp::scratch_low()
        };
        let mut total = 0;
        for index in 0..20 {
            let a = train_sample(&samples, index % 4, 320, &hyp, &mut sample_rng(3, 1, index));
            let b = train_sample(&samples, index % 4, 320, &hyp, &mut sample_rng(3, 1, index));
            assert_eq!(a.image, b.image);
            assert_eq!(a.objects, b.objects);
            assert_eq!((a.image.width(), a.image.height()), (320, 320));
            for o in &a.objects {
                let (cx, cy) = (
                    ((o.bbox[0] + o.bbox[2]) / 2.0) as u32,
                    ((o.bbox[1] + o.bbox[3]) / 2.0) as u32,
                );
                assert!(
                    a.image.get_pixel(cx.min(319), cy.min(319))[0] > 200,
                    "box {o:?} is not on its object"
                );
                total += 1;
            }
        }
        assert!(total >= 20, "only {total} boxes survived");
    }

    #[test]
    fn augmentation_switched_off_in_the_hyp_file_leaves_the_image_as_letterboxed() {
        // scale 0 and translate 0 are valid hyp values (no affine jitter): they once panicked
        // on an empty sampling range. With everything off, a sample is its letterbox.
        let mut s = sample(320, 240, [0, 0, 0], Vec::new());
        for y in 60..120 {
            for x in 100..180 {
                s.image.put_pixel(x, y, image::Rgb([255, 255, 255]));
            }
        }
        s.objects.push(Object {
            class: 1,
            bbox: [100.0, 60.0, 180.0, 120.0],
        });
        let off = Hyp {
            hsv_h: 0.0,
            hsv_s: 0.0,
            hsv_v: 0.0,
            translate: 0.0,
            scale: 0.0,
            fliplr: 0.0,
            mosaic: 0.0,
        };
        let samples = [s];
        let a = train_sample(&samples, 0, 320, &off, &mut sample_rng(5, 0, 0));
        let (image, objects) = letterbox_into(&samples[0], 320);
        assert_eq!(a.objects.len(), 1);
        for (got, want) in a.objects[0].bbox.iter().zip(objects[0].bbox) {
            assert!(
                (got - want).abs() < 1e-3,
                "{:?} vs {:?}",
                a.objects[0].bbox,
                objects[0].bbox
            );
        }
        assert_eq!(a.image, image);
        assert_eq!(uniform(&mut sample_rng(1, 0, 0), 0.7, 0.7), 0.7);
    }
}
