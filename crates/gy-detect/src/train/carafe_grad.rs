//! CARAFE's reassembly for training, forward and backward. As in the inference kernel, each
//! input row is up-sampled (nearest) once into a zero-padded line, so every tap of every
//! output row is a contiguous multiply-add of a shifted line with a weight row; the backward
//! pass runs the same loops with the roles swapped (weight gradients from the line, line
//! gradients from the weights) and folds the line gradients back onto the input columns.

use crate::nn::ops::{fast_exp, fast_path, Kernel};

#[derive(Debug, Clone, Copy)]
pub struct CarafeGeom {
    pub h: usize,
    pub w: usize,
    pub scale: usize,
    pub k_up: usize,
}

impl CarafeGeom {
    fn pad(&self) -> usize {
        self.scale * (self.k_up / 2)
    }
    fn line_len(&self) -> usize {
        self.w * self.scale + 2 * self.pad()
    }
    fn out_plane(&self) -> usize {
        self.h * self.scale * self.w * self.scale
    }
}

/// `line[y][pad + j] = src[y][j / s]`, zeros in the pads.
#[inline(always)]
fn upsampled_lines(src: &[f32], g: &CarafeGeom) -> Vec<f32> {
    let (lw, pad, s) = (g.line_len(), g.pad(), g.scale);
    let mut lines = vec![0.0f32; g.h * lw];
    for y in 0..g.h {
        let line = &mut lines[y * lw + pad..][..g.w * s];
        for (x, &v) in src[y * g.w..][..g.w].iter().enumerate() {
            line[x * s..(x + 1) * s].fill(v);
        }
    }
    lines
}

/// Softmax-normalised tap weights `[tap][oy][ox]` of one image from the encoder's output
/// (`s^2 k^2` channels of `h x w`; PixelShuffle: tap `t` at `(oy, ox)` is channel
/// `t s^2 + (oy % s) s + ox % s` at `(oy / s, ox / s)`).
pub fn softmax_weights(kernels: &[f32], g: &CarafeGeom) -> Vec<f32> {
    fast_path::<SoftmaxWeights, _>((kernels, g))
}

struct SoftmaxWeights;
impl<'a> Kernel<(&'a [f32], &'a CarafeGeom)> for SoftmaxWeights {
    type Output = Vec<f32>;
    #[inline(always)]
    fn run((kernels, g): (&'a [f32], &'a CarafeGeom)) -> Vec<f32> {
        let (s, taps, plane) = (g.scale, g.k_up * g.k_up, g.h * g.w);
        let (h2, w2) = (g.h * s, g.w * s);
        let mut out = vec![0.0f32; taps * h2 * w2];
        let mut max = vec![f32::NEG_INFINITY; w2];
        let mut sum = vec![0.0f32; w2];
        for oy in 0..h2 {
            let (y, sub_row) = (oy / s, oy % s);
            for t in 0..taps {
                let row = &mut out[(t * h2 + oy) * w2..][..w2];
                for sub_col in 0..s {
                    let ch = t * s * s + sub_row * s + sub_col;
                    for (x, &v) in kernels[ch * plane + y * g.w..][..g.w].iter().enumerate() {
                        row[x * s + sub_col] = v;
                    }
                }
            }
            max.fill(f32::NEG_INFINITY);
            for t in 0..taps {
                let row = &out[(t * h2 + oy) * w2..][..w2];
                max.iter_mut().zip(row).for_each(|(m, &v)| *m = m.max(v));
            }
            sum.fill(0.0);
            for t in 0..taps {
                let row = &mut out[(t * h2 + oy) * w2..][..w2];
                for ((v, &m), s) in row.iter_mut().zip(&max).zip(sum.iter_mut()) {
                    *v = fast_exp(*v - m);
                    *s += *v;
                }
            }
            sum.iter_mut().for_each(|v| *v = 1.0 / *v);
            for t in 0..taps {
                let row = &mut out[(t * h2 + oy) * w2..][..w2];
                row.iter_mut().zip(&sum).for_each(|(v, &inv)| *v *= inv);
            }
        }
        out
    }
}

