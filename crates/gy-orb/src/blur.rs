//! Gaussian smoothing before description: 7x7, sigma 2, border reflected (OpenCV's
//! `GaussianBlur(..., Size(7,7), 2, 2, BORDER_REFLECT_101)` as ORB-SLAM calls it), separable in
//! 8-bit fixed point per pass.

use crate::GrayImage;

/// The 7 taps of a sigma-2 Gaussian, scaled to sum to 256.
fn kernel() -> [u32; 7] {
    let w: Vec<f64> = (-3i32..=3).map(|i| (-(i * i) as f64 / 8.0).exp()).collect();
    let sum: f64 = w.iter().sum();
    let mut k = [0u32; 7];
    for (o, v) in k.iter_mut().zip(&w) {
        *o = (v / sum * 256.0).round() as u32;
    }
    // Make the taps sum to exactly 256 (adjust the centre), so flat images stay flat.
    let total: u32 = k.iter().sum();
    k[3] = k[3] + 256 - total;
    k
}

#[inline]
fn reflect101(i: isize, n: usize) -> usize {
    let n = n as isize;
    let mut i = i;
    if i < 0 {
        i = -i;
    }
    if i >= n {
        i = 2 * n - 2 - i;
    }
    i.clamp(0, n - 1) as usize
}

pub fn gaussian_7x7(src: &GrayImage) -> GrayImage {
    crate::simd_dispatch!(gaussian_7x7_impl(src))
}

#[inline(always)]
fn gaussian_7x7_impl(src: &GrayImage) -> GrayImage {
    let (w, h) = (src.width, src.height);
    let k = kernel().map(|v| v as u16);
    // Horizontal pass rounded back to 8 bits, so that both passes run in 16-bit lanes. Keeping
    // 16 bits between the passes (as OpenCV does) measured the same repeatability and matching
    // score on the homography benchmark at twice the cost of the vertical pass. Each output is
    // the 7-tap sum of its own inputs (one store per pixel), which vectorises cleanly.
    let mut tmp = crate::buffers::take(w * h);
    let mut padded = vec![0u8; w + 6];
    for y in 0..h {
        let row = src.row(y);
        padded[3..3 + w].copy_from_slice(row);
        for i in 0..3 {
            padded[i] = row[reflect101(i as isize - 3, w)];
            padded[w + 3 + i] = row[reflect101((w + i) as isize, w)];
        }
        let taps: [&[u8]; 7] = std::array::from_fn(|t| &padded[t..t + w]);
        seven_taps(&taps, &k, &mut tmp[y * w..(y + 1) * w]);
    }
    let mut dst = GrayImage::pooled(w, h);
    for y in 0..h {
        let taps: [&[u8]; 7] = std::array::from_fn(|t| {
            let yy = reflect101(y as isize + t as isize - 3, h);
            &tmp[yy * w..(yy + 1) * w]
        });
        seven_taps(&taps, &k, &mut dst.data[y * w..(y + 1) * w]);
    }
    crate::buffers::give(tmp);
    dst
}

/// `out[x] = round(sum_t k[t] * taps[t][x] / 256)`, in blocks of 32 for the vector units.
#[inline(always)]
fn seven_taps(taps: &[&[u8]; 7], k: &[u16; 7], out: &mut [u8]) {
    const B: usize = 32;
    let n = out.len();
    let t: [&[u8]; 7] = std::array::from_fn(|i| &taps[i][..n]);
    let full = n / B * B;
    for c in (0..full).step_by(B) {
        let blocks: [&[u8; B]; 7] = std::array::from_fn(|i| t[i][c..c + B].try_into().unwrap());
        let o: &mut [u8; B] = (&mut out[c..c + B]).try_into().unwrap();
        for x in 0..B {
            let mut acc = 128u16;
            for i in 0..7 {
                acc += blocks[i][x] as u16 * k[i];
            }
            o[x] = (acc >> 8) as u8;
        }
    }
    for x in full..n {
        let mut acc = 128u16;
        for i in 0..7 {
            acc += t[i][x] as u16 * k[i];
        }
        out[x] = (acc >> 8) as u8;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernel_is_a_normalised_sigma_2_gaussian() {
        let k = kernel();
        assert_eq!(k.iter().sum::<u32>(), 256);
        assert_eq!(k, [18, 34, 49, 54, 49, 34, 18]);
    }

    #[test]
    fn vector_blur_equals_the_plain_formula() {
        let (w, h) = (77, 41);
        let src = crate::gray::noise_image(w, h, 5);
        let k = kernel();
        let pass = |get: &dyn Fn(isize) -> u8| -> u8 {
            let acc: u32 = (0..7).map(|t| k[t] * get(t as isize - 3) as u32).sum::<u32>() + 128;
            (acc >> 8) as u8
        };
        let mut tmp = vec![0u8; w * h];
        for y in 0..h {
            for x in 0..w {
                tmp[y * w + x] = pass(&|d| src.get(reflect101(x as isize + d, w), y));
            }
        }
        let out = gaussian_7x7(&src);
        for y in 0..h {
            for x in 0..w {
                let want = pass(&|d| tmp[reflect101(y as isize + d, h) * w + x]);
                assert_eq!(out.get(x, y), want, "({x}, {y})");
            }
        }
    }

    #[test]
    fn flat_stays_flat_and_an_impulse_spreads_symmetrically() {
        let flat = GrayImage::from_raw(9, 9, vec![100; 81]);
        assert!(gaussian_7x7(&flat).data.iter().all(|&v| v == 100));
        let mut imp = GrayImage::new(15, 15);
        imp.data[7 * 15 + 7] = 255;
        let b = gaussian_7x7(&imp);
        assert_eq!(b.get(7, 4), b.get(7, 10));
        assert_eq!(b.get(4, 7), b.get(10, 7));
        assert!(b.get(7, 7) > b.get(8, 7) && b.get(8, 7) > b.get(9, 7));
    }
}
