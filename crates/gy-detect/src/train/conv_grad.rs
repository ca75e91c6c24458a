//! Convolution forward and backward on batches (NCHW) for training: dense and grouped ones as
//! im2col + GEMM (`matrixmultiply`, whose strides give the transposed products for free),
//! depthwise ones directly (an im2col of a depthwise filter is mostly copying). Images of a
//! batch run in parallel; weight gradients are summed over images in a fixed order, so a
//! training step is the same on any thread count.

use super::graph::Batch;
use crate::nn::ops::{fast_path, Act, Conv, ConvShape, Kernel};
use crate::nn::Tensor;
use rayon::prelude::*;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvGeom {
    pub c1: usize,
    pub c2: usize,
    pub k: usize,
    pub s: usize,
    pub p: usize,
    pub g: usize,
    pub h: usize,
    pub w: usize,
}

impl ConvGeom {
    /// The convolution without the input size, as the inference engine describes it.
    pub fn shape(&self) -> ConvShape {
        ConvShape {
            c1: self.c1,
            c2: self.c2,
            k: self.k,
            s: self.s,
            p: self.p,
            g: self.g,
        }
    }

    #[inline(always)]
    pub fn ho(&self) -> usize {
        (self.h + 2 * self.p - self.k) / self.s + 1
    }
    #[inline(always)]
    pub fn wo(&self) -> usize {
        (self.w + 2 * self.p - self.k) / self.s + 1
    }
    fn depthwise(&self) -> bool {
        self.g > 1 && self.g == self.c1 && self.g == self.c2
    }
    fn pointwise(&self) -> bool {
        self.k == 1 && self.s == 1 && self.p == 0
    }
    /// Rows of a group's im2col matrix.
    fn kdim(&self) -> usize {
        self.c1 / self.g * self.k * self.k
    }
}

/// `c (m x n, row-major) = beta * c + a . b` with `a`, `b` given by row and column strides.
#[allow(clippy::too_many_arguments)]
fn gemm(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    sa: (usize, usize),
    b: &[f32],
    sb: (usize, usize),
    beta: f32,
    c: &mut [f32],
) {
    debug_assert!(a.len() > (m - 1) * sa.0 + (k - 1) * sa.1 || m == 0 || k == 0);
    debug_assert!(b.len() > (k - 1) * sb.0 + (n - 1) * sb.1 || k == 0 || n == 0);
    debug_assert!(c.len() >= m * n);
    // SAFETY: the asserts above bound every element the strides address inside the slices.
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.as_ptr(),
            sa.0 as isize,
            sa.1 as isize,
            b.as_ptr(),
            sb.0 as isize,
            sb.1 as isize,
            beta,
            c.as_mut_ptr(),
            n as isize,
            1,
        )
    }
}

/// The output columns `ox` whose tap `kx` lands inside a row of `w`: `ox * s + kx - p` in `[0, w)`.
#[inline(always)]
fn valid_columns(kx: usize, s: usize, p: usize, w: usize, wo: usize) -> (usize, usize) {
    let lo = if kx >= p { 0 } else { (p - kx).div_ceil(s) };
    let hi = if w + p > kx {
        ((w + p - kx - 1) / s + 1).min(wo)
    } else {
        0
    };
    (lo, hi.max(lo))
}

/// One image's group `channels` (c x h x w) to the im2col matrix: rows (channel, ky, kx),
/// columns output pixels.
fn im2col(x: &[f32], c: usize, geom: &ConvGeom, col: &mut [f32]) {
    let (ho, wo, k) = (geom.ho(), geom.wo(), geom.k);
    col.fill(0.0);
    for ch in 0..c {
        let plane = &x[ch * geom.h * geom.w..][..geom.h * geom.w];
        for ky in 0..k {
            for kx in 0..k {
                let row = &mut col[((ch * k + ky) * k + kx) * ho * wo..][..ho * wo];
                let (lo, hi) = valid_columns(kx, geom.s, geom.p, geom.w, wo);
                for oy in 0..ho {
                    let iy = (oy * geom.s + ky) as isize - geom.p as isize;
                    if iy < 0 || iy as usize >= geom.h {
                        continue;
                    }
                    let src = &plane[iy as usize * geom.w..][..geom.w];
                    let dst = &mut row[oy * wo..][..wo];
                    for ox in lo..hi {
                        dst[ox] = src[ox * geom.s + kx - geom.p];
                    }
                }
            }
        }
    }
}

