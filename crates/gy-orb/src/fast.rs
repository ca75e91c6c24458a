//! FAST-9 corners (Rosten & Drummond) with OpenCV's score and 3x3 non-maximum suppression.
//!
//! A pixel is a corner at threshold `t` when 9 contiguous pixels of the radius-3 circle are all
//! brighter than `p + t` or all darker than `p - t`. Its score is the largest threshold at which
//! it still is a corner (OpenCV's `cornerScore<16>`). The detector works row by row on bit masks
//! of brighter/darker circle pixels, a layout the compiler vectorises; scores are computed only
//! for the few pixels that pass.

use crate::GrayImage;

/// The 16 circle pixels `(dx, dy)` in OpenCV's order.
pub const CIRCLE: [(isize, isize); 16] = [
    (0, 3),
    (1, 3),
    (2, 2),
    (3, 1),
    (3, 0),
    (3, -1),
    (2, -2),
    (1, -3),
    (0, -3),
    (-1, -3),
    (-2, -2),
    (-3, -1),
    (-3, 0),
    (-3, 1),
    (-2, 2),
    (-1, 3),
];

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corner {
    pub x: u16,
    pub y: u16,
    pub score: u16,
}

/// Offsets of the circle pixels in a row-major image of width `w`.
fn circle_offsets(w: usize) -> [isize; 16] {
    std::array::from_fn(|k| CIRCLE[k].1 * w as isize + CIRCLE[k].0)
}

/// `p - q_k` for the 16 circle pixels around `base`.
#[inline(always)]
fn differences(data: &[u8], base: usize, offsets: &[isize; 16]) -> [i16; 16] {
    // One bounds check for the whole circle: it lies within 3 rows above and below.
    let v = data[base] as i16;
    std::array::from_fn(|k| v - data[(base as isize + offsets[k]) as usize] as i16)
}

/// The FAST-9 test from the circle differences `d = p - q`.
#[inline(always)]
fn is_corner_from_differences(d: &[i16; 16], threshold: u8) -> bool {
    let t = threshold as i16;
    let mut bright = 0u16;
    let mut dark = 0u16;
    for (k, &dk) in d.iter().enumerate() {
        bright |= ((dk < -t) as u16) << k;
        dark |= ((dk > t) as u16) << k;
    }
    (arc9(bright) | arc9(dark)) != 0
}

/// OpenCV's `cornerScore<16>`: the largest threshold for which the pixel is a corner.
#[cfg(test)]
fn corner_score(img: &GrayImage, x: usize, y: usize) -> u16 {
    score_from_differences(&differences(&img.data, y * img.width + x, &circle_offsets(img.width)))
}

#[inline(always)]
fn score_from_differences(d16: &[i16; 16]) -> u16 {
    let mut d = [0i16; 25];
    d[..16].copy_from_slice(d16);
    d[16..25].copy_from_slice(&d16[..9]);
    let mut a0: i16 = 0;
    let mut k = 0;
    while k < 16 {
        let mut a = d[k + 1].min(d[k + 2]).min(d[k + 3]);
        if a > a0 {
            a = a.min(d[k + 4]).min(d[k + 5]).min(d[k + 6]).min(d[k + 7]).min(d[k + 8]);
            a0 = a0.max(a.min(d[k])).max(a.min(d[k + 9]));
        }
        k += 2;
    }
    let mut b0 = -a0;
    let mut k = 0;
    while k < 16 {
        let mut b = d[k + 1].max(d[k + 2]).max(d[k + 3]).max(d[k + 4]).max(d[k + 5]);
        if b < b0 {
            b = b.max(d[k + 6]).max(d[k + 7]).max(d[k + 8]);
            b0 = b0.min(b.max(d[k])).min(b.max(d[k + 9]));
        }
        k += 2;
    }
    (-b0 - 1).max(0) as u16
}

/// Reusable buffers for [`detect`].
#[derive(Default)]
pub struct FastScratch {
    candidates: Vec<u8>,
    /// Three rolling rows of scores (0 = no corner, else score + 1) and their corner columns.
    scores: [Vec<u16>; 3],
    columns: [Vec<u32>; 3],
}