struct Reassemble;
type ReassembleArgs<'a> = (&'a [f32], &'a [f32], &'a CarafeGeom, &'a mut [f32]);
impl<'a> Kernel<ReassembleArgs<'a>> for Reassemble {
    type Output = ();
    #[inline(always)]
    fn run((src, weights, g, dst): ReassembleArgs<'a>) {
        let (s, k, lw) = (g.scale, g.k_up, g.line_len());
        let (h2, w2) = (g.h * s, g.w * s);
        let r = k / 2;
        let lines = upsampled_lines(src, g);
        for oy in 0..h2 {
            let drow = &mut dst[oy * w2..][..w2];
            for ky in 0..k {
                let Some(sy) = (oy / s + ky).checked_sub(r).filter(|&v| v < g.h) else {
                    continue;
                };
                let line = &lines[sy * lw..][..lw];
                for kx in 0..k {
                    let wrow = &weights[((ky * k + kx) * h2 + oy) * w2..][..w2];
                    let shifted = &line[kx * s..kx * s + w2];
                    for ((d, &wt), &v) in drow.iter_mut().zip(wrow).zip(shifted) {
                        *d += wt * v;
                    }
                }
            }
        }
    }
}

/// One channel plane: `dst[oy][ox] = sum over taps of weight * src[oy / s + dy][ox / s + dx]`.
pub fn reassemble(src: &[f32], weights: &[f32], g: &CarafeGeom, dst: &mut [f32]) {
    fast_path::<Reassemble, _>((src, weights, g, dst))
}

struct ReassembleBackward;
type BackwardArgs<'a> = (
    &'a [f32],
    &'a [f32],
    &'a [f32],
    &'a CarafeGeom,
    &'a mut [f32],
    &'a mut [f32],
);
impl<'a> Kernel<BackwardArgs<'a>> for ReassembleBackward {
    type Output = ();
    #[inline(always)]
    fn run((src, weights, grad, g, dweights, dsrc): BackwardArgs<'a>) {
        let (s, k, lw, pad) = (g.scale, g.k_up, g.line_len(), g.pad());
        let (h2, w2) = (g.h * s, g.w * s);
        let r = k / 2;
        let lines = upsampled_lines(src, g);
        let mut dlines = vec![0.0f32; g.h * lw];
        for oy in 0..h2 {
            let grow = &grad[oy * w2..][..w2];
            for ky in 0..k {
                let Some(sy) = (oy / s + ky).checked_sub(r).filter(|&v| v < g.h) else {
                    continue;
                };
                let line = &lines[sy * lw..][..lw];
                let dline = &mut dlines[sy * lw..][..lw];
                for kx in 0..k {
                    let at = ((ky * k + kx) * h2 + oy) * w2;
                    let wrow = &weights[at..][..w2];
                    let dwrow = &mut dweights[at..][..w2];
                    let shifted = &line[kx * s..kx * s + w2];
                    let dshifted = &mut dline[kx * s..kx * s + w2];
                    for (((dw, &gv), &v), (dl, &wt)) in dwrow
                        .iter_mut()
                        .zip(grow)
                        .zip(shifted)
                        .zip(dshifted.iter_mut().zip(wrow))
                    {
                        *dw += gv * v;
                        *dl += gv * wt;
                    }
                }
            }
        }
        // Fold the up-sampled columns back onto the input's (the pads fell outside the map).
        for y in 0..g.h {
            let dline = &dlines[y * lw + pad..][..w2];
            for (x, d) in dsrc[y * g.w..][..g.w].iter_mut().enumerate() {
                *d += dline[x * s..(x + 1) * s].iter().sum::<f32>();
            }
        }
    }
}

/// The adjoint of [`reassemble`] for one channel plane: adds to `dweights` (taps x h2 x w2)
/// and `dsrc`.
pub fn reassemble_backward(
    src: &[f32],
    weights: &[f32],
    grad: &[f32],
    g: &CarafeGeom,
    dweights: &mut [f32],
    dsrc: &mut [f32],
) {
    fast_path::<ReassembleBackward, _>((src, weights, grad, g, dweights, dsrc))
}

/// The softmax's and pixel shuffle's adjoint for one image: the gradient of the encoder's
/// output from the weights' gradient.
pub fn kernels_gradient(weights: &[f32], dweights: &[f32], g: &CarafeGeom, dkernels: &mut [f32]) {
    let (s, taps, plane) = (g.scale, g.k_up * g.k_up, g.h * g.w);
    let (h2, w2) = (g.h * s, g.w * s);
    let op = g.out_plane();
    debug_assert_eq!(op, h2 * w2);
    for oy in 0..h2 {
        for ox in 0..w2 {
            let o = oy * w2 + ox;
            let dot: f32 = (0..taps).map(|t| weights[t * op + o] * dweights[t * op + o]).sum();
            let sub = (oy % s) * s + ox % s;
            for t in 0..taps {
                dkernels[(t * s * s + sub) * plane + (oy / s) * g.w + ox / s] +=
                    weights[t * op + o] * (dweights[t * op + o] - dot);
            }
        }
    }
}