/// The adjoint of [`im2col`]: add the columns back into the image's gradient.
fn col2im(col: &[f32], c: usize, geom: &ConvGeom, dx: &mut [f32]) {
    let (ho, wo, k) = (geom.ho(), geom.wo(), geom.k);
    for ch in 0..c {
        let plane = &mut dx[ch * geom.h * geom.w..][..geom.h * geom.w];
        for ky in 0..k {
            for kx in 0..k {
                let row = &col[((ch * k + ky) * k + kx) * ho * wo..][..ho * wo];
                let (lo, hi) = valid_columns(kx, geom.s, geom.p, geom.w, wo);
                for oy in 0..ho {
                    let iy = (oy * geom.s + ky) as isize - geom.p as isize;
                    if iy < 0 || iy as usize >= geom.h {
                        continue;
                    }
                    let dst = &mut plane[iy as usize * geom.w..][..geom.w];
                    let src = &row[oy * wo..][..wo];
                    for ox in lo..hi {
                        dst[ox * geom.s + kx - geom.p] += src[ox];
                    }
                }
            }
        }
    }
}

#[cfg(test)]
struct DepthwisePlane;
#[cfg(test)]
type DepthwiseArgs<'a> = (&'a [f32], &'a [f32], &'a ConvGeom, &'a mut [f32]);
#[cfg(test)]
impl<'a> Kernel<DepthwiseArgs<'a>> for DepthwisePlane {
    type Output = ();
    #[inline(always)]
    fn run((x, wt, geom, y): DepthwiseArgs<'a>) {
        depthwise_plane(x, wt, geom, y)
    }
}

struct DepthwisePlaneBackward;
type DepthwiseBackArgs<'a> = (
    &'a [f32],
    &'a [f32],
    &'a [f32],
    &'a ConvGeom,
    &'a mut [f32],
    &'a mut [f32],
);
impl<'a> Kernel<DepthwiseBackArgs<'a>> for DepthwisePlaneBackward {
    type Output = ();
    #[inline(always)]
    fn run((x, wt, dy, geom, dx, dw): DepthwiseBackArgs<'a>) {
        depthwise_plane_backward(x, wt, dy, geom, dx, dw)
    }
}

/// Depthwise forward of one channel plane (the reference forward pass's).
#[cfg(test)]
#[inline(always)]
fn depthwise_plane(x: &[f32], wt: &[f32], geom: &ConvGeom, y: &mut [f32]) {
    let (ho, wo, k, s) = (geom.ho(), geom.wo(), geom.k, geom.s);
    for oy in 0..ho {
        let out = &mut y[oy * wo..][..wo];
        for ky in 0..k {
            let iy = (oy * s + ky) as isize - geom.p as isize;
            if iy < 0 || iy as usize >= geom.h {
                continue;
            }
            let src = &x[iy as usize * geom.w..][..geom.w];
            for kx in 0..k {
                let v = wt[ky * k + kx];
                let (lo, hi) = valid_columns(kx, s, geom.p, geom.w, wo);
                if s == 1 {
                    let off = kx as isize - geom.p as isize;
                    let src = &src[(lo as isize + off) as usize..(hi as isize + off) as usize];
                    out[lo..hi].iter_mut().zip(src).for_each(|(o, &a)| *o += v * a);
                } else {
                    for ox in lo..hi {
                        out[ox] += v * src[ox * s + kx - geom.p];
                    }
                }
            }
        }
    }
}

/// Depthwise backward of one channel plane: adds to `dx` and `dw`.
#[inline(always)]
fn depthwise_plane_backward(x: &[f32], wt: &[f32], dy: &[f32], geom: &ConvGeom, dx: &mut [f32], dw: &mut [f32]) {
    let (ho, wo, k, s) = (geom.ho(), geom.wo(), geom.k, geom.s);
    for oy in 0..ho {
        let g = &dy[oy * wo..][..wo];
        for ky in 0..k {
            let iy = (oy * s + ky) as isize - geom.p as isize;
            if iy < 0 || iy as usize >= geom.h {
                continue;
            }
            let row = iy as usize * geom.w;
            for kx in 0..k {
                let v = wt[ky * k + kx];
                let (lo, hi) = valid_columns(kx, s, geom.p, geom.w, wo);
                let mut acc = 0.0f32;
                if s == 1 && hi > lo {
                    // Contiguous runs: the loop vectorises.
                    let start = row + lo + kx - geom.p;
                    let (xs, dxs) = (&x[start..start + hi - lo], &mut dx[start..start + hi - lo]);
                    for ((&gv, &xv), d) in g[lo..hi].iter().zip(xs).zip(dxs.iter_mut()) {
                        acc += gv * xv;
                        *d += v * gv;
                    }
                } else {
                    for (ox, &gv) in g.iter().enumerate().take(hi).skip(lo) {
                        let ix = row + ox * s + kx - geom.p;
                        acc += gv * x[ix];
                        dx[ix] += v * gv;
                    }
                }
                dw[ky * k + kx] += acc;
            }
        }
    }
}