/// Non-zero when the circular 16-bit mask holds 9 contiguous set bits.
#[inline(always)]
fn arc9(m: u16) -> u32 {
    let m = m as u32 | ((m as u32) << 16);
    m & (m >> 1) & (m >> 2) & (m >> 3) & (m >> 4) & (m >> 5) & (m >> 6) & (m >> 7) & (m >> 8)
}

/// FAST-9 for a whole row: `out[i]` becomes non-zero where pixel `i` is a corner.
///
/// On x86-64 this runs 16 (SSE2) or 32 (AVX2, detected at run time) pixels per instruction, as
/// OpenCV's vector FAST: a cheap necessary test first (a 9-arc covers one pixel of each of the
/// 8 opposite pairs `(k, k+8)`, so every pair must hold a brighter pixel, or every pair a darker
/// one), then for blocks with survivors the longest run of brighter/darker pixels around the
/// circle, counted with saturating byte counters. The compiler does not vectorise this 16-way
/// gather of row slices on its own, hence the intrinsics.
fn corner_flags_row(row: &[u8], circle: &[&[u8]; 16], threshold: u8, out: &mut [u8]) {
    let n = out.len();
    assert!(row.len() >= n && circle.iter().all(|c| c.len() >= n));
    #[cfg(target_arch = "x86_64")]
    // SAFETY: every slice holds at least `n` bytes (asserted above) and the kernels read and
    // write whole vectors strictly below `n`; AVX2 is used only where detected.
    let done = unsafe {
        if std::arch::is_x86_feature_detected!("avx2") {
            simd::corner_flags_avx2(row, circle, threshold, out)
        } else {
            simd::corner_flags_sse2(row, circle, threshold, out)
        }
    };
    #[cfg(not(target_arch = "x86_64"))]
    let done = 0;
    for i in done..n {
        let p = row[i] as i16;
        let d: [i16; 16] = std::array::from_fn(|k| p - circle[k][i] as i16);
        out[i] = is_corner_from_differences(&d, threshold) as u8;
    }
}

#[cfg(target_arch = "x86_64")]
mod simd {
    use std::arch::x86_64::*;

    macro_rules! corner_kernel {
        ($name:ident, $feature:literal, $lanes:expr, $vec:ty, $loadu:ident, $storeu:ident, $set1:ident, $xor:ident,
         $and:ident, $or:ident, $adds:ident, $subs_u:ident, $sub:ident, $cmpgt:ident, $max:ident, $movemask:ident, $zero:ident) => {
            /// Returns how many pixels were done: all of them when the row holds at least one
            /// vector (the last vector overlaps the one before and rewrites equal values).
            #[target_feature(enable = $feature)]
            pub unsafe fn $name(row: &[u8], circle: &[&[u8]; 16], threshold: u8, out: &mut [u8]) -> usize {
                let len = out.len();
                if len < $lanes {
                    return 0;
                }
                let t = $set1(threshold as i8);
                let flip = $set1(-128);
                let eight = $set1(8);
                let mut i = 0;
                loop {
                    if i + $lanes > len {
                        if i == len {
                            break;
                        }
                        i = len - $lanes;
                    }
                    let p = $loadu(row.as_ptr().add(i) as *const $vec);
                    let hi = $xor($adds(p, t), flip);
                    let lo = $xor($subs_u(p, t), flip);
                    let q: [$vec; 16] =
                        std::array::from_fn(|k| $xor($loadu(circle[k].as_ptr().add(i) as *const $vec), flip));
                    // Necessary test: every opposite pair has a brighter (or a darker) pixel.
                    let mut all_b = $set1(-1);
                    let mut all_d = $set1(-1);
                    for k in 0..8 {
                        all_b = $and(all_b, $or($cmpgt(q[k], hi), $cmpgt(q[k + 8], hi)));
                        all_d = $and(all_d, $or($cmpgt(lo, q[k]), $cmpgt(lo, q[k + 8])));
                    }
                    let mut flags = $zero();
                    if $movemask($or(all_b, all_d)) != 0 {
                        // Longest run around the circle (25 steps cover every wrap of a 9-arc);
                        // the comparisons are redone rather than kept: 48 live vectors spill.
                        let (mut cb, mut cd, mut mb, mut md) = ($zero(), $zero(), $zero(), $zero());
                        for k in 0..25 {
                            let b = $cmpgt(q[k % 16], hi);
                            let d = $cmpgt(lo, q[k % 16]);
                            cb = $and($sub(cb, b), b);
                            cd = $and($sub(cd, d), d);
                            mb = $max(mb, cb);
                            md = $max(md, cd);
                        }
                        flags = $or($cmpgt(mb, eight), $cmpgt(md, eight));
                    }
                    $storeu(out.as_mut_ptr().add(i) as *mut $vec, flags);
                    i += $lanes;
                }
                len
            }
        };
    }

