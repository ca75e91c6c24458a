//! The scale pyramid: level k is the image scaled by 1/scale^k, each level resized from the one
//! above with bilinear interpolation at pixel centres (OpenCV's `INTER_LINEAR`), as ORB-SLAM does.

use crate::GrayImage;

/// Bits of the fixed-point interpolation weights (OpenCV uses 11 as well).
const W_BITS: u32 = 11;
const W_ONE: i32 = 1 << W_BITS;

/// Bilinear resize to `dst_w x dst_h`, sampling at `(d + 0.5) * src/dst - 0.5`, edges clamped.
/// Rows are blended vertically first (a vectorisable pass over whole rows), then each output
/// pixel interpolates two neighbours of the blended row.
pub fn resize_bilinear(src: &GrayImage, dst_w: usize, dst_h: usize) -> GrayImage {
    crate::simd_dispatch!(resize_bilinear_impl(src, dst_w, dst_h))
}

#[inline(always)]
fn resize_bilinear_impl(src: &GrayImage, dst_w: usize, dst_h: usize) -> GrayImage {
    let sx = src.width as f64 / dst_w as f64;
    let sy = src.height as f64 / dst_h as f64;
    // Left tap and weight of the right tap; the blended row gets one extra element (a copy of
    // its last) so that the right tap `x0 + 1` never needs a bounds clamp.
    let taps = |d: usize, scale: f64, n: usize| -> (usize, u32) {
        let f = ((d as f64 + 0.5) * scale - 0.5).max(0.0);
        let i = (f.floor() as usize).min(n - 1);
        let w = (((f - i as f64) * W_ONE as f64).round() as u32).min(W_ONE as u32);
        (i, w)
    };
    let xt: Vec<(u32, u32)> = (0..dst_w)
        .map(|d| {
            let (i, w) = taps(d, sx, src.width);
            (i as u32, w)
        })
        .collect();
    let mut out = GrayImage::new(dst_w, dst_h);
    let mut blended = vec![0u32; src.width + 1];
    let round = 1u32 << (2 * W_BITS - 1);
    for dy in 0..dst_h {
        let (y0, wy) = taps(dy, sy, src.height);
        let y1 = (y0 + 1).min(src.height - 1);
        let (ra, rb) = (src.row(y0), src.row(y1));
        let wa = W_ONE as u32 - wy;
        for ((o, &a), &b) in blended.iter_mut().zip(ra).zip(rb) {
            *o = a as u32 * wa + b as u32 * wy;
        }
        blended[src.width] = blended[src.width - 1];
        let dst = &mut out.data[dy * dst_w..(dy + 1) * dst_w];
        for (o, &(x0, wx)) in dst.iter_mut().zip(&xt) {
            let x0 = x0 as usize;
            let v = blended[x0] * (W_ONE as u32 - wx) + blended[x0 + 1] * wx + round;
            *o = (v >> (2 * W_BITS)) as u8;
        }
    }
    out
}

/// Sizes of the pyramid levels for an image of `w x h`: `round(w / scale^k)`.
pub fn level_sizes(w: usize, h: usize, inv_scales: &[f32]) -> Vec<(usize, usize)> {
    inv_scales
        .iter()
        .map(|&s| (((w as f32) * s).round() as usize, ((h as f32) * s).round() as usize))
        .collect()
}

pub fn build(image: &GrayImage, inv_scales: &[f32]) -> Vec<GrayImage> {
    let sizes = level_sizes(image.width, image.height, inv_scales);
    let mut levels: Vec<GrayImage> = Vec::with_capacity(sizes.len());
    for (k, &(w, h)) in sizes.iter().enumerate() {
        let level = if k == 0 {
            image.clone()
        } else {
            resize_bilinear(&levels[k - 1], w, h)
        };
        levels.push(level);
    }
    levels
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_images_stay_constant_and_gradients_stay_monotone() {
        let flat = GrayImage::from_raw(50, 40, vec![77; 2000]);
        let r = resize_bilinear(&flat, 42, 33);
        assert!(r.data.iter().all(|&v| v == 77));
        let ramp = GrayImage::from_raw(100, 1, (0..100).map(|x| (x * 2) as u8).collect());
        let r = resize_bilinear(&ramp, 83, 1);
        assert!(r.data.windows(2).all(|w| w[0] <= w[1]));
        // Centre-aligned sampling: the middle stays the middle.
        assert!((r.data[41] as i32 - 99).abs() <= 2, "{}", r.data[41]);
    }

    #[test]
    fn level_sizes_round_like_orbslam() {
        let inv: Vec<f32> = (0..8).map(|k| 1.0 / 1.2f32.powi(k)).collect();
        let s = level_sizes(640, 480, &inv);
        assert_eq!(s[0], (640, 480));
        assert_eq!(s[1], (533, 400));
        assert_eq!(s[7], (179, 134));
    }
}