/// `y = conv(x, w) + bias`, through the inference engine's kernels (weights packed once per
/// call, then every image of the batch in parallel): the same arithmetic the trained network
/// will run, and 2-4x faster than im2col + a general GEMM.
pub fn forward(x: &Batch, w: &[f32], bias: Option<&[f32]>, geom: &ConvGeom) -> Batch {
    let (ho, wo) = (geom.ho(), geom.wo());
    let conv = Conv::new(
        geom.shape(),
        w.to_vec(),
        bias.map_or_else(|| vec![0.0; geom.c2], <[f32]>::to_vec),
        Act::None,
    );
    let mut y = Batch::zeros(x.n, geom.c2, ho, wo);
    let in_len = x.c * x.h * x.w;
    y.data
        .par_chunks_mut(geom.c2 * ho * wo)
        .enumerate()
        .for_each(|(i, out)| {
            let img = Tensor::from_vec(x.c, x.h, x.w, x.data[i * in_len..][..in_len].to_vec());
            out.copy_from_slice(&conv.forward(&img).data);
        });
    y
}

/// The im2col + GEMM forward pass, kept as the reference the engine's is tested against.
#[cfg(test)]
pub fn forward_reference(x: &Batch, w: &[f32], bias: Option<&[f32]>, geom: &ConvGeom) -> Batch {
    let (ho, wo) = (geom.ho(), geom.wo());
    let mut y = Batch::zeros(x.n, geom.c2, ho, wo);
    let in_len = x.c * x.h * x.w;
    let out_plane = ho * wo;
    y.data
        .par_chunks_mut(geom.c2 * out_plane)
        .enumerate()
        .for_each(|(i, out)| {
            let img = &x.data[i * in_len..][..in_len];
            if geom.depthwise() {
                let kk = geom.k * geom.k;
                for c in 0..geom.c2 {
                    fast_path::<DepthwisePlane, _>((
                        &img[c * geom.h * geom.w..][..geom.h * geom.w],
                        &w[c * kk..][..kk],
                        geom,
                        &mut out[c * out_plane..][..out_plane],
                    ));
                }
            } else {
                let (c1g, c2g, kd) = (geom.c1 / geom.g, geom.c2 / geom.g, geom.kdim());
                let mut col = if geom.pointwise() {
                    Vec::new()
                } else {
                    vec![0.0; kd * out_plane]
                };
                for gi in 0..geom.g {
                    let src = &img[gi * c1g * geom.h * geom.w..][..c1g * geom.h * geom.w];
                    let b: &[f32] = if geom.pointwise() {
                        src
                    } else {
                        im2col(src, c1g, geom, &mut col);
                        &col
                    };
                    gemm(
                        c2g,
                        kd,
                        out_plane,
                        &w[gi * c2g * kd..],
                        (kd, 1),
                        b,
                        (out_plane, 1),
                        0.0,
                        &mut out[gi * c2g * out_plane..][..c2g * out_plane],
                    );
                }
            }
            if let Some(b) = bias {
                for (c, plane) in out.chunks_mut(out_plane).enumerate() {
                    plane.iter_mut().for_each(|v| *v += b[c]);
                }
            }
        });
    y
}

