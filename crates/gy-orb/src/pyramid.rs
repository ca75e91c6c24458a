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
    let (x0s, wxs): (Vec<u32>, Vec<u32>) = (0..dst_w)
        .map(|d| {
            let (i, w) = taps(d, sx, src.width);
            (i as u32, w)
        })
        .unzip();
    let mut out = GrayImage::pooled(dst_w, dst_h);
    let mut blended = vec![0u32; src.width + 1];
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
        horizontal(&blended, &x0s, &wxs, dst);
    }
    out
}

/// `dst[i] = blend of blended[x0s[i]] and blended[x0s[i] + 1]`, rounded to 8 bits.
#[inline(always)]
fn horizontal(blended: &[u32], x0s: &[u32], wxs: &[u32], dst: &mut [u8]) {
    let n = dst.len();
    // The taps increase with x, so the last one bounds them all.
    assert!(x0s.len() >= n && wxs.len() >= n && (n == 0 || (x0s[n - 1] as usize) + 1 < blended.len()));
    debug_assert!(x0s[..n].windows(2).all(|w| w[0] <= w[1]));
    #[allow(unused_mut)]
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 is present; the function loads only 16-element windows it has checked
        // to lie inside `blended` and stores below `n` (asserted above).
        done = unsafe { horizontal_avx2(blended, x0s, wxs, dst) };
    }
    let round = 1u32 << (2 * W_BITS - 1);
    for i in done..n {
        let x0 = x0s[i] as usize;
        let v = blended[x0] * (W_ONE as u32 - wxs[i]) + blended[x0 + 1] * wxs[i] + round;
        dst[i] = (v >> (2 * W_BITS)) as u8;
    }
}

/// The horizontal taps with AVX2, 8 pixels at a time: the scalar loop spends most of the
/// pyramid's time on these two dependent loads per pixel. A block's taps lie within 16
/// consecutive elements when it shrinks (pyramid levels: 8 outputs span ~10 inputs), so two
/// plain loads and in-register permutes fetch them. Not gathers: on CPUs with the Gather Data
/// Sampling microcode fix (Skylake to Ice Lake) a gather costs ~30 cycles, and with them this
/// function took a quarter of ORB extraction there (gyslam 1.4x slower than OpenCV's ORB,
/// docs/BENCHMARKS.md). Blocks whose taps spread wider (up-scaling) or run past the row's
/// end are left to the scalar loop.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn horizontal_avx2(blended: &[u32], x0s: &[u32], wxs: &[u32], dst: &mut [u8]) -> usize {
    use std::arch::x86_64::*;
    let n = dst.len() / 8 * 8;
    let one = _mm256_set1_epi32(W_ONE);
    let round = _mm256_set1_epi32(1 << (2 * W_BITS - 1));
    let seven = _mm256_set1_epi32(7);
    let step = _mm256_set1_epi32(1);
    let ptr = blended.as_ptr() as *const i32;
    // The element `rel` (0..16) of the 16 loaded from `lo`, `hi`: vpermd reads the index's low
    // three bits, so `rel` and `rel - 8` pick the same lane of the two halves.
    let pick = |lo: __m256i, hi: __m256i, rel: __m256i| {
        let from_lo = _mm256_permutevar8x32_epi32(lo, rel);
        let from_hi = _mm256_permutevar8x32_epi32(hi, rel);
        _mm256_blendv_epi8(from_lo, from_hi, _mm256_cmpgt_epi32(rel, seven))
    };
    let mut i = 0;
    while i < n {
        let base = x0s[i] as usize;
        // The right tap of the last lane is `x0s[i + 7] + 1`: it must be among the 16 loaded,
        // and the 16 must lie inside `blended`.
        if x0s[i + 7] as usize + 1 - base >= 16 || base + 16 > blended.len() {
            break;
        }
        let lo = _mm256_loadu_si256(ptr.add(base) as *const __m256i);
        let hi = _mm256_loadu_si256(ptr.add(base + 8) as *const __m256i);
        let idx = _mm256_loadu_si256(x0s.as_ptr().add(i) as *const __m256i);
        let rel = _mm256_sub_epi32(idx, _mm256_set1_epi32(base as i32));
        let w = _mm256_loadu_si256(wxs.as_ptr().add(i) as *const __m256i);
        let a = pick(lo, hi, rel);
        let b = pick(lo, hi, _mm256_add_epi32(rel, step));
        let v = _mm256_add_epi32(
            _mm256_add_epi32(
                _mm256_mullo_epi32(a, _mm256_sub_epi32(one, w)),
                _mm256_mullo_epi32(b, w),
            ),
            round,
        );
        let v = _mm256_srli_epi32::<{ 2 * W_BITS as i32 }>(v);
        // 8 x u32 (each <= 255) to 8 bytes: pack to u16, then to u8, per 128-bit lane.
        let p16 = _mm256_packus_epi32(v, v);
        let p8 = _mm256_packus_epi16(p16, p16);
        let lo = _mm256_extract_epi32::<0>(p8) as u32;
        let hi = _mm256_extract_epi32::<4>(p8) as u32;
        std::ptr::write_unaligned(dst.as_mut_ptr().add(i) as *mut u32, lo);
        std::ptr::write_unaligned(dst.as_mut_ptr().add(i + 4) as *mut u32, hi);
        i += 8;
    }
    i
}

