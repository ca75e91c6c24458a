//! SPPF's max-pooling and nearest up-sampling.

use crate::nn::tensor::Tensor;

/// Max-pooling with a `k x k` window, stride 1, padding `k / 2` (SPPF's), as a row pass then a
/// column pass: the maximum over a square is the maximum of the row maxima, exactly.
///
/// Each pass runs over a whole plane padded with -inf, as one long elementwise maximum of
/// shifted slices (vectorised), not window by window: SPPF pools GY's 10 x 8 maps, where
/// per-row and per-window loops cost ten times the comparisons.
pub fn maxpool_same(x: &Tensor, k: usize) -> Tensor {
    let r = k / 2;
    let (h, w) = (x.h, x.w);
    // Row pass: rows of w + 2r with r -inf on each side, back to back; the maximum of the k
    // values from flat index j is output (y, xx) for j = y (w + 2r) + xx.
    let wp = w + 2 * r;
    let mut padded = vec![f32::NEG_INFINITY; h * wp];
    let mut row_max = vec![0.0f32; h * wp - 2 * r];
    // Column pass: the row maxima with r rows of -inf above and below.
    let mut rows = vec![f32::NEG_INFINITY; (h + 2 * r) * w];
    let mut out = Tensor::zeros(x.c, h, w);
    for (src, dst) in x.data.chunks_exact(h * w).zip(out.data.chunks_exact_mut(h * w)) {
        for (p, s) in padded.chunks_exact_mut(wp).zip(src.chunks_exact(w)) {
            p[r..r + w].copy_from_slice(s);
        }
        max_of_shifts(&padded, 1, k, &mut row_max);
        for (y, m) in rows[r * w..(r + h) * w].chunks_exact_mut(w).enumerate() {
            m.copy_from_slice(&row_max[y * wp..y * wp + w]);
        }
        max_of_shifts(&rows, w, k, dst);
    }
    out
}

/// `dst[j] = max over t < k of src[j + t * step]`.
fn max_of_shifts(src: &[f32], step: usize, k: usize, dst: &mut [f32]) {
    dst.copy_from_slice(&src[..dst.len()]);
    for t in 1..k {
        let shifted = &src[t * step..t * step + dst.len()];
        // `if v > d` rather than f32::max: the same on these (NaN-free) values, and a plain
        // compare-and-select that vectorises.
        dst.iter_mut()
            .zip(shifted)
            .for_each(|(d, &v)| *d = if v > *d { v } else { *d });
    }
}

/// Nearest-neighbour up-sampling by an integer factor.
pub fn upsample_nearest(x: &Tensor, scale: usize) -> Tensor {
    let (h, w) = (x.h * scale, x.w * scale);
    let mut out = Tensor::zeros(x.c, h, w);
    for c in 0..x.c {
        let src = x.plane(c);
        for y in 0..h {
            let srow = &src[(y / scale) * x.w..][..x.w];
            let drow = &mut out.data[(c * h + y) * w..][..w];
            for (d, &v) in drow.chunks_exact_mut(scale).zip(srow) {
                d.fill(v);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pooling_and_upsampling() {
        let x = Tensor::from_vec(1, 3, 3, (0..9).map(|v| v as f32).collect());
        assert_eq!(maxpool_same(&x, 5).data, vec![8.0; 9]);
        assert_eq!(
            maxpool_same(&x, 3).data,
            vec![4.0, 5.0, 5.0, 7.0, 8.0, 8.0, 7.0, 8.0, 8.0]
        );
        let u = upsample_nearest(&Tensor::from_vec(1, 1, 2, vec![1.0, 2.0]), 2);
        assert_eq!(u.data, vec![1.0, 1.0, 2.0, 2.0, 1.0, 1.0, 2.0, 2.0]);
    }

    #[test]
    fn separable_pooling_equals_the_square_window() {
        let (h, w) = (9, 12);
        let x = Tensor::from_vec(2, h, w, (0..2 * h * w).map(|v| ((v * 37) % 101) as f32).collect());
        let pooled = maxpool_same(&x, 5);
        for c in 0..2 {
            for y in 0..h {
                for xx in 0..w {
                    let mut m = f32::NEG_INFINITY;
                    for yy in y.saturating_sub(2)..(y + 3).min(h) {
                        for xs in xx.saturating_sub(2)..(xx + 3).min(w) {
                            m = m.max(x.data[(c * h + yy) * w + xs]);
                        }
                    }
                    assert_eq!(pooled.data[(c * h + y) * w + xx], m);
                }
            }
        }
    }
}