/// Gradients of [`forward`]: `dx` (when asked), `dw` and `dbias` summed over the batch.
pub fn backward(
    x: &Batch,
    w: &[f32],
    dy: &Batch,
    geom: &ConvGeom,
    need_dx: bool,
) -> (Option<Batch>, Vec<f32>, Vec<f32>) {
    let (ho, wo) = (geom.ho(), geom.wo());
    let out_plane = ho * wo;
    let in_len = x.c * x.h * x.w;
    let (c1g, c2g, kd) = (geom.c1 / geom.g, geom.c2 / geom.g, geom.kdim());
    let per_image: Vec<(Vec<f32>, Vec<f32>)> = (0..x.n)
        .into_par_iter()
        .map(|i| {
            let img = &x.data[i * in_len..][..in_len];
            let g = &dy.data[i * geom.c2 * out_plane..][..geom.c2 * out_plane];
            let mut dw = vec![0.0f32; w.len()];
            let mut dx = if need_dx { vec![0.0f32; in_len] } else { Vec::new() };
            if geom.depthwise() {
                let kk = geom.k * geom.k;
                let mut scratch = vec![0.0f32; geom.h * geom.w];
                for c in 0..geom.c2 {
                    let plane = c * geom.h * geom.w..(c + 1) * geom.h * geom.w;
                    let dxp = if need_dx {
                        &mut dx[plane.clone()]
                    } else {
                        &mut scratch[..]
                    };
                    fast_path::<DepthwisePlaneBackward, _>((
                        &img[plane.clone()],
                        &w[c * kk..][..kk],
                        &g[c * out_plane..][..out_plane],
                        geom,
                        dxp,
                        &mut dw[c * kk..][..kk],
                    ));
                }
            } else {
                let mut col = vec![0.0f32; if geom.pointwise() { 0 } else { kd * out_plane }];
                let mut dcol = vec![0.0f32; kd * out_plane];
                for gi in 0..geom.g {
                    let src = &img[gi * c1g * geom.h * geom.w..][..c1g * geom.h * geom.w];
                    let b: &[f32] = if geom.pointwise() {
                        src
                    } else {
                        im2col(src, c1g, geom, &mut col);
                        &col
                    };
                    let gy = &g[gi * c2g * out_plane..][..c2g * out_plane];
                    // dW_g (c2g x kd) = dY_g (c2g x n) . B^T (n x kd)
                    gemm(
                        c2g,
                        out_plane,
                        kd,
                        gy,
                        (out_plane, 1),
                        b,
                        (1, out_plane),
                        0.0,
                        &mut dw[gi * c2g * kd..][..c2g * kd],
                    );
                    if need_dx {
                        // dB (kd x n) = W_g^T (kd x c2g) . dY_g (c2g x n)
                        gemm(
                            kd,
                            c2g,
                            out_plane,
                            &w[gi * c2g * kd..],
                            (1, kd),
                            gy,
                            (out_plane, 1),
                            0.0,
                            &mut dcol,
                        );
                        let dst = &mut dx[gi * c1g * geom.h * geom.w..][..c1g * geom.h * geom.w];
                        if geom.pointwise() {
                            dst.iter_mut().zip(&dcol).for_each(|(d, &v)| *d += v);
                        } else {
                            col2im(&dcol, c1g, geom, dst);
                        }
                    }
                }
            }
            (dw, dx)
        })
        .collect();
    let mut dw = vec![0.0f32; w.len()];
    let mut dbias = vec![0.0f32; geom.c2];
    let mut dx = need_dx.then(|| Batch::zeros(x.n, x.c, x.h, x.w));
    for (i, (dwi, dxi)) in per_image.into_iter().enumerate() {
        dw.iter_mut().zip(&dwi).for_each(|(a, &b)| *a += b);
        if let Some(d) = dx.as_mut() {
            d.data[i * in_len..][..in_len].copy_from_slice(&dxi);
        }
        let g = &dy.data[i * geom.c2 * out_plane..][..geom.c2 * out_plane];
        for (c, plane) in g.chunks(out_plane).enumerate() {
            dbias[c] += plane.iter().sum::<f32>();
        }
    }
    (dx, dw, dbias)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn the_engine_forward_equals_im2col_gemm() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut rnd = move || rng.gen::<f32>() - 0.5;
        for (c1, c2, k, s, p, g, h, w) in [
            (3, 16, 6, 2, 2, 1, 64, 48),
            (16, 32, 1, 1, 0, 1, 20, 18),
            (32, 32, 3, 2, 1, 32, 19, 21),
            (24, 24, 5, 1, 2, 24, 16, 16),
            (8, 12, 3, 1, 1, 1, 9, 7),
        ] {
            let geom = ConvGeom {
                c1,
                c2,
                k,
                s,
                p,
                g,
                h,
                w,
            };
            let x = Batch {
                data: (0..2 * c1 * h * w).map(|_| rnd()).collect(),
                ..Batch::zeros(2, c1, h, w)
            };
            let wt: Vec<f32> = (0..c2 * (c1 / g) * k * k).map(|_| rnd()).collect();
            let b: Vec<f32> = (0..c2).map(|_| rnd()).collect();
            let (fast, slow) = (
                forward(&x, &wt, Some(&b), &geom),
                forward_reference(&x, &wt, Some(&b), &geom),
            );
            let err = fast
                .data
                .iter()
                .zip(&slow.data)
                .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
            assert!(err < 1e-4, "{c1}->{c2} k{k} s{s} g{g}: {err}");
        }
    }
}