/// Sizes of the pyramid levels for an image of `w x h`: `round(w / scale^k)`.
pub fn level_sizes(w: usize, h: usize, inv_scales: &[f32]) -> Vec<(usize, usize)> {
    inv_scales
        .iter()
        .map(|&s| (((w as f32) * s).round() as usize, ((h as f32) * s).round() as usize))
        .collect()
}

/// Levels 1.. of the pyramid (level 0 is the image itself), in pooled buffers: give them back
/// with [`GrayImage::recycle`].
pub fn build(image: &GrayImage, inv_scales: &[f32]) -> Vec<GrayImage> {
    let sizes = level_sizes(image.width, image.height, inv_scales);
    let mut levels: Vec<GrayImage> = Vec::with_capacity(sizes.len().saturating_sub(1));
    for &(w, h) in sizes.iter().skip(1) {
        let level = resize_bilinear(levels.last().unwrap_or(image), w, h);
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

    /// The same sampling written plainly per pixel, to check the vector paths bit for bit.
    fn reference(src: &GrayImage, dw: usize, dh: usize) -> GrayImage {
        let taps = |d: usize, scale: f64, n: usize| {
            let f = ((d as f64 + 0.5) * scale - 0.5).max(0.0);
            let i = (f.floor() as usize).min(n - 1);
            let w = (((f - i as f64) * 2048.0).round() as u64).min(2048);
            (i, (i + 1).min(n - 1), w)
        };
        let mut out = GrayImage::new(dw, dh);
        for y in 0..dh {
            let (y0, y1, wy) = taps(y, src.height as f64 / dh as f64, src.height);
            for x in 0..dw {
                let (x0, x1, wx) = taps(x, src.width as f64 / dw as f64, src.width);
                let g = |xx, yy| src.get(xx, yy) as u64;
                let v = (g(x0, y0) * (2048 - wy) + g(x0, y1) * wy) * (2048 - wx)
                    + (g(x1, y0) * (2048 - wy) + g(x1, y1) * wy) * wx;
                out.data[y * dw + x] = ((v + (1 << 21)) >> 22) as u8;
            }
        }
        out
    }

    #[test]
    fn vector_resize_equals_the_plain_formula() {
        for &(w, h, dw, dh) in &[(640, 480, 533, 400), (101, 37, 84, 31), (40, 40, 33, 33), (9, 7, 8, 6)] {
            let src = crate::gray::noise_image(w, h, 77 + w as u64);
            assert_eq!(
                resize_bilinear(&src, dw, dh),
                reference(&src, dw, dh),
                "{w}x{h} -> {dw}x{dh}"
            );
        }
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