    corner_kernel!(
        corner_flags_sse2,
        "sse2",
        16,
        __m128i,
        _mm_loadu_si128,
        _mm_storeu_si128,
        _mm_set1_epi8,
        _mm_xor_si128,
        _mm_and_si128,
        _mm_or_si128,
        _mm_adds_epu8,
        _mm_subs_epu8,
        _mm_sub_epi8,
        _mm_cmpgt_epi8,
        _mm_max_epu8,
        _mm_movemask_epi8,
        _mm_setzero_si128
    );
    corner_kernel!(
        corner_flags_avx2,
        "avx2",
        32,
        __m256i,
        _mm256_loadu_si256,
        _mm256_storeu_si256,
        _mm256_set1_epi8,
        _mm256_xor_si256,
        _mm256_and_si256,
        _mm256_or_si256,
        _mm256_adds_epu8,
        _mm256_subs_epu8,
        _mm256_sub_epi8,
        _mm256_cmpgt_epi8,
        _mm256_max_epu8,
        _mm256_movemask_epi8,
        _mm256_setzero_si256
    );
}

/// Detect corners with 3x3 non-maximum suppression inside `[x0, x1) x [y0, y1)`, which must keep
/// 3 pixels from the image border. Neighbours outside the rectangle do not suppress (as OpenCV
/// run on a sub-image). Corners are appended in row-major order.
///
/// Each row first gets a cheap necessary test on all pixels at once (vectorised): a 9-arc of the
/// 16-pixel circle always covers two neighbouring compass pixels (0-4, 4-8, 8-12 or 12-0), so a
/// corner needs such a pair both brighter or both darker. Only the survivors get the full test.
#[allow(clippy::too_many_arguments)]
pub fn detect(
    img: &GrayImage,
    x0: usize,
    y0: usize,
    x1: usize,
    y1: usize,
    threshold: u8,
    scratch: &mut FastScratch,
    out: &mut Vec<Corner>,
) {
    debug_assert!(x0 >= 3 && y0 >= 3 && x1 + 3 <= img.width && y1 + 3 <= img.height);
    if x1 <= x0 || y1 <= y0 {
        return;
    }
    let n = x1 - x0;
    let s = scratch;
    s.candidates.resize(n, 0);
    for k in 0..3 {
        s.scores[k].clear();
        s.scores[k].resize(n, 0);
        s.columns[k].clear();
    }
    let w = img.width;
    let offsets = circle_offsets(w);
    for y in y0..=y1 {
        if y < y1 {
            let slot = (y - y0) % 3;
            let row = &img.data[y * w + x0..y * w + x1];
            let circle: [&[u8]; 16] = std::array::from_fn(|k| {
                let (dx, dy) = CIRCLE[k];
                let start = ((y as isize + dy) * w as isize + x0 as isize + dx) as usize;
                &img.data[start..start + n]
            });
            corner_flags_row(row, &circle, threshold, &mut s.candidates[..n]);
            // Recycle the row of three rows ago: only its corner columns are non-zero.
            let cur = &mut s.scores[slot];
            let cols = &mut s.columns[slot];
            for &c in cols.iter() {
                cur[c as usize] = 0;
            }
            cols.clear();
            // Few pixels are corners: find the flags 8 bytes at a time.
            let cand = &s.candidates[..n];
            let row_base = y * w + x0;
            let mut visit = |i: usize| {
                cur[i] = score_from_differences(&differences(&img.data, row_base + i, &offsets)) + 1;
                cols.push(i as u32);
            };
            let full = n / 8 * 8;
            for c in (0..full).step_by(8) {
                let mut bits = u64::from_le_bytes(cand[c..c + 8].try_into().unwrap());
                while bits != 0 {
                    let byte = bits.trailing_zeros() as usize / 8;
                    visit(c + byte);
                    bits &= !(0xFFu64 << (byte * 8));
                }
            }
            for (i, &f) in cand.iter().enumerate().skip(full) {
                if f != 0 {
                    visit(i);
                }
            }
        }
        // Suppress on the previous row, whose neighbours above and below are now known.
        if y > y0 {
            let yc = y - 1;
            let slot = (yc - y0) % 3;
            let cur = &s.scores[slot];
            let above = (yc > y0).then(|| &s.scores[(yc - 1 - y0) % 3]);
            let below = (yc + 1 < y1).then(|| &s.scores[(yc + 1 - y0) % 3]);
            for &i in &s.columns[slot] {
                let i = i as usize;
                let sc = cur[i];
                let (l, r) = (i.saturating_sub(1), (i + 1).min(n - 1));
                let beats = |row: &[u16]| (l == i || sc > row[l]) && (r == i || sc > row[r]);
                let keep = beats(cur)
                    && above.is_none_or(|a| sc > a[i] && beats(a))
                    && below.is_none_or(|b| sc > b[i] && beats(b));
                if keep {
                    out.push(Corner {
                        x: (x0 + i) as u16,
                        y: yc as u16,
                        score: sc - 1,
                    });
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gray::noise_image;

    /// Literal FAST-9 definition, for checking the fast path.
    fn is_corner_slow(img: &GrayImage, x: usize, y: usize, t: i32) -> bool {
        let p = img.get(x, y) as i32;
        let vals: Vec<i32> = CIRCLE
            .iter()
            .map(|&(dx, dy)| img.get((x as isize + dx) as usize, (y as isize + dy) as usize) as i32)
            .collect();
        (0..16).any(|s| (0..9).all(|k| vals[(s + k) % 16] > p + t))
            || (0..16).any(|s| (0..9).all(|k| vals[(s + k) % 16] < p - t))
    }

    #[test]
    fn detection_and_score_match_the_definition() {
        let img = noise_image(64, 48, 9);
        let mut scratch = FastScratch::default();
        for t in [7u8, 20, 40] {
            // Score semantics: corner at t  <=>  score >= t.
            for y in 3..45 {
                for x in 3..61 {
                    let c = is_corner_slow(&img, x, y, t as i32);
                    let s = corner_score(&img, x, y);
                    assert_eq!(c, s >= t as u16, "({x},{y}) t={t} score={s}");
                }
            }
            let mut out = Vec::new();
            detect(&img, 3, 3, 61, 45, t, &mut scratch, &mut out);
            assert!(!out.is_empty());
            for c in &out {
                assert!(is_corner_slow(&img, c.x as usize, c.y as usize, t as i32));
                assert_eq!(c.score, corner_score(&img, c.x as usize, c.y as usize));
                // No corner next to it scores as high.
                for &(dx, dy) in &[
                    (-1isize, -1isize),
                    (0, -1),
                    (1, -1),
                    (-1, 0),
                    (1, 0),
                    (-1, 1),
                    (0, 1),
                    (1, 1),
                ] {
                    let (nx, ny) = ((c.x as isize + dx) as usize, (c.y as isize + dy) as usize);
                    if (3..61).contains(&nx) && (3..45).contains(&ny) && is_corner_slow(&img, nx, ny, t as i32) {
                        assert!(corner_score(&img, nx, ny) < c.score);
                    }
                }
            }
        }
    }

    #[test]
    fn an_isolated_bright_pixel_is_the_only_corner() {
        let mut img = GrayImage::new(40, 40);
        img.data[20 * 40 + 17] = 200;
        let mut out = Vec::new();
        detect(&img, 3, 3, 37, 37, 20, &mut FastScratch::default(), &mut out);
        assert_eq!(
            out,
            vec![Corner {
                x: 17,
                y: 20,
                score: 199
            }]
        );
        // OpenCV suppresses equal neighbours too: a perfect square gives no corner at all
        // (cv2.FastFeatureDetector_create(20, True) on the same image finds none).
        let mut sq = GrayImage::new(40, 40);
        for y in 15..25 {
            sq.data[y * 40 + 15..y * 40 + 25].fill(200);
        }
        out.clear();
        detect(&sq, 3, 3, 37, 37, 20, &mut FastScratch::default(), &mut out);
        assert!(out.is_empty(), "{out:?}");
    }
}
