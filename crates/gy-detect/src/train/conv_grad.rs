//! Convolution forward and backward on batches (NCHW) for training. The forward pass and the
//! input gradient of stride-1 filters (itself a convolution, see [`input_grad_conv`]) run on the
//! inference engine's kernels; weight gradients of dense filters are products of the output
//! gradient with the input or its im2col matrix ([`super::weight_grad`]), those of depthwise
//! filters dot products over padded planes; strided filters' input gradients are GEMM + col2im
//! (dense) or tap-by-tap loops (depthwise). Images of a batch run in parallel; weight gradients
//! are summed over images in a fixed order, so a training step is the same on any thread count.

use super::graph::Batch;
use super::weight_grad::gemm_nt;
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
    pub(super) fn depthwise(&self) -> bool {
        self.g > 1 && self.g == self.c1 && self.g == self.c2
    }
    pub(super) fn pointwise(&self) -> bool {
        self.k == 1 && self.s == 1 && self.p == 0
    }
    /// Rows of a group's im2col matrix.
    pub(super) fn kdim(&self) -> usize {
        self.c1 / self.g * self.k * self.k
    }
}

/// `c (m x n, row-major) = beta * c + a . b` with `a`, `b` given by row and column strides.
#[allow(clippy::too_many_arguments)]
pub(super) fn gemm(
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
pub(super) fn im2col(x: &[f32], c: usize, geom: &ConvGeom, col: &mut [f32]) {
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

/// The `B` of a group's product: its `c` input channels themselves for 1x1 filters, else their
/// im2col matrix (written into `col`).
fn group_columns<'a>(src: &'a [f32], c: usize, geom: &ConvGeom, col: &'a mut [f32]) -> &'a [f32] {
    if geom.pointwise() {
        src
    } else {
        im2col(src, c, geom, col);
        col
    }
}

/// The adjoint of [`im2col`]: add the columns back into the image's gradient.
pub(super) fn col2im(col: &[f32], c: usize, geom: &ConvGeom, dx: &mut [f32]) {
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

struct DepthwiseWeightGrad;
type DepthwiseWeightGradArgs<'a> = (&'a [f32], &'a [f32], &'a ConvGeom, &'a mut [f32], &'a mut PaddedPlanes);
impl<'a> Kernel<DepthwiseWeightGradArgs<'a>> for DepthwiseWeightGrad {
    type Output = ();
    #[inline(always)]
    fn run((x, dy, geom, dw, pad): DepthwiseWeightGradArgs<'a>) {
        depthwise_plane_weight_grad(x, dy, geom, dw, pad)
    }
}

/// The input gradient of a stride-1 convolution is itself a convolution: the output gradient
/// correlated with the filters flipped in space and transposed within each group (c2 -> c1),
/// padded by `k - 1 - p`. Built as an engine [`Conv`], it runs on the inference engine's kernels
/// (outputs accumulated in registers; for depthwise filters instead of a read-modify-write of
/// the input gradient per filter tap, for dense ones instead of a general GEMM and col2im).
/// Strided convolutions (`None`) keep GEMM + col2im.
fn input_grad_conv(w: &[f32], geom: &ConvGeom) -> Option<Conv> {
    if geom.s != 1 || geom.p >= geom.k {
        return None;
    }
    let (c1g, c2g, kk) = (geom.c1 / geom.g, geom.c2 / geom.g, geom.k * geom.k);
    let mut wt = vec![0.0f32; w.len()];
    for gi in 0..geom.g {
        for o in 0..c2g {
            for i in 0..c1g {
                let src = &w[((gi * c2g + o) * c1g + i) * kk..][..kk];
                let dst = &mut wt[((gi * c1g + i) * c2g + o) * kk..][..kk];
                dst.iter_mut().zip(src.iter().rev()).for_each(|(d, &v)| *d = v);
            }
        }
    }
    let shape = ConvShape {
        c1: geom.c2,
        c2: geom.c1,
        k: geom.k,
        s: 1,
        p: geom.k - 1 - geom.p,
        g: geom.g,
    };
    Some(Conv::new(shape, wt, vec![0.0; geom.c1], Act::None))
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

/// Partial sums of a weight-gradient dot product. One `acc +=` chain cannot be vectorised (IEEE
/// addition is not associative, so the compiler keeps its order); sixteen independent lanes
/// summed in a fixed order at the end can, and give the same result on every run.
const LANES: usize = 16;

/// Zero-padded copies of one channel plane for the stride-1 depthwise weight gradient. With the
/// input padded to width `w + 2p` and the output gradient laid out at that same width (zeros in
/// the extra columns, which cancel every product that would wrap from one row into the next),
/// each filter tap's window is one contiguous run of memory: its dot product is one long vector
/// loop per tap instead of `ho` short ones (rows of 10-40 pixels in the deep layers had left
/// most of that work to scalar tails).
#[derive(Default)]
struct PaddedPlanes {
    x: Vec<f32>,
    g: Vec<f32>,
}

/// The stride-1 depthwise weight gradient of one channel plane, on [`PaddedPlanes`]: adds to `dw`.
#[inline(always)]
fn depthwise_plane_weight_grad(x: &[f32], dy: &[f32], geom: &ConvGeom, dw: &mut [f32], pad: &mut PaddedPlanes) {
    let (h, w, k, p) = (geom.h, geom.w, geom.k, geom.p);
    let (ho, wo) = (geom.ho(), geom.wo());
    if ho == 0 || wo == 0 {
        return;
    }
    // Stride 1: wo + k - 1 == wp, so the last tap's window ends exactly at the padded plane's end.
    let (hp, wp) = (h + 2 * p, w + 2 * p);
    pad.x.clear();
    pad.x.resize(hp * wp, 0.0);
    for (y, row) in x.chunks_exact(w).enumerate() {
        pad.x[(y + p) * wp + p..][..w].copy_from_slice(row);
    }
    pad.g.clear();
    pad.g.resize(ho * wp, 0.0);
    for (oy, row) in dy.chunks_exact(wo).enumerate() {
        pad.g[oy * wp..][..wo].copy_from_slice(row);
    }
    let len = (ho - 1) * wp + wo;
    let g = &pad.g[..len];
    for ky in 0..k {
        for kx in 0..k {
            let off = ky * wp + kx;
            dw[ky * k + kx] += dot(g, &pad.x[off..off + len]);
        }
    }
}

/// `sum(a * b)` in [`LANES`] partial sums (the same length).
#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let body = a.len() / LANES * LANES;
    let mut lanes = [0.0f32; LANES];
    for (ac, bc) in a[..body].chunks_exact(LANES).zip(b[..body].chunks_exact(LANES)) {
        for j in 0..LANES {
            lanes[j] += ac[j] * bc[j];
        }
    }
    let tail: f32 = a[body..].iter().zip(&b[body..]).map(|(&x, &y)| x * y).sum();
    lanes.iter().sum::<f32>() + tail
}

/// Depthwise backward of one channel plane, tap by tap (strided filters): adds to `dx` and `dw`.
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
                    // Stride 1 runs here only as the tests' reference (training takes the padded
                    // weight gradient and the engine's input gradient).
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

/// One image (`c x h x w`) through an engine convolution into `out`.
fn engine_forward(conv: &Conv, image: &[f32], (c, h, w): (usize, usize, usize), out: &mut [f32]) {
    out.copy_from_slice(&conv.forward(&Tensor::from_vec(c, h, w, image.to_vec())).data);
}

/// `y = conv(x, w) + bias`, through the inference engine's kernels (weights packed once per
/// call, then every image of the batch in parallel): the same arithmetic the trained network
/// will run, and 2-4x faster than im2col + a general GEMM. On the GPU where one is selected
/// ([`crate::device`]).
pub fn forward(x: &Batch, w: &[f32], bias: Option<&[f32]>, geom: &ConvGeom) -> Batch {
    #[cfg(feature = "cuda")]
    if let Some(y) = super::conv_gpu::forward(x, w, bias, geom) {
        return y;
    }
    forward_cpu(x, w, bias, geom)
}

/// [`forward`] on the CPU.
pub(super) fn forward_cpu(x: &Batch, w: &[f32], bias: Option<&[f32]>, geom: &ConvGeom) -> Batch {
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
        .for_each(|(i, out)| engine_forward(&conv, &x.data[i * in_len..][..in_len], (x.c, x.h, x.w), out));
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
                    let b = group_columns(src, c1g, geom, &mut col);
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

/// Gradients of [`forward`]: `dx` (when asked), `dw` and `dbias` summed over the batch; on the
/// GPU where one is selected.
pub fn backward(
    x: &Batch,
    w: &[f32],
    dy: &Batch,
    geom: &ConvGeom,
    need_dx: bool,
) -> (Option<Batch>, Vec<f32>, Vec<f32>) {
    #[cfg(feature = "cuda")]
    if let Some(g) = super::conv_gpu::backward(x, w, dy, geom, need_dx) {
        return g;
    }
    backward_cpu(x, w, dy, geom, need_dx)
}

/// [`backward`] on the CPU.
pub(super) fn backward_cpu(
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
    let dx_conv = if need_dx { input_grad_conv(w, geom) } else { None };
    // One image's weight and bias gradients; its input gradient goes straight into `dx` (zeroed,
    // empty when not asked for), in parallel over the images.
    let image = |i: usize, dx: &mut [f32]| -> (Vec<f32>, Vec<f32>) {
        let img = &x.data[i * in_len..][..in_len];
        let g = &dy.data[i * geom.c2 * out_plane..][..geom.c2 * out_plane];
        let mut dw = vec![0.0f32; w.len()];
        if geom.depthwise() && geom.s == 1 && (dx_conv.is_some() || !need_dx) {
            let kk = geom.k * geom.k;
            let mut pad = PaddedPlanes::default();
            for c in 0..geom.c2 {
                fast_path::<DepthwiseWeightGrad, _>((
                    &img[c * geom.h * geom.w..][..geom.h * geom.w],
                    &g[c * out_plane..][..out_plane],
                    geom,
                    &mut dw[c * kk..][..kk],
                    &mut pad,
                ));
            }
        } else if geom.depthwise() {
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
            let gemm_dx = need_dx && dx_conv.is_none();
            let mut dcol = vec![0.0f32; if gemm_dx { kd * out_plane } else { 0 }];
            for gi in 0..geom.g {
                let src = &img[gi * c1g * geom.h * geom.w..][..c1g * geom.h * geom.w];
                let b = group_columns(src, c1g, geom, &mut col);
                let gy = &g[gi * c2g * out_plane..][..c2g * out_plane];
                // dW_g (c2g x kd) = dY_g (c2g x n) . B^T (n x kd)
                gemm_nt(c2g, out_plane, kd, gy, b, &mut dw[gi * c2g * kd..][..c2g * kd]);
                if gemm_dx {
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
        if let Some(conv) = dx_conv.as_ref() {
            engine_forward(conv, g, (geom.c2, ho, wo), dx);
        }
        let dbias = g.chunks(out_plane).map(|plane| plane.iter().sum::<f32>()).collect();
        (dw, dbias)
    };
    let mut dx = need_dx.then(|| Batch::zeros(x.n, x.c, x.h, x.w));
    let per_image: Vec<(Vec<f32>, Vec<f32>)> = match dx.as_mut() {
        Some(d) => d
            .data
            .par_chunks_mut(in_len)
            .enumerate()
            .map(|(i, dxi)| image(i, dxi))
            .collect(),
        None => (0..x.n).into_par_iter().map(|i| image(i, &mut [])).collect(),
    };
    // Summed in image order: the same on any thread count.
    let mut dw = vec![0.0f32; w.len()];
    let mut dbias = vec![0.0f32; geom.c2];
    for (dwi, dbi) in &per_image {
        dw.iter_mut().zip(dwi).for_each(|(a, &b)| *a += b);
        dbias.iter_mut().zip(dbi).for_each(|(a, &b)| *a += b);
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

    /// The stride-1 depthwise backward (padded weight-gradient dots, input gradient through the
    /// engine) against the plain per-tap loops it replaced, on planes from 1x1 to wider than a
    /// vector and on paddings from 0 to `k - 1`.
    #[test]
    fn the_fast_depthwise_backward_equals_the_plain_loops() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut rnd = move || rng.gen::<f32>() - 0.5;
        for (c, k, p, h, w) in [
            (16, 5, 2, 10, 10),
            (8, 5, 2, 1, 1),
            (8, 3, 1, 7, 37),
            (4, 3, 0, 9, 5),
            (4, 3, 2, 6, 6),
            (32, 5, 2, 20, 18),
        ] {
            let geom = ConvGeom {
                c1: c,
                c2: c,
                k,
                s: 1,
                p,
                g: c,
                h,
                w,
            };
            let (ho, wo) = (geom.ho(), geom.wo());
            let n = 2;
            let x = Batch {
                data: (0..n * c * h * w).map(|_| rnd()).collect(),
                ..Batch::zeros(n, c, h, w)
            };
            let dy = Batch {
                data: (0..n * c * ho * wo).map(|_| rnd()).collect(),
                ..Batch::zeros(n, c, ho, wo)
            };
            let wt: Vec<f32> = (0..c * k * k).map(|_| rnd()).collect();
            let (dx, dw, _) = backward(&x, &wt, &dy, &geom, true);
            let dx = dx.expect("dx was asked for");
            let mut dx_ref = vec![0.0f32; x.data.len()];
            let mut dw_ref = vec![0.0f32; wt.len()];
            let (plane, out_plane, kk) = (h * w, ho * wo, k * k);
            for i in 0..n {
                for ch in 0..c {
                    let at = (i * c + ch) * plane;
                    depthwise_plane_backward(
                        &x.data[at..][..plane],
                        &wt[ch * kk..][..kk],
                        &dy.data[(i * c + ch) * out_plane..][..out_plane],
                        &geom,
                        &mut dx_ref[at..][..plane],
                        &mut dw_ref[ch * kk..][..kk],
                    );
                }
            }
            let err = |a: &[f32], b: &[f32]| a.iter().zip(b).fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
            assert!(err(&dx.data, &dx_ref) < 1e-5, "dx, c{c} k{k} p{p} {h}x{w}");
            assert!(err(&dw, &dw_ref) < 1e-4, "dw, c{c} k{k} p{p} {h}x{w}");
        }
    }
}
