//! SPPF's max-pooling and nearest up-sampling.

use crate::nn::tensor::Tensor;

/// Max-pooling with a `k x k` window, stride 1, padding `k / 2` (SPPF's), as a row pass then a
/// column pass: the maximum over a square is the maximum of the row maxima, exactly.
pub fn maxpool_same(x: &Tensor, k: usize) -> Tensor {
    let r = k / 2;
    let (h, w) = (x.h, x.w);
    let mut rows = vec![0.0f32; h * w];
    let mut out = Tensor::zeros(x.c, h, w);
    for c in 0..x.c {
        let src = x.plane(c);
        for y in 0..h {
            let (srow, drow) = (&src[y * w..(y + 1) * w], &mut rows[y * w..(y + 1) * w]);
            for (xx, d) in drow.iter_mut().enumerate() {
                let window = &srow[xx.saturating_sub(r)..(xx + r + 1).min(w)];
                *d = window.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            }
        }
        let dst = &mut out.data[c * h * w..(c + 1) * h * w];
        for y in 0..h {
            let drow = &mut dst[y * w..(y + 1) * w];
            drow.copy_from_slice(&rows[y.saturating_sub(r) * w..][..w]);
            for yy in y.saturating_sub(r) + 1..(y + r + 1).min(h) {
                for (d, &v) in drow.iter_mut().zip(&rows[yy * w..(yy + 1) * w]) {
                    *d = d.max(v);
                }
            }
        }
    }
    out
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
